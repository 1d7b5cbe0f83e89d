use std::path::PathBuf;

use clap::Args;

use crate::error::Result;

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Folder to write the character into.
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 400)]
    pub frames: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

pub fn run(args: &SynthArgs, quiet: bool) -> Result<i32> {
    let _ = (args, quiet);
    todo!()
}
