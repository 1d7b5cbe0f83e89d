//! `skelcache synth`: the built-in benchmark character, point cache and ground truth, in a folder.

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::error::Result;
use crate::synth::{self, output, Resolution, SynthOptions};

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Folder to write the character into (replaced whole once the new one is complete).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames at 30 fps (default 400, or 40 with --small).
    #[arg(long)]
    pub frames: Option<usize>,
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
    let options = SynthOptions {
        frames: args.frames.unwrap_or(if args.small { 40 } else { 400 }),
        seed: args.seed,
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
            "synth: {} vertices ({} skirt, {} jiggle), {} joints, {} frames at {} fps, seed {}: generated in {:.2} s, written to {} in {:.2} s",
            character.animation.vertex_count,
            character.regions.skirt.len(),
            character.regions.jiggle.len(),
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
