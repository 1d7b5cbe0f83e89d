//! Resolve: the blend-shape weights the stage's detail model predicts for its (edited) motion,
//! written as an override layer, so that any UsdSkel client shows the detail of the edit.

use serde::Serialize;

use std::path::PathBuf;

use crate::error::{Error, Result};
use crate::flow::bake::{drop_history_frames, low_confidence, predict_shape_weights, stored_model, weights_outside, LowConfidence, StageFrames, WeightsOutside};
use crate::formats::bridge;
use crate::model::BlendShapeData;

#[derive(Debug, Clone, Default)]
pub struct ResolveRequest {
    pub input: StageFrames,
    /// The override layer to write (.usda, .usdc): the predicted blend-shape weights only.
    pub output: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
pub struct ResolveReport {
    pub stage: String,
    pub output: String,
    pub frames: usize,
    pub model: String,
    pub low_confidence: Vec<LowConfidence>,
    pub weights_outside: Vec<WeightsOutside>,
}

pub fn resolve_file(request: &ResolveRequest) -> Result<ResolveReport> {
    let path = request.input.stage.as_path();
    super::refuse_overwriting_inputs(&request.output, &[path])?;
    let bridge = bridge::get("resolve")?;
    let stage = bridge.read_rig_stage(path, request.input.frames, BlendShapeData::UnlessModelled)?;
    let model = stored_model(&stage, path)?
        .ok_or_else(|| Error::usage(format!("{}: the stage holds no detail model to resolve (convert it with skelcache convert)", path.display())))?;
    let (weights, confidence) = predict_shape_weights(&stage, &model)?;
    let stage = drop_history_frames(stage);
    let times = stage.time_codes();
    bridge.write_shape_weights_layer(path, &request.output, &times, &weights)?;
    Ok(ResolveReport {
        stage: path.display().to_string(),
        output: request.output.display().to_string(),
        frames: times.len(),
        model: model.kind().name().to_string(),
        low_confidence: low_confidence(Some(&confidence), &times),
        weights_outside: weights_outside(Some(&weights), &times),
    })
}
