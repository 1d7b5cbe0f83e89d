//! Flags shared by the subcommands that fit a rig (evaluate, convert) and train a detail model.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::detail::features::HistoryEncoding;
use crate::detail::{BasisSize, DetailOptions, FeatureSpec, ModelChoice, ModelKind, ResidualSpace, RotationRepresentation};
use crate::detail::sgplvm::SgplvmOptions;
use crate::flow::convert::ConvertOptions;
use crate::model::SkinningMethod;
use crate::rig::FitOptions;

// `--help`'s groups, in this order: what most conversions set (input, rig, detail, output), each
// of the fit's and the detail model's internals (advanced) after its group; the defaults serve them.
pub(crate) const INPUT: &str = "Input";
pub(crate) const RIG: &str = "Rig";
pub(crate) const DETAIL: &str = "Detail";
pub(crate) const OUTPUT: &str = "Output";
pub(crate) const RIG_ADVANCED: &str = "Advanced: rig fit";
pub(crate) const DETAIL_ADVANCED: &str = "Advanced: detail model";

#[derive(Args, Debug, Clone)]
#[command(next_help_heading = RIG)]
pub struct FitArgs {
    /// Bones to find in auto mode (the maximum with --target-error).
    #[arg(long, default_value_t = FitOptions::default().bones)]
    pub bones: usize,
    /// The fewest bones (at most --bones) whose fit's RMS error is within this percentage of the
    /// diagonal (up to 5 whole fits find them).
    #[arg(long, value_parser = positive, allow_hyphen_values = true)]
    pub target_error: Option<f64>,
    /// Most influences per vertex.
    #[arg(long, default_value_t = FitOptions::default().influences)]
    pub influences: usize,
    /// Use this file's skeleton (glTF skin, BVH, rig JSON) instead of finding one.
    #[arg(long)]
    pub skeleton: Option<PathBuf>,
    /// With a glTF --skeleton: keep its skin weights too and solve the motion only.
    #[arg(long)]
    pub keep_weights: bool,
    /// Alternations of weights and motion.
    #[arg(help_heading = RIG_ADVANCED, long, default_value_t = FitOptions::default().iterations)]
    pub iterations: usize,
    /// Pull of each vertex's weights towards its neighbours' (0: none, as for a given skeleton
    /// whose painted weights need not be smooth).
    #[arg(help_heading = RIG_ADVANCED, long, default_value_t = FitOptions::default().smoothness, value_parser = non_negative)]
    pub smoothness: f64,
    /// Seed of the fit's random choices (the same seed, the same rig).
    #[arg(help_heading = RIG_ADVANCED, long, default_value_t = FitOptions::default().seed)]
    pub seed: u64,
    /// Dual-quaternion skinning instead of linear blend skinning.
    #[arg(long)]
    pub dual_quaternion: bool,
    /// Auto mode: joints translate per frame where constant bone lengths leave more than this
    /// fraction of free bones' squared error on top of it (0: wherever they gain).
    #[arg(help_heading = RIG_ADVANCED, long, default_value_t = crate::rig::fit::DEFAULT_TRANSLATION_TOLERANCE, value_parser = non_negative)]
    pub translation_tolerance: f64,
    /// Auto mode: no joint translates while constant bone lengths leave at most this RMS error (%
    /// of the bounding-box diagonal; 0: the tolerance alone decides). The default is half a pixel
    /// of a 4K frame the character fills.
    #[arg(help_heading = RIG_ADVANCED, long, default_value_t = crate::rig::fit::DEFAULT_TRANSLATION_FLOOR_PCT, value_parser = non_negative)]
    pub translation_floor: f64,
    /// Auto mode: every bone keeps its length in every frame (no translating joints).
    #[arg(long)]
    pub constant_bone_lengths: bool,
}

fn non_negative(text: &str) -> std::result::Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("{text:?} is not a number >= 0")),
    }
}

/// A finite number > 0 (a frame rate, an error target).
pub(crate) fn positive(text: &str) -> std::result::Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 => Ok(x),
        _ => Err(format!("{text:?} is not a number > 0")),
    }
}

pub(crate) fn basis_size(text: &str) -> std::result::Result<BasisSize, String> {
    let text = text.trim();
    if text == "predicted" {
        return Ok(BasisSize::Predicted);
    }
    match text.parse::<f64>() {
        Ok(x) if x > 0.0 && x < 1.0 => Ok(BasisSize::Energy(x)),
        Ok(x) if x >= 1.0 && x.fract() == 0.0 => Ok(BasisSize::Count(x as usize)),
        _ => Err(format!("{text:?}: give predicted, an energy fraction in (0, 1) or a whole count >= 1")),
    }
}

fn positive_count(text: &str) -> std::result::Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(format!("{text:?} is not a whole number >= 1")),
    }
}

impl FitArgs {
    /// The options of a conversion (rig fit and detail training) these flags and `detail` ask for.
    pub fn convert_options(&self, detail: &DetailArgs) -> ConvertOptions {
        ConvertOptions { fit: self.fit_options(), detail: detail.detail_options(), keep_weights: self.keep_weights }
    }

    pub fn fit_options(&self) -> FitOptions {
        FitOptions {
            bones: self.bones,
            target_rmse_pct: self.target_error,
            influences: self.influences,
            iterations: self.iterations,
            smoothness: self.smoothness,
            seed: self.seed,
            method: if self.dual_quaternion { SkinningMethod::DualQuaternion } else { SkinningMethod::Linear },
            translation_tolerance: (!self.constant_bone_lengths).then_some(self.translation_tolerance),
            translation_floor_pct: self.translation_floor,
            ..FitOptions::default()
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelArg {
    Auto,
    Sgplvm,
    Gp,
    Linear,
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RotationArg {
    Exp,
    Quat,
    Euler,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum HistoryArg {
    Frames,
    Differences,
}

impl HistoryArg {
    pub fn encoding(self) -> HistoryEncoding {
        match self {
            HistoryArg::Frames => HistoryEncoding::Frames,
            HistoryArg::Differences => HistoryEncoding::Differences,
        }
    }

    fn of(encoding: HistoryEncoding) -> Self {
        match encoding {
            HistoryEncoding::Frames => HistoryArg::Frames,
            HistoryEncoding::Differences => HistoryArg::Differences,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SpaceArg {
    Rest,
    World,
    Dif,
}

// The command line's spellings of the detail options, mapped once (the Python API parses the
// same spellings through these).
impl ModelArg {
    pub fn choice(self) -> ModelChoice {
        match self {
            ModelArg::Auto => ModelChoice::Auto,
            ModelArg::Sgplvm => ModelChoice::Fixed(ModelKind::Sgplvm),
            ModelArg::Gp => ModelChoice::Fixed(ModelKind::Gp),
            ModelArg::Linear => ModelChoice::Fixed(ModelKind::Linear),
            ModelArg::None => ModelChoice::Fixed(ModelKind::None),
        }
    }
}

impl RotationArg {
    pub fn representation(self) -> RotationRepresentation {
        match self {
            RotationArg::Exp => RotationRepresentation::ExpMap,
            RotationArg::Quat => RotationRepresentation::Quaternion,
            RotationArg::Euler => RotationRepresentation::Euler,
        }
    }
}

impl SpaceArg {
    pub fn space(self) -> ResidualSpace {
        match self {
            SpaceArg::Rest => ResidualSpace::Rest,
            SpaceArg::World => ResidualSpace::World,
            SpaceArg::Dif => ResidualSpace::Dif,
        }
    }
}

#[derive(Args, Debug, Clone)]
#[command(next_help_heading = DETAIL)]
pub struct DetailArgs {
    /// Detail model learning the residual from the joint motion.
    #[arg(long, value_enum, default_value_t = ModelArg::Auto)]
    pub model: ModelArg,
    /// Joint-rotation features.
    #[arg(help_heading = DETAIL_ADVANCED, long, value_enum, default_value_t = RotationArg::Exp)]
    pub rotation: RotationArg,
    /// Space of the residual offsets (rest: through each vertex's blended transform; world: after
    /// skinning; dif: differential coordinates of the mesh's faces in each vertex's rest frame).
    /// convert takes rest only.
    #[arg(help_heading = DETAIL_ADVANCED, long, value_enum, default_value_t = SpaceArg::Rest)]
    pub space: SpaceArg,
    /// Frames of joint rotations per feature vector (2 = frames t and t-1).
    #[arg(help_heading = DETAIL_ADVANCED, long, default_value_t = FeatureSpec::default().history, value_parser = positive_count)]
    pub history: usize,
    /// How the look-back frames enter the features: as they are, or as backward differences of
    /// the rotations (velocity, acceleration, ...), each normalised on its own.
    #[arg(help_heading = DETAIL_ADVANCED, long, value_enum, default_value_t = HistoryArg::of(FeatureSpec::default().encoding))]
    pub history_encoding: HistoryArg,
    /// Add each root's velocity, angular velocity and (history >= 3) acceleration in its own
    /// frame to the features (true/false).
    #[arg(help_heading = DETAIL_ADVANCED, long, default_value_t = FeatureSpec::default().root_motion, action = clap::ArgAction::Set)]
    pub root_motion: bool,
    /// Basis size: "predicted" (the fewest components whose error on held-out training frames is
    /// within 0.25 % of the best on every validation split; one basis per joint region), a fraction
    /// of the residual energy (0 < x < 1), or a count (x >= 1).
    #[arg(long, default_value = "predicted", value_parser = basis_size)]
    pub basis: BasisSize,
    /// Latent dimension of the sgplvm model: the paper's 4 by default; on the synthetic character
    /// 12-16 predict held-out frames best (docs/ablation.md).
    #[arg(help_heading = DETAIL_ADVANCED, long, default_value_t = SgplvmOptions::default().latent_dimension, value_parser = positive_count)]
    pub latent_dimension: usize,
    /// Learn the detail on a control mesh of this share of the vertices (0 < x <= 1; the paper
    /// used about 0.05) and interpolate the other vertices from it (RBF, per joint region).
    #[arg(long, value_name = "FRACTION")]
    pub multiresolution: Option<f64>,
    /// Most frames the detail model trains on, in runs of 4 consecutive frames evenly spaced over
    /// the motion (0: every frame); the rig is fitted and the detail predicted on every frame.
    #[arg(long, value_name = "N", default_value_t = DetailOptions::default().max_training_frames)]
    pub detail_frames: usize,
    /// The gp model with one length-scale per feature (relevance determination: joints that do
    /// not move the residual drop out of the distance) instead of one shared by every feature.
    #[arg(help_heading = DETAIL_ADVANCED, long)]
    pub gp_relevance: bool,
}

impl DetailArgs {
    pub fn detail_options(&self) -> DetailOptions {
        DetailOptions {
            model: self.model.choice(),
            space: self.space.space(),
            basis: self.basis,
            features: FeatureSpec { rotation: self.rotation.representation(), history: self.history, encoding: self.history_encoding.encoding(), root_motion: self.root_motion },
            sgplvm: SgplvmOptions { latent_dimension: self.latent_dimension, ..SgplvmOptions::default() },
            control_fraction: self.multiresolution,
            max_training_frames: self.detail_frames,
            gp_relevance: self.gp_relevance,
            ..DetailOptions::default()
        }
    }
}
