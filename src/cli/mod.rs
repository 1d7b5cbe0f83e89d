//! The command surface, shared by the Rust binary and the Python console script (which calls
//! `run` through the native module after registering its USD and Alembic readers).

mod bake;
mod batch;
mod convert;
mod evaluate;
mod export_model;
mod fit_pose;
mod info;
pub(crate) mod options;
mod report;
mod resolve;
pub mod signals;
mod synth;
mod terminal;
mod validate;

use std::ffi::OsString;
use std::path::PathBuf;

use clap::{Args, Parser, Subcommand};

use crate::error::{Error, Result};
use terminal::println_shown;
use crate::flow::bake::StageFrames;
use crate::flow::InputSpec;
use crate::formats::ReadOptions;

#[derive(Parser, Debug)]
#[command(name = "skelcache", version, about = "Point-cached mesh animation to an editable UsdSkel rig with learned detail, and back")]
pub struct Cli {
    /// No progress bars or chatter on stderr.
    #[arg(long, global = true, help_heading = options::OUTPUT)]
    quiet: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Describe a point cache: format, frames, vertices, faces, frame rate, bounds (glTF: clips, joints).
    Info(info::InfoArgs),
    /// Write the built-in benchmark character (point cache plus ground truth) to a folder.
    Synth(synth::SynthArgs),
    /// Fit the rig and the detail model and print how well they reproduce the input (held-out frames too).
    Evaluate(evaluate::EvaluateArgs),
    /// Convert a point cache into a UsdSkel rig stage with its detail model (needs the Python package).
    Convert(convert::ConvertArgs),
    /// Bake a (possibly edited) rig stage, detail included, into a point cache.
    Bake(bake::BakeArgs),
    /// Write the blend-shape weights predicted for an edited motion as an override layer.
    Resolve(resolve::ResolveArgs),
    /// Solve the joint motion of a new performance of the same mesh, as a layer over the rig.
    FitPose(fit_pose::FitPoseArgs),
    /// Write a rig stage's detail model and what a DCC needs to predict its detail live (needs the Python package).
    ExportModel(export_model::ExportModelArgs),
    /// Write a review report of a rig stage: plots, heat maps, a 3D player, in one HTML file (needs the Python package).
    Report(report::ReportArgs),
    /// Validate a stage: pxr's UsdValidation plus skelcache's rig checks (exit 0 clean, 1 problems, 2 unreadable).
    Validate(validate::ValidateArgs),
    /// Convert, bake and validate whole shot lists from a manifest, here or on a farm (needs the Python package).
    Batch(batch::BatchArgs),
}

/// How an input point cache is read; shared by every subcommand that takes one.
#[derive(Args, Debug, Clone, Default)]
#[command(next_help_heading = options::INPUT)]
pub struct InputArgs {
    /// Point cache: OBJ sequence (folder or glob), .pc2, .mdd, .gltf/.glb, .abc, .usd/.usda/.usdc/.usdz.
    pub input: PathBuf,
    /// Mesh file giving the faces of a PC2 or MDD cache.
    #[arg(long)]
    pub topology: Option<PathBuf>,
    /// Sampling rate for glTF animations (default: the clip's own key rate, else 30).
    #[arg(long, value_parser = options::positive, allow_hyphen_values = true)]
    pub fps: Option<f64>,
    /// glTF animation clip, by name (default: the first).
    #[arg(long)]
    pub clip: Option<String>,
    /// USD Mesh prim to read (default: the animated mesh, found automatically).
    #[arg(long)]
    pub prim: Option<String>,
}

impl InputArgs {
    pub fn read_options(&self) -> ReadOptions {
        ReadOptions { topology: self.topology.clone(), fps: self.fps, clip: self.clip.clone(), prim: self.prim.clone() }
    }

    pub fn spec(&self) -> InputSpec {
        InputSpec { path: self.input.clone(), read: self.read_options() }
    }
}

fn parse_frames(text: &str) -> std::result::Result<(f64, f64), String> {
    let (a, b) = text.split_once(':').ok_or_else(|| format!("{text:?}: give the range as FIRST:LAST"))?;
    let first: f64 = a.trim().parse().map_err(|_| format!("{a:?} is not a frame number"))?;
    let last: f64 = b.trim().parse().map_err(|_| format!("{b:?} is not a frame number"))?;
    if !(first.is_finite() && last.is_finite() && last >= first) {
        return Err(format!("{text:?}: the last frame must not come before the first"));
    }
    Ok((first, last))
}

/// The stage that bake and resolve read, and the frames they evaluate.
#[derive(Args, Debug)]
pub struct StageFramesArgs {
    /// The rig stage with any edits composed in (open the top layer).
    pub stage: PathBuf,
    /// Time codes to evaluate, FIRST:LAST (default: the stage's range).
    #[arg(long, value_parser = parse_frames, allow_hyphen_values = true)]
    pub frames: Option<(f64, f64)>,
}

impl StageFramesArgs {
    pub fn request(&self) -> StageFrames {
        StageFrames { stage: self.stage.clone(), frames: self.frames }
    }
}

/// Runs the command line and returns the process exit code. Errors are printed on stderr as one
/// clear line; nothing panics through here.
pub fn run<I, T>(args: I) -> i32
where
    I: IntoIterator<Item = T>,
    T: Into<OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    match dispatch(cli) {
        Ok(code) => code,
        Err(e) => {
            terminal::error(&e);
            1
        }
    }
}

fn dispatch(cli: Cli) -> Result<i32> {
    crate::progress::set_quiet(cli.quiet);
    match cli.command {
        Command::Info(args) => info::run(&args),
        Command::Synth(args) => synth::run(&args, cli.quiet),
        Command::Evaluate(args) => {
            crate::progress::set_quiet(cli.quiet || args.json);
            evaluate::run(&args)
        }
        Command::Convert(args) => {
            crate::progress::set_quiet(cli.quiet || args.json);
            convert::run(&args)
        }
        Command::Bake(args) => {
            crate::progress::set_quiet(cli.quiet || args.json);
            bake::run(&args)
        }
        Command::Resolve(args) => resolve::run(&args),
        Command::FitPose(args) => fit_pose::run(&args),
        Command::ExportModel(args) => export_model::run(&args),
        Command::Report(args) => {
            crate::progress::set_quiet(cli.quiet || args.json);
            report::run(&args)
        }
        Command::Validate(args) => validate::run(&args),
        Command::Batch(args) => batch::run(&args, cli.quiet),
    }
}

/// Prints a value as pretty JSON on stdout: a report struct, serialised as it is.
pub(crate) fn print_json<T: serde::Serialize>(value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::usage(format!("cannot encode JSON: {e}")))?;
    println!("{text}");
    Ok(())
}

/// The text report's line for `--target-error`'s search, when it ran: each whole fit's bones and
/// error in the order made, those over the target marked.
pub(crate) fn print_bone_search(search: &[crate::rig::BoneCountFit]) {
    if search.is_empty() {
        return;
    }
    let fits: Vec<String> = search.iter().map(|f| format!("{} ({:.3}%{})", f.bones, f.rmse_pct, if f.within { "" } else { ", over" })).collect();
    println_shown!("  bones     fits tried: {}", fits.join(", "));
}
