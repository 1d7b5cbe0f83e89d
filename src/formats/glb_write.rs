//! Writing a point cache as binary glTF (.glb): frame 0 as the mesh, one morph target per frame
//! holding that frame's displacement, and a weights animation that switches the targets on in turn
//! (LINEAR, so players interpolate between neighbouring frames as a point-cache player would).

use std::path::Path;

use serde_json::{json, Value};

use crate::error::{Error, Result};
use crate::formats::atomic;
use crate::model::MeshAnimation;

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;

/// The binary chunk and the JSON that describes it, built together so offsets always agree.
#[derive(Default)]
pub(crate) struct GlbBuilder {
    pub bin: Vec<u8>,
    pub buffer_views: Vec<Value>,
    pub accessors: Vec<Value>,
}

impl GlbBuilder {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let mut view = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(target) = target {
            view["target"] = json!(target);
        }
        self.bin.extend_from_slice(bytes);
        self.buffer_views.push(view);
        self.buffer_views.len() - 1
    }

    /// An accessor of VEC3 floats with the min / max glTF requires on POSITION.
    pub fn vec3(&mut self, values: &[[f32; 3]]) -> usize {
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        let mut bytes = Vec::with_capacity(values.len() * 12);
        for p in values {
            for k in 0..3 {
                min[k] = min[k].min(p[k]);
                max[k] = max[k].max(p[k]);
                bytes.extend_from_slice(&p[k].to_le_bytes());
            }
        }
        let view = self.view(&bytes, Some(ARRAY_BUFFER));
        self.accessors.push(json!({"bufferView": view, "componentType": FLOAT, "count": values.len(), "type": "VEC3", "min": min, "max": max}));
        self.accessors.len() - 1
    }

    pub fn scalars(&mut self, values: &[f32], with_bounds: bool) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, None);
        let mut accessor = json!({"bufferView": view, "componentType": FLOAT, "count": values.len(), "type": "SCALAR"});
        if with_bounds {
            let min = values.iter().copied().fold(f32::INFINITY, f32::min);
            let max = values.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            accessor["min"] = json!([min]);
            accessor["max"] = json!([max]);
        }
        self.accessors.push(accessor);
        self.accessors.len() - 1
    }

    pub fn indices(&mut self, values: &[u32]) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ELEMENT_ARRAY_BUFFER));
        self.accessors.push(json!({"bufferView": view, "componentType": UNSIGNED_INT, "count": values.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }

    /// The finished .glb bytes for a document (without buffers / views / accessors, added here).
    pub fn finish(mut self, mut document: Value) -> Result<Vec<u8>> {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        document["buffers"] = json!([{"byteLength": self.bin.len()}]);
        document["bufferViews"] = Value::Array(self.buffer_views);
        document["accessors"] = Value::Array(self.accessors);
        let mut text = serde_json::to_vec(&document).map_err(|e| Error::usage(format!("cannot encode glTF JSON: {e}")))?;
        while text.len() % 4 != 0 {
            text.push(b' ');
        }
        let total = 12 + 8 + text.len() + 8 + self.bin.len();
        let total = u32::try_from(total).map_err(|_| Error::usage("the animation is too large for one .glb (over 4 GiB)"))?;
        let mut out = Vec::with_capacity(total as usize);
        out.extend_from_slice(b"glTF");
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&total.to_le_bytes());
        out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&text);
        out.extend_from_slice(&(self.bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&self.bin);
        Ok(out)
    }
}

/// Frame times in seconds, from the first frame.
pub(crate) fn frame_seconds(frames: usize, fps: f64) -> Vec<f32> {
    (0..frames).map(|f| (f as f64 / fps) as f32).collect()
}

/// Writes `anim` as a .glb whose morph targets replay every frame exactly.
pub fn write_morph_animation(anim: &MeshAnimation, path: &Path) -> Result<()> {
    let frames = anim.frame_count();
    let base = anim.frame(0);
    let mut glb = GlbBuilder::default();
    let position = glb.vec3(base);
    let targets: Vec<Value> = (0..frames)
        .map(|f| {
            let displacement: Vec<[f32; 3]> =
                anim.frame(f).iter().zip(base).map(|(p, b)| [p[0] - b[0], p[1] - b[1], p[2] - b[2]]).collect();
            json!({"POSITION": glb.vec3(&displacement)})
        })
        .collect();
    let mut primitive = json!({"attributes": {"POSITION": position}, "targets": targets});
    match &anim.topology {
        Some(topology) => {
            let indices: Vec<u32> = topology.triangles().into_iter().flatten().collect();
            primitive["indices"] = json!(glb.indices(&indices));
            primitive["mode"] = json!(4);
        }
        None => primitive["mode"] = json!(0),
    }
    let times = frame_seconds(frames, anim.fps);
    let input = glb.scalars(&times, true);
    let mut one_hot = vec![0.0f32; frames * frames];
    for f in 0..frames {
        one_hot[f * frames + f] = 1.0;
    }
    let output = glb.scalars(&one_hot, false);
    let target_names: Vec<String> = (0..frames).map(|f| format!("frame_{}", anim.start_frame + f as f64)).collect();
    let document = json!({
        "asset": {"version": "2.0", "generator": concat!("skelcache ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": anim.name, "mesh": 0}],
        "meshes": [{"name": anim.name, "primitives": [primitive], "weights": vec![0.0f32; frames], "extras": {"targetNames": target_names}}],
        "animations": [{
            "name": "bake",
            "samplers": [{"input": input, "output": output, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
        }],
    });
    let bytes = glb.finish(document)?;
    atomic::write_file_atomic(path, |w| std::io::Write::write_all(w, &bytes).map_err(|e| Error::io(path, e)))
}
