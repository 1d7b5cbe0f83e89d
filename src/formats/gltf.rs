//! glTF 2.0 (.gltf, .glb): skinned and morph-target animations evaluated into a point cache.

use std::path::Path;

use crate::error::Result;
use crate::formats::ReadOptions;
use crate::model::{MeshAnimation, Rig};

/// One animation clip of the file.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GltfClip {
    pub name: String,
    /// Seconds from the first to the last key.
    pub duration: f64,
}

/// What reading a glTF file gives: the evaluated point cache and, for a skinned mesh, its skin as
/// ground truth (joint names and hierarchy, bind transforms, weights, per-frame joint transforms).
#[derive(Debug, Clone)]
pub struct GltfRead {
    pub animation: MeshAnimation,
    pub clips: Vec<GltfClip>,
    /// Name of the clip that was evaluated.
    pub clip: String,
    pub truth: Option<Rig>,
}

pub fn read(path: &Path, options: &ReadOptions) -> Result<GltfRead> {
    let _ = (path, options);
    todo!("glTF reader")
}
