//! The `perception-worker` executable refuses bad invocations with one line naming what is
//! wrong, and a graph that asks for the simulator's emulation with one line naming the process
//! that serves it.
#![allow(clippy::unwrap_used)]

const EXE: &str = env!("CARGO_BIN_EXE_perception-worker");

#[test]
fn usage_and_bad_graph_files_are_named() {
    dlo_graph::process::assert_refuses_bad_invocations(
        std::path::Path::new(EXE),
        "perception-worker",
    );
}

/// A valid graph file of a simulated run.
const SIMULATED: &str = r#"
[graph]
prefix = "dlot_perception_worker_cli"

[method]
config = "default"

[rt_loop]
workspace_min = [0.0, -0.6, 0.3]
workspace_max = [1.1, 0.6, 1.35]
max_pose_age_ms = 5000

[rt_loop.second_view]
translation = [0.3, 0.1, 0.9]
rotation_xyzw = [1.0, 0.0, 0.0, 0.0]

[rt_loop.deadlines]
start_ms = 1000
capture_ms = 1000
perceive_ms = 1000
optimise_ms = 1000
plan_ms = 1000
move_ms = 1000
grasp_ms = 1000

[camera]
source = "sim"

[perception]
backend = "emulated"

[robot]
source = "sim"

[sim]
scene = "cable-black-s-curve-s1"
perception = "modelled"
robot = "hsr"
"#;

#[test]
fn the_emulated_backend_is_refused_naming_sim_perception() {
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("graph.toml");
    std::fs::write(&graph, SIMULATED).unwrap();
    let out = std::process::Command::new(EXE)
        .arg("--graph")
        .arg(&graph)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.starts_with("perception-worker: perception backend `emulated`")
            && err.contains("sim-perception"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(out.stdout.is_empty(), "it never became ready");
}
