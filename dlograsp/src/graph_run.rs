//! `dlograsp run`: one episode as the real process graph (camera capture, sim-perception,
//! spline-optimiser, rt-loop, the simulated robot and the recorder, each its own process,
//! talking over iceoryx2), against the built-in simulator; with `--ros` the simulator is the HSR
//! on ROS (`hsr-ros-sim`) and the ros-adapter is the graph's camera and robot.

use std::path::{Path, PathBuf};

use anyhow::Context;
use dlo_graph::config::{
    CameraSection, Deadlines, GraphSection, MethodSection, PerceptionSection, RecordSection,
    RobotSection, RtLoopSection, SimSection,
};
use dlo_graph::launch::{launch, own_bin_dir, LaunchOptions, RunOutcome};
use dlo_graph::GraphConfig;
use dlo_ipc::convert::pose_to_wire;
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::rig::Rig;
use hsr_sim::robot::RobotSpec;
use nalgebra::Point3;

/// How far the rt-loop's workspace box reaches beyond the robot's reach box, m: the robot model
/// stays the authority on reach; the box only catches what no robot should be sent to.
pub const WORKSPACE_MARGIN_M: f64 = 0.05;

/// What to run.
#[derive(Debug, Clone)]
pub struct RunArgs {
    /// Scene id, e.g. `cable-black-s-curve-s1`.
    pub scene: String,
    /// `thesis`, `default` or a TOML file.
    pub config: String,
    /// `modelled` or `exact`.
    pub perception: String,
    /// `hsr` or `exact` (with overrides).
    pub robot: String,
    /// Output folder (graph.toml, recording.mcap, report).
    pub out: PathBuf,
    /// Record every service.
    pub record: bool,
    /// Divides the camera resolution (1: 640 × 480).
    pub image_divisor: u32,
    /// Through ROS: the simulator as the HSR on its ROS topics (`hsr-ros-sim`) and the
    /// ros-adapter as the graph's camera and robot, instead of camera-capture and sim-robot.
    pub ros: bool,
}

/// A unique iceoryx2 prefix for a run of this process.
pub fn fresh_prefix() -> String {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    format!(
        "dlograsp_{}_{}_{}_",
        std::process::id(),
        dlo_ipc::monotonic_ns() % 1_000_000_007,
        N.fetch_add(1, Ordering::Relaxed)
    )
}

/// The graph configuration of a simulated episode.
pub fn sim_graph_config(args: &RunArgs, prefix: &str) -> anyhow::Result<GraphConfig> {
    let spec = SceneSpec::parse_id(&args.scene).map_err(|e| anyhow::anyhow!("--scene {e}"))?;
    let robot = RobotSpec::parse(&args.robot).map_err(|e| anyhow::anyhow!("--robot {e}"))?;
    hsr_sim::episode::Perception::parse(&args.perception)
        .map_err(|e| anyhow::anyhow!("--perception {e}"))?;
    let scene = Scene::generate(spec);
    let centre = Point3::new(
        scene.table.centre.x,
        scene.table.centre.y,
        scene.table.height_m,
    );
    let second = pose_to_wire(&Rig::default().second_palm(centre));
    let grow = |p: Point3<f64>, s: f64| {
        [
            p.x + s * WORKSPACE_MARGIN_M,
            p.y + s * WORKSPACE_MARGIN_M,
            p.z + s * WORKSPACE_MARGIN_M,
        ]
    };
    let config = if dlo_core::config::Config::named(&args.config).is_some() {
        args.config.clone()
    } else {
        std::path::absolute(&args.config)
            .with_context(|| format!("--config {}", args.config))?
            .display()
            .to_string()
    };
    Ok(GraphConfig {
        graph: GraphSection::new(prefix, 1),
        method: MethodSection { config },
        rt_loop: RtLoopSection {
            second_view: second.into(),
            workspace_min: grow(robot.reach_min, -1.0),
            workspace_max: grow(robot.reach_max, 1.0),
            max_pose_age_ms: 20_000,
            deadlines: Deadlines::simulator(),
            perception_retries: 1,
        },
        camera: if args.ros {
            CameraSection::Ros
        } else {
            CameraSection::Sim
        },
        perception: PerceptionSection::Emulated,
        robot: Some(if args.ros {
            RobotSection::RosSim(Default::default())
        } else {
            RobotSection::Sim
        }),
        sim: Some(SimSection {
            scene: args.scene.clone(),
            perception: args.perception.clone(),
            robot: args.robot.clone(),
            image_divisor: args.image_divisor,
        }),
        record: args.record.then(|| RecordSection {
            path: "recording.mcap".into(),
        }),
        ros: Default::default(),
    })
}

/// Saves `config` as `out/graph.toml` and returns its path.
pub fn save_graph(config: &GraphConfig, out: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
    let graph_file = out.join("graph.toml");
    config
        .save(&graph_file)
        .with_context(|| format!("{}", graph_file.display()))?;
    Ok(graph_file)
}

/// Saves `config` as `out/graph.toml` and runs it with the executables in `bin_dir` (default:
/// next to this one); Ctrl-C stops the run cleanly.
pub fn run_graph(
    config: &GraphConfig,
    out: &Path,
    bin_dir: Option<PathBuf>,
    echo: bool,
) -> anyhow::Result<RunOutcome> {
    let graph_file = save_graph(config, out)?;
    let bin_dir = match bin_dir {
        Some(d) => d,
        None => own_bin_dir().context("cannot locate the running executable")?,
    };
    let mut options = LaunchOptions::new(bin_dir);
    options.echo = echo;
    dlo_ipc::stop::install().map_err(anyhow::Error::msg)?;
    let outcome = launch(config, &graph_file, &options, &dlo_ipc::stop::requested)?;
    Ok(outcome)
}

/// Runs the episode of `args` (or of the graph file `graph`) as the process graph; returns the
/// outcome.
pub fn run(args: &RunArgs, graph: Option<&Path>) -> anyhow::Result<RunOutcome> {
    let config = match graph {
        Some(file) => GraphConfig::load(file)?,
        None => sim_graph_config(args, &fresh_prefix())?,
    };
    // A run through ROS needs a master: the one at ROS_MASTER_URI, else one started here.
    let _master = match config.robot {
        Some(RobotSection::RosSim(_)) => Some(ros_master(&args.out)?),
        _ => None,
    };
    let outcome = run_graph(&config, &args.out, None, true)?;
    if !outcome.leftovers.is_empty() {
        eprintln!(
            "warning: shared-memory files of the run remain: {:?}",
            outcome.leftovers
        );
    }
    Ok(outcome)
}

/// The ROS master of a run through ROS ([`crate::roscore::Master::ensure`], its log in
/// `out/roscore.log`). The processes inherit `ROS_MASTER_URI`, and `ROS_IP` = 127.0.0.1 for a
/// master on this machine when neither `ROS_IP` nor `ROS_HOSTNAME` says how to reach them.
pub fn ros_master(out: &Path) -> anyhow::Result<crate::roscore::Master> {
    let uri =
        std::env::var("ROS_MASTER_URI").unwrap_or_else(|_| crate::roscore::DEFAULT_URI.into());
    let master = crate::roscore::Master::ensure(&uri, &out.join("roscore.log"))?;
    let (host, _) = crate::roscore::host_port(&uri)?;
    // Set before any process (or thread that reads the environment) is started.
    std::env::set_var("ROS_MASTER_URI", &uri);
    if crate::roscore::is_local(&host)
        && std::env::var_os("ROS_IP").is_none()
        && std::env::var_os("ROS_HOSTNAME").is_none()
    {
        std::env::set_var("ROS_IP", "127.0.0.1");
    }
    Ok(master)
}

/// One line: outcome, final error against the truth, where the report is.
pub fn summary_line(report: &crate::graph_report::GraphReport) -> String {
    let metrics = report.metrics.as_ref().map_or(String::new(), |m| {
        format!(
            "; median error {:.2} mm, coverage {:.0} %",
            m.error.median * 1e3,
            m.coverage * 100.0
        )
    });
    format!(
        "{}{metrics}; report: {}",
        report.outcome,
        report.markdown.display()
    )
}
