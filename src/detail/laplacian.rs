//! The uniform (graph) Laplacian of a mesh, `L = D - A` over its edges, and the differential
//! coordinates it gives: `delta_i = sum over i's edge neighbours j of (x_i - x_j)`, the umbrella
//! operator of Lipman et al. 2004 ("Differential coordinates for interactive mesh editing") times
//! the vertex's valence.
//!
//! Uniform rather than cotangent weights: the weights depend on the faces alone, so sliver and
//! zero-area triangles (common in caches) cannot make them infinite or negative, and nothing is
//! lost for what the detail needs: a reconstruction from the coordinates inverts `L^T L + eps I`,
//! which is exact for any vector field whatever the weights. Unnormalised (not `I - D^-1 A`), so
//! that `L` is symmetric and `1^T L = 0` on each connected piece: the coordinates then hold
//! nothing of a piece's mean, which `detail::differential` carries beside them.

use faer::sparse::{SparseColMat, Triplet};
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::model::Topology;
use crate::rig::mesh_graph::vertex_neighbours;

/// `L` as each vertex's edge neighbours (row `i`: `deg(i)` at `i`, -1 at each neighbour; a
/// vertex on no face has a zero row).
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

    /// Differential coordinates `L x` (also `L^T x`: `L` is symmetric). Inputs: `x` (V points).
    /// Output: V vectors.
    pub fn apply(&self, x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        self.neighbours.par_iter().enumerate().map(|(i, n)| n.iter().map(|&j| x[i] - x[j as usize]).sum()).collect()
    }

    /// The lower triangle of `L^T L + eps I` (V x V, sparse), for a Cholesky factorisation.
    pub fn normal_matrix(&self, eps: f64) -> Result<SparseColMat<usize, f64>> {
        let v = self.vertex_count();
        let mut entries = Vec::new();
        // (L^T L)_jk = sum over rows i of L_ij L_ik: each row adds the products of its entries.
        for (i, n) in self.neighbours.iter().enumerate() {
            let row: Vec<(usize, f64)> = std::iter::once((i, n.len() as f64)).chain(n.iter().map(|&j| (j as usize, -1.0))).collect();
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
