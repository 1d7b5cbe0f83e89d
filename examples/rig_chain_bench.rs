//! Benchmark: auto-mode rig extraction on a known chain rig at production scale
//! (20 bones, about 10,000 vertices, 175 frames). `cargo run --release --example rig_chain_bench`.

#[path = "../tests/integration/rig_common.rs"]
mod rig_common;

use skelcache::math::metrics::compare;
use skelcache::math::skinning::skin_frame;
use skelcache::rig::{fit_rig, FitOptions, SkeletonSource};

fn main() {
    let (anim, _truth) = rig_common::chain_rig(20, 175, 8, 64);
    println!("chain: {} vertices, {} frames", anim.vertex_count, anim.frame_count());
    let start = std::time::Instant::now();
    let fit = fit_rig(&anim, None, &FitOptions { bones: 20, ..Default::default() }, SkeletonSource::Auto).expect("fit");
    let seconds = start.elapsed().as_secs_f64();
    let mut approx = anim.clone();
    for f in 0..anim.frame_count() {
        let p = skin_frame(&fit.rig, f);
        approx.frame_mut(f).copy_from_slice(&p);
    }
    let report = compare(&anim, &approx, None);
    println!(
        "auto, 20 bones: rmse {:.4}%  max {:.4}%  depth {}  {:.2} s",
        report.rmse_pct,
        report.max_pct,
        fit.rig.skeleton.depth(),
        seconds
    );
}
