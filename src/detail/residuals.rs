//! Residuals: the input minus what skinning reproduces. In rest space (default) the offset r of a
//! vertex solves T (p + r) = x for the transform T that skinning applies to it
//! (`math::skinning::VertexTransform`: the blended matrix under linear blend skinning, the blended
//! rigid motion under dual-quaternion skinning), so that skinning the rest mesh plus the offset
//! gives the input back exactly, by either method, and the detail turns with the character (a
//! native UsdSkel blend shape). Where a linear blend collapses (a singular value below 0.2 of the
//! largest, `rest_offset`) the inverse is capped there, so the input comes back only in part. In world space (the paper's choice) r = x - T p. In the DIF space
//! (the paper's differential coordinates) r is the difference of the input's and the skinned
//! mesh's differential coordinates, plus the vertex's piece's mean offset, in the vertex's rest
//! frame (`detail::differential`).

use faer::Mat;
use nalgebra::Vector3;
use rayon::prelude::*;

use crate::detail::differential::DifferentialSpace;
use crate::error::{Error, Result};
pub use crate::math::skinning::ResidualSpace;
use crate::math::skinning::{skin_with_offsets, JointSkinning};
use crate::model::{MeshAnimation, Rig};

/// Checks that the rig's mesh, weights and joints fit together and, when given, the animation.
pub fn check_rig(rig: &Rig, animation: Option<&MeshAnimation>) -> Result<()> {
    rig.skeleton.check()?;
    let v = rig.rest_positions.len();
    if rig.weights.vertex_count() != v {
        return Err(Error::invalid("rig", format!("{} vertices have weights but the rest mesh has {v}", rig.weights.vertex_count())));
    }
    let joints = rig.skeleton.joint_count();
    if let Some(k) = rig.weights.joint_indices.iter().position(|&j| j as usize >= joints) {
        return Err(Error::invalid(
            "rig",
            format!("vertex {} names joint {}, but the skeleton has {joints}", k / rig.weights.influences.max(1), rig.weights.joint_indices[k]),
        ));
    }
    if joints == 0 || !rig.joint_world.len().is_multiple_of(joints) {
        return Err(Error::invalid("rig", "the joint motion is not a whole number of frames"));
    }
    if let Some(anim) = animation {
        if anim.vertex_count != v {
            return Err(Error::invalid(&anim.name, format!("the animation has {} vertices but the rig has {v}", anim.vertex_count)));
        }
    }
    Ok(())
}

fn check_frame(rig: &Rig, frame: usize) -> Result<()> {
    if frame >= rig.frame_count() {
        return Err(Error::invalid("rig", format!("frame {frame} requested but the rig has {} frames", rig.frame_count())));
    }
    Ok(())
}

/// Residual offsets of one frame of `animation` against frame `frame` of `rig`.
pub fn frame_residuals(animation: &MeshAnimation, rig: &Rig, frame: usize, space: ResidualSpace) -> Result<Vec<[f64; 3]>> {
    let dif = (space == ResidualSpace::Dif).then(|| DifferentialSpace::of_animation(animation)).transpose()?;
    residuals_of_frame(animation, rig, frame, space, dif.as_ref())
}

/// `frame_residuals` with the DIF space built once (`dif`: Some exactly when `space` is dif).
fn residuals_of_frame(animation: &MeshAnimation, rig: &Rig, frame: usize, space: ResidualSpace, dif: Option<&DifferentialSpace>) -> Result<Vec<[f64; 3]>> {
    check_frame(rig, frame)?;
    if frame >= animation.frame_count() {
        return Err(Error::invalid(&animation.name, format!("frame {frame} requested but the animation has {} frames", animation.frame_count())));
    }
    let input = animation.frame(frame);
    if let Some(dif) = dif {
        return Ok(dif.residuals(rig, frame, input));
    }
    let joints = JointSkinning::of_frame(rig, frame);
    input
        .par_iter()
        .enumerate()
        .map(|(v, x)| {
            let transform = joints.vertex_transform(&rig.weights, v);
            let p = rig.rest_positions[v];
            let p = Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
            let x = Vector3::new(x[0] as f64, x[1] as f64, x[2] as f64);
            let r = if space == ResidualSpace::World {
                x - transform.apply(p)
            } else {
                rest_offset(&transform.linear, x - transform.apply(p)).ok_or_else(|| {
                    Error::invalid(
                        &animation.name,
                        format!("frame {frame}, vertex {v}: the blended skinning transform is zero or not finite, so there is no rest-space offset"),
                    )
                })?
            };
            Ok([r.x, r.y, r.z])
        })
        .collect()
}

/// The smallest singular value the rest-space offset divides by, relative to the blended
/// matrix's largest: a blend that collapses (linear blend skinning of bones turning apart: a skirt
/// between the legs, a twisted forearm) amplifies its residual at most 1 / 0.2 = 5 times instead
/// of without bound; every blend above it (rigid ones, dual-quaternion ones) is inverted exactly.
/// 0.2 is about the best held-out error on the mocap-driven character (docs/ablation.md, "Rest
/// offsets of collapsing blends").
pub const REST_OFFSET_FLOOR: f64 = 0.2;

/// The rest-space offset r that the blended matrix `linear` (A) carries onto the world-space
/// residual `world` (w = x - T p): A^-1 w through A's singular value decomposition, each singular
/// value raised to at least REST_OFFSET_FLOOR times the largest. The exact inverse would give
/// the input back exactly, but where A nearly collapses it is hundreds of times w, and a few such
/// frames then fill the basis and the regressor's fit with offsets that hardly move the mesh.
/// None when A is zero or not finite.
///
/// Inputs: A (3x3), w (3). Output: r (3).
pub fn rest_offset(linear: &nalgebra::Matrix3<f64>, world: Vector3<f64>) -> Option<Vector3<f64>> {
    if !linear.iter().all(|v| v.is_finite()) {
        return None;
    }
    // Most blends are far from collapse, and their SVD (one per vertex and frame) was most of
    // the residuals' time. With A^T A's eigenvalues l1 >= l2 >= l3, l3 / l1 >= det / l1^3 >=
    // det(A^T A) / |A^T A|_inf^3 (an induced norm bounds l1): where that clears the floor squared,
    // no singular value is raised and the offset is the exact inverse's.
    let gram = linear.transpose() * linear;
    let gram_norm = gram.row_iter().map(|row| row.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max);
    if gram_norm > 0.0 && gram.determinant() >= REST_OFFSET_FLOOR.powi(2) * gram_norm.powi(3) {
        if let Some(inverse) = linear.try_inverse() {
            return Some(inverse * world);
        }
    }
    let svd = linear.svd(true, true);
    let largest = svd.singular_values.max();
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else { return None };
    if largest <= 0.0 || largest.is_nan() {
        return None;
    }
    let floor = REST_OFFSET_FLOOR * largest;
    let projected = u.transpose() * world;
    let scaled = Vector3::from_fn(|i, _| projected[i] / svd.singular_values[i].max(floor));
    Some(v_t.transpose() * scaled)
}

/// The residual matrix of `frames`: one row per frame, 3V values (x, y, z of each vertex), in
/// f32 like the positions they come from (`pca::Residual`).
pub fn residual_matrix(animation: &MeshAnimation, rig: &Rig, frames: &[usize], space: ResidualSpace) -> Result<Mat<f32>> {
    check_rig(rig, Some(animation))?;
    let dif = (space == ResidualSpace::Dif).then(|| DifferentialSpace::of_animation(animation)).transpose()?;
    let d = 3 * animation.vertex_count;
    let mut y = Mat::<f32>::zeros(frames.len(), d);
    for (i, &f) in frames.iter().enumerate() {
        let r = residuals_of_frame(animation, rig, f, space, dif.as_ref())?;
        for (v, o) in r.iter().enumerate() {
            for k in 0..3 {
                y[(i, 3 * v + k)] = o[k] as f32;
            }
        }
    }
    Ok(y)
}

/// The mesh of frame `frame` of `rig` with `offsets` added in `space`
/// (`math::skinning::skin_with_offsets`, checked). DIF offsets need the mesh's faces, which a rig
/// does not hold: `flow::skinned_copy` reconstructs them from the animation's.
pub fn apply_offsets(rig: &Rig, frame: usize, offsets: &[[f32; 3]], space: ResidualSpace) -> Result<Vec<[f32; 3]>> {
    if space == ResidualSpace::Dif {
        return Err(Error::usage("DIF detail offsets are reconstructed with the mesh's faces, which the rig does not hold (evaluate does it from the input's)"));
    }
    check_rig(rig, None)?;
    check_frame(rig, frame)?;
    if offsets.len() != rig.rest_positions.len() {
        return Err(Error::invalid("detail offsets", format!("{} offsets for a rig of {} vertices", offsets.len(), rig.rest_positions.len())));
    }
    Ok(skin_with_offsets(rig, frame, Some(offsets), space))
}
