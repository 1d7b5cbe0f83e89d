//! `skelcache bake`, `resolve`, `fit-pose`, `validate`: the rig stage back to point caches and
//! layers. The stage is read composed (the rig plus any override layers) through pxr.

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::cli::{print_json, InputArgs};
use crate::error::{Error, Result};
use crate::flow::bake::{bake, drop_history_frames, predict_shape_weights, stored_model};
use crate::formats::{self, atomic, bridge};
use crate::model::BlendShapeData;
use crate::rig::solve_motion;

/// Frames whose confidence is below this are reported: the motion has left what the model saw.
pub const LOW_CONFIDENCE: f64 = 0.5;

fn parse_frames(text: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = text.split_once(':').ok_or_else(|| format!("{text:?}: give the range as FIRST:LAST"))?;
    let first: f64 = a.trim().parse().map_err(|_| format!("{a:?} is not a frame number"))?;
    let last: f64 = b.trim().parse().map_err(|_| format!("{b:?} is not a frame number"))?;
    if !(first.is_finite() && last.is_finite() && last >= first) {
        return Err(format!("{text:?}: the last frame must not come before the first"));
    }
    Ok((first, last))
}

/// The stage that bake and resolve read, and the frames they evaluate.
#[derive(Args, Debug)]
pub struct StageFrames {
    /// The rig stage with any edits composed in (open the top layer).
    pub stage: PathBuf,
    /// Time codes to evaluate, FIRST:LAST (default: the stage's range).
    #[arg(long, value_parser = parse_frames)]
    pub frames: Option<(f64, f64)>,
}

#[derive(Args, Debug)]
pub struct BakeArgs {
    #[command(flatten)]
    pub input: StageFrames,
    /// Point cache to write: .usd/.usda/.usdc, .abc, .pc2, .mdd, .glb, .exr (vertex animation
    /// textures), or a folder for an OBJ sequence.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Skinning only: leave the learned detail out.
    #[arg(long)]
    pub no_detail: bool,
    /// USD output: write the per-frame confidence as the primvar skelcache:confidence.
    #[arg(long)]
    pub confidence_primvar: bool,
    /// .glb output: write the rig itself (joints, skin, the detail as morph targets driven by the
    /// predicted weights) instead of one morph target per baked frame.
    #[arg(long)]
    pub glb_rig: bool,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct LowConfidence {
    frame: f64,
    confidence: f64,
}

#[derive(Serialize)]
struct BakeReport {
    stage: String,
    output: String,
    frames: usize,
    vertices: usize,
    detail: bool,
    model: Option<String>,
    low_confidence: Vec<LowConfidence>,
    seconds: f64,
}

fn low_confidence(confidence: Option<&[f64]>, start: f64) -> Vec<LowConfidence> {
    confidence
        .unwrap_or(&[])
        .iter()
        .enumerate()
        .filter(|(_, &c)| c < LOW_CONFIDENCE)
        .map(|(f, &c)| LowConfidence { frame: start + f as f64, confidence: c })
        .collect()
}

fn warn_low_confidence(low: &[LowConfidence]) {
    if let (Some(first), Some(last)) = (low.first(), low.last()) {
        let worst = low.iter().map(|l| l.confidence).fold(f64::INFINITY, f64::min);
        eprintln!(
            "skelcache: warning: {} frame(s) between {} and {} move beyond the training motion (confidence below {LOW_CONFIDENCE}, lowest {worst:.2}): their detail is extrapolated",
            low.len(),
            first.frame,
            last.frame
        );
    }
}

pub fn run_bake(args: &BakeArgs) -> Result<i32> {
    atomic::refuse_overwriting_input(&args.output, &[args.input.stage.as_path()])?;
    let bridge = bridge::get("bake")?;
    let start = Instant::now();
    // The .glb rig carries the blend shapes themselves; every other output only needs the model.
    let shapes = if args.glb_rig { BlendShapeData::Read } else { BlendShapeData::UnlessModelled };
    let stage = bridge.read_rig_stage(&args.input.stage, args.input.frames, shapes)?;
    let model = if args.no_detail { None } else { stored_model(&stage, &args.input.stage)? };
    let baked = bake(stage, &args.input.stage, model.as_ref(), !args.no_detail)?;
    let stage = &baked.stage;
    let confidence = baked.confidence.as_deref();
    let is_glb = args.output.extension().is_some_and(|e| e.eq_ignore_ascii_case("glb"));
    if args.glb_rig && !is_glb {
        return Err(Error::usage("--glb-rig needs a .glb output"));
    }
    if args.glb_rig {
        crate::formats::glb_write::write_rig(stage, baked.shape_weights.as_deref(), &args.output)?;
    } else if args.confidence_primvar && bridge::writes(&args.output) {
        bridge.write_point_cache(&baked.animation, &args.output, confidence)?;
    } else if args.confidence_primvar {
        return Err(Error::usage("--confidence-primvar needs a USD output (.usd, .usda, .usdc)"));
    } else {
        formats::write(&baked.animation, &args.output)?;
    }
    let report = BakeReport {
        stage: args.input.stage.display().to_string(),
        output: args.output.display().to_string(),
        frames: baked.animation.frame_count(),
        vertices: baked.animation.vertex_count,
        detail: !args.no_detail,
        model: baked.model.clone(),
        low_confidence: low_confidence(confidence, stage.start_frame),
        seconds: start.elapsed().as_secs_f64(),
    };
    if args.json {
        print_json(&report)?;
    } else {
        warn_low_confidence(&report.low_confidence);
        println!(
            "{} -> {}: {} frames, {} vertices, {} ({:.2} s)",
            report.stage,
            report.output,
            report.frames,
            report.vertices,
            match &report.model {
                Some(m) => format!("detail predicted by the {m} model"),
                None if args.no_detail => "skinning only".to_string(),
                None => "skinning and the stage's own blend-shape weights".to_string(),
            },
            report.seconds
        );
    }
    Ok(0)
}

#[derive(Args, Debug)]
pub struct ResolveArgs {
    #[command(flatten)]
    pub input: StageFrames,
    /// The override layer to write (.usda, .usdc): the predicted blend-shape weights only.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct ResolveReport {
    stage: String,
    output: String,
    frames: usize,
    model: String,
    low_confidence: Vec<LowConfidence>,
}

pub fn run_resolve(args: &ResolveArgs) -> Result<i32> {
    atomic::refuse_overwriting_input(&args.output, &[args.input.stage.as_path()])?;
    let bridge = bridge::get("resolve")?;
    let stage = bridge.read_rig_stage(&args.input.stage, args.input.frames, BlendShapeData::UnlessModelled)?;
    let model = stored_model(&stage, &args.input.stage)?
        .ok_or_else(|| Error::usage(format!("{}: the stage holds no detail model to resolve (convert it with skelcache convert)", args.input.stage.display())))?;
    let (weights, confidence) = predict_shape_weights(&stage, &model)?;
    let stage = drop_history_frames(stage);
    let times: Vec<f64> = (0..stage.frame_count()).map(|f| stage.start_frame + f as f64).collect();
    bridge.write_shape_weights_layer(&args.input.stage, &args.output, &times, &weights)?;
    let report = ResolveReport {
        stage: args.input.stage.display().to_string(),
        output: args.output.display().to_string(),
        frames: times.len(),
        model: model.kind().name().to_string(),
        low_confidence: low_confidence(Some(&confidence), stage.start_frame),
    };
    if args.json {
        print_json(&report)?;
    } else {
        warn_low_confidence(&report.low_confidence);
        println!("{} -> {}: blend-shape weights of {} frames from the {} model", report.stage, report.output, report.frames, report.model);
    }
    Ok(0)
}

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

#[derive(Serialize)]
struct FitPoseReport {
    rig: String,
    input: String,
    output: String,
    frames: usize,
    coarse_rmse_pct: f64,
    coarse_max_pct: f64,
    seconds: f64,
}

pub fn run_fit_pose(args: &FitPoseArgs) -> Result<i32> {
    let mut inputs = vec![args.rig.as_path(), args.input.input.as_path()];
    inputs.extend(args.input.topology.as_deref());
    atomic::refuse_overwriting_input(&args.output, &inputs)?;
    let bridge = bridge::get("fit-pose")?;
    let start = Instant::now();
    let mut stage = bridge.read_rig_stage(&args.rig, None, BlendShapeData::Read)?;
    let anim = formats::read(&args.input.input, &args.input.read_options())?;
    if anim.vertex_count != stage.rig.rest_positions.len() {
        return Err(Error::invalid(
            args.input.input.display().to_string(),
            format!("{} vertices, but the rig {} has {}: a new performance must be of the same mesh", anim.vertex_count, args.rig.display(), stage.rig.rest_positions.len()),
        ));
    }
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    stage.rig.joint_world = solve_motion(&stage.rig, &anim, &frames)?;
    stage.start_frame = anim.start_frame;
    let coarse = {
        let mut approx = anim.clone();
        for &f in &frames {
            approx.frame_mut(f).copy_from_slice(&crate::flow::skin_with_rest_offsets(&stage.rig, f, None));
        }
        crate::math::metrics::compare(&anim, &approx, None)
    };
    if let Some(model) = stored_model(&stage, &args.rig)? {
        let (weights, _) = predict_shape_weights(&stage, &model)?;
        if let Some(detail) = stage.detail.as_mut() {
            detail.shape_weights = weights;
        }
    } else if let Some(detail) = stage.detail.as_mut() {
        // Without a model the rig's own weights do not belong to the new frames.
        detail.shape_weights = vec![vec![0.0; detail.shape_offsets.len()]; frames.len()];
    }
    bridge.write_animation_layer(&args.rig, &args.output, &stage)?;
    let report = FitPoseReport {
        rig: args.rig.display().to_string(),
        input: args.input.input.display().to_string(),
        output: args.output.display().to_string(),
        frames: frames.len(),
        coarse_rmse_pct: coarse.rmse_pct,
        coarse_max_pct: coarse.max_pct,
        seconds: start.elapsed().as_secs_f64(),
    };
    if args.json {
        print_json(&report)?;
    } else {
        println!(
            "{} + {} -> {}: {} frames, skinning rmse {:.4}% max {:.4}% ({:.2} s)",
            report.rig, report.input, report.output, report.frames, report.coarse_rmse_pct, report.coarse_max_pct, report.seconds
        );
    }
    Ok(0)
}

#[derive(Args, Debug)]
pub struct ValidateArgs {
    pub stage: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Exit 0 when clean, 1 when problems were found, 2 when the stage could not be read.
pub fn run_validate(args: &ValidateArgs) -> Result<i32> {
    match bridge::get("validate") {
        Ok(bridge) => bridge.validate(&args.stage, args.json),
        Err(e) => {
            eprintln!("skelcache: error: {}: {e}", Path::new(&args.stage).display());
            Ok(2)
        }
    }
}
