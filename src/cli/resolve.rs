//! `skelcache resolve`: the command line of `flow::resolve::resolve_file`.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::{print_json, StageFramesArgs};
use crate::error::Result;
use crate::flow::bake::{low_confidence_warning, weights_outside_warning};
use crate::flow::resolve::{resolve_file, ResolveRequest};

#[derive(Args, Debug)]
pub struct ResolveArgs {
    #[command(flatten)]
    pub input: StageFramesArgs,
    /// The override layer to write (.usda, .usdc): the predicted blend-shape weights only.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &ResolveArgs) -> Result<i32> {
    let report = resolve_file(&ResolveRequest { input: args.input.request(), output: args.output.clone() })?;
    if args.json {
        return print_json(&report).map(|_| 0);
    }
    for warning in [low_confidence_warning(&report.low_confidence), weights_outside_warning(&report.weights_outside)].into_iter().flatten() {
        crate::cli::terminal::warning(warning);
    }
    println_shown!("{} -> {}: blend-shape weights of {} frames from the {} model", report.stage, report.output, report.frames, report.model);
    Ok(0)
}
