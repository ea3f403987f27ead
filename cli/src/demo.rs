//! `dlograsp demo`: the main job. Runs the thesis' 54-scene matrix in the simulator as
//! closed-loop episodes with `thesis` and `default` (the `bench` report under `OUT/bench`), and
//! exports one episode as a capture folder with its ground truth, replayed offline with a report
//! of overlays (`OUT/episode`, `OUT/episode-report`).

use std::path::Path;

use dlo_core::config::Config;
use hsr_sim::{EpisodeSettings, Perception, RobotSpec};

use crate::bench::{self, BenchOptions};
use crate::bench_report::terminal_summary;
use crate::reconstruct;
use crate::simulate::{self, SimulateArgs};

/// Runs the demo; prints the headline figures and where everything is.
pub fn run(out: &Path, jobs: usize) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
    let bench_dir = out.join("bench");
    let records = bench::run(&BenchOptions {
        configs: vec![Config::thesis(), Config::default_config()],
        out: bench_dir.clone(),
        seed: 1,
        jobs,
        settings: EpisodeSettings::default(),
        only: None,
        export: false,
        progress: true,
    })?;
    println!("The thesis' matrix in the simulator (3 DLOs × 3 textures × 6 configurations, closed loop):");
    println!("{}", terminal_summary(&records, &bench_dir));

    let episode = out.join("episode");
    let line = simulate::run(
        &episode,
        &SimulateArgs {
            dlo: "cable".into(),
            texture: "black".into(),
            layout: "s-curve".into(),
            seed: 1,
            config: Config::default_config(),
            perception: Perception::Modelled,
            robot: RobotSpec::hsr(),
        },
    )?;
    println!("One episode: {line}");
    let replay = reconstruct::run(
        &episode,
        &out.join("episode-replayed.json"),
        Config::default_config(),
        Some(&out.join("episode-report")),
    )?;
    println!(
        "  replayed offline: {} (overlays in {})",
        replay.one_line(),
        out.join("episode-report").display()
    );
    Ok(())
}
