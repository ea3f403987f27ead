//! The configuration file of a run of the process graph.

use std::path::{Path, PathBuf};
use std::time::Duration;

use dlo_core::config::Config;
use dlo_ipc::{GraphError, GraphNode};
use serde::{Deserialize, Serialize};
use shm_schema::Pose7;

pub use crate::ros::RosSection;

/// The longest duration a graph file may give (a day, in ms): the processes compute in
/// nanoseconds, and a day of them fits every integer type they use, where an unbounded count of
/// milliseconds overflowed (`ros.max_tf_age_ms = 10000000000000` was accepted and overflowed
/// the ros-adapter's nanoseconds; found by `fuzz/`, target `graph_toml`).
pub const MAX_DURATION_MS: u64 = 86_400_000;

/// The configuration could not be read or is invalid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file cannot be read.
    #[error("{path}: {error}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The OS reason.
        error: std::io::Error,
    },
    /// The TOML is malformed or has an unknown key.
    #[error("{path}: {detail}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What and where.
        detail: String,
    },
    /// A value is out of range.
    #[error("{path}: `{field}` {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// The key.
        field: &'static str,
        /// Why.
        reason: String,
    },
}

/// The method configuration of `[method] config` could not be had.
#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    /// The file cannot be read: give `thesis`, `default` or a TOML file (relative to the graph
    /// file).
    #[error("method.config {path}: cannot read it (give `thesis`, `default` or a TOML file relative to the graph file)")]
    Read {
        /// The file.
        path: String,
        /// The OS reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a valid method configuration (see the cause for the key).
    #[error("method.config {path}: not a valid method configuration")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        #[source]
        source: dlo_core::config::ConfigError,
    },
}

/// A process needs the `[sim]` section and the graph file has none: add it, or choose sources
/// and a backend that do not need the simulator.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{needed_by} needs a [sim] section in the graph file")]
pub struct MissingSim {
    /// Who needs it (`sim-robot`, `camera source \`sim\``, …).
    pub needed_by: &'static str,
}

/// A whole run of the graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphConfig {
    /// Where the processes meet.
    pub graph: GraphSection,
    /// The method.
    pub method: MethodSection,
    /// The scheduler.
    pub rt_loop: RtLoopSection,
    /// The camera source.
    pub camera: CameraSection,
    /// The perception backend.
    pub perception: PerceptionSection,
    /// The robot: the simulator's, a recording's or the real one (`ros`); absent on the robot
    /// itself, which is `ros` too. [`GraphConfig::robot_role`] names its process.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotSection>,
    /// The simulator (scene, errors); absent on the robot.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sim: Option<SimSection>,
    /// The recording; absent: nothing is recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub record: Option<RecordSection>,
    /// The ros-adapter's topics, frames and limits; absent: the HSR's defaults.
    #[serde(default, skip_serializing_if = "RosSection::is_default")]
    pub ros: RosSection,
}

/// `[graph]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraphSection {
    /// The iceoryx2 file prefix of this run (letters, digits, `_`).
    pub prefix: String,
    /// Episode number, carried in the spline states and cycle events.
    #[serde(default = "one")]
    pub episode: u64,
    /// How long (µs) every process's wake-up wait polls before it blocks, 0 to
    /// [`MAX_WAKE_SPIN_US`] (default [`DEFAULT_WAKE_SPIN_US`]; 0: block at once). See
    /// `dlo_ipc::wake`, "A bounded spin before blocking".
    #[serde(
        default = "default_wake_spin_us",
        skip_serializing_if = "is_default_wake_spin_us"
    )]
    pub wake_spin_us: u64,
    /// How long (µs) before and after an announced publication's predicted time a wake-up wait
    /// polls for it, 0 to [`MAX_WAKE_SPIN_US`] (default [`DEFAULT_WAKE_ANNOUNCED_SPIN_US`]; 0:
    /// it blocks until the publication). See `dlo_ipc::wake`, "An announced publication".
    #[serde(
        default = "default_wake_announced_spin_us",
        skip_serializing_if = "is_default_wake_announced_spin_us"
    )]
    pub wake_announced_spin_us: u64,
}

/// `[graph] wake_spin_us` when the file gives none: [`dlo_ipc::wake::DEFAULT_SPIN`].
pub const DEFAULT_WAKE_SPIN_US: u64 = dlo_ipc::wake::DEFAULT_SPIN.as_micros() as u64;

/// The largest `[graph] wake_spin_us`: [`dlo_ipc::wake::MAX_SPIN`].
pub const MAX_WAKE_SPIN_US: u64 = dlo_ipc::wake::MAX_SPIN.as_micros() as u64;

/// `[graph] wake_announced_spin_us` when the file gives none:
/// [`dlo_ipc::wake::DEFAULT_ANNOUNCED_SPIN`].
pub const DEFAULT_WAKE_ANNOUNCED_SPIN_US: u64 =
    dlo_ipc::wake::DEFAULT_ANNOUNCED_SPIN.as_micros() as u64;

fn default_wake_announced_spin_us() -> u64 {
    DEFAULT_WAKE_ANNOUNCED_SPIN_US
}

fn is_default_wake_announced_spin_us(v: &u64) -> bool {
    *v == DEFAULT_WAKE_ANNOUNCED_SPIN_US
}

fn default_wake_spin_us() -> u64 {
    DEFAULT_WAKE_SPIN_US
}

fn is_default_wake_spin_us(v: &u64) -> bool {
    *v == DEFAULT_WAKE_SPIN_US
}

impl GraphSection {
    /// `[graph]` of a run on `prefix`, episode `episode`, with the default spin.
    pub fn new(prefix: impl Into<String>, episode: u64) -> Self {
        GraphSection {
            prefix: prefix.into(),
            episode,
            wake_spin_us: DEFAULT_WAKE_SPIN_US,
            wake_announced_spin_us: DEFAULT_WAKE_ANNOUNCED_SPIN_US,
        }
    }

    /// The spin before blocking of the wake-up waits (`wake_spin_us`).
    pub fn wake_spin(&self) -> Duration {
        Duration::from_micros(self.wake_spin_us)
    }

    /// The polling window's half-width around an announced publication
    /// (`wake_announced_spin_us`).
    pub fn wake_announced_spin(&self) -> Duration {
        Duration::from_micros(self.wake_announced_spin_us)
    }

    /// The process's iceoryx2 node `name` on this run's prefix, its wake-up waits spinning for
    /// [`GraphSection::wake_spin`] and [`GraphSection::wake_announced_spin`]: how every process
    /// of the graph makes its node.
    pub fn node(&self, name: &str) -> Result<GraphNode, GraphError> {
        Ok(GraphNode::new(&self.prefix, name)?
            .with_wake_spin(self.wake_spin())
            .with_wake_announced_spin(self.wake_announced_spin()))
    }
}

fn one() -> u64 {
    1
}

/// `[method]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MethodSection {
    /// `thesis`, `default` or a TOML file (relative to the graph file).
    pub config: String,
}

/// `[rt_loop]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RtLoopSection {
    /// The predefined second view (palm pose in `map`), thesis 4.1.
    pub second_view: WirePose,
    /// Lower corner of the box the palm may be commanded into (m, `map`).
    pub workspace_min: [f64; 3],
    /// Upper corner.
    pub workspace_max: [f64; 3],
    /// Oldest robot state the control law may start from (ms).
    pub max_pose_age_ms: u64,
    /// Every phase's deadline.
    pub deadlines: Deadlines,
    /// How often a view in which the perception found no DLO (an empty mask) is taken again
    /// from the same pose before the safe state (default 1).
    #[serde(default = "one_retry")]
    pub perception_retries: u32,
}

fn one_retry() -> u32 {
    1
}

/// A pose in the configuration file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WirePose {
    /// Metres.
    pub translation: [f64; 3],
    /// Quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

impl From<WirePose> for Pose7 {
    fn from(p: WirePose) -> Pose7 {
        Pose7 {
            translation: p.translation,
            rotation_xyzw: p.rotation_xyzw,
        }
    }
}

impl From<Pose7> for WirePose {
    fn from(p: Pose7) -> WirePose {
        WirePose {
            translation: p.translation,
            rotation_xyzw: p.rotation_xyzw,
        }
    }
}

/// `[rt_loop.deadlines]`, milliseconds from the start of each phase.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Deadlines {
    /// The robot's first state after the rt-loop started.
    pub start_ms: u64,
    /// A camera frame after the move settled.
    pub capture_ms: u64,
    /// The mask (and depth) of that frame.
    pub perceive_ms: u64,
    /// The spline state of that frame.
    pub optimise_ms: u64,
    /// Computing the next command.
    pub plan_ms: u64,
    /// The robot reporting the move done.
    pub move_ms: u64,
    /// The robot reporting the grasp done.
    pub grasp_ms: u64,
}

impl Deadlines {
    /// Generous deadlines for the simulator on a small machine (a debug build included).
    pub fn simulator() -> Self {
        Deadlines {
            start_ms: 20_000,
            capture_ms: 10_000,
            perceive_ms: 10_000,
            optimise_ms: 20_000,
            plan_ms: 1_000,
            move_ms: 10_000,
            grasp_ms: 10_000,
        }
    }
}

/// `[camera]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "source", rename_all = "lowercase")]
pub enum CameraSection {
    /// The simulator renders each view at the true camera pose (needs `[sim]`).
    Sim,
    /// The frames of a recording, one per settled robot state.
    Recording {
        /// The MCAP file.
        path: PathBuf,
    },
    /// The HSR's hand camera, through the ros-adapter (image, camera_info and TF).
    Ros,
}

/// `[robot]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "source", rename_all = "lowercase")]
pub enum RobotSection {
    /// The simulated HSR (`sim-robot`, needs `[sim]`).
    Sim,
    /// The robot states of a recording, one per motion command (`robot-replay`).
    Recording {
        /// The MCAP file.
        path: PathBuf,
    },
    /// The real HSR, through the ros-adapter (as no `[robot]` section).
    Ros,
    /// The simulated HSR served on the HSR's ROS topics by `hsr-ros-sim` (needs `[sim]`, a
    /// ROS master and `[camera] source = "ros"`): the graph talks to it through the
    /// ros-adapter exactly as to the robot.
    #[serde(rename = "ros-sim")]
    RosSim(RosSimSection),
}

/// `[robot] source = "ros-sim"`: how the simulated HSR behaves on ROS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RosSimSection {
    /// The hand camera's frame rate (the HSR's hand camera streams at 30 Hz; the renderer may
    /// not keep up, then it streams as fast as it renders).
    pub camera_hz: f64,
    /// How often the palm's TF is published (Hz).
    pub tf_hz: f64,
    /// The palm's speed along a move (m/s); each move follows a minimum-jerk profile.
    pub speed_m_s: f64,
    /// How long the gripper takes to close or open (ms).
    pub gripper_ms: u64,
}

impl Default for RosSimSection {
    fn default() -> Self {
        RosSimSection {
            camera_hz: 15.0,
            tf_hz: 50.0,
            speed_m_s: 0.3,
            gripper_ms: 500,
        }
    }
}

impl RosSimSection {
    /// The first invalid key and why.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        for (key, v) in [
            ("robot.camera_hz", self.camera_hz),
            ("robot.tf_hz", self.tf_hz),
            ("robot.speed_m_s", self.speed_m_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Some((key, "must be a positive number".into()));
            }
        }
        if !(1..=MAX_DURATION_MS).contains(&self.gripper_ms) {
            return Some((
                "robot.gripper_ms",
                format!("must be 1 to {MAX_DURATION_MS} ms (a day)"),
            ));
        }
        None
    }
}

/// `[perception]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, tag = "backend", rename_all = "lowercase")]
pub enum PerceptionSection {
    /// The simulator's perception emulation, the `sim-perception` process (needs `[sim]` and
    /// the camera truth).
    Emulated,
    /// The real models through ONNX Runtime, the `perception-worker` process.
    Onnx {
        /// The model manifest (docs/models.md), relative to the graph file.
        models: PathBuf,
        /// The text prompt of the DLO (thesis 5.3: "white bent string." for the cable).
        prompt: String,
        /// How the frames after the first are segmented (default `tracked`).
        #[serde(default)]
        strategy: SegmentationStrategy,
    },
}

/// `[perception] strategy` of the `onnx` backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentationStrategy {
    /// As the thesis: Grounding DINO and SAM 2 on every frame.
    EveryFrame,
    /// Grounding DINO until a spline exists and when tracking is lost; otherwise SAM 2 prompted
    /// from the estimate's projection into the view.
    #[default]
    Tracked,
}

/// `[sim]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    /// Scene id, e.g. `cable-black-s-curve-s1`.
    pub scene: String,
    /// `modelled`, `modelled-simple` or `exact` (with overrides: `hsr_sim::episode::Perception`).
    pub perception: String,
    /// `hsr`, `hsr-simple` or `exact`, with optional overrides (`hsr,field=0`:
    /// `hsr_sim::robot::RobotSpec::parse`).
    pub robot: String,
    /// Divides the hand camera's resolution (1: 640 × 480), for small recordings.
    #[serde(default = "one_u32", skip_serializing_if = "is_one")]
    pub image_divisor: u32,
}

fn one_u32() -> u32 {
    1
}

fn is_one(v: &u32) -> bool {
    *v == 1
}

/// `[record]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecordSection {
    /// The MCAP file to write (relative to the graph file).
    pub path: PathBuf,
}

/// A TOML error on one line: `line L, column C: message`.
fn one_line(text: &str, e: &toml::de::Error) -> String {
    let message = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(span) => {
            let before = &text[..span.start.min(text.len())];
            let line = before.matches('\n').count() + 1;
            let column = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

impl GraphConfig {
    /// Reads and validates `path`; relative paths inside are resolved against its folder.
    pub fn load(path: &Path) -> Result<GraphConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_toml_str(&text, path)
    }

    /// Parses and validates `text` as the graph file at `path`: errors name `path`, and relative
    /// paths inside are resolved against its folder (the file itself is not read).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<GraphConfig, ConfigError> {
        let mut config: GraphConfig = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            detail: one_line(text, &e),
        })?;
        // Absolute, so that a configuration saved elsewhere (a replay's) still finds its files.
        let parent = path.parent().unwrap_or(Path::new("."));
        let base = std::path::absolute(parent).unwrap_or_else(|_| parent.to_path_buf());
        let base = base.as_path();
        if let CameraSection::Recording { path: p } = &mut config.camera {
            *p = base.join(&*p);
        }
        if let Some(RobotSection::Recording { path: p }) = &mut config.robot {
            *p = base.join(&*p);
        }
        if let Some(r) = &mut config.record {
            r.path = base.join(&r.path);
        }
        if let PerceptionSection::Onnx { models, .. } = &mut config.perception {
            *models = base.join(&*models);
        }
        if Config::named(&config.method.config).is_none() {
            config.method.config = base.join(&config.method.config).display().to_string();
        }
        config.validate(path)?;
        Ok(config)
    }

    /// Writes the configuration as TOML.
    pub fn save(&self, path: &Path) -> Result<(), ConfigError> {
        let text = toml::to_string_pretty(self).map_err(|e| ConfigError::Parse {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        std::fs::write(path, text).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })
    }

    fn validate(&self, path: &Path) -> Result<(), ConfigError> {
        let invalid = |field: &'static str, reason: String| ConfigError::Invalid {
            path: path.to_path_buf(),
            field,
            reason,
        };
        let p = &self.graph.prefix;
        if p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_') {
            return Err(invalid(
                "graph.prefix",
                format!("`{p}` must be non-empty letters, digits and `_`"),
            ));
        }
        if self.graph.wake_spin_us > MAX_WAKE_SPIN_US {
            return Err(invalid(
                "graph.wake_spin_us",
                format!(
                    "is {}: must be 0 to {MAX_WAKE_SPIN_US} µs (a tenth of a wake-up tick; 0 blocks at once)",
                    self.graph.wake_spin_us
                ),
            ));
        }
        if self.graph.wake_announced_spin_us > MAX_WAKE_SPIN_US {
            return Err(invalid(
                "graph.wake_announced_spin_us",
                format!(
                    "is {}: must be 0 to {MAX_WAKE_SPIN_US} µs (a tenth of a wake-up tick; 0: no polling window)",
                    self.graph.wake_announced_spin_us
                ),
            ));
        }
        let r = &self.rt_loop;
        if !(r
            .second_view
            .translation
            .iter()
            .chain(&r.second_view.rotation_xyzw))
        .all(|v| v.is_finite())
        {
            return Err(invalid("rt_loop.second_view", "is not finite".into()));
        }
        if !(0..3).all(|i| r.workspace_min[i] < r.workspace_max[i]) {
            return Err(invalid(
                "rt_loop.workspace_min",
                "must be below rt_loop.workspace_max on every axis".into(),
            ));
        }
        let d = &r.deadlines;
        for (field, v) in [
            ("rt_loop.deadlines.start_ms", d.start_ms),
            ("rt_loop.deadlines.capture_ms", d.capture_ms),
            ("rt_loop.deadlines.perceive_ms", d.perceive_ms),
            ("rt_loop.deadlines.optimise_ms", d.optimise_ms),
            ("rt_loop.deadlines.plan_ms", d.plan_ms),
            ("rt_loop.deadlines.move_ms", d.move_ms),
            ("rt_loop.deadlines.grasp_ms", d.grasp_ms),
            ("rt_loop.max_pose_age_ms", r.max_pose_age_ms),
        ] {
            if !(1..=MAX_DURATION_MS).contains(&v) {
                return Err(invalid(
                    field,
                    format!("is {v}: must be 1 to {MAX_DURATION_MS} ms (a day)"),
                ));
            }
        }
        if self
            .sim
            .as_ref()
            .is_some_and(|s| !(1..=8).contains(&s.image_divisor))
        {
            return Err(invalid("sim.image_divisor", "must be 1 to 8".into()));
        }
        if let Some((field, reason)) = self.ros.invalid() {
            return Err(invalid(field, reason));
        }
        if let Some(RobotSection::RosSim(ros_sim)) = &self.robot {
            if let Some((field, reason)) = ros_sim.invalid() {
                return Err(invalid(field, reason));
            }
            if !matches!(self.camera, CameraSection::Ros) {
                return Err(invalid(
                    "camera.source",
                    "must be `ros` with robot source `ros-sim` (the simulated HSR's camera is on ROS)".into(),
                ));
            }
        }
        let needs_sim = matches!(self.camera, CameraSection::Sim)
            || matches!(self.perception, PerceptionSection::Emulated)
            || matches!(
                self.robot,
                Some(RobotSection::Sim | RobotSection::RosSim(_))
            );
        if needs_sim && self.sim.is_none() {
            return Err(invalid(
                "sim",
                "is required by camera source `sim`, robot sources `sim` and `ros-sim` and perception backend `emulated`".into(),
            ));
        }
        Ok(())
    }

    /// The method configuration.
    pub fn method_config(&self) -> Result<Config, MethodError> {
        if let Some(c) = Config::named(&self.method.config) {
            return Ok(c);
        }
        let path = || self.method.config.clone();
        let text =
            std::fs::read_to_string(&self.method.config).map_err(|source| MethodError::Read {
                path: path(),
                source,
            })?;
        Config::from_toml_str(&text).map_err(|source| MethodError::Invalid {
            path: path(),
            source,
        })
    }

    /// The `[sim]` section, or an error naming who needed it.
    pub fn sim(&self, needed_by: &'static str) -> Result<&SimSection, MissingSim> {
        self.sim.as_ref().ok_or(MissingSim { needed_by })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A simulated run's configuration.
    pub(crate) fn sample() -> GraphConfig {
        GraphConfig {
            graph: GraphSection::new("dlograsp_test_1", 1),
            method: MethodSection {
                config: "default".into(),
            },
            rt_loop: RtLoopSection {
                second_view: WirePose {
                    translation: [0.3, 0.1, 0.9],
                    rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
                },
                workspace_min: [0.0, -0.6, 0.3],
                workspace_max: [1.1, 0.6, 1.35],
                max_pose_age_ms: 5_000,
                deadlines: Deadlines::simulator(),
                perception_retries: 1,
            },
            camera: CameraSection::Sim,
            perception: PerceptionSection::Emulated,
            robot: Some(RobotSection::Sim),
            sim: Some(SimSection {
                scene: "cable-black-s-curve-s1".into(),
                perception: "modelled".into(),
                robot: "hsr".into(),
                image_divisor: 1,
            }),
            record: Some(RecordSection {
                path: "recording.mcap".into(),
            }),
            ros: RosSection::default(),
        }
    }

    #[test]
    fn a_config_round_trips_and_resolves_paths() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("graph.toml");
        let config = sample();
        config.save(&path).unwrap();
        let back = GraphConfig::load(&path).unwrap();
        assert_eq!(
            back.record.as_ref().unwrap().path,
            dir.path().join("recording.mcap")
        );
        assert_eq!(back.rt_loop, config.rt_loop);
        assert_eq!(back.method_config().unwrap(), Config::default_config());
        // The model manifest is found beside the graph file.
        let mut config = sample();
        config.perception = PerceptionSection::Onnx {
            models: "models/models.toml".into(),
            prompt: "white bent string.".into(),
            strategy: SegmentationStrategy::EveryFrame,
        };
        config.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("backend = \"onnx\""), "{text}");
        match GraphConfig::load(&path).unwrap().perception {
            PerceptionSection::Onnx {
                models,
                prompt,
                strategy,
            } => {
                assert_eq!(models, dir.path().join("models/models.toml"));
                assert_eq!(prompt, "white bent string.");
                assert_eq!(strategy, SegmentationStrategy::EveryFrame);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_simulated_hsr_on_ros_reads_back_and_needs_the_ros_camera() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("graph.toml");
        let mut config = sample();
        config.camera = CameraSection::Ros;
        config.robot = Some(RobotSection::RosSim(RosSimSection {
            camera_hz: 10.0,
            ..Default::default()
        }));
        config.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("source = \"ros-sim\""), "{text}");
        assert_eq!(GraphConfig::load(&path).unwrap().robot, config.robot);
        // Keys left out are the defaults; unknown keys and bad values are named.
        let text = text.replace("camera_hz = 10.0\n", "");
        std::fs::write(&path, &text).unwrap();
        assert_eq!(
            GraphConfig::load(&path).unwrap().robot,
            Some(RobotSection::RosSim(RosSimSection::default()))
        );
        std::fs::write(&path, text.replace("speed_m_s = 0.3", "speed_m_s = -1.0")).unwrap();
        let e = GraphConfig::load(&path).unwrap_err().to_string();
        assert!(e.contains("robot.speed_m_s"), "{e}");
        std::fs::write(&path, text.replace("speed_m_s", "sped_m_s")).unwrap();
        let e = GraphConfig::load(&path).unwrap_err().to_string();
        assert!(e.contains("sped_m_s"), "{e}");
        config.camera = CameraSection::Sim;
        config.save(&path).unwrap();
        let e = GraphConfig::load(&path).unwrap_err().to_string();
        assert!(e.contains("camera.source"), "{e}");
    }

    #[test]
    fn bad_values_name_the_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("graph.toml");
        let mut config = sample();
        config.rt_loop.deadlines.perceive_ms = 0;
        config.save(&path).unwrap();
        let e = GraphConfig::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("graph.toml") && e.contains("rt_loop.deadlines.perceive_ms"),
            "{e}"
        );
        let mut config = sample();
        config.graph.prefix = "a/b".into();
        config.save(&path).unwrap();
        let e = GraphConfig::load(&path).unwrap_err().to_string();
        assert!(e.contains("graph.prefix"), "{e}");
        let mut config = sample();
        config.sim = None;
        config.save(&path).unwrap();
        assert!(GraphConfig::load(&path)
            .unwrap_err()
            .to_string()
            .contains("`sim`"));
        std::fs::write(&path, "[graph]\nprefix = \"x\"\nbogus = 1\n").unwrap();
        let e = GraphConfig::load(&path).unwrap_err().to_string();
        assert!(e.contains("bogus"), "{e}");
    }

    #[test]
    fn the_wake_spin_defaults_round_trips_and_is_bounded() {
        let path = Path::new("/run/graph.toml");
        let config = sample();
        let text = toml::to_string_pretty(&config).unwrap();
        // The default is not written, so saved files (and recordings' copies) stay as they were.
        assert!(!text.contains("wake_spin_us"), "{text}");
        let back = GraphConfig::from_toml_str(&text, path).unwrap();
        assert_eq!(back.graph.wake_spin_us, DEFAULT_WAKE_SPIN_US);
        assert_eq!(back.graph.wake_spin(), dlo_ipc::wake::DEFAULT_SPIN);
        for us in [0, 200, MAX_WAKE_SPIN_US] {
            let mut config = sample();
            config.graph.wake_spin_us = us;
            let text = toml::to_string_pretty(&config).unwrap();
            let back = GraphConfig::from_toml_str(&text, path).unwrap();
            assert_eq!(back.graph.wake_spin(), Duration::from_micros(us));
        }
        let mut config = sample();
        config.graph.wake_spin_us = MAX_WAKE_SPIN_US + 1;
        let text = toml::to_string_pretty(&config).unwrap();
        let e = GraphConfig::from_toml_str(&text, path)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "/run/graph.toml: `graph.wake_spin_us` is 1001: must be 0 to 1000 µs (a tenth of a wake-up tick; 0 blocks at once)"
        );
        let e = GraphConfig::from_toml_str(
            &text.replace("wake_spin_us = 1001", "wake_spin_us = -5"),
            path,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("wake_spin_us") || e.contains("-5"), "{e}");
    }

    #[test]
    fn the_announced_spin_defaults_round_trips_reaches_the_node_and_is_bounded() {
        let path = Path::new("/run/graph.toml");
        let text = toml::to_string_pretty(&sample()).unwrap();
        assert!(!text.contains("wake_announced_spin_us"), "{text}");
        let back = GraphConfig::from_toml_str(&text, path).unwrap();
        assert_eq!(
            back.graph.wake_announced_spin(),
            dlo_ipc::wake::DEFAULT_ANNOUNCED_SPIN
        );
        let mut config = sample();
        config.graph.prefix = format!("dlo_cfg_announce_{}_", std::process::id());
        config.graph.wake_announced_spin_us = 250;
        let text = toml::to_string_pretty(&config).unwrap();
        let back = GraphConfig::from_toml_str(&text, path).unwrap();
        let node = back.graph.node("announce").unwrap();
        assert_eq!(node.wake_announced_spin(), Duration::from_micros(250));
        assert_eq!(node.wake_spin(), dlo_ipc::wake::DEFAULT_SPIN);
        drop(node);
        dlo_ipc::graph::cleanup(&config.graph.prefix).unwrap();
        config.graph.wake_announced_spin_us = MAX_WAKE_SPIN_US + 1;
        let text = toml::to_string_pretty(&config).unwrap();
        let e = GraphConfig::from_toml_str(&text, path)
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "/run/graph.toml: `graph.wake_announced_spin_us` is 1001: must be 0 to 1000 µs (a tenth of a wake-up tick; 0: no polling window)"
        );
    }

    #[test]
    fn durations_beyond_a_day_are_refused_before_they_overflow_as_nanoseconds() {
        // The fuzzer's find: accepted, then `max_tf_age_ms as i64 * 1_000_000` in the
        // ros-adapter overflowed (a panic in debug builds, a wrapped negative age in release).
        let mut config = sample();
        config.ros.max_tf_age_ms = 10_000_000_000_000;
        let text = toml::to_string_pretty(&config).unwrap();
        let e = GraphConfig::from_toml_str(&text, Path::new("/run/graph.toml"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "/run/graph.toml: `ros.max_tf_age_ms` is 10000000000000: must be 1 to 86400000 ms (a day)"
        );
        let mut config = sample();
        config.rt_loop.deadlines.move_ms = i64::MAX as u64;
        let text = toml::to_string_pretty(&config).unwrap();
        let e = GraphConfig::from_toml_str(&text, Path::new("g.toml")).unwrap_err();
        assert!(e.to_string().contains("rt_loop.deadlines.move_ms"), "{e}");
        let mut config = sample();
        config.rt_loop.deadlines.move_ms = MAX_DURATION_MS;
        let text = toml::to_string_pretty(&config).unwrap();
        assert!(GraphConfig::from_toml_str(&text, Path::new("g.toml")).is_ok());
    }
}
