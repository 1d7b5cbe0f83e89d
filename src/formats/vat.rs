//! Vertex animation textures: per-frame positions and normals packed into float32 EXR images, with a
//! JSON sidecar saying how a game engine unpacks them.
//!
//! Layout: texel (x, y) of frame f holds vertex v = (y - f * rows_per_frame) * width + x, with
//! x = v % width; RGB = XYZ, absolute object-space values. `OUT.exr` holds positions,
//! `OUT.normals.exr` normals (when the mesh has faces), `OUT.json` the sidecar.

use std::path::{Path, PathBuf};

use exr::prelude::{Image, SpecificChannels, Vec2, WritableImage};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::formats::atomic;
use crate::math::normals::vertex_normals;
use crate::model::MeshAnimation;

/// Widest texture written; wider meshes wrap onto several rows per frame.
pub const MAX_WIDTH: usize = 4096;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VatSidecar {
    pub format: String,
    pub version: u32,
    pub vertex_count: usize,
    pub frame_count: usize,
    pub fps: f64,
    pub start_frame: f64,
    pub width: usize,
    pub height: usize,
    pub rows_per_frame: usize,
    pub position_texture: String,
    pub normal_texture: Option<String>,
    /// "absolute": texels are object-space positions, not offsets from the rest mesh.
    pub position_encoding: String,
    pub bounds_min: [f32; 3],
    pub bounds_max: [f32; 3],
    pub lookup: String,
}

/// The paths written for `out` (positions EXR, normals EXR, sidecar JSON).
pub fn output_paths(out: &Path) -> (PathBuf, PathBuf, PathBuf) {
    (out.to_path_buf(), out.with_extension("normals.exr"), out.with_extension("json"))
}

fn encode_exr(path: &Path, values: &[[f32; 3]], width: usize, height: usize, rows_per_frame: usize, vertex_count: usize) -> Result<Vec<u8>> {
    let channels = SpecificChannels::rgb(|Vec2(x, y): Vec2<usize>| {
        let frame = y / rows_per_frame;
        let v = (y % rows_per_frame) * width + x;
        if v < vertex_count {
            let p = values[frame * vertex_count + v];
            (p[0], p[1], p[2])
        } else {
            (0.0f32, 0.0f32, 0.0f32)
        }
    });
    let image = Image::from_channels((width, height), channels);
    let mut bytes = std::io::Cursor::new(Vec::new());
    image.write().to_buffered(&mut bytes).map_err(|e| Error::format(path, None, format!("cannot encode EXR: {e}")))?;
    Ok(bytes.into_inner())
}

/// Writes the animation as vertex animation textures at `out` (an .exr path) plus its sidecar.
pub fn write(anim: &MeshAnimation, out: &Path) -> Result<()> {
    let vertex_count = anim.vertex_count;
    let frames = anim.frame_count();
    let width = vertex_count.min(MAX_WIDTH);
    let rows_per_frame = vertex_count.div_ceil(width);
    let height = rows_per_frame * frames;
    let (positions_path, normals_path, sidecar_path) = output_paths(out);
    let normals: Option<Vec<[f32; 3]>> = anim
        .topology
        .as_ref()
        .map(|topology| anim.frames().flat_map(|frame| vertex_normals(frame, topology)).collect());
    let (min, max) = anim.bounds();
    let name = |p: &Path| p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let sidecar = VatSidecar {
        format: "skelcache-vat".into(),
        version: 1,
        vertex_count,
        frame_count: frames,
        fps: anim.fps,
        start_frame: anim.start_frame,
        width,
        height,
        rows_per_frame,
        position_texture: name(&positions_path),
        normal_texture: normals.as_ref().map(|_| name(&normals_path)),
        position_encoding: "absolute".into(),
        bounds_min: min,
        bounds_max: max,
        lookup: "vertex v at frame f: texel (v % width, f * rows_per_frame + v / width), RGB = XYZ".into(),
    };
    let json = serde_json::to_vec_pretty(&sidecar).map_err(|e| Error::usage(format!("cannot encode VAT sidecar: {e}")))?;
    let mut files = vec![(positions_path.clone(), encode_exr(&positions_path, &anim.positions, width, height, rows_per_frame, vertex_count)?)];
    if let Some(normals) = &normals {
        files.push((normals_path.clone(), encode_exr(&normals_path, normals, width, height, rows_per_frame, vertex_count)?));
    }
    files.push((sidecar_path, json));
    atomic::write_files_atomic(&files)
}
