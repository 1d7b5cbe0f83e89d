//! Soft tissue that jiggles: several regions of flesh (belly, chest, buttocks, thighs, calves,
//! upper arms...), each a damped spring (`jiggle::offsets`) driven by the acceleration of a point
//! its carrying joint moves rigidly, spread over the region by a smooth falloff mask.

use nalgebra::Vector3;

use crate::model::{MeshPiece, Transform};
use crate::synth::body::bump;
use crate::synth::jiggle::{self, JiggleParams};
use crate::synth::skeleton::translation;

/// A region of flesh on one spring, as a table entry.
#[derive(Debug, Clone)]
pub struct SpringRegion {
    pub name: &'static str,
    /// The joint that carries the flesh.
    pub joint: usize,
    /// Centre of the region in the rest pose; the spring feels this point's acceleration.
    pub centre: [f64; 3],
    /// Half-axes of the ellipsoid (along X, Y, Z) beyond which the mask is zero.
    pub radii: [f64; 3],
    /// The pieces of the mesh the region may cover (so a thigh's mask stays off the other leg).
    pub pieces: &'static [&'static str],
    pub params: JiggleParams,
}

/// A smooth falloff mask in [0, 1]: 1 at `centre`, 0 outside the ellipsoid of half-axes `radii`
/// and outside the named pieces.
///
/// Inputs: rest positions (V), the mesh's pieces, the ellipsoid, piece names. Output: V weights.
pub fn ellipsoid_mask(rest: &[Vector3<f64>], pieces: &[MeshPiece], centre: [f64; 3], radii: [f64; 3], on: &[&str]) -> Vec<f64> {
    let mut mask = vec![0.0; rest.len()];
    let (c, r) = (Vector3::from(centre), Vector3::from(radii));
    for piece in pieces.iter().filter(|p| on.contains(&p.name.as_str())) {
        for v in piece.first_vertex..piece.first_vertex + piece.vertex_count {
            mask[v] = bump((rest[v] - c).component_div(&r).norm());
        }
    }
    mask
}

/// One spring's motion and where it acts: the rest-space offset on every frame and each vertex's share.
pub struct Spring {
    pub offsets: Vec<Vector3<f64>>,
    pub mask: Vec<f64>,
}

/// The spring of `region` on every frame: `joint_world[f]` is the carrying joint's world
/// transform on frame f, `bind` its bind transform.
pub fn simulate(region: &SpringRegion, joint_world: &[Transform], bind: &Transform, rest: &[Vector3<f64>], pieces: &[MeshPiece], fps: f64) -> Spring {
    // The centre in the joint's frame, carried rigidly: what the flesh there feels.
    let bind_inverse = bind.try_inverse().unwrap_or_else(Transform::identity);
    let at_centre = translation(&(bind_inverse.transform_point(&Vector3::from(region.centre).into())).coords);
    let driver: Vec<Transform> = joint_world.iter().map(|w| w * at_centre).collect();
    Spring {
        offsets: jiggle::offsets(&driver, fps, &region.params),
        mask: ellipsoid_mask(rest, pieces, region.centre, region.radii, region.pieces),
    }
}

/// Spring parameters with the usual 8 substeps a frame.
pub const fn spring(frequency: f64, damping_ratio: f64, gain: f64, max_offset: f64) -> JiggleParams {
    JiggleParams { frequency, damping_ratio, gain, max_offset, substeps: 8 }
}

/// The humanoid's flesh: soft belly, chest, buttocks, thighs, calves and the undersides of the upper arms.
pub fn human_regions() -> Vec<SpringRegion> {
    use crate::synth::skeleton::*;
    let mut out = vec![
        SpringRegion { name: "belly", joint: SPINE, centre: [0.0, 1.15, 0.125], radii: [0.15, 0.13, 0.09], pieces: &["torso"], params: spring(2.5, 0.12, 0.6, 0.035) },
        SpringRegion { name: "chest", joint: CHEST, centre: [0.0, 1.36, 0.11], radii: [0.17, 0.09, 0.07], pieces: &["torso"], params: spring(3.2, 0.15, 0.5, 0.025) },
        SpringRegion { name: "buttocks", joint: PELVIS, centre: [0.0, 0.97, -0.11], radii: [0.18, 0.12, 0.08], pieces: &["torso"], params: spring(3.6, 0.18, 0.5, 0.025) },
    ];
    for (side, hip, knee, shoulder) in [(1.0, L_HIP, L_KNEE, L_SHOULDER), (-1.0, R_HIP, R_KNEE, R_SHOULDER)] {
        let (leg, arm) = if side > 0.0 { (&["l_leg"], &["l_arm"]) } else { (&["r_leg"], &["r_arm"]) };
        out.push(SpringRegion { name: "thigh", joint: hip, centre: [side * 0.09, 0.76, -0.02], radii: [0.1, 0.15, 0.1], pieces: leg, params: spring(4.0, 0.2, 0.5, 0.02) });
        out.push(SpringRegion { name: "calf", joint: knee, centre: [side * 0.09, 0.33, -0.05], radii: [0.08, 0.1, 0.06], pieces: leg, params: spring(5.0, 0.2, 0.5, 0.015) });
        out.push(SpringRegion { name: "upper_arm", joint: shoulder, centre: [side * 0.30, 1.40, -0.01], radii: [0.1, 0.04, 0.06], pieces: arm, params: spring(4.5, 0.15, 0.6, 0.02) });
    }
    out
}
