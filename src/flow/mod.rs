//! The flows a user runs, built from the model, math, rig, detail and formats below them and
//! knowing nothing of the command line: each takes a typed request and returns a typed report
//! (serialised as it is by `--json` and handed to Python as a dict). convert (point cache to rig
//! stage), evaluate (fit and measure, on held-out frames too), bake (rig stage to point cache),
//! resolve (the detail weights of an edit as a layer), fit-pose (a new performance onto the rig),
//! and the pieces they share.

pub mod bake;
pub mod convert;
pub mod evaluate;
pub mod fit_pose;
pub mod joints;
pub mod report;
pub mod resolve;

use std::path::{Path, PathBuf};

use crate::detail::differential::{DifferentialSpace, DIF_REGULARISATION};
use crate::error::{Error, Result};
use crate::formats::{self, gltf, Format, ReadOptions};
use crate::math::skinning::{skin_with_offsets, ResidualSpace};
use crate::model::{MeshAnimation, Rig, Skeleton};

/// A point cache on disk and how to read it.
#[derive(Debug, Clone, Default)]
pub struct InputSpec {
    pub path: PathBuf,
    pub read: ReadOptions,
}

impl InputSpec {
    /// The files this input reads (the cache, and its topology mesh when given).
    pub fn files(&self) -> Vec<&Path> {
        std::iter::once(self.path.as_path()).chain(self.read.topology.as_deref()).collect()
    }
}

/// Refuses to write `output` over any file the command reads: each of `inputs`, and for a USD
/// layer every file its stage composes (sublayers, references, payloads), so that an edit layer
/// over `rig.usda` cannot be baked onto `rig.usda`.
pub fn refuse_overwriting_inputs(output: &Path, inputs: &[&Path]) -> Result<()> {
    let mut files: Vec<PathBuf> = inputs.iter().map(|p| p.to_path_buf()).collect();
    for input in inputs.iter().filter(|p| formats::is_usd_layer(p)) {
        // Without the bridge no USD is read, and the read says so.
        if let Ok(bridge) = crate::formats::bridge::get("reading USD") {
            files.extend(bridge.composed_files(input)?);
        }
    }
    crate::formats::atomic::refuse_overwriting_input(output, &files)
}

/// A skeleton given by the user, with its bind-pose mesh and weights when the file has them.
pub struct GivenSkeleton {
    pub skeleton: Skeleton,
    pub rig: Option<Rig>,
}

/// Reads a skeleton from a glTF skin (.gltf, .glb), a BVH file, or a rig JSON (the synthetic
/// character's truth.json).
pub fn read_given_skeleton(path: &Path) -> Result<GivenSkeleton> {
    let given = read_skeleton_file(path)?;
    // Whatever the format: a skeleton beyond the joint count or depth the fit and the stage can
    // hold is refused before any of it is solved for.
    given.skeleton.check_size(&path.display().to_string())?;
    Ok(given)
}

fn read_skeleton_file(path: &Path) -> Result<GivenSkeleton> {
    let ext = crate::formats::extension(path);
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

/// A copy of `anim` whose `frames` are the rig's skinning plus detail offsets, in `space`, of
/// frame after frame (`frames x V`, or none: skinning alone). DIF offsets are reconstructed with
/// `anim`'s faces (an error naming it when it has none), the system factored once for all frames.
pub fn skinned_copy(anim: &MeshAnimation, rig: &Rig, frames: &[usize], offsets: Option<&[[f32; 3]]>, space: ResidualSpace) -> Result<MeshAnimation> {
    let v = anim.vertex_count;
    let dif = match (offsets, space) {
        (Some(_), ResidualSpace::Dif) => Some(DifferentialSpace::of_animation(anim)?.reconstruction(DIF_REGULARISATION)?),
        _ => None,
    };
    let mut out = anim.clone();
    for (i, &f) in frames.iter().enumerate() {
        let frame_offsets = offsets.map(|o| &o[i * v..(i + 1) * v]);
        let mesh = match (&dif, frame_offsets) {
            (Some(dif), Some(o)) => dif.reconstruct(rig, f, o),
            // Skinning alone is the same in every space.
            (_, None) => skin_with_offsets(rig, f, None, ResidualSpace::Rest),
            (None, Some(o)) => skin_with_offsets(rig, f, Some(o), space),
        };
        out.frame_mut(f).copy_from_slice(&mesh);
    }
    Ok(out)
}
