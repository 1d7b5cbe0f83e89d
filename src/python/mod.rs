//! The pyo3 module `skelcache._native`: the crate's readers, writers and command line, seen from
//! Python as numpy arrays and plain dicts. The documented API is the Python package over it
//! (python/skelcache/__init__.py); this file only converts between the two worlds.
//!
//! Conventions of the arrays handed to Python: positions (F, V, 3) float32, face arrays int32,
//! 4x4 transforms row-major as numpy indexes them (`m[i, j]` is row i, column j), acting on column
//! vectors (`p' = m @ p`, translation in the last column), as in glTF and nalgebra.

mod bridge;
mod flows;
mod live;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use numpy::ndarray::{Array2, Array3, Array4};
use numpy::{IntoPyArray, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::create_exception;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use crate::error::{Error, Result};
use crate::formats::{self, gltf, Format, ReadOptions};
use crate::model::{MeshAnimation, MeshPiece, Rig, SourceAsset, Topology, Transform, UpAxis};

create_exception!(
    skelcache,
    SkelcacheError,
    PyValueError,
    "A skelcache error: bad input (naming the file, frame, vertex or byte offset) or a bad request."
);

fn to_py_err(e: Error) -> PyErr {
    SkelcacheError::new_err(e.to_string())
}

/// Runs `work` turning a panic (a bug, never bad input) into an error rather than an abort of the
/// Python process or a PanicException the caller cannot reasonably catch.
fn guarded<T>(work: impl FnOnce() -> Result<T>) -> Result<T> {
    match catch_unwind(AssertUnwindSafe(work)) {
        Ok(result) => result,
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(Error::usage(format!("internal error (please report): {what}")))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Rust -> Python

fn animation_dict<'py>(py: Python<'py>, anim: &MeshAnimation) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    let flat: Vec<f32> = anim.positions.as_flattened().to_vec();
    let positions = Array3::from_shape_vec((anim.frame_count(), anim.vertex_count, 3), flat)
        .map_err(|e| SkelcacheError::new_err(format!("{}: positions do not form whole frames: {e}", anim.name)))?;
    dict.set_item("positions", positions.into_pyarray(py))?;
    match &anim.topology {
        Some(t) => {
            let counts: Vec<i32> = t.face_vertex_counts.iter().map(|&n| n as i32).collect();
            let indices: Vec<i32> = t.face_vertex_indices.iter().map(|&i| i as i32).collect();
            dict.set_item("face_vertex_counts", counts.into_pyarray(py))?;
            dict.set_item("face_vertex_indices", indices.into_pyarray(py))?;
        }
        None => {
            dict.set_item("face_vertex_counts", py.None())?;
            dict.set_item("face_vertex_indices", py.None())?;
        }
    }
    dict.set_item("fps", anim.fps)?;
    dict.set_item("start_frame", anim.start_frame)?;
    dict.set_item("name", &anim.name)?;
    dict.set_item("up_axis", anim.up_axis.map(|a| if a == UpAxis::Y { "Y" } else { "Z" }))?;
    dict.set_item("meters_per_unit", anim.meters_per_unit)?;
    dict.set_item("pieces", pieces_list(py, &anim.pieces)?)?;
    set_timing_and_source(&dict, anim.sample_times.as_deref(), anim.frames_per_second, anim.source.as_ref())?;
    dict.set_item("warnings", anim.warnings.clone())?;
    Ok(dict)
}

/// `pieces` as a list of dicts ("name", "first_vertex", "vertex_count").
fn pieces_list<'py>(py: Python<'py>, pieces: &[MeshPiece]) -> PyResult<Bound<'py, PyList>> {
    let list = PyList::empty(py);
    for piece in pieces {
        let p = PyDict::new(py);
        p.set_item("name", &piece.name)?;
        p.set_item("first_vertex", piece.first_vertex)?;
        p.set_item("vertex_count", piece.vertex_count)?;
        list.append(p)?;
    }
    Ok(list)
}

/// `pieces_list`'s dicts read back, each checked to lie inside `vertex_count` vertices.
fn pieces_from(pieces: &Bound<'_, PyAny>, vertex_count: usize, path: &Path) -> Result<Vec<MeshPiece>> {
    let bad = |msg: String| Error::format(path, None, msg);
    let list = pieces.try_iter().map_err(|_| bad("\"pieces\" is not a list".to_string()))?;
    let mut out = Vec::new();
    for (k, piece) in list.enumerate() {
        let piece = piece.map_err(|e| bad(format!("pieces[{k}]: {e}")))?;
        let get = |key: &str| piece.get_item(key).map_err(|_| bad(format!("pieces[{k}] has no {key:?}")));
        let parsed = MeshPiece {
            name: get("name")?.extract().map_err(|_| bad(format!("pieces[{k}].name is not a string")))?,
            first_vertex: get("first_vertex")?.extract().map_err(|_| bad(format!("pieces[{k}].first_vertex is not a count")))?,
            vertex_count: get("vertex_count")?.extract().map_err(|_| bad(format!("pieces[{k}].vertex_count is not a count")))?,
        };
        if parsed.first_vertex + parsed.vertex_count > vertex_count {
            return Err(bad(format!("pieces[{k}] ({}) runs past the {vertex_count} vertices", parsed.name)));
        }
        out.push(parsed);
    }
    Ok(out)
}

/// The keys an animation dict and a rig dict share beyond their frames: "times" (every frame's time
/// code, or None for one per time code from start_frame), "frames_per_second" and "source" (a dict
/// of "file" and "root", or None).
fn set_timing_and_source(dict: &Bound<'_, PyDict>, times: Option<&[f64]>, frames_per_second: Option<f64>, source: Option<&SourceAsset>) -> PyResult<()> {
    dict.set_item("times", times.map(|t| t.to_vec()))?;
    dict.set_item("frames_per_second", frames_per_second)?;
    match source {
        Some(source) => {
            let s = PyDict::new(dict.py());
            s.set_item("file", source.file.display().to_string())?;
            s.set_item("root", &source.root)?;
            dict.set_item("source", s)?;
        }
        None => dict.set_item("source", dict.py().None())?,
    }
    Ok(())
}

/// `set_timing_and_source`'s keys read back: (sample times unless one per time code, frames per
/// second, source), checked against `frames`.
fn timing_and_source_from(dict: &Bound<'_, PyDict>, frames: usize, path: &Path) -> Result<(Option<Vec<f64>>, Option<f64>, Option<SourceAsset>)> {
    let bad = |msg: String| Error::format(path, None, msg);
    let optional = |key: &str| dict.get_item(key).ok().flatten().filter(|v| !v.is_none());
    let times = match optional("times") {
        Some(t) => {
            let times: Vec<f64> = with_array(&t, "float64", "times", &path.display().to_string(), |flat: &[f64], _| Ok(flat.to_vec()))?;
            crate::model::mesh_animation::check_sample_times(&times, frames, &path.display().to_string())?;
            crate::model::irregular_times(&times)
        }
        None => None,
    };
    let frames_per_second = match optional("frames_per_second") {
        Some(v) => Some(v.extract::<f64>().ok().filter(|f| f.is_finite() && *f > 0.0).ok_or_else(|| bad("\"frames_per_second\" is not a positive number".into()))?),
        None => None,
    };
    let source = match optional("source") {
        Some(s) => {
            let get = |key: &str| -> Result<String> {
                s.get_item(key).ok().and_then(|v| v.extract::<String>().ok()).ok_or_else(|| bad(format!("source.{key} is not a string")))
            };
            Some(SourceAsset { file: PathBuf::from(get("file")?), root: get("root")? })
        }
        None => None,
    };
    Ok((times, frames_per_second, source))
}

/// Row-major (n, 4, 4) copies of column-major nalgebra matrices.
fn transforms_array(transforms: &[Transform]) -> Vec<f64> {
    let mut out = Vec::with_capacity(transforms.len() * 16);
    for m in transforms {
        for i in 0..4 {
            for j in 0..4 {
                out.push(m[(i, j)]);
            }
        }
    }
    out
}

fn truth_dict<'py>(py: Python<'py>, rig: &Rig) -> PyResult<Bound<'py, PyDict>> {
    let shape_err = |e: numpy::ndarray::ShapeError| SkelcacheError::new_err(format!("ground-truth rig: {e}"));
    let dict = PyDict::new(py);
    let joints = rig.skeleton.joint_count();
    dict.set_item("joint_names", rig.skeleton.joint_names.clone())?;
    let parents: Vec<i64> = rig.skeleton.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect();
    dict.set_item("parents", parents.into_pyarray(py))?;
    let bind = Array3::from_shape_vec((joints, 4, 4), transforms_array(&rig.skeleton.bind_transforms)).map_err(shape_err)?;
    dict.set_item("bind_transforms", bind.into_pyarray(py))?;
    let rest: Vec<f32> = rig.rest_positions.iter().flatten().copied().collect();
    dict.set_item("rest_positions", Array2::from_shape_vec((rig.rest_positions.len(), 3), rest).map_err(shape_err)?.into_pyarray(py))?;
    let (v, k) = (rig.weights.vertex_count(), rig.weights.influences);
    let indices: Vec<i32> = rig.weights.joint_indices.iter().map(|&j| j as i32).collect();
    dict.set_item("joint_indices", Array2::from_shape_vec((v, k), indices).map_err(shape_err)?.into_pyarray(py))?;
    dict.set_item("weights", Array2::from_shape_vec((v, k), rig.weights.weights.clone()).map_err(shape_err)?.into_pyarray(py))?;
    let world = Array4::from_shape_vec((rig.frame_count(), joints, 4, 4), transforms_array(&rig.joint_world)).map_err(shape_err)?;
    dict.set_item("joint_world", world.into_pyarray(py))?;
    dict.set_item("skinning_method", format!("{:?}", rig.method))?;
    Ok(dict)
}

// ---------------------------------------------------------------------------------------------
// Python -> Rust

/// `obj` as a C-contiguous numpy array of `dtype` (numpy converts lists, other dtypes, views).
fn contiguous<'py>(obj: &Bound<'py, PyAny>, dtype: &str) -> PyResult<Bound<'py, PyAny>> {
    let py = obj.py();
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", dtype)?;
    py.import("numpy")?.getattr("ascontiguousarray")?.call((obj,), Some(&kwargs))
}

/// `obj` as a contiguous numpy array of `dtype` (the name of `T`), lent to `use_array` as its flat
/// values and shape: every numpy input goes through here, and only the callers that keep the data
/// copy it.
fn with_array<T: numpy::Element, R>(
    obj: &Bound<'_, PyAny>,
    dtype: &str,
    what: &str,
    context: &str,
    use_array: impl FnOnce(&[T], &[usize]) -> Result<R>,
) -> Result<R> {
    let bad = |msg: String| Error::invalid(context, format!("{what}: {msg}"));
    let array = contiguous(obj, dtype).map_err(|e| bad(format!("not a {dtype} array: {e}")))?;
    let array = array.downcast::<PyArrayDyn<T>>().map_err(|e| bad(format!("not a {dtype} array: {e}")))?;
    let shape = array.shape().to_vec();
    let readonly = array.readonly();
    let flat = readonly.as_slice().map_err(|e| bad(format!("not contiguous: {e}")))?;
    use_array(flat, &shape)
}

/// Positions (frames, vertices, 3) as frames of points, with the vertex count.
fn positions_from(obj: &Bound<'_, PyAny>, context: &str) -> Result<(Vec<Vec<[f32; 3]>>, usize)> {
    with_array(obj, "float32", "positions", context, |flat: &[f32], shape| {
        if shape.len() != 3 || shape[2] != 3 {
            return Err(Error::invalid(context, format!("positions must have shape (frames, vertices, 3), got {shape:?}")));
        }
        let frames = flat.as_chunks::<3>().0.chunks_exact(shape[1].max(1)).take(shape[0]).map(|frame| frame.to_vec()).collect();
        Ok((frames, shape[1]))
    })
}

fn indices_from(obj: &Bound<'_, PyAny>, what: &str, context: &str) -> Result<Vec<u32>> {
    with_array(obj, "int64", what, context, |flat: &[i64], shape| {
        if shape.len() != 1 {
            return Err(Error::invalid(context, format!("{what} must be one-dimensional, got shape {shape:?}")));
        }
        flat.iter()
            .enumerate()
            .map(|(k, &i)| u32::try_from(i).map_err(|_| Error::invalid(context, format!("{what}[{k}] = {i} is out of range"))))
            .collect()
    })
}

fn topology_from(counts: Option<&Bound<'_, PyAny>>, indices: Option<&Bound<'_, PyAny>>, context: &str) -> Result<Option<Topology>> {
    let counts = counts.filter(|c| !c.is_none());
    let indices = indices.filter(|i| !i.is_none());
    match (counts, indices) {
        (None, None) => Ok(None),
        (Some(c), Some(i)) => Ok(Some(Topology {
            face_vertex_counts: indices_from(c, "face_vertex_counts", context)?,
            face_vertex_indices: indices_from(i, "face_vertex_indices", context)?,
        })),
        _ => Err(Error::invalid(context, "face_vertex_counts and face_vertex_indices must be given together")),
    }
}

/// The dict a Python reader returns (the shape `read` gives) as a checked `MeshAnimation`.
fn animation_from_dict(value: &Bound<'_, PyAny>, path: &Path) -> Result<MeshAnimation> {
    let context = path.display().to_string();
    let bad = |msg: String| Error::format(path, None, msg);
    let dict = value.downcast::<PyDict>().map_err(|_| bad("the reader did not return a dict".to_string()))?;
    let item = |key: &str| dict.get_item(key).map_err(|e| bad(format!("cannot read key {key:?}: {e}")));
    let positions = item("positions")?.ok_or_else(|| bad("the reader's dict has no \"positions\"".to_string()))?;
    let (frames, _) = positions_from(&positions, &context)?;
    let counts = item("face_vertex_counts")?;
    let indices = item("face_vertex_indices")?;
    let topology = topology_from(counts.as_ref(), indices.as_ref(), &context)?;
    let number = |key: &str, default: f64| -> Result<f64> {
        match item(key)? {
            Some(v) if !v.is_none() => v.extract::<f64>().map_err(|_| bad(format!("{key:?} is not a number"))),
            _ => Ok(default),
        }
    };
    let fps = number("fps", 30.0)?;
    let start_frame = number("start_frame", 0.0)?;
    let name = match item("name")? {
        Some(v) if !v.is_none() => v.extract::<String>().map_err(|_| bad("\"name\" is not a string".to_string()))?,
        _ => path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
    };
    let mut anim = MeshAnimation::new(name, topology, frames, fps, start_frame)
        .map_err(|e| bad(e.to_string()))?;
    if let Some(v) = item("up_axis")?.filter(|v| !v.is_none()) {
        anim.up_axis = match v.extract::<String>().as_deref() {
            Ok("Y") | Ok("y") => Some(UpAxis::Y),
            Ok("Z") | Ok("z") => Some(UpAxis::Z),
            _ => return Err(bad("\"up_axis\" must be \"Y\" or \"Z\"".to_string())),
        };
    }
    if let Some(v) = item("meters_per_unit")?.filter(|v| !v.is_none()) {
        anim.meters_per_unit = Some(v.extract::<f64>().map_err(|_| bad("\"meters_per_unit\" is not a number".to_string()))?);
    }
    if let Some(pieces) = item("pieces")?.filter(|v| !v.is_none()) {
        anim.pieces = pieces_from(&pieces, anim.vertex_count, path)?;
    }
    let frames = anim.frame_count();
    (anim.sample_times, anim.frames_per_second, anim.source) = timing_and_source_from(dict, frames, path)?;
    if let Some(warnings) = item("warnings")?.filter(|v| !v.is_none()) {
        anim.warnings = warnings.extract().map_err(|_| bad("\"warnings\" is not a list of strings".to_string()))?;
    }
    Ok(anim)
}

fn options_dict<'py>(py: Python<'py>, options: &ReadOptions) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("topology", options.topology.as_ref().map(|p| p.display().to_string()))?;
    dict.set_item("fps", options.fps)?;
    dict.set_item("clip", options.clip.clone())?;
    dict.set_item("prim", options.prim.clone())?;
    Ok(dict)
}

/// A Python exception raised by a reader, as one line (its message, or its type when it has none).
fn exception_message(py: Python<'_>, err: &PyErr, path: &Path) -> String {
    let value = err.value(py);
    let text = value.str().map(|s| s.to_string()).unwrap_or_default();
    let type_name = value.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "exception".to_string());
    let text = if text.is_empty() { type_name } else { text };
    // Readers that already name the file would otherwise name it twice.
    let prefix = format!("{}: ", path.display());
    let text = text.strip_prefix(&prefix).unwrap_or(&text).to_string();
    text.lines().next().unwrap_or_default().to_string()
}

/// skelcache._extras.MissingExtra (an optional package is not installed) as its own line, which
/// names the file and the extra already ("reading shot.abc needs the 'alembic' extra: ...").
fn missing_extra(py: Python<'_>, err: &PyErr) -> Option<Error> {
    let value = err.value(py);
    let is_missing = value.get_type().name().is_ok_and(|n| n.to_string() == "MissingExtra");
    is_missing.then(|| Error::usage(value.str().map(|s| s.to_string()).unwrap_or_default().lines().next().unwrap_or_default()))
}

/// The error a Python exception raised by the bridge (skelcache's own Python side) on `path`
/// stands for: bad input when it says so (SkelcacheError and its UsdInputError, pxr's
/// Tf.ErrorException, an OSError), naming the file; any other exception is a fault of skelcache.
fn python_error(py: Python<'_>, err: &PyErr, path: &Path) -> Error {
    if let Some(missing) = missing_extra(py, err) {
        return missing;
    }
    let message = exception_message(py, err, path);
    let value = err.value(py);
    let type_name = value.get_type().name().map(|n| n.to_string()).unwrap_or_default();
    let is_input = err.is_instance_of::<SkelcacheError>(py)
        || err.is_instance_of::<pyo3::exceptions::PyOSError>(py)
        || type_name == "ErrorException"
        || err.is_instance_of::<pyo3::exceptions::PyMemoryError>(py);
    if is_input {
        Error::format(path, None, message)
    } else {
        Error::Internal(format!("{}: {type_name}: {message}", path.display()))
    }
}

fn read_options(topology: Option<PathBuf>, fps: Option<f64>, clip: Option<String>, prim: Option<String>) -> ReadOptions {
    ReadOptions { topology, fps, clip, prim }
}

// ---------------------------------------------------------------------------------------------
// The module's functions

/// Reads a point cache of any supported format (Python readers included).
#[pyfunction]
#[pyo3(signature = (path, topology=None, fps=None, clip=None, prim=None))]
fn read(
    py: Python<'_>,
    path: PathBuf,
    topology: Option<PathBuf>,
    fps: Option<f64>,
    clip: Option<String>,
    prim: Option<String>,
) -> PyResult<Py<PyDict>> {
    let options = read_options(topology, fps, clip, prim);
    // Without the GIL, so that a reader written in Python can take it from any thread.
    let anim = py.detach(|| guarded(|| formats::read(&path, &options))).map_err(to_py_err)?;
    Ok(animation_dict(py, &anim)?.unbind())
}

/// Writes a point cache in the format named by the extension of `path`, atomically.
#[pyfunction]
#[pyo3(signature = (path, positions, face_vertex_counts=None, face_vertex_indices=None, fps=30.0, start_frame=0.0))]
fn write(
    py: Python<'_>,
    path: PathBuf,
    positions: &Bound<'_, PyAny>,
    face_vertex_counts: Option<&Bound<'_, PyAny>>,
    face_vertex_indices: Option<&Bound<'_, PyAny>>,
    fps: f64,
    start_frame: f64,
) -> PyResult<()> {
    let context = path.display().to_string();
    let (frames, _) = positions_from(positions, &context).map_err(to_py_err)?;
    let topology = topology_from(face_vertex_counts, face_vertex_indices, &context).map_err(to_py_err)?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let anim = MeshAnimation::new(name, topology, frames, fps, start_frame).map_err(to_py_err)?;
    py.detach(|| guarded(|| formats::write(&anim, &path))).map_err(to_py_err)
}

/// Reads a glTF animation: the point cache, the file's clips and the ground-truth skin.
#[pyfunction]
#[pyo3(signature = (path, fps=None, clip=None))]
fn read_gltf(py: Python<'_>, path: PathBuf, fps: Option<f64>, clip: Option<String>) -> PyResult<Py<PyDict>> {
    let options = read_options(None, fps, clip, None);
    let read = py
        .detach(|| {
            guarded(|| {
                let read = gltf::read(&path, &options)?;
                read.animation.check()?;
                Ok(read)
            })
        })
        .map_err(to_py_err)?;
    let dict = animation_dict(py, &read.animation)?;
    let clips = PyList::empty(py);
    for c in &read.clips {
        let d = PyDict::new(py);
        d.set_item("name", &c.name)?;
        d.set_item("duration", c.duration)?;
        clips.append(d)?;
    }
    dict.set_item("clips", clips)?;
    dict.set_item("clip", &read.clip)?;
    match &read.truth {
        Some(rig) => dict.set_item("truth", truth_dict(py, rig)?)?,
        None => dict.set_item("truth", py.None())?,
    }
    Ok(dict.unbind())
}

/// Registers `reader(path, options) -> dict` (the dict `read` returns) for a format the crate
/// does not read itself ("alembic" or "usd"); it then serves `read` and every subcommand.
#[pyfunction]
fn register_reader(format_name: &str, reader: Bound<'_, PyAny>) -> PyResult<()> {
    let format = match format_name {
        "alembic" => Format::Alembic,
        "usd" => Format::Usd,
        other => {
            return Err(SkelcacheError::new_err(format!(
                "cannot register a reader for {other:?}: only \"alembic\" and \"usd\" are read outside Rust"
            )))
        }
    };
    if !reader.is_callable() {
        return Err(SkelcacheError::new_err(format!("the reader registered for {format_name:?} is not callable")));
    }
    let reader: Py<PyAny> = reader.unbind();
    formats::register_external_reader(
        format,
        Arc::new(move |path: &Path, options: &ReadOptions| {
            Python::attach(|py| {
                // A registered reader says what is wrong with the file by whatever it raises.
                let as_input = |e: PyErr| missing_extra(py, &e).unwrap_or_else(|| Error::format(path, None, exception_message(py, &e, path)));
                let options = options_dict(py, options).map_err(as_input)?;
                let value = reader.bind(py).call1((path.display().to_string(), options)).map_err(as_input)?;
                animation_from_dict(&value, path)
            })
        }),
    );
    Ok(())
}

/// Registers the object that reaches pxr and alembic3d for the core (python/skelcache/bridge.py):
/// rig stages, USD / Alembic point-cache writing, validation.
/// Per-frame bounds (F, 2, 3) of positions (F, V, 3): the extents a USD point cache carries,
/// computed in parallel on the array's own buffer.
#[pyfunction]
fn frame_bounds<'py>(py: Python<'py>, positions: Bound<'py, PyAny>) -> PyResult<Bound<'py, PyAny>> {
    let (frames, bounds) = with_array(&positions, "float32", "positions", "frame_bounds", |flat: &[f32], shape| {
        if shape.len() != 3 || shape[2] != 3 || shape[1] == 0 {
            return Err(Error::invalid("frame_bounds", format!("positions must have shape (frames, vertices >= 1, 3), got {shape:?}")));
        }
        use rayon::prelude::*;
        let bounds: Vec<f32> = flat
            .as_chunks::<3>()
            .0
            .par_chunks_exact(shape[1])
            .flat_map_iter(|frame| {
                let (lo, hi) = crate::model::bounds_of(frame);
                lo.into_iter().chain(hi)
            })
            .collect();
        Ok((shape[0], bounds))
    })
    .map_err(to_py_err)?;
    let out = Array3::from_shape_vec((frames, 2, 3), bounds).map_err(|e| SkelcacheError::new_err(e.to_string()))?;
    Ok(out.into_pyarray(py).into_any())
}

#[pyfunction]
fn register_bridge(bridge: Bound<'_, PyAny>) -> PyResult<()> {
    crate::formats::bridge::register(Arc::new(bridge::PyBridge(bridge.unbind())));
    Ok(())
}

/// The layout of a detail model's bytes (a stage's `skelcache:payload`), read by the parser a bake
/// uses: vertex_count, joint_names, model_type, history, shape_count (shape 0 included) and
/// basis_in_blend_shapes. A corrupt payload raises SkelcacheError naming `source` and the byte.
#[pyfunction]
fn model_layout<'py>(py: Python<'py>, payload: &[u8], source: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let layout = guarded(|| crate::detail::io::model_layout(payload, &source)).map_err(to_py_err)?;
    let dict = PyDict::new(py);
    dict.set_item("vertex_count", layout.vertex_count)?;
    dict.set_item("joint_names", layout.joint_names)?;
    dict.set_item("model_type", layout.kind.name())?;
    dict.set_item("history", layout.history)?;
    dict.set_item("shape_count", layout.shape_count)?;
    dict.set_item("basis_in_blend_shapes", layout.storage == crate::detail::io::BasisStorage::BlendShapes)?;
    Ok(dict)
}

/// A process started for this one's work (a batch's shot): a stop by a signal is passed on to it.
#[pyfunction]
fn track_child(pid: i32) {
    crate::cli::signals::track_child(pid);
}

#[pyfunction]
fn untrack_child(pid: i32) {
    crate::cli::signals::untrack_child(pid);
}

/// Tracks a temporary that Python writes (pxr, Alembic), so that a stop by a signal removes it.
#[pyfunction]
fn track_temporary(path: PathBuf) {
    crate::formats::atomic::track(path, false);
}

/// Renames a tracked temporary into place (under the lock a stop takes), or with `target` None
/// forgets it (already removed).
#[pyfunction]
#[pyo3(signature = (path, target=None))]
fn finish_temporary(path: PathBuf, target: Option<PathBuf>) -> PyResult<()> {
    let renamed = match &target {
        Some(target) => crate::formats::atomic::commit(|| std::fs::rename(&path, target)),
        None => Ok(()),
    };
    crate::formats::atomic::untrack(&path);
    renamed.map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: {e}", target.unwrap_or(path).display())))
}

/// Runs the skelcache command line (`argv[0]` is the program name) and returns its exit code.
/// Arguments are OS strings: a path that is not UTF-8 (Python's surrogate escapes) passes through.
#[pyfunction]
fn run_cli(py: Python<'_>, argv: Vec<std::ffi::OsString>) -> i32 {
    // The console script is a process of its own: Unix pipe and signal behaviour, as the binary.
    crate::cli::signals::quiet_on_closed_pipe();
    crate::cli::signals::stop_on_signals();
    py.detach(|| {
        let code = match catch_unwind(AssertUnwindSafe(|| crate::cli::run(argv))) {
            Ok(code) => code,
            Err(_) => {
                eprintln!("skelcache: error: internal error (please report)");
                1
            }
        };
        use std::io::Write;
        let _ = std::io::stdout().flush();
        code
    })
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("SkelcacheError", m.py().get_type::<SkelcacheError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(read, m)?)?;
    m.add_function(wrap_pyfunction!(write, m)?)?;
    m.add_function(wrap_pyfunction!(read_gltf, m)?)?;
    m.add_function(wrap_pyfunction!(register_reader, m)?)?;
    m.add_function(wrap_pyfunction!(register_bridge, m)?)?;
    m.add_function(wrap_pyfunction!(frame_bounds, m)?)?;
    m.add_function(wrap_pyfunction!(model_layout, m)?)?;
    m.add_function(wrap_pyfunction!(run_cli, m)?)?;
    m.add_function(wrap_pyfunction!(track_temporary, m)?)?;
    m.add_function(wrap_pyfunction!(track_child, m)?)?;
    m.add_function(wrap_pyfunction!(untrack_child, m)?)?;
    m.add_function(wrap_pyfunction!(finish_temporary, m)?)?;
    m.add_class::<live::DetailPredictor>()?;
    m.add_function(wrap_pyfunction!(flows::convert, m)?)?;
    m.add_function(wrap_pyfunction!(flows::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(flows::bake, m)?)?;
    m.add_function(wrap_pyfunction!(flows::resolve, m)?)?;
    m.add_function(wrap_pyfunction!(flows::report, m)?)?;
    m.add_function(wrap_pyfunction!(flows::fit_pose, m)?)?;
    Ok(())
}
