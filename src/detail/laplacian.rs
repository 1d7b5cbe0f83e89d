//! The uniform (graph) Laplacian of a mesh and the differential coordinates it gives:
//! `delta_i = x_i - mean of x_j over i's edge neighbours j` (Lipman et al. 2004, "Differential
//! coordinates for interactive mesh editing").
//!
//! Uniform rather than cotangent weights: the weights depend on the faces alone, so sliver and
//! zero-area triangles (common in caches) cannot make them infinite or negative, and nothing is
//! lost for what the detail needs: a reconstruction from the coordinates inverts `L^T L + eps I`,
//! which is exact for any vector field whatever the weights.

use faer::sparse::{SparseColMat, Triplet};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::model::Topology;
use crate::rig::mesh_graph::vertex_neighbours;

/// `L` as each vertex's edge neighbours (row `i`: 1 at `i`, `-1/deg(i)` at each neighbour).
/// A vertex on no face (degree 0) keeps its own position as its coordinate (row `i`: 1 at `i`),
/// so that its offset is not lost.
#[derive(Debug, Clone, PartialEq)]
pub struct UniformLaplacian {
    pub neighbours: Vec<Vec<u32>>,
}

impl UniformLaplacian {
    /// Inputs: `topology` (checked against `vertex_count`; `context` names the mesh in errors).
    /// Output: the Laplacian of `vertex_count` vertices.
    pub fn new(topology: &Topology, vertex_count: usize, context: &str) -> Result<Self> {
        topology.check(vertex_count, context)?;
        if topology.face_count() == 0 {
            return Err(Error::invalid(context, "the mesh has no faces, so it has no Laplacian"));
        }
        Ok(UniformLaplacian { neighbours: vertex_neighbours(Some(topology), vertex_count) })
    }

    pub fn vertex_count(&self) -> usize {
        self.neighbours.len()
    }

    /// Differential coordinates `L x`. Inputs: `x` (V points). Output: V vectors.
    pub fn apply(&self, x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        self.neighbours
            .par_iter()
            .enumerate()
            .map(|(i, n)| {
                if n.is_empty() {
                    return x[i];
                }
                let sum: Vector3<f64> = n.iter().map(|&j| x[j as usize]).sum();
                x[i] - sum / n.len() as f64
            })
            .collect()
    }

    /// `L^T d`. Inputs: `d` (V vectors). Output: V vectors. Edges are symmetric, so column `i` of
    /// `L` holds 1 at `i` and `-1/deg(j)` at each neighbour `j`.
    pub fn apply_transpose(&self, d: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        self.neighbours
            .par_iter()
            .enumerate()
            .map(|(i, n)| d[i] - n.iter().map(|&j| d[j as usize] / self.neighbours[j as usize].len() as f64).sum::<Vector3<f64>>())
            .collect()
    }

    /// The lower triangle of `L^T L + eps I` (V x V, sparse), for a Cholesky factorisation.
    pub fn normal_matrix(&self, eps: f64) -> Result<SparseColMat<usize, f64>> {
        let v = self.vertex_count();
        let mut entries = Vec::new();
        // (L^T L)_jk = sum over rows i of L_ij L_ik: each row adds the products of its entries.
        for (i, n) in self.neighbours.iter().enumerate() {
            let off = if n.is_empty() { 0.0 } else { -1.0 / n.len() as f64 };
            let row: Vec<(usize, f64)> = std::iter::once((i, 1.0)).chain(n.iter().map(|&j| (j as usize, off))).collect();
            for &(j, a) in &row {
                for &(k, b) in &row {
                    if j >= k {
                        entries.push(Triplet::new(j, k, a * b));
                    }
                }
            }
        }
        entries.extend((0..v).map(|i| Triplet::new(i, i, eps)));
        SparseColMat::try_new_from_triplets(v, v, &entries).map_err(|e| Error::invalid("mesh Laplacian", format!("cannot assemble L^T L: {e:?}")))
    }
}
