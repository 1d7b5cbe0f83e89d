//! Muscle bulges that depend on joint angles: a muscle's surface moves out along its rest normal
//! by an amount that is a smooth function of how far a joint is bent (the biceps with the elbow,
//! the thigh with the knee, the calf with the ankle). The deformation depends on the pose alone,
//! not on its history, and no skinning weights can make it: it swells where nothing rotates.

use nalgebra::{Matrix3, Vector3};

use crate::model::{MeshPiece, Transform};
use crate::synth::flesh::ellipsoid_mask;

/// A muscle that swells as a joint bends, as a table entry.
#[derive(Debug, Clone)]
pub struct Bulge {
    pub name: &'static str,
    /// The joint whose bend swells the muscle.
    pub joint: usize,
    /// Direction of that joint's bone in the rest pose (in its parent's frame, which rests unrotated).
    pub aim: [f64; 3],
    /// Where the muscle is (rest pose) and the half-axes of its falloff ellipsoid.
    pub centre: [f64; 3],
    pub radii: [f64; 3],
    pub pieces: &'static [&'static str],
    /// Outward displacement at the centre with the joint fully bent (half a turn), metres.
    pub amplitude: f64,
}

/// How far a joint is bent: (1 - cos theta) / 2, theta the angle between its bone's rest direction
/// `aim` and that direction turned by the joint's local rotation. 0 straight, 1 folded back; a
/// polynomial in the rotation's entries, so smooth, and free of the bone's twist.
///
/// Inputs: the joint's local rotation (3x3), its unit rest aim. Output: the bend in [0, 1].
pub fn bend(local_rotation: &Matrix3<f64>, aim: &Vector3<f64>) -> f64 {
    (0.5 * (1.0 - aim.dot(&(local_rotation * aim)))).clamp(0.0, 1.0)
}

/// The muscle's bend on every frame and the rest-space displacement per unit bend of every vertex
/// (amplitude x mask x rest normal).
pub struct Swelling {
    pub bend: Vec<f64>,
    pub displacement: Vec<Vector3<f64>>,
}

/// The bulge on every frame: `local[f]` is the joint's local transform (relative to its parent)
/// on frame f; `normals` the rest mesh's unit vertex normals.
pub fn swelling(bulge: &Bulge, local: &[Transform], rest: &[Vector3<f64>], normals: &[[f32; 3]], pieces: &[MeshPiece]) -> Swelling {
    let aim = Vector3::from(bulge.aim).normalize();
    let mask = ellipsoid_mask(rest, pieces, bulge.centre, bulge.radii, bulge.pieces);
    Swelling {
        bend: local.iter().map(|t| bend(&t.fixed_view::<3, 3>(0, 0).into_owned(), &aim)).collect(),
        displacement: mask
            .iter()
            .zip(normals)
            .map(|(&m, n)| Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64) * (bulge.amplitude * m))
            .collect(),
    }
}

/// The humanoid's muscles: biceps (elbow), quadriceps (knee), calf (ankle).
pub fn human_bulges() -> Vec<Bulge> {
    use crate::synth::skeleton::*;
    let mut out = Vec::new();
    for (side, elbow, knee, ankle) in [(1.0, L_ELBOW, L_KNEE, L_ANKLE), (-1.0, R_ELBOW, R_KNEE, R_ANKLE)] {
        let (leg, arm): (&'static [&'static str], &'static [&'static str]) = if side > 0.0 { (&["l_leg"], &["l_arm"]) } else { (&["r_leg"], &["r_arm"]) };
        out.push(Bulge { name: "biceps", joint: elbow, aim: [side, 0.0, 0.0], centre: [side * 0.29, 1.445, 0.045], radii: [0.09, 0.03, 0.035], pieces: arm, amplitude: 0.014 });
        out.push(Bulge { name: "quadriceps", joint: knee, aim: [0.0, -1.0, 0.0], centre: [side * 0.09, 0.70, 0.075], radii: [0.07, 0.14, 0.05], pieces: leg, amplitude: 0.012 });
        out.push(Bulge { name: "calf", joint: ankle, aim: [0.0, 0.0, 1.0], centre: [side * 0.09, 0.32, -0.05], radii: [0.07, 0.1, 0.05], pieces: leg, amplitude: 0.01 });
    }
    out
}
