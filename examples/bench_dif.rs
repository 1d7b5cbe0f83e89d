//! The DIF residual space on the built-in character (9,354 vertices, ground-truth rig, 60 frames):
//! the one-off cost of factoring L^T L + eps I, the cost per frame of the DIF residuals and of the
//! reconstruction beside plain skinning, and the round trip residuals -> mesh per eps: its error
//! against the input beside the input's own offset from skinning. Times are the best of three runs.
//!
//!     cargo run --release --example bench_dif

use std::time::Instant;

use nalgebra::Vector3;
use skelcache::detail::differential::{DifferentialSpace, DIF_REGULARISATION};
use skelcache::math::skinning::skin_frame;
use skelcache::synth::{self, SynthOptions};

const FRAMES: usize = 60;
const RUNS: usize = 3;

fn best<T>(mut run: impl FnMut() -> T) -> (f64, T) {
    let mut out = None;
    let mut seconds = f64::INFINITY;
    for _ in 0..RUNS {
        let start = Instant::now();
        let value = run();
        seconds = seconds.min(start.elapsed().as_secs_f64());
        out = Some(value);
    }
    (seconds, out.expect("RUNS > 0"))
}

fn main() {
    let character = synth::generate(&SynthOptions { frames: FRAMES, ..SynthOptions::default() }).expect("the character generates");
    let (anim, rig) = (&character.animation, &character.truth);
    let v = anim.vertex_count;
    let diagonal = anim.diagonal();
    let space = DifferentialSpace::of_animation(anim).expect("faces");
    println!("{v} vertices, {} connected pieces, {FRAMES} frames; threads {}", space.piece_sizes.len(), rayon::current_num_threads());

    let (factor_s, reconstruction) = best(|| space.reconstruction(DIF_REGULARISATION).expect("factor"));
    let frames: Vec<usize> = (0..FRAMES).collect();
    let (skin_s, _) = best(|| frames.iter().map(|&f| skin_frame(rig, f)).collect::<Vec<_>>());
    let (residual_s, residuals) = best(|| {
        frames.iter().map(|&f| space.residuals(rig, f, anim.frame(f)).iter().map(|o| o.map(|x| x as f32)).collect::<Vec<_>>()).collect::<Vec<_>>()
    });
    let (rebuild_s, _) = best(|| frames.iter().map(|&f| reconstruction.reconstruct(rig, f, &residuals[f])).collect::<Vec<_>>());
    println!("| step | ms |");
    println!("|---|---|");
    println!("| factor L^T L + eps I (once per rig) | {:.1} |", factor_s * 1e3);
    println!("| skinning, per frame | {:.2} |", skin_s * 1e3 / FRAMES as f64);
    println!("| DIF residuals, per frame | {:.2} |", residual_s * 1e3 / FRAMES as f64);
    println!("| DIF reconstruction, per frame | {:.2} |", rebuild_s * 1e3 / FRAMES as f64);

    println!();
    println!("| eps | max err vs input (% diag) | rms err vs input (% diag) | rms offset from skinning (% diag) |");
    println!("|---|---|---|---|");
    let point = |p: &[f32; 3]| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    for eps in [1e-1, 1e-2, DIF_REGULARISATION, 1e-4, 1e-6, 1e-8, 1e-10] {
        let reconstruction = space.reconstruction(eps).expect("factor");
        let (mut max_input, mut sum_input, mut sum_offset) = (0.0f64, 0.0f64, 0.0f64);
        for &f in &frames {
            let (x, s) = (anim.frame(f), skin_frame(rig, f));
            let y = reconstruction.reconstruct(rig, f, &residuals[f]);
            for i in 0..v {
                let error = (point(&y[i]) - point(&x[i])).norm();
                max_input = max_input.max(error);
                sum_input += error * error;
                sum_offset += (point(&x[i]) - point(&s[i])).norm_squared();
            }
        }
        let n = (v * FRAMES) as f64;
        let pct = |x: f64| 100.0 * x / diagonal;
        println!("| {eps:.0e} | {:.2e} | {:.2e} | {:.2e} |", pct(max_input), pct((sum_input / n).sqrt()), pct((sum_offset / n).sqrt()));
    }
}
