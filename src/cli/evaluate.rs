//! `skelcache evaluate`: fit the coarse rig to a point cache and report how well it reproduces it,
//! on held-out frames when asked (rig fitted on the training frames, the test frames' joint motion
//! solved with the rig fixed).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use serde::Serialize;

use crate::cli::bake::LOW_CONFIDENCE;
use crate::cli::options::{DetailArgs, FitArgs};
use crate::cli::{print_json, InputArgs};
use crate::detail::{apply_offsets, fit_detail_model, DetailModel, ResidualSpace};
use crate::error::{Error, Result};
use crate::flow::convert::skeleton_source;
use crate::flow::{read_given_skeleton, skin_with_rest_offsets};
use crate::formats;
use crate::math::metrics::{compare, compare_vertices, ErrorReport};
use crate::model::{MeshAnimation, Rig, SkinningMethod, Transform};
use crate::rig::{fit_rig, solve_motion, SkeletonSource};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Holdout {
    /// Fit and measure on every frame.
    None,
    /// Test on frames whose index is a multiple of 5 (not 0), train on the rest.
    Every5,
    /// Train on the first 80% of frames, test on the rest.
    Last20,
}

impl Holdout {
    /// (training frames, test frames) of an animation of `frames` frames (DESIGN.md section 7).
    pub fn split(self, frames: usize) -> (Vec<usize>, Vec<usize>) {
        match self {
            Holdout::None => ((0..frames).collect(), Vec::new()),
            Holdout::Every5 => (0..frames).partition(|f| f % 5 != 0 || *f == 0),
            Holdout::Last20 => {
                let train = ((frames as f64 * 0.8).floor() as usize).clamp(1, frames.saturating_sub(1).max(1));
                ((0..train).collect(), (train..frames).collect())
            }
        }
    }
}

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
    #[arg(long)]
    pub json: bool,
}

#[derive(Serialize)]
struct RegionErrors {
    vertices: usize,
    rmse_pct: f64,
    max_pct: f64,
}

fn read_regions(path: &Path, vertex_count: usize) -> Result<std::collections::BTreeMap<String, Vec<usize>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let map: std::collections::BTreeMap<String, Vec<usize>> = serde_json::from_str(&text)
        .map_err(|e| Error::format(path, None, format!("expected an object of vertex index lists: {e}")))?;
    for (name, vertices) in &map {
        if let Some(v) = vertices.iter().find(|&&v| v >= vertex_count) {
            return Err(Error::invalid(
                path.display().to_string(),
                format!("region {name} names vertex {v}, but the mesh has {vertex_count} vertices"),
            ));
        }
    }
    Ok(map)
}

#[derive(Serialize)]
struct Errors {
    rmse_pct: f64,
    max_pct: f64,
    per_frame_rmse_pct: Vec<f64>,
}

impl From<ErrorReport> for Errors {
    fn from(r: ErrorReport) -> Self {
        Errors { rmse_pct: r.rmse_pct, max_pct: r.max_pct, per_frame_rmse_pct: r.per_frame_rmse_pct }
    }
}

/// The detail prediction's per-frame confidence over the measured frames (1 on the training
/// motion, towards 0 beyond it): under a holdout it says whether the test motion was new.
#[derive(Serialize)]
struct ConfidenceSummary {
    mean: f64,
    min: f64,
    /// Frames below the confidence at which `bake` warns.
    low_frames: usize,
    per_frame: Vec<f64>,
}

impl ConfidenceSummary {
    fn of(per_frame: Vec<f64>) -> Self {
        let mean = per_frame.iter().sum::<f64>() / per_frame.len().max(1) as f64;
        let min = per_frame.iter().copied().fold(f64::INFINITY, f64::min);
        let low_frames = per_frame.iter().filter(|&&c| c < LOW_CONFIDENCE).count();
        ConfidenceSummary { mean, min: if min.is_finite() { min } else { 1.0 }, low_frames, per_frame }
    }
}

#[derive(Serialize)]
struct Evaluation {
    input: String,
    frames: usize,
    vertices: usize,
    mode: &'static str,
    holdout: Holdout,
    train_frames: usize,
    test_frames: usize,
    bones: usize,
    depth: usize,
    roots: usize,
    influences: usize,
    method: SkinningMethod,
    /// Errors on the test frames under a holdout, on every frame otherwise.
    coarse: Errors,
    /// Errors on the training frames.
    train: Errors,
    /// Skinning plus the detail predicted from the (test frames') motion, on the same frames as `coarse`.
    hybrid: Errors,
    /// The detail model used (auto's choice when --model auto).
    model: String,
    /// How far the measured frames' motion lies inside what the detail model was trained on.
    confidence: ConfidenceSummary,
    /// Errors of each region given with --regions, on the same frames as `coarse`.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    regions: std::collections::BTreeMap<String, RegionErrors>,
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    hybrid_regions: std::collections::BTreeMap<String, RegionErrors>,
    /// Time of the rig fit and the test frames' pose solve (reading excluded).
    seconds: f64,
    /// Time of the detail model's training and prediction.
    detail_seconds: f64,
    warnings: Vec<String>,
}

/// The rig with joint motion on every frame: the fitted motion of `train` and the solved motion of `test`.
fn whole_motion(rig: &Rig, train: &[usize], test: &[usize], test_world: &[Transform]) -> Rig {
    let joints = rig.skeleton.joint_count();
    let frames = train.len() + test.len();
    let mut world = vec![Transform::identity(); frames * joints];
    for (i, &f) in train.iter().enumerate() {
        world[f * joints..(f + 1) * joints].copy_from_slice(&rig.joint_world[i * joints..(i + 1) * joints]);
    }
    for (i, &f) in test.iter().enumerate() {
        world[f * joints..(f + 1) * joints].copy_from_slice(&test_world[i * joints..(i + 1) * joints]);
    }
    Rig { joint_world: world, ..rig.clone() }
}

/// A copy of `anim` whose `frames` are skinning plus the detail `model` predicts from `rig`'s motion.
fn hybrid(anim: &MeshAnimation, rig: &Rig, model: &DetailModel, frames: &[usize]) -> Result<(MeshAnimation, Vec<f64>)> {
    let prediction = model.predict(rig, frames)?;
    let mut out = anim.clone();
    for (i, &f) in frames.iter().enumerate() {
        let positions = match model.space {
            ResidualSpace::Rest => skin_with_rest_offsets(rig, f, Some(prediction.frame_offsets(i))),
            ResidualSpace::World => apply_offsets(rig, f, prediction.frame_offsets(i), ResidualSpace::World)?,
        };
        out.frame_mut(f).copy_from_slice(&positions);
    }
    Ok((out, prediction.confidence))
}

pub fn run(args: &EvaluateArgs) -> Result<i32> {
    let anim = formats::read(&args.input.input, &args.input.read_options())?;
    let given = args.fit.skeleton.as_deref().map(read_given_skeleton).transpose()?;
    let regions = args.regions.as_deref().map(|p| read_regions(p, anim.vertex_count)).transpose()?.unwrap_or_default();
    let (train, test) = args.holdout.split(anim.frame_count());
    if args.holdout != Holdout::None && test.is_empty() {
        return Err(Error::usage(format!("{}: {} frames leave no test frames for --holdout", anim.name, anim.frame_count())));
    }
    let options = args.fit.fit_options();
    let detail_options = args.detail.detail_options()?;
    let source = skeleton_source(given.as_ref(), args.fit.keep_weights, &anim)?;
    let mode = match source {
        SkeletonSource::Auto => "auto",
        SkeletonSource::Skeleton { .. } => "skeleton",
        SkeletonSource::SkeletonAndWeights { .. } => "skeleton+weights",
    };
    let bar = crate::progress::bar(3, "evaluate");
    let start = Instant::now();
    bar.set_message("fit");
    let fit = fit_rig(&anim, Some(&train), &options, source)?;
    bar.inc(1);
    let test_world = if test.is_empty() { Vec::new() } else { solve_motion(&fit.rig, &anim, &test)? };
    bar.inc(1);
    // The rig with motion on every frame: fitted on the training frames, solved on the test ones.
    let full = whole_motion(&fit.rig, &train, &test, &test_world);
    let mut approx = anim.clone();
    for f in 0..anim.frame_count() {
        approx.frame_mut(f).copy_from_slice(&skin_with_rest_offsets(&full, f, None));
    }
    let train_report = compare(&anim, &approx, Some(&train));
    let coarse = if test.is_empty() { train_report.clone() } else { compare(&anim, &approx, Some(&test)) };
    let coarse_frames = if test.is_empty() { &train } else { &test };
    // The detail: trained on the training frames only, predicted from the motion of the frames
    // measured (the test frames' solved motion under a holdout), with frame t-1 from whichever
    // side holds it, as an edited motion would give it.
    let seconds = start.elapsed().as_secs_f64();
    let detail_start = Instant::now();
    bar.set_message("detail");
    let model = fit_detail_model(&anim, &full, &train, &detail_options)?;
    let (hybrid_anim, confidence) = hybrid(&anim, &full, &model, coarse_frames)?;
    let hybrid_report = compare(&anim, &hybrid_anim, Some(coarse_frames));
    let detail_seconds = detail_start.elapsed().as_secs_f64();
    bar.inc(1);
    let per_region = |approx: &MeshAnimation| -> std::collections::BTreeMap<String, RegionErrors> {
        regions
            .iter()
            .map(|(name, vertices)| {
                let r = compare_vertices(&anim, approx, Some(coarse_frames), vertices);
                (name.clone(), RegionErrors { vertices: vertices.len(), rmse_pct: r.rmse_pct, max_pct: r.max_pct })
            })
            .collect()
    };
    let region_errors = per_region(&approx);
    let hybrid_regions = per_region(&hybrid_anim);
    bar.finish_and_clear();
    let rig = &fit.rig;
    let evaluation = Evaluation {
        input: args.input.input.display().to_string(),
        frames: anim.frame_count(),
        vertices: anim.vertex_count,
        mode,
        holdout: args.holdout,
        train_frames: train.len(),
        test_frames: test.len(),
        bones: rig.skeleton.joint_count(),
        depth: rig.skeleton.depth(),
        roots: rig.skeleton.parents.iter().filter(|p| p.is_none()).count(),
        influences: rig.weights.influences,
        method: rig.method,
        coarse: coarse.into(),
        train: train_report.into(),
        hybrid: hybrid_report.into(),
        model: model.kind().name().to_string(),
        confidence: ConfidenceSummary::of(confidence),
        regions: region_errors,
        hybrid_regions,
        seconds,
        detail_seconds,
        warnings: fit.warnings,
    };
    if args.json {
        print_json(&evaluation)?;
    } else {
        for w in &evaluation.warnings {
            eprintln!("skelcache: warning: {w}");
        }
        println!("{}: {} frames, {} vertices, {} mode", evaluation.input, evaluation.frames, evaluation.vertices, mode);
        println!(
            "  rig       {} bones, depth {}, {} root(s), {} influences",
            evaluation.bones, evaluation.depth, evaluation.roots, evaluation.influences
        );
        let which = if test.is_empty() { "all frames".to_string() } else { format!("{} test frames", test.len()) };
        println!("  coarse    rmse {:.4}%  max {:.4}% of the diagonal ({which})", evaluation.coarse.rmse_pct, evaluation.coarse.max_pct);
        println!("  hybrid    rmse {:.4}%  max {:.4}% ({} detail model)", evaluation.hybrid.rmse_pct, evaluation.hybrid.max_pct, evaluation.model);
        let c = &evaluation.confidence;
        println!("  confidence mean {:.2}, lowest {:.2}, {} frame(s) below {LOW_CONFIDENCE}", c.mean, c.min, c.low_frames);
        if !test.is_empty() {
            println!("  train     rmse {:.4}%  max {:.4}%", evaluation.train.rmse_pct, evaluation.train.max_pct);
        }
        for (name, r) in &evaluation.regions {
            println!("  {name:<9} rmse {:.4}%  max {:.4}% ({} vertices)", r.rmse_pct, r.max_pct, r.vertices);
        }
        println!("  time      {:.2} s rig, {:.2} s detail", seconds, detail_seconds);
    }
    Ok(0)
}
