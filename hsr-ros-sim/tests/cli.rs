//! The `hsr-ros-sim` executable refuses bad invocations, and graphs it does not serve, with one
//! line naming what is wrong, before it joins any master. (An integration test here is also what
//! makes `cargo test --workspace` build the executable, which the graph tests of `dlograsp` start.)

// Helpers outside #[test] functions panic on set-up failures, as the tests do.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use dlo_graph::config::{
    CameraSection, Deadlines, GraphConfig, GraphSection, MethodSection, PerceptionSection,
    RobotSection, RosSection, RosSimSection, RtLoopSection, SimSection, WirePose,
};
use std::path::Path;
use std::process::Command;

const EXE: &str = env!("CARGO_BIN_EXE_hsr-ros-sim");

#[test]
fn usage_and_bad_graph_files_are_named() {
    dlo_graph::process::assert_refuses_bad_invocations(Path::new(EXE), "hsr-ros-sim");
}

/// A graph that asks for the simulated HSR on ROS, as `dlograsp run --ros` writes it.
fn ros_sim_graph() -> GraphConfig {
    GraphConfig {
        graph: GraphSection::new(
            format!("dlograsp_hsr_ros_sim_cli_{}", std::process::id()),
            1,
        ),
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
        camera: CameraSection::Ros,
        perception: PerceptionSection::Emulated,
        robot: Some(RobotSection::RosSim(RosSimSection::default())),
        sim: Some(SimSection {
            scene: "cable-black-wave-s1".into(),
            perception: "modelled".into(),
            robot: "hsr".into(),
            image_divisor: 4,
        }),
        record: None,
        ros: RosSection::default(),
    }
}

/// Runs the simulator on `config` with a master URI nothing listens on: a refusal must come
/// before the simulator tries to join it.
fn refusal(config: &GraphConfig) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("graph.toml");
    config.save(&path).unwrap();
    let out = Command::new(EXE)
        .arg("--graph")
        .arg(&path)
        .env("ROS_MASTER_URI", "http://127.0.0.1:9/")
        .output()
        .expect("hsr-ros-sim runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_graph_whose_robot_is_another_is_refused() {
    let mut config = ros_sim_graph();
    config.robot = Some(RobotSection::Sim);
    config.camera = CameraSection::Sim;
    let (code, err) = refusal(&config);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.starts_with("hsr-ros-sim: "), "{err}");
    assert!(err.contains("source = \"ros-sim\""), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[test]
fn an_unknown_scene_is_named() {
    let mut config = ros_sim_graph();
    config.sim.as_mut().unwrap().scene = "no-such-scene".into();
    let (code, err) = refusal(&config);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("no-such-scene"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
