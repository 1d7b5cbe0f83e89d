//! Rig extraction (the coarse half, MCA_C): bones found from the motion, a joint hierarchy, sparse
//! skin weights and skeleton-constrained per-frame joint motion (docs/DESIGN.md, "Rig fit").
//!
//! One file per concept: `rigid` (weighted Kabsch), `mesh_graph` (vertex neighbours), `cluster`
//! (motion segmentation), `weights` (sparse convex skin weights), `hierarchy` (bone tree and joint
//! pivots), `pose` (skeleton-constrained motion per frame), `translation` (joints whose length may vary) and `fit` (the modes that tie them together).

pub mod cluster;
pub mod fit;
pub mod hierarchy;
pub mod mesh_graph;
pub mod pose;
pub mod rigid;
pub mod translation;
pub mod weights;

pub use fit::{fit_rig, solve_motion, FitOptions, RigFit, SkeletonSource};

use nalgebra::Vector3;

/// The data every solver works on: rest (bind-pose) positions and the target frames.
pub struct Samples<'a> {
    pub rest: Vec<Vector3<f64>>,
    pub frames: Vec<&'a [[f32; 3]]>,
}

impl Samples<'_> {
    pub fn vertex_count(&self) -> usize {
        self.rest.len()
    }
}

/// A stored position as an f64 vector.
#[inline]
pub fn point(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}
