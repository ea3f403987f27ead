//! The graph file (`graph.toml`), parsed by `dlo_graph::GraphConfig::from_toml_str` (what
//! `GraphConfig::load` does after reading the file), and what the processes derive from it.
//!
//! Input: the file's bytes. A file that parses:
//! * saved as TOML (`GraphConfig::save`'s text) parses again to the same value;
//! * gives every process settings without overflow: each duration in milliseconds is a
//!   nanosecond count too (the ros-adapter, the rt-loop and the simulated HSR compute in
//!   nanoseconds), and the ros-adapter's machine settings (`ros_adapter::node::settings`) are
//!   computed without a panic.
//!
//! A refused file names `graph.toml`.

use std::path::Path;

use dlo_graph::{GraphConfig, RobotSection};

use crate::assert_names;

/// Where the harness says the file is.
const PATH: &str = "/run/graph.toml";

/// The durations of `config` in milliseconds, by key.
pub fn durations_ms(config: &GraphConfig) -> Vec<(&'static str, u64)> {
    let d = &config.rt_loop.deadlines;
    let ros = &config.ros;
    let mut all = vec![
        ("rt_loop.deadlines.start_ms", d.start_ms),
        ("rt_loop.deadlines.capture_ms", d.capture_ms),
        ("rt_loop.deadlines.perceive_ms", d.perceive_ms),
        ("rt_loop.deadlines.optimise_ms", d.optimise_ms),
        ("rt_loop.deadlines.plan_ms", d.plan_ms),
        ("rt_loop.deadlines.move_ms", d.move_ms),
        ("rt_loop.deadlines.grasp_ms", d.grasp_ms),
        ("rt_loop.max_pose_age_ms", config.rt_loop.max_pose_age_ms),
        ("ros.max_tf_age_ms", ros.max_tf_age_ms),
        ("ros.tf_wait_ms", ros.tf_wait_ms),
        ("ros.camera_timeout_ms", ros.camera_timeout_ms),
        ("ros.joint_states_timeout_ms", ros.joint_states_timeout_ms),
        ("ros.wrench_timeout_ms", ros.wrench_timeout_ms),
    ];
    if let Some(RobotSection::RosSim(s)) = &config.robot {
        all.push(("robot.gripper_ms", s.gripper_ms));
    }
    all
}

/// One input.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let path = Path::new(PATH);
    let config = match GraphConfig::from_toml_str(text, path) {
        Ok(c) => c,
        Err(e) => {
            assert_names(&e, &["graph.toml"]);
            return;
        }
    };
    for (key, ms) in durations_ms(&config) {
        assert!(
            ms.checked_mul(1_000_000)
                .is_some_and(|ns| i64::try_from(ns).is_ok()),
            "`{key}` = {ms} ms was accepted, but it overflows as nanoseconds"
        );
    }
    let settings = ros_adapter::node::settings(&config);
    assert!(settings.max_tf_age_ns > 0);
    let saved = toml::to_string_pretty(&config).expect("a parsed graph file serialises");
    let again = GraphConfig::from_toml_str(&saved, path)
        .unwrap_or_else(|e| panic!("the saved file does not parse: {e}\n{saved}"));
    assert_eq!(again, config, "save and load changed the graph file");
}
