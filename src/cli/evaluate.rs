//! `skelcache evaluate`: the command line of `flow::evaluate`.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::options::{DetailArgs, FitArgs, OUTPUT};
use crate::cli::{print_json, InputArgs};
use crate::error::Result;
use crate::flow::bake::LOW_CONFIDENCE;
use crate::flow::evaluate::{evaluate, EvaluateOptions, Holdout};

#[derive(Args, Debug)]
pub struct EvaluateArgs {
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub fit: FitArgs,
    #[command(flatten)]
    pub detail: DetailArgs,
    #[arg(long, value_enum, default_value_t = Holdout::None)]
    pub holdout: Holdout,
    /// JSON object of named vertex lists ({"body": [0, 1, ...], "skirt": [...]}): errors per region too.
    #[arg(long)]
    pub regions: Option<PathBuf>,
    /// Print JSON on stdout instead of text.
    #[arg(help_heading = OUTPUT, long)]
    pub json: bool,
}

pub fn run(args: &EvaluateArgs) -> Result<i32> {
    let options = EvaluateOptions {
        input: args.input.spec(),
        skeleton: args.fit.skeleton.clone(),
        convert: args.fit.convert_options(&args.detail),
        holdout: args.holdout,
        regions: args.regions.clone(),
    };
    let evaluation = evaluate(&options)?;
    if args.json {
        return print_json(&evaluation).map(|_| 0);
    }
    for w in &evaluation.warnings {
        crate::cli::terminal::warning(w);
    }
    let e = &evaluation;
    println_shown!("{}: {} frames, {} vertices, {} mode", e.input, e.frames, e.vertices, e.mode);
    println_shown!("  rig       {} bones, depth {}, {} root(s), {} influences", e.bones, e.depth, e.roots, e.influences);
    crate::cli::print_bone_search(&e.bone_search);
    let which = if e.test_frames == 0 { "all frames".to_string() } else { format!("{} test frames", e.test_frames) };
    println_shown!("  coarse    rmse {:.4}%  max {:.4}% of the diagonal ({which})", e.coarse.rmse_pct, e.coarse.max_pct);
    println_shown!("  hybrid    rmse {:.4}%  max {:.4}% ({} detail model)", e.hybrid.rmse_pct, e.hybrid.max_pct, e.model);
    let c = &e.confidence;
    println_shown!("  confidence mean {:.2}, lowest {:.2}, {} frame(s) below {LOW_CONFIDENCE}", c.mean, c.min, c.low_frames);
    if e.test_frames > 0 {
        println_shown!("  train     rmse {:.4}%  max {:.4}%", e.train.rmse_pct, e.train.max_pct);
    }
    for (name, r) in &e.regions {
        println_shown!("  {name:<9} rmse {:.4}%  max {:.4}% ({} vertices)", r.rmse_pct, r.max_pct, r.vertices);
    }
    println_shown!("  time      {:.2} s rig, {:.2} s detail", e.seconds, e.detail_seconds);
    Ok(0)
}
