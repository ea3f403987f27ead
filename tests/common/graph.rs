//! What the tests of the process graph share (`tests/graph.rs`, `tests/faults.rs`): the
//! executables, an observer on the graph's services that can kill or stall a process at a
//! chosen phase, and a run of the graph under the launcher.
#![allow(dead_code)] // each test target uses its own part of this

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::Mutex;
use std::time::Duration;

use dlo_graph::launch::{Graph, LaunchOptions, Role};
use dlo_graph::GraphConfig;
use dlo_ipc::GraphNode;
use dlograsp::graph_run::{save_graph, RunArgs};
use shm_schema::services;
use shm_schema::{
    CycleEvent, CyclePhase, MotionCommand, MotionKind, SimTruth, SplineState, TruthKind,
};

/// The runs of one test target are serialised (one graph at a time), so that the deadlines are
/// not raced by parallel tests on a small machine.
pub static ONE_GRAPH_AT_A_TIME: Mutex<()> = Mutex::new(());

/// Holds [`ONE_GRAPH_AT_A_TIME`] (a panicked test does not poison it for the others).
pub fn one_graph_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_GRAPH_AT_A_TIME
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

/// The folder of the process executables, each checked to be there.
pub fn bin_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_dlograsp"))
        .parent()
        .unwrap()
        .to_path_buf();
    for role in [
        Role::SplineOptimiser,
        Role::PerceptionWorker,
        Role::SimPerception,
        Role::CameraCapture,
        Role::RtLoop,
        Role::SimRobot,
        Role::RobotReplay,
        Role::Recorder,
    ] {
        assert!(
            dir.join(role.name()).is_file(),
            "{} missing in {}: run the workspace's tests (cargo test --workspace) so that every process is built",
            role.name(),
            dir.display()
        );
    }
    dir
}

/// `dlograsp run`'s arguments for `scene` with the method `config`, into `out`, unrecorded.
pub fn args(scene: &str, config: &str, out: &Path) -> RunArgs {
    RunArgs {
        scene: scene.into(),
        config: config.into(),
        perception: "modelled".into(),
        robot: "hsr".into(),
        out: out.to_path_buf(),
        record: false,
        image_divisor: 1,
        ros: false,
    }
}

/// Everything published on the services the tests look at.
#[derive(Default)]
pub struct Seen {
    pub splines: Vec<SplineState>,
    pub commands: Vec<MotionCommand>,
    pub events: Vec<CycleEvent>,
    pub truths: Vec<SimTruth>,
}

impl Seen {
    /// The safe-stop event, if any.
    pub fn safe_stop(&self) -> Option<&CycleEvent> {
        self.events
            .iter()
            .find(|e| e.phase() == Ok(CyclePhase::SafeStop))
    }
}

/// What the observer should do to a process: send `signal` once the rt-loop's event of `phase`
/// in `cycle` has been seen (the phase after it is the one the fault falls into).
#[derive(Clone, Copy, Debug)]
pub struct Fault {
    pub phase: CyclePhase,
    pub cycle: u32,
    pub signal: i32,
}

impl Fault {
    /// `signal` once cycle `cycle` has ended (before the next cycle's plan).
    pub fn after_cycle(cycle: u32, signal: i32) -> Self {
        Fault {
            phase: CyclePhase::Cycle,
            cycle,
            signal,
        }
    }
}

/// Subscribes on `prefix` (before the graph starts), collects until told to stop; on the event
/// `fault` names sends its signal to the pid it is given. A stalled (SIGSTOP) process is let go
/// on (SIGCONT) once the safe stop is seen, so that it can be stopped.
pub fn observer(
    prefix: String,
    fault: Option<Fault>,
) -> (
    mpsc::Sender<u32>,
    mpsc::Sender<()>,
    std::thread::JoinHandle<Seen>,
) {
    let (ready_tx, ready_rx) = mpsc::channel();
    let (pid_tx, pid_rx) = mpsc::channel::<u32>();
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let handle = std::thread::spawn(move || {
        let node = GraphNode::new(&prefix, "test-observer").unwrap();
        let n = &node.node;
        let splines = services::open_or_create_spline_states(n)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let commands = services::open_or_create_motion_commands(n)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let events = services::open_or_create_cycle_events(n)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        let truths = services::open_or_create_sim_robot_truth(n)
            .unwrap()
            .subscriber_builder()
            .create()
            .unwrap();
        ready_tx.send(()).unwrap();
        let mut seen = Seen::default();
        let mut pid: Option<u32> = None;
        let mut faulted = false;
        loop {
            let stopping = stop_rx.try_recv().is_ok();
            if let Ok(p) = pid_rx.try_recv() {
                pid = Some(p);
            }
            while let Some(s) = splines.receive().unwrap() {
                seen.splines.push(*s.payload());
            }
            while let Some(s) = commands.receive().unwrap() {
                seen.commands.push(*s.payload());
            }
            while let Some(s) = truths.receive().unwrap() {
                seen.truths.push(*s.payload());
            }
            while let Some(s) = events.receive().unwrap() {
                let e = *s.payload();
                seen.events.push(e);
                if let (Some(f), Some(p)) = (fault, pid) {
                    if !faulted && e.phase() == Ok(f.phase) && e.cycle == f.cycle {
                        faulted = true;
                        // SAFETY: kill(2) on a child of this test process.
                        unsafe { libc::kill(p as i32, f.signal) };
                    }
                    if faulted && f.signal == libc::SIGSTOP && e.phase() == Ok(CyclePhase::SafeStop)
                    {
                        // SAFETY: as above; let the stalled peer go on so it can be stopped.
                        unsafe { libc::kill(p as i32, libc::SIGCONT) };
                    }
                }
            }
            if stopping {
                return seen;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    });
    ready_rx.recv().unwrap();
    (pid_tx, stop_tx, handle)
}

impl Seen {
    /// The kinds of the commands seen, in order.
    pub fn command_kinds(&self) -> Vec<MotionKind> {
        self.commands.iter().map(|c| c.kind().unwrap()).collect()
    }
}

/// What the safe state promises after `stop` (the safe-stop event): the `Stop` is the last
/// command, nothing but a `Stop` is stamped after the safe stop, the gripper never closed, and
/// nothing of the run is left in `/dev/shm`.
pub fn assert_no_motion_after(run: &Run, stop: &CycleEvent, who: &str) {
    let last = run.seen.commands.last().unwrap();
    assert_eq!(last.kind(), Ok(MotionKind::Stop), "{who}");
    assert!(
        run.seen
            .commands
            .iter()
            .filter(|c| c.stamp_ns >= stop.start_ns)
            .all(|c| c.kind() == Ok(MotionKind::Stop)),
        "{who}: a motion command after the safe stop"
    );
    assert!(
        run.seen
            .truths
            .iter()
            .all(|t| t.kind() != Ok(TruthKind::Grasp)),
        "{who}: the gripper closed"
    );
    assert!(run.leftovers.is_empty(), "{who}: {:?}", run.leftovers);
}

/// Runs a stand-in for `role` on `prefix` in a thread: `setup` opens its ports on the node,
/// then `step` is called every millisecond (told whether it acted already) until the returned
/// sender is used. Returns once the ports are open; the thread gives whether `step` ever acted.
pub fn stand_in<S>(
    prefix: &str,
    role: Role,
    setup: impl FnOnce(&GraphNode) -> S + Send + 'static,
    mut step: impl FnMut(&mut S, bool) -> bool + Send + 'static,
) -> (mpsc::Sender<()>, std::thread::JoinHandle<bool>) {
    let (ready_tx, ready_rx) = mpsc::channel();
    let (stop_tx, stop_rx) = mpsc::channel::<()>();
    let prefix = prefix.to_string();
    let handle = std::thread::spawn(move || {
        let node = GraphNode::new(&prefix, role.name()).unwrap();
        let mut ports = setup(&node);
        ready_tx.send(()).unwrap();
        let mut acted = false;
        while stop_rx.try_recv().is_err() {
            acted |= step(&mut ports, acted);
            std::thread::sleep(Duration::from_millis(1));
        }
        acted
    });
    ready_rx.recv().unwrap();
    (stop_tx, handle)
}

/// A finished run.
pub struct Run {
    pub outcome: dlo_graph::launch::RunOutcome,
    pub seen: Seen,
    /// Files of the prefix left once the observer's node is gone too.
    pub leftovers: Vec<PathBuf>,
}

/// Runs the graph of `config` (saved into `out`) under the launcher, with `target`'s fault.
pub fn run_graph(config: &GraphConfig, out: &Path, target: Option<(Role, Fault)>) -> Run {
    run_graph_with(config, out, target, &[])
}

/// [`run_graph`] with the test standing in for `stand_ins` (not started).
pub fn run_graph_with(
    config: &GraphConfig,
    out: &Path,
    target: Option<(Role, Fault)>,
    stand_ins: &[Role],
) -> Run {
    let mut options = LaunchOptions::new(bin_dir());
    options.stand_ins = stand_ins.to_vec();
    run_graph_under(config, out, target, options)
}

/// [`run_graph`] with the launcher's `options` (echo is turned off).
pub fn run_graph_under(
    config: &GraphConfig,
    out: &Path,
    target: Option<(Role, Fault)>,
    mut options: LaunchOptions,
) -> Run {
    let graph_file = save_graph(config, out).unwrap();
    let (pid_tx, stop_tx, handle) = observer(config.graph.prefix.clone(), target.map(|t| t.1));
    options.echo = false;
    let graph = Graph::start(config, &graph_file, &options).unwrap();
    if let Some((role, _)) = target {
        pid_tx.send(graph.pid(role).unwrap()).unwrap();
    }
    let outcome = graph.supervise(&|| false);
    stop_tx.send(()).unwrap();
    let seen = handle.join().unwrap();
    let _ = dlo_ipc::graph::cleanup(&config.graph.prefix);
    Run {
        outcome,
        seen,
        leftovers: dlo_ipc::graph::leftovers(&config.graph.prefix),
    }
}
