//! The flows a user runs, built from the model, math and formats below them and knowing nothing
//! of the command line: convert (point cache to rig stage), bake (rig stage to point cache), and
//! the pieces they share.

pub mod bake;
pub mod convert;

use std::path::Path;

use crate::error::{Error, Result};
use crate::formats::{self, gltf, Format, ReadOptions};
use crate::math::skinning::skin;
use crate::model::{Rig, Skeleton};

/// A skeleton given by the user, with its bind-pose mesh and weights when the file has them.
pub struct GivenSkeleton {
    pub skeleton: Skeleton,
    pub rig: Option<Rig>,
}

/// Reads a skeleton from a glTF skin (.gltf, .glb), a BVH file, or a rig JSON (the synthetic
/// character's truth.json).
pub fn read_given_skeleton(path: &Path) -> Result<GivenSkeleton> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    match ext.as_str() {
        "bvh" => Ok(GivenSkeleton { skeleton: formats::bvh::read_skeleton(path)?, rig: None }),
        "json" => {
            let rig = formats::rig_json::read(path)?;
            Ok(GivenSkeleton { skeleton: rig.skeleton.clone(), rig: Some(rig) })
        }
        _ if Format::of_path(path).ok() == Some(Format::Gltf) => {
            let read = gltf::read(path, &ReadOptions::default())?;
            let rig = read.truth.ok_or_else(|| Error::usage(format!("{}: the file has no skin to take a skeleton from", path.display())))?;
            Ok(GivenSkeleton { skeleton: rig.skeleton.clone(), rig: Some(rig) })
        }
        _ => Err(Error::usage(format!("{}: a skeleton is read from a glTF skin (.gltf, .glb), a BVH file (.bvh) or a rig JSON (.json)", path.display()))),
    }
}

/// The rig's mesh at its frame `f` with rest-space `offsets` added before skinning, as UsdSkel
/// applies blend shapes (linear or dual-quaternion, by the rig's method).
pub fn skin_with_rest_offsets(rig: &Rig, f: usize, offsets: Option<&[[f32; 3]]>) -> Vec<[f32; 3]> {
    let matrices = rig.skinning_matrices(f);
    match offsets {
        None => skin(&rig.rest_positions, &rig.weights, &matrices, rig.method),
        Some(offsets) => {
            let rest: Vec<[f32; 3]> =
                rig.rest_positions.iter().zip(offsets).map(|(p, o)| [p[0] + o[0], p[1] + o[1], p[2] + o[2]]).collect();
            skin(&rest, &rig.weights, &matrices, rig.method)
        }
    }
}
