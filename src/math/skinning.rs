//! Skinning: rest positions and per-joint skinning matrices to deformed positions.

use rayon::prelude::*;

use crate::model::{Rig, SkinWeights, Transform};

/// Linear blend skinning of `rest` with per-joint `matrices` (world * bind^-1).
pub fn linear_blend(rest: &[[f32; 3]], weights: &SkinWeights, matrices: &[Transform]) -> Vec<[f32; 3]> {
    rest.par_iter()
        .enumerate()
        .map(|(v, p)| {
            let p = nalgebra::Point3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let mut out = nalgebra::Vector3::zeros();
            for (j, w) in weights.of_vertex(v) {
                if w != 0.0 {
                    out += (matrices[j].transform_point(&p).coords) * w as f64;
                }
            }
            [out.x as f32, out.y as f32, out.z as f32]
        })
        .collect()
}

/// The rig's mesh at frame `f` by linear blend skinning.
pub fn skin_frame(rig: &Rig, f: usize) -> Vec<[f32; 3]> {
    linear_blend(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(f))
}
