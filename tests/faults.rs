//! The faults of `docs/faults.md` that `tests/graph.rs` does not already prove: every peer
//! killed or stalled in the phase where it works (the camera while it captures, perception
//! while it perceives, the optimiser while it optimises, the robot while it moves and at the
//! grasp), the recorder and the rt-loop itself killed, a corrupted frame header, and a service
//! of another schema version in the graph's prefix.
//!
//! CI time is scarce: the runs use 160 × 120 views of the golden recording's scene and short
//! deadlines, and the phases of one kind of fault are a loop inside one test, not a test each.
//! The runs are serialised (one graph at a time).
#![allow(clippy::unwrap_used, clippy::expect_used)]

#[path = "common/graph.rs"]
mod graph_common;

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use dlo_graph::launch::{Graph, LaunchError, LaunchOptions, Role};
use dlo_graph::GraphConfig;
use dlo_ipc::{GraphNode, Notify};
use dlograsp::graph_run::{fresh_prefix, save_graph, sim_graph_config};
use graph_common::{
    args, assert_no_motion_after, bin_dir, one_graph_at_a_time, run_graph_under, stand_in, Fault,
    Run,
};
use shm_schema::services::{self, CAMERA_FRAMES};
use shm_schema::{
    CameraIntrinsics, CycleOutcome, CyclePhase, FrameHeader, ImageEncoding, MotionKind, Pose7,
    SplineState, SplineStatus, TruthKind, SCHEMA_VERSION,
};

/// The golden recording's scene: with 160 × 120 views an episode ends in a grasp.
const SCENE: &str = "cable-black-wave-s1";

/// The graph of [`SCENE`] at 160 × 120, with deadlines short enough for a stall to cost little
/// and long enough for a debug build on two busy cores.
fn small_graph(dir: &Path, record: bool) -> GraphConfig {
    let mut a = args(SCENE, "default", dir);
    a.image_divisor = 4;
    a.record = record;
    let mut config = sim_graph_config(&a, &fresh_prefix()).unwrap();
    let d = &mut config.rt_loop.deadlines;
    (
        d.capture_ms,
        d.perceive_ms,
        d.optimise_ms,
        d.move_ms,
        d.grasp_ms,
    ) = (2_000, 2_000, 3_000, 2_000, 2_000);
    config
}

/// The launcher's options: a short grace, so that a process that ignores SIGTERM (a stalled
/// one) is killed soon.
fn options(stand_ins: &[Role]) -> LaunchOptions {
    let mut options = LaunchOptions::new(bin_dir());
    options.grace = Duration::from_millis(500);
    options.stand_ins = stand_ins.to_vec();
    options
}

/// Where each peer works: `role` is signalled on the rt-loop's event of `after` in `cycle`,
/// so the fault falls into the phase that follows, where the rt-loop waits for that peer;
/// `stop_in` is the phase of the safe stop. (The peer may have answered before the signal
/// lands; then the rt-loop finds it at the same phase of the next cycle.)
const WORKING: [(Role, CyclePhase, u32, CyclePhase); 5] = [
    // The camera captures once the robot reports the move settled.
    (
        Role::CameraCapture,
        CyclePhase::Move,
        1,
        CyclePhase::Capture,
    ),
    (
        Role::SimPerception,
        CyclePhase::Capture,
        1,
        CyclePhase::Perceive,
    ),
    (
        Role::SplineOptimiser,
        CyclePhase::Perceive,
        1,
        CyclePhase::Optimise,
    ),
    // The plan's event goes out just before the move's command.
    (Role::SimRobot, CyclePhase::Plan, 1, CyclePhase::Move),
    // During the last refinement, so that the robot is held before the grasp command comes
    // (a grasp is done within milliseconds). A stalled robot that goes on after the safe stop
    // finds the grasp past its deadline and refuses it: before sim-robot checked the deadline,
    // it closed the gripper then.
    (Role::SimRobot, CyclePhase::Perceive, 4, CyclePhase::Grasp),
];

/// Checks the safe stop of a peer's fault: exit status 2, `outcome` in `phase`, the peer named
/// (a dead one), nothing but the `Stop` after it, no grasp, nothing left in shared memory.
fn check_safe_stop(run: &Run, role: Role, phase: CyclePhase, outcome: CycleOutcome) {
    let who = format!("{} in {phase:?}", role.name());
    let lines = &run.outcome.rt_loop_lines;
    assert_eq!(run.outcome.rt_loop, Some(2), "{who}: {lines:?}");
    let stop = run
        .seen
        .safe_stop()
        .unwrap_or_else(|| panic!("{who}: no safe-stop event"));
    assert_eq!(stop.outcome(), Ok(outcome), "{who}: {}", stop.reason());
    if outcome == CycleOutcome::PeerLost {
        assert!(
            stop.reason().contains(role.name()),
            "{who}: {}",
            stop.reason()
        );
    } else {
        assert!(
            stop.reason().contains("alive but silent"),
            "{who}: {}",
            stop.reason()
        );
    }
    let line = lines.last().unwrap();
    assert!(
        line.contains(&format!("safe stop in {phase:?}")),
        "{who}: {line}"
    );
    assert_no_motion_after(run, stop, &who);
}

/// Kills (`SIGKILL`) or stalls (`SIGSTOP`) each peer in the phase where it works.
fn each_working_peer(signal: i32, outcome: CycleOutcome) {
    let _one = one_graph_at_a_time();
    for (role, after, cycle, stop_in) in WORKING {
        let dir = tempfile::tempdir().unwrap();
        let config = small_graph(dir.path(), false);
        let fault = Fault {
            phase: after,
            cycle,
            signal,
        };
        let run = run_graph_under(&config, dir.path(), Some((role, fault)), options(&[]));
        check_safe_stop(&run, role, stop_in, outcome);
    }
}

#[test]
fn a_peer_killed_while_it_works_stops_the_episode_safely() {
    each_working_peer(libc::SIGKILL, CycleOutcome::PeerLost);
}

#[test]
fn a_peer_stalled_while_it_works_misses_its_deadline_safely() {
    each_working_peer(libc::SIGSTOP, CycleOutcome::DeadlineMissed);
}

#[test]
fn a_killed_or_stalled_recorder_does_not_stop_the_episode_and_its_file_is_readable() {
    // Nothing waits for the recorder (its buffers overflow, nobody blocks): the episode goes on
    // to its grasp. The launcher kills a stalled recorder after its grace; either way the file
    // holds what was written before, with the damage said.
    let _one = one_graph_at_a_time();
    for signal in [libc::SIGKILL, libc::SIGSTOP] {
        let dir = tempfile::tempdir().unwrap();
        let config = small_graph(dir.path(), true);
        let fault = Fault {
            phase: CyclePhase::Perceive,
            cycle: 1,
            signal,
        };
        let run = run_graph_under(
            &config,
            dir.path(),
            Some((Role::Recorder, fault)),
            options(&[]),
        );
        let lines = &run.outcome.rt_loop_lines;
        assert_eq!(run.outcome.rt_loop, Some(0), "signal {signal}: {lines:?}");
        assert!(run
            .seen
            .truths
            .iter()
            .any(|t| t.kind() == Ok(TruthKind::Grasp)));
        assert!(
            run.outcome
                .exits
                .iter()
                .any(|(name, code)| *name == Role::Recorder.name() && code.is_none()),
            "signal {signal}: {:?}",
            run.outcome.exits
        );
        assert!(run.leftovers.is_empty(), "{:?}", run.leftovers);
        let recording = dlo_recorder::Recording::open(&dir.path().join("recording.mcap")).unwrap();
        assert!(!recording.is_complete(), "signal {signal}: no footer");
        let frames = recording.messages_on(CAMERA_FRAMES.name).count();
        assert!(frames >= 2, "signal {signal}: the views before: {frames}");
    }
}

#[test]
fn a_killed_rt_loop_commands_nothing_more_and_the_graph_starts_again() {
    // The rt-loop killed while the robot executes cycle 1's move: nobody commands the robot
    // any more (it ends the move it has and holds still), the launcher stops the others and
    // cleans up, and the same graph file on the same prefix runs to its grasp.
    let _one = one_graph_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let config = small_graph(dir.path(), false);
    let fault = Fault {
        phase: CyclePhase::Plan,
        cycle: 1,
        signal: libc::SIGKILL,
    };
    let run = run_graph_under(
        &config,
        dir.path(),
        Some((Role::RtLoop, fault)),
        options(&[]),
    );
    assert_eq!(run.outcome.rt_loop, None, "{:?}", run.outcome.rt_loop_lines);
    let kinds = run.seen.command_kinds();
    assert!(
        kinds.len() <= 2 && kinds.iter().all(|k| *k == MotionKind::Move),
        "the second view and at most cycle 1's move: {kinds:?}"
    );
    assert!(run.seen.safe_stop().is_none());
    assert!(
        run.outcome
            .exits
            .iter()
            .filter(|(name, _)| *name != Role::RtLoop.name())
            .all(|(_, code)| *code == Some(0)),
        "{:?}",
        run.outcome.exits
    );
    assert!(run.leftovers.is_empty(), "{:?}", run.leftovers);

    let again = run_graph_under(&config, dir.path(), None, options(&[]));
    assert_eq!(
        again.outcome.rt_loop,
        Some(0),
        "{:?}",
        again.outcome.rt_loop_lines
    );
    assert!(again.leftovers.is_empty(), "{:?}", again.leftovers);
}

/// Takes camera-capture's place (its node name and port): publishes one frame of `width` ×
/// `height` RGB, its header edited by `corrupt`, once the robot's first state is out.
fn stand_in_camera(
    prefix: &str,
    width: u32,
    height: u32,
    corrupt: fn(&mut FrameHeader),
) -> (mpsc::Sender<()>, std::thread::JoinHandle<bool>) {
    stand_in(
        prefix,
        Role::CameraCapture,
        |node| {
            let robot = services::open_or_create_robot_state(&node.node)
                .unwrap()
                .subscriber_builder()
                .create()
                .unwrap();
            let frames = services::open_or_create_camera_frames(&node.node)
                .unwrap()
                .publisher_builder()
                .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
                .create()
                .unwrap();
            let sent = Notify::new(node, &CAMERA_FRAMES).unwrap();
            (robot, frames, sent)
        },
        move |(robot, frames, sent), published| {
            if published || robot.receive().unwrap().is_none() {
                return false;
            }
            let camera = CameraIntrinsics {
                width,
                height,
                fx: 130.0,
                fy: 130.0,
                cx: 80.0,
                cy: 60.0,
                distortion: [0.0; 5],
            };
            let mut header = FrameHeader::new(
                1,
                dlo_ipc::monotonic_ns(),
                width,
                height,
                ImageEncoding::Rgb8,
                Pose7::IDENTITY,
                camera,
            );
            corrupt(&mut header);
            let len = (width * height * 3) as usize;
            let mut loan = frames.loan_slice_uninit(len).unwrap();
            *loan.user_header_mut() = header;
            loan.write_from_fn(|_| 0).send().unwrap();
            sent.notify();
            true
        },
    )
}

#[test]
fn a_corrupted_frame_header_ends_in_the_safe_state() {
    // A camera whose frame header does not describe its frame. A header that claims more
    // pixels than the frame has: the perception refuses the frame and exits with the reason,
    // and the rt-loop stops in Perceive, the perception lost. A non-finite camera pose: the
    // rt-loop refuses the frame itself in Capture. Neither gets to a motion command.
    let _one = one_graph_at_a_time();
    type Case = (fn(&mut FrameHeader), CyclePhase, CycleOutcome, &'static str);
    let cases: [Case; 3] = [
        (
            |h| h.height += 1,
            CyclePhase::Perceive,
            CycleOutcome::PeerLost,
            "sim-perception",
        ),
        (
            |h| h.encoding = 0,
            CyclePhase::Perceive,
            CycleOutcome::PeerLost,
            "sim-perception",
        ),
        (
            |h| h.world_from_camera.translation[0] = f64::NAN,
            CyclePhase::Capture,
            CycleOutcome::NonFinite,
            "non-finite camera pose",
        ),
    ];
    for (corrupt, phase, outcome, reason) in cases {
        let dir = tempfile::tempdir().unwrap();
        let config = small_graph(dir.path(), false);
        let (stop_camera, camera) = stand_in_camera(&config.graph.prefix, 160, 120, corrupt);
        let run = run_graph_under(&config, dir.path(), None, options(&[Role::CameraCapture]));
        stop_camera.send(()).unwrap();
        assert!(camera.join().unwrap(), "the stand-in never saw the robot");
        let _ = dlo_ipc::graph::cleanup(&config.graph.prefix);
        let lines = &run.outcome.rt_loop_lines;
        assert_eq!(run.outcome.rt_loop, Some(2), "{reason}: {lines:?}");
        let stop = run.seen.safe_stop().expect("a safe-stop event");
        assert_eq!(stop.outcome(), Ok(outcome), "{}", stop.reason());
        assert!(stop.reason().contains(reason), "{}", stop.reason());
        let line = lines.last().unwrap();
        assert!(line.contains(&format!("safe stop in {phase:?}")), "{line}");
        let kinds = run.seen.command_kinds();
        assert_eq!(kinds, vec![MotionKind::Stop], "{reason}: no motion");
        assert_eq!(
            dlo_ipc::graph::leftovers(&config.graph.prefix),
            Vec::<PathBuf>::new()
        );
    }
}

#[test]
fn a_service_of_another_schema_version_keeps_the_graph_from_starting() {
    // What an old build left running on the prefix: the spline states' service of schema
    // version + 1. The first process to open it (the spline-optimiser, started first without a
    // recorder) refuses it and exits before it is ready; the launch fails naming it, stops what
    // it started, and the robot, started last, never runs.
    let _one = one_graph_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let config = small_graph(dir.path(), false);
    let graph_file = save_graph(&config, dir.path()).unwrap();
    let old = GraphNode::new(&config.graph.prefix, "old-build").unwrap();
    let _service = services::create_fixed::<SplineState, _>(
        &old.node,
        &services::SPLINE_STATES,
        SCHEMA_VERSION + 1,
    )
    .unwrap();
    let e = Graph::start(&config, &graph_file, &options(&[]))
        .err()
        .expect("the launch fails");
    assert!(
        matches!(&e, LaunchError::NotReady { name, .. } if *name == Role::SplineOptimiser.name()),
        "{e}"
    );
    drop(_service);
    drop(old);
    let _ = dlo_ipc::graph::cleanup(&config.graph.prefix);
    assert_eq!(
        dlo_ipc::graph::leftovers(&config.graph.prefix),
        Vec::<PathBuf>::new()
    );
}

/// `configs/default.toml` with `edit` applied to its text, saved as `dir/name.toml`.
fn method_file(dir: &Path, name: &str, edit: impl FnOnce(String) -> String) -> PathBuf {
    let default = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/default.toml"),
    )
    .unwrap();
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(
        &path,
        edit(default.replace("name = \"default\"", &format!("name = \"{name}\""))),
    )
    .unwrap();
    path
}

#[test]
fn a_refused_estimate_gets_one_recovery_view_then_the_safe_state_never_a_grasp() {
    // A length range no estimate fits: the gate refuses every estimate. The refused
    // initialisation uses up the recovery view (the first cycle's); the refusal after it ends
    // the episode — in the graph and in the simulator's runner alike.
    let _one = one_graph_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let method = method_file(dir.path(), "refuse-all", |t| {
        t.replace("length_m = [0.05, 3.0]", "length_m = [5.0, 10.0]")
    });
    let mut config = small_graph(dir.path(), false);
    config.method.config = method.to_str().unwrap().into();
    let run = run_graph_under(&config, dir.path(), None, options(&[]));
    assert_eq!(
        run.outcome.rt_loop,
        Some(2),
        "{:?}",
        run.outcome.rt_loop_lines
    );
    let stop = run.seen.safe_stop().expect("a safe-stop event");
    assert_eq!(
        stop.outcome(),
        Ok(CycleOutcome::Rejected),
        "{}",
        stop.reason()
    );
    assert!(
        stop.reason()
            .contains("quality gate refused the estimate of frame 2")
            && stop.reason().contains("implausible length"),
        "{}",
        stop.reason()
    );
    assert_eq!(stop.cycle, 1, "{}", stop.reason());
    assert!(
        run.outcome
            .rt_loop_lines
            .iter()
            .any(|l| l.contains("refused the estimate of frame 1; one more view")),
        "{:?}",
        run.outcome.rt_loop_lines
    );
    // The second view, the recovery view, the Stop: never a grasp.
    let kinds = run.seen.command_kinds();
    assert_eq!(
        kinds,
        [MotionKind::Move, MotionKind::Move, MotionKind::Stop],
        "{:?}",
        run.outcome.rt_loop_lines
    );
    let statuses: Vec<_> = run
        .seen
        .splines
        .iter()
        .map(|s| s.status().unwrap())
        .collect();
    assert_eq!(
        statuses,
        [SplineStatus::Rejected, SplineStatus::Rejected],
        "the optimiser publishes the refused estimates as Rejected"
    );
    assert!(run
        .seen
        .splines
        .iter()
        .all(|s| s.rejected == shm_schema::quality::LENGTH));
    assert!(run.leftovers.is_empty(), "{:?}", run.leftovers);

    // The simulator's runner: the same scene and method stop at the same view.
    let out = dir.path().join("simulated");
    let sim = std::process::Command::new(env!("CARGO_BIN_EXE_dlograsp"))
        .args([
            "simulate",
            out.to_str().unwrap(),
            "--layout",
            "wave",
            "--config",
        ])
        .arg(&method)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&sim.stdout).to_string() + &String::from_utf8_lossy(&sim.stderr);
    assert!(
        text.contains("quality[2]") && text.contains("outside the DLO"),
        "{text}"
    );

    // With no recovery view, the refused initialisation ends it at once.
    let method = method_file(dir.path(), "refuse-at-once", |t| {
        t.replace("length_m = [0.05, 3.0]", "length_m = [5.0, 10.0]")
            .replace(
                "max_dropped_views = 1",
                "max_dropped_views = 1\nrecovery_views = 0",
            )
    });
    let mut config = small_graph(dir.path(), false);
    config.method.config = method.to_str().unwrap().into();
    let run = run_graph_under(&config, dir.path(), None, options(&[]));
    let kinds = run.seen.command_kinds();
    assert_eq!(
        kinds,
        [MotionKind::Move, MotionKind::Stop],
        "{:?}",
        run.outcome.rt_loop_lines
    );
}

#[test]
fn a_guarded_descent_that_feels_nothing_ends_in_the_safe_state_with_the_gripper_open() {
    // The grasp aimed 20 mm above the centreline and a descent allowed 1 mm below the plan: the
    // simulated robot's wrist feels no table, stops with the gripper open and reports
    // `NoContact`; the rt-loop stops safely on it.
    let _one = one_graph_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let method = method_file(dir.path(), "no-contact", |t| {
        t.replace("tip_below_centre_m = 0.0025", "tip_below_centre_m = -0.02")
            .replace("start_above_m = 0.04", "start_above_m = 0.001")
            .replace("max_below_m = 0.04", "max_below_m = 0.001")
    });
    let mut config = small_graph(dir.path(), false);
    config.method.config = method.to_str().unwrap().into();
    let run = run_graph_under(&config, dir.path(), None, options(&[]));
    let lines = &run.outcome.rt_loop_lines;
    assert_eq!(run.outcome.rt_loop, Some(2), "{lines:?}");
    let stop = run.seen.safe_stop().expect("a safe-stop event");
    assert_eq!(
        stop.outcome(),
        Ok(CycleOutcome::RobotFault),
        "{}",
        stop.reason()
    );
    assert!(
        stop.reason()
            .contains("no contact in the guarded descent (fault 12)"),
        "{}",
        stop.reason()
    );
    let kinds = run.seen.command_kinds();
    assert_eq!(
        kinds[kinds.len() - 2..],
        [MotionKind::Grasp, MotionKind::Stop],
        "{lines:?}"
    );
    // The Stop last, the gripper never closed, nothing left in shared memory.
    assert_no_motion_after(&run, stop, "no contact");
}
