//! Rig JSON: a ground-truth or solved rig as one JSON document, for tests and tools.
//!
//! ```text
//! { "format": "skelcache.rig", "version": 1, "method": "Linear",
//!   "joints": [ { "name": "pelvis", "parent": null, "bind": [16 numbers] }, ... ],
//!   "influences": 4, "joint_indices": [V * influences], "weights": [V * influences],
//!   "rest_positions": [[x, y, z], ...],
//!   "joint_world": [ [ [16 numbers] per joint ] per frame ] }
//! ```
//! Matrices are row-major with column vectors (translation in elements 3, 7 and 11), world space.

use std::io::Write;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::formats::atomic::write_file_atomic;
use crate::model::{Rig, Skeleton, SkinWeights, SkinningMethod, Transform};

pub const FORMAT_TAG: &str = "skelcache.rig";
pub const VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct JointEntry {
    name: String,
    parent: Option<usize>,
    bind: Vec<f64>,
}

#[derive(Serialize, Deserialize)]
struct RigFile {
    format: String,
    version: u32,
    method: SkinningMethod,
    joints: Vec<JointEntry>,
    influences: usize,
    joint_indices: Vec<u32>,
    weights: Vec<f32>,
    rest_positions: Vec<[f32; 3]>,
    joint_world: Vec<Vec<Vec<f64>>>,
}

fn to_row_major(m: &Transform) -> Vec<f64> {
    (0..16).map(|k| m[(k / 4, k % 4)]).collect()
}

fn from_row_major(values: &[f64]) -> Transform {
    Transform::from_fn(|r, c| values[r * 4 + c])
}

/// Writes `rig` to `path` atomically. Refuses rigs that are inconsistent or hold non-finite numbers
/// (JSON cannot carry them).
pub fn write(rig: &Rig, path: &Path) -> Result<()> {
    check(rig).map_err(|message| Error::invalid(path.display().to_string(), message))?;
    let joints = rig.skeleton.joint_count();
    let file = RigFile {
        format: FORMAT_TAG.into(),
        version: VERSION,
        method: rig.method,
        joints: (0..joints)
            .map(|j| JointEntry {
                name: rig.skeleton.joint_names[j].clone(),
                parent: rig.skeleton.parents[j],
                bind: to_row_major(&rig.skeleton.bind_transforms[j]),
            })
            .collect(),
        influences: rig.weights.influences,
        joint_indices: rig.weights.joint_indices.clone(),
        weights: rig.weights.weights.clone(),
        rest_positions: rig.rest_positions.clone(),
        joint_world: (0..rig.frame_count()).map(|f| rig.joint_world_of_frame(f).iter().map(to_row_major).collect()).collect(),
    };
    let text = serde_json::to_string(&file).map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))?;
    write_file_atomic(path, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(path, e)))
}

/// Reads a rig written by `write`, checking every size, index and number.
pub fn read(path: &Path) -> Result<Rig> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let file: RigFile = serde_json::from_str(&text).map_err(|e| {
        let offset = byte_offset(&text, e.line(), e.column());
        Error::format(path, Some(offset), format!("not a rig JSON file: {e}"))
    })?;
    let bad = |message: String| Error::format(path, None, message);
    if file.format != FORMAT_TAG {
        return Err(bad(format!("\"format\" is {:?}, expected {FORMAT_TAG:?}", file.format)));
    }
    if file.version != VERSION {
        return Err(bad(format!("version {} is not supported (this build reads version {VERSION})", file.version)));
    }
    for (j, joint) in file.joints.iter().enumerate() {
        if joint.bind.len() != 16 {
            return Err(bad(format!("joint {j} ({}) has a bind matrix of {} numbers, expected 16", joint.name, joint.bind.len())));
        }
    }
    let joints = file.joints.len();
    let mut joint_world = Vec::with_capacity(file.joint_world.len() * joints);
    for (f, frame) in file.joint_world.iter().enumerate() {
        if frame.len() != joints {
            return Err(bad(format!("frame {f} has {} joint transforms but the skeleton has {joints} joints", frame.len())));
        }
        for (j, m) in frame.iter().enumerate() {
            if m.len() != 16 {
                return Err(bad(format!("frame {f}, joint {j}: a matrix of {} numbers, expected 16", m.len())));
            }
            joint_world.push(from_row_major(m));
        }
    }
    let rig = Rig {
        skeleton: Skeleton {
            joint_names: file.joints.iter().map(|j| j.name.clone()).collect(),
            parents: file.joints.iter().map(|j| j.parent).collect(),
            bind_transforms: file.joints.iter().map(|j| from_row_major(&j.bind)).collect(),
        },
        weights: SkinWeights { influences: file.influences, joint_indices: file.joint_indices, weights: file.weights },
        rest_positions: file.rest_positions,
        joint_world,
        method: file.method,
    };
    check(&rig).map_err(bad)?;
    Ok(rig)
}

/// Everything a consumer of a rig relies on, as a message naming the joint, vertex or frame.
fn check(rig: &Rig) -> std::result::Result<(), String> {
    let s = &rig.skeleton;
    let joints = s.joint_count();
    if joints == 0 {
        return Err("the rig has no joints".into());
    }
    if s.parents.len() != joints || s.bind_transforms.len() != joints {
        return Err("joint names, parents and bind transforms differ in length".into());
    }
    for (j, p) in s.parents.iter().enumerate() {
        if let Some(p) = p {
            if *p >= j {
                return Err(format!("joint {j} ({}) has parent {p}, which does not come before it", s.joint_names[j]));
            }
        }
    }
    for (j, m) in s.bind_transforms.iter().enumerate() {
        if !m.iter().all(|x| x.is_finite()) || m.determinant().abs() < 1e-12 {
            return Err(format!("joint {j} ({}) has a non-finite or singular bind transform", s.joint_names[j]));
        }
    }
    let w = &rig.weights;
    let vertices = rig.rest_positions.len();
    if w.influences == 0 {
        return Err("\"influences\" is 0".into());
    }
    if w.weights.len() != vertices * w.influences || w.joint_indices.len() != vertices * w.influences {
        return Err(format!(
            "{} weights and {} joint indices for {vertices} vertices with {} influences each (expected {})",
            w.weights.len(),
            w.joint_indices.len(),
            w.influences,
            vertices * w.influences
        ));
    }
    for v in 0..vertices {
        if !rig.rest_positions[v].iter().all(|x| x.is_finite()) {
            return Err(format!("vertex {v} has a non-finite rest position"));
        }
        for (k, (j, x)) in w.of_vertex(v).enumerate() {
            if j >= joints {
                return Err(format!("vertex {v}, influence {k} names joint {j} but there are {joints} joints"));
            }
            if !(x.is_finite() && x >= 0.0) {
                return Err(format!("vertex {v}, influence {k} has weight {x} (weights must be finite and non-negative)"));
            }
        }
    }
    if rig.joint_world.len() % joints != 0 {
        return Err(format!("{} joint transforms is not a whole number of frames of {joints} joints", rig.joint_world.len()));
    }
    if let Some(i) = rig.joint_world.iter().position(|m| !m.iter().all(|x| x.is_finite())) {
        return Err(format!("frame {}, joint {} has a non-finite transform", i / joints, i % joints));
    }
    Ok(())
}

/// Byte offset of a 1-based (line, column) position in `text`.
fn byte_offset(text: &str, line: usize, column: usize) -> u64 {
    let before: usize = text.split_inclusive('\n').take(line.saturating_sub(1)).map(str::len).sum();
    (before + column.saturating_sub(1)) as u64
}
