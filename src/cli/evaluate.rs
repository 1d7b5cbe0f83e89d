//! `skelcache evaluate`: fit the coarse rig to a point cache and report how well it reproduces it,
//! on held-out frames when asked (rig fitted on the training frames, the test frames' joint motion
//! solved with the rig fixed).

use std::path::{Path, PathBuf};
use std::time::Instant;

use clap::{Args, ValueEnum};
use serde::Serialize;

use crate::cli::{print_json, InputArgs};
use crate::error::{Error, Result};
use crate::formats::{self, gltf, Format, ReadOptions};
use crate::math::metrics::{compare, compare_vertices, ErrorReport};
use crate::math::skinning::skin;
use crate::model::{MeshAnimation, Rig, Skeleton, SkinningMethod, Transform};
use crate::rig::{fit_rig, solve_motion, FitOptions, SkeletonSource};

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
    /// Bones to find in auto mode (the maximum with --target-error).
    #[arg(long, default_value_t = 20)]
    pub bones: usize,
    /// Add bones until the RMS error is this percentage of the diagonal (at most --bones).
    #[arg(long)]
    pub target_error: Option<f64>,
    /// Most influences per vertex.
    #[arg(long, default_value_t = 4)]
    pub influences: usize,
    /// Use this file's skeleton (glTF skin, BVH) instead of finding one.
    #[arg(long)]
    pub skeleton: Option<PathBuf>,
    /// With a glTF --skeleton: keep its skin weights too and solve the motion only.
    #[arg(long)]
    pub keep_weights: bool,
    #[arg(long, value_enum, default_value_t = Holdout::None)]
    pub holdout: Holdout,
    /// Alternations of weights and motion.
    #[arg(long, default_value_t = 3)]
    pub iterations: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Evaluate with dual-quaternion skinning instead of linear blend skinning.
    #[arg(long)]
    pub dual_quaternion: bool,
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
    /// Errors of each region given with --regions, on the same frames as `coarse`.
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    regions: std::collections::BTreeMap<String, RegionErrors>,
    /// Time of the fit and the test frames' pose solve (reading excluded).
    seconds: f64,
    warnings: Vec<String>,
}

/// A given skeleton (and its bind-pose mesh and weights, when the file has them).
struct GivenSkeleton {
    skeleton: Skeleton,
    rig: Option<Rig>,
}

fn read_skeleton(path: &Path) -> Result<GivenSkeleton> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    match ext.as_str() {
        "bvh" => Ok(GivenSkeleton { skeleton: formats::bvh::read_skeleton(path)?, rig: None }),
        _ if Format::of_path(path).ok() == Some(Format::Gltf) => {
            let read = gltf::read(path, &ReadOptions::default())?;
            let rig = read.truth.ok_or_else(|| Error::usage(format!("{}: the file has no skin to take a skeleton from", path.display())))?;
            Ok(GivenSkeleton { skeleton: rig.skeleton.clone(), rig: Some(rig) })
        }
        _ => Err(Error::usage(format!("{}: a skeleton is read from a glTF skin (.gltf, .glb) or a BVH file (.bvh)", path.display()))),
    }
}

/// Skins `rig` with per-frame joint world transforms `world`, one frame per entry of `frames`,
/// into a copy of `anim`.
fn skinned(rig: &Rig, world: &[Transform], frames: &[usize], into: &mut MeshAnimation) {
    let joints = rig.skeleton.joint_count();
    let bind_inverse: Vec<Transform> =
        rig.skeleton.bind_transforms.iter().map(|b| b.try_inverse().unwrap_or_else(Transform::identity)).collect();
    for (i, &f) in frames.iter().enumerate() {
        let mats: Vec<Transform> = world[i * joints..(i + 1) * joints].iter().zip(&bind_inverse).map(|(w, b)| w * b).collect();
        let pos = skin(&rig.rest_positions, &rig.weights, &mats, rig.method);
        into.frame_mut(f).copy_from_slice(&pos);
    }
}

pub fn run(args: &EvaluateArgs) -> Result<i32> {
    let anim = formats::read(&args.input.input, &args.input.read_options())?;
    let given = args.skeleton.as_deref().map(read_skeleton).transpose()?;
    let regions = args.regions.as_deref().map(|p| read_regions(p, anim.vertex_count)).transpose()?.unwrap_or_default();
    if args.keep_weights && given.as_ref().is_none_or(|g| g.rig.is_none()) {
        return Err(Error::usage("--keep-weights needs a --skeleton file with skin weights (a glTF skin)"));
    }
    let (train, test) = args.holdout.split(anim.frame_count());
    if args.holdout != Holdout::None && test.is_empty() {
        return Err(Error::usage(format!("{}: {} frames leave no test frames for --holdout", anim.name, anim.frame_count())));
    }
    let options = FitOptions {
        bones: args.bones,
        target_rmse_pct: args.target_error,
        influences: args.influences,
        iterations: args.iterations,
        seed: args.seed,
        method: if args.dual_quaternion { SkinningMethod::DualQuaternion } else { SkinningMethod::Linear },
        ..FitOptions::default()
    };
    // The given skeleton's bind-pose mesh is used when it is this animation's mesh.
    let rest = given.as_ref().and_then(|g| g.rig.as_ref()).filter(|r| r.rest_positions.len() == anim.vertex_count);
    let (source, mode) = match &given {
        None => (SkeletonSource::Auto, "auto"),
        Some(g) if args.keep_weights => {
            let rig = rest.ok_or_else(|| Error::usage("--keep-weights: the skeleton file's mesh does not match the input's vertex count"))?;
            (SkeletonSource::SkeletonAndWeights { skeleton: &g.skeleton, weights: &rig.weights, rest: Some(&rig.rest_positions) }, "skeleton+weights")
        }
        Some(g) => (SkeletonSource::Skeleton { skeleton: &g.skeleton, rest: rest.map(|r| r.rest_positions.as_slice()) }, "skeleton"),
    };
    let bar = crate::progress::bar(3, "evaluate");
    let start = Instant::now();
    bar.set_message("fit");
    let fit = fit_rig(&anim, Some(&train), &options, source)?;
    bar.inc(1);
    let test_world = if test.is_empty() { Vec::new() } else { solve_motion(&fit.rig, &anim, &test)? };
    let seconds = start.elapsed().as_secs_f64();
    bar.inc(1);
    let mut approx = anim.clone();
    skinned(&fit.rig, &fit.rig.joint_world, &train, &mut approx);
    skinned(&fit.rig, &test_world, &test, &mut approx);
    let train_report = compare(&anim, &approx, Some(&train));
    let coarse = if test.is_empty() { train_report.clone() } else { compare(&anim, &approx, Some(&test)) };
    let coarse_frames = if test.is_empty() { &train } else { &test };
    let region_errors = regions
        .iter()
        .map(|(name, vertices)| {
            let r = compare_vertices(&anim, &approx, Some(coarse_frames), vertices);
            (name.clone(), RegionErrors { vertices: vertices.len(), rmse_pct: r.rmse_pct, max_pct: r.max_pct })
        })
        .collect();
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
        regions: region_errors,
        seconds,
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
        if !test.is_empty() {
            println!("  train     rmse {:.4}%  max {:.4}%", evaluation.train.rmse_pct, evaluation.train.max_pct);
        }
        for (name, r) in &evaluation.regions {
            println!("  {name:<9} rmse {:.4}%  max {:.4}% ({} vertices)", r.rmse_pct, r.max_pct, r.vertices);
        }
        println!("  time      {:.2} s", seconds);
    }
    Ok(0)
}
