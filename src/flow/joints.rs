//! Per-joint figures of a rig that `evaluate` and `report` show: each joint's region (the vertices
//! it moves most) and its errors, and how far each joint's distance to its parent varies over the
//! motion (UsdSkel's per-frame joint translations: zero for a joint of constant length).

use serde::Serialize;

use crate::math::metrics::compare_vertices;
use crate::model::{MeshAnimation, Rig};
use crate::rig::weights::dominant_bone;

/// Coarse (skinning) and hybrid (skinning plus detail) errors of one joint's region.
#[derive(Debug, Clone, Serialize)]
pub struct JointErrors {
    pub joint: String,
    pub vertices: usize,
    pub coarse_rmse_pct: f64,
    pub coarse_max_pct: f64,
    pub hybrid_rmse_pct: f64,
    pub hybrid_max_pct: f64,
}

/// How much one joint translates against its parent over the motion, in % of the rest diagonal.
#[derive(Debug, Clone, Serialize)]
pub struct JointTranslation {
    pub joint: String,
    /// RMS over the frames of the joint's offset from its parent minus the mean offset (in the
    /// parent's frame, so the parent's rotation does not count).
    pub rms_pct: f64,
    pub max_pct: f64,
}

/// Each joint's region: the vertices whose heaviest weight is that joint's.
///
/// Input: `rig` (V vertices, B joints). Output: B lists of vertex indices.
pub fn joint_regions(rig: &Rig) -> Vec<Vec<usize>> {
    let joint_count = rig.skeleton.joint_count();
    let mut regions = vec![Vec::new(); joint_count];
    for (v, &j) in dominant_bone(&rig.weights).iter().enumerate() {
        regions[j.min(joint_count.saturating_sub(1))].push(v);
    }
    regions
}

/// Coarse and hybrid errors of each non-empty joint region on `frames` (every frame when None).
///
/// Inputs: joint `names` and `regions` (B each), the `input` and its `coarse` and `hybrid`
/// approximations (same vertices and frames). Output: one entry per non-empty region, in joint order.
pub fn joint_errors(
    names: &[String],
    regions: &[Vec<usize>],
    input: &MeshAnimation,
    coarse: &MeshAnimation,
    hybrid: &MeshAnimation,
    frames: Option<&[usize]>,
) -> Vec<JointErrors> {
    regions
        .iter()
        .enumerate()
        .filter(|(_, r)| !r.is_empty())
        .map(|(j, region)| {
            let (c, h) = (compare_vertices(input, coarse, frames, region), compare_vertices(input, hybrid, frames, region));
            JointErrors { joint: names[j].clone(), vertices: region.len(), coarse_rmse_pct: c.rmse_pct, coarse_max_pct: c.max_pct, hybrid_rmse_pct: h.rmse_pct, hybrid_max_pct: h.max_pct }
        })
        .collect()
}

/// The translation use of the joints in `joints` (indices into `rig`'s skeleton), measured from
/// its joint motion: every frame the rig holds.
///
/// Inputs: `rig` (F frames of B world transforms), `joints`, the rest `diagonal` (> 0).
/// Output: one entry per listed joint that has a parent.
pub fn translation_use(rig: &Rig, joints: &[usize], diagonal: f64) -> Vec<JointTranslation> {
    let frames = rig.frame_count();
    joints
        .iter()
        .filter_map(|&j| {
            let parent = rig.skeleton.parents.get(j).copied().flatten()?;
            let offsets: Vec<nalgebra::Vector3<f64>> = (0..frames)
                .map(|f| {
                    let world = rig.joint_world_of_frame(f);
                    let local = world[parent].try_inverse().unwrap_or_else(nalgebra::Matrix4::identity) * world[j];
                    local.fixed_view::<3, 1>(0, 3).into_owned()
                })
                .collect();
            let mean = offsets.iter().sum::<nalgebra::Vector3<f64>>() / frames.max(1) as f64;
            let distances: Vec<f64> = offsets.iter().map(|o| (o - mean).norm()).collect();
            let rms = (distances.iter().map(|d| d * d).sum::<f64>() / frames.max(1) as f64).sqrt();
            let max = distances.iter().copied().fold(0.0, f64::max);
            Some(JointTranslation { joint: rig.skeleton.joint_names[j].clone(), rms_pct: 100.0 * rms / diagonal, max_pct: 100.0 * max / diagonal })
        })
        .collect()
}
