#![warn(missing_docs)]
//! The `dlograsp` command line. `main.rs` only parses and maps errors to exit codes; every command
//! is a function here that tests call.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

pub mod bench;
pub mod bench_report;
pub mod carve;
pub mod config_arg;
pub mod demo;
pub mod evaluate;
pub mod graph_report;
pub mod graph_run;
pub mod import_bag;
pub mod perceive;
pub mod plots;
pub mod profile;
pub mod reconstruct;
pub mod replay;
pub mod report;
/// The ROS master of a run through ROS (the ros-adapter's [`ros_adapter::roscore`]).
pub use ros_adapter::roscore;
pub mod simulate;
pub mod soak;

/// The quality gate refused the estimate (`dlograsp reconstruct` exits 3): the spline file was
/// written with its `quality` section, but the estimate must not be acted on.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Rejected(pub String);

/// The exit code of a refused estimate.
pub const EXIT_REJECTED: u8 = 3;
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

/// The method and the simulated errors of one episode (`simulate`, `run`).
#[derive(Debug, clap::Args)]
pub struct EpisodeOptions {
    /// `thesis`, `default` or a TOML file.
    #[arg(long, default_value = "default")]
    pub config: String,
    /// `modelled`, `modelled-simple` or `exact` masks and depth (see `bench --help`).
    #[arg(long, default_value = "modelled")]
    pub perception: String,
    /// `hsr`, `hsr-simple` or `exact` poses and camera, optionally with overrides (see
    /// `bench --help`).
    #[arg(long, default_value = "hsr")]
    pub robot: String,
}

/// The commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Reconstruct the DLO of a capture folder into a spline JSON (exit 3: the quality gate
    /// refused the estimate; the file is written with the reasons).
    Reconstruct {
        /// Capture folder (docs/formats.md).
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
    /// Segment a capture's RGB images with the ONNX models (Grounding DINO, SAM 2) and estimate
    /// frame 0's disparity (Depth Anything V2); writes `mask/NNN.png`, `depth/000.npy` and
    /// rewrites `frames.json`, so that `reconstruct` runs on the folder.
    Perceive {
        /// Capture folder with `image` per frame (docs/formats.md).
        capture: PathBuf,
        /// The model manifest (docs/models.md).
        #[arg(long)]
        models: PathBuf,
        /// The text prompt (default: the capture's `prompt`, else the thesis' for `--dlo`).
        #[arg(long)]
        prompt: Option<String>,
        /// `cable`, `tube` or `double-tube`: the thesis' prompt for it when there is no other.
        #[arg(long)]
        dlo: Option<String>,
        /// Replace masks and depth the capture already has.
        #[arg(long)]
        overwrite: bool,
    },
    /// Make a capture folder from a ROS 1 bag of the hand camera and TF: one image per
    /// look-and-move stop (the first once the camera settled), its pose from TF at the image's
    /// stamp, `camera.json` from `camera_info` (docs/formats.md, "Importing a ROS bag").
    ImportBag {
        /// The bag (ROS 1, format 2.0; uncompressed, bz2 or lz4 chunks).
        bag: PathBuf,
        /// The capture folder to write (images and poses; `perceive` adds masks and depth).
        #[arg(long)]
        out: PathBuf,
        /// The camera's `sensor_msgs/Image` topic (rgb8 or bgr8).
        #[arg(long, default_value_t = dlo_graph::ros::RosSection::default().image_topic)]
        image_topic: String,
        /// Its `sensor_msgs/CameraInfo` topic (plumb_bob).
        #[arg(long, default_value_t = dlo_graph::ros::RosSection::default().camera_info_topic)]
        camera_info_topic: String,
        /// The camera's optical frame in TF.
        #[arg(long, default_value_t = dlo_graph::ros::RosSection::default().camera_frame)]
        camera_frame: String,
        /// The world frame of the poses.
        #[arg(long, default_value_t = dlo_graph::ros::RosSection::default().map_frame)]
        map_frame: String,
        /// At rest: the camera's mean translation speed over the window stays below this (mm/s).
        #[arg(long, default_value_t = import_bag::rest::RestThresholds::default().max_speed_m_s * 1e3)]
        max_speed_mm_s: f64,
        /// At rest: its mean rotation rate over the window stays below this (degrees/s).
        #[arg(long, default_value_t = (import_bag::rest::RestThresholds::default().max_rate_rad_s.to_degrees() * 1e9).round() / 1e9)]
        max_rate_deg_s: f64,
        /// How long before an image the camera must have been at rest (s).
        #[arg(long, default_value_t = import_bag::rest::RestThresholds::default().window_ns as f64 * 1e-9)]
        rest_window_s: f64,
        /// The farthest a TF sample used may be from the stamp (ms).
        #[arg(long, default_value_t = dlo_graph::ros::RosSection::default().max_tf_age_ms)]
        max_tf_age_ms: u64,
        /// Replace a non-empty OUT.
        #[arg(long)]
        overwrite: bool,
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
    /// Run the thesis' 54-scene matrix as closed-loop simulated episodes and write a report.
    Bench {
        /// Configurations to compare (`thesis`, `default` or a TOML file); repeat the flag.
        #[arg(long = "config", default_values_t = ["thesis".to_string(), "default".to_string()])]
        configs: Vec<String>,
        /// Report folder.
        #[arg(long, default_value = "out/bench")]
        out: PathBuf,
        /// Scene seed of the matrix.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
        /// `modelled` (calibrated, per DLO and texture; overrides `modelled,thin=0,warp_rel=0.03`),
        /// `modelled-simple` (before issue 12) or `exact` masks and depth.
        #[arg(long, default_value = "modelled")]
        perception: String,
        /// `hsr` (the calibrated HSR: drift, correlated arm error, encoder noise, hand–eye and
        /// intrinsic error, image–pose skew), `hsr-simple` (before issue 12) or `exact`,
        /// optionally with overrides: a factor per source `hsr,field=0,eye=2` (drift, arm,
        /// field, eye, intrinsics, skew) or values `hsr,drift_per_m=0.02,arm_mm=1`.
        #[arg(long, default_value = "hsr")]
        robot: String,
        /// Only scenes whose id contains this (e.g. `cable-black`).
        #[arg(long)]
        only: Option<String>,
        /// Also write every episode as a capture folder under OUT/episodes/.
        #[arg(long)]
        export: bool,
    },
    /// The thesis' ground truth (5.4): carve the masks and poses of a capture into voxels and fit
    /// a reference spline.
    Carve {
        /// Capture folder (add extra views from the sides, as the thesis did).
        capture: PathBuf,
        /// Output spline JSON.
        #[arg(long)]
        out: PathBuf,
        /// Voxel edge in metres (default 0.002).
        #[arg(long)]
        voxel: Option<f64>,
        /// Ordered guide points, JSON `{"points": [[x, y, z], ...]}`, for loops and gaps.
        #[arg(long)]
        guide: Option<PathBuf>,
    },
    /// Run one closed-loop simulated episode and write it as a capture folder with its ground truth.
    Simulate {
        /// Output capture folder.
        out: PathBuf,
        /// `cable`, `tube` or `double-tube`.
        #[arg(long, default_value = "cable")]
        dlo: String,
        /// `black`, `wood` or `tablecloth`.
        #[arg(long, default_value = "black")]
        texture: String,
        /// `arc`, `s-curve`, `wave`, `coil`, `spiral` or `crossing`.
        #[arg(long, default_value = "s-curve")]
        layout: String,
        /// Scene seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The method and the simulated errors.
        #[command(flatten)]
        episode: EpisodeOptions,
    },
    /// Run one simulated episode as the process graph (every process its own executable,
    /// talking over iceoryx2 shared memory) and record it.
    Run {
        /// Scene id: `<dlo>-<texture>-<layout>-s<seed>`, e.g. `cable-black-s-curve-s1`.
        #[arg(long, default_value = "cable-black-s-curve-s1")]
        scene: String,
        /// The method and the simulated errors.
        #[command(flatten)]
        episode: EpisodeOptions,
        /// Output folder: graph.toml, recording.mcap, report.
        #[arg(long, default_value = "out/run")]
        out: PathBuf,
        /// Do not record.
        #[arg(long)]
        no_record: bool,
        /// Run this graph file (e.g. a previous run's graph.toml) instead of building one from
        /// the options above.
        #[arg(long)]
        graph: Option<PathBuf>,
        /// Divide the simulated camera's resolution by this (1 to 8), for small recordings.
        #[arg(long, default_value_t = 1)]
        image_divisor: u32,
        /// Through ROS 1: the simulator serves the HSR's ROS topics (`hsr-ros-sim`) and the
        /// ros-adapter is the graph's camera and robot, as on the robot. Uses the master at
        /// ROS_MASTER_URI, or starts `roscore` when none answers there.
        #[arg(long)]
        ros: bool,
    },
    /// The latency profile of a recording of the process graph: a table, latency.csv and
    /// latency.png.
    Profile {
        /// The recording (MCAP, written by `recorder`).
        recording: PathBuf,
        /// Folder for latency.csv and latency.png (default: the recording's folder).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Replay a recorded run (its folder: graph.toml, recording.mcap) through the perception,
    /// spline-optimiser and rt-loop, and check that the spline states and motion commands come
    /// out byte-identical.
    Replay {
        /// The run's folder (written by `dlograsp run`).
        run: PathBuf,
        /// Folder for the replay's graph.toml and replay.mcap.
        #[arg(long, default_value = "out/replay")]
        out: PathBuf,
    },
    /// Many simulated episodes back to back through the process graph: the launcher's memory,
    /// shared-memory leftovers, and repeated scenes compared with their first run.
    Soak {
        /// How many episodes.
        #[arg(long, default_value_t = 500)]
        episodes: usize,
        /// `thesis`, `default` or a TOML file.
        #[arg(long, default_value = "default")]
        config: String,
        /// Every this many episodes, one runs an earlier scene again and is compared with it.
        #[arg(long, default_value_t = 10)]
        repeat_every: usize,
        /// Divide the simulated camera's resolution by this (1 to 8).
        #[arg(long, default_value_t = 4)]
        image_divisor: u32,
        /// Output folder: soak.csv, soak.md, the last episode's run.
        #[arg(long, default_value = "out/soak")]
        out: PathBuf,
    },
    /// The main job: the 54-scene simulated matrix with `thesis` and `default` side by side,
    /// and one episode exported and replayed offline.
    Demo {
        /// Working folder for the report, the episode and its replay.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
        /// Worker threads (default: all cores).
        #[arg(long)]
        jobs: Option<usize>,
    },
}

/// One worker per core.
fn default_jobs() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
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
            let quality = &summary.reconstruction.quality;
            if !quality.accepted {
                return Err(Rejected(format!("{}: {}", capture.display(), quality.line())).into());
            }
            Ok(())
        }
        Command::Perceive {
            capture,
            models,
            prompt,
            dlo,
            overwrite,
        } => {
            let summary = perceive::run(
                &capture,
                &models,
                prompt.as_deref(),
                dlo.as_deref(),
                overwrite,
            )?;
            for line in summary.lines() {
                println!("{line}");
            }
            Ok(())
        }
        Command::ImportBag {
            bag,
            out,
            image_topic,
            camera_info_topic,
            camera_frame,
            map_frame,
            max_speed_mm_s,
            max_rate_deg_s,
            rest_window_s,
            max_tf_age_ms,
            overwrite,
        } => {
            let options = import_bag::ImportOptions {
                image_topic,
                camera_info_topic,
                map_frame,
                camera_frame,
                rest: import_bag::rest::RestThresholds {
                    max_speed_m_s: max_speed_mm_s * 1e-3,
                    max_rate_rad_s: max_rate_deg_s.to_radians(),
                    window_ns: (rest_window_s * 1e9).round() as i64,
                },
                max_tf_age_ns: i64::try_from(max_tf_age_ms.saturating_mul(1_000_000))
                    .unwrap_or(i64::MAX),
                overwrite,
            };
            let summary = import_bag::run(&bag, &out, &options)?;
            for w in &summary.warnings {
                eprintln!("warning: {w}");
            }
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
        Command::Profile { recording, out } => {
            profile::run(&recording, out.as_deref())?.print();
            Ok(())
        }
        Command::Demo { out, jobs } => demo::run(&out, jobs.unwrap_or_else(default_jobs)),
        Command::Bench {
            configs,
            out,
            seed,
            jobs,
            perception,
            robot,
            only,
            export,
        } => {
            let configs = configs
                .iter()
                .map(|c| config_arg::resolve(c))
                .collect::<anyhow::Result<Vec<_>>>()?;
            let jobs = jobs.unwrap_or_else(default_jobs);
            let opts = bench::BenchOptions {
                configs,
                out: out.clone(),
                seed,
                jobs,
                settings: hsr_sim::EpisodeSettings {
                    perception: bench::perception_arg(&perception)?,
                    robot: bench::robot_arg(&robot)?,
                    ..hsr_sim::EpisodeSettings::default()
                },
                only,
                export,
                progress: true,
            };
            let records = bench::run(&opts)?;
            println!("{}", bench_report::terminal_summary(&records, &out));
            Ok(())
        }
        Command::Carve {
            capture,
            out,
            voxel,
            guide,
        } => {
            println!("{}", carve::run(&capture, &out, voxel, guide.as_deref())?);
            Ok(())
        }
        Command::Run {
            scene,
            episode:
                EpisodeOptions {
                    config,
                    perception,
                    robot,
                },
            out,
            no_record,
            graph,
            image_divisor,
            ros,
        } => {
            let args = graph_run::RunArgs {
                scene,
                config,
                perception,
                robot,
                out,
                record: !no_record,
                image_divisor,
                ros,
            };
            let out = args.out.clone();
            let outcome = graph_run::run(&args, graph.as_deref())?;
            anyhow::ensure!(
                outcome.rt_loop.is_some_and(|c| c == 0 || c == 2),
                "the rt-loop failed ({:?}); processes: {:?}",
                outcome.rt_loop,
                outcome.exits
            );
            if out.join("recording.mcap").is_file() {
                let report = graph_report::write(&out)?;
                println!("{}", graph_run::summary_line(&report));
            }
            Ok(())
        }
        Command::Soak {
            episodes,
            config,
            repeat_every,
            image_divisor,
            out,
        } => {
            let args = soak::SoakArgs {
                episodes,
                config,
                image_divisor,
                repeat_every,
                out,
                bin_dir: None,
            };
            let summary = soak::run(&args, |e| {
                println!(
                    "episode {} {}: rt-loop {:?}, verdict {:?}, {} leftovers, launcher {} kB, {:.1} s{}",
                    e.index,
                    e.scene,
                    e.rt_loop,
                    e.grasp_code,
                    e.leftovers,
                    e.launcher_rss_kb,
                    e.seconds,
                    e.repeat.map_or(String::new(), |(o, same)| format!(
                        ", repeats {o}: {}",
                        if same { "identical" } else { "DIFFERENT" }
                    ))
                );
            })?;
            println!("soak: {}", summary.line());
            anyhow::ensure!(
                summary.failed() == 0 && summary.with_leftovers() == 0 && summary.diverged() == 0,
                "the soak found a problem (see {})",
                args.out.join("soak.csv").display()
            );
            Ok(())
        }
        Command::Replay { run, out } => {
            let comparison = replay::run(&run, &out, None, true)?;
            println!("replay: {}", comparison.line());
            anyhow::ensure!(
                comparison.identical(),
                "the replay diverged from the recording"
            );
            Ok(())
        }
        Command::Simulate {
            out,
            dlo,
            texture,
            layout,
            seed,
            episode:
                EpisodeOptions {
                    config,
                    perception,
                    robot,
                },
        } => {
            let line = simulate::run(
                &out,
                &simulate::SimulateArgs {
                    dlo,
                    texture,
                    layout,
                    seed,
                    config: config_arg::resolve(&config)?,
                    perception: bench::perception_arg(&perception)?,
                    robot: bench::robot_arg(&robot)?,
                },
            )?;
            println!("{line}");
            Ok(())
        }
    }
}
