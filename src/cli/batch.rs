//! `skelcache batch`: whole shot lists from a manifest (python/skelcache/batch/batch-manifest.schema.json), run
//! here N shots at a time, one shot per farm task, or on a Ray cluster; exported as an Open Job
//! Description template or an OpenCue cuecmd file. The batch runs in the Python package
//! (skelcache.batch: Ray and OpenJD are Python), each shot in a process of its own.

use std::path::PathBuf;

use clap::{Args, Subcommand, ValueEnum};

use crate::error::Result;
use crate::formats::bridge;

#[derive(Args, Debug)]
pub struct BatchArgs {
    #[command(subcommand)]
    pub command: BatchCommand,
}

#[derive(Subcommand, Debug)]
pub enum BatchCommand {
    /// Run every shot of a manifest (or one, --task I), skipping shots finished with the same inputs and options.
    Run(BatchRunArgs),
    /// Write the manifest's shots as farm jobs: an OpenJD job template, an OpenCue cuecmd file.
    Export(BatchExportArgs),
}

#[derive(ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Engine {
    /// Shot processes on this machine, --jobs at a time.
    Local,
    /// One Ray task per shot, on the cluster at --address (default: a local one).
    Ray,
}

#[derive(Args, Debug)]
pub struct BatchRunArgs {
    /// The manifest (.toml or .json).
    pub manifest: PathBuf,
    /// Shots run at once (default: the cores).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub jobs: Option<u32>,
    /// Run shot I only (0-based, the manifest's order), in this process: a farm's task.
    #[arg(long)]
    pub task: Option<usize>,
    /// Run shots again even when their outputs are up to date.
    #[arg(long)]
    pub force: bool,
    #[arg(long, value_enum, default_value_t = Engine::Local)]
    pub engine: Engine,
    /// The Ray cluster (host:port) for --engine ray.
    #[arg(long)]
    pub address: Option<String>,
    /// Folder of the per-shot logs and the summary (default: logs/<manifest name>/ beside the manifest).
    #[arg(long)]
    pub logs: Option<PathBuf>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct BatchExportArgs {
    pub manifest: PathBuf,
    /// Open Job Description job template (one step, one task per shot).
    #[arg(long)]
    pub openjd: Option<PathBuf>,
    /// OpenCue cuecmd command file (one shot per line).
    #[arg(long)]
    pub cuecmd: Option<PathBuf>,
}

pub fn run(args: &BatchArgs, quiet: bool) -> Result<i32> {
    let bridge = bridge::get("batch")?;
    let manifest = match &args.command {
        BatchCommand::Run(a) => &a.manifest,
        BatchCommand::Export(a) => &a.manifest,
    };
    let request = match &args.command {
        BatchCommand::Run(a) => serde_json::json!({
            "command": "run", "manifest": a.manifest, "jobs": a.jobs, "task": a.task, "force": a.force,
            "engine": match a.engine { Engine::Local => "local", Engine::Ray => "ray" }, "address": a.address,
            "logs": a.logs, "json": a.json, "quiet": quiet,
        }),
        BatchCommand::Export(a) => {
            if a.openjd.is_none() && a.cuecmd.is_none() {
                return Err(crate::error::Error::usage("batch export: give --openjd OUT.yaml and/or --cuecmd OUT.txt"));
            }
            serde_json::json!({ "command": "export", "manifest": a.manifest, "openjd": a.openjd, "cuecmd": a.cuecmd, "quiet": quiet })
        }
    };
    // Resolved as the batch resolves it, so that its messages name the manifest once.
    let manifest = std::fs::canonicalize(manifest).unwrap_or_else(|_| manifest.clone());
    bridge.batch(&manifest, &request.to_string())
}
