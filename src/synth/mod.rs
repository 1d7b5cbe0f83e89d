//! The built-in benchmark character.

use crate::error::Result;
use crate::model::{MeshAnimation, Rig};

#[derive(Debug, Clone)]
pub struct SynthOptions {
    pub frames: usize,
    pub seed: u64,
    pub small: bool,
}

pub struct SynthCharacter {
    pub animation: MeshAnimation,
    pub truth: Rig,
}

pub fn generate(options: &SynthOptions) -> Result<SynthCharacter> {
    let _ = options;
    todo!()
}
