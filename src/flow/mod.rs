//! The flows a user runs, built from the model, math and formats below them and knowing nothing
//! of the command line: convert (point cache to rig stage), bake (rig stage to point cache), and
//! the pieces they share.

pub mod bake;
pub mod convert;

use std::path::Path;

use crate::error::{Error, Result};
use crate::formats::{self, gltf, Format, ReadOptions};
use rayon::prelude::*;

use crate::math::skinning::skin_in_place;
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

/// Frame `f` of the rig's mesh, written over `points`, which hold the frame's rest-space offsets
/// (added to the rest mesh before skinning, as UsdSkel applies blend shapes; linear or
/// dual-quaternion by the rig's method).
fn skin_offsets_in_place(rig: &Rig, f: usize, points: &mut [[f32; 3]]) {
    for (p, r) in points.iter_mut().zip(&rig.rest_positions) {
        *p = [p[0] + r[0], p[1] + r[1], p[2] + r[2]];
    }
    skin_in_place(points, &rig.weights, &rig.skinning_matrices(f), rig.method);
}

/// The rig's mesh at its frame `f` with rest-space `offsets` (or none) added before skinning.
pub fn skin_with_rest_offsets(rig: &Rig, f: usize, offsets: Option<&[[f32; 3]]>) -> Vec<[f32; 3]> {
    let mut points = offsets.map_or_else(|| vec![[0.0; 3]; rig.rest_positions.len()], |o| o.to_vec());
    skin_offsets_in_place(rig, f, &mut points);
    points
}

/// Every frame of the rig's mesh, one after the other (`frames x V`), with rest-space offsets
/// (`frames x V`, or none): `skin_with_rest_offsets` for a whole bake, computed in the offsets'
/// own buffer so that no second frame-sized array is allocated.
pub fn skin_all_with_rest_offsets(rig: &Rig, offsets: Option<Vec<[f32; 3]>>) -> Vec<[f32; 3]> {
    let v = rig.rest_positions.len();
    let mut points = offsets.unwrap_or_else(|| vec![[0.0; 3]; v * rig.frame_count()]);
    points.par_chunks_mut(v.max(1)).enumerate().for_each(|(f, frame)| skin_offsets_in_place(rig, f, frame));
    points
}
