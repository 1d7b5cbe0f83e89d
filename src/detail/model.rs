//! `DetailModel`: one interface over the regressors (sgplvm | gp | linear | none). It owns what a
//! prediction for any rig motion needs: the vertex count and joint names it was trained for, the
//! residual space, the PCA basis, the feature spec and normalisation, and the fitted regressor.

use faer::Mat;
use rayon::prelude::*;

use crate::detail::features::{feature_dimension, joint_features, FeatureNormalisation, FeatureSpec};
use crate::detail::gp::GpRegression;
use crate::detail::gp_likelihood::GramTargets;
use crate::detail::linear::Ridge;
use crate::detail::pca::{fit_pca, BasisSize, PcaBasis, PcaFit};
use crate::detail::residuals::{apply_offsets, check_rig, residual_matrix, ResidualSpace};
use crate::detail::sgplvm::{Sgplvm, SgplvmOptions};
use crate::error::{Error, Result};
use crate::model::{MeshAnimation, Rig};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    Sgplvm,
    Gp,
    Linear,
    None,
    /// Picks one of the above by held-out error inside the training frames.
    Auto,
}

impl ModelKind {
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Sgplvm => "sgplvm",
            ModelKind::Gp => "gp",
            ModelKind::Linear => "linear",
            ModelKind::None => "none",
            ModelKind::Auto => "auto",
        }
    }

    pub fn from_name(name: &str) -> Result<Self> {
        match name {
            "sgplvm" => Ok(ModelKind::Sgplvm),
            "gp" => Ok(ModelKind::Gp),
            "linear" => Ok(ModelKind::Linear),
            "none" => Ok(ModelKind::None),
            "auto" => Ok(ModelKind::Auto),
            other => Err(Error::usage(format!("unknown detail model '{other}' (sgplvm, gp, linear, none, auto)"))),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetailOptions {
    pub kind: ModelKind,
    pub space: ResidualSpace,
    pub basis: BasisSize,
    pub features: FeatureSpec,
    pub sgplvm: SgplvmOptions,
    /// SCG iterations for the `gp` model's hyper-parameters.
    pub gp_iterations: usize,
}

impl Default for DetailOptions {
    fn default() -> Self {
        DetailOptions {
            kind: ModelKind::Auto,
            space: ResidualSpace::Rest,
            basis: BasisSize::default(),
            features: FeatureSpec::default(),
            sgplvm: SgplvmOptions::default(),
            gp_iterations: 100,
        }
    }
}

/// The fitted regressor from normalised features to basis coefficients.
#[derive(Debug, Clone, PartialEq)]
pub enum Regressor {
    None { components: usize },
    Linear(Ridge),
    Gp(GpRegression),
    Sgplvm(Box<Sgplvm>),
}

impl Regressor {
    pub fn kind(&self) -> ModelKind {
        match self {
            Regressor::None { .. } => ModelKind::None,
            Regressor::Linear(_) => ModelKind::Linear,
            Regressor::Gp(_) => ModelKind::Gp,
            Regressor::Sgplvm(_) => ModelKind::Sgplvm,
        }
    }

    /// Coefficients for one normalised feature vector, and the relative predictive variance
    /// (0 = on the training motion, 1 = as uncertain as the prior).
    pub fn predict(&self, features: &[f64]) -> (Vec<f64>, f64) {
        match self {
            Regressor::None { components } => (vec![0.0; *components], 0.0),
            Regressor::Linear(ridge) => ridge.predict(features),
            Regressor::Gp(gp) => {
                let p = gp.predict(features);
                let v = gp.relative_variance(p.variance);
                (p.mean, v)
            }
            Regressor::Sgplvm(model) => model.predict(features),
        }
    }

    /// `predict` for many feature vectors (`p` values each, one after the other).
    pub fn predict_all(&self, features: &[f64], p: usize) -> Vec<(Vec<f64>, f64)> {
        match self {
            Regressor::Gp(gp) => gp.predict_all(features).into_iter().map(|g| {
                let v = gp.relative_variance(g.variance);
                (g.mean, v)
            }).collect(),
            _ => features.par_chunks_exact(p).map(|z| self.predict(z)).collect(),
        }
    }

    /// Trains `kind` (not Auto) on normalised `features` (`n x p` row-major) against the PCA fit.
    pub fn train(kind: ModelKind, features: &[f64], p: usize, pca: &PcaFit, frames: &[usize], options: &DetailOptions) -> Result<Self> {
        let coefficients = &pca.coefficients;
        match kind {
            ModelKind::None => Ok(Regressor::None { components: coefficients.ncols() }),
            ModelKind::Linear => Ok(Regressor::Linear(Ridge::train(features, p, coefficients)?)),
            ModelKind::Gp => Ok(Regressor::Gp(GpRegression::train(features, p, coefficients, options.gp_iterations)?)),
            ModelKind::Sgplvm => {
                let n = frames.len();
                let z = Mat::from_fn(n, p, |i, k| features[i * p + k]);
                let targets = GramTargets { factor: pca.gram_factor.clone(), dimension: pca.basis.dimension as f64 };
                Ok(Regressor::Sgplvm(Box::new(Sgplvm::train(&z, &targets, coefficients, frames, &options.sgplvm)?)))
            }
            ModelKind::Auto => Err(Error::usage("auto is a choice among models, not a model to train")),
        }
    }
}

/// Held-out error of one candidate in `auto`.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    pub kind: ModelKind,
    /// RMS residual error per vertex (model units) on the held-out training frames.
    pub rms_error: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DetailModel {
    pub vertex_count: usize,
    pub joint_names: Vec<String>,
    pub space: ResidualSpace,
    pub basis: PcaBasis,
    pub features: FeatureSpec,
    pub normalisation: FeatureNormalisation,
    pub regressor: Regressor,
    pub training_frames: Vec<usize>,
    /// The candidates `auto` compared (empty when a model was asked for by name).
    pub validation: Vec<Validation>,
}

/// What a prediction returns for each requested frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DetailPrediction {
    pub frames: Vec<usize>,
    pub space: ResidualSpace,
    /// Offsets per frame and vertex, frame after frame (see `frame_offsets`), in `space` (rest
    /// space: add to the rest mesh before skinning).
    pub offsets: Vec<[f32; 3]>,
    /// Basis coefficients per frame (the blend-shape weights).
    pub coefficients: Vec<Vec<f64>>,
    /// Relative predictive variance per frame (0 on the training motion, 1 as uncertain as the prior).
    pub variance: Vec<f64>,
    /// 1 - variance: how far the frame's motion is inside what the model was trained on.
    pub confidence: Vec<f64>,
}

impl DetailPrediction {
    /// The offsets of the `i`-th predicted frame, one per vertex.
    pub fn frame_offsets(&self, i: usize) -> &[[f32; 3]] {
        let v = self.offsets.len() / self.frames.len().max(1);
        &self.offsets[i * v..(i + 1) * v]
    }
}

fn check_frames(frames: &[usize], count: usize, what: &str) -> Result<()> {
    if let Some(&f) = frames.iter().find(|&&f| f >= count) {
        return Err(Error::invalid(what, format!("frame {f} requested but there are {count} frames")));
    }
    let mut sorted = frames.to_vec();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(Error::invalid(what, format!("frame {} is listed twice", w[0])));
    }
    Ok(())
}

fn rows(y: &Mat<f64>, pick: &[usize]) -> Mat<f64> {
    Mat::from_fn(pick.len(), y.ncols(), |i, j| y[(pick[i], j)])
}

/// Trains every candidate on part of the training frames and measures it on the rest, over two
/// splits like DESIGN.md section 7's protocols (every fifth frame; the last fifth).
fn validate_candidates(y: &Mat<f64>, raw: &[f64], p: usize, frames: &[usize], options: &DetailOptions) -> Result<Vec<Validation>> {
    let n = frames.len();
    let every5: Vec<bool> = (0..n).map(|i| i % 5 == 4).collect();
    let last: Vec<bool> = (0..n).map(|i| i >= n - (n / 5).max(1)).collect();
    let mut out = Vec::new();
    for kind in [ModelKind::Sgplvm, ModelKind::Gp, ModelKind::Linear, ModelKind::None] {
        let (mut sum, mut count) = (0.0, 0usize);
        for held in [&every5, &last] {
            let train: Vec<usize> = (0..n).filter(|&i| !held[i]).collect();
            let test: Vec<usize> = (0..n).filter(|&i| held[i]).collect();
            let train_frames: Vec<usize> = train.iter().map(|&i| frames[i]).collect();
            let pca = fit_pca(rows(y, &train).as_ref(), options.basis)?;
            let mut z_train: Vec<f64> = train.iter().flat_map(|&i| raw[i * p..(i + 1) * p].iter().copied()).collect();
            let norm = FeatureNormalisation::fit(&z_train, p);
            norm.apply(&mut z_train);
            // A candidate that cannot be trained on this split (a covariance that is not positive
            // definite, say) is out of the running rather than a failure of `auto`.
            let Ok(regressor) = Regressor::train(kind, &z_train, p, &pca, &train_frames, options) else {
                sum = f64::INFINITY;
                break;
            };
            // Predicted and reconstructed the way `DetailModel::predict` does it.
            let mut z_test: Vec<f64> = test.iter().flat_map(|&i| raw[i * p..(i + 1) * p].iter().copied()).collect();
            norm.apply(&mut z_test);
            let coefficients: Vec<Vec<f64>> = regressor.predict_all(&z_test, p).into_iter().map(|(c, _)| c).collect();
            let mut rebuilt = vec![0.0f32; test.len() * y.ncols()];
            pca.basis.reconstruct_all_into(&coefficients, &mut rebuilt);
            for (&i, r) in test.iter().zip(rebuilt.chunks_exact(y.ncols().max(1))) {
                sum += (0..y.ncols()).map(|j| (y[(i, j)] - r[j] as f64).powi(2)).sum::<f64>();
                count += y.ncols() / 3;
            }
        }
        out.push(Validation { kind, rms_error: (sum / count.max(1) as f64).sqrt() });
    }
    Ok(out)
}

/// Fits a detail model to the residuals of `animation` against `rig` on the `frames` listed.
pub fn fit_detail_model(animation: &MeshAnimation, rig: &Rig, frames: &[usize], options: &DetailOptions) -> Result<DetailModel> {
    check_rig(rig, Some(animation))?;
    check_frames(frames, animation.frame_count().min(rig.frame_count()), &animation.name)?;
    let minimum = if options.kind == ModelKind::Auto { 10 } else { 3 };
    if frames.len() < minimum {
        return Err(Error::invalid(
            &animation.name,
            format!("{} training frames; the {} detail model needs at least {minimum}", frames.len(), options.kind.name()),
        ));
    }
    let y = residual_matrix(animation, rig, frames, options.space)?;
    let p = feature_dimension(&rig.skeleton, &options.features);
    let raw = joint_features(rig, frames, &options.features)?;
    let (kind, validation) = if options.kind == ModelKind::Auto {
        let validation = validate_candidates(&y, &raw, p, frames, options)?;
        let best = validation
            .iter()
            .filter(|v| v.rms_error.is_finite())
            .min_by(|a, b| a.rms_error.total_cmp(&b.rms_error))
            .map_or(ModelKind::None, |v| v.kind);
        (best, validation)
    } else {
        (options.kind, Vec::new())
    };
    let pca = fit_pca(y.as_ref(), options.basis)?;
    // Residuals that do not vary leave nothing to regress: the mean offset is the whole model.
    let kind = if pca.basis.component_count() == 0 { ModelKind::None } else { kind };
    let normalisation = FeatureNormalisation::fit(&raw, p);
    let mut z = raw;
    normalisation.apply(&mut z);
    let regressor = Regressor::train(kind, &z, p, &pca, frames, options)?;
    Ok(DetailModel {
        vertex_count: animation.vertex_count,
        joint_names: rig.skeleton.joint_names.clone(),
        space: options.space,
        basis: pca.basis,
        features: options.features,
        normalisation,
        regressor,
        training_frames: frames.to_vec(),
        validation,
    })
}

impl DetailModel {
    pub fn kind(&self) -> ModelKind {
        self.regressor.kind()
    }

    /// Refuses a rig this model was not trained for (vertex count, joint names and order).
    pub fn check_rig(&self, rig: &Rig) -> Result<()> {
        check_rig(rig, None)?;
        if rig.rest_positions.len() != self.vertex_count {
            return Err(Error::invalid(
                "detail model",
                format!("the model was trained for {} vertices but the rig has {}", self.vertex_count, rig.rest_positions.len()),
            ));
        }
        if rig.skeleton.joint_names != self.joint_names {
            let first = (0..self.joint_names.len().max(rig.skeleton.joint_names.len()))
                .find(|&j| self.joint_names.get(j) != rig.skeleton.joint_names.get(j))
                .unwrap_or(0);
            return Err(Error::invalid(
                "detail model",
                format!(
                    "the model was trained for {} joints and the rig has {}; they first differ at joint {first} ({:?} in the model, {:?} in the rig)",
                    self.joint_names.len(),
                    rig.skeleton.joint_names.len(),
                    self.joint_names.get(first),
                    rig.skeleton.joint_names.get(first)
                ),
            ));
        }
        Ok(())
    }

    /// Coefficients and relative variance for normalised feature rows (`p` values each).
    pub fn predict_coefficients(&self, normalised_features: &[f64]) -> Vec<(Vec<f64>, f64)> {
        let p = self.normalisation.dimension();
        self.regressor.predict_all(normalised_features, p)
    }

    /// Detail offsets (in `self.space`) and confidence for the joint motion of `frames` of `rig`
    /// (any rig with the same vertices and joints: the one trained on, or an edit of it).
    pub fn predict(&self, rig: &Rig, frames: &[usize]) -> Result<DetailPrediction> {
        self.check_rig(rig)?;
        check_frames(frames, rig.frame_count(), "rig")?;
        let mut z = joint_features(rig, frames, &self.features)?;
        let p = self.normalisation.dimension();
        if z.len() != frames.len() * p {
            return Err(Error::invalid(
                "detail model",
                format!("the rig gives {} features per frame but the model was trained on {p} (a different joint hierarchy)", z.len() / frames.len().max(1)),
            ));
        }
        self.normalisation.apply(&mut z);
        let predicted = self.predict_coefficients(&z);
        let coefficients: Vec<Vec<f64>> = predicted.iter().map(|(c, _)| c.clone()).collect();
        let mut offsets = vec![[0.0f32; 3]; frames.len() * self.vertex_count];
        self.basis.reconstruct_all_into(&coefficients, offsets.as_flattened_mut());
        let variance: Vec<f64> = predicted.iter().map(|(_, v)| *v).collect();
        Ok(DetailPrediction {
            frames: frames.to_vec(),
            space: self.space,
            offsets,
            coefficients: predicted.into_iter().map(|(c, _)| c).collect(),
            confidence: variance.iter().map(|v| 1.0 - v).collect(),
            variance,
        })
    }

    /// The hybrid mesh of `frames` of `rig`: skinning plus the predicted detail, with the
    /// prediction (for its confidence and blend-shape weights).
    pub fn predict_positions(&self, rig: &Rig, frames: &[usize]) -> Result<(Vec<Vec<[f32; 3]>>, DetailPrediction)> {
        let prediction = self.predict(rig, frames)?;
        let meshes = frames
            .iter()
            .enumerate()
            .map(|(i, &f)| apply_offsets(rig, f, prediction.frame_offsets(i), self.space))
            .collect::<Result<Vec<_>>>()?;
        Ok((meshes, prediction))
    }
}
