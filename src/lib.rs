//! skelcache: point-cached mesh animation to a UsdSkel rig plus a learned detail model, and back.
//!
//! Layout, in the order the data flows (docs/DESIGN.md, "Data flow"): `formats` (readers and
//! writers at the edges) -> `model` (the data types: animation, rig, rig stage) and `math`
//! (skinning, metrics, keyframes) -> `rig` (the coarse fit: bones, hierarchy, weights, motion) ->
//! `detail` (the fine part: residuals, blend-shape basis, regressors, model files) -> `flow`
//! (convert, evaluate, bake, resolve, fit-pose: typed requests to typed reports) -> `cli` (the
//! command line, one thin file per subcommand) and `python` (the pyo3 bindings, behind the
//! `python` feature). `synth` writes the built-in benchmark character; `progress` draws bars; `cpu` chooses our own
//! kernels at run time.

pub mod cli;
pub mod cpu;
pub mod detail;
pub mod error;
pub mod flow;
pub mod formats;
pub mod math;
pub mod model;
pub mod progress;
pub mod rig;
pub mod synth;

#[cfg(feature = "python")]
mod python;

pub use error::{Error, Result};
