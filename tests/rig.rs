//! Rig extraction: invariants of the extracted skeleton and weights, recovery of known rigs,
//! held-out pose solves, bad inputs.

mod rig_common;

use nalgebra::{Rotation3, Vector3};
use rig_common::{bake, chain_rig, rigid_pieces};
use skelcache::math::metrics::compare;
use skelcache::math::skinning::linear_blend;
use skelcache::model::{MeshAnimation, Rig};
use skelcache::rig::{fit_rig, solve_motion, FitOptions, SkeletonSource};

/// The rig's own reconstruction of its fitted frames, as a cache indexed like `anim`.
fn reconstruct(rig: &Rig, anim: &MeshAnimation, frames: &[usize]) -> MeshAnimation {
    let mut out = anim.clone();
    for (i, &f) in frames.iter().enumerate() {
        let pos = linear_blend(&rig.rest_positions, &rig.weights, &rig.skinning_matrices(i));
        out.frame_mut(f).copy_from_slice(&pos);
    }
    out
}

#[test]
fn auto_mode_probe() {
    let (anim, _truth) = chain_rig(6, 60, 8, 16);
    let t = std::time::Instant::now();
    let fit = fit_rig(&anim, None, &FitOptions { bones: 6, ..Default::default() }, SkeletonSource::Auto).unwrap();
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &frames), None);
    eprintln!("{:?} {:?} depth {} parents {:?} {:?}", t.elapsed(), (report.rmse_pct, report.max_pct), fit.rig.skeleton.depth(), fit.rig.skeleton.parents, fit.warnings);
    for b in &fit.rig.skeleton.bind_transforms { eprintln!("{:?}", (b[(0,3)], b[(1,3)], b[(2,3)])); }
}
