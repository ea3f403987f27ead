//! The whole graph through ROS 1: `dlograsp run --ros` against a real `roscore`, the simulated
//! HSR on the HSR's topics (`hsr-ros-sim`) and the ros-adapter as the graph's camera and robot,
//! watched by a rospy node (`dlograsp/tests/ros/observe.py`). Needs ROS 1 from Debian
//! (`tools/setup-ros.sh`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../ros-adapter/tests/support/ros.rs"]
mod ros;

use std::path::Path;
use std::sync::Mutex;
use std::time::Duration;

use dlo_recorder::Recording;
use ros::{script, Master, Proc, PYTHON};
use serde_json::Value;
use shm_schema::services::{CAMERA_FRAMES, MOTION_COMMANDS, SIM_CAMERA_TRUTH};
use shm_schema::{FrameHeader, MotionCommand, MotionKind, Pose7, SimTruth, TruthKind};

/// One graph at a time: the runs share the machine's two cores.
static ONE_RUN_AT_A_TIME: Mutex<()> = Mutex::new(());

/// A scene whose grasp succeeds at 160 × 120 (the gate refuses the s-curve's final estimate there).
const SCENE: &str = "cable-black-wave-s1";

/// hsr-ros-sim's run-stop button.
const PRESS_TOPIC: &str = "/hsr_ros_sim/press_runstop";

/// What the rospy observer watches.
const WATCHED: [(&str, &str); 6] = [
    ("/dlograsp/view_poses", "geometry_msgs/PoseArray"),
    ("/dlograsp/hand_goal", "geometry_msgs/PoseStamped"),
    ("/dlograsp/gripper", "std_msgs/Bool"),
    ("/dlograsp/markers", "visualization_msgs/MarkerArray"),
    ("/dlograsp/grasp_pose", "geometry_msgs/PoseStamped"),
    ("/dlograsp/status", "diagnostic_msgs/DiagnosticArray"),
];

fn roscore_or_fail() {
    let found = std::process::Command::new("roscore")
        .arg("--help")
        .output()
        .is_ok();
    assert!(
        found,
        "roscore not found: run tools/setup-ros.sh (ROS 1 from Debian) before the tests"
    );
}

/// The rospy observer; with `press_on_goal` it presses the run-stop when that goal arrives.
fn observe(master: &Master, press_on_goal: Option<usize>) -> Proc {
    let mut args = vec![script("observe.py").display().to_string()];
    if let Some(n) = press_on_goal {
        args.extend(["--press-on-goal".into(), n.to_string(), PRESS_TOPIC.into()]);
    }
    for (topic, kind) in WATCHED {
        args.extend([topic.to_string(), kind.to_string()]);
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let observer = master.spawn("observe", PYTHON, &args);
    observer.line(|l| l == "ready");
    observer
}

/// `dlograsp run` of the scene at 160 × 120 into `out`, through ROS with `--ros`.
fn dlograsp_run(master: &Master, out: &Path, through_ros: bool) -> Proc {
    let mut args = vec![
        "run",
        "--scene",
        SCENE,
        "--image-divisor",
        "4",
        // The simulator behind ROS images the palm where its own motion has it at the exposure,
        // without the calibrated profile's modelled image–pose skew (hsr_sim::skew), which
        // sim-robot applies: the two runs agree without it.
        "--robot",
        "hsr,skew=0",
        "--out",
        out.to_str().unwrap(),
    ];
    if through_ros {
        args.push("--ros");
    }
    let name = if through_ros {
        "dlograsp-ros"
    } else {
        "dlograsp-shm"
    };
    master.spawn(name, env!("CARGO_BIN_EXE_dlograsp"), &args)
}

/// The messages of `topic` among the observer's lines.
fn messages<'a>(lines: &'a [Value], topic: &'a str) -> impl Iterator<Item = &'a Value> + 'a {
    lines
        .iter()
        .filter(move |l| l["topic"] == topic)
        .map(|l| &l["msg"])
}

fn commands(recording: &Recording) -> Vec<MotionCommand> {
    recording
        .messages_on(MOTION_COMMANDS.name)
        .map(|m| m.decode().unwrap())
        .collect()
}

#[test]
fn an_episode_through_ros_moves_and_grasps_as_the_one_in_shared_memory() {
    let _one = ONE_RUN_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    roscore_or_fail();
    let master = Master::start();
    let observer = observe(&master, None);
    let dir = tempfile::tempdir().unwrap();
    let (ros_dir, shm_dir) = (dir.path().join("ros"), dir.path().join("shm"));

    let run = dlograsp_run(&master, &ros_dir, true);
    let code = run.wait();
    let log = master.log("dlograsp-ros");
    assert_eq!(code, Some(0), "{log}");
    assert!(
        log.contains(&format!("using the ROS master at {}", master.uri)),
        "{log}"
    );
    std::thread::sleep(Duration::from_millis(500));
    let seen: Vec<Value> = observer
        .stop_with_lines()
        .1
        .iter()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let shm = dlograsp_run(&master, &shm_dir, false);
    let shm_code = shm.wait();
    assert_eq!(shm_code, Some(0), "{}", master.log("dlograsp-shm"));

    // The same episode: the two views planned without an estimate at the same poses to TF's
    // rounding (1e-16 relative), the commands the same to what the optimiser makes of that
    // rounding (it amplifies it to tenths of a millimetre), the same verdict of the gripper.
    let ros_rec = Recording::open(&ros_dir.join("recording.mcap")).unwrap();
    let shm_rec = Recording::open(&shm_dir.join("recording.mcap")).unwrap();
    let poses = |rec: &Recording| -> Vec<Pose7> {
        rec.messages_on(CAMERA_FRAMES.name)
            .map(|m| m.decode_slice::<FrameHeader>().unwrap().0.world_from_camera)
            .collect()
    };
    let (ros_poses, shm_poses) = (poses(&ros_rec), poses(&shm_rec));
    assert_eq!(ros_poses.len(), shm_poses.len());
    for (k, (r, s)) in ros_poses.iter().zip(&shm_poses).enumerate().take(2) {
        let gap = r
            .translation
            .iter()
            .chain(&r.rotation_xyzw)
            .zip(s.translation.iter().chain(&s.rotation_xyzw))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(gap < 1e-12, "frame {k}: {r:?} vs {s:?}");
    }
    let (ros_cmds, shm_cmds) = (commands(&ros_rec), commands(&shm_rec));
    assert_eq!(ros_cmds.len(), shm_cmds.len());
    let gaps: Vec<f64> = ros_cmds
        .iter()
        .zip(&shm_cmds)
        .map(|(r, s)| {
            assert_eq!(r.kind(), s.kind());
            (0..3)
                .map(|i| {
                    (r.world_from_palm.translation[i] - s.world_from_palm.translation[i]).abs()
                })
                .fold(0.0, f64::max)
        })
        .collect();
    eprintln!("commands through ROS vs shared memory, m apart: {gaps:?}");
    assert!(gaps.iter().all(|g| *g < 5e-3), "{gaps:?}");
    assert_eq!(
        ros_cmds.last().unwrap().kind(),
        Ok(MotionKind::Grasp),
        "it grasped"
    );
    let ros_report = std::fs::read_to_string(ros_dir.join("report.md")).unwrap_or_default();
    let shm_report = std::fs::read_to_string(shm_dir.join("report.md")).unwrap_or_default();
    let verdict = |r: &str| {
        r.lines()
            .find(|l| l.starts_with("**Outcome:**"))
            .unwrap_or("(no outcome)")
            .to_string()
    };
    assert_eq!(
        verdict(&ros_report),
        verdict(&shm_report),
        "{ros_report}\n{shm_report}"
    );
    assert!(
        verdict(&ros_report).contains("grasp executed"),
        "{ros_report}"
    );

    // Every frame of the run through ROS found the true pose of its image.
    let truths: Vec<SimTruth> = ros_rec
        .messages_on(SIM_CAMERA_TRUTH.name)
        .map(|m| m.decode().unwrap())
        .collect();
    assert!(truths
        .iter()
        .all(|t| t.kind() == Ok(TruthKind::CameraImage)));

    // What ROS saw: each motion as a hand goal in map, its header naming the command; the
    // grasp (`default`'s, contact-guarded) as the goal 40 mm above it, 3 mm steps down until
    // the wrist feels the table, and the goal to the closing height; the gripper closed once;
    // the spline, its control points and the grasp pose for RViz.
    let goals: Vec<&Value> = messages(&seen, "/dlograsp/hand_goal").collect();
    let moving: Vec<&MotionCommand> = ros_cmds
        .iter()
        .filter(|c| c.kind() != Ok(MotionKind::Stop))
        .collect();
    let (grasp, moves) = moving.split_last().unwrap();
    let seq_of = |g: &Value| g["header"]["seq"].as_u64();
    let (grasp_goals, move_goals): (Vec<&Value>, Vec<&Value>) =
        goals.iter().partition(|g| seq_of(g) == Some(grasp.seq));
    // rospy connects to the adapter's goal topic a moment after the adapter advertises it,
    // and the adapter waits only for the robot's side: the first goal may go out before.
    assert!(move_goals.len() + 1 >= moves.len(), "{goals:?}");
    let moves = &moves[moves.len() - move_goals.len()..];
    let position = |g: &Value| {
        let p = &g["pose"]["position"];
        ["x", "y", "z"].map(|axis| p[axis].as_f64().unwrap())
    };
    for (goal, command) in move_goals.iter().zip(moves) {
        assert_eq!(goal["header"]["frame_id"], "map");
        assert_eq!(seq_of(goal), Some(command.seq));
        let (p, t) = (position(goal), command.world_from_palm.translation);
        assert!((0..3).all(|i| (p[i] - t[i]).abs() < 1e-12), "{goal}");
    }
    let planned = grasp.world_from_palm.translation;
    let zs: Vec<f64> = grasp_goals
        .iter()
        .map(|g| {
            let p = position(g);
            assert!((p[0] - planned[0]).abs() < 1e-12 && (p[1] - planned[1]).abs() < 1e-12);
            p[2]
        })
        .collect();
    assert!(zs.len() >= 3, "start, steps, closing height: {zs:?}");
    assert!((zs[0] - planned[2] - 0.04).abs() < 1e-9, "{zs:?}");
    for w in zs[..zs.len() - 1].windows(2) {
        assert!((w[0] - w[1] - 0.003).abs() < 1e-9, "3 mm steps: {zs:?}");
    }
    let grips: Vec<&Value> = messages(&seen, "/dlograsp/gripper").collect();
    assert_eq!(grips.len(), 1);
    assert_eq!(grips[0]["data"], true);
    let markers = messages(&seen, "/dlograsp/markers")
        .last()
        .expect("markers");
    let strip = markers["markers"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["ns"] == "spline")
        .expect("the spline marker");
    assert_eq!(strip["header"]["frame_id"], "map");
    assert_eq!(strip["points"].as_array().unwrap().len(), 100);
    assert!(messages(&seen, "/dlograsp/grasp_pose").next().is_some());
    // The views' camera poses, as the frames carried them.
    let views = messages(&seen, "/dlograsp/view_poses")
        .last()
        .expect("view poses");
    let views = views["poses"].as_array().unwrap();
    assert_eq!(views.len(), ros_poses.len());
    for (view, frame) in views.iter().zip(&ros_poses) {
        let p = &view["position"];
        for (axis, want) in ["x", "y", "z"].iter().zip(frame.translation) {
            assert!((p[axis].as_f64().unwrap() - want).abs() < 1e-9, "{view}");
        }
    }
    assert!(messages(&seen, "/dlograsp/status").next().is_some());
}

#[test]
fn the_run_stop_pressed_mid_episode_ends_it_in_the_safe_state_without_another_goal() {
    let _one = ONE_RUN_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    roscore_or_fail();
    let master = Master::start();
    let observer = observe(&master, Some(2));
    let dir = tempfile::tempdir().unwrap();
    let run = dlograsp_run(&master, &dir.path().join("ros"), true);
    let code = run.wait();
    let log = master.log("dlograsp-ros");
    // The rt-loop ends in the safe state (its exit 2, which `dlograsp run` reports as a run).
    assert_eq!(code, Some(0), "{log}");
    let report = std::fs::read_to_string(dir.path().join("ros/report.md")).unwrap();
    let outcome = report
        .lines()
        .find(|l| l.starts_with("**Outcome:**"))
        .unwrap();
    assert!(
        outcome.contains("safe stop") && outcome.contains("run-stop"),
        "{outcome}"
    );
    std::thread::sleep(Duration::from_millis(500));
    let lines = observer.stop_with_lines().1;
    let seen: Vec<Value> = lines
        .iter()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    assert_eq!(
        lines.iter().filter(|l| *l == "pressed").count(),
        1,
        "pressed during the second goal"
    );
    assert_eq!(
        messages(&seen, "/dlograsp/hand_goal").count(),
        2,
        "no goal after the press"
    );
    assert_eq!(messages(&seen, "/dlograsp/gripper").count(), 0);
}

#[test]
fn a_run_through_ros_starts_roscore_when_none_answers_and_stops_it_after() {
    roscore_or_fail();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let uri = format!("http://127.0.0.1:{port}");
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("roscore.log");
    let master = dlograsp::roscore::Master::ensure(&uri, &log).unwrap();
    assert!(master.started_here());
    let up = || std::net::TcpStream::connect(("127.0.0.1", port)).is_ok();
    assert!(up(), "the master answers");
    // A second run finds it and starts none.
    let again = dlograsp::roscore::Master::ensure(&uri, &log).unwrap();
    assert!(!again.started_here());
    drop(again);
    assert!(up(), "dropping a master it did not start leaves it");
    drop(master);
    assert!(!up(), "the started roscore is stopped with the run");
    // A master elsewhere is not started here.
    let e = dlograsp::roscore::Master::ensure("http://192.0.2.1:11311", &log)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("192.0.2.1") && e.contains("not on this machine"),
        "{e}"
    );
}
