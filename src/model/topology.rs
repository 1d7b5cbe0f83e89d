//! Polygon topology as USD stores it: a count per face and a flat list of vertex indices.
//! Quads and n-gons are kept for output; solvers that need triangles ask for a fan triangulation.

use crate::error::{Error, Result};

#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Topology {
    /// Number of vertices of each face (3 for a triangle, 4 for a quad, ...).
    pub face_vertex_counts: Vec<u32>,
    /// Vertex indices of all faces, face after face.
    pub face_vertex_indices: Vec<u32>,
}

impl Topology {
    pub fn from_triangles(triangles: &[[u32; 3]]) -> Self {
        Topology {
            face_vertex_counts: vec![3; triangles.len()],
            face_vertex_indices: triangles.iter().flatten().copied().collect(),
        }
    }

    pub fn face_count(&self) -> usize {
        self.face_vertex_counts.len()
    }

    /// The faces as slices of vertex indices, in order.
    pub fn faces(&self) -> impl Iterator<Item = &[u32]> {
        let mut start = 0usize;
        self.face_vertex_counts.iter().map(move |&n| {
            let face = &self.face_vertex_indices[start..start + n as usize];
            start += n as usize;
            face
        })
    }

    /// Fan triangulation of every face (exact for convex polygons, which is what caches hold).
    pub fn triangles(&self) -> Vec<[u32; 3]> {
        let mut triangles = Vec::with_capacity(self.face_vertex_indices.len());
        for face in self.faces() {
            for k in 1..face.len().saturating_sub(1) {
                triangles.push([face[0], face[k], face[k + 1]]);
            }
        }
        triangles
    }

    /// Unique undirected edges (i < j), sorted.
    pub fn edges(&self) -> Vec<[u32; 2]> {
        let mut edges = Vec::with_capacity(self.face_vertex_indices.len());
        for face in self.faces() {
            for k in 0..face.len() {
                let (a, b) = (face[k], face[(k + 1) % face.len()]);
                edges.push(if a < b { [a, b] } else { [b, a] });
            }
        }
        edges.sort_unstable();
        edges.dedup();
        edges
    }

    /// The topology with every index shifted by `offset` (to concatenate meshes).
    pub fn offset(&self, offset: u32) -> Topology {
        Topology {
            face_vertex_counts: self.face_vertex_counts.clone(),
            face_vertex_indices: self.face_vertex_indices.iter().map(|i| i + offset).collect(),
        }
    }

    pub fn append(&mut self, other: &Topology) {
        self.face_vertex_counts.extend_from_slice(&other.face_vertex_counts);
        self.face_vertex_indices.extend_from_slice(&other.face_vertex_indices);
    }

    /// Checks that counts and indices agree and every index names one of `vertex_count` vertices.
    pub fn check(&self, vertex_count: usize, context: &str) -> Result<()> {
        let total: usize = self.face_vertex_counts.iter().map(|&n| n as usize).sum();
        if total != self.face_vertex_indices.len() {
            return Err(Error::invalid(
                context,
                format!(
                    "face vertex counts add up to {total} but there are {} face vertex indices",
                    self.face_vertex_indices.len()
                ),
            ));
        }
        for (face, &n) in self.face_vertex_counts.iter().enumerate() {
            if n < 3 {
                return Err(Error::invalid(context, format!("face {face} has {n} vertices (a face needs at least 3)")));
            }
        }
        if let Some((k, &i)) = self.face_vertex_indices.iter().enumerate().find(|(_, &i)| i as usize >= vertex_count) {
            return Err(Error::invalid(
                context,
                format!("face vertex index {k} refers to vertex {i}, but the mesh has {vertex_count} vertices"),
            ));
        }
        Ok(())
    }
}
