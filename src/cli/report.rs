//! `skelcache report`: the command line of `flow::report::report_file`.

use std::path::PathBuf;
use crate::cli::terminal::println_shown;

use clap::Args;

use crate::cli::{options, print_json};
use crate::error::Result;
use crate::flow::report::{report_file, ReportRequest, ReportSummary};
use crate::flow::InputSpec;
use crate::formats::ReadOptions;

#[derive(Args, Debug)]
pub struct ReportArgs {
    /// The rig stage (as convert wrote it).
    pub stage: PathBuf,
    /// The point cache the rig was converted from: the errors are measured against it.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Mesh file giving the faces of a PC2 or MDD --input.
    #[arg(long, requires = "input")]
    pub topology: Option<PathBuf>,
    /// Sampling rate of a glTF --input.
    #[arg(long, requires = "input", value_parser = options::positive, allow_hyphen_values = true)]
    pub fps: Option<f64>,
    /// glTF animation clip of --input, by name.
    #[arg(long, requires = "input")]
    pub clip: Option<String>,
    /// USD Mesh prim of --input.
    #[arg(long, requires = "input")]
    pub prim: Option<String>,
    /// An edit layer over the rig: baked and shown beside the unedited bake.
    #[arg(long)]
    pub edit: Option<PathBuf>,
    /// The HTML file to write (one self-contained file).
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the plots as PNG files into this folder.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Vertices the 3D player shows (default: a large cache is decimated to keep the page near 10 MB).
    #[arg(long, value_parser = clap::value_parser!(u32).range(16..))]
    pub player_vertices: Option<u32>,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// The line convert, bake and report print for a report written.
pub(crate) fn describe(report: &ReportSummary) -> String {
    let player = if report.decimated { format!("player decimated to {} vertices", report.player_vertices) } else { format!("player shows all {} vertices", report.player_vertices) };
    format!("report -> {} ({:.2} MB, {player}, {:.2} s)", report.output, report.bytes as f64 / 1e6, report.seconds)
}

pub fn run(args: &ReportArgs) -> Result<i32> {
    let request = ReportRequest {
        stage: args.stage.clone(),
        input: args.input.clone().map(|path| InputSpec {
            path,
            read: ReadOptions { topology: args.topology.clone(), fps: args.fps, clip: args.clip.clone(), prim: args.prim.clone() },
        }),
        edit: args.edit.clone(),
        output: args.output.clone(),
        png: args.png.clone(),
        player_vertices: args.player_vertices.map(|n| n as usize),
    };
    let report = report_file(&request)?;
    if args.json {
        return print_json(&report).map(|_| 0);
    }
    println_shown!("{}", describe(&report));
    for png in &report.png {
        println_shown!("  {png}");
    }
    Ok(0)
}
