//! `dlograsp bench`: the thesis' experiment (5.3–5.6) in the simulator — every scene of the
//! 3 DLOs × 3 textures × 6 configurations matrix run as a closed-loop episode, for one or more
//! method configurations, on all cores, with a report folder (see [`crate::bench_report`]).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use anyhow::Context;
use dlo_core::clock::MonotonicClock;
use dlo_core::config::Config;
use dlo_core::pipeline::Reconstructor;
use hsr_sim::{
    write_episode, Episode, EpisodeEnd, EpisodeSettings, Perception, RobotSpec, Scene, SceneSpec,
    Simulator,
};
use serde::Serialize;

/// What to run.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The configurations to compare.
    pub configs: Vec<Config>,
    /// The report folder.
    pub out: PathBuf,
    /// Scene seed of the matrix.
    pub seed: u64,
    /// Worker threads.
    pub jobs: usize,
    /// Perception and robot errors.
    pub settings: EpisodeSettings,
    /// Only scenes whose id contains this.
    pub only: Option<String>,
    /// Write every episode as a capture folder under `OUT/episodes/`.
    pub export: bool,
    /// Draw a progress bar on stderr.
    pub progress: bool,
}

/// One episode's figures, as the report and `episodes.csv` carry them.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeRecord {
    /// Configuration name.
    pub config: String,
    /// Scene id.
    pub scene: String,
    /// DLO name.
    pub dlo: String,
    /// Texture name.
    pub texture: String,
    /// Starting configuration.
    pub layout: String,
    /// Scene seed.
    pub seed: u64,
    /// `success`, the grasp failure, or `stopped`.
    pub outcome: String,
    /// Whether the DLO was grasped.
    pub success: bool,
    /// Where and why the episode stopped early.
    pub stopped: Option<String>,
    /// Reconstruction error statistics (mm): min, Q25, median, Q75, max.
    pub error_mm: Option<[f64; 5]>,
    /// Median reconstruction error (mm) after the initialisation, then after each cycle,
    /// against the strand the final estimate matches.
    pub stage_error_mm: Vec<f64>,
    /// Coverage of the matched reference.
    pub coverage: Option<f64>,
    /// The translation common to the whole final estimate (mm; reference − estimate: x, y, z;
    /// `dlo_core::metrics::common_offset`): what a bias shared by every view's pose does, which
    /// no image shows.
    pub offset_mm: Option<[f64; 3]>,
    /// The median reconstruction error (mm) with that translation taken out: the shape's error.
    pub shape_error_mm: Option<f64>,
    /// The coverage with that translation taken out.
    pub shape_coverage: Option<f64>,
    /// The median reconstruction error (mm) with the common rigid motion taken out
    /// (`dlo_core::metrics::common_motion`): what no motion of the whole estimate explains.
    pub rigid_error_mm: Option<f64>,
    /// The coverage with the common rigid motion taken out.
    pub rigid_coverage: Option<f64>,
    /// The angle of that motion's rotation (degrees).
    pub rigid_rotation_deg: Option<f64>,
    /// How far that rotation tilts the world's z axis (degrees): the part of it the table's
    /// level and the felt height could hold; the rest turns about z (a yaw no sensor aboard
    /// sees when every view shares it).
    pub rigid_tilt_deg: Option<f64>,
    /// Length ratio estimate / matched reference.
    pub length_ratio: Option<f64>,
    /// Grasp-point error (mm): x, y, z, norm (reference − estimate).
    pub grasp_error_mm: Option<[f64; 4]>,
    /// The executed grasp point's error (mm): x, y, z, norm, planned on the last cycle's estimate
    /// (`grasp_error_mm` is the final estimate's, after a felt surface).
    pub planned_grasp_error_mm: Option<[f64; 4]>,
    /// Fingertip height above the table at closure (mm).
    pub tip_height_mm: Option<f64>,
    /// How far the contact-guarded descent went (mm), when the configuration has one.
    pub descent_mm: Option<f64>,
    /// The true force on the fingertips where the descent stopped (N).
    pub contact_force_n: Option<f64>,
    /// The DLO's radius the masks gave when the felt surface was held (mm;
    /// `grasp.descent.surface_sigma_m`).
    pub radius_mm: Option<f64>,
    /// How far holding the felt surface moved the estimate's height at the grasp point (mm, up
    /// positive). The final estimate (`error_mm`, `coverage`, the offsets) is the one after it;
    /// `stage_error_mm` ends before it.
    pub surface_lift_mm: Option<f64>,
    /// Which strand the estimate matched.
    pub matched_strand: usize,
    /// The method's compute time over the episode (ms).
    pub compute_ms: f64,
    /// Milliseconds per stage kind (`prepare`, `initialise`, `refine`, `grasp`, `surface`, `render`,
    /// `perceive`),
    /// summed over the episode.
    pub stage_ms: BTreeMap<String, f64>,
}

impl EpisodeRecord {
    /// The record of `episode` of `spec` under `config`.
    pub fn of(config: &str, spec: &SceneSpec, episode: &Episode) -> Self {
        let m = episode.metrics.as_ref();
        let offset = episode.common_offset();
        let motion = episode.common_motion();
        let mut stage_ms = BTreeMap::new();
        for t in &episode.timings {
            let kind = t.stage.split('[').next().unwrap_or(&t.stage).to_string();
            *stage_ms.entry(kind).or_insert(0.0) += t.ns as f64 / 1e6;
        }
        Self {
            config: config.to_string(),
            scene: spec.id(),
            dlo: spec.kind.name().into(),
            texture: spec.texture.name().into(),
            layout: spec.layout.name().into(),
            seed: spec.seed,
            outcome: episode.outcome_name().into(),
            success: episode.success(),
            stopped: match &episode.end {
                EpisodeEnd::Stopped { stage, reason } => Some(format!("{stage}: {reason}")),
                EpisodeEnd::Grasped(_) => None,
            },
            error_mm: m.map(|m| {
                let e = &m.error;
                [e.min, e.q25, e.median, e.q75, e.max].map(|v| v * 1e3)
            }),
            stage_error_mm: episode.stage_errors().iter().map(|e| e * 1e3).collect(),
            coverage: m.map(|m| m.coverage),
            offset_mm: offset
                .as_ref()
                .map(|c| [c.offset.x, c.offset.y, c.offset.z].map(|v| v * 1e3)),
            shape_error_mm: offset.as_ref().map(|c| c.shifted.error.median * 1e3),
            shape_coverage: offset.as_ref().map(|c| c.shifted.coverage),
            rigid_error_mm: motion.as_ref().map(|c| c.moved.error.median * 1e3),
            rigid_coverage: motion.as_ref().map(|c| c.moved.coverage),
            rigid_rotation_deg: motion.as_ref().map(|c| c.rotation.angle().to_degrees()),
            rigid_tilt_deg: motion.as_ref().map(|c| {
                (c.rotation * nalgebra::Vector3::z())
                    .z
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees()
            }),
            length_ratio: m.map(|m| m.length_ratio),
            grasp_error_mm: m
                .and_then(|m| m.grasp)
                .map(|g| [g.vector.x, g.vector.y, g.vector.z, g.norm].map(|v| v * 1e3)),
            planned_grasp_error_mm: episode
                .planned_grasp_error()
                .map(|g| [g.vector.x, g.vector.y, g.vector.z, g.norm].map(|v| v * 1e3)),
            tip_height_mm: match &episode.end {
                EpisodeEnd::Grasped(o) => Some(o.tip_height_m * 1e3),
                EpisodeEnd::Stopped { .. } => None,
            },
            descent_mm: episode.descent.map(|d| d.travel_m * 1e3),
            contact_force_n: episode.descent.map(|d| d.true_force_n),
            radius_mm: episode.surface.as_ref().map(|f| f.radius_m * 1e3),
            surface_lift_mm: episode
                .surface
                .as_ref()
                .map(|f| (f.after_z_m - f.before_z_m) * 1e3),
            matched_strand: episode.matched_strand,
            compute_ms: episode.compute_ns() as f64 / 1e6,
            stage_ms,
        }
    }
}

/// Parses `--perception`.
pub fn perception_arg(name: &str) -> anyhow::Result<Perception> {
    Perception::parse(name).map_err(|e| anyhow::anyhow!("--perception {e}"))
}

/// Parses `--robot`: `hsr` or `exact`, optionally followed by overrides, e.g.
/// `hsr,drift_per_m=0.02,yaw_deg_per_m=1,arm_mm=0,arm_deg=0`.
pub fn robot_arg(arg: &str) -> anyhow::Result<RobotSpec> {
    RobotSpec::parse(arg).map_err(|e| anyhow::anyhow!("--robot {e}"))
}

/// Runs the matrix and writes the report; returns the records in (config, scene) order.
pub fn run(opts: &BenchOptions) -> anyhow::Result<Vec<EpisodeRecord>> {
    anyhow::ensure!(!opts.configs.is_empty(), "--config: give at least one");
    let scenes: Vec<SceneSpec> = SceneSpec::matrix(opts.seed)
        .into_iter()
        .filter(|s| {
            opts.only
                .as_ref()
                .is_none_or(|f| s.id().contains(f.as_str()))
        })
        .collect();
    anyhow::ensure!(
        !scenes.is_empty(),
        "--only {}: no scene id contains it (ids look like cable-black-coil-s1)",
        opts.only.as_deref().unwrap_or("")
    );
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("{}: cannot create the report folder", opts.out.display()))?;
    let tasks: Vec<(usize, SceneSpec)> = (0..opts.configs.len())
        .flat_map(|c| scenes.iter().map(move |s| (c, *s)))
        .collect();
    let bar = if opts.progress {
        indicatif::ProgressBar::new(tasks.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} episodes, eta {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<anyhow::Result<EpisodeRecord>>>> =
        Mutex::new((0..tasks.len()).map(|_| None).collect());
    let settings = EpisodeSettings {
        keep_images: opts.export,
        ..opts.settings
    };
    let jobs = opts.jobs.clamp(1, tasks.len());
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| {
                let sim = Simulator::default();
                let clock = MonotonicClock::new();
                let mut methods: Vec<Option<Reconstructor>> =
                    (0..opts.configs.len()).map(|_| None).collect();
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(c, spec)) = tasks.get(i) else {
                        break;
                    };
                    let config = &opts.configs[c];
                    let method = methods[c].get_or_insert_with(|| {
                        Reconstructor::new(sim.camera().clone(), config.clone())
                    });
                    let scene = Scene::generate(spec);
                    let episode = sim.run_episode(&scene, method, &settings, &clock);
                    let record = EpisodeRecord::of(&config.name, &spec, &episode);
                    let exported = if opts.export {
                        let dir = opts.out.join("episodes").join(format!(
                            "{}-{}",
                            spec.id(),
                            config.name
                        ));
                        write_episode(&dir, &scene, &episode)
                            .with_context(|| format!("{}: exporting the episode", dir.display()))
                            .map(|_| record)
                    } else {
                        Ok(record)
                    };
                    bar.set_message(format!("{} {}", config.name, spec.id()));
                    bar.inc(1);
                    if let Ok(mut r) = results.lock() {
                        r[i] = Some(exported);
                    }
                }
            });
        }
    });
    bar.finish_and_clear();
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a bench worker panicked"))?;
    let mut records = Vec::with_capacity(results.len());
    for r in results {
        records.push(r.context("a bench worker stopped early")??);
    }
    crate::bench_report::write(&opts.out, &records, opts)?;
    Ok(records)
}

/// `OUT/episodes/<scene>-<config>` of an exported episode.
pub fn episode_dir(out: &Path, scene: &str, config: &str) -> PathBuf {
    out.join("episodes").join(format!("{scene}-{config}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robot_overrides_apply_on_the_preset_and_bad_ones_name_the_key() {
        let r = robot_arg("hsr,drift_per_m=0.02,arm_deg=0").unwrap();
        assert_eq!(r.drift_translation_per_m, 0.02);
        assert_eq!(r.arm_sigma_rad, 0.0);
        assert_eq!(r.drift_yaw_per_m, RobotSpec::hsr().drift_yaw_per_m);
        assert_eq!(robot_arg("exact").unwrap(), RobotSpec::exact());
        let e = robot_arg("hsr,wobble=1").unwrap_err().to_string();
        assert!(e.contains("wobble"), "{e}");
        let e = robot_arg("hsr,arm_mm=-1").unwrap_err().to_string();
        assert!(e.contains("arm_mm=-1"), "{e}");
        assert!(robot_arg("ur5").is_err());
    }
}
