//! Vertex normals of a triangulated surface.

use crate::model::Topology;

/// Area-weighted vertex normals (unit length; zero for vertices on no face or on degenerate faces only).
pub fn vertex_normals(positions: &[[f32; 3]], topology: &Topology) -> Vec<[f32; 3]> {
    let mut sums = vec![[0.0f64; 3]; positions.len()];
    for [a, b, c] in topology.triangles() {
        let (pa, pb, pc) = (positions[a as usize], positions[b as usize], positions[c as usize]);
        let u = [(pb[0] - pa[0]) as f64, (pb[1] - pa[1]) as f64, (pb[2] - pa[2]) as f64];
        let v = [(pc[0] - pa[0]) as f64, (pc[1] - pa[1]) as f64, (pc[2] - pa[2]) as f64];
        // The cross product's length is twice the triangle's area: the weighting we want.
        let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
        for i in [a, b, c] {
            for k in 0..3 {
                sums[i as usize][k] += n[k];
            }
        }
    }
    sums.into_iter()
        .map(|n| {
            let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
            if len > 0.0 {
                [(n[0] / len) as f32, (n[1] / len) as f32, (n[2] / len) as f32]
            } else {
                [0.0; 3]
            }
        })
        .collect()
}
