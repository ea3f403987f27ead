//! The thin `main` shared by every process: `<process> --graph FILE`.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::GraphConfig;

/// Parses `--graph FILE`, installs the SIGINT/SIGTERM handler, loads the configuration and runs
/// `run`; its `Ok(code)` is the exit status. Every error is one stderr line `<name>: …`, status 1.
pub fn main(name: &str, run: impl FnOnce(&GraphConfig) -> Result<u8, String>) -> ExitCode {
    let mut args = std::env::args().skip(1);
    let graph = match (args.next().as_deref(), args.next(), args.next()) {
        (Some("--graph"), Some(file), None) => PathBuf::from(file),
        _ => {
            eprintln!("{name}: usage: {name} --graph FILE (the run's graph.toml, written by `dlograsp run`)");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = dlo_ipc::stop::install() {
        eprintln!("{name}: {e}");
        return ExitCode::FAILURE;
    }
    let config = match GraphConfig::load(&graph) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: {e}");
            return ExitCode::FAILURE;
        }
    };
    match run(&config) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("{name}: {e}");
            ExitCode::FAILURE
        }
    }
}
