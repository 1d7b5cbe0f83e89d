//! skelcache: point-cached mesh animation to a UsdSkel rig plus a learned detail model, and back.
//!
//! Layout: `model` (data types), `math` (skinning, metrics, fitting), `formats` (readers and
//! writers at the edges), `synth` (the built-in benchmark character), `cli` (the command surface),
//! `python` (the pyo3 bindings, behind the `python` feature).

pub mod cli;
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
