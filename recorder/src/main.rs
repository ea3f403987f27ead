//! `recorder --prefix P --out FILE`: records every service of the process graph on the iceoryx2
//! prefix `P` into the MCAP file `FILE` until SIGINT or SIGTERM.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// Command line.
#[derive(Debug, Parser)]
#[command(
    name = "recorder",
    version,
    about = "Record every shared-memory service of a DLOGrasp process graph into an MCAP file"
)]
struct Args {
    /// iceoryx2 prefix of the graph (the run).
    #[arg(long)]
    prefix: String,
    /// The recording to write (overwritten if it exists).
    #[arg(long)]
    out: PathBuf,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = dlo_ipc::stop::install() {
        eprintln!("recorder: error: {e}");
        return ExitCode::FAILURE;
    }
    let ready = || dlo_ipc::graph::announce_ready("recorder");
    match dlo_recorder::record(&args.prefix, &args.out, ready) {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("recorder: error: {e}");
            ExitCode::FAILURE
        }
    }
}
