//! pc2 point caches.

use std::path::Path;

use crate::error::Result;
use crate::model::MeshAnimation;

pub fn read(path: &Path, topology: Option<&Path>) -> Result<MeshAnimation> {
    let _ = (path, topology);
    todo!()
}

pub fn write(anim: &MeshAnimation, path: &Path) -> Result<()> {
    let _ = (anim, path);
    todo!()
}
