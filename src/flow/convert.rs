//! Convert: a point cache to a rig stage. Fit the rig (coarse), learn the detail from the residual
//! (fine), and express the detail as UsdSkel blend shapes (`detail::shapes`): shape 0 is the mean
//! residual (weight 1 on every frame), shapes 1..k the basis, weighted in [0, 1] by the model's
//! predictions over the training motion.

use std::path::PathBuf;
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::detail::io::{self as model_io, BasisStorage};
use crate::detail::{fit_detail_model, DetailModel, DetailOptions, ModelKind, ResidualSpace};
use crate::error::{Error, Result};
use crate::flow::bake::{bake_stage, StageFrames};
use crate::flow::joints::{translation_use, JointTranslation};
use crate::flow::report::{check_output, write_report, ReportSources, ReportSummary};
use crate::flow::{read_given_skeleton, GivenSkeleton, InputSpec};
use crate::formats::bridge::StageBytes;
use crate::formats::{self, bridge};
use crate::math::skinning::skin_with_offsets;
use crate::math::metrics::{compare_in_chunks, ErrorReport};
use crate::model::rig_stage::usd_joint_names;
use crate::model::{BlendShapeData, DetailLayer, MeshAnimation, Rig, RigStage};
use crate::progress::{phase, timed, try_task, Phase};
use crate::rig::{fit_rig, BoneCountFit, FitOptions, SkeletonSource};

/// Chunks of frames in which `convert` makes the detail offsets to measure the hybrid error: a
/// chunk's offsets and skinned meshes (2 x 12 bytes a point) are a quarter of the cache's size.
/// Each chunk rebuilds the shapes' point groups, so their count stays fixed, and a chunk has at
/// least 16 frames.
const MEASURE_CHUNKS: usize = 8;

#[derive(Debug, Clone, Default)]
pub struct ConvertOptions {
    pub fit: FitOptions,
    pub detail: DetailOptions,
    /// With a given skeleton that has weights: keep them and solve the motion only.
    pub keep_weights: bool,
}

pub struct Conversion {
    pub stage: RigStage,
    /// Skinning alone against the input, every frame.
    pub coarse: ErrorReport,
    /// Skinning plus the predicted detail against the input, every frame.
    pub hybrid: ErrorReport,
    pub model: DetailModel,
    /// Joints whose distance to their parent is solved per frame (`RigFit::translating_joints`).
    pub translating_joints: Vec<usize>,
    /// `RigFit::bone_search`.
    pub bone_search: Vec<BoneCountFit>,
    pub warnings: Vec<String>,
}

/// The skeleton source for `given` (None: auto), checking that a kept rig fits `anim`.
pub fn skeleton_source<'a>(given: Option<&'a GivenSkeleton>, keep_weights: bool, anim: &MeshAnimation) -> Result<SkeletonSource<'a>> {
    let rest = given.and_then(|g| g.rig.as_ref()).filter(|r| r.rest_positions.len() == anim.vertex_count);
    match given {
        None if keep_weights => Err(Error::usage("--keep-weights needs a --skeleton file with skin weights (a glTF skin)")),
        None => Ok(SkeletonSource::Auto),
        Some(g) if keep_weights => {
            let rig = rest.ok_or_else(|| Error::usage("--keep-weights: the skeleton file's mesh does not match the input's vertex count"))?;
            Ok(SkeletonSource::SkeletonAndWeights { skeleton: &g.skeleton, weights: &rig.weights, rest: Some(&rig.rest_positions) })
        }
        Some(g) => Ok(SkeletonSource::Skeleton { skeleton: &g.skeleton, rest: rest.map(|r| r.rest_positions.as_slice()) }),
    }
}

/// The weights of every detail blend shape per frame for predicted ones: shape 0 always at 1.
pub fn detail_shape_weights(weights: &[Vec<f64>]) -> Vec<Vec<f32>> {
    weights.iter().map(|c| std::iter::once(1.0f32).chain(c.iter().map(|&x| x as f32)).collect()).collect()
}

pub fn convert(anim: &MeshAnimation, given: Option<&GivenSkeleton>, options: &ConvertOptions) -> Result<Conversion> {
    if options.detail.space != ResidualSpace::Rest {
        return Err(Error::usage("a rig stage stores the detail as rest-space blend shapes: convert needs --space rest"));
    }
    // Before the fit: a missing mesh is the first thing to say, not the last.
    let topology = anim.topology.clone().ok_or_else(|| {
        Error::usage(format!("{}: the point cache has no faces; give --topology MESH.obj so the rig has a mesh", anim.name))
    })?;
    let source = skeleton_source(given, options.keep_weights, anim)?;
    let fit = crate::progress::try_task("rig fit", None, "iterations", |_| fit_rig(anim, None, &options.fit, source))?;
    let mut rig: Rig = fit.rig;
    // The stage spells joints as USD identifiers; the model must know them by the same names.
    rig.skeleton.joint_names = usd_joint_names(&rig.skeleton.joint_names);
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    let model = try_task("detail training", None, "iterations", |_| fit_detail_model(anim, &rig, &frames, &options.detail))?;
    let (weights, _) = try_task("detail prediction", Some(frames.len() as u64), "frames", |task| {
        let predicted = phase("detail prediction", || model.predict_rig_weights(&rig, &frames));
        task.complete();
        predicted
    })?;
    // The offsets a chunk of frames at a time: all of them at once would hold the cache again.
    let (coarse, hybrid) = phase("measure", || {
        let skinned = |range: std::ops::Range<usize>, offsets: Option<&[[f32; 3]]>| -> Vec<Vec<[f32; 3]>> {
            let v = anim.vertex_count;
            let meshes = range.clone().into_par_iter().map(|i| skin_with_offsets(&rig, frames[i], offsets.map(|o| &o[(i - range.start) * v..(i - range.start + 1) * v]), ResidualSpace::Rest)).collect();
            crate::progress::advance("frames", range.len() as u64);
            meshes
        };
        let chunk = frames.len().div_ceil(MEASURE_CHUNKS).max(16);
        let measure = |name, offsets: bool| {
            let task = crate::progress::task(name, Some(frames.len() as u64), "frames");
            let report = compare_in_chunks(anim, &frames, chunk, |range| match offsets {
                false => skinned(range, None),
                true => skinned(range.clone(), Some(&model.offsets_of(&weights[range]))),
            });
            task.finish();
            report
        };
        (measure("measure rig", false), measure("measure rig+detail", true))
    });
    let (shape_offsets, shape_weights) = (model.basis.shapes(), detail_shape_weights(&weights));
    let detail = DetailLayer {
        shape_count: shape_offsets.len(),
        shape_offsets,
        shape_weights,
        model_payload: phase("model payload", || model_io::model_to_bytes(&model, BasisStorage::BlendShapes)),
        model_type: model.kind(),
        weight_offset: model.basis.weight_offset.clone(),
        weight_scale: model.basis.weight_scale.clone(),
        rotation_feature: model.features.rotation,
        history: model.features.history,
        residual_space: model.space,
        training_range: (anim.time_code(0), anim.time_code(anim.frame_count() - 1)),
        training_rmse_pct: hybrid.rmse_pct,
    };
    let stage = RigStage {
        rig,
        topology,
        fps: anim.fps,
        start_frame: anim.start_frame,
        history_frames: 0,
        up_axis: anim.up_axis,
        meters_per_unit: anim.meters_per_unit,
        name: anim.name.clone(),
        detail: Some(detail),
        sample_times: anim.sample_times.clone(),
        frames_per_second: anim.frames_per_second,
        pieces: anim.pieces.clone(),
        source: anim.source.clone(),
        render: None,
    };
    let mut warnings = anim.warnings.clone();
    if anim.sample_times.as_deref().is_some_and(|t| !evenly_spaced(t)) && model.features.history > 1 {
        warnings.push(format!(
            "{}: the samples are unevenly spaced (sub-frame samples): the detail model looks back {} samples, not a fixed time, so a bake at other sample times predicts from differently spaced history",
            anim.name, model.features.history - 1
        ));
    }
    if model.features != options.detail.features && model.kind() != ModelKind::None {
        warnings.push(format!(
            "{}: the rig has one bone (no joint below a root): the detail model learns from the root's motion over {} frames (--root-motion true)",
            anim.name, model.features.history
        ));
    }
    warnings.extend(fit.warnings);
    Ok(Conversion { stage, coarse, hybrid, model, translating_joints: fit.translating_joints, bone_search: fit.bone_search, warnings })
}

/// True when consecutive `times` are equally far apart.
fn evenly_spaced(times: &[f64]) -> bool {
    let step = match times {
        [a, b, ..] => b - a,
        _ => return true,
    };
    times.windows(2).all(|w| ((w[1] - w[0]) - step).abs() <= 1e-9 * step.abs().max(1.0))
}

/// A whole conversion: read the cache, convert it, write the rig stage.
#[derive(Debug, Clone, Default)]
pub struct ConvertRequest {
    pub input: InputSpec,
    /// The rig stage to write (.usd, .usda, .usdc).
    pub output: PathBuf,
    /// Skeleton file (glTF skin, BVH, rig JSON) instead of finding one.
    pub skeleton: Option<PathBuf>,
    pub options: ConvertOptions,
    /// Also write the review report of the stage written (flow::report), measured against the input.
    pub report: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Figures {
    pub rmse_pct: f64,
    pub max_pct: f64,
}

impl From<&ErrorReport> for Figures {
    fn from(r: &ErrorReport) -> Self {
        Figures { rmse_pct: r.rmse_pct, max_pct: r.max_pct }
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ConvertReport {
    pub input: String,
    pub output: String,
    pub frames: usize,
    pub vertices: usize,
    pub bones: usize,
    pub depth: usize,
    /// The joints whose distance to their parent varies per frame, and by how much.
    pub translating_joints: Vec<JointTranslation>,
    /// With `--target-error`, the whole fits that searched for the fewest bones, in order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub bone_search: Vec<BoneCountFit>,
    pub model: String,
    pub blend_shapes: usize,
    /// The stage's bytes, per part.
    pub stage_bytes: StageBytes,
    /// The input's frames as a float32 point cache (a PC2 file: 32-byte header, 12 bytes per
    /// point and frame), what the stage replaces.
    pub point_cache_bytes: u64,
    /// stage_bytes.stage / point_cache_bytes.
    pub size_ratio: f64,
    pub coarse: Figures,
    pub hybrid: Figures,
    pub seconds: f64,
    /// Wall time per phase of the whole command (reading and writing included), in run order.
    pub phases: Vec<Phase>,
    pub warnings: Vec<String>,
    /// The review report written with `report`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<ReportSummary>,
}

pub fn convert_file(request: &ConvertRequest) -> Result<ConvertReport> {
    if !formats::is_usd_layer(&request.output) {
        return Err(Error::usage(format!("{}: the rig stage must be .usd, .usda or .usdc", request.output.display())));
    }
    let mut inputs = request.input.files();
    inputs.extend(request.skeleton.as_deref());
    super::refuse_overwriting_inputs(&request.output, &inputs)?;
    if let Some(report) = &request.report {
        inputs.push(&request.output);
        check_output(report, &inputs)?;
    }
    let bridge = bridge::get("convert")?;
    let started = Instant::now();
    let (converted, phases) = timed(|| -> Result<_> {
        let (anim, given) = try_task("read", None, "frames", |task| -> Result<_> {
            let anim = phase("read", || formats::read(&request.input.path, &request.input.read))?;
            task.inc(anim.frame_count() as u64);
            Ok((anim, phase("read", || request.skeleton.as_deref().map(read_given_skeleton).transpose())?))
        })?;
        let mut conversion = convert(&anim, given.as_ref(), &request.options)?;
        // glTF states each mesh's UVs and material; the rig stage carries them.
        if formats::Format::of_path(&request.input.path)? == formats::Format::Gltf {
            conversion.stage.render = Some(phase("read", || formats::gltf::read_render(&request.input.path))?);
        }
        let stage_bytes = try_task("write", None, "", |_| phase("write", || bridge.write_rig_stage(&conversion.stage, &request.output)))?;
        Ok((anim, conversion, stage_bytes))
    });
    let (anim, conversion, stage_bytes) = converted?;
    // The report shows the stage as written, read back and baked as `bake` would (outside `timed`:
    // its phases are not the conversion's).
    let report = match &request.report {
        Some(out) => {
            let baked = bake_stage(&StageFrames { stage: request.output.clone(), frames: None }, BlendShapeData::UnlessModelled, true)?;
            Some(write_report(&ReportSources { stage: &request.output, baked: &baked, input: Some(&anim), edit: None }, out, None, None)?)
        }
        None => None,
    };
    let rig = &conversion.stage.rig;
    let point_cache_bytes = 32 + 12 * (anim.vertex_count * anim.frame_count()) as u64;
    Ok(ConvertReport {
        input: request.input.path.display().to_string(),
        output: request.output.display().to_string(),
        frames: anim.frame_count(),
        vertices: anim.vertex_count,
        bones: rig.skeleton.joint_count(),
        depth: rig.skeleton.depth(),
        translating_joints: translation_use(rig, &conversion.translating_joints, anim.diagonal()),
        bone_search: conversion.bone_search.clone(),
        model: conversion.model.kind().name().to_string(),
        blend_shapes: conversion.stage.detail.as_ref().map_or(0, |d| d.shape_offsets.len()),
        stage_bytes,
        point_cache_bytes,
        size_ratio: stage_bytes.stage as f64 / point_cache_bytes as f64,
        coarse: (&conversion.coarse).into(),
        hybrid: (&conversion.hybrid).into(),
        seconds: started.elapsed().as_secs_f64(),
        phases,
        warnings: conversion.warnings,
        report,
    })
}
