//! `skelcache export-model`: a rig stage's detail model as a file of its own, and what a DCC needs
//! to evaluate it live beside its own import of the stage (joints, hierarchy, bind transforms,
//! blend-shape names, timing), through the Python package (pxr). The Blender add-on (dcc/blender)
//! runs it on import: Blender's Python has no pxr, and its USD importer skips the model prim.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::print_json;
use crate::error::{Error, Result};
use crate::formats::bridge;

#[derive(Args, Debug)]
pub struct ExportModelArgs {
    /// The rig stage (with any override layers composed in).
    pub stage: PathBuf,
    /// The model file to write: the stage's `skelcache:payload` bytes (its basis stays in the
    /// stage's blend shapes).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &ExportModelArgs) -> Result<i32> {
    crate::flow::refuse_overwriting_inputs(&args.output, &[args.stage.as_path()])?;
    let bridge = bridge::get("export-model")?;
    let text = bridge.export_model(&args.stage, &args.output)?;
    let report: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::format(&args.stage, None, format!("the exported model's report is not JSON: {e}")))?;
    if args.json {
        return print_json(&report).map(|_| 0);
    }
    let count = |key: &str| report[key].as_array().map_or(0, |a| a.len());
    println_shown!(
        "{} -> {}: the {} detail model of {} joints and {} blend shapes",
        args.stage.display(),
        args.output.display(),
        report["model_type"].as_str().unwrap_or("?"),
        count("joint_names"),
        count("blend_shape_names")
    );
    Ok(0)
}
