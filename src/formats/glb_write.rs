//! Writing a point cache as binary glTF (.glb): frame 0 as the mesh, one morph target per frame
//! holding that frame's displacement, and a weights animation that switches the targets on in turn
//! (LINEAR, so players interpolate between neighbouring frames as a point-cache player would).

use std::path::Path;

use serde_json::{json, Value};

use crate::error::{Error, Result};
use crate::formats::atomic;
use nalgebra::{Rotation3, UnitQuaternion};

use crate::model::{MeshAnimation, MeshPiece, RenderData, RigStage, SkinningMethod, Topology, Transform};

const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;
const FLOAT: u32 = 5126;
const UNSIGNED_INT: u32 = 5125;
const UNSIGNED_SHORT: u32 = 5123;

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

    /// An accessor of floats grouped `width` at a time (VEC4, MAT4...), without bounds.
    pub fn floats(&mut self, values: &[f32], kind: &str, width: usize, target: Option<u32>) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, target);
        self.accessors.push(json!({"bufferView": view, "componentType": FLOAT, "count": values.len() / width, "type": kind}));
        self.accessors.len() - 1
    }

    /// A VEC4 accessor of unsigned shorts (JOINTS_n).
    pub fn joints(&mut self, values: &[u16]) -> usize {
        let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(ARRAY_BUFFER));
        self.accessors.push(json!({"bufferView": view, "componentType": UNSIGNED_SHORT, "count": values.len() / 4, "type": "VEC4"}));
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

/// A mesh's primitives and the document's materials: one primitive of `primitive`'s attributes and
/// morph targets over all of `topology`'s triangles, or, with render data, one per piece (its
/// triangles and its material) sharing those attributes and a TEXCOORD_0 (v down, as glTF has it)
/// over every vertex; the materials (PBR factors, the base colour texture embedded as an image).
/// Returns the primitives and the document's "materials", "textures", "images" and "samplers".
fn primitives_and_materials(glb: &mut GlbBuilder, primitive: Value, topology: &Topology, pieces: &[MeshPiece], render: Option<&RenderData>, vertices: usize) -> (Vec<Value>, Value) {
    let single = |glb: &mut GlbBuilder, mut primitive: Value| {
        let indices: Vec<u32> = topology.triangles().into_iter().flatten().collect();
        primitive["indices"] = json!(glb.indices(&indices));
        primitive
    };
    let Some(render) = render.filter(|r| r.meshes.len() == pieces.len().max(1) && (r.materials.len() + r.meshes.iter().filter(|m| m.uv.is_some()).count()) > 0) else {
        return (vec![single(glb, primitive)], json!({}));
    };
    let runs: Vec<(usize, usize)> = if pieces.is_empty() { vec![(0, vertices)] } else { pieces.iter().map(|p| (p.first_vertex, p.vertex_count)).collect() };
    let mut primitive = primitive;
    if render.meshes.iter().any(|m| m.uv.is_some()) {
        let mut uv = vec![0.0f32; 2 * vertices];
        for ((first, count), mesh) in runs.iter().zip(&render.meshes) {
            if let Some(values) = mesh.uv.as_ref().filter(|v| v.len() == *count) {
                for (k, [u, v]) in values.iter().enumerate() {
                    uv[2 * (first + k)] = *u;
                    uv[2 * (first + k) + 1] = 1.0 - v;
                }
            }
        }
        primitive["attributes"]["TEXCOORD_0"] = json!(glb.floats(&uv, "VEC2", 2, Some(ARRAY_BUFFER)));
    }
    let triangles = topology.triangles();
    let mut primitives = Vec::new();
    for ((first, count), mesh) in runs.iter().zip(&render.meshes) {
        let range = *first as u32..(*first + *count) as u32;
        let indices: Vec<u32> = triangles.iter().filter(|t| range.contains(&t[0])).flatten().copied().collect();
        if indices.is_empty() {
            continue;
        }
        let mut p = primitive.clone();
        p["indices"] = json!(glb.indices(&indices));
        if let Some(m) = mesh.material {
            p["material"] = json!(m);
        }
        primitives.push(p);
    }
    let (mut textures, mut images) = (Vec::new(), Vec::new());
    let materials: Vec<Value> = render
        .materials
        .iter()
        .map(|m| {
            let mut pbr = json!({"baseColorFactor": m.base_color, "metallicFactor": m.metallic, "roughnessFactor": m.roughness});
            if let Some(texture) = &m.base_color_texture {
                let view = glb.view(&texture.bytes, None);
                images.push(json!({"name": texture.name, "bufferView": view, "mimeType": if texture.mime_type.is_empty() { "image/png" } else { texture.mime_type.as_str() }}));
                textures.push(json!({"source": images.len() - 1, "sampler": 0}));
                pbr["baseColorTexture"] = json!({"index": textures.len() - 1});
            }
            json!({"name": m.name, "pbrMetallicRoughness": pbr})
        })
        .collect();
    let mut document = json!({"materials": materials});
    if !textures.is_empty() {
        document["textures"] = json!(textures);
        document["images"] = json!(images);
        document["samplers"] = json!([{}]);
    }
    (primitives, document)
}

/// Adds `extra`'s keys (materials, textures, images, samplers) to `document`.
fn merge(document: &mut Value, extra: Value) {
    if let (Some(target), Value::Object(extra)) = (document.as_object_mut(), extra) {
        target.extend(extra);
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
    let (primitives, materials) = match &anim.topology {
        Some(topology) => {
            primitive["mode"] = json!(4);
            primitives_and_materials(&mut glb, primitive, topology, &anim.pieces, anim.render.as_ref(), anim.vertex_count)
        }
        None => {
            primitive["mode"] = json!(0);
            (vec![primitive], json!({}))
        }
    };
    let times = frame_seconds(frames, anim.fps);
    let input = glb.scalars(&times, true);
    let mut one_hot = vec![0.0f32; frames * frames];
    for f in 0..frames {
        one_hot[f * frames + f] = 1.0;
    }
    let output = glb.scalars(&one_hot, false);
    let target_names: Vec<String> = (0..frames).map(|f| format!("frame_{}", anim.start_frame + f as f64)).collect();
    let mut document = json!({
        "asset": {"version": "2.0", "generator": concat!("skelcache ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": anim.name, "mesh": 0}],
        "meshes": [{"name": anim.name, "primitives": primitives, "weights": vec![0.0f32; frames], "extras": {"targetNames": target_names}}],
        "animations": [{
            "name": "bake",
            "samplers": [{"input": input, "output": output, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]
        }],
    });
    merge(&mut document, materials);
    let bytes = glb.finish(document)?;
    atomic::write_file_atomic(path, |w| std::io::Write::write_all(w, &bytes).map_err(|e| Error::io(path, e)))
}

/// Translation, rotation (x, y, z, w) and scale of an affine transform whose linear part is a
/// rotation times a positive scale per axis (what rigs hold).
fn trs(m: &Transform) -> ([f32; 3], [f32; 4], [f32; 3]) {
    let columns = [m.fixed_view::<3, 1>(0, 0).into_owned(), m.fixed_view::<3, 1>(0, 1).into_owned(), m.fixed_view::<3, 1>(0, 2).into_owned()];
    let scale = [columns[0].norm(), columns[1].norm(), columns[2].norm()];
    let rotation = nalgebra::Matrix3::from_columns(&[columns[0] / scale[0], columns[1] / scale[1], columns[2] / scale[2]]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rotation));
    (
        [m[(0, 3)] as f32, m[(1, 3)] as f32, m[(2, 3)] as f32],
        [q.i as f32, q.j as f32, q.k as f32, q.w as f32],
        [scale[0] as f32, scale[1] as f32, scale[2] as f32],
    )
}

/// Writes the rig itself as a .glb: the joints as a node hierarchy animated by translation,
/// rotation and scale, the mesh skinned to them (up to 8 influences), and the detail blend shapes as
/// morph targets driven by `shape_weights` (one row per frame). Linear blend skinning only: glTF has
/// no dual-quaternion skinning.
pub fn write_rig(stage: &RigStage, shape_weights: Option<&[Vec<f32>]>, path: &Path) -> Result<()> {
    let rig = &stage.rig;
    if rig.method != SkinningMethod::Linear {
        return Err(Error::usage(format!("{}: glTF skins blend linearly; this rig uses dual-quaternion skinning", path.display())));
    }
    let joints = rig.skeleton.joint_count();
    let frames = rig.frame_count();
    if joints > u16::MAX as usize || rig.weights.influences > 8 {
        return Err(Error::usage(format!("{}: glTF takes at most 65535 joints and 8 influences per vertex", path.display())));
    }
    let mut glb = GlbBuilder::default();
    let vertices = rig.rest_positions.len();
    let mut attributes = json!({"POSITION": glb.vec3(&rig.rest_positions)});
    let k = rig.weights.influences;
    for set in 0..k.div_ceil(4) {
        let mut joint_ids = vec![0u16; vertices * 4];
        let mut weights = vec![0f32; vertices * 4];
        for v in 0..vertices {
            for slot in 0..4 {
                let i = set * 4 + slot;
                if i < k {
                    joint_ids[v * 4 + slot] = rig.weights.joint_indices[v * k + i] as u16;
                    weights[v * 4 + slot] = rig.weights.weights[v * k + i];
                }
            }
        }
        attributes[format!("JOINTS_{set}")] = json!(glb.joints(&joint_ids));
        attributes[format!("WEIGHTS_{set}")] = json!(glb.floats(&weights, "VEC4", 4, Some(ARRAY_BUFFER)));
    }
    let mut primitive = json!({"attributes": attributes, "mode": 4});
    let shapes = stage.detail.as_ref().map_or(&[][..], |d| d.shape_offsets.as_slice());
    let weights = shape_weights.filter(|_| !shapes.is_empty());
    if weights.is_some() {
        primitive["targets"] = json!(shapes.iter().map(|s| json!({"POSITION": glb.vec3(&s.dense(vertices))})).collect::<Vec<_>>());
    }
    let (primitives, materials) = primitives_and_materials(&mut glb, primitive, &stage.topology, &stage.pieces, stage.render.as_ref(), vertices);
    let inverse_bind: Vec<f32> = rig
        .skeleton
        .bind_transforms
        .iter()
        .flat_map(|b| {
            let inv = b.try_inverse().unwrap_or_else(Transform::identity);
            // glTF matrices are column-major.
            (0..16).map(move |i| inv[(i % 4, i / 4)] as f32)
        })
        .collect();
    let inverse_bind = glb.floats(&inverse_bind, "MAT4", 16, None);
    let local: Vec<Vec<Transform>> = (0..frames).map(|f| rig.joint_local_of_frame(f)).collect();
    let mut nodes = vec![json!({"name": stage.name, "mesh": 0, "skin": 0})];
    for j in 0..joints {
        let (t, r, sc) = trs(&local[0][j]);
        let children: Vec<usize> = (0..joints).filter(|&c| rig.skeleton.parents[c] == Some(j)).map(|c| c + 1).collect();
        let mut node = json!({"name": rig.skeleton.joint_names[j], "translation": t, "rotation": r, "scale": sc});
        if !children.is_empty() {
            node["children"] = json!(children);
        }
        nodes.push(node);
    }
    let times = glb.scalars(&frame_seconds(frames, stage.fps), true);
    let mut samplers = Vec::new();
    let mut channels = Vec::new();
    for j in 0..joints {
        let decomposed: Vec<_> = local.iter().map(|l| trs(&l[j])).collect();
        let tracks: [(&str, Vec<f32>, &str, usize); 3] = [
            ("translation", decomposed.iter().flat_map(|d| d.0).collect(), "VEC3", 3),
            ("rotation", decomposed.iter().flat_map(|d| d.1).collect(), "VEC4", 4),
            ("scale", decomposed.iter().flat_map(|d| d.2).collect(), "VEC3", 3),
        ];
        for (target, values, kind, width) in tracks {
            let output = glb.floats(&values, kind, width, None);
            channels.push(json!({"sampler": samplers.len(), "target": {"node": j + 1, "path": target}}));
            samplers.push(json!({"input": times, "output": output, "interpolation": "LINEAR"}));
        }
    }
    let mut mesh = json!({"name": stage.name, "primitives": primitives});
    if let Some(weights) = weights {
        let flat: Vec<f32> = weights.iter().flatten().copied().collect();
        let output = glb.scalars(&flat, false);
        channels.push(json!({"sampler": samplers.len(), "target": {"node": 0, "path": "weights"}}));
        samplers.push(json!({"input": times, "output": output, "interpolation": "LINEAR"}));
        mesh["weights"] = json!(weights[0]);
        mesh["extras"] = json!({"targetNames": (0..shapes.len()).map(|k| format!("Detail_{k}")).collect::<Vec<_>>()});
    }
    let roots: Vec<usize> = (0..joints).filter(|&j| rig.skeleton.parents[j].is_none()).map(|j| j + 1).collect();
    let mut scene_nodes = vec![0usize];
    scene_nodes.extend(roots);
    let mut document = json!({
        "asset": {"version": "2.0", "generator": concat!("skelcache ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": scene_nodes}],
        "nodes": nodes,
        "meshes": [mesh],
        "skins": [{"joints": (1..=joints).collect::<Vec<_>>(), "inverseBindMatrices": inverse_bind}],
        "animations": [{"name": "rig", "samplers": samplers, "channels": channels}],
    });
    merge(&mut document, materials);
    let bytes = glb.finish(document)?;
    atomic::write_file_atomic(path, |w| std::io::Write::write_all(w, &bytes).map_err(|e| Error::io(path, e)))
}
