//! `recorder --graph FILE` (as the launcher starts it: prefix and file from the graph's
//! `[graph]` and `[record]`), or `recorder --prefix P --out FILE` (to record a running graph by
//! hand): records every service of the process graph into an MCAP file until SIGINT or SIGTERM.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use dlo_graph::process::error_line;

/// Command line.
#[derive(Debug, Parser)]
#[command(
    name = "recorder",
    version,
    about = "Record every shared-memory service of a DLOGrasp process graph into an MCAP file"
)]
struct Args {
    /// The run's graph.toml (its `[graph]` prefix and `[record]` path).
    #[arg(long, conflicts_with_all = ["prefix", "out"])]
    graph: Option<PathBuf>,
    /// iceoryx2 prefix of the graph (the run).
    #[arg(long, requires = "out")]
    prefix: Option<String>,
    /// The recording to write (overwritten if it exists).
    #[arg(long, requires = "prefix")]
    out: Option<PathBuf>,
}

fn main() -> ExitCode {
    dlo_ipc::memory::keep_freed_memory();
    let args = Args::parse();
    let (prefix, out) = match (args.graph, args.prefix, args.out) {
        (Some(graph), _, _) => match dlo_graph::GraphConfig::load(&graph) {
            Ok(config) => match config.record {
                Some(record) => (config.graph.prefix, record.path),
                None => {
                    eprintln!("recorder: error: {}: no [record] section", graph.display());
                    return ExitCode::FAILURE;
                }
            },
            Err(e) => {
                eprintln!("recorder: error: {}", error_line(&e));
                return ExitCode::FAILURE;
            }
        },
        (None, Some(prefix), Some(out)) => (prefix, out),
        _ => {
            eprintln!("recorder: error: give --graph FILE, or --prefix P and --out FILE");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = dlo_ipc::stop::install() {
        eprintln!("recorder: error: {}", error_line(&e));
        return ExitCode::FAILURE;
    }
    let ready = || dlo_ipc::graph::announce_ready("recorder");
    match dlo_recorder::record(&prefix, &out, ready) {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("recorder: error: {}", error_line(&e));
            ExitCode::FAILURE
        }
    }
}
