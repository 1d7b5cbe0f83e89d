//! Rig extraction (the coarse half, MCA_C): bones found from the motion, a joint hierarchy, sparse
//! skin weights and skeleton-constrained per-frame joint motion (docs/DESIGN.md, "Rig fit").
//!
//! One file per concept: `rigid` (weighted Kabsch), `mesh_graph` (vertex neighbours), `cluster`
//! (motion segmentation), `weights` (sparse convex skin weights), `hierarchy` (bone tree and joint
//! pivots), `pose` (skeleton-constrained motion per frame; `sparse_block` eliminates its normal equations), `translation` (joints whose length may vary) and `fit` (the modes that tie them together).

pub mod cluster;
pub mod fit;
pub mod hierarchy;
pub mod mesh_graph;
pub mod pose;
pub mod rigid;
pub mod sparse_block;
pub mod translation;
pub mod weights;

pub use fit::{fit_rig, solve_motion, BoneCountFit, FitOptions, RigFit, SkeletonSource};

use std::ops::Range;

use faer::Mat;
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

/// Vertices whose frames one matrix product takes at a time (the weight and pose solves' sums
/// over frames and vertices): 256 vertices of 2,000 frames are 12 MB of f64 positions.
pub const VERTEX_CHUNK: usize = 256;

/// The positions of `vertices` in every frame as f64, one row per vertex and one column per
/// frame coordinate (3 f + axis): `vertices.len() x 3F`. Each column is filled from one frame's
/// contiguous run of positions.
pub fn chunk_positions(frames: &[&[[f32; 3]]], vertices: Range<usize>) -> Mat<f64> {
    let mut positions = Mat::<f64>::zeros(vertices.len(), 3 * frames.len());
    for (f, frame) in frames.iter().enumerate() {
        for axis in 0..3 {
            let column = positions.col_mut(3 * f + axis).try_as_col_major_mut().expect("a Mat's columns are contiguous").as_slice_mut();
            column.iter_mut().zip(&frame[vertices.clone()]).for_each(|(x, p)| *x = p[axis] as f64);
        }
    }
    positions
}

/// A stored position as an f64 vector.
#[inline]
pub fn point(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}
