//! A skinned rig: skeleton, sparse weights, rest mesh and per-frame joint motion. The same type
//! holds a ground truth (a glTF skin, the synthetic character) and a rig solved from a point cache.

use nalgebra::Matrix4;

use crate::error::{Error, Result};

pub type Transform = Matrix4<f64>;

/// Most joints a given skeleton may have: five times the largest production rigs (film characters
/// with their faces, 1,000-2,000 joints). The fit's time and memory are linear in the joints, but
/// the rig's joint motion alone is 128 bytes a joint a frame: 0.5 GB at this many joints and 400
/// frames, before the stage's copy of it.
pub const MAX_JOINTS: usize = 10_000;

/// Most joints on one root-to-leaf chain of a given skeleton. UsdSkel names every joint by its
/// path from the root, so a chain of depth d spells d^2 / 2 names: 500,000 at this depth, 5
/// billion for a BVH of 100,000 nested joints. Ropes and tails of a few hundred segments fit.
pub const MAX_JOINT_DEPTH: usize = 1_000;

#[derive(Debug, Clone, PartialEq)]
pub struct Skeleton {
    pub joint_names: Vec<String>,
    /// Parent of each joint; joints are ordered so that a parent comes before its children.
    pub parents: Vec<Option<usize>>,
    /// World-space transform of each joint in the bind pose (the inverse of glTF's inverse bind matrix).
    pub bind_transforms: Vec<Transform>,
}

impl Skeleton {
    pub fn joint_count(&self) -> usize {
        self.joint_names.len()
    }

    /// Number of joints on the longest root-to-leaf path (a lone root has depth 1).
    pub fn depth(&self) -> usize {
        self.joint_depths().into_iter().max().unwrap_or(0)
    }

    /// Each joint's depth: 1 for a root, its parent's plus one below it.
    pub fn joint_depths(&self) -> Vec<usize> {
        let mut depth = vec![0usize; self.parents.len()];
        for j in 0..self.parents.len() {
            depth[j] = self.parents[j].map_or(1, |p| depth[p] + 1);
        }
        depth
    }

    /// The ordering invariant (`check`), then the joint count and depth within `MAX_JOINTS` and
    /// `MAX_JOINT_DEPTH`; `source` (the file it came from) names it in the error.
    pub fn check_size(&self, source: &str) -> Result<()> {
        self.check().map_err(|e| Error::invalid(source, e.to_string()))?;
        let (joints, depth) = (self.joint_count(), self.depth());
        if joints > MAX_JOINTS {
            return Err(Error::invalid(source, format!("the skeleton has {joints} joints; at most {MAX_JOINTS} are supported")));
        }
        if depth > MAX_JOINT_DEPTH {
            return Err(Error::invalid(
                source,
                format!("the skeleton nests {depth} joints deep ({joints} joints); at most {MAX_JOINT_DEPTH} levels are supported"),
            ));
        }
        Ok(())
    }

    /// Checks the ordering invariant (parents before children) and the sizes.
    pub fn check(&self) -> Result<()> {
        let n = self.joint_names.len();
        if self.parents.len() != n || self.bind_transforms.len() != n {
            return Err(Error::invalid("skeleton", "joint names, parents and bind transforms differ in length"));
        }
        for (j, p) in self.parents.iter().enumerate() {
            if let Some(p) = p {
                if *p >= j {
                    return Err(Error::invalid(
                        "skeleton",
                        format!("joint {} has parent {p}, which does not come before it", self.joint_names[j]),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// At most `influences` (joint, weight) pairs per vertex, stored densely: entry `v * influences + k`.
/// Unused slots have weight 0 (and joint 0).
#[derive(Debug, Clone, PartialEq)]
pub struct SkinWeights {
    pub influences: usize,
    pub joint_indices: Vec<u32>,
    pub weights: Vec<f32>,
}

impl SkinWeights {
    pub fn vertex_count(&self) -> usize {
        if self.influences == 0 {
            0
        } else {
            self.weights.len() / self.influences
        }
    }

    /// The (joint, weight) pairs of vertex `v`, zero weights included.
    pub fn of_vertex(&self, v: usize) -> impl Iterator<Item = (usize, f32)> + Clone + '_ {
        let k = self.influences;
        self.joint_indices[v * k..(v + 1) * k].iter().zip(&self.weights[v * k..(v + 1) * k]).map(|(&j, &w)| (j as usize, w))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum SkinningMethod {
    #[default]
    Linear,
    DualQuaternion,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    pub skeleton: Skeleton,
    pub weights: SkinWeights,
    /// The mesh in the bind pose, in the same space as the bind transforms.
    pub rest_positions: Vec<[f32; 3]>,
    /// World-space joint transforms per frame: entry `f * joint_count + j`.
    pub joint_world: Vec<Transform>,
    pub method: SkinningMethod,
}

impl Rig {
    pub fn frame_count(&self) -> usize {
        let j = self.skeleton.joint_count();
        if j == 0 {
            0
        } else {
            self.joint_world.len() / j
        }
    }

    pub fn joint_world_of_frame(&self, f: usize) -> &[Transform] {
        let j = self.skeleton.joint_count();
        &self.joint_world[f * j..(f + 1) * j]
    }

    /// Per-joint skinning matrices of frame `f`: world(f) * bind^-1.
    pub fn skinning_matrices(&self, f: usize) -> Vec<Transform> {
        self.joint_world_of_frame(f)
            .iter()
            .zip(&self.skeleton.bind_transforms)
            .map(|(world, bind)| world * bind.try_inverse().unwrap_or_else(Transform::identity))
            .collect()
    }

    /// Local transform of each joint (relative to its parent; world for roots) at frame `f`.
    pub fn joint_local_of_frame(&self, f: usize) -> Vec<Transform> {
        let world = self.joint_world_of_frame(f);
        self.skeleton
            .parents
            .iter()
            .enumerate()
            .map(|(j, p)| match p {
                Some(p) => world[*p].try_inverse().unwrap_or_else(Transform::identity) * world[j],
                None => world[j],
            })
            .collect()
    }
}
