#![warn(missing_docs)]
//! The `dlograsp` command line. `main.rs` only parses and maps errors to exit codes; every command
//! is a function here that tests call.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

pub mod config_arg;
pub mod demo;
pub mod evaluate;
pub mod reconstruct;
pub mod report;
pub mod synth;

/// Command line.
#[derive(Debug, Parser)]
#[command(
    name = "dlograsp",
    version,
    about = "Reconstruct and grasp deformable linear objects from hand-camera views"
)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Reconstruct the DLO of a capture folder into a spline JSON.
    Reconstruct {
        /// Capture folder (DESIGN.md format).
        capture: PathBuf,
        /// Output spline JSON.
        #[arg(long)]
        out: PathBuf,
        /// `thesis`, `default` or a TOML file.
        #[arg(long, default_value = "default")]
        config: String,
        /// Write overlays and a summary into this folder.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Print the metrics of a spline against a reference spline.
    Evaluate {
        /// The estimate.
        spline: PathBuf,
        /// The reference (ground truth).
        reference: PathBuf,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Write a synthetic capture folder with its ground truth (`reference.json`).
    Synth {
        /// Output folder.
        out: PathBuf,
        /// Scene seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// `cable` or `tube`.
        #[arg(long, default_value = "cable")]
        dlo: String,
        /// What frame 0's relative map holds: `disparity` or `depth`.
        #[arg(long, default_value = "disparity")]
        depth_kind: String,
        /// Disturb masks (ragged edges, a gap, a blob per view) and poses (1 mm, 0.1°).
        #[arg(long)]
        noisy: bool,
    },
    /// Synthesise scenes (exact and noisy), reconstruct each with `thesis` and `default`, print both side by side.
    Demo {
        /// Working folder for the captures, splines and reports.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Number of scenes per condition (seeds 1..=N).
        #[arg(long, default_value_t = 6)]
        scenes: u64,
    },
}

/// Runs one command.
pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Reconstruct {
            capture,
            out,
            config,
            report,
        } => {
            let config = config_arg::resolve(&config)?;
            let summary = reconstruct::run(&capture, &out, config, report.as_deref())?;
            println!("{}", summary.one_line());
            Ok(())
        }
        Command::Evaluate {
            spline,
            reference,
            json,
        } => {
            let m = evaluate::run(&spline, &reference)?;
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&evaluate::metrics_json(&m))?
                );
            } else {
                print!("{}", evaluate::metrics_table(&m));
            }
            Ok(())
        }
        Command::Synth {
            out,
            seed,
            dlo,
            depth_kind,
            noisy,
        } => synth::run(&out, seed, &dlo, &depth_kind, noisy),
        Command::Demo { out, scenes } => demo::run(&out, scenes),
    }
}
