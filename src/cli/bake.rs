//! `skelcache bake`: the command line of `flow::bake::bake_file`.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::options::OUTPUT;
use crate::cli::{print_json, StageFramesArgs};
use crate::error::Result;
use crate::flow::bake::{bake_file, low_confidence_warning, weights_outside_warning, BakeRequest};

#[derive(Args, Debug)]
pub struct BakeArgs {
    #[command(flatten)]
    pub input: StageFramesArgs,
    /// Point cache to write: .usd/.usda/.usdc, .abc, .pc2, .mdd, .glb, .exr (vertex animation
    /// textures), or a folder for an OBJ sequence.
    #[arg(help_heading = OUTPUT, short, long)]
    pub output: PathBuf,
    /// Skinning only: leave the learned detail out.
    #[arg(help_heading = OUTPUT, long)]
    pub no_detail: bool,
    /// USD output: write the per-frame confidence as the primvar skelcache:confidence.
    #[arg(help_heading = OUTPUT, long)]
    pub confidence_primvar: bool,
    /// .glb output: write the rig itself (joints, skin, the detail as morph targets driven by the
    /// predicted weights) instead of one morph target per baked frame.
    #[arg(help_heading = OUTPUT, long)]
    pub glb_rig: bool,
    /// USD output of a converted USD asset: write only the baked points and extents, at the
    /// original asset's prim paths, as an override layer to compose over the asset.
    #[arg(help_heading = OUTPUT, long)]
    pub over: bool,
    /// Also write the review report (as `skelcache report` does) to this HTML file.
    #[arg(help_heading = OUTPUT, long)]
    pub report: Option<PathBuf>,
    /// Print JSON on stdout instead of text.
    #[arg(help_heading = OUTPUT, long)]
    pub json: bool,
}

pub fn run(args: &BakeArgs) -> Result<i32> {
    let request = BakeRequest {
        input: args.input.request(),
        output: args.output.clone(),
        no_detail: args.no_detail,
        confidence_primvar: args.confidence_primvar,
        glb_rig: args.glb_rig,
        over: args.over,
        report: args.report.clone(),
    };
    let report = bake_file(&request)?;
    if args.json {
        return print_json(&report).map(|_| 0);
    }
    let warnings = [low_confidence_warning(&report.low_confidence), weights_outside_warning(&report.weights_outside)].into_iter().flatten();
    for warning in report.warnings.iter().cloned().chain(warnings) {
        crate::cli::terminal::warning(warning);
    }
    let detail = match &report.model {
        Some(m) => format!("detail predicted by the {m} model"),
        None if args.no_detail => "skinning only".to_string(),
        None => "skinning and the stage's own blend-shape weights".to_string(),
    };
    println_shown!("{} -> {}: {} frames, {} vertices, {detail} ({:.2} s)", report.stage, report.output, report.frames, report.vertices, report.seconds);
    if let Some(r) = &report.report {
        println_shown!("  {}", crate::cli::report::describe(r));
    }
    Ok(0)
}
