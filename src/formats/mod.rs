//! Format adapters at the edges: every reader produces a checked `MeshAnimation`, every writer
//! takes one. The format is chosen by the path (extension, or a folder / glob for OBJ sequences).
//! Formats read outside Rust (USD and Alembic, through the Python package) plug in as external readers.

pub mod atomic;
mod binary;
pub mod bridge;
pub mod bvh;
pub mod glb_write;
pub mod gltf;
pub mod mdd;
pub mod obj;
pub mod pc2;
pub mod rig_json;
pub mod vat;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use crate::error::{Error, Result};
use crate::model::MeshAnimation;

/// Frame rate assumed for formats that store none (OBJ sequences, PC2) when `--fps` is not given.
pub const DEFAULT_FPS: f64 = 30.0;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    ObjSequence,
    Pc2,
    Mdd,
    Gltf,
    Alembic,
    Usd,
    /// Vertex animation textures (write only).
    Vat,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::ObjSequence => "obj-sequence",
            Format::Pc2 => "pc2",
            Format::Mdd => "mdd",
            Format::Gltf => "gltf",
            Format::Alembic => "alembic",
            Format::Usd => "usd",
            Format::Vat => "exr-vat",
        }
    }

    /// The format of `path`: by extension, and a folder or a glob pattern is an OBJ sequence.
    pub fn of_path(path: &Path) -> Result<Format> {
        let text = path.to_string_lossy();
        if path.is_dir() || text.contains('*') || text.contains('?') {
            return Ok(Format::ObjSequence);
        }
        let ext = extension(path);
        match ext.as_str() {
            "obj" => Ok(Format::ObjSequence),
            "pc2" => Ok(Format::Pc2),
            "mdd" => Ok(Format::Mdd),
            "gltf" | "glb" => Ok(Format::Gltf),
            "abc" => Ok(Format::Alembic),
            "usd" | "usda" | "usdc" | "usdz" => Ok(Format::Usd),
            "exr" => Ok(Format::Vat),
            _ => Err(Error::usage(format!(
                "{}: unknown point-cache format (expected .obj sequence folder or glob, .pc2, .mdd, .gltf, .glb, .abc, .usd, .usda, .usdc, .usdz)",
                path.display()
            ))),
        }
    }
}

/// The lower-case extension of `path` ("" without one): the one place extensions are read.
pub fn extension(path: &Path) -> String {
    path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default()
}

/// A USD layer skelcache writes (rig stages, override layers): .usd, .usda or .usdc.
pub fn is_usd_layer(path: &Path) -> bool {
    matches!(extension(path).as_str(), "usd" | "usda" | "usdc")
}

/// What a reader may need beyond the path.
#[derive(Debug, Clone, Default)]
pub struct ReadOptions {
    /// Mesh file giving the faces of a PC2 or MDD cache (which store points only).
    pub topology: Option<PathBuf>,
    /// Sampling rate for formats that evaluate an animation (glTF), overriding the file's own.
    pub fps: Option<f64>,
    /// Animation clip to evaluate (glTF), by name; the first clip when absent.
    pub clip: Option<String>,
    /// Mesh prim to read (USD), found automatically when absent.
    pub prim: Option<String>,
}

/// A reader implemented outside Rust (the Python package registers USD and Alembic).
pub type ExternalReader = Arc<dyn Fn(&Path, &ReadOptions) -> Result<MeshAnimation> + Send + Sync>;

fn external_readers() -> &'static Mutex<HashMap<Format, ExternalReader>> {
    static READERS: OnceLock<Mutex<HashMap<Format, ExternalReader>>> = OnceLock::new();
    READERS.get_or_init(|| Mutex::new(HashMap::new()))
}

pub fn register_external_reader(format: Format, reader: ExternalReader) {
    external_readers().lock().expect("reader registry poisoned").insert(format, reader);
}

/// Reads any supported point cache into a checked `MeshAnimation`.
pub fn read(path: &Path, options: &ReadOptions) -> Result<MeshAnimation> {
    let format = Format::of_path(path)?;
    let anim = match format {
        Format::ObjSequence => {
            let mut anim = obj::read_sequence(path)?;
            anim.fps = options.fps.unwrap_or(DEFAULT_FPS);
            anim
        }
        Format::Pc2 => pc2::read_at_rate(path, options.topology.as_deref(), options.fps.unwrap_or(DEFAULT_FPS))?,
        // MDD stores its times; --fps only stands in when they are all equal.
        Format::Mdd => mdd::read_full(path, options.topology.as_deref(), options.fps.unwrap_or(DEFAULT_FPS))?.animation,
        Format::Gltf => gltf::read(path, options)?.animation,
        Format::Vat => {
            return Err(Error::usage(format!("{}: vertex animation textures are an output format only", path.display())))
        }
        Format::Alembic | Format::Usd => {
            let reader = external_readers().lock().expect("reader registry poisoned").get(&format).cloned();
            match reader {
                Some(reader) => reader(path, options)?,
                None => {
                    return Err(Error::usage(format!(
                        "{}: {} files are read through pxr / alembic3d in the Python package; run `python -m skelcache` (or the `skelcache` console script from the project's .venv)",
                        path.display(),
                        format.name()
                    )))
                }
            }
        }
    };
    check_read(&anim, path)?;
    Ok(anim)
}

/// Some frames of a point cache, read without the others.
pub struct SampledFrames {
    /// The frames read, as an animation of those frames (the file's rate and start frame).
    pub animation: MeshAnimation,
    /// The file's frames, all of them.
    pub frame_count: usize,
}

/// At most `most` evenly spaced frames of the cache at `path`, the first and last included (`read`
/// of PC2 and MDD seeks to them; other formats are read whole and every frame is kept).
pub fn read_spaced_frames(path: &Path, options: &ReadOptions, most: usize) -> Result<SampledFrames> {
    let fps = options.fps.unwrap_or(DEFAULT_FPS);
    let (animation, frame_count) = match Format::of_path(path)? {
        Format::Pc2 => pc2::read_frames_at_rate(path, options.topology.as_deref(), fps, Some(most))?,
        Format::Mdd => {
            let read = mdd::read_frames_full(path, options.topology.as_deref(), fps, Some(most))?;
            (read.animation, read.file_frames)
        }
        _ => {
            let animation = read(path, options)?;
            let frames = animation.frame_count();
            (animation, frames)
        }
    };
    Ok(SampledFrames { animation, frame_count })
}

/// Runs the input checks of `MeshAnimation::check` on what was read from `path`, naming the file
/// in the message (the animation's own name is only its stem).
pub(crate) fn check_read(anim: &MeshAnimation, path: &Path) -> Result<()> {
    anim.check().map_err(|e| match e {
        Error::Invalid { message, .. } => Error::invalid(path.display().to_string(), message),
        other => other,
    })
}

/// Writes a point cache in the format of `path`, atomically.
/// A path without an extension that does not exist yet names the folder of a new OBJ sequence.
pub fn write(anim: &MeshAnimation, path: &Path) -> Result<()> {
    match output_format(path)? {
        Format::ObjSequence => obj::write_sequence(anim, path),
        Format::Pc2 => pc2::write(anim, path),
        Format::Mdd => mdd::write(anim, path),
        Format::Gltf => glb_write::write_morph_animation(anim, path),
        Format::Vat => vat::write(anim, path),
        format @ (Format::Usd | Format::Alembic) => bridge::get(&format!("writing {} ({})", path.display(), format.name()))?.write_point_cache(anim, path, None, false),
    }
}

/// What writing `anim` to `path` does not carry, one warning each: several meshes merged into one
/// point cache (the formats that hold one mesh, and USD or Alembic without the source asset),
/// and sample times a format without times cannot hold.
pub fn carry_warnings(anim: &MeshAnimation, path: &Path) -> Vec<String> {
    let mut warnings = Vec::new();
    let format = output_format(path).ok();
    let keeps_meshes = matches!(format, Some(Format::Usd | Format::Alembic)) && anim.source.is_some();
    if anim.pieces.len() > 1 && !keeps_meshes {
        let runs: Vec<String> = anim.pieces.iter().map(|p| format!("{} (vertices {}-{})", p.name, p.first_vertex, p.first_vertex + p.vertex_count - 1)).collect();
        let into = if format == Some(Format::Gltf) && anim.render.is_some() {
            "become the primitives of one glTF mesh, their names not kept"
        } else {
            "are merged into one point cache"
        };
        warnings.push(format!("{}: the {} meshes {into}: {}", path.display(), anim.pieces.len(), runs.join(", ")));
    }
    let holds_times = matches!(format, Some(Format::Usd | Format::Mdd | Format::Alembic));
    if anim.sample_times.is_some() && !holds_times {
        warnings.push(format!(
            "{}: the samples' own time codes ({} to {}) are not kept: {} stores one frame per time code from {}",
            path.display(),
            anim.time_code(0),
            anim.time_code(anim.frame_count().saturating_sub(1)),
            format.map_or("the format", |f| f.name()),
            anim.start_frame
        ));
    }
    warnings
}

/// The format `write` gives `path`, checked before any work: a path without an extension is an
/// OBJ sequence folder; a path with one is that format, and must not be an existing folder.
pub fn output_format(path: &Path) -> Result<Format> {
    let ext = extension(path);
    if ext.is_empty() {
        return if path.exists() && !path.is_dir() {
            Err(Error::usage(format!("{}: a file without an extension; an OBJ sequence is written as a folder (or give .pc2, .mdd, .glb, .abc, .usd, .usda, .usdc, .exr)", path.display())))
        } else {
            Ok(Format::ObjSequence)
        };
    }
    if path.is_dir() {
        return Err(Error::usage(format!("{} is an existing folder: give a file name, or a folder name without an extension for an OBJ sequence", path.display())));
    }
    match ext.as_str() {
        "pc2" => Ok(Format::Pc2),
        "mdd" => Ok(Format::Mdd),
        "glb" => Ok(Format::Gltf),
        "abc" => Ok(Format::Alembic),
        "usd" | "usda" | "usdc" => Ok(Format::Usd),
        "exr" => Ok(Format::Vat),
        _ => Err(Error::usage(format!(
            "{}: skelcache writes point caches as .pc2, .mdd, .glb, .abc, .usd, .usda, .usdc, .exr (vertex animation texture) or an OBJ sequence folder (no extension)",
            path.display()
        ))),
    }
}
