//! `dlograsp`: reconstruct and evaluate DLO splines from capture folders.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = dlograsp::Cli::parse();
    match dlograsp::run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<dlograsp::Rejected>().is_some() => {
            eprintln!("{e:#}");
            ExitCode::from(dlograsp::EXIT_REJECTED)
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
