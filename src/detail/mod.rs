//! The fine half of the hybrid representation (MCA_F): what skinning cannot reproduce, learned as
//! a function of the skeleton's motion so that it follows an edit (docs/DESIGN.md, "Detail").
//!
//! residuals (input minus skinning; in the DIF space its differential coordinates: laplacian, differential) -> pca (the basis, on every vertex or on a multiresolution control mesh) -> shapes (the basis as blend shapes, weights in [0, 1]) ; features (joint rotations)
//! -> a regressor (sgplvm | gp | linear | none) -> model (one interface) -> io (model files);
//! live (a DCC's pose, one frame at a time).

pub mod differential;
pub mod features;
pub mod gp;
pub mod gp_likelihood;
pub mod io;
pub mod kernel;
pub mod laplacian;
pub mod linear;
pub mod live;
pub mod model;
pub mod multiresolution;
pub mod pca;
pub mod residuals;
pub mod scg;
pub mod sgplvm;
pub mod shapes;

pub use features::{FeatureNormalisation, FeatureSpec, RotationRepresentation};
pub use model::{fit_detail_model, DetailModel, DetailOptions, DetailPrediction, ModelChoice, ModelKind, Regressor};
pub use shapes::ShapeBasis;
pub use pca::{BasisSize, PcaBasis};
pub use residuals::{apply_offsets, residual_matrix, ResidualSpace};
