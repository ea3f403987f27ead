//! The ros-adapter against a real `roscore`, with the HSR's topics served by a rospy node
//! (`tests/ros/fake_hsr.py`), checked with real ROS tools (`rostopic echo`, rospy) on the ROS
//! side and real iceoryx2 ports on the graph's side. Each test has a master and a prefix of its
//! own, so they run in parallel.

mod support;

use std::f64::consts::FRAC_1_SQRT_2;
use std::time::Duration;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde_json::Value;
use shm_schema::{ImageEncoding, MotionKind, RobotFault, SplineState};
use support::{script, Graph, Master, PYTHON};

/// The fake HSR's palm at the start and the camera's mounting (tests/ros/fake_hsr.py; its
/// quaternion there is the same double as `FRAC_1_SQRT_2`).
const START: ([f64; 3], [f64; 4]) = ([0.4, 0.0, 0.9], [1.0, 0.0, 0.0, 0.0]);
const MOUNT: ([f64; 3], [f64; 4]) = ([0.0, 0.03, 0.05], [0.0, 0.0, FRAC_1_SQRT_2, FRAC_1_SQRT_2]);
const DOWN: [f64; 4] = [1.0, 0.0, 0.0, 0.0];

fn iso((t, q): ([f64; 3], [f64; 4])) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::new_normalize(Quaternion::new(q[3], q[0], q[1], q[2])),
    )
}

fn assert_pose(got: &shm_schema::Pose7, want: &Isometry3<f64>) {
    let got_iso = iso((got.translation, got.rotation_xyzw));
    assert!(
        (got_iso.translation.vector - want.translation.vector).norm() < 1e-9
            && got_iso.rotation.angle_to(&want.rotation) < 1e-9,
        "{got:?} is not {want}"
    );
}

/// The RGB8 bytes of the fake camera's bgr8 image (byte i of it is 7 i mod 251).
fn expected_pixels() -> Vec<u8> {
    let bgr = |i: usize| ((7 * i) % 251) as u8;
    (0..64 * 48 * 3)
        .map(|i| bgr(i - i % 3 + (2 - i % 3)))
        .collect()
}

fn goals(hsr: &support::Proc, wait: Duration) -> Vec<Value> {
    hsr.lines_within(wait)
        .iter()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter_map(|v| v.get("goal").cloned())
        .collect()
}

#[test]
fn frames_and_states_enter_the_graph_and_a_move_goes_out_as_a_hand_goal() {
    let master = Master::start();
    let hsr = master.fake_hsr();
    let mut graph = Graph::new("move");
    let adapter = master.adapter(&master.graph_file(&graph.prefix, ""));

    // The first state and view: the palm and camera from TF at the image stamp (the raw
    // wrench at rest is beyond the contact limit: only its change counts).
    let state = graph.state();
    assert_eq!((state.last_done_seq, state.fault), (0, 0));
    assert!(!state.is_gripper_closed() && !state.is_moving());
    assert_pose(&state.world_from_palm, &iso(START));
    let (header, pixels) = graph.frame();
    // Measured, not asserted: from the capture instant to the frame in the graph (ROS
    // transport, TF lookup, the copy into shared memory, the adapter's 5 ms poll).
    let latency_ms = dlo_ipc::monotonic_ns().saturating_sub(header.stamp_ns) as f64 / 1e6;
    eprintln!("frame 0: capture to graph {latency_ms:.1} ms");
    assert_eq!(header.frame_id, 0);
    assert_eq!((header.width, header.height), (64, 48));
    assert_eq!(header.encoding(), Ok(ImageEncoding::Rgb8));
    assert_pose(&header.world_from_camera, &(iso(START) * iso(MOUNT)));
    let c = header.camera;
    assert_eq!(
        (c.width, c.height, c.fx, c.fy, c.cx, c.cy),
        (64, 48, 50.0, 51.0, 31.5, 23.5)
    );
    assert_eq!(c.distortion, [0.01, -0.02, 0.001, 0.002, 0.003]);
    assert_eq!(pixels, expected_pixels(), "bgr8 becomes RGB8");

    // A move: one hand goal of hand_palm_link in map, exactly the command's pose.
    let target = [0.5, 0.05, 0.8];
    let seq = graph.command(MotionKind::Move, target);
    let goal = hsr.line(|l| l.contains("\"goal\""));
    let goal: Value = serde_json::from_str::<Value>(&goal).unwrap()["goal"].clone();
    assert_eq!(goal["frame"], "map");
    assert_eq!(goal["t"], serde_json::json!(target));
    assert_eq!(goal["q"], serde_json::json!(DOWN));
    // Reached: the state names the command, the palm is where TF says, a new view follows.
    let state = graph.state();
    assert_eq!((state.last_done_seq, state.fault), (seq, 0));
    let at_target = iso((target, DOWN));
    assert_pose(&state.world_from_palm, &at_target);
    let (header, _) = graph.frame();
    let latency_ms = dlo_ipc::monotonic_ns().saturating_sub(header.stamp_ns) as f64 / 1e6;
    eprintln!("frame 1: capture to graph {latency_ms:.1} ms");
    assert_eq!(header.frame_id, 1);
    assert_pose(&header.world_from_camera, &(at_target * iso(MOUNT)));

    // RViz: the camera pose of both views, in order, each the one of its frame (TF at the
    // image stamp).
    let views = [iso(START) * iso(MOUNT), at_target * iso(MOUNT)];
    let poses = loop {
        let poses = master.echo_json("/dlograsp/view_poses", "geometry_msgs/PoseArray");
        if poses["poses"].as_array().map_or(0, Vec::len) >= 2 {
            break poses;
        }
    };
    assert_eq!(poses["header"]["frame_id"], "map");
    let poses = poses["poses"].as_array().unwrap();
    assert_eq!(poses.len(), 2, "{poses:?}");
    for (pose, want) in poses.iter().zip(&views) {
        let (p, q) = (&pose["position"], &pose["orientation"]);
        let f = |v: &Value, k: &str| v[k].as_f64().unwrap();
        let got = shm_schema::Pose7 {
            translation: [f(p, "x"), f(p, "y"), f(p, "z")],
            rotation_xyzw: [f(q, "x"), f(q, "y"), f(q, "z"), f(q, "w")],
        };
        assert_pose(&got, want);
    }

    // A grasp: the goal, then the gripper closes; the state says so and no view follows.
    let seq = graph.command(MotionKind::Grasp, [0.5, 0.05, 0.7]);
    hsr.line(|l| l.contains("\"goal\""));
    let gripper = hsr.line(|l| l.contains("\"gripper\""));
    assert_eq!(gripper, r#"{"gripper": {"close": true}}"#);
    let state = graph.state();
    assert_eq!((state.last_done_seq, state.fault), (seq, 0));
    assert!(state.is_gripper_closed());
    assert!(!graph.frame_within(Duration::from_millis(500)));

    // The status, as rostopic shows it.
    let status = master.rostopic_echo("/dlograsp/status");
    assert!(
        status.contains("name: \"dlograsp/ros-adapter\""),
        "{status}"
    );
    assert!(status.contains("level: 0"), "{status}");
    // The joint states' gripper opening, closed on the cable.
    let opening = status
        .lines()
        .skip_while(|l| !l.contains("\"gripper_opening_rad\""))
        .nth(1);
    assert_eq!(
        opening.map(str::trim),
        Some("value: \"-0.0500\""),
        "{status}"
    );
    // The exit line: a latency recorded for each frame and each goal.
    let (code, lines) = adapter.stop_with_lines();
    assert_eq!(code, Some(0), "{}", master.log("ros-adapter"));
    let exit = lines
        .iter()
        .find(|l| l.starts_with("ros-adapter: exit: "))
        .unwrap();
    // Measured, not asserted.
    eprintln!("{exit}");
    assert!(
        exit.starts_with("ros-adapter: exit: 2 frames, 2 goals; image to frame: 2 cycles, p50 "),
        "{exit}"
    );
    assert!(exit.contains("; command to goal: 2 cycles, p50 "), "{exit}");
}

#[test]
fn the_spline_and_the_grasp_go_to_rviz() {
    let master = Master::start();
    let _hsr = master.fake_hsr();
    let graph = Graph::new("rviz");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    let control: Vec<[f64; 3]> = (0..6).map(|i| [0.4 + 0.05 * i as f64, 0.1, 0.45]).collect();
    let knots = [0.0, 0.0, 0.0, 0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0, 1.0, 1.0, 1.0];
    let mut state = SplineState::from_parts(&knots, &control).unwrap();
    let mut palm = shm_schema::Pose7::IDENTITY;
    palm.translation = [0.52, 0.1, 0.53];
    palm.rotation_xyzw = DOWN;
    state.grasp = shm_schema::GraspState::new([0.52, 0.1, 0.45], 0.0, palm, palm);
    graph.spline(state);

    let markers = master.echo_json("/dlograsp/markers", "visualization_msgs/MarkerArray");
    let line = &markers["markers"][0];
    assert_eq!(line["ns"], "spline");
    assert_eq!(line["type"], 4, "LINE_STRIP");
    assert_eq!(line["header"]["frame_id"], "map");
    let points = line["points"].as_array().unwrap();
    assert_eq!(points.len(), 100);
    // A clamped spline runs from its first to its last control point.
    let xyz = |p: &Value| {
        [
            p["x"].as_f64().unwrap(),
            p["y"].as_f64().unwrap(),
            p["z"].as_f64().unwrap(),
        ]
    };
    for (got, want) in [
        (xyz(&points[0]), control[0]),
        (xyz(&points[99]), control[5]),
    ] {
        assert!(
            (0..3).all(|i| (got[i] - want[i]).abs() < 1e-9),
            "{got:?} {want:?}"
        );
    }
    let dots = &markers["markers"][1];
    assert_eq!(
        (dots["ns"].as_str(), dots["type"].as_i64()),
        (Some("control_points"), Some(7))
    );
    assert_eq!(dots["points"].as_array().unwrap().len(), 6);

    let grasp = master.rostopic_echo("/dlograsp/grasp_pose");
    assert!(grasp.contains("frame_id: \"map\""), "{grasp}");
    assert!(
        grasp.contains("x: 0.52") && grasp.contains("z: 0.53"),
        "{grasp}"
    );
}

/// Waits for the state that carries a fault and returns it with the status shown by rostopic.
fn fault_and_status(graph: &Graph, master: &Master) -> (u32, String) {
    let fault = loop {
        let s = graph.state();
        if s.fault != 0 {
            break s.fault;
        }
    };
    (fault, master.rostopic_echo("/dlograsp/status"))
}

#[test]
fn a_goal_outside_the_workspace_is_refused_and_never_published() {
    let master = Master::start();
    let hsr = master.fake_hsr();
    let mut graph = Graph::new("refuse");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    graph.state();
    graph.frame();
    graph.command(MotionKind::Move, [0.5, 0.0, 0.1]);
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::OutsideWorkspace.as_u32());
    assert!(status.contains("level: 2"), "{status}");
    assert!(
        status.contains(
            "safe state: command 1: target (0.500, 0.000, 0.100) m is outside the workspace"
        ),
        "{status}"
    );
    // Latched: a valid command now is answered with the fault, and no goal ever reached ROS.
    graph.command(MotionKind::Move, [0.45, 0.0, 0.85]);
    assert_eq!(graph.state().fault, RobotFault::OutsideWorkspace.as_u32());
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
}

#[test]
fn a_goal_beyond_the_step_limit_is_refused() {
    let master = Master::start();
    let hsr = master.fake_hsr();
    let mut graph = Graph::new("step");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, "max_step_m = 0.1"));
    graph.state();
    graph.command(MotionKind::Move, [0.4, 0.0, 0.7]);
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::StepTooLarge.as_u32());
    assert!(
        status.contains("a step of 0.200 m exceeds the limit of 0.100 m"),
        "{status}"
    );
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
}

#[test]
fn a_silent_camera_ends_in_the_safe_state() {
    let master = Master::start();
    let mut hsr = master.fake_hsr();
    let mut graph = Graph::new("silent");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, "camera_timeout_ms = 1000"));
    graph.state();
    graph.frame();
    hsr.say("stop_camera");
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::CameraSilent.as_u32());
    assert!(
        status.contains("camera silent: no usable image on /hsrb/hand_camera/image_raw"),
        "{status}"
    );
    graph.command(MotionKind::Move, [0.45, 0.0, 0.85]);
    assert_eq!(graph.state().fault, RobotFault::CameraSilent.as_u32());
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
}

#[test]
fn the_run_stop_ends_in_the_safe_state() {
    let master = Master::start();
    let hsr = master.fake_hsr();
    let mut graph = Graph::new("runstop");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    graph.state();
    let out = master
        .command("rostopic")
        .args([
            "pub",
            "-1",
            "/hsrb/runstop_button",
            "std_msgs/Bool",
            "data: true",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::RunStop.as_u32());
    assert!(
        status.contains("safe state: run-stop pressed (/hsrb/runstop_button)"),
        "{status}"
    );
    graph.command(MotionKind::Move, [0.45, 0.0, 0.85]);
    assert_eq!(graph.state().fault, RobotFault::RunStop.as_u32());
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
}

#[test]
fn stale_tf_after_a_move_ends_in_the_safe_state() {
    let master = Master::start();
    let mut hsr = master.fake_hsr();
    let mut graph = Graph::new("staletf");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, "tf_wait_ms = 300"));
    graph.state();
    graph.frame();
    hsr.say("stop_tf");
    hsr.line(|l| l.contains("stop_tf"));
    graph.command(MotionKind::Move, [0.45, 0.0, 0.85]);
    hsr.line(|l| l.contains("\"goal\""));
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::StaleTf.as_u32());
    assert!(status.contains("stale TF at the image stamp"), "{status}");
    assert!(status.contains("no extrapolation"), "{status}");
}

#[test]
fn a_lost_master_ends_in_the_safe_state() {
    let mut master = Master::start();
    let hsr = master.fake_hsr();
    let mut graph = Graph::new("master");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    graph.state();
    master.stop_core();
    let fault = loop {
        let s = graph.state();
        if s.fault != 0 {
            break s.fault;
        }
    };
    assert_eq!(fault, RobotFault::MasterLost.as_u32());
    graph.command(MotionKind::Move, [0.45, 0.0, 0.85]);
    assert_eq!(graph.state().fault, RobotFault::MasterLost.as_u32());
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
    assert!(master
        .log("ros-adapter")
        .contains("safe state (ROS master lost): ROS master lost"));
}

#[test]
fn a_contact_force_during_a_goal_ends_in_the_safe_state() {
    let master = Master::start();
    let mut hsr = master.fake_hsr();
    let mut graph = Graph::new("contact");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    graph.state();
    graph.frame();
    hsr.say("contact_on_goal 30");
    hsr.line(|l| l.contains("contact_on_goal"));
    graph.command(MotionKind::Move, [0.45, 0.0, 0.8]);
    hsr.line(|l| l.contains("\"goal\""));
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::ContactForce.as_u32());
    assert!(status.contains("level: 2"), "{status}");
    // (rostopic wraps the long message.)
    assert!(
        status.contains(
            "safe state: contact force 30.0 N on /hsrb/wrist_wrench/raw during the hand goal of"
        ),
        "{status}"
    );
    assert!(
        status.contains("command 1 exceeds the limit of 20.0 N"),
        "{status}"
    );
    // Latched: the next command is answered with the fault and no goal reaches ROS.
    graph.command(MotionKind::Move, [0.4, 0.0, 0.85]);
    assert_eq!(graph.state().fault, RobotFault::ContactForce.as_u32());
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
}

#[test]
fn silent_joint_states_end_in_the_safe_state() {
    let master = Master::start();
    let mut hsr = master.fake_hsr();
    let mut graph = Graph::new("joints");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    graph.state();
    graph.frame();
    hsr.say("stop_joints");
    let (fault, status) = fault_and_status(&graph, &master);
    assert_eq!(fault, RobotFault::RobotSilent.as_u32());
    assert!(
        status.contains("safe state: joint states silent: no usable message on /hsrb/joint_states"),
        "{status}"
    );
    graph.command(MotionKind::Move, [0.45, 0.0, 0.85]);
    assert_eq!(graph.state().fault, RobotFault::RobotSilent.as_u32());
    assert_eq!(goals(&hsr, Duration::from_secs(1)), Vec::<Value>::new());
}

#[test]
fn a_guarded_grasp_steps_down_through_ros_until_the_wrist_feels_the_table() {
    // `default`'s grasp: to 40 mm above the plan, down in 3 mm hand goals, the wrench read at
    // rest after each; the table (fingertips' z 0.610) felt, the palm goes to `press_m` (1 mm)
    // into it and the gripper closes.
    let master = Master::start();
    let mut hsr = master.fake_hsr();
    let mut graph = Graph::new("guarded");
    let _adapter = master.adapter(&master.graph_file_with(&graph.prefix, "", "default"));
    graph.state();
    graph.frame();
    hsr.say("table_at 0.610");
    hsr.line(|l| l.contains("table_at"));
    // Planned with the fingertips at 0.620 (10 mm above the table): the palm at 0.703.
    let seq = graph.command(MotionKind::Grasp, [0.5, 0.05, 0.703]);
    let mut zs = Vec::new();
    loop {
        let line = hsr.line(|l| l.contains("\"goal\"") || l.contains("\"gripper\""));
        if line.contains("\"gripper\"") {
            assert_eq!(line, r#"{"gripper": {"close": true}}"#);
            break;
        }
        let v: Value = serde_json::from_str(&line).unwrap();
        let t = &v["goal"]["t"];
        assert!((t[0].as_f64().unwrap() - 0.5).abs() < 1e-9, "{line}");
        assert!((t[1].as_f64().unwrap() - 0.05).abs() < 1e-9, "{line}");
        zs.push(t[2].as_f64().unwrap());
    }
    assert!(
        (zs[0] - 0.743).abs() < 1e-9,
        "the start 40 mm above: {zs:?}"
    );
    for w in zs[..zs.len() - 1].windows(2) {
        assert!((w[0] - w[1] - 0.003).abs() < 1e-9, "3 mm steps: {zs:?}");
    }
    // The closing height: the fingertips 1 mm into the table, read from the force of the
    // deepest step (within the wrench's float rounding).
    let close_tips = zs.last().unwrap() - 0.083;
    assert!((close_tips - 0.609).abs() < 1e-6, "{zs:?}");
    let state = graph.state();
    if (state.last_done_seq, state.fault) != (seq, 0) {
        // Which fault, in the adapter's words (a load-dependent failure once, not reproduced).
        let status = master.rostopic_echo("/dlograsp/status");
        panic!(
            "state after the grasp: done {} fault {} (want {seq}, 0); {status}",
            state.last_done_seq, state.fault
        );
    }
    assert!(state.is_gripper_closed());
}

/// A hand goal waits for the node that carries it out, not for any listener of its topic: a
/// bystander (as `rostopic echo` or `rosbag record` would be) is connected first, the robot's
/// goal server later. Sent on the bystander's connection alone, the goal would miss the robot.
#[test]
fn a_goal_waits_for_the_goal_server_not_for_any_listener() {
    let master = Master::start();
    let mut hsr = master.fake_hsr_with(&["--late-goals"]);
    let echo = script("echo_json.py");
    let bystander = master.spawn(
        "bystander",
        PYTHON,
        &[
            "-u",
            echo.to_str().unwrap(),
            "/dlograsp/hand_goal",
            "geometry_msgs/PoseStamped",
        ],
    );
    let mut graph = Graph::new("late_server");
    let _adapter = master.adapter(&master.graph_file(&graph.prefix, ""));
    graph.state();
    graph.frame();
    // the bystander's connection to the adapter's goal topic has time to form
    std::thread::sleep(Duration::from_millis(1500));
    let target = [0.5, 0.05, 0.8];
    let seq = graph.command(MotionKind::Move, target);
    // held back: the goal server (the node publishing the goal results) is not connected yet
    assert_eq!(
        bystander.lines_within(Duration::from_secs(1)),
        Vec::<String>::new(),
        "the goal went out to the bystander alone"
    );
    hsr.say("serve_goals");
    let goal = hsr.line(|l| l.contains("\"goal\""));
    let goal: Value = serde_json::from_str::<Value>(&goal).unwrap()["goal"].clone();
    assert_eq!(goal["t"], serde_json::json!(target));
    let state = graph.state();
    assert_eq!((state.last_done_seq, state.fault), (seq, 0));
    // and the bystander saw the same goal
    let seen = bystander.line(|l| l.contains("position"));
    assert!(seen.contains("0.8"), "{seen}");
}
