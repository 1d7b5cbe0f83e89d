//! The flows as typed Python functions: keyword options taken by name into the flows' own request
//! structs (the defaults are those of the core's option structs, the spellings those of the
//! command line's parsers), reports returned as dicts of the report structs. No argv, no captured
//! stdout: `skelcache.convert(..., bones=12)` is `flow::convert::convert_file` with
//! `FitOptions { bones: 12, ..default }`.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::PathBuf;

use clap::ValueEnum;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde::Serialize;

use super::{guarded, to_py_err, SkelcacheError};
use crate::cli::options::{basis_size, HistoryArg, ModelArg, RotationArg, SpaceArg};
use crate::error::Result;
use crate::flow::bake::{bake_file, BakeRequest, StageFrames};
use crate::flow::convert::{convert_file, ConvertOptions, ConvertRequest};
use crate::flow::evaluate::{self as evaluate_flow, EvaluateOptions, Holdout};
use crate::flow::fit_pose::{fit_pose_file, FitPoseRequest};
use crate::flow::report::{report_file, ReportRequest};
use crate::flow::resolve::{resolve_file, ResolveRequest};
use crate::flow::InputSpec;
use crate::formats::ReadOptions;
use crate::model::SkinningMethod;

/// What a keyword option of Rust type `T` takes, in Python's words.
fn python_type_name<T>() -> &'static str {
    match std::any::type_name::<T>().rsplit("::").next().unwrap_or("") {
        "usize" | "u64" | "u32" | "u16" | "u8" | "i64" | "i32" => "an int",
        "f64" | "f32" => "a number (float or int)",
        "bool" => "a bool",
        "String" => "a str",
        "PathBuf" => "a path (str or os.PathLike)",
        _ => "a value of the right type",
    }
}

/// Keyword options taken one by one; whatever is left at the end is refused by name.
struct Options<'py> {
    left: Bound<'py, PyDict>,
    function: &'static str,
}

impl<'py> Options<'py> {
    fn new(py: Python<'py>, kwargs: Option<&Bound<'py, PyDict>>, function: &'static str) -> PyResult<Self> {
        Ok(Options { left: kwargs.map_or_else(|| Ok(PyDict::new(py)), |k| k.copy())?, function })
    }

    fn take<T: FromPyObject<'py>>(&self, key: &str) -> PyResult<Option<T>> {
        match self.left.get_item(key)? {
            None => Ok(None),
            Some(value) => {
                self.left.del_item(key)?;
                if value.is_none() {
                    return Ok(None);
                }
                value.extract::<T>().map(Some).map_err(|_| {
                    let repr = value.repr().map_or_else(|_| value.to_string(), |r| r.to_string());
                    SkelcacheError::new_err(format!("{}: {key}={repr} is not {}", self.function, python_type_name::<T>()))
                })
            }
        }
    }

    fn flag(&self, key: &str) -> PyResult<bool> {
        Ok(self.take::<bool>(key)?.unwrap_or(false))
    }

    /// A value spelled as on the command line (`--model gp`), parsed by the command line's parser.
    fn choice<T: ValueEnum>(&self, key: &str) -> PyResult<Option<T>> {
        self.take::<String>(key)?
            .map(|text| {
                T::from_str(&text, false).map_err(|_| {
                    let names: Vec<String> = T::value_variants().iter().filter_map(|v| v.to_possible_value()).map(|v| v.get_name().to_string()).collect();
                    SkelcacheError::new_err(format!("{}: {key}={text:?}; give one of {}", self.function, names.join(", ")))
                })
            })
            .transpose()
    }

    fn finish(self) -> PyResult<()> {
        let unknown: Vec<String> = self.left.keys().iter().map(|k| k.to_string()).collect();
        if unknown.is_empty() {
            Ok(())
        } else {
            Err(SkelcacheError::new_err(format!("{}: unknown option(s) {}", self.function, unknown.join(", "))))
        }
    }

    /// How a point cache is read: topology, fps, clip, prim.
    fn input(&self, path: PathBuf) -> PyResult<InputSpec> {
        Ok(InputSpec { path, read: ReadOptions { topology: self.take("topology")?, fps: self.take("fps")?, clip: self.take("clip")?, prim: self.take("prim")? } })
    }

    /// The rig fit and detail training options of convert and evaluate.
    fn convert(&self) -> PyResult<ConvertOptions> {
        let mut o = ConvertOptions::default();
        let fit = &mut o.fit;
        fit.bones = self.take("bones")?.unwrap_or(fit.bones);
        fit.target_rmse_pct = self.take("target_error")?;
        fit.influences = self.take("influences")?.unwrap_or(fit.influences);
        fit.iterations = self.take("iterations")?.unwrap_or(fit.iterations);
        fit.smoothness = self.take("smoothness")?.unwrap_or(fit.smoothness);
        fit.seed = self.take("seed")?.unwrap_or(fit.seed);
        if self.flag("dual_quaternion")? {
            fit.method = SkinningMethod::DualQuaternion;
        }
        if let Some(tolerance) = self.take("translation_tolerance")? {
            fit.translation_tolerance = Some(tolerance);
        }
        fit.translation_floor_pct = self.take("translation_floor")?.unwrap_or(fit.translation_floor_pct);
        if self.flag("constant_bone_lengths")? {
            fit.translation_tolerance = None;
        }
        o.keep_weights = self.flag("keep_weights")?;
        let detail = &mut o.detail;
        if let Some(model) = self.choice::<ModelArg>("model")? {
            detail.model = model.choice();
        }
        if let Some(rotation) = self.choice::<RotationArg>("rotation")? {
            detail.features.rotation = rotation.representation();
        }
        if let Some(space) = self.choice::<SpaceArg>("space")? {
            detail.space = space.space();
        }
        detail.features.history = self.take("history")?.unwrap_or(detail.features.history);
        if let Some(encoding) = self.choice::<HistoryArg>("history_encoding")? {
            detail.features.encoding = encoding.encoding();
        }
        detail.features.root_motion = self.take("root_motion")?.unwrap_or(detail.features.root_motion);
        detail.gp_relevance = self.flag("gp_relevance")?;
        detail.sgplvm.latent_dimension = self.take("latent_dimension")?.unwrap_or(detail.sgplvm.latent_dimension);
        detail.control_fraction = self.take("multiresolution")?;
        detail.max_training_frames = self.take("detail_frames")?.unwrap_or(detail.max_training_frames);
        if let Some(text) = self.take::<Bound<'py, PyAny>>("basis")?.map(|v| v.str().map(|s| s.to_string())).transpose()? {
            detail.basis = basis_size(&text).map_err(|e| SkelcacheError::new_err(format!("{}: basis: {e}", self.function)))?;
        }
        Ok(o)
    }

    fn frames(&self) -> PyResult<Option<(f64, f64)>> {
        self.take("frames")
    }
}

/// Runs a flow without the GIL and without progress bars (unless `quiet=False`), and returns
/// its report as a dict.
fn run_flow<'py, R: Serialize + Send>(py: Python<'py>, quiet: bool, flow: impl FnOnce() -> Result<R> + Send) -> PyResult<Bound<'py, PyAny>> {
    crate::progress::set_quiet(quiet);
    let report = py
        .detach(|| catch_unwind(AssertUnwindSafe(|| guarded(flow))).unwrap_or_else(|_| Err(crate::error::Error::usage("internal error (please report)"))))
        .map_err(to_py_err)?;
    let text = serde_json::to_string(&report).map_err(|e| SkelcacheError::new_err(format!("cannot encode the report: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

#[pyfunction]
#[pyo3(signature = (input, output, **options))]
pub(super) fn convert<'py>(py: Python<'py>, input: PathBuf, output: PathBuf, options: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
    let o = Options::new(py, options, "convert")?;
    let request = ConvertRequest { input: o.input(input)?, output, skeleton: o.take("skeleton")?, options: o.convert()?, report: o.take("report")? };
    let quiet = o.take("quiet")?.unwrap_or(true);
    o.finish()?;
    run_flow(py, quiet, || convert_file(&request))
}

#[pyfunction]
#[pyo3(signature = (input, **options))]
pub(super) fn evaluate<'py>(py: Python<'py>, input: PathBuf, options: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
    let o = Options::new(py, options, "evaluate")?;
    let request = EvaluateOptions {
        input: o.input(input)?,
        skeleton: o.take("skeleton")?,
        convert: o.convert()?,
        holdout: o.choice::<Holdout>("holdout")?.unwrap_or_default(),
        regions: o.take("regions")?,
    };
    let quiet = o.take("quiet")?.unwrap_or(true);
    o.finish()?;
    run_flow(py, quiet, || evaluate_flow::evaluate(&request))
}

#[pyfunction]
#[pyo3(signature = (stage, output, **options))]
pub(super) fn bake<'py>(py: Python<'py>, stage: PathBuf, output: PathBuf, options: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
    let o = Options::new(py, options, "bake")?;
    let request = BakeRequest {
        input: StageFrames { stage, frames: o.frames()? },
        output,
        no_detail: o.flag("no_detail")?,
        confidence_primvar: o.flag("confidence_primvar")?,
        glb_rig: o.flag("glb_rig")?,
        over: o.flag("over")?,
        report: o.take("report")?,
    };
    let quiet = o.take("quiet")?.unwrap_or(true);
    o.finish()?;
    run_flow(py, quiet, || bake_file(&request))
}

#[pyfunction]
#[pyo3(signature = (stage, output, **options))]
pub(super) fn report<'py>(py: Python<'py>, stage: PathBuf, output: PathBuf, options: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
    let o = Options::new(py, options, "report")?;
    let input = o.take::<PathBuf>("input")?.map(|path| o.input(path)).transpose()?;
    let request = ReportRequest { stage, input, edit: o.take("edit")?, output, png: o.take("png")?, player_vertices: o.take("player_vertices")? };
    let quiet = o.take("quiet")?.unwrap_or(true);
    o.finish()?;
    run_flow(py, quiet, || report_file(&request))
}

#[pyfunction]
#[pyo3(signature = (stage, output, **options))]
pub(super) fn resolve<'py>(py: Python<'py>, stage: PathBuf, output: PathBuf, options: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
    let o = Options::new(py, options, "resolve")?;
    let request = ResolveRequest { input: StageFrames { stage, frames: o.frames()? }, output };
    let quiet = o.take("quiet")?.unwrap_or(true);
    o.finish()?;
    run_flow(py, quiet, || resolve_file(&request))
}

#[pyfunction]
#[pyo3(signature = (rig, input, output, **options))]
pub(super) fn fit_pose<'py>(py: Python<'py>, rig: PathBuf, input: PathBuf, output: PathBuf, options: Option<&Bound<'py, PyDict>>) -> PyResult<Bound<'py, PyAny>> {
    let o = Options::new(py, options, "fit_pose")?;
    let request = FitPoseRequest { rig, input: o.input(input)?, output };
    let quiet = o.take("quiet")?.unwrap_or(true);
    o.finish()?;
    run_flow(py, quiet, || fit_pose_file(&request))
}
