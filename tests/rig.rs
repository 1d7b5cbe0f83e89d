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
    for (it, sm) in [(3, 1e-6), (10, 1e-6), (10, 0.0), (10, 1e-4)] {
    let t = std::time::Instant::now();
    let fit = fit_rig(&anim, None, &FitOptions { bones: 6, iterations: it, smoothness: sm, ..Default::default() }, SkeletonSource::Auto).unwrap();
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &frames), None);
    eprintln!("{it} {sm} {:?} {:?}", t.elapsed(), (report.rmse_pct, report.max_pct));
    }
    let fit = fit_rig(&anim, None, &FitOptions { bones: 6, ..Default::default() }, SkeletonSource::Auto).unwrap();
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    let report = compare(&anim, &reconstruct(&fit.rig, &anim, &frames), None);
    eprintln!("{:?} {:?} depth {} parents {:?} {:?}", t.elapsed(), (report.rmse_pct, report.max_pct), fit.rig.skeleton.depth(), fit.rig.skeleton.parents, fit.warnings);
    for b in &fit.rig.skeleton.bind_transforms { eprintln!("{:?}", (b[(0,3)], b[(1,3)], b[(2,3)])); }
}

#[test]
fn probe_labels() {
    let (anim, _truth) = chain_rig(6, 60, 8, 16);
    let fit = fit_rig(&anim, None, &FitOptions { bones: 6, ..Default::default() }, SkeletonSource::Auto).unwrap();
    let dom = skelcache::rig::weights::dominant_bone(&fit.rig.weights);
    let rings: Vec<usize> = (0..dom.len()/16).map(|r| dom[r*16]).collect();
    eprintln!("rings {:?}", rings);
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    let rec = reconstruct(&fit.rig, &anim, &frames);
    let mut worst = (0.0f32, 0usize);
    for f in 0..anim.frame_count() { for v in 0..anim.vertex_count { let a = anim.frame(f)[v]; let b = rec.frame(f)[v]; let d = (0..3).map(|k| (a[k]-b[k]).powi(2)).sum::<f32>(); if d > worst.0 { worst = (d, v); } } }
    eprintln!("worst vertex {} ring {} err {}", worst.1, worst.1/16, worst.0.sqrt());
    eprintln!("weights {:?}", fit.rig.weights.of_vertex(worst.1).collect::<Vec<_>>());
}
