//! `DetailModel`: one interface over the regressors (sgplvm | gp | linear | none). It owns what a
//! prediction for any rig motion needs: the vertex count and joint names it was trained for, the
//! residual space, the PCA basis, the feature spec and normalisation, and the fitted regressor.

use faer::Mat;
use rayon::prelude::*;

use crate::detail::features::{feature_dimension, feature_joints, joint_features, FeatureNormalisation, FeatureSpec};
use crate::detail::gp::GpRegression;
use crate::detail::gp_likelihood::GramTargets;
use crate::detail::linear::Ridge;
use crate::detail::multiresolution::ControlMesh;
use crate::detail::pca::{BasisSize, RegionGrams, SplitPca, TrainingTargets};
use crate::detail::shapes::ShapeBasis;
use crate::detail::residuals::{apply_offsets, check_rig, residual_matrix, ResidualSpace};
use crate::detail::sgplvm::{Sgplvm, SgplvmOptions};
use crate::error::{Error, Result};
use crate::progress::phase;
use crate::model::{check_frames, MeshAnimation, Rig};
use crate::rig::weights::dominant_bone;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelKind {
    Sgplvm,
    Gp,
    Linear,
    None,
}

/// Which regressor to train: one by name, or the best of them by held-out error inside the
/// training frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelChoice {
    Auto,
    Fixed(ModelKind),
}

impl ModelChoice {
    pub fn name(self) -> &'static str {
        match self {
            ModelChoice::Auto => "auto",
            ModelChoice::Fixed(kind) => kind.name(),
        }
    }
}

impl ModelKind {
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::Sgplvm => "sgplvm",
            ModelKind::Gp => "gp",
            ModelKind::Linear => "linear",
            ModelKind::None => "none",
        }
    }

    pub const ALL: [ModelKind; 4] = [ModelKind::Sgplvm, ModelKind::Gp, ModelKind::Linear, ModelKind::None];

    /// The kind named `name` (the prim's `skelcache:modelType` spells kinds by `name`).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetailOptions {
    pub model: ModelChoice,
    pub space: ResidualSpace,
    pub basis: BasisSize,
    pub features: FeatureSpec,
    pub sgplvm: SgplvmOptions,
    /// SCG iterations for the `gp` model's hyper-parameters.
    pub gp_iterations: usize,
    /// The `gp` model learns one length-scale per feature dimension (automatic relevance
    /// determination) instead of one for all of them. Off by default: on the mocap-driven
    /// character it predicts held-out frames worse (5.4x below skinning on every5 against 6.3x).
    pub gp_relevance: bool,
    /// Blend-shape offsets shorter than this fraction of the diagonal are left out (sparse shapes).
    pub offset_tolerance: f64,
    /// Learn the basis on a control mesh of this share of the vertices and interpolate the rest
    /// (`detail::multiresolution`); `None`: on every vertex.
    pub control_fraction: Option<f64>,
    /// Most frames the model trains on (`training_subset`; 0: every frame). Training is cubic in
    /// the frames (GP kernels) and the residual matrix grows with them; past a few hundred frames
    /// of one character, more of them add little the model can use.
    pub max_training_frames: usize,
}

/// Frames of `training_subset`'s runs: consecutive, so that the sgplvm keeps its dynamics.
const TRAINING_RUN: usize = 4;

/// At most `max` of `frames` (all of them when `max` is 0 or they are fewer): runs of
/// `TRAINING_RUN` consecutive entries, evenly spaced from the first run to the last.
pub fn training_subset(frames: &[usize], max: usize) -> Vec<usize> {
    if max == 0 || frames.len() <= max {
        return frames.to_vec();
    }
    let run = TRAINING_RUN.min(max);
    let runs = (max / run).max(1);
    let last_start = frames.len() - run;
    let mut picked: Vec<usize> = (0..runs)
        .flat_map(|k| {
            let start = if runs == 1 { 0 } else { k * last_start / (runs - 1) };
            start..start + run
        })
        .collect();
    picked.sort_unstable();
    picked.dedup();
    picked.into_iter().map(|i| frames[i]).collect()
}

impl Default for DetailOptions {
    fn default() -> Self {
        DetailOptions {
            model: ModelChoice::Auto,
            space: ResidualSpace::Rest,
            basis: BasisSize::default(),
            features: FeatureSpec::default(),
            sgplvm: SgplvmOptions::default(),
            gp_iterations: 100,
            gp_relevance: false,
            offset_tolerance: 1e-5,
            control_fraction: None,
            max_training_frames: 400,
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
            _ => features
                .par_chunks_exact(p)
                .map(|z| {
                    let prediction = self.predict(z);
                    crate::progress::advance("frames", 1);
                    prediction
                })
                .collect(),
        }
    }

    /// Trains `kind` on normalised `features` (`n x p` row-major) against the PCA fit. Returns
    /// the regressor and, for a `gp` with relevance length-scales, the `p` scales its inputs are
    /// divided by (the regressor expects features divided by them).
    pub fn train(kind: ModelKind, features: &[f64], p: usize, targets: TrainingTargets<'_>, frames: &[usize], options: &DetailOptions) -> Result<(Self, Option<Vec<f64>>)> {
        let coefficients = targets.coefficients;
        match kind {
            ModelKind::None => Ok((Regressor::None { components: coefficients.ncols() }, None)),
            ModelKind::Linear => Ok((Regressor::Linear(Ridge::train(features, p, coefficients)?), None)),
            ModelKind::Gp if options.gp_relevance => {
                let (gp, scales) = GpRegression::train_with_relevance(features, p, coefficients, options.gp_iterations)?;
                Ok((Regressor::Gp(gp), Some(scales)))
            }
            ModelKind::Gp => Ok((Regressor::Gp(GpRegression::train(features, p, coefficients, options.gp_iterations)?), None)),
            ModelKind::Sgplvm => {
                let n = frames.len();
                let z = Mat::from_fn(n, p, |i, k| features[i * p + k]);
                let targets = GramTargets { factor: targets.gram_factor.clone(), dimension: targets.dimension as f64 };
                Ok((Regressor::Sgplvm(Box::new(Sgplvm::train(&z, &targets, coefficients, frames, &options.sgplvm)?)), None))
            }
        }
    }
}

/// Held-out error of one candidate.
#[derive(Debug, Clone, PartialEq)]
pub struct Validation {
    pub kind: ModelKind,
    /// RMS residual error per vertex (model units) on the held-out training frames, with the
    /// whole basis.
    pub rms_error: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct DetailModel {
    pub vertex_count: usize,
    pub joint_names: Vec<String>,
    pub space: ResidualSpace,
    /// The basis as the stage's blend shapes, with the map from the regressor's coefficients to
    /// their weights.
    pub basis: ShapeBasis,
    pub features: FeatureSpec,
    pub normalisation: FeatureNormalisation,
    pub regressor: Regressor,
    pub training_frames: Vec<usize>,
    /// The candidates compared on held-out training frames (empty when there were too few
    /// frames to hold any out).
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
    /// Blend-shape weights per frame, one per basis component (shape 0, at weight 1, not listed);
    /// inside [0, 1] over the training motion.
    pub weights: Vec<Vec<f64>>,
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

/// One candidate's held-out residual error on one validation split, per region of the basis:
/// with the first k components of region r kept, the squared error summed over the test frames
/// is `base[r] - gains[r][..k].sum()`.
#[derive(Clone)]
struct SplitErrors {
    base: Vec<f64>,
    gains: Vec<Vec<f64>>,
    /// Vertices x test frames the errors are summed over.
    count: usize,
}

impl SplitErrors {
    fn with(&self, kept: &[usize]) -> f64 {
        self.base.iter().zip(&self.gains).zip(kept).map(|((b, g), &k)| b - g[..k].iter().sum::<f64>()).sum()
    }

    fn full(&self) -> f64 {
        self.with(&self.gains.iter().map(|g| g.len()).collect::<Vec<_>>())
    }
}

/// Held-out errors of one candidate on every validation split (empty when a split failed to train).
struct Candidate {
    kind: ModelKind,
    splits: Vec<SplitErrors>,
}

impl Candidate {
    /// RMS over every split with the whole basis.
    fn full_rms(&self) -> f64 {
        if self.splits.is_empty() {
            return f64::INFINITY;
        }
        let sum: f64 = self.splits.iter().map(|s| s.full()).sum();
        (sum / self.splits.iter().map(|s| s.count).sum::<usize>().max(1) as f64).sqrt()
    }

    /// Components to keep per region: from the whole basis, components are dropped from the
    /// tails of the regions (the least variance first), cheapest error per byte saved first,
    /// while every split's held-out RMS stays within `tolerance` (relative) of its whole-basis
    /// RMS. Every split must hold: the one the regressor cannot extrapolate into must not hide
    /// what the others gain.
    fn sizes(&self, region_vertices: &[usize], tolerance: f64) -> Vec<usize> {
        let mut kept: Vec<usize> = self.splits.first().map_or_else(Vec::new, |s| s.gains.iter().map(|g| g.len()).collect());
        let budget: Vec<f64> = self.splits.iter().map(|s| s.full().max(0.0) * ((1.0 + tolerance).powi(2) - 1.0)).collect();
        let mut excess = vec![0.0; self.splits.len()];
        loop {
            // The cost of dropping each region's last component, relative to the budgets, per vertex saved.
            let best = (0..kept.len())
                .filter(|&r| kept[r] > 0)
                .filter_map(|r| {
                    let rise: Vec<f64> = self.splits.iter().map(|s| s.gains[r][kept[r] - 1]).collect();
                    let fits = rise.iter().zip(&excess).zip(&budget).all(|((d, e), b)| e + d <= *b);
                    let cost = rise.iter().zip(&budget).map(|(d, b)| d / b.max(f64::MIN_POSITIVE)).fold(f64::NEG_INFINITY, f64::max);
                    fits.then_some((r, cost / region_vertices[r].max(1) as f64, rise))
                })
                .min_by(|a, b| a.1.total_cmp(&b.1));
            let Some((r, _, rise)) = best else { break };
            kept[r] -= 1;
            excess.iter_mut().zip(&rise).for_each(|(e, d)| *e += d);
        }
        kept
    }
}

/// The largest basis the validation considers: per region, every component but the last 1e-5 of
/// the region's residual energy (the prediction then sizes it).
const VALIDATION_BASIS: BasisSize = BasisSize::Energy(0.99999);

/// The held-out RMS a predicted basis may lose against the whole validation basis.
const BASIS_TOLERANCE: f64 = 0.0025;

/// Fewest training frames for a held-out validation (each split leaves at least 2 test frames).
const MINIMUM_VALIDATION_FRAMES: usize = 10;

/// The regions of a detail basis: vertices grouped by the joint that moves them most (regions
/// without vertices left out).
pub fn joint_regions(rig: &Rig) -> Vec<Vec<usize>> {
    let joints = rig.skeleton.joint_count().max(1);
    let mut regions = vec![Vec::new(); joints];
    for (v, j) in dominant_bone(&rig.weights).into_iter().enumerate() {
        regions[j.min(joints - 1)].push(v);
    }
    regions.retain(|r| !r.is_empty());
    regions
}

/// One validation split's data, shared by every candidate.
struct Split {
    train_frames: Vec<usize>,
    pca: SplitPca,
    z_train: Vec<f64>,
    z_test: Vec<f64>,
    /// Each component's place in its region's list.
    slot: Vec<usize>,
    count: usize,
}

fn split_data(grams: &RegionGrams, raw: &[f64], p: usize, frames: &[usize], held: &[bool], caps: &[BasisSize]) -> Result<Split> {
    let n = frames.len();
    let train: Vec<usize> = (0..n).filter(|&i| !held[i]).collect();
    let test: Vec<usize> = (0..n).filter(|&i| held[i]).collect();
    let pca = grams.split(&train, &test, caps)?;
    let mut z_train: Vec<f64> = train.iter().flat_map(|&i| raw[i * p..(i + 1) * p].iter().copied()).collect();
    let norm = FeatureNormalisation::fit(&z_train, p);
    norm.apply(&mut z_train);
    let mut z_test: Vec<f64> = test.iter().flat_map(|&i| raw[i * p..(i + 1) * p].iter().copied()).collect();
    norm.apply(&mut z_test);
    let mut seen = vec![0; grams.region_count()];
    let slot = pca.component_regions.iter().map(|&r| { seen[r] += 1; seen[r] - 1 }).collect();
    let count = test.len() * pca.dimension / 3;
    Ok(Split { train_frames: train.iter().map(|&i| frames[i]).collect(), pca, z_train, z_test, slot, count })
}

/// The held-out gains of `kind` trained on one split (None when it cannot be trained there).
fn split_errors(kind: ModelKind, split: &Split, p: usize, region_count: usize, options: &DetailOptions) -> Option<SplitErrors> {
    let (regressor, scales) = Regressor::train(kind, &split.z_train, p, split.pca.targets(), &split.train_frames, options).ok()?;
    let mut z_test = split.z_test.clone();
    if let Some(scales) = &scales {
        z_test.chunks_exact_mut(p).for_each(|row| row.iter_mut().zip(scales).for_each(|(v, s)| *v /= s));
    }
    let predicted: Vec<Vec<f64>> = regressor.predict_all(&z_test, p).into_iter().map(|(c, _)| c).collect();
    // With an orthonormal basis, keeping component k lowers the squared error of a row by
    // 2 a_k c_k - c_k^2 (a: the row's true coefficient, c: the predicted one).
    let mut errors = SplitErrors { base: split.pca.test_base.clone(), gains: vec![Vec::new(); region_count], count: split.count };
    for &r in &split.pca.component_regions {
        errors.gains[r].push(0.0);
    }
    for (a, c) in split.pca.test_coefficients.iter().zip(&predicted) {
        for (k, (&r, &s)) in split.pca.component_regions.iter().zip(&split.slot).enumerate() {
            errors.gains[r][s] += 2.0 * a[k] * c[k] - c[k] * c[k];
        }
    }
    Some(errors)
}

/// Trains each of `kinds` on part of the training frames and measures it on the rest, over two
/// splits like the evaluation protocols (every fifth frame; the last fifth), with the basis of
/// `regions` at `caps`, per component.
fn validate_candidates(grams: &RegionGrams, raw: &[f64], p: usize, frames: &[usize], kinds: &[ModelKind], caps: &[BasisSize], options: &DetailOptions) -> Result<Vec<Candidate>> {
    let region_count = grams.region_count();
    let n = frames.len();
    let every5: Vec<bool> = (0..n).map(|i| i % 5 == 4).collect();
    let last: Vec<bool> = (0..n).map(|i| i >= n - (n / 5).max(1)).collect();
    let splits = phase("validation splits", || -> Result<_> {
        Ok([split_data(grams, raw, p, frames, &every5, caps)?, split_data(grams, raw, p, frames, &last, caps)?])
    })?;
    // Every (candidate, split) training at once: each is a chain of small dense solves that one
    // core runs about as fast as two, so side by side they take the longest one's time.
    let jobs: Vec<(usize, usize)> = (0..kinds.len()).flat_map(|k| (0..splits.len()).map(move |s| (k, s))).collect();
    let trained: Vec<Option<SplitErrors>> = phase("detail candidates", || {
        jobs.par_iter().map(|&(k, s)| split_errors(kinds[k], &splits[s], p, region_count, options)).collect()
    });
    let mut out = Vec::new();
    for (k, &kind) in kinds.iter().enumerate() {
        // A candidate that cannot be trained on a split (a covariance that is not positive
        // definite, say) is out of the running rather than a failure of the validation.
        let errors: Option<Vec<SplitErrors>> = jobs.iter().zip(&trained).filter(|((job_kind, _), _)| *job_kind == k).map(|(_, e)| e.clone()).collect();
        let mut candidate = Candidate { kind, splits: errors.unwrap_or_default() };
        // A region may keep fewer components on one split than on the other: there, the missing
        // ones change nothing.
        for r in 0..region_count {
            let longest = candidate.splits.iter().map(|s| s.gains[r].len()).max().unwrap_or(0);
            candidate.splits.iter_mut().for_each(|s| s.gains[r].resize(longest, 0.0));
        }
        out.push(candidate);
    }
    Ok(out)
}

/// The features a model of `skeleton` learns from: `asked`, or, when no joint lies below a root
/// (a rigid or static cache fits one bone), the roots' motion, the only motion there is.
pub fn features_of(skeleton: &crate::model::Skeleton, asked: FeatureSpec) -> FeatureSpec {
    if feature_joints(skeleton).is_empty() {
        FeatureSpec { root_motion: true, history: asked.history.max(2), ..asked }
    } else {
        asked
    }
}

/// Fits a detail model to the residuals of `animation` against `rig` on the `frames` listed.
pub fn fit_detail_model(animation: &MeshAnimation, rig: &Rig, frames: &[usize], options: &DetailOptions) -> Result<DetailModel> {
    check_rig(rig, Some(animation))?;
    check_frames(frames, animation.frame_count().min(rig.frame_count()), &animation.name)?;
    let frames = &training_subset(frames, options.max_training_frames)[..];
    let minimum = if options.model == ModelChoice::Auto { MINIMUM_VALIDATION_FRAMES } else { 3 };
    if frames.len() < minimum {
        return Err(Error::invalid(
            &animation.name,
            format!("{} training frames; the {} detail model needs at least {minimum}", frames.len(), options.model.name()),
        ));
    }
    let y = phase("residuals", || residual_matrix(animation, rig, frames, options.space))?;
    let features = features_of(&rig.skeleton, options.features);
    let p = feature_dimension(&rig.skeleton, &features);
    let raw = phase("features", || joint_features(rig, frames, &features))?;
    let candidates: &[ModelKind] = match &options.model {
        ModelChoice::Auto => &ModelKind::ALL,
        ModelChoice::Fixed(kind) => std::slice::from_ref(kind),
    };
    // A predicted basis is regional (a basis per joint region, sized by what the regressor
    // predicts); a basis sized by energy or count is the plain PCA of wave 1.
    let regions = match options.basis {
        BasisSize::Predicted => joint_regions(rig),
        _ => vec![(0..animation.vertex_count).collect()],
    };
    let region_vertices: Vec<usize> = regions.iter().map(|r| r.len()).collect();
    // Multiresolution: everything below sees the controls' columns only, until the basis is lifted.
    let control = options.control_fraction.map(|f| ControlMesh::new(&rig.rest_positions, &regions, f)).transpose()?;
    let (y, regions) = match &control {
        Some(mesh) => {
            let columns = mesh.control_columns();
            (Mat::from_fn(y.nrows(), columns.len(), |i, j| y[(i, columns[j])]), mesh.regions.clone())
        }
        None => (y, regions),
    };
    // The regions' Gram matrices once, for the validation splits and the final basis.
    let grams = phase("gram matrices", || RegionGrams::new(y.as_ref(), &regions))?;
    let caps = vec![if options.basis == BasisSize::Predicted { VALIDATION_BASIS } else { options.basis }; regions.len()];
    let validate = frames.len() >= MINIMUM_VALIDATION_FRAMES && (options.model == ModelChoice::Auto || options.basis == BasisSize::Predicted);
    let tested = if validate {
        validate_candidates(&grams, &raw, p, frames, candidates, &caps, options)?
    } else {
        Vec::new()
    };
    let chosen = tested.iter().filter(|c| c.full_rms().is_finite()).min_by(|a, b| a.full_rms().total_cmp(&b.full_rms()));
    let kind = match options.model {
        ModelChoice::Auto => chosen.map_or(ModelKind::None, |c| c.kind),
        ModelChoice::Fixed(kind) => kind,
    };
    let sizes = match (options.basis, chosen) {
        (BasisSize::Predicted, Some(candidate)) => {
            candidate.sizes(&region_vertices, BASIS_TOLERANCE).into_iter().map(|k| if k == 0 { BasisSize::Energy(0.0) } else { BasisSize::Count(k) }).collect()
        }
        _ => caps,
    };
    let pca = phase("detail basis", || grams.fit(y.as_ref(), &sizes))?;
    // Residuals that do not vary, or vary unpredictably, leave nothing to regress: the mean
    // offset is the whole model.
    let kind = if pca.basis.component_count() == 0 { ModelKind::None } else { kind };
    let mut normalisation = FeatureNormalisation::fit(&raw, p);
    let mut z = raw;
    normalisation.apply(&mut z);
    let (regressor, scales) = phase("detail training", || Regressor::train(kind, &z, p, pca.targets(), frames, options))?;
    // Relevance length-scales become part of the normalisation: the stored model is then an
    // isotropic GP over rescaled features, which bake, resolve and live detail already evaluate.
    if let Some(scales) = scales {
        normalisation.scale.iter_mut().zip(&scales).for_each(|(s, l)| *s *= l);
    }
    let learned = match &control {
        Some(mesh) => mesh.lift_basis(pca.basis),
        None => pca.basis,
    };
    let mut basis = ShapeBasis::from_pca(learned, &pca.coefficients);
    // Sparse shapes keep a stage small; DIF offsets are never stored as blend shapes, and a dropped
    // differential coordinate would be integrated over the whole mesh by the reconstruction.
    if options.space != ResidualSpace::Dif {
        basis.drop_offsets_below(options.offset_tolerance * animation.diagonal());
    }
    Ok(DetailModel {
        vertex_count: animation.vertex_count,
        joint_names: rig.skeleton.joint_names.clone(),
        space: options.space,
        basis,
        features,
        normalisation,
        regressor,
        training_frames: frames.to_vec(),
        validation: tested.iter().map(|c| Validation { kind: c.kind, rms_error: c.full_rms() }).collect(),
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
        // One frame (live detail, every frame change of a DCC): on this thread, without waking
        // the matrix products' worker threads.
        if normalised_features.len() == p {
            return vec![self.regressor.predict(normalised_features)];
        }
        self.regressor.predict_all(normalised_features, p)
    }

    /// Blend-shape weights (shapes 1..k) and relative variance of `frames` rows of raw features
    /// (`joint_features`, or `joint_features_of_local` for a DCC's pose).
    /// `predict_weights` for `frames` of `rig`'s motion: the blend-shape weights and the variance
    /// per frame, without the offsets (`offsets_of` makes them, a chunk of frames at a time).
    pub fn predict_rig_weights(&self, rig: &Rig, frames: &[usize]) -> Result<(Vec<Vec<f64>>, Vec<f64>)> {
        self.check_rig(rig)?;
        check_frames(frames, rig.frame_count(), "rig")?;
        self.predict_weights(joint_features(rig, frames, &self.features)?, frames.len())
    }

    /// The residual offsets of frames with these blend-shape weights, frame after frame (`V` each).
    pub fn offsets_of(&self, weights: &[Vec<f64>]) -> Vec<[f32; 3]> {
        let mut offsets = vec![[0.0f32; 3]; weights.len() * self.vertex_count];
        self.basis.reconstruct_all_into(weights, offsets.as_flattened_mut());
        offsets
    }

    pub fn predict_weights(&self, mut features: Vec<f64>, frames: usize) -> Result<(Vec<Vec<f64>>, Vec<f64>)> {
        let p = self.normalisation.dimension();
        if features.len() != frames * p {
            return Err(Error::invalid(
                "detail model",
                format!("the rig gives {} features per frame but the model was trained on {p} (a different joint hierarchy)", features.len() / frames.max(1)),
            ));
        }
        self.normalisation.apply(&mut features);
        let (coefficients, variance): (Vec<Vec<f64>>, Vec<f64>) = self.predict_coefficients(&features).into_iter().unzip();
        Ok((coefficients.iter().map(|c| self.basis.weights_of(c)).collect(), variance))
    }

    /// Detail offsets (in `self.space`), blend-shape weights and confidence for the joint motion
    /// of `frames` of `rig` (any rig with the same vertices and joints: the one trained on, or an
    /// edit of it).
    pub fn predict(&self, rig: &Rig, frames: &[usize]) -> Result<DetailPrediction> {
        let (weights, variance) = self.predict_rig_weights(rig, frames)?;
        let offsets = self.offsets_of(&weights);
        Ok(DetailPrediction {
            frames: frames.to_vec(),
            space: self.space,
            offsets,
            weights,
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
