//! `skelcache validate`: pxr's UsdValidation plus skelcache's rig checks, through the Python package.

use std::path::PathBuf;

use clap::Args;

use crate::error::Result;
use crate::formats::bridge;

#[derive(Args, Debug)]
pub struct ValidateArgs {
    pub stage: PathBuf,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Exit 0 when clean, 1 when problems were found, 2 when the stage could not be read.
pub fn run(args: &ValidateArgs) -> Result<i32> {
    match bridge::get("validate") {
        Ok(bridge) => bridge.validate(&args.stage, args.json),
        Err(e) => {
            crate::cli::terminal::error(format_args!("{}: {e}", args.stage.display()));
            Ok(2)
        }
    }
}
