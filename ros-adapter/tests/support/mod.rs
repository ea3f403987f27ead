//! What the ros-adapter's tests share: the ROS side (`ros.rs`: a real `roscore`, processes,
//! rospy), the robot side (`ros/fake_hsr.py`), the adapter, and the graph's side of the shared
//! memory.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod ros;
pub use ros::*;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dlo_ipc::{monotonic_ns, GraphNode, Notify};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::ipc;
use shm_schema::services::{self, CAMERA_FRAMES, MOTION_COMMANDS, ROBOT_STATE, SPLINE_STATES};
use shm_schema::{FrameHeader, MotionCommand, MotionKind, Pose7, RobotState, SplineState};

impl Master {
    /// The robot side, once it is ready.
    pub fn fake_hsr(&self) -> Proc {
        self.fake_hsr_with(&[])
    }

    /// The robot side with `fake_hsr.py`'s options, once it is ready.
    pub fn fake_hsr_with(&self, options: &[&str]) -> Proc {
        let script = script("fake_hsr.py");
        let mut args = vec![script.to_str().unwrap()];
        args.extend_from_slice(options);
        let hsr = self.spawn("fake_hsr", PYTHON, &args);
        hsr.line(|l| l.contains("ready"));
        hsr
    }

    /// Writes the graph file of a run on `prefix` with camera and robot from ROS, the method
    /// `thesis` (a grasp goes to the planned pose and closes: no guarded descent).
    pub fn graph_file(&self, prefix: &str, ros: &str) -> PathBuf {
        self.graph_file_with(prefix, ros, "thesis")
    }

    /// [`Master::graph_file`] with the method `method` (`default`: guarded grasps).
    pub fn graph_file_with(&self, prefix: &str, ros: &str, method: &str) -> PathBuf {
        let path = self.dir.path().join("graph.toml");
        let text = format!(
            r#"[graph]
prefix = "{prefix}"

[method]
config = "{method}"

[rt_loop]
workspace_min = [0.0, -0.6, 0.3]
workspace_max = [1.1, 0.6, 1.35]
max_pose_age_ms = 5000

[rt_loop.second_view]
translation = [0.3, 0.1, 0.9]
rotation_xyzw = [1.0, 0.0, 0.0, 0.0]

[rt_loop.deadlines]
start_ms = 20000
capture_ms = 10000
perceive_ms = 10000
optimise_ms = 20000
plan_ms = 1000
move_ms = 10000
grasp_ms = 10000

[camera]
source = "ros"

[perception]
backend = "emulated"

[robot]
source = "ros"

[sim]
scene = "cable-black-s-curve-s1"
perception = "modelled"
robot = "hsr"

[ros]
{ros}
"#
        );
        std::fs::write(&path, text).unwrap();
        path
    }

    /// The adapter on `graph`, once it announced its ports.
    pub fn adapter(&self, graph: &Path) -> Proc {
        let adapter = self.spawn(
            "ros-adapter",
            env!("CARGO_BIN_EXE_ros-adapter"),
            &["--graph", graph.to_str().unwrap()],
        );
        adapter.line(|l| l == "ready ros-adapter");
        adapter
    }
}

/// The graph's side: what the rt-loop and the optimiser would send and read.
pub struct Graph {
    pub prefix: String,
    ports: Option<Ports>,
    seq: u64,
}

struct Ports {
    commands: Publisher<ipc::Service, MotionCommand, ()>,
    splines: Publisher<ipc::Service, SplineState, ()>,
    states: Subscriber<ipc::Service, RobotState, ()>,
    frames: Subscriber<ipc::Service, [u8], FrameHeader>,
    commands_sent: Notify,
    splines_sent: Notify,
    // Last: the ports go before their node.
    _node: GraphNode,
}

impl Graph {
    pub fn new(test: &str) -> Graph {
        let prefix = format!("dlot_{}_{test}_", std::process::id());
        dlo_ipc::graph::cleanup(&prefix).unwrap();
        let node = GraphNode::new(&prefix, "test").unwrap();
        let n = &node.node;
        let ports = Ports {
            commands: services::open_or_create_motion_commands(n)
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap(),
            splines: services::open_or_create_spline_states(n)
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap(),
            states: services::open_or_create_robot_state(n)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap(),
            frames: services::open_or_create_camera_frames(n)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap(),
            commands_sent: Notify::new(&node, &MOTION_COMMANDS).unwrap(),
            splines_sent: Notify::new(&node, &SPLINE_STATES).unwrap(),
            _node: node,
        };
        Graph {
            prefix,
            ports: Some(ports),
            seq: 0,
        }
    }

    fn ports(&self) -> &Ports {
        self.ports.as_ref().unwrap()
    }

    /// The next robot state.
    pub fn state(&self) -> RobotState {
        let end = Instant::now() + PATIENCE;
        loop {
            if let Some(s) = self.ports().states.receive().unwrap() {
                return *s.payload();
            }
            assert!(
                Instant::now() < end,
                "no robot state on {}",
                ROBOT_STATE.name
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The next camera frame and its pixels.
    pub fn frame(&self) -> (FrameHeader, Vec<u8>) {
        let end = Instant::now() + PATIENCE;
        loop {
            if let Some(s) = self.ports().frames.receive().unwrap() {
                return (*s.user_header(), s.payload().to_vec());
            }
            assert!(Instant::now() < end, "no frame on {}", CAMERA_FRAMES.name);
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Whether a frame arrives within `wait`.
    pub fn frame_within(&self, wait: Duration) -> bool {
        let end = Instant::now() + wait;
        while Instant::now() < end {
            if self.ports().frames.receive().unwrap().is_some() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    /// Sends the next motion command (seq 1, 2, …) of `kind` to the palm pose
    /// (`translation`, pointing down); returns its seq.
    pub fn command(&mut self, kind: MotionKind, translation: [f64; 3]) -> u64 {
        self.seq += 1;
        let pose = Pose7 {
            translation,
            rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
        };
        let now = monotonic_ns();
        let command = MotionCommand::new(self.seq, now, kind, pose, now + 60_000_000_000);
        self.ports().commands.send_copy(command).unwrap();
        self.ports().commands_sent.notify();
        self.seq
    }

    pub fn spline(&self, state: SplineState) {
        self.ports().splines.send_copy(state).unwrap();
        self.ports().splines_sent.notify();
    }
}

impl Drop for Graph {
    /// The ports and the node first, then everything of the prefix (the adapter, declared
    /// after the graph in every test, has ended by now).
    fn drop(&mut self) {
        drop(self.ports.take());
        let _ = dlo_ipc::graph::cleanup(&self.prefix);
    }
}
