//! `lbm accuracy` (being built).

use std::process::ExitCode;

/// Arguments of `lbm accuracy`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `lbm accuracy`.
pub fn run(_args: Args) -> ExitCode {
    eprintln!("error: lbm accuracy is not built yet");
    ExitCode::from(2)
}
