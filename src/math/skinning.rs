//! Skinning: rest positions and per-joint skinning matrices to deformed positions, by linear blend
//! skinning or dual-quaternion skinning (which blends rigid motions without the candy-wrapper
//! collapse of blended matrices).

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::model::{Rig, SkinWeights, SkinningMethod, Transform};

/// Linear blend skinning with per-joint `matrices` (world * bind^-1), overwriting the rest
/// positions in `points` with the skinned ones.
pub fn linear_blend_in_place(points: &mut [[f32; 3]], weights: &SkinWeights, matrices: &[Transform]) {
    // The affine rows of each matrix, so the inner loop is 12 multiply-adds per influence, without
    // the homogeneous divide of `Matrix4::transform_point`.
    let affine: Vec<[[f64; 4]; 3]> = matrices.iter().map(|m| std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))).collect();
    points.par_iter_mut().enumerate().for_each(|(v, p)| {
        let (x, y, z) = (p[0] as f64, p[1] as f64, p[2] as f64);
        let mut out = [0.0f64; 3];
        for (j, w) in weights.of_vertex(v) {
            if w != 0.0 {
                let (a, w) = (&affine[j], w as f64);
                for (o, row) in out.iter_mut().zip(a) {
                    *o += w * (row[0] * x + row[1] * y + row[2] * z + row[3]);
                }
            }
        }
        *p = [out[0] as f32, out[1] as f32, out[2] as f32];
    });
}

/// A rigid transform as a unit dual quaternion (real part: rotation; dual part: half the
/// translation times the rotation). The matrix's rotation block is orthonormalised first.
pub fn dual_quaternion_of(matrix: &Transform) -> (Quaternion<f64>, Quaternion<f64>) {
    let r: Matrix3<f64> = matrix.fixed_view::<3, 3>(0, 0).into_owned();
    let real = UnitQuaternion::from_matrix(&r).into_inner();
    let t = Vector3::new(matrix[(0, 3)], matrix[(1, 3)], matrix[(2, 3)]);
    let dual = Quaternion::from_imag(t) * real * 0.5;
    (real, dual)
}

/// Dual-quaternion skinning with per-joint rigid `matrices` (world * bind^-1): the
/// vertex's weighted dual quaternions are summed (each flipped into the hemisphere of the heaviest
/// influence) and normalised into one rigid motion. Overwrites the rest
/// positions in `points` with the skinned ones.
pub fn dual_quaternion_in_place(points: &mut [[f32; 3]], weights: &SkinWeights, matrices: &[Transform]) {
    let dq: Vec<(Quaternion<f64>, Quaternion<f64>)> = matrices.iter().map(dual_quaternion_of).collect();
    points.par_iter_mut().enumerate().for_each(|(v, point)| {
        let p = Vector3::new(point[0] as f64, point[1] as f64, point[2] as f64);
        let heaviest = weights.of_vertex(v).max_by(|a, b| a.1.total_cmp(&b.1)).map_or(0, |a| a.0);
        let pivot = dq.get(heaviest).map_or(Quaternion::identity(), |q| q.0);
        let mut real = Quaternion::new(0.0, 0.0, 0.0, 0.0);
        let mut dual = Quaternion::new(0.0, 0.0, 0.0, 0.0);
        for (j, w) in weights.of_vertex(v) {
            if w != 0.0 {
                let (r, d) = dq[j];
                let s = if r.dot(&pivot) < 0.0 { -(w as f64) } else { w as f64 };
                real += r * s;
                dual += d * s;
            }
        }
        let norm = real.norm();
        if !(norm > 1e-12) {
            return;
        }
        let (real, dual) = (real / norm, dual / norm);
        let rotation = UnitQuaternion::new_unchecked(real);
        let translation = (dual * real.conjugate()).imag() * 2.0;
        let out = rotation * p + translation;
        *point = [out.x as f32, out.y as f32, out.z as f32];
    });
}

/// Skinning by either method.
pub fn skin(rest: &[[f32; 3]], weights: &SkinWeights, matrices: &[Transform], method: SkinningMethod) -> Vec<[f32; 3]> {
    let mut points = rest.to_vec();
    skin_in_place(&mut points, weights, matrices, method);
    points
}

/// `skin` overwriting the rest positions in `points` with the skinned ones.
pub fn skin_in_place(points: &mut [[f32; 3]], weights: &SkinWeights, matrices: &[Transform], method: SkinningMethod) {
    match method {
        SkinningMethod::Linear => linear_blend_in_place(points, weights, matrices),
        SkinningMethod::DualQuaternion => dual_quaternion_in_place(points, weights, matrices),
    }
}

/// The rig's mesh at frame `f`, by the rig's skinning method.
pub fn skin_frame(rig: &Rig, f: usize) -> Vec<[f32; 3]> {
    skin(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(f), rig.method)
}
