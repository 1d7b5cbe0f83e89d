//! `skelcache convert`: a point cache to a UsdSkel rig stage with its detail model.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use crate::cli::options::{DetailArgs, FitArgs};
use crate::cli::{print_json, InputArgs};
use crate::error::{Error, Result};
use crate::flow::convert::{convert, ConvertOptions};
use crate::flow::read_given_skeleton;
use crate::formats::{self, atomic, bridge};

#[derive(Args, Debug)]
pub struct ConvertArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// The rig stage to write (.usda or .usdc).
    #[arg(short, long)]
    pub output: PathBuf,
    #[command(flatten)]
    pub fit: FitArgs,
    #[command(flatten)]
    pub detail: DetailArgs,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct Figures {
    rmse_pct: f64,
    max_pct: f64,
}

#[derive(Serialize)]
struct Report {
    input: String,
    output: String,
    frames: usize,
    vertices: usize,
    bones: usize,
    depth: usize,
    model: String,
    blend_shapes: usize,
    coarse: Figures,
    hybrid: Figures,
    seconds: f64,
    warnings: Vec<String>,
}

pub fn run(args: &ConvertArgs) -> Result<i32> {
    let ext = args.output.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if !matches!(ext.as_str(), "usd" | "usda" | "usdc") {
        return Err(Error::usage(format!("{}: the rig stage must be .usd, .usda or .usdc", args.output.display())));
    }
    let mut inputs = vec![args.input.input.as_path()];
    inputs.extend(args.input.topology.as_deref());
    atomic::refuse_overwriting_input(&args.output, &inputs)?;
    let bridge = bridge::get("convert")?;
    let anim = formats::read(&args.input.input, &args.input.read_options())?;
    let given = args.fit.skeleton.as_deref().map(read_given_skeleton).transpose()?;
    let options = ConvertOptions { fit: args.fit.fit_options(), detail: args.detail.detail_options()?, keep_weights: args.fit.keep_weights };
    let bar = crate::progress::bar(2, "convert");
    let conversion = convert(&anim, given.as_ref(), &options)?;
    bar.inc(1);
    bridge.write_rig_stage(&conversion.stage, &args.output)?;
    bar.finish_and_clear();
    let rig = &conversion.stage.rig;
    let report = Report {
        input: args.input.input.display().to_string(),
        output: args.output.display().to_string(),
        frames: anim.frame_count(),
        vertices: anim.vertex_count,
        bones: rig.skeleton.joint_count(),
        depth: rig.skeleton.depth(),
        model: conversion.model.kind().name().to_string(),
        blend_shapes: conversion.stage.detail.as_ref().map_or(0, |d| d.shape_offsets.len()),
        coarse: Figures { rmse_pct: conversion.coarse.rmse_pct, max_pct: conversion.coarse.max_pct },
        hybrid: Figures { rmse_pct: conversion.hybrid.rmse_pct, max_pct: conversion.hybrid.max_pct },
        seconds: conversion.seconds,
        warnings: conversion.warnings,
    };
    if args.json {
        print_json(&report)?;
    } else {
        for w in &report.warnings {
            eprintln!("skelcache: warning: {w}");
        }
        println!("{} -> {}", report.input, report.output);
        println!("  rig       {} bones, depth {}, {} frames, {} vertices", report.bones, report.depth, report.frames, report.vertices);
        println!("  detail    {} model, {} blend shapes", report.model, report.blend_shapes);
        println!("  coarse    rmse {:.4}%  max {:.4}% of the diagonal", report.coarse.rmse_pct, report.coarse.max_pct);
        println!("  hybrid    rmse {:.4}%  max {:.4}%", report.hybrid.rmse_pct, report.hybrid.max_pct);
        println!("  time      {:.2} s", report.seconds);
    }
    Ok(0)
}
