//! Evaluate: fit the rig and the detail model to a point cache and measure how well they reproduce
//! it, on held-out frames when asked (the rig fitted on the training frames, the test frames'
//! joint motion solved with the rig fixed, the detail trained on the training frames and predicted
//! from the test frames' motion, as an edited motion would give it).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::detail::differential::dif_topology;
use crate::detail::{fit_detail_model, DetailModel};
use crate::error::{Error, Result};
use crate::flow::bake::LOW_CONFIDENCE;
use crate::flow::convert::{skeleton_source, ConvertOptions};
use crate::flow::joints::{joint_errors, joint_regions, translation_use, JointErrors, JointTranslation};
use crate::flow::{read_given_skeleton, skinned_copy, InputSpec};
use crate::formats;
use crate::math::metrics::{compare, compare_vertices, ErrorReport};
use crate::math::skinning::ResidualSpace;
use crate::progress::{phase, timed, Phase};
use crate::model::{MeshAnimation, Rig, SkinningMethod, Transform};
use crate::rig::{fit_rig, solve_motion, BoneCountFit, SkeletonSource};

/// Which frames train and which test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Holdout {
    /// Fit and measure on every frame.
    #[default]
    None,
    /// Test on frames whose index is a multiple of 5 (not 0), train on the rest.
    Every5,
    /// Train on the first 80% of frames, test on the rest.
    Last20,
}

impl Holdout {
    /// (training frames, test frames) of an animation of `frames` frames (docs/DESIGN.md, "Protocols").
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

#[derive(Debug, Clone, Default)]
pub struct EvaluateOptions {
    pub input: InputSpec,
    /// Skeleton file (glTF skin, BVH, rig JSON) instead of finding one.
    pub skeleton: Option<PathBuf>,
    pub convert: ConvertOptions,
    pub holdout: Holdout,
    /// JSON object of named vertex lists: errors per region too.
    pub regions: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct RegionErrors {
    pub vertices: usize,
    pub rmse_pct: f64,
    pub max_pct: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Errors {
    pub rmse_pct: f64,
    pub max_pct: f64,
    pub per_frame_rmse_pct: Vec<f64>,
    pub per_frame_max_pct: Vec<f64>,
}

impl From<ErrorReport> for Errors {
    fn from(r: ErrorReport) -> Self {
        Errors { rmse_pct: r.rmse_pct, max_pct: r.max_pct, per_frame_rmse_pct: r.per_frame_rmse_pct, per_frame_max_pct: r.per_frame_max_pct }
    }
}

/// The detail prediction's per-frame confidence over the measured frames (1 on the training
/// motion, towards 0 beyond it): under a holdout it says whether the test motion was new.
#[derive(Debug, Clone, Serialize)]
pub struct ConfidenceSummary {
    pub mean: f64,
    pub min: f64,
    /// Frames below the confidence at which `bake` warns.
    pub low_frames: usize,
    pub per_frame: Vec<f64>,
}

impl ConfidenceSummary {
    fn of(per_frame: Vec<f64>) -> Self {
        let mean = per_frame.iter().sum::<f64>() / per_frame.len().max(1) as f64;
        let min = per_frame.iter().copied().fold(f64::INFINITY, f64::min);
        let low_frames = per_frame.iter().filter(|&&c| c < LOW_CONFIDENCE).count();
        ConfidenceSummary { mean, min: if min.is_finite() { min } else { 1.0 }, low_frames, per_frame }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Evaluation {
    pub input: String,
    pub frames: usize,
    pub vertices: usize,
    pub mode: &'static str,
    pub holdout: Holdout,
    pub train_frames: usize,
    pub test_frames: usize,
    pub bones: usize,
    pub depth: usize,
    pub roots: usize,
    pub influences: usize,
    pub method: SkinningMethod,
    /// Errors on the test frames under a holdout, on every frame otherwise.
    pub coarse: Errors,
    /// Errors on the training frames.
    pub train: Errors,
    /// Skinning plus the detail predicted from the (test frames') motion, on the same frames as `coarse`.
    pub hybrid: Errors,
    /// The detail model used (auto's choice when the model is auto).
    pub model: String,
    /// How far the measured frames' motion lies inside what the detail model was trained on.
    pub confidence: ConfidenceSummary,
    /// Errors of each region given with `regions`, on the same frames as `coarse`.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub regions: BTreeMap<String, RegionErrors>,
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub hybrid_regions: BTreeMap<String, RegionErrors>,
    /// Errors of each joint's region (the vertices it moves most), on the same frames as `coarse`.
    pub joints: Vec<JointErrors>,
    /// The joints whose distance to their parent varies per frame, and by how much.
    pub translating_joints: Vec<JointTranslation>,
    /// With `--target-error`, the whole fits that searched for the fewest bones, in order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bone_search: Vec<BoneCountFit>,
    /// Time of the rig fit and the test frames' pose solve (reading excluded).
    pub seconds: f64,
    /// Where `seconds` went: the fit's phases (segmentation, weights, pose, translation) and
    /// `test pose`, with `other` for the rest.
    pub phases: Vec<Phase>,
    /// Time of the detail model's training and prediction.
    pub detail_seconds: f64,
    pub warnings: Vec<String>,
}

/// Named vertex lists from a JSON object ({"body": [0, 1, ...], "skirt": [...]}).
pub fn read_regions(path: &Path, vertex_count: usize) -> Result<BTreeMap<String, Vec<usize>>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let map: BTreeMap<String, Vec<usize>> =
        serde_json::from_str(&text).map_err(|e| Error::format(path, None, format!("expected an object of vertex index lists: {e}")))?;
    for (name, vertices) in &map {
        if let Some(v) = vertices.iter().find(|&&v| v >= vertex_count) {
            return Err(Error::invalid(path.display().to_string(), format!("region {name} names vertex {v}, but the mesh has {vertex_count} vertices")));
        }
    }
    Ok(map)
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
    Ok((skinned_copy(anim, rig, frames, Some(&prediction.offsets), model.space)?, prediction.confidence))
}

pub fn evaluate(options: &EvaluateOptions) -> Result<Evaluation> {
    let anim = formats::read(&options.input.path, &options.input.read)?;
    let given = options.skeleton.as_deref().map(read_given_skeleton).transpose()?;
    let regions = options.regions.as_deref().map(|p| read_regions(p, anim.vertex_count)).transpose()?.unwrap_or_default();
    if options.convert.detail.space == ResidualSpace::Dif {
        // Before the rig fit, which would otherwise run for nothing.
        dif_topology(&anim)?;
    }
    let (train, test) = options.holdout.split(anim.frame_count());
    if options.holdout != Holdout::None && test.is_empty() {
        return Err(Error::usage(format!("{}: {} frames leave no test frames for the holdout", anim.name, anim.frame_count())));
    }
    let source = skeleton_source(given.as_ref(), options.convert.keep_weights, &anim)?;
    let mode = match source {
        SkeletonSource::Auto => "auto",
        SkeletonSource::Skeleton { .. } => "skeleton",
        SkeletonSource::SkeletonAndWeights { .. } => "skeleton+weights",
    };
    let bar = crate::progress::bar(3, "evaluate");
    let start = Instant::now();
    bar.set_message("fit");
    let (fitted, phases) = timed(|| -> Result<_> {
        let fit = fit_rig(&anim, Some(&train), &options.convert.fit, source)?;
        bar.inc(1);
        let test_world = if test.is_empty() { Vec::new() } else { phase("test pose", || solve_motion(&fit.rig, &anim, &test))? };
        Ok((fit, test_world))
    });
    let (fit, test_world) = fitted?;
    // What the rig costs ends here: skinning every frame and comparing is the measurement, which
    // a peer's time (Dem Bones' solve) does not include either.
    let seconds = start.elapsed().as_secs_f64();
    bar.inc(1);
    // The rig with motion on every frame: fitted on the training frames, solved on the test ones.
    let full = whole_motion(&fit.rig, &train, &test, &test_world);
    let every: Vec<usize> = (0..anim.frame_count()).collect();
    let approx = skinned_copy(&anim, &full, &every, None, ResidualSpace::Rest)?;
    let train_report = compare(&anim, &approx, Some(&train));
    let coarse = if test.is_empty() { train_report.clone() } else { compare(&anim, &approx, Some(&test)) };
    let measured = if test.is_empty() { &train } else { &test };
    // The detail: trained on the training frames only, predicted from the motion of the frames
    // measured (the test frames' solved motion under a holdout), with frame t-1 from whichever
    // side holds it, as an edited motion would give it.
    let detail_start = Instant::now();
    bar.set_message("detail");
    let model = fit_detail_model(&anim, &full, &train, &options.convert.detail)?;
    let (hybrid_anim, confidence) = hybrid(&anim, &full, &model, measured)?;
    let hybrid_report = compare(&anim, &hybrid_anim, Some(measured));
    let detail_seconds = detail_start.elapsed().as_secs_f64();
    bar.inc(1);
    let per_region = |approx: &MeshAnimation| -> BTreeMap<String, RegionErrors> {
        regions
            .iter()
            .map(|(name, vertices)| {
                let r = compare_vertices(&anim, approx, Some(measured), vertices);
                (name.clone(), RegionErrors { vertices: vertices.len(), rmse_pct: r.rmse_pct, max_pct: r.max_pct })
            })
            .collect()
    };
    let region_errors = per_region(&approx);
    let hybrid_regions = per_region(&hybrid_anim);
    let joints = joint_errors(&full.skeleton.joint_names, &joint_regions(&full), &anim, &approx, &hybrid_anim, Some(measured));
    let translating_joints = translation_use(&full, &fit.translating_joints, anim.diagonal());
    bar.finish_and_clear();
    let rig = &fit.rig;
    Ok(Evaluation {
        input: options.input.path.display().to_string(),
        frames: anim.frame_count(),
        vertices: anim.vertex_count,
        mode,
        holdout: options.holdout,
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
        joints,
        translating_joints,
        bone_search: fit.bone_search,
        seconds,
        phases,
        detail_seconds,
        warnings: fit.warnings,
    })
}
