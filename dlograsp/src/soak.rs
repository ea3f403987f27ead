//! `dlograsp soak`: many simulated episodes back to back through the process graph (the
//! launcher and the real process executables, as `dlograsp run`), to show what a long day on
//! the robot would: that the launcher's memory stays flat, that no run leaves a shared-memory
//! file behind, and that an episode run again gives the same spline states and motion commands.
//!
//! Episode `i` runs scene `i mod 54` of the thesis' matrix (seeds 1, 2, … after each pass);
//! every `repeat_every`-th episode runs the scene of episode `i − repeat_every` again and is
//! compared with it, stamps aside ([`crate::replay::compare`]). Each episode's recording is
//! read and deleted (only the last one is kept), so the soak needs little disk.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use dlo_recorder::Recording;
use hsr_sim::layout::SceneSpec;
use shm_schema::services::SIM_ROBOT_TRUTH;
use shm_schema::{SimTruth, TruthKind};

use crate::graph_run::{fresh_prefix, run_graph, sim_graph_config, RunArgs};

/// What to soak.
#[derive(Debug, Clone)]
pub struct SoakArgs {
    /// How many episodes.
    pub episodes: usize,
    /// The method configuration.
    pub config: String,
    /// Divides the camera resolution (small recordings).
    pub image_divisor: u32,
    /// Every this many episodes, one repeats an earlier scene and is compared with it.
    pub repeat_every: usize,
    /// Output folder: `soak.csv`, `soak.md`, the last episode's run.
    pub out: PathBuf,
    /// Folder of the process executables (default: beside this one).
    pub bin_dir: Option<PathBuf>,
}

/// One episode of a soak.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakEpisode {
    /// Its index.
    pub index: usize,
    /// The scene.
    pub scene: String,
    /// The rt-loop's exit (0 grasp, 2 safe stop).
    pub rt_loop: Option<i32>,
    /// The simulated gripper's verdict, if it closed.
    pub grasp_code: Option<u32>,
    /// Shared-memory files of the run left after it (should be 0).
    pub leftovers: usize,
    /// The launcher's resident memory after the episode (kB, `VmRSS`).
    pub launcher_rss_kb: u64,
    /// The largest resident memory any process of the graph reached so far (kB, `ru_maxrss` of
    /// the waited-for children).
    pub children_max_rss_kb: u64,
    /// Wall time of the episode (s).
    pub seconds: f64,
    /// The episode it repeats, and whether it came out the same.
    pub repeat: Option<(usize, bool)>,
}

/// The soak's findings.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakSummary {
    /// Every episode.
    pub episodes: Vec<SoakEpisode>,
}

impl SoakSummary {
    /// Episodes that left a shared-memory file.
    pub fn with_leftovers(&self) -> usize {
        self.episodes.iter().filter(|e| e.leftovers > 0).count()
    }

    /// Repeats that differed from their original.
    pub fn diverged(&self) -> usize {
        self.episodes
            .iter()
            .filter(|e| matches!(e.repeat, Some((_, false))))
            .count()
    }

    /// Repeats compared.
    pub fn repeats(&self) -> usize {
        self.episodes.iter().filter(|e| e.repeat.is_some()).count()
    }

    /// Episodes whose rt-loop neither grasped nor stopped safely (crashed or was killed).
    pub fn failed(&self) -> usize {
        self.episodes
            .iter()
            .filter(|e| !matches!(e.rt_loop, Some(0 | 2)))
            .count()
    }

    /// The launcher's resident memory: (after the first episode, the largest after any later
    /// one), kB.
    pub fn launcher_rss(&self) -> (u64, u64) {
        let first = self.episodes.first().map_or(0, |e| e.launcher_rss_kb);
        let max = self
            .episodes
            .iter()
            .skip(1)
            .map(|e| e.launcher_rss_kb)
            .max()
            .unwrap_or(first);
        (first, max)
    }

    /// One line.
    pub fn line(&self) -> String {
        let (rss0, rss_max) = self.launcher_rss();
        let grasps = self
            .episodes
            .iter()
            .filter(|e| e.grasp_code == Some(1))
            .count();
        format!(
            "{} episodes: {} grasped, {} failed runs, {} with shared-memory leftovers, {}/{} repeats identical; launcher RSS {} kB after the first, at most {} kB after any later; graph processes at most {} kB",
            self.episodes.len(),
            grasps,
            self.failed(),
            self.with_leftovers(),
            self.repeats() - self.diverged(),
            self.repeats(),
            rss0,
            rss_max,
            self.episodes.last().map_or(0, |e| e.children_max_rss_kb),
        )
    }
}

/// The resident memory of this process (kB), from `/proc/self/status`.
pub fn own_rss_kb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmRSS:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// The largest resident memory of any waited-for child (kB).
fn children_max_rss_kb() -> u64 {
    // SAFETY: getrusage fills the struct it is given; zeroed is a valid rusage.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: as above.
    let ok = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } == 0;
    if ok {
        usage.ru_maxrss.max(0) as u64
    } else {
        0
    }
}

/// The scene of episode `index`: the matrix in order, the seed counting the passes.
pub fn scene_of(index: usize) -> String {
    let first = SceneSpec::matrix(1);
    let n = first.len();
    let seed = (index / n) as u64 + 1;
    SceneSpec::matrix(seed)[index % n].id()
}

/// The gripper's verdict in a recording.
fn grasp_code(recording: &Recording) -> anyhow::Result<Option<u32>> {
    for m in recording.messages_on(SIM_ROBOT_TRUTH.name) {
        let t: SimTruth = m.decode()?;
        if t.kind() == Ok(TruthKind::Grasp) {
            return Ok(Some(t.grasp_code));
        }
    }
    Ok(None)
}

/// Runs the soak; `progress` is called after each episode.
pub fn run(args: &SoakArgs, mut progress: impl FnMut(&SoakEpisode)) -> anyhow::Result<SoakSummary> {
    anyhow::ensure!(args.episodes > 0, "--episodes must be at least 1");
    anyhow::ensure!(args.repeat_every > 0, "--repeat-every must be at least 1");
    std::fs::create_dir_all(&args.out).with_context(|| format!("{}", args.out.display()))?;
    let mut episodes: Vec<SoakEpisode> = Vec::with_capacity(args.episodes);
    let episode_dir = |i: usize| args.out.join(format!("episode-{i:04}"));
    let mut scene_index = 0usize;
    for index in 0..args.episodes {
        let repeats = (index % args.repeat_every == args.repeat_every - 1
            && index >= args.repeat_every)
            .then(|| index - args.repeat_every);
        let scene = match repeats {
            Some(original) => episodes[original].scene.clone(),
            None => {
                let s = scene_of(scene_index);
                scene_index += 1;
                s
            }
        };
        let dir = episode_dir(index);
        let run_args = RunArgs {
            scene: scene.clone(),
            config: args.config.clone(),
            perception: "modelled".into(),
            robot: "hsr".into(),
            out: dir.clone(),
            record: true,
            image_divisor: args.image_divisor,
            ros: false,
        };
        let config = sim_graph_config(&run_args, &fresh_prefix())?;
        let started = Instant::now();
        let outcome = run_graph(&config, &dir, args.bin_dir.clone(), false)?;
        let seconds = started.elapsed().as_secs_f64();
        let recording_path = dir.join("recording.mcap");
        let recording = Recording::open(&recording_path)
            .with_context(|| format!("episode {index} ({scene})"))?;
        let repeat = match repeats {
            Some(original) => {
                let before = episode_dir(original);
                let earlier = Recording::open(&before.join("recording.mcap"))
                    .with_context(|| format!("the recording of episode {original}, repeated"))?;
                let same = crate::replay::compare(&earlier, &recording)?.identical();
                let _ = std::fs::remove_dir_all(&before);
                Some((original, same))
            }
            None => None,
        };
        let episode = SoakEpisode {
            index,
            scene,
            rt_loop: outcome.rt_loop,
            grasp_code: grasp_code(&recording)?,
            leftovers: outcome.leftovers.len(),
            launcher_rss_kb: own_rss_kb(),
            children_max_rss_kb: children_max_rss_kb(),
            seconds,
            repeat,
        };
        drop(recording);
        // Keep a recording a later episode repeats, and the last one; delete the rest.
        let repeated_later = index % args.repeat_every == args.repeat_every - 1
            && index + args.repeat_every < args.episodes;
        if !repeated_later && index + 1 < args.episodes {
            let _ = std::fs::remove_dir_all(&dir);
        }
        progress(&episode);
        episodes.push(episode);
    }
    let summary = SoakSummary { episodes };
    write(&summary, &args.out)?;
    Ok(summary)
}

/// Writes `soak.csv` (one row per episode) and `soak.md` (the summary line and the memory
/// over the episodes).
fn write(summary: &SoakSummary, out: &Path) -> anyhow::Result<()> {
    let mut csv = String::from(
        "index,scene,rt_loop,grasp_code,leftovers,launcher_rss_kb,children_max_rss_kb,seconds,repeat_of,identical\n",
    );
    for e in &summary.episodes {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{:.3},{},{}",
            e.index,
            e.scene,
            e.rt_loop.map_or("killed".into(), |c| c.to_string()),
            e.grasp_code.map_or(String::new(), |c| c.to_string()),
            e.leftovers,
            e.launcher_rss_kb,
            e.children_max_rss_kb,
            e.seconds,
            e.repeat.map_or(String::new(), |r| r.0.to_string()),
            e.repeat.map_or(String::new(), |r| r.1.to_string()),
        );
    }
    let csv_path = out.join("soak.csv");
    std::fs::write(&csv_path, csv).with_context(|| format!("{}", csv_path.display()))?;
    let mut md = format!("# Soak\n\n{}\n\n", summary.line());
    let _ = writeln!(md, "| episodes | launcher RSS (kB) | graph processes' max RSS (kB) | mean s per episode |\n|---|---|---|---|");
    let chunk = (summary.episodes.len() / 10).max(1);
    for part in summary.episodes.chunks(chunk) {
        let (a, b) = (part[0].index, part[part.len() - 1].index);
        let last = &part[part.len() - 1];
        let mean = part.iter().map(|e| e.seconds).sum::<f64>() / part.len() as f64;
        let _ = writeln!(
            md,
            "| {a}–{b} | {} | {} | {mean:.2} |",
            last.launcher_rss_kb, last.children_max_rss_kb
        );
    }
    let md_path = out.join("soak.md");
    std::fs::write(&md_path, md).with_context(|| format!("{}", md_path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scenes_go_through_the_matrix_then_the_next_seed() {
        let n = SceneSpec::matrix(1).len();
        assert_eq!(n, 54);
        assert_eq!(scene_of(0), SceneSpec::matrix(1)[0].id());
        assert_eq!(scene_of(n), SceneSpec::matrix(2)[0].id());
        assert!(scene_of(n).ends_with("-s2"), "{}", scene_of(n));
        assert!(own_rss_kb() > 0);
    }
}
