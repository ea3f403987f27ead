//! `dlograsp replay RUN`: feeds a recorded run back through the perception, spline-optimiser
//! and rt-loop — the camera publishes the recorded frames, the robot answers with the recorded
//! states — records the replay, and checks that its spline states and motion commands are
//! byte-identical to the recorded ones (stamps aside: they are when things happened, which no
//! replay can reproduce; see `shm_schema::Payload::without_stamps`).

use std::path::{Path, PathBuf};

use anyhow::Context;
use dlo_graph::config::{CameraSection, RecordSection};
use dlo_graph::{GraphConfig, RobotSection};
use dlo_recorder::Recording;
use shm_schema::services::{MOTION_COMMANDS, SPLINE_STATES};
use shm_schema::{MotionCommand, Payload, SplineState};

/// How the replay compares with the recording, per service.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Comparison {
    /// Spline states: (identical, recorded, replayed).
    pub splines: (usize, usize, usize),
    /// Motion commands: (identical, recorded, replayed).
    pub commands: (usize, usize, usize),
}

impl Comparison {
    /// Whether every recorded message was replayed identically and nothing more.
    pub fn identical(&self) -> bool {
        let all = |(same, a, b): (usize, usize, usize)| same == a && a == b;
        all(self.splines) && all(self.commands)
    }

    /// One line for the terminal.
    pub fn line(&self) -> String {
        format!(
            "spline states {} of {} identical ({} replayed), motion commands {} of {} identical ({} replayed): {}",
            self.splines.0,
            self.splines.1,
            self.splines.2,
            self.commands.0,
            self.commands.1,
            self.commands.2,
            if self.identical() { "byte-identical" } else { "DIVERGED" }
        )
    }
}

fn same<T: Payload>(
    recorded: &Recording,
    replayed: &Recording,
    topic: &str,
) -> anyhow::Result<(usize, usize, usize)> {
    let decode = |r: &Recording| -> anyhow::Result<Vec<T>> {
        r.messages_on(topic)
            .map(|m| m.decode::<T>().map_err(anyhow::Error::from))
            .collect()
    };
    let (a, b) = (decode(recorded)?, decode(replayed)?);
    let identical = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| x.without_stamps().as_bytes() == y.without_stamps().as_bytes())
        .count();
    Ok((identical, a.len(), b.len()))
}

/// Compares the spline states and motion commands of two recordings.
pub fn compare(recorded: &Recording, replayed: &Recording) -> anyhow::Result<Comparison> {
    Ok(Comparison {
        splines: same::<SplineState>(recorded, replayed, SPLINE_STATES.name)?,
        commands: same::<MotionCommand>(recorded, replayed, MOTION_COMMANDS.name)?,
    })
}

/// The graph of a replay of `run` (its graph.toml and recording) on `prefix`, recording to
/// `out/replay.mcap`.
pub fn replay_config(run: &Path, prefix: &str) -> anyhow::Result<(GraphConfig, PathBuf)> {
    let graph_file = run.join("graph.toml");
    let mut config = GraphConfig::load(&graph_file)?;
    let recording = config
        .record
        .as_ref()
        .map(|r| r.path.clone())
        .with_context(|| {
            format!(
                "{}: the run was not recorded ([record] missing)",
                graph_file.display()
            )
        })?;
    anyhow::ensure!(
        recording.is_file(),
        "{}: no such recording",
        recording.display()
    );
    config.graph.prefix = prefix.to_string();
    config.camera = CameraSection::Recording {
        path: recording.clone(),
    };
    config.robot = Some(RobotSection::Recording {
        path: recording.clone(),
    });
    config.record = Some(RecordSection {
        path: "replay.mcap".into(),
    });
    Ok((config, recording))
}

/// Replays `run` into `out` with the executables in `bin_dir` (default: next to this one).
pub fn run(
    run: &Path,
    out: &Path,
    bin_dir: Option<PathBuf>,
    echo: bool,
) -> anyhow::Result<Comparison> {
    let (config, recording) = replay_config(run, &crate::graph_run::fresh_prefix())?;
    let recorded = Recording::open(&recording)?;
    if let Some(damage) = &recorded.damage {
        eprintln!("warning: {damage}; replaying what was read before it");
    }
    let outcome = crate::graph_run::run_graph(&config, out, bin_dir, echo)?;
    anyhow::ensure!(
        outcome.rt_loop.is_some(),
        "the replay's rt-loop did not finish: {:?}",
        outcome.exits
    );
    let replayed = Recording::open(&out.join("replay.mcap"))?;
    compare(&recorded, &replayed)
}
