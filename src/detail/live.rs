//! Live detail: the blend-shape weights a stored detail model predicts for one frame of a DCC's
//! pose (the Blender add-on calls it on every frame change and pose edit). The features, the
//! model and the arithmetic are those of `bake` and `resolve` (`joint_features_of_local`,
//! `DetailModel::predict_weights`); only the joint motion comes from the caller, one frame and its
//! look-back at a time, instead of from a composed stage.

use std::path::Path;

use crate::detail::features::{feature_dimension, joint_features_of_local};
use crate::detail::io::weight_model_from_bytes;
use crate::detail::DetailModel;
use crate::error::{Error, Result};
use crate::model::{Skeleton, Transform};

pub struct LivePredictor {
    model: DetailModel,
    /// The model's joints with the caller's hierarchy (bind transforms unused: features are local
    /// rotations).
    skeleton: Skeleton,
}

/// One frame's prediction.
#[derive(Debug, Clone, PartialEq)]
pub struct LivePrediction {
    /// Weights of blend shapes 1..k (shape 0 is at weight 1 on every frame).
    pub weights: Vec<f64>,
    /// 1 inside the training motion, towards 0 beyond it (as `bake` reports it).
    pub confidence: f64,
}

impl LivePredictor {
    /// The model of `payload` (a stage's `skelcache:payload`: model-file bytes) over joints whose
    /// parents are `parents` (in the model's joint order, a parent before its children);
    /// `source` names the payload in messages.
    pub fn from_payload(payload: &[u8], parents: &[Option<usize>], source: &Path) -> Result<Self> {
        let model = weight_model_from_bytes(payload, source)?;
        let names = model.joint_names.clone();
        if parents.len() != names.len() {
            return Err(Error::invalid(source.display().to_string(), format!("the detail model has {} joints, {} parents were given", names.len(), parents.len())));
        }
        let skeleton = Skeleton { bind_transforms: vec![Transform::identity(); names.len()], joint_names: names, parents: parents.to_vec() };
        skeleton.check().map_err(|e| Error::invalid(source.display().to_string(), e.to_string()))?;
        let (given, trained) = (feature_dimension(&skeleton, &model.features), model.normalisation.dimension());
        if given != trained {
            return Err(Error::invalid(
                source.display().to_string(),
                format!("this hierarchy gives {given} features per frame but the model was trained on {trained} (a different joint hierarchy)"),
            ));
        }
        Ok(LivePredictor { model, skeleton })
    }

    pub fn model(&self) -> &DetailModel {
        &self.model
    }

    pub fn skeleton(&self) -> &Skeleton {
        &self.skeleton
    }

    /// The weights and confidence of one frame from the joints' local transforms (relative to the
    /// parent, a root's relative to the skeleton) at frames t, t-1, ... (`model().features.history`
    /// entries, frame t first, clamped at the first frame of the motion as `bake` clamps them).
    pub fn predict(&self, local: &[Vec<Transform>]) -> Result<LivePrediction> {
        let features = joint_features_of_local(&self.skeleton, local, &self.model.features)?;
        let (mut weights, variance) = self.model.predict_weights(features, 1)?;
        Ok(LivePrediction { weights: weights.pop().unwrap_or_default(), confidence: 1.0 - variance[0] })
    }
}
