//! `lbm stability` (being built).

use std::process::ExitCode;

/// Arguments of `lbm stability`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `lbm stability`.
pub fn run(_args: Args) -> ExitCode {
    eprintln!("error: lbm stability is not built yet");
    ExitCode::from(2)
}
