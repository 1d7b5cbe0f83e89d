//! Joints that translate per frame. A skeleton whose bone lengths are constant cannot follow a
//! motion whose pieces slide against each other (flesh over bone, a spine that stretches, an
//! elastic body): free bones (every bone its own rigid motion, as Dem Bones solves) follow it, at
//! the price of a hierarchy in name only. UsdSkel offers per-frame joint translations, so a joint
//! may keep its parent and still move away from it; this module says which joints need that.
//!
//! The rule: the skeleton-constrained fit may leave at most `tolerance` more squared error than
//! free bones with the same weights. The excess is attributed to joints through the weights (a
//! vertex's excess goes to its bones in proportion to their weights), and the joints that carry
//! most of it translate, largest first, until what the others carry fits the tolerance. Joints
//! whose share is small stay at constant length however the total stands. Freeing one joint also
//! takes the excess its neighbours shared with it through their weights, so a round frees only the
//! leading joints (those within half of the largest share) and the fit decides again after solving
//! with them free (`rig::fit`). And while the constrained fit's RMS error is within a floor
//! (`lengths_suffice`; `--translation-floor`, half a pixel of a 4K frame the character fills), no
//! joint translates whatever the excess: a stretching joint would buy an error nobody sees.

use nalgebra::Matrix3x4;
use rayon::prelude::*;

use crate::model::SkinWeights;
use crate::rig::{point, Samples};

/// One joint chosen to translate.
#[derive(Debug, Clone, PartialEq)]
pub struct TranslatingJoint {
    pub joint: usize,
    /// Its share of the constrained fit's squared error above free bones' (0..1).
    pub share: f64,
}

/// Sum over the frames of each vertex's squared linear-blend-skinning error.
///
/// Inputs: `samples` (V rest points, F frames of V points), `weights` (V vertices), `motions`
/// (F x B skinning matrices, entry `f * bones + j`).
/// Output: V sums of squared distances.
pub fn vertex_errors(samples: &Samples, weights: &SkinWeights, motions: &[Matrix3x4<f64>], bones: usize) -> Vec<f64> {
    (0..samples.vertex_count())
        .into_par_iter()
        .map(|v| {
            let x = samples.rest[v].push(1.0);
            samples
                .frames
                .iter()
                .enumerate()
                .map(|(f, frame)| {
                    let moved: nalgebra::Vector3<f64> =
                        weights.of_vertex(v).filter(|&(j, w)| w != 0.0 && j < bones).map(|(j, w)| motions[f * bones + j] * x * w as f64).sum();
                    (moved - point(&frame[v])).norm_squared()
                })
                .sum()
        })
        .collect()
}

/// RMS error of per-vertex squared-error sums over `frames` frames (`vertex_errors`' output).
pub fn rms(errors: &[f64], frames: usize) -> f64 {
    (errors.iter().sum::<f64>() / (errors.len() * frames).max(1) as f64).sqrt()
}

/// Whether constant bone lengths are good enough whatever free bones would gain: the constrained
/// fit's RMS error (`constrained`, `vertex_errors` over `frames` frames) is within `floor` (scene
/// units).
pub fn lengths_suffice(constrained: &[f64], frames: usize, floor: f64) -> bool {
    rms(constrained, frames) <= floor
}

/// The joints that should translate so that the constrained fit's error is within `tolerance`
/// (a fraction of the free bones' squared error) of free bones'.
///
/// Inputs: `weights` (V vertices), `constrained` and `free` (V per-vertex squared errors of the two
/// fits with these weights, `vertex_errors`), `parents` (B joints; roots never translate: they are
/// free already), `tolerance` >= 0.
/// Output: this round's joints, largest share first.
pub fn joints_to_translate(weights: &SkinWeights, constrained: &[f64], free: &[f64], parents: &[Option<usize>], tolerance: f64) -> Vec<TranslatingJoint> {
    let total_constrained: f64 = constrained.iter().sum();
    let total_free: f64 = free.iter().sum();
    let excess = total_constrained - total_free;
    let allowed = tolerance * total_free;
    if !(excess > allowed) {
        return Vec::new();
    }
    let mut carried = vec![0.0f64; parents.len()];
    for v in 0..constrained.len() {
        let gain = (constrained[v] - free[v]).max(0.0);
        for (j, w) in weights.of_vertex(v) {
            if j < carried.len() {
                carried[j] += gain * w as f64;
            }
        }
    }
    let attributed: f64 = carried.iter().sum();
    let mut order: Vec<usize> = (0..parents.len()).filter(|&j| parents[j].is_some() && carried[j] > 0.0).collect();
    order.sort_by(|&a, &b| carried[b].total_cmp(&carried[a]));
    // A joint translates only when it carries a real part of the excess: a small share would
    // buy a stretching joint for an error nobody sees.
    const SMALLEST_SHARE: f64 = 0.02;
    let mut chosen = Vec::new();
    let mut left = excess;
    for j in order {
        if left <= allowed {
            break;
        }
        let share = carried[j] / attributed.max(f64::MIN_POSITIVE);
        if share < SMALLEST_SHARE {
            break;
        }
        if chosen.first().is_some_and(|top: &TranslatingJoint| share < 0.5 * top.share) {
            break;
        }
        left -= carried[j] * excess / attributed.max(f64::MIN_POSITIVE);
        chosen.push(TranslatingJoint { joint: j, share });
    }
    chosen
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::weights::pack;

    #[test]
    fn the_joint_carrying_the_excess_translates_and_roots_never_do() {
        // Four vertices: one on the root, one on joint 1, two shared by joints 1 and 2.
        let weights = pack(&[vec![(0, 1.0)], vec![(1, 1.0)], vec![(1, 0.5), (2, 0.5)], vec![(2, 1.0)]], 2);
        let parents = [None, Some(0), Some(1)];
        let free = [1.0, 1.0, 1.0, 1.0];
        // Joint 2's vertex carries most of the excess; the root's vertex some too.
        let constrained = [3.0, 1.0, 2.0, 11.0];
        let chosen = joints_to_translate(&weights, &constrained, &free, &parents, 0.7);
        assert_eq!(chosen.iter().map(|c| c.joint).collect::<Vec<_>>(), vec![2]);
        // Joint 2 carries 10 + 0.5 of the 13 attributed.
        assert!((chosen[0].share - 10.5 / 13.0).abs() < 1e-12);
        // Within tolerance: nothing translates.
        assert!(joints_to_translate(&weights, &constrained, &free, &parents, 10.0).is_empty());
        // A tight tolerance does not free joint 1 in the same round: its share is far below joint 2's.
        let chosen = joints_to_translate(&weights, &constrained, &free, &parents, 0.0);
        assert_eq!(chosen.iter().map(|c| c.joint).collect::<Vec<_>>(), vec![2]);
        // Once joint 2 is free (a root of the solve) and the excess near joint 1 remains, joint 1
        // goes in the next round; the root never does.
        let constrained = [3.0, 4.0, 1.0, 1.0];
        let chosen = joints_to_translate(&weights, &constrained, &free, &[None, Some(0), None], 0.0);
        assert_eq!(chosen.iter().map(|c| c.joint).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn vertex_errors_are_the_squared_distances_summed_over_frames() {
        let rest = vec![nalgebra::Vector3::new(1.0, 0.0, 0.0)];
        let frames: Vec<[[f32; 3]; 1]> = vec![[[1.0, 2.0, 0.0]], [[4.0, 0.0, 0.0]]];
        let samples = Samples { rest, frames: frames.iter().map(|f| &f[..]).collect() };
        let weights = pack(&[vec![(0, 1.0)]], 1);
        let identity = Matrix3x4::identity();
        // Frame 0: distance 2; frame 1: 3.
        let e = vertex_errors(&samples, &weights, &[identity, identity], 1);
        assert!((e[0] - 13.0).abs() < 1e-9);
    }
}
