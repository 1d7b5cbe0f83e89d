//! OBJ sequences: one Wavefront OBJ per frame, in a folder or matched by a glob.

use std::path::Path;

use crate::error::Result;
use crate::model::{MeshAnimation, Topology};

/// Reads the frames of a folder or glob, sorted by the number in the file name.
pub fn read_sequence(path: &Path) -> Result<MeshAnimation> {
    let _ = path;
    todo!()
}

/// Reads one OBJ file: positions and faces.
pub fn read_mesh(path: &Path) -> Result<(Vec<[f32; 3]>, Topology)> {
    let _ = path;
    todo!()
}

/// Writes one OBJ per frame into the folder `path`.
pub fn write_sequence(anim: &MeshAnimation, path: &Path) -> Result<()> {
    let _ = (anim, path);
    todo!()
}
