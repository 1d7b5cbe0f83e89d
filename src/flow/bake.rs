//! Bake: a (possibly edited) rig stage back to a point cache. The detail model predicts the
//! blend-shape weights from the stage's joint motion, so the detail follows the edit; skinning of
//! the rest mesh plus the detail gives the points, exactly as UsdSkel evaluates the stage with
//! those weights.

use std::path::Path;

use rayon::prelude::*;

use crate::detail::{io as model_io, DetailModel};
use crate::error::{Error, Result};
use crate::flow::convert::detail_shape_weights;
use crate::flow::skin_all_with_rest_offsets;
use crate::model::{MeshAnimation, RigStage};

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
    let model = model_io::model_from_bytes(&detail.model_payload, path)?;
    model.check_rig(&stage.rig).map_err(|e| Error::invalid(path.display().to_string(), e.to_string()))?;
    if model.basis.component_count() + 1 != detail.shape_count {
        return Err(Error::invalid(
            path.display().to_string(),
            format!("the detail model has {} basis shapes but the mesh has {} detail blend shapes", model.basis.component_count() + 1, detail.shape_count),
        ));
    }
    Ok(Some(model))
}

/// Blend-shape weights and confidence the stored model predicts for the stage's frames after its
/// `history_frames` (which only feed the features of the frames after them).
pub fn predict_shape_weights(stage: &RigStage, model: &DetailModel) -> Result<(Vec<Vec<f32>>, Vec<f64>)> {
    let frames: Vec<usize> = (stage.history_frames.min(stage.frame_count())..stage.frame_count()).collect();
    let prediction = model.predict(&stage.rig, &frames)?;
    Ok((detail_shape_weights(&prediction.coefficients), prediction.confidence))
}

/// `stage` without its `history_frames`: the frames the caller asked for.
pub fn drop_history_frames(mut stage: RigStage) -> RigStage {
    let (count, joints) = (stage.history_frames, stage.rig.skeleton.joint_count());
    stage.rig.joint_world.drain(..(count * joints).min(stage.rig.joint_world.len()));
    stage.start_frame += count as f64;
    if let Some(detail) = stage.detail.as_mut() {
        detail.shape_weights.drain(..count.min(detail.shape_weights.len()));
    }
    stage.history_frames = 0;
    stage
}

/// Writes into `out` the rest-space detail offsets of blend shapes `shapes` at `weights`.
fn blend_into(out: &mut [[f32; 3]], shapes: &[Vec<[f32; 3]>], weights: &[f32]) {
    for (shape, &w) in shapes.iter().zip(weights) {
        if w != 0.0 {
            for (o, d) in out.iter_mut().zip(shape) {
                for k in 0..3 {
                    o[k] += w * d[k];
                }
            }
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
            let prediction = model.predict(&stage.rig, &frames)?;
            (Some(prediction.offsets), Some(detail_shape_weights(&prediction.coefficients)), Some(prediction.confidence))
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
    let positions = skin_all_with_rest_offsets(&stage.rig, offsets);
    let mut animation = MeshAnimation::from_flat(stage.name.clone(), Some(stage.topology.clone()), positions, vertices, stage.fps, stage.start_frame)?;
    animation.up_axis = stage.up_axis;
    animation.meters_per_unit = stage.meters_per_unit;
    Ok(Baked { stage, animation, shape_weights: weights, confidence, model: model.map(|m| m.kind().name().to_string()) })
}
