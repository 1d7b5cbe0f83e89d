//! The fine half of the hybrid representation (MCA_F): what skinning cannot reproduce, learned as
//! a function of the skeleton's motion so that it follows an edit (DESIGN.md section 6).
//!
//! residuals (input minus skinning) -> pca (the blend-shape basis) ; features (joint rotations)
//! -> a regressor (sgplvm | gp | linear | none) -> model (one interface) -> io (model files).

pub mod features;
pub mod gp;
pub mod gp_likelihood;
pub mod io;
pub mod kernel;
pub mod linear;
pub mod model;
pub mod pca;
pub mod residuals;
pub mod scg;
pub mod sgplvm;

pub use features::{FeatureNormalisation, FeatureSpec, RotationRepresentation};
pub use model::{fit_detail_model, DetailModel, DetailOptions, DetailPrediction, ModelKind, Regressor};
pub use pca::{BasisSize, PcaBasis};
pub use residuals::{apply_offsets, residual_matrix, ResidualSpace};
