//! `dlograsp`: reconstruct and evaluate DLO splines from capture folders.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    // Image-sized buffers freed by one view are reused by the next instead of being faulted in
    // again (issue 14: −1900 page faults, −6 % of `reconstruct`'s CPU time).
    dlo_ipc::memory::keep_freed_memory();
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
