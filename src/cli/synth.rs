//! `skelcache synth`: the built-in benchmark character, point cache and ground truth, in a folder.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::error::Result;
use crate::synth::{self, output, Flesh, MotionSource, Resolution, SynthOptions};

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Folder to write the character into (replaced whole once the new one is complete).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames at 30 fps (default 400, or 40 with --small); with --motion, at most this
    /// many of the capture's frames (default all), at its rate.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Drive the humanoid by this BVH motion capture, retargeted (hips, spine, chest, neck, head,
    /// arms and legs mapped by name), instead of the procedural motion.
    #[arg(long, value_name = "FILE.bvh", conflicts_with = "quadruped")]
    pub motion: Option<PathBuf>,
    /// The four-legged variant, with its procedural walk, trot and gallop.
    #[arg(long)]
    pub quadruped: bool,
    /// Soft tissue beyond skinning: none, belly (one spring; the default of the procedural
    /// humanoid, which stays the hard extrapolation case) or full (springs all over and
    /// joint-angle muscle bulges; the default with --motion or --quadruped).
    #[arg(long, value_enum)]
    pub flesh: Option<Flesh>,
    /// Gaussian capture noise of this standard deviation (millimetres) added to character.pc2
    /// (not to skinning.pc2); seeded by --seed.
    #[arg(long, value_name = "MM", default_value_t = 0.0)]
    pub noise: f64,
    /// Seed of the motion's variations; the same seed gives the same files.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// A few hundred vertices and 40 frames, for fixtures and fast tests.
    #[arg(long, conflicts_with = "vertices")]
    pub small: bool,
    /// About this many vertices (default 9,354): the same character tessellated more or less
    /// finely, with its ground truth, for benchmarks at production sizes.
    #[arg(long, value_parser = clap::value_parser!(u64).range(500..=2_000_000))]
    pub vertices: Option<u64>,
}

pub fn run(args: &SynthArgs, quiet: bool) -> Result<i32> {
    let motion = match (&args.motion, args.quadruped) {
        (Some(path), _) => MotionSource::Capture(path.clone()),
        (None, true) => MotionSource::Quadruped,
        (None, false) => MotionSource::Procedural,
    };
    let default_frames = match (&motion, args.small) {
        (MotionSource::Capture(_), _) => synth::MAX_FRAMES,
        (_, true) => 40,
        (_, false) => 400,
    };
    let options = SynthOptions {
        frames: args.frames.unwrap_or(default_frames),
        seed: args.seed,
        motion,
        flesh: args.flesh,
        noise_mm: args.noise,
        resolution: match (args.small, args.vertices) {
            (true, _) => Resolution::SMALL,
            (false, Some(vertices)) => Resolution::with_vertices(vertices as usize),
            (false, None) => Resolution::FULL,
        },
    };
    let started = Instant::now();
    let character = synth::generate(&options)?;
    let generated = started.elapsed();
    output::write_character(&character, &args.out)?;
    if !quiet {
        eprintln!(
            "synth: {} vertices ({} skirt, {} jiggle, {} bulge), {} joints, {} frames at {} fps, seed {}: generated in {:.2} s, written to {} in {:.2} s",
            character.animation.vertex_count,
            character.regions.skirt.len(),
            character.regions.jiggle.len(),
            character.regions.bulge.len(),
            character.truth.skeleton.joint_count(),
            character.animation.frame_count(),
            character.animation.fps,
            options.seed,
            generated.as_secs_f64(),
            args.out.display(),
            (started.elapsed() - generated).as_secs_f64()
        );
    }
    Ok(0)
}
