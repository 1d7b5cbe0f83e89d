//! `skelcache convert`: the command line of `flow::convert::convert_file`.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::options::{DetailArgs, FitArgs, OUTPUT};
use crate::cli::{print_json, InputArgs};
use crate::error::Result;
use crate::flow::convert::{convert_file, ConvertRequest};

#[derive(Args, Debug)]
pub struct ConvertArgs {
    #[command(flatten)]
    pub input: InputArgs,
    #[command(flatten)]
    pub fit: FitArgs,
    #[command(flatten)]
    pub detail: DetailArgs,
    /// The rig stage to write (.usda or .usdc).
    #[arg(help_heading = OUTPUT, short, long)]
    pub output: PathBuf,
    /// Also write the review report (as `skelcache report` does) to this HTML file.
    #[arg(help_heading = OUTPUT, long)]
    pub report: Option<PathBuf>,
    /// Print JSON on stdout instead of text.
    #[arg(help_heading = OUTPUT, long)]
    pub json: bool,
}

pub fn run(args: &ConvertArgs) -> Result<i32> {
    let request = ConvertRequest {
        input: args.input.spec(),
        output: args.output.clone(),
        skeleton: args.fit.skeleton.clone(),
        options: args.fit.convert_options(&args.detail),
        report: args.report.clone(),
    };
    let report = convert_file(&request)?;
    if args.json {
        return print_json(&report).map(|_| 0);
    }
    for w in &report.warnings {
        crate::cli::terminal::warning(w);
    }
    println_shown!("{} -> {}", report.input, report.output);
    println_shown!("  rig       {} bones, depth {}, {} frames, {} vertices", report.bones, report.depth, report.frames, report.vertices);
    crate::cli::print_bone_search(&report.bone_search);
    println_shown!("  detail    {} model, {} blend shapes", report.model, report.blend_shapes);
    let b = &report.stage_bytes;
    let mb = |n: u64| n as f64 / 1e6;
    println_shown!(
        "  size      {:.2} MB, {:.1}% of the cache as float32 ({:.2} MB): skeleton and animation {:.2}, mesh and weights {:.2}, blend shapes {:.2}, model {:.2} MB",
        mb(b.stage),
        100.0 * report.size_ratio,
        mb(report.point_cache_bytes),
        mb(b.skeleton_animation),
        mb(b.mesh_weights),
        mb(b.blend_shapes),
        mb(b.model)
    );
    println_shown!("  coarse    rmse {:.4}%  max {:.4}% of the diagonal", report.coarse.rmse_pct, report.coarse.max_pct);
    println_shown!("  hybrid    rmse {:.4}%  max {:.4}%", report.hybrid.rmse_pct, report.hybrid.max_pct);
    println_shown!("  time      {:.2} s", report.seconds);
    if let Some(r) = &report.report {
        println_shown!("  {}", crate::cli::report::describe(r));
    }
    Ok(0)
}
