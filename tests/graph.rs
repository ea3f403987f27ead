//! The process graph for real: every process its own executable, talking over iceoryx2 shared
//! memory, against the simulator. It must compute exactly what the in-process episode runner
//! computes, and every fault of a peer — killed or stalled — must end in the safe state with no
//! further motion command.
//!
//! The executables are the workspace's (`cargo test --workspace` builds them all next to
//! `dlograsp`). The runs are serialised (one graph at a time) so that the deadlines are not
//! raced by parallel tests on a small machine.
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "common/graph.rs"]
mod graph_common;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use dlo_core::clock::StepClock;
use dlo_core::config::Config;
use dlo_core::pipeline::Reconstructor;
use dlo_graph::launch::Role;
use dlo_graph::GraphConfig;
use dlo_ipc::Notify;
use dlograsp::graph_run::{fresh_prefix, sim_graph_config};
use graph_common::{
    args, assert_no_motion_after, bin_dir, run_graph, run_graph_with, stand_in, Fault, Seen,
    ONE_GRAPH_AT_A_TIME,
};
use hsr_sim::episode::{EpisodeEnd, EpisodeSettings, Perception};
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::robot::RobotSpec;
use hsr_sim::Simulator;
use shm_schema::services;
use shm_schema::{
    CycleEvent, CycleOutcome, CyclePhase, GraspState, MotionKind, Payload, Pose7, SplineState,
    SplineStatus, TruthKind,
};

#[test]
fn the_graph_and_the_in_process_runner_agree_exactly() {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    // The tablecloth tubes: views that see nothing, taken again from the same pose — frame 0
    // (`tube-tablecloth-coil-s1`: the anchor is its retry), and a cycle whose view and retry
    // both see nothing and is skipped (`double-tube-tablecloth-arc-s1`).
    for (scene_id, config_name) in [
        ("cable-black-s-curve-s1", "default"),
        ("tube-wood-coil-s2", "thesis"),
        ("tube-tablecloth-coil-s1", "default"),
        ("double-tube-tablecloth-arc-s1", "default"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let config =
            sim_graph_config(&args(scene_id, config_name, dir.path()), &fresh_prefix()).unwrap();
        let run = run_graph(&config, dir.path(), None);

        let sim = Simulator::default();
        let method = Reconstructor::new(sim.camera().clone(), Config::named(config_name).unwrap());
        let scene = Scene::generate(SceneSpec::parse_id(scene_id).unwrap());
        let settings = EpisodeSettings {
            perception: Perception::Modelled,
            robot: RobotSpec::hsr(),
            ..EpisodeSettings::default()
        };
        let episode = sim.run_episode(&scene, &method, &settings, &StepClock::new(0));

        // The states the rt-loop planned from: those answering the frames it optimised on (a
        // retried view is answered too, but not waited for).
        let optimised: Vec<u64> = run
            .seen
            .events
            .iter()
            .filter(|e| e.phase() == Ok(CyclePhase::Optimise))
            .map(|e| e.frame_id)
            .collect();
        let used: Vec<&SplineState> = optimised
            .iter()
            .filter_map(|&f| run.seen.splines.iter().find(|s| s.answers_frame == f))
            .collect();
        assert_eq!(
            used.len(),
            episode.splines.len(),
            "{scene_id}: one state per spline"
        );
        let views = run
            .seen
            .events
            .iter()
            .filter(|e| e.phase() == Ok(CyclePhase::Perceive))
            .count();
        assert_eq!(views, episode.views.len(), "{scene_id}: the same views");
        for (k, (state, spline)) in used.iter().zip(&episode.splines).enumerate() {
            assert_eq!(
                state.knots(),
                spline.knots(),
                "{scene_id}: spline {k} knots"
            );
            let control: Vec<[f64; 3]> = spline
                .control_points()
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect();
            assert_eq!(
                state.control_points(),
                &control[..],
                "{scene_id}: spline {k} bit for bit"
            );
        }
        let grasp = run
            .seen
            .truths
            .iter()
            .find(|t| t.kind() == Ok(TruthKind::Grasp));
        match &episode.end {
            EpisodeEnd::Grasped(outcome) => {
                assert_eq!(
                    run.outcome.rt_loop,
                    Some(0),
                    "{scene_id}: {:?}",
                    run.outcome.rt_loop_lines
                );
                let grasp = grasp.expect("the robot executed the grasp");
                assert_eq!(grasp.grasp_code, outcome.code(), "{scene_id}: same verdict");
                let palm = episode.true_grasp_palm.unwrap();
                assert_eq!(
                    grasp.pose.translation,
                    palm.translation_array(),
                    "{scene_id}: same true palm"
                );
            }
            EpisodeEnd::Stopped { .. } => {
                assert_eq!(run.outcome.rt_loop, Some(2), "{scene_id}");
                assert!(grasp.is_none());
            }
        }
        assert!(run.leftovers.is_empty(), "{:?}", run.leftovers);
        assert!(
            run.outcome.exits.iter().all(|(_, code)| *code == Some(0)),
            "{:?}",
            run.outcome.exits
        );
    }
}

#[test]
fn the_onnx_perception_serves_the_graph_to_a_grasp() {
    // The perception-worker with ONNX Runtime and the project's stand-in models (bright pixels
    // inside Grounding DINO's box: the white cable on the black cloth) instead of the
    // simulator's emulation: loaded and warmed up before it is ready, a mask for every frame,
    // the disparity of the first, and the episode ends in a grasp.
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.cache/test-models/models.toml");
    assert!(models.is_file(), "run tools/setup-onnx.sh first");
    for strategy in [
        dlo_graph::config::SegmentationStrategy::Tracked,
        dlo_graph::config::SegmentationStrategy::EveryFrame,
    ] {
        let dir = tempfile::tempdir().unwrap();
        let mut run_args = args("cable-black-s-curve-s1", "default", dir.path());
        run_args.record = true;
        // The robot of before issue 12: under the calibrated errors the estimate's projection
        // misses the stand-in's thin cable once and tracking re-detects, which is right but not
        // what this test counts (tests/perceive.rs and perception-worker test tracking).
        run_args.robot = "hsr-simple".into();
        let mut config = sim_graph_config(&run_args, &fresh_prefix()).unwrap();
        config.perception = dlo_graph::config::PerceptionSection::Onnx {
            models: models.clone(),
            prompt: "white bent string.".into(),
            strategy,
        };
        assert_eq!(config.perception_role(), Role::PerceptionWorker);
        let run = run_graph(&config, dir.path(), None);
        let lines = &run.outcome.rt_loop_lines;
        assert_eq!(
            run.outcome.rt_loop,
            Some(0),
            "{strategy:?}: {lines:?} {:?}",
            run.outcome.exits
        );
        assert!(
            run.outcome
                .exits
                .iter()
                .any(|(name, code)| *name == "perception-worker" && *code == Some(0)),
            "{:?}",
            run.outcome.exits
        );
        // An initialisation and four refinements, each from a perceived view.
        assert_eq!(run.seen.splines.len(), 5, "{strategy:?}: {lines:?}");
        assert!(run
            .seen
            .splines
            .iter()
            .skip(1)
            .all(|s| s.status == SplineStatus::Refined.as_u32()));
        assert!(run
            .seen
            .truths
            .iter()
            .any(|t| t.kind() == Ok(TruthKind::Grasp)));
        assert!(run.leftovers.is_empty(), "{:?}", run.leftovers);
        // The recording times every model: one SAM 2 run per view, depth on the first only,
        // Grounding DINO on every view for the thesis' strategy but only on the two views
        // before a spline exists when tracking (the stand-in scene never loses the cable).
        let recording = dlo_recorder::Recording::open(&dir.path().join("recording.mcap")).unwrap();
        let profile = dlo_recorder::profile::Profile::from_recording(&recording).unwrap();
        let count = |stage: &str| profile.row(stage).map_or(0, |r| r.count);
        let views = 6;
        assert_eq!(count("sam2 encoder inference"), views, "{strategy:?}");
        assert_eq!(count("sam2 decoder inference"), views, "{strategy:?}");
        assert_eq!(count("perception pre/post"), views, "{strategy:?}");
        assert_eq!(count("depth inference"), 1, "{strategy:?}");
        let detections = match strategy {
            dlo_graph::config::SegmentationStrategy::Tracked => 2,
            dlo_graph::config::SegmentationStrategy::EveryFrame => views,
        };
        assert_eq!(count("detector inference"), detections, "{strategy:?}");
    }
}

/// Kills or stalls `role` after cycle 1 and checks the safe stop.
fn fault_ends_in_safe_state(role: Role, signal: i32, phase: CyclePhase, outcome: CycleOutcome) {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut config = sim_graph_config(
        &args("cable-wood-arc-s1", "default", dir.path()),
        &fresh_prefix(),
    )
    .unwrap();
    let d = &mut config.rt_loop.deadlines;
    (d.capture_ms, d.perceive_ms, d.optimise_ms, d.move_ms) = (4_000, 4_000, 6_000, 4_000);
    let run = run_graph(
        &config,
        dir.path(),
        Some((role, Fault::after_cycle(1, signal))),
    );
    let who = role.name();
    assert_eq!(
        run.outcome.rt_loop,
        Some(2),
        "{who}: {:?}",
        run.outcome.rt_loop_lines
    );
    let stop = run
        .seen
        .events
        .iter()
        .find(|e| e.phase() == Ok(CyclePhase::SafeStop))
        .unwrap_or_else(|| panic!("{who}: no safe-stop event"));
    assert_eq!(stop.outcome(), Ok(outcome), "{who}: {}", stop.reason());
    assert!(
        stop.reason().contains(who) || outcome == CycleOutcome::DeadlineMissed,
        "{who}: {}",
        stop.reason()
    );
    assert!(
        stop.cycle >= 2,
        "{who}: the fault came after cycle 1 ({})",
        stop.reason()
    );
    let line = run.outcome.rt_loop_lines.last().unwrap();
    assert!(
        line.contains(&format!("safe stop in {phase:?}")),
        "{who}: {line}"
    );
    // The Stop command is the last one; nothing after the safe stop moves the robot.
    assert_no_motion_after(&run, stop, who);
    assert!(
        !run.seen.command_kinds().contains(&MotionKind::Grasp),
        "{who}: no grasp"
    );
}

#[test]
fn a_killed_camera_stops_the_episode_safely() {
    fault_ends_in_safe_state(
        Role::CameraCapture,
        libc::SIGKILL,
        CyclePhase::Capture,
        CycleOutcome::PeerLost,
    );
}

#[test]
fn a_killed_perception_stops_the_episode_safely() {
    fault_ends_in_safe_state(
        Role::SimPerception,
        libc::SIGKILL,
        CyclePhase::Perceive,
        CycleOutcome::PeerLost,
    );
}

#[test]
fn a_killed_optimiser_stops_the_episode_safely() {
    fault_ends_in_safe_state(
        Role::SplineOptimiser,
        libc::SIGKILL,
        CyclePhase::Optimise,
        CycleOutcome::PeerLost,
    );
}

#[test]
fn a_killed_robot_stops_the_episode_safely() {
    fault_ends_in_safe_state(
        Role::SimRobot,
        libc::SIGKILL,
        CyclePhase::Move,
        CycleOutcome::PeerLost,
    );
}

#[test]
fn a_stalled_camera_misses_its_deadline_safely() {
    fault_ends_in_safe_state(
        Role::CameraCapture,
        libc::SIGSTOP,
        CyclePhase::Capture,
        CycleOutcome::DeadlineMissed,
    );
}

#[test]
fn a_stalled_perception_misses_its_deadline_safely() {
    fault_ends_in_safe_state(
        Role::SimPerception,
        libc::SIGSTOP,
        CyclePhase::Perceive,
        CycleOutcome::DeadlineMissed,
    );
}

#[test]
fn a_stalled_optimiser_misses_its_deadline_safely() {
    fault_ends_in_safe_state(
        Role::SplineOptimiser,
        libc::SIGSTOP,
        CyclePhase::Optimise,
        CycleOutcome::DeadlineMissed,
    );
}

#[test]
fn a_stalled_robot_misses_its_deadline_safely() {
    fault_ends_in_safe_state(
        Role::SimRobot,
        libc::SIGSTOP,
        CyclePhase::Move,
        CycleOutcome::DeadlineMissed,
    );
}

/// `dlograsp run` in a process group of its own, as a terminal runs it.
fn spawn_run(out: &Path, extra: &[&str]) -> (std::process::Child, mpsc::Receiver<String>) {
    use std::io::BufRead;
    use std::os::unix::process::CommandExt;
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_dlograsp"))
        .arg("run")
        .arg("--out")
        .arg(out)
        .args(extra)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::inherit())
        .process_group(0)
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

fn wait_for_line(rx: &mpsc::Receiver<String>, start: &str, lines: &mut Vec<String>) {
    loop {
        let line = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("the run goes on");
        lines.push(line.clone());
        if line.starts_with(start) {
            return;
        }
    }
}

fn group_is_gone(pgid: u32) -> bool {
    for _ in 0..500 {
        // SAFETY: kill(2) with signal 0 only checks whether the group exists.
        if unsafe { libc::kill(-(pgid as i32), 0) } != 0 {
            return true;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    false
}

/// Starts `dlograsp run --no-record` in `dir` in a process group of its own, waits for the
/// progress line starting with `after`, sends `signal` to the whole group and waits for the
/// launcher. Returns the group, the launcher's exit status and every line it printed.
fn run_and_signal_the_group(
    dir: &Path,
    after: &str,
    signal: i32,
) -> (u32, std::process::ExitStatus, Vec<String>) {
    let (mut child, rx) = spawn_run(dir, &["--no-record"]);
    let mut lines = Vec::new();
    wait_for_line(&rx, after, &mut lines);
    let pgid = child.id();
    // SAFETY: kill(2) on the group this test created.
    unsafe { libc::kill(-(pgid as i32), signal) };
    let status = child.wait().unwrap();
    lines.extend(rx.iter());
    (pgid, status, lines)
}

#[test]
fn ctrl_c_stops_the_whole_graph_cleanly() {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    bin_dir();
    let dir = tempfile::tempdir().unwrap();
    // What Ctrl-C in a terminal does: SIGINT to every process of the foreground group.
    let (pgid, status, lines) = run_and_signal_the_group(dir.path(), "cycle 1/4", libc::SIGINT);
    assert!(status.success(), "{status:?} {lines:?}");
    let verdict = lines.iter().find(|l| l.starts_with("episode:")).unwrap();
    assert!(
        verdict.contains("safe stop") && verdict.contains("Interrupted"),
        "{verdict}"
    );
    assert!(group_is_gone(pgid), "a process of the run is still alive");
    let config = GraphConfig::load(&dir.path().join("graph.toml")).unwrap();
    assert_eq!(
        dlo_ipc::graph::leftovers(&config.graph.prefix),
        Vec::<PathBuf>::new(),
        "shared memory left behind"
    );
}

#[test]
fn a_restart_after_a_crash_works() {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    bin_dir();
    let dir = tempfile::tempdir().unwrap();
    // A crash of everything, the launcher included: nothing gets to clean up.
    let (pgid, _, _) = run_and_signal_the_group(dir.path(), "cycle 2/4", libc::SIGKILL);
    assert!(group_is_gone(pgid));
    let graph_file = dir.path().join("graph.toml");
    let config = GraphConfig::load(&graph_file).unwrap();
    let prefix = config.graph.prefix.clone();
    assert!(
        !dlo_ipc::graph::leftovers(&prefix).is_empty(),
        "the crash left shared memory"
    );
    // The same graph again, on the same prefix.
    let again = dir.path().join("again");
    let (mut child, rx) = spawn_run(&again, &["--graph", graph_file.to_str().unwrap()]);
    let status = child.wait().unwrap();
    let lines: Vec<String> = rx.iter().collect();
    assert!(status.success(), "{lines:?}");
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("episode: grasp executed")),
        "{lines:?}"
    );
    assert_eq!(dlo_ipc::graph::leftovers(&prefix), Vec::<PathBuf>::new());
}

#[test]
fn a_recorded_run_replays_byte_identically() {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let mut a = args("cable-black-s-curve-s1", "default", &run_dir);
    a.record = true;
    let config = sim_graph_config(&a, &fresh_prefix()).unwrap();
    let run = run_graph(&config, &run_dir, None);
    assert_eq!(run.outcome.rt_loop, Some(0));
    let recording = dlo_recorder::Recording::open(&run_dir.join("recording.mcap")).unwrap();
    assert!(recording.is_complete(), "{:?}", recording.damage);
    // Everything the observer saw was recorded, bit for bit.
    let recorded: Vec<SplineState> = recording
        .messages_on(services::SPLINE_STATES.name)
        .map(|m| m.decode().unwrap())
        .collect();
    let bytes = |v: &[SplineState]| {
        v.iter()
            .flat_map(|s| s.as_bytes().to_vec())
            .collect::<Vec<u8>>()
    };
    assert_eq!(recorded.len(), run.seen.splines.len());
    assert!(
        bytes(&recorded) == bytes(&run.seen.splines),
        "the recording holds what was published"
    );
    let frames = recording.messages_on(services::CAMERA_FRAMES.name).count();
    assert_eq!(frames, 6, "six views");
    let profile = dlo_recorder::profile::Profile::from_recording(&recording).unwrap();
    for stage in ["capture→mask", "mask→spline", "spline→command", "cycle"] {
        let row = profile
            .row(stage)
            .unwrap_or_else(|| panic!("{stage} missing"));
        assert!(row.count >= 4 && row.p50_ns > 0, "{stage}: {row:?}");
    }

    let replay_dir = dir.path().join("replay");
    let comparison = dlograsp::replay::run(&run_dir, &replay_dir, Some(bin_dir()), false).unwrap();
    assert!(comparison.identical(), "{}", comparison.line());
    assert_eq!(comparison.splines, (5, 5, 5));
    assert_eq!(comparison.commands, (6, 6, 6));
}

#[test]
fn the_golden_recording_replays_byte_identically() {
    // tests/golden/run: `dlograsp run --scene cable-black-wave-s1 --image-divisor 4 --out
    // tests/golden/run` (160 × 120 views keep it small; a scene that ends in a successful grasp),
    // graph.toml and recording.mcap of it. A change of the method changes it: regenerate it with
    // that command and say why in the commit.
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/golden/run");
    let dir = tempfile::tempdir().unwrap();
    let comparison = dlograsp::replay::run(&golden, dir.path(), Some(bin_dir()), false).unwrap();
    assert!(comparison.identical(), "{}", comparison.line());
    assert_eq!(comparison.splines, (5, 5, 5));
    assert_eq!(comparison.commands, (6, 6, 6));
}

/// Runs the default scene with `edit` applied to the configuration; returns the safe stop.
fn safe_stop_of(edit: impl FnOnce(&mut GraphConfig)) -> (CycleEvent, Seen) {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let mut config = sim_graph_config(
        &args("cable-black-s-curve-s1", "default", dir.path()),
        &fresh_prefix(),
    )
    .unwrap();
    edit(&mut config);
    let run = run_graph(&config, dir.path(), None);
    assert_eq!(
        run.outcome.rt_loop,
        Some(2),
        "{:?}",
        run.outcome.rt_loop_lines
    );
    assert!(run.leftovers.is_empty(), "{:?}", run.leftovers);
    let stop = *run
        .seen
        .events
        .iter()
        .find(|e| e.phase() == Ok(CyclePhase::SafeStop))
        .unwrap();
    (stop, run.seen)
}

#[test]
fn a_target_outside_the_workspace_is_never_commanded() {
    // A workspace below the predefined second view: the first move is refused by the rt-loop.
    let (stop, seen) = safe_stop_of(|c| c.rt_loop.workspace_max[2] = 0.8);
    assert_eq!(
        stop.outcome(),
        Ok(CycleOutcome::OutOfWorkspace),
        "{}",
        stop.reason()
    );
    assert!(
        stop.reason().contains("outside the workspace"),
        "{}",
        stop.reason()
    );
    let kinds = seen.command_kinds();
    assert_eq!(kinds, vec![MotionKind::Stop], "only the safe stop was sent");
}

#[test]
fn a_view_without_a_detection_is_taken_again_then_stops_safely() {
    // Grounding DINO's box threshold above every score of the stand-in: the prompt is never
    // found, so every mask is empty. The rt-loop takes view 0 again from the same pose once
    // ([rt_loop] perception_retries = 1), then ends in the safe state with the reason; the
    // perception-worker keeps serving (no crash).
    let dir = tempfile::tempdir().unwrap();
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.cache/test-models");
    let text = std::fs::read_to_string(models.join("models.toml"))
        .unwrap()
        .replace("box_threshold = 0.35", "box_threshold = 0.999");
    let mut manifest: toml::Table = toml::from_str(&text).unwrap();
    for (section, key) in [
        ("depth", "file"),
        ("detector", "file"),
        ("detector", "tokenizer"),
        ("segmenter", "encoder"),
        ("segmenter", "decoder"),
    ] {
        let v = manifest[section][key].as_str().unwrap().to_owned();
        manifest[section].as_table_mut().unwrap()[key] =
            toml::Value::String(models.join(v).display().to_string());
    }
    let strict = dir.path().join("strict.toml");
    std::fs::write(&strict, toml::to_string(&manifest).unwrap()).unwrap();
    let (stop, seen) = safe_stop_of(|c| {
        c.perception = dlo_graph::config::PerceptionSection::Onnx {
            models: strict.clone(),
            prompt: "white bent string.".into(),
            strategy: Default::default(),
        };
    });
    assert_eq!(
        stop.outcome(),
        Ok(CycleOutcome::NoDetection),
        "{}",
        stop.reason()
    );
    assert!(
        stop.reason().contains("no DLO found in frame")
            && stop.reason().contains("retries from the same pose: 1"),
        "{}",
        stop.reason()
    );
    // One move to where the palm already is (the retry), then the safe stop; never the second
    // view.
    let kinds = seen.command_kinds();
    assert_eq!(kinds, vec![MotionKind::Move, MotionKind::Stop]);
    let perceived = seen
        .events
        .iter()
        .filter(|e| e.phase() == Ok(CyclePhase::Perceive))
        .count();
    assert_eq!(perceived, 2, "view 0 and its retry");
}

#[test]
fn a_stale_robot_pose_is_not_planned_from() {
    // The control law may only start from a pose younger than 1 ms: never the case after the
    // camera, perception and optimiser have run, so the first plan stops.
    let (stop, seen) = safe_stop_of(|c| c.rt_loop.max_pose_age_ms = 1);
    assert_eq!(
        stop.outcome(),
        Ok(CycleOutcome::StalePose),
        "{}",
        stop.reason()
    );
    assert_eq!(stop.cycle, 1);
    let kinds = seen.command_kinds();
    assert_eq!(
        kinds,
        vec![MotionKind::Move, MotionKind::Stop],
        "the second view, then the safe stop"
    );
}

#[test]
fn a_robot_fault_ends_in_the_safe_state() {
    // The simulated robot's reach ends below the second view (its own check, not the rt-loop's):
    // it refuses the move with a fault.
    let (stop, seen) =
        safe_stop_of(|c| c.sim.as_mut().unwrap().robot = "hsr,reach_z_max=0.8".into());
    assert_eq!(
        stop.outcome(),
        Ok(CycleOutcome::RobotFault),
        "{}",
        stop.reason()
    );
    assert!(
        stop.reason().contains("refused command 1: out of reach"),
        "{}",
        stop.reason()
    );
    let kinds = seen.command_kinds();
    assert_eq!(kinds, vec![MotionKind::Move, MotionKind::Stop]);
    let palm = seen
        .truths
        .iter()
        .filter(|t| t.kind() == Ok(TruthKind::Palm))
        .count();
    assert!(palm >= 1);
    assert!(
        seen.truths.iter().all(|t| t.pose == seen.truths[0].pose),
        "the robot never moved"
    );
}

/// Takes the spline-optimiser's place (its node name and ports): answers the mask of frame 1,
/// the second view, where the optimiser initialises, with `state`. Returns the stop signal and
/// the thread.
fn stand_in_optimiser(
    prefix: &str,
    state: SplineState,
) -> (mpsc::Sender<()>, std::thread::JoinHandle<bool>) {
    stand_in(
        prefix,
        Role::SplineOptimiser,
        |node| {
            let masks = services::open_or_create_masks(&node.node)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap();
            let states = services::open_or_create_spline_states(&node.node)
                .unwrap()
                .publisher_builder()
                .create()
                .unwrap();
            let sent = Notify::new(node, &services::SPLINE_STATES).unwrap();
            (masks, states, sent)
        },
        move |(masks, states, sent), answered| {
            let mut answers = false;
            while let Some(mask) = masks.receive().unwrap() {
                if !answered && !answers && mask.user_header().frame_id == 1 {
                    states.send_copy(state).unwrap();
                    sent.notify();
                    answers = true;
                }
            }
            answers
        },
    )
}

/// A state of frames 0 and 1 that passes every check of the rt-loop: four control points on a
/// line across the table, a grasp and hover pose pointing down.
fn usable_spline_state() -> SplineState {
    let knots = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
    let control = [
        [0.40, 0.0, 0.46],
        [0.45, 0.0, 0.46],
        [0.50, 0.0, 0.46],
        [0.55, 0.0, 0.46],
    ];
    let mut state = SplineState::from_parts(&knots, &control).unwrap();
    state.set_frame_ids(&[0, 1]).unwrap();
    state.answers_frame = 1;
    let down = |t: [f64; 3]| Pose7 {
        translation: t,
        rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
    };
    state.grasp = GraspState::new(
        [0.475, 0.0, 0.46],
        0.0,
        down([0.475, 0.0, 0.46]),
        down([0.475, 0.0, 0.6]),
    );
    state
}

/// Runs the default scene with `state` as the optimiser's answer to the second view and checks
/// the safe stop: `outcome`, a reason containing `reason`, in the optimise phase of cycle 0,
/// exit status 2, and no motion after the second view but the `Stop`.
fn a_spline_state_ends_in_the_safe_state(state: SplineState, outcome: CycleOutcome, reason: &str) {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let config = sim_graph_config(
        &args("cable-black-s-curve-s1", "default", dir.path()),
        &fresh_prefix(),
    )
    .unwrap();
    let (stop_optimiser, optimiser) = stand_in_optimiser(&config.graph.prefix, state);
    let run = run_graph_with(&config, dir.path(), None, &[Role::SplineOptimiser]);
    stop_optimiser.send(()).unwrap();
    assert!(
        optimiser.join().unwrap(),
        "the stand-in never saw frame 1's mask"
    );
    let _ = dlo_ipc::graph::cleanup(&config.graph.prefix);

    assert_eq!(
        run.outcome.rt_loop,
        Some(2),
        "{:?}",
        run.outcome.rt_loop_lines
    );
    let stop = run
        .seen
        .events
        .iter()
        .find(|e| e.phase() == Ok(CyclePhase::SafeStop))
        .expect("a safe-stop event");
    assert_eq!(stop.outcome(), Ok(outcome), "{}", stop.reason());
    assert!(stop.reason().contains(reason), "{}", stop.reason());
    assert_eq!(stop.cycle, 0, "the second view's spline: {}", stop.reason());
    let line = run.outcome.rt_loop_lines.last().unwrap();
    assert!(
        line.contains("safe stop in Optimise") && line.contains(reason),
        "{line}"
    );
    // The second view was the only motion; then the Stop, and nothing after it.
    let kinds = run.seen.command_kinds();
    assert_eq!(kinds, vec![MotionKind::Move, MotionKind::Stop]);
    assert!(
        run.seen.splines.iter().all(|s| s.frame_ids() == [0, 1]),
        "only the stand-in's state was published"
    );
    assert!(
        run.outcome
            .exits
            .iter()
            .filter(|(name, _)| *name != Role::RtLoop.name())
            .all(|(_, code)| *code == Some(0)),
        "{:?}",
        run.outcome.exits
    );
    assert_eq!(
        dlo_ipc::graph::leftovers(&config.graph.prefix),
        Vec::<PathBuf>::new()
    );
}

#[test]
fn an_invalid_spline_state_ends_in_the_safe_state() {
    let mut state = SplineState::EMPTY;
    state.status = SplineStatus::Invalid.as_u32();
    state.set_frame_ids(&[0, 1]).unwrap();
    state.answers_frame = 1;
    a_spline_state_ends_in_the_safe_state(
        state,
        CycleOutcome::InvalidSpline,
        "no usable spline at frame 1",
    );
}

#[test]
fn a_non_finite_spline_state_ends_in_the_safe_state() {
    let mut state = usable_spline_state();
    // Without the NaN the rt-loop would take it: the stop is the NaN's.
    assert_eq!(
        rt_loop::checks::check_spline_state(&state, 1),
        Ok(rt_loop::checks::Estimate::Accepted)
    );
    state.control_points[2][2] = f64::NAN;
    a_spline_state_ends_in_the_safe_state(
        state,
        CycleOutcome::NonFinite,
        "spline state of frame 1 is not finite",
    );
}

#[test]
fn a_short_soak_leaves_nothing_behind_and_repeats_itself() {
    let _one = ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let args = dlograsp::soak::SoakArgs {
        episodes: 4,
        config: "default".into(),
        image_divisor: 4,
        repeat_every: 2,
        out: dir.path().to_path_buf(),
        bin_dir: Some(bin_dir()),
    };
    let mut seen = 0;
    let summary = dlograsp::soak::run(&args, |_| seen += 1).unwrap();
    assert_eq!(seen, 4);
    assert_eq!(summary.failed(), 0, "{}", summary.line());
    assert_eq!(summary.with_leftovers(), 0, "{}", summary.line());
    // Episode 3 runs episode 1's scene again: the same states and commands, stamps aside.
    assert_eq!(summary.repeats(), 1);
    assert_eq!(
        summary.episodes[3].repeat,
        Some((1, true)),
        "{}",
        summary.line()
    );
    assert_eq!(summary.episodes[3].scene, summary.episodes[1].scene);
    assert_ne!(summary.episodes[0].scene, summary.episodes[1].scene);
    let csv = std::fs::read_to_string(dir.path().join("soak.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    // Only the last episode's run is kept.
    let kept: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_dir())
        .collect();
    assert_eq!(kept.len(), 1, "{kept:?}");
}
