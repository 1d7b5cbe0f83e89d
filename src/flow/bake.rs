//! Bake: a (possibly edited) rig stage back to a point cache. The detail model predicts the
//! blend-shape weights from the stage's joint motion, so the detail follows the edit; skinning of
//! the rest mesh plus the detail gives the points, exactly as UsdSkel evaluates the stage with
//! those weights.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::Serialize;

use crate::detail::{io as model_io, DetailModel};
use crate::error::{Error, Result};
use crate::flow::convert::detail_shape_weights;
use crate::math::skinning::{skin_all_with_offsets, ResidualSpace};
use crate::formats::{self, bridge};
use crate::model::{BlendShape, BlendShapeData, MeshAnimation, RigStage};
use crate::progress::{phase, timed, try_task, Phase};

/// Frames whose confidence is below this are reported: the motion has left what the model saw.
pub const LOW_CONFIDENCE: f64 = 0.5;

pub struct Baked {
    /// The stage over the baked frames (the history frames dropped).
    pub stage: RigStage,
    pub animation: MeshAnimation,
    /// Blend-shape weights used per frame (predicted, or the stage's own without a model).
    pub shape_weights: Option<Vec<Vec<f32>>>,
    /// Per-frame confidence of the detail prediction (1 inside the training motion, towards 0 outside).
    pub confidence: Option<Vec<f64>>,
    /// Name of the detail model that predicted the weights.
    pub model: Option<String>,
}

/// The detail model stored in the stage, checked against its rig; None when the stage has none.
pub fn stored_model(stage: &RigStage, path: &Path) -> Result<Option<DetailModel>> {
    let Some(detail) = &stage.detail else { return Ok(None) };
    if detail.model_payload.is_empty() {
        return Ok(None);
    }
    if detail.shape_offsets.len() != detail.shape_count {
        return Err(Error::invalid(path.display().to_string(), "the detail model's basis (the mesh's detail blend shapes) was not read"));
    }
    let model = model_io::model_from_bytes(&detail.model_payload, path, Some(&detail.shape_offsets))?;
    model.check_rig(&stage.rig).map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))?;
    Ok(Some(model))
}

/// Blend-shape weights and confidence the stored model predicts for the stage's frames after its
/// `history_frames` (which only feed the features of the frames after them).
pub fn predict_shape_weights(stage: &RigStage, model: &DetailModel) -> Result<(Vec<Vec<f32>>, Vec<f64>)> {
    let frames: Vec<usize> = (stage.history_frames.min(stage.frame_count())..stage.frame_count()).collect();
    let prediction = model.predict(&stage.rig, &frames)?;
    Ok((detail_shape_weights(&prediction.weights), prediction.confidence))
}

/// `stage` without its `history_frames`: the frames the caller asked for.
pub fn drop_history_frames(mut stage: RigStage) -> RigStage {
    let (count, joints) = (stage.history_frames, stage.rig.skeleton.joint_count());
    stage.rig.joint_world.drain(..(count * joints).min(stage.rig.joint_world.len()));
    stage.start_frame = stage.time_code(count.min(stage.frame_count()));
    if let Some(times) = stage.sample_times.as_mut() {
        times.drain(..count.min(times.len()));
    }
    if let Some(detail) = stage.detail.as_mut() {
        detail.shape_weights.drain(..count.min(detail.shape_weights.len()));
    }
    stage.history_frames = 0;
    stage
}

/// Writes into `out` the rest-space detail offsets of blend shapes `shapes` at `weights`.
fn blend_into(out: &mut [[f32; 3]], shapes: &[BlendShape], weights: &[f32]) {
    for (shape, &w) in shapes.iter().zip(weights) {
        if w != 0.0 {
            shape.add_into(out, w);
        }
    }
}

/// Bakes the frames of `stage` after its `history_frames`, with the detail `model` predicts (its
/// `stored_model`), else with the stage's authored blend-shape weights when `with_detail`, else
/// skinning only.
pub fn bake(stage: RigStage, path: &Path, model: Option<&DetailModel>, with_detail: bool) -> Result<Baked> {
    if stage.frame_count() <= stage.history_frames {
        return Err(Error::invalid(path.display().to_string(), "the stage has no frames to bake"));
    }
    let (offsets, weights, confidence) = match model {
        Some(model) => {
            let frames: Vec<usize> = (stage.history_frames..stage.frame_count()).collect();
            let prediction = try_task("detail prediction", Some(frames.len() as u64), "frames", |task| {
                let predicted = phase("detail prediction", || model.predict(&stage.rig, &frames));
                task.complete();
                predicted
            })?;
            (Some(prediction.offsets), Some(detail_shape_weights(&prediction.weights)), Some(prediction.confidence))
        }
        None => (None, None, None),
    };
    let stage = drop_history_frames(stage);
    let frames = stage.frame_count();
    // Rest-space detail, frame after frame: the model's own reconstruction (mean + basis .
    // coefficients, the blend shapes at the predicted weights), or the stage's authored weights
    // without a model.
    let vertices = stage.rig.rest_positions.len();
    let (offsets, weights) = match (offsets, &stage.detail) {
        (Some(offsets), _) => (Some(offsets), weights),
        (None, Some(detail)) if with_detail => {
            let mut offsets = vec![[0.0f32; 3]; frames * vertices];
            offsets
                .par_chunks_mut(vertices.max(1))
                .zip(&detail.shape_weights)
                .for_each(|(out, w)| blend_into(out, &detail.shape_offsets, w));
            (Some(offsets), Some(detail.shape_weights.clone()))
        }
        _ => (None, None),
    };
    let skinning = crate::progress::task("skinning", Some(frames as u64), "frames");
    let positions = phase("skinning", || skin_all_with_offsets(&stage.rig, offsets, ResidualSpace::Rest));
    skinning.finish();
    let mut animation = MeshAnimation::from_flat(stage.name.clone(), Some(stage.topology.clone()), positions, vertices, stage.fps, stage.start_frame)?;
    animation.up_axis = stage.up_axis;
    animation.meters_per_unit = stage.meters_per_unit;
    animation.sample_times = stage.sample_times.clone();
    animation.frames_per_second = stage.frames_per_second;
    animation.pieces = stage.pieces.clone();
    animation.source = stage.source.clone();
    animation.render = stage.render.clone();
    Ok(Baked { stage, animation, shape_weights: weights, confidence, model: model.map(|m| m.kind().name().to_string()) })
}

/// The stage a bake or a resolve reads, and the frames it evaluates.
#[derive(Debug, Clone, Default)]
pub struct StageFrames {
    /// The rig stage with any edits composed in (the top layer).
    pub stage: PathBuf,
    /// Time codes to evaluate, (first, last); None: the stage's range.
    pub frames: Option<(f64, f64)>,
}

/// A whole bake: read the composed stage, bake it, write the point cache.
#[derive(Debug, Clone, Default)]
pub struct BakeRequest {
    pub input: StageFrames,
    /// Point cache to write: .usd/.usda/.usdc, .abc, .pc2, .mdd, .glb, .exr, or a folder for OBJs.
    pub output: PathBuf,
    /// Skinning only: leave the learned detail out.
    pub no_detail: bool,
    /// USD output: write the per-frame confidence as the primvar skelcache:confidence.
    pub confidence_primvar: bool,
    /// .glb output: write the rig itself instead of one morph target per baked frame.
    pub glb_rig: bool,
    /// USD output: only the baked points, as an override layer for the asset the rig came from.
    pub over: bool,
    /// Also write the review report of the bake (flow::report) here.
    pub report: Option<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct LowConfidence {
    pub frame: f64,
    pub confidence: f64,
}

/// The frames (at their time codes `times`) whose confidence is below `LOW_CONFIDENCE`.
pub fn low_confidence(confidence: Option<&[f64]>, times: &[f64]) -> Vec<LowConfidence> {
    confidence
        .unwrap_or(&[])
        .iter()
        .zip(times)
        .filter(|(&c, _)| c < LOW_CONFIDENCE)
        .map(|(&c, &t)| LowConfidence { frame: t, confidence: c })
        .collect()
}

/// The warning a bake or a resolve prints for `low` frames, or None.
pub fn low_confidence_warning(low: &[LowConfidence]) -> Option<String> {
    let (first, last) = (low.first()?, low.last()?);
    let worst = low.iter().map(|l| l.confidence).fold(f64::INFINITY, f64::min);
    Some(format!(
        "{} frame(s) between {} and {} move beyond the training motion (confidence below {LOW_CONFIDENCE}, lowest {worst:.2}): their detail is extrapolated",
        low.len(),
        first.frame,
        last.frame
    ))
}

/// A frame whose blend-shape weights leave [0, 1]: DCCs that clamp a shape weight to its slider
/// (Blender: 0..1) show other detail there than UsdSkel and this bake.
#[derive(Debug, Clone, Serialize)]
pub struct WeightsOutside {
    pub frame: f64,
    pub lowest: f64,
    pub highest: f64,
}

/// The frames (at their time codes `times`) whose weights leave [0, 1].
pub fn weights_outside(weights: Option<&[Vec<f32>]>, times: &[f64]) -> Vec<WeightsOutside> {
    weights
        .unwrap_or(&[])
        .iter()
        .zip(times)
        .filter_map(|(w, &t)| {
            let (lowest, highest) = w.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x as f64), hi.max(x as f64)));
            (lowest < 0.0 || highest > 1.0).then_some(WeightsOutside { frame: t, lowest, highest })
        })
        .collect()
}

/// The warning a bake or a resolve prints for `outside` frames, or None.
pub fn weights_outside_warning(outside: &[WeightsOutside]) -> Option<String> {
    let (first, last) = (outside.first()?, outside.last()?);
    let lowest = outside.iter().map(|o| o.lowest).fold(f64::INFINITY, f64::min);
    let highest = outside.iter().map(|o| o.highest).fold(f64::NEG_INFINITY, f64::max);
    Some(format!(
        "{} frame(s) between {} and {} have blend-shape weights outside [0, 1] (lowest {lowest:.2}, highest {highest:.2}): a DCC that clamps shape weights (Blender: 0..1) shows less detail there than this bake",
        outside.len(),
        first.frame,
        last.frame
    ))
}

#[derive(Debug, Clone, Serialize)]
pub struct BakeReport {
    pub stage: String,
    pub output: String,
    pub frames: usize,
    pub vertices: usize,
    pub detail: bool,
    pub model: Option<String>,
    pub low_confidence: Vec<LowConfidence>,
    pub weights_outside: Vec<WeightsOutside>,
    /// What the output does not carry (meshes merged into one point cache, sample times it
    /// cannot hold).
    pub warnings: Vec<String>,
    pub seconds: f64,
    /// Wall time per phase (reading the stage, the model, prediction, skinning, writing), in run order.
    pub phases: Vec<Phase>,
    /// The review report written with `report` (flow::report).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub report: Option<super::report::ReportSummary>,
}

/// Reads the composed stage of `input` (its blend shapes as `shapes` says) and bakes it with the
/// detail its stored model predicts (`with_detail`), or skinning only.
pub fn bake_stage(input: &StageFrames, shapes: BlendShapeData, with_detail: bool) -> Result<Baked> {
    let path = input.stage.as_path();
    let stage = try_task("read", None, "frames", |task| -> Result<_> {
        let stage = phase("read", || bridge::get("bake")?.read_rig_stage(path, input.frames, shapes))?;
        task.inc(stage.frame_count() as u64);
        Ok(stage)
    })?;
    let model = if with_detail { try_task("model", None, "", |_| phase("model", || stored_model(&stage, path)))? } else { None };
    bake(stage, path, model.as_ref(), with_detail)
}

pub fn bake_file(request: &BakeRequest) -> Result<BakeReport> {
    let path = request.input.stage.as_path();
    super::refuse_overwriting_inputs(&request.output, &[path])?;
    formats::output_format(&request.output)?;
    let is_glb = crate::formats::extension(&request.output) == "glb";
    if request.glb_rig && !is_glb {
        return Err(Error::usage("--glb-rig needs a .glb output"));
    }
    if request.confidence_primvar && !bridge::writes(&request.output) {
        return Err(Error::usage("--confidence-primvar needs a USD output (.usd, .usda, .usdc)"));
    }
    if request.over && !formats::is_usd_layer(&request.output) {
        return Err(Error::usage("--over writes a USD override layer: give a .usd, .usda or .usdc output"));
    }
    if let Some(report) = &request.report {
        super::report::check_output(report, &[path, request.output.as_path()])?;
    }
    let start = Instant::now();
    // The .glb rig carries the blend shapes themselves; every other output needs the model's
    // basis (the shapes' offsets) only, and a bake without detail nothing of them.
    let shapes = match (request.glb_rig, request.no_detail) {
        (true, _) => BlendShapeData::Read,
        (false, true) => BlendShapeData::NamesOnly,
        (false, false) => BlendShapeData::UnlessModelled,
    };
    let bridge = bridge::get("bake")?;
    let (baked, phases) = timed(|| -> Result<Baked> {
        let baked = bake_stage(&request.input, shapes, !request.no_detail)?;
        let confidence = baked.confidence.as_deref();
        try_task("write", None, "", |_| phase("write", || {
            if request.glb_rig {
                formats::glb_write::write_rig(&baked.stage, baked.shape_weights.as_deref(), &request.output)
            } else if request.confidence_primvar || request.over {
                bridge.write_point_cache(&baked.animation, &request.output, confidence.filter(|_| request.confidence_primvar), request.over)
            } else {
                formats::write(&baked.animation, &request.output)
            }
        }))?;
        Ok(baked)
    });
    let baked = baked?;
    let confidence = baked.confidence.as_deref();
    let seconds = start.elapsed().as_secs_f64();
    let report = match &request.report {
        Some(out) => Some(super::report::write_report(&super::report::ReportSources { stage: path, baked: &baked, input: None, edit: None }, out, None, None)?),
        None => None,
    };
    Ok(BakeReport {
        report,
        stage: path.display().to_string(),
        output: request.output.display().to_string(),
        frames: baked.animation.frame_count(),
        vertices: baked.animation.vertex_count,
        detail: !request.no_detail,
        model: baked.model.clone(),
        low_confidence: low_confidence(confidence, &baked.stage.time_codes()),
        weights_outside: weights_outside(baked.shape_weights.as_deref(), &baked.stage.time_codes()),
        warnings: formats::carry_warnings(&baked.animation, &request.output),
        seconds,
        phases,
    })
}
