//! Fit-pose: a new performance of the rig's mesh solved onto the fixed rig (joint motion only),
//! written as a layer over the rig with the detail weights its model predicts for that motion.

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::flow::bake::{predict_shape_weights, stored_model};
use crate::flow::{skinned_copy, InputSpec};
use crate::formats::{self, bridge};
use crate::math::metrics::compare;
use crate::math::skinning::ResidualSpace;
use crate::model::BlendShapeData;
use crate::rig::solve_motion;

#[derive(Debug, Clone, Default)]
pub struct FitPoseRequest {
    /// The rig stage (from convert).
    pub rig: PathBuf,
    /// The new performance.
    pub input: InputSpec,
    /// The layer to write (.usda, .usdc): it sublayers the rig and holds the new joint motion.
    pub output: PathBuf,
}

#[derive(Debug, Clone, Serialize)]
pub struct FitPoseReport {
    pub rig: String,
    pub input: String,
    pub output: String,
    pub frames: usize,
    pub coarse_rmse_pct: f64,
    pub coarse_max_pct: f64,
    pub seconds: f64,
}

pub fn fit_pose_file(request: &FitPoseRequest) -> Result<FitPoseReport> {
    let mut inputs = vec![request.rig.as_path()];
    inputs.extend(request.input.files());
    super::refuse_overwriting_inputs(&request.output, &inputs)?;
    let bridge = bridge::get("fit-pose")?;
    let start = Instant::now();
    let mut stage = bridge.read_rig_stage(&request.rig, None, BlendShapeData::Read)?;
    let anim = formats::read(&request.input.path, &request.input.read)?;
    anim.check_extent()?;
    if anim.vertex_count != stage.rig.rest_positions.len() {
        return Err(Error::invalid(
            request.input.path.display().to_string(),
            format!(
                "{} vertices, but the rig {} has {}: a new performance must be of the same mesh",
                anim.vertex_count,
                request.rig.display(),
                stage.rig.rest_positions.len()
            ),
        ));
    }
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    stage.rig.joint_world = solve_motion(&stage.rig, &anim, &frames)?;
    stage.start_frame = anim.start_frame;
    stage.sample_times = anim.sample_times.clone();
    let coarse = compare(&anim, &skinned_copy(&anim, &stage.rig, &frames, None, ResidualSpace::Rest)?, None);
    if let Some(model) = stored_model(&stage, &request.rig)? {
        let (weights, _) = predict_shape_weights(&stage, &model)?;
        if let Some(detail) = stage.detail.as_mut() {
            detail.shape_weights = weights;
        }
    } else if let Some(detail) = stage.detail.as_mut() {
        // Without a model the rig's own weights do not belong to the new frames.
        detail.shape_weights = vec![vec![0.0; detail.shape_offsets.len()]; frames.len()];
    }
    bridge.write_animation_layer(&request.rig, &request.output, &stage)?;
    Ok(FitPoseReport {
        rig: request.rig.display().to_string(),
        input: request.input.path.display().to_string(),
        output: request.output.display().to_string(),
        frames: frames.len(),
        coarse_rmse_pct: coarse.rmse_pct,
        coarse_max_pct: coarse.max_pct,
        seconds: start.elapsed().as_secs_f64(),
    })
}
