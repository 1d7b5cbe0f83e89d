//! `skelcache fit-pose`: the command line of `flow::fit_pose::fit_pose_file`.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::{print_json, InputArgs};
use crate::error::Result;
use crate::flow::fit_pose::{fit_pose_file, FitPoseRequest};

#[derive(Args, Debug)]
pub struct FitPoseArgs {
    /// The rig stage (from skelcache convert).
    pub rig: PathBuf,
    #[command(flatten)]
    pub input: InputArgs,
    /// The layer to write (.usda, .usdc): it sublayers the rig and holds the new joint motion.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &FitPoseArgs) -> Result<i32> {
    let report = fit_pose_file(&FitPoseRequest { rig: args.rig.clone(), input: args.input.spec(), output: args.output.clone() })?;
    if args.json {
        return print_json(&report).map(|_| 0);
    }
    println_shown!(
        "{} + {} -> {}: {} frames, skinning rmse {:.4}% max {:.4}% ({:.2} s)",
        report.rig, report.input, report.output, report.frames, report.coarse_rmse_pct, report.coarse_max_pct, report.seconds
    );
    Ok(0)
}
