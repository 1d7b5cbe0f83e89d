//! USD and Alembic go through the Python package: pxr (usd-core) composes layers the way every USD
//! tool does, and alembic3d is the reference Alembic library. The package registers a `Bridge` when
//! it loads; without one (the bare Rust binary), every path that needs it says so.
//! Point caches are read through `formats::register_external_reader`; everything else is here.

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{Error, Result};
use crate::model::{BlendShapeData, MeshAnimation, RigStage};

/// Bytes of the values a rig stage holds, per part, and of the whole file.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct StageBytes {
    /// The file on disk.
    pub stage: u64,
    /// Joints, bind and rest transforms, per-frame translations, rotations and scales.
    pub skeleton_animation: u64,
    /// Rest points, faces, joint indices and weights.
    pub mesh_weights: u64,
    /// Detail blend-shape offsets (and point indices where sparse) and their per-frame weights.
    pub blend_shapes: u64,
    /// The detail model's payload.
    pub model: u64,
}

pub trait Bridge: Send + Sync {
    /// Writes a rig stage (usda / usdc by extension); returns its size per part.
    fn write_rig_stage(&self, stage: &RigStage, path: &Path) -> Result<StageBytes>;
    /// Reads a composed rig stage, its joint motion evaluated by UsdSkel on every whole time code
    /// of `frames` (first, last), or of the stage's range. A range of a stage with a detail model
    /// starts `history_frames` early, at the frames the model looks back on.
    fn read_rig_stage(&self, path: &Path, frames: Option<(f64, f64)>, shapes: BlendShapeData) -> Result<RigStage>;
    /// Every file the USD stage at `path` composes (the layer itself, sublayers, references,
    /// payloads, the assets they name), resolved.
    fn composed_files(&self, path: &Path) -> Result<Vec<PathBuf>>;
    /// Writes a point cache that Rust does not write itself (USD, Alembic), with an optional
    /// per-frame confidence; with `over`, a USD override layer of the animation's source asset.
    fn write_point_cache(&self, anim: &MeshAnimation, path: &Path, confidence: Option<&[f64]>, over: bool) -> Result<()>;
    /// Writes an override layer over `rig` holding only the blend-shape weights at `times`.
    fn write_shape_weights_layer(&self, rig: &Path, out: &Path, times: &[f64], weights: &[Vec<f32>]) -> Result<()>;
    /// Writes a layer that sublayers `rig` and holds `stage`'s joint motion and shape weights as the
    /// rig's SkelAnimation over `stage`'s frames.
    fn write_animation_layer(&self, rig: &Path, out: &Path, stage: &RigStage) -> Result<()>;
    /// Runs a batch request (`cli::batch`'s arguments as JSON) over `manifest`, returns the exit code.
    fn batch(&self, manifest: &Path, request_json: &str) -> Result<i32>;
    /// Writes the detail model of the rig stage at `path` to `out` (its payload bytes) and returns,
    /// as JSON, what a DCC needs to predict the detail live (`skelcache export-model`).
    fn export_model(&self, path: &Path, out: &Path) -> Result<String>;
    /// Validates a stage, prints the report (JSON or text), returns the exit code (0, 1, 2).
    fn validate(&self, path: &Path, json: bool) -> Result<i32>;
    /// Writes the review report of `stage` (flow::report): its figures as `document_json`, its
    /// images and the player's data as named `blobs`; the plots also as PNG into `png`. Returns
    /// the PNG files written.
    fn write_report(&self, output: &Path, png: Option<&Path>, stage: &Path, document_json: &str, blobs: &[(String, Vec<u8>)]) -> Result<Vec<PathBuf>>;
}

fn slot() -> &'static Mutex<Option<Arc<dyn Bridge>>> {
    static BRIDGE: OnceLock<Mutex<Option<Arc<dyn Bridge>>>> = OnceLock::new();
    BRIDGE.get_or_init(|| Mutex::new(None))
}

pub fn register(bridge: Arc<dyn Bridge>) {
    *slot().lock().expect("bridge registry poisoned") = Some(bridge);
}

/// The registered bridge, or an error saying that `what` needs the Python package.
pub fn get(what: &str) -> Result<Arc<dyn Bridge>> {
    slot().lock().expect("bridge registry poisoned").clone().ok_or_else(|| {
        Error::usage(format!(
            "{what} needs USD / Alembic through the Python package (pxr, alembic3d): run the `skelcache` console script of the project's .venv (make setup), not the bare Rust binary"
        ))
    })
}

/// True when a path is written through the bridge rather than by a Rust writer.
pub fn writes(path: &Path) -> bool {
    crate::formats::is_usd_layer(path) || crate::formats::extension(path) == "abc"
}
