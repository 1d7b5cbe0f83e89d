//! The math in the middle: knows the data model, nothing of files or the command line.

pub mod decimate;
pub mod keyframes;
pub mod metrics;
pub mod normals;
pub mod raster;
pub mod skinning;
