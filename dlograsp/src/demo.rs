//! `dlograsp demo`: the main job. Runs the thesis' 54-scene matrix in the simulator as
//! closed-loop episodes with `thesis` and `default` (the `bench` report under `OUT/bench`); runs
//! the default scene as the real process graph — every process its own executable, over
//! iceoryx2 — recorded, with a report of overlays per view, the estimate against the truth per
//! cycle, the grasp outcome and the latency of every stage, and replays the recording byte for
//! byte (`OUT/graph`, `OUT/graph-replay`); and exports one episode as a capture folder with its
//! ground truth, reconstructed offline with overlays (`OUT/episode`, `OUT/episode-report`).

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

    let graph_dir = out.join("graph");
    println!("The default scene as the process graph (camera-capture, sim-perception, spline-optimiser, rt-loop, sim-robot, recorder):");
    let outcome = crate::graph_run::run(
        &crate::graph_run::RunArgs {
            scene: "cable-black-s-curve-s1".into(),
            config: "default".into(),
            perception: "modelled".into(),
            robot: "hsr".into(),
            out: graph_dir.clone(),
            record: true,
            image_divisor: 1,
            ros: false,
        },
        None,
    )?;
    anyhow::ensure!(
        outcome.rt_loop.is_some_and(|c| c == 0 || c == 2),
        "the rt-loop failed ({:?}); processes: {:?}",
        outcome.rt_loop,
        outcome.exits
    );
    let report = crate::graph_report::write(&graph_dir)?;
    println!("  {}", crate::graph_run::summary_line(&report));
    let comparison = crate::replay::run(&graph_dir, &out.join("graph-replay"), None, false)?;
    println!("  replayed from the recording: {}", comparison.line());
    anyhow::ensure!(
        comparison.identical(),
        "the replay diverged from the recording"
    );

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
