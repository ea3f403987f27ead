//! The rt-loop: the deterministic scheduler of one look-and-move episode (thesis 5.3).
//!
//! ```text
//! start     the robot's first state
//! view 0    capture → perceive                      (frame 0 and its relative depth)
//! view 1    move to the predefined second view → capture → perceive → optimise (initialise)
//! cycle k   plan (control law, γ of the way to the hover pose) → move → capture → perceive
//!           → optimise (refine), k = 1 … cycles (+ 1 recovery view, see below)
//! grasp     the final grasp command; the robot closes the gripper
//! ```
//!
//! An estimate the quality gate refused comes as a `Rejected` spline state: it is never grasped
//! from. It uses up one of the `[quality] recovery_views` (1 in `default`): the next cycle's view,
//! or one more after the last; planned from its hover target like any other. A refused estimate
//! with no recovery view left ends the episode in the safe state (`CycleOutcome::Rejected`, the
//! failed checks named).
//!
//! Every phase has a deadline from the configuration (`[rt_loop.deadlines]`). The rt-loop only
//! commands motion; the other processes react to what is published (the camera captures when
//! the robot reports a settled move, perception masks every frame, the optimiser answers every
//! mask). Whatever goes wrong — a deadline passes, a peer process dies or falls silent, a pose is
//! stale or not finite, the optimiser reports an invalid spline, a target lies outside the
//! workspace, the robot reports a fault, the operator interrupts — the episode ends in the
//! **safe state**: a `Stop` command (all motion stops, gripper open) and no further motion
//! command, with the phase and the reason published as a [`CycleEvent`] and printed. A missed
//! deadline is told apart from a dead peer by asking iceoryx2 which nodes are alive.
//!
//! What it accepts — spline states, poses, targets in the workspace box, the robot's answers —
//! is decided by the plain functions of [`checks`], which the unit tests pin.
//!
//! Determinism: the rt-loop takes no decision from the clock except deadlines; the commands
//! depend only on the robot states and spline states it receives, so a replay reproduces them.
//!
//! No allocation inside a cycle: waiting polls the subscribers and, between polls, blocks on the
//! wake-up event of the service the phase waits for ([`dlo_ipc::wake`]; neither allocates),
//! reasons and progress lines are formatted into fixed-capacity `heapless` strings, payloads are
//! copied into loans.
//! The rt-loop's own code allocates nothing in a cycle; iceoryx2 0.10 itself makes one small
//! allocation per published sample (the shared state of each loan,
//! `ChunkMutSharedState::new`), which `tests/no_alloc.rs` counts exactly: allocations in a
//! cycle = samples published in it. The failure path after a deadline allocates to ask
//! iceoryx2 which peer is gone; the cycle is over by then.

// `SafeStop` (144 bytes, a fixed-capacity reason) travels by value: boxing it would allocate.
#![allow(clippy::result_large_err)]

use core::fmt::Write as _;
use std::io::Write as _;
use std::time::Duration;

use dlo_graph::config::RtLoopSection;
use dlo_graph::{GraphConfig, MethodError, Role};
use dlo_ipc::{
    monotonic_ns, Deadline, GraphError, GraphNode, Notify, PortError, WakeError, WakeOn,
};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::port::ReceiveError;
use iceoryx2::service::ipc;
use shm_schema::services::{
    self, CAMERA_FRAMES, CYCLE_EVENTS, MASKS, MOTION_COMMANDS, ROBOT_STATE, SPLINE_STATES,
};
use shm_schema::{
    CycleEvent, CycleOutcome, CyclePhase, FrameHeader, MaskHeader, MotionCommand, MotionKind,
    Pose7, RobotState, SchemaError, SplineState, REASON_CAPACITY,
};

pub mod checks;

pub use checks::Rejection;

/// The rt-loop could not start its episode. (Everything that goes wrong *during* the episode
/// ends it in the safe state instead: see [`Verdict::SafeStop`].)
#[derive(Debug, thiserror::Error)]
pub enum RtLoopError {
    /// The method configuration of `[method]` (the control law's γ and cycles) could not be had.
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// A service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up.
    #[error(transparent)]
    Wake(#[from] WakeError),
}

/// An error and its sources, displayed on one line without allocating.
struct Chain<'a>(&'a dyn std::error::Error);

impl core::fmt::Display for Chain<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{}", self.0)?;
        let mut source = self.0.source();
        while let Some(e) = source {
            write!(f, ": {e}")?;
            source = e.source();
        }
        Ok(())
    }
}

/// A reason, formatted without allocating.
pub type Reason = heapless::String<REASON_CAPACITY>;

/// Why the episode ended in the safe state.
#[derive(Debug, Clone, PartialEq)]
pub struct SafeStop {
    /// The phase that failed.
    pub phase: CyclePhase,
    /// The cycle (0: initial views).
    pub cycle: u32,
    /// The kind of failure.
    pub outcome: CycleOutcome,
    /// What happened.
    pub reason: Reason,
}

/// How the episode ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// The grasp was executed (the robot closed the gripper at the grasp pose).
    Grasped {
        /// The grasp command's sequence number.
        seq: u64,
    },
    /// The safe state.
    SafeStop(SafeStop),
}

impl Verdict {
    /// Whether the grasp was executed.
    pub fn is_grasp(&self) -> bool {
        matches!(self, Verdict::Grasped { .. })
    }
}

/// Marks around each look-and-move cycle, for instrumentation (the allocation test), with the
/// number of samples the rt-loop has published so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// A cycle starts (after the initialisation, before its plan).
    CycleStart {
        /// The cycle.
        cycle: u32,
        /// Samples published so far.
        published: u64,
    },
    /// The cycle's optimise phase ended.
    CycleEnd {
        /// The cycle.
        cycle: u32,
        /// Samples published so far.
        published: u64,
    },
}

/// The rt-loop's ports.
pub struct Ports {
    frames: Subscriber<ipc::Service, [u8], FrameHeader>,
    masks: Subscriber<ipc::Service, [u8], MaskHeader>,
    splines: Subscriber<ipc::Service, SplineState, ()>,
    robot: Subscriber<ipc::Service, RobotState, ()>,
    commands: Publisher<ipc::Service, MotionCommand, ()>,
    events: Publisher<ipc::Service, CycleEvent, ()>,
    on_frames: WakeOn,
    on_masks: WakeOn,
    on_splines: WakeOn,
    on_robot: WakeOn,
    commands_sent: Notify,
    events_sent: Notify,
}

impl Ports {
    /// Opens (or creates) every service the rt-loop uses and its ports.
    pub fn new(node: &GraphNode) -> Result<Self, RtLoopError> {
        let n = &node.node;
        Ok(Ports {
            frames: services::open_or_create_camera_frames(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&CAMERA_FRAMES, "subscriber", e))?,
            masks: services::open_or_create_masks(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&MASKS, "subscriber", e))?,
            splines: services::open_or_create_spline_states(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&SPLINE_STATES, "subscriber", e))?,
            robot: services::open_or_create_robot_state(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&ROBOT_STATE, "subscriber", e))?,
            commands: services::open_or_create_motion_commands(n)?
                .publisher_builder()
                .create()
                .map_err(|e| PortError::create(&MOTION_COMMANDS, "publisher", e))?,
            events: services::open_or_create_cycle_events(n)?
                .publisher_builder()
                .create()
                .map_err(|e| PortError::create(&CYCLE_EVENTS, "publisher", e))?,
            // The rt-loop only stamps a frame's or a mask's arrival in its cycle; it does not
            // poll for their announced publications (the consumers that work on them do).
            on_frames: WakeOn::new(node, &CAMERA_FRAMES)?.with_announced_spin(Duration::ZERO),
            on_masks: WakeOn::new(node, &MASKS)?.with_announced_spin(Duration::ZERO),
            on_splines: WakeOn::new(node, &SPLINE_STATES)?,
            on_robot: WakeOn::new(node, &ROBOT_STATE)?,
            commands_sent: Notify::new(node, &MOTION_COMMANDS)?,
            events_sent: Notify::new(node, &CYCLE_EVENTS)?,
        })
    }

    /// The wake-up of the service a phase waits for.
    fn wake_for(&self, phase: CyclePhase) -> &WakeOn {
        match phase {
            CyclePhase::Capture => &self.on_frames,
            CyclePhase::Perceive => &self.on_masks,
            CyclePhase::Optimise => &self.on_splines,
            _ => &self.on_robot,
        }
    }
}

/// Runs one episode with the graph of `config` and returns how it ended.
pub fn run(config: &GraphConfig) -> Result<Verdict, RtLoopError> {
    let settings = Settings::of(config)?;
    let node = config.graph.node("rt-loop")?;
    let ports = Ports::new(&node)?;
    dlo_ipc::graph::announce_ready("rt-loop");
    let mut scheduler = Scheduler::new(&ports, &config.rt_loop, settings);
    Ok(scheduler.episode(&mut |_| {}))
}

/// What the scheduler needs besides the ports and the `[rt_loop]` section.
#[derive(Debug, Clone, Copy)]
pub struct Settings<'a> {
    /// Control-law fraction γ.
    pub gamma: f64,
    /// Look-and-move cycles.
    pub cycles: u32,
    /// How many more views a refused estimate is given (`[quality] recovery_views`).
    pub recovery_views: u32,
    /// Episode number.
    pub episode: u64,
    /// The graph's iceoryx2 prefix (to tell a dead peer from a slow one).
    pub prefix: &'a str,
    /// The node name of the process that publishes the camera frames.
    pub capture_node: &'a str,
    /// The node name of the process that publishes the masks.
    pub perception_node: &'a str,
    /// The node name of the robot's process.
    pub robot_node: &'a str,
}

impl<'a> Settings<'a> {
    /// The settings of the graph `config`: the control law of its `[method]`, its episode,
    /// prefix, and the processes of its `[camera]`, `[perception]` and `[robot]`.
    pub fn of(config: &'a GraphConfig) -> Result<Self, MethodError> {
        let method = config.method_config()?;
        Ok(Settings {
            gamma: method.control.gamma,
            cycles: method.control.cycles as u32,
            recovery_views: method.quality.recovery_views.min(u32::MAX as usize) as u32,
            episode: config.graph.episode,
            prefix: &config.graph.prefix,
            capture_node: config.capture_role().name(),
            perception_node: config.perception_role().name(),
            robot_node: config.robot_role().name(),
        })
    }
}

/// The scheduler of one episode.
pub struct Scheduler<'a> {
    ports: &'a Ports,
    cfg: &'a RtLoopSection,
    settings: Settings<'a>,
    seq: u64,
    robot: Option<RobotState>,
    frame: Option<FrameHeader>,
    spline: SplineState,
    /// What the quality gate said of `spline`.
    estimate: checks::Estimate,
    /// Recovery views left.
    recoveries: u32,
    cycle: u32,
    published: core::cell::Cell<u64>,
}

/// A phase's result: its value and its start/end stamps.
type Timed<T> = (T, u64, u64);

impl<'a> Scheduler<'a> {
    /// A scheduler over `ports`.
    pub fn new(ports: &'a Ports, cfg: &'a RtLoopSection, settings: Settings<'a>) -> Self {
        Scheduler {
            ports,
            cfg,
            settings,
            seq: 0,
            robot: None,
            frame: None,
            spline: SplineState::EMPTY,
            estimate: checks::Estimate::Accepted,
            recoveries: settings.recovery_views,
            cycle: 0,
            published: core::cell::Cell::new(0),
        }
    }

    /// Runs the episode; `mark` is called around each cycle.
    pub fn episode(&mut self, mark: &mut dyn FnMut(Mark)) -> Verdict {
        match self.steps(mark) {
            Ok(seq) => {
                let mut line: heapless::String<160> = heapless::String::new();
                let _ = write!(line, "episode: grasp executed (command {seq})");
                print_line(&line);
                Verdict::Grasped { seq }
            }
            Err(stop) => {
                self.enter_safe_state(&stop);
                Verdict::SafeStop(stop)
            }
        }
    }

    fn steps(&mut self, mark: &mut dyn FnMut(Mark)) -> Result<u64, SafeStop> {
        let d = self.cfg.deadlines;
        // The robot's first state.
        let (state, t0, t1) = self.wait(
            CyclePhase::Move,
            d.start_ms,
            "the robot's first state",
            |s| s.poll_robot(|_| true),
        )?;
        self.robot = Some(state);
        self.event(CyclePhase::Move, t0, t1, 0);
        // View 0.
        self.capture()?;
        self.perceive_or_retry(true)?;
        // View 1: the predefined second view.
        let second = self.cfg.second_view.into();
        self.check_workspace(CyclePhase::Move, &second)?;
        self.command(MotionKind::Move, second, d.move_ms)?;
        self.capture()?;
        self.perceive_or_retry(true)?;
        self.optimise()?;
        // The cycles, and a recovery view after the last when its estimate was refused.
        let mut cycle = 0;
        while cycle < self.settings.cycles || self.estimate != checks::Estimate::Accepted {
            cycle += 1;
            self.cycle = cycle;
            mark(Mark::CycleStart {
                cycle,
                published: self.published.get(),
            });
            let start = monotonic_ns();
            let target = self.plan()?;
            let (move_ns, capture_ns, perceive_ns, optimise_ns);
            {
                let t = monotonic_ns();
                self.command(MotionKind::Move, target, d.move_ms)?;
                move_ns = monotonic_ns() - t;
                let t = monotonic_ns();
                self.capture()?;
                capture_ns = monotonic_ns() - t;
                let t = monotonic_ns();
                self.perceive_or_retry(false)?;
                perceive_ns = monotonic_ns() - t;
                let t = monotonic_ns();
                self.optimise()?;
                optimise_ns = monotonic_ns() - t;
            }
            let end = monotonic_ns();
            self.event(CyclePhase::Cycle, start, end, self.frame_id());
            mark(Mark::CycleEnd {
                cycle,
                published: self.published.get(),
            });
            let mut line: heapless::String<200> = heapless::String::new();
            let ms = |ns: u64| ns as f64 * 1e-6;
            let _ = write!(
                line,
                "cycle {cycle}/{}{}: frame {}, move {:.1} ms, capture {:.1} ms, perceive {:.1} ms, optimise {:.1} ms ({} iterations), cycle {:.1} ms",
                self.settings.cycles,
                if cycle > self.settings.cycles { " (recovery view)" } else { "" },
                self.frame_id(),
                ms(move_ns),
                ms(capture_ns),
                ms(perceive_ns),
                ms(optimise_ns),
                self.spline.iterations,
                ms(end - start),
            );
            print_line(&line);
        }
        self.grasp()
    }

    fn frame_id(&self) -> u64 {
        self.frame.map_or(0, |f| f.frame_id)
    }

    fn stop(
        &self,
        phase: CyclePhase,
        outcome: CycleOutcome,
        reason: core::fmt::Arguments,
    ) -> SafeStop {
        let mut r = Reason::new();
        if r.write_fmt(reason).is_err() {
            // Cut at the capacity: keep what fitted.
        }
        SafeStop {
            phase,
            cycle: self.cycle,
            outcome,
            reason: r,
        }
    }

    /// The safe stop of a [`Rejection`] in `phase`.
    fn rejected(&self, phase: CyclePhase, rejection: Rejection) -> SafeStop {
        SafeStop {
            phase,
            cycle: self.cycle,
            outcome: rejection.outcome,
            reason: rejection.reason,
        }
    }

    /// Waits until `poll` yields, the deadline passes or a stop is requested.
    fn wait<T>(
        &mut self,
        phase: CyclePhase,
        deadline_ms: u64,
        what: &str,
        mut poll: impl FnMut(&mut Self) -> Result<Option<T>, SafeStop>,
    ) -> Result<Timed<T>, SafeStop> {
        let start = monotonic_ns();
        let deadline = Deadline::after_ns(deadline_ms.saturating_mul(1_000_000));
        loop {
            if dlo_ipc::stop::requested() {
                return Err(self.stop(
                    phase,
                    CycleOutcome::Interrupted,
                    format_args!("interrupted while waiting for {what}"),
                ));
            }
            if let Some(v) = poll(self)? {
                return Ok((v, start, monotonic_ns()));
            }
            if deadline.passed() {
                return Err(self.timeout(phase, deadline_ms, what));
            }
            let left = Duration::from_nanos(deadline.remaining_ns());
            if let Err(e) = self.ports.wake_for(phase).wait(left) {
                return Err(self.stop(
                    phase,
                    CycleOutcome::PeerLost,
                    format_args!(
                        "while waiting for {what} from {}: {}",
                        self.peer(phase),
                        Chain(&e)
                    ),
                ));
            }
        }
    }

    /// The failure path of a receive error: the connection to the service's publisher is
    /// broken (iceoryx2 could not map its data segment or reach it).
    fn lost(&self, phase: CyclePhase, service: &str, e: ReceiveError) -> SafeStop {
        self.stop(
            phase,
            CycleOutcome::PeerLost,
            format_args!(
                "cannot receive {service} from {}: {}",
                self.peer(phase),
                Chain(&e)
            ),
        )
    }

    /// The process a phase waits for.
    fn peer(&self, phase: CyclePhase) -> &'a str {
        match phase {
            CyclePhase::Capture => self.settings.capture_node,
            CyclePhase::Perceive => self.settings.perception_node,
            CyclePhase::Optimise => Role::SplineOptimiser.name(),
            _ => self.settings.robot_node,
        }
    }

    /// The failure path of a deadline: a dead or missing peer, or a slow one.
    fn timeout(&self, phase: CyclePhase, deadline_ms: u64, what: &str) -> SafeStop {
        let peer = self.peer(phase);
        let census = dlo_ipc::graph::nodes(self.settings.prefix).unwrap_or_default();
        let alive = census.alive.iter().any(|n| n == peer);
        if !alive {
            let state = if census.dead.iter().any(|n| n == peer) {
                "died"
            } else {
                "is not running"
            };
            self.stop(
                phase,
                CycleOutcome::PeerLost,
                format_args!("{peer} {state}: no {what} within {deadline_ms} ms"),
            )
        } else {
            self.stop(
                phase,
                CycleOutcome::DeadlineMissed,
                format_args!("no {what} within {deadline_ms} ms ({peer} is alive but silent)"),
            )
        }
    }

    fn poll_robot(
        &mut self,
        mut accept: impl FnMut(&RobotState) -> bool,
    ) -> Result<Option<RobotState>, SafeStop> {
        while let Some(sample) = self
            .ports
            .robot
            .receive()
            .map_err(|e| self.lost(CyclePhase::Move, "robot state", e))?
        {
            let state = *sample.payload();
            drop(sample);
            checks::check_robot_schema(&state).map_err(|r| self.rejected(CyclePhase::Move, r))?;
            if accept(&state) {
                return Ok(Some(state));
            }
        }
        Ok(None)
    }

    /// Capture: the first new frame.
    fn capture(&mut self) -> Result<(), SafeStop> {
        let after = self.frame.map(|f| f.frame_id);
        let (frame, t0, t1) = self.wait(
            CyclePhase::Capture,
            self.cfg.deadlines.capture_ms,
            "camera frame",
            |s| {
                let phase = CyclePhase::Capture;
                while let Some(sample) = s
                    .ports
                    .frames
                    .receive()
                    .map_err(|e| s.lost(phase, "camera frames", e))?
                {
                    let h = *sample.user_header();
                    if after.is_none_or(|a| h.frame_id > a) {
                        return Ok(Some(h));
                    }
                }
                Ok(None)
            },
        )?;
        checks::check_frame(&frame).map_err(|r| self.rejected(CyclePhase::Capture, r))?;
        self.frame = Some(frame);
        self.event(CyclePhase::Capture, t0, t1, frame.frame_id);
        Ok(())
    }

    /// Perceive: the mask of the current frame; whether it holds any DLO pixel (an empty mask
    /// is the perception's "not found").
    fn perceive(&mut self) -> Result<bool, SafeStop> {
        let id = self.frame_id();
        let (found, t0, t1) = self.wait(
            CyclePhase::Perceive,
            self.cfg.deadlines.perceive_ms,
            "mask of the frame",
            |s| {
                let phase = CyclePhase::Perceive;
                while let Some(sample) = s
                    .ports
                    .masks
                    .receive()
                    .map_err(|e| s.lost(phase, "masks", e))?
                {
                    if sample.user_header().frame_id == id {
                        return Ok(Some(sample.payload().iter().any(|&b| b != 0)));
                    }
                }
                Ok(None)
            },
        )?;
        self.event(CyclePhase::Perceive, t0, t1, id);
        Ok(found)
    }

    /// Perceive, taking the view again from the same pose (a move to the robot's reported
    /// pose, then a new frame) while the perception finds no DLO, at most
    /// `[rt_loop] perception_retries` times. Then, for the two views of the initialisation
    /// (`needed`), the safe state with the reason; for a cycle's view, the view is skipped: the
    /// spline-optimiser answers it with the estimate of the views before, which the quality gate
    /// judges as always (the estimator's rule for a view it cannot use).
    fn perceive_or_retry(&mut self, needed: bool) -> Result<(), SafeStop> {
        let retries = self.cfg.perception_retries;
        let mut left = retries;
        loop {
            if self.perceive()? {
                return Ok(());
            }
            let id = self.frame_id();
            if left == 0 && !needed {
                let mut line: heapless::String<200> = heapless::String::new();
                let _ = write!(
                    line,
                    "perceive: no DLO found in frame {id} (retries from the same pose: {retries}); the view is skipped, the estimate stands"
                );
                print_line(&line);
                return Ok(());
            }
            if left == 0 {
                return Err(self.stop(
                    CyclePhase::Perceive,
                    CycleOutcome::NoDetection,
                    format_args!(
                        "no DLO found in frame {id} (retries from the same pose: {retries})"
                    ),
                ));
            }
            left -= 1;
            let Some(robot) = self.robot else {
                return Err(self.stop(
                    CyclePhase::Perceive,
                    CycleOutcome::StalePose,
                    format_args!("no robot state to take frame {id} again from"),
                ));
            };
            let here = robot.world_from_palm;
            self.check_workspace(CyclePhase::Move, &here)?;
            self.command(MotionKind::Move, here, self.cfg.deadlines.move_ms)?;
            self.capture()?;
        }
    }

    /// Optimise: the spline state of the current frame, validated. A state the quality gate
    /// refused uses up a recovery view (the next cycle's, or one after the last); with none
    /// left the episode ends in the safe state.
    fn optimise(&mut self) -> Result<(), SafeStop> {
        let id = self.frame_id();
        let (state, t0, t1) = self.wait(
            CyclePhase::Optimise,
            self.cfg.deadlines.optimise_ms,
            "spline state of the frame",
            |s| {
                let phase = CyclePhase::Optimise;
                while let Some(sample) = s
                    .ports
                    .splines
                    .receive()
                    .map_err(|e| s.lost(phase, "spline states", e))?
                {
                    let state = *sample.payload();
                    if state.answers_frame == id {
                        return Ok(Some(state));
                    }
                }
                Ok(None)
            },
        )?;
        let estimate = checks::check_spline_state(&state, id)
            .map_err(|r| self.rejected(CyclePhase::Optimise, r))?;
        if let checks::Estimate::Rejected { checks } = estimate {
            if self.recoveries == 0 {
                return Err(
                    self.rejected(CyclePhase::Optimise, checks::refused_estimate(checks, id))
                );
            }
            self.recoveries -= 1;
            let mut line: heapless::String<200> = heapless::String::new();
            let _ = write!(
                line,
                "optimise: the quality gate refused the estimate of frame {id}; one more view ({} left after it)",
                self.recoveries
            );
            print_line(&line);
        }
        self.estimate = estimate;
        self.spline = state;
        self.event(CyclePhase::Optimise, t0, t1, id);
        Ok(())
    }

    /// Plan: the control law from the robot's last reported pose towards the hover pose.
    fn plan(&mut self) -> Result<Pose7, SafeStop> {
        let t0 = monotonic_ns();
        let phase = CyclePhase::Plan;
        let Some(robot) = self.robot else {
            return Err(self.stop(
                phase,
                CycleOutcome::StalePose,
                format_args!("no robot state"),
            ));
        };
        let command = checks::check_pose_age(robot.stamp_ns, t0, self.cfg.max_pose_age_ms)
            .and_then(|()| {
                checks::plan_step(
                    &robot.world_from_palm,
                    &self.spline.grasp.hover_world_from_palm,
                    self.settings.gamma,
                )
            })
            .map_err(|r| self.rejected(phase, r))?;
        self.check_workspace(phase, &command)?;
        if monotonic_ns().saturating_sub(t0) > self.cfg.deadlines.plan_ms.saturating_mul(1_000_000)
        {
            return Err(self.stop(
                phase,
                CycleOutcome::DeadlineMissed,
                format_args!(
                    "planning took longer than {} ms",
                    self.cfg.deadlines.plan_ms
                ),
            ));
        }
        self.event(phase, t0, monotonic_ns(), self.frame_id());
        Ok(command)
    }

    fn check_workspace(&self, phase: CyclePhase, pose: &Pose7) -> Result<(), SafeStop> {
        checks::check_workspace(pose, &self.cfg.workspace_min, &self.cfg.workspace_max)
            .map_err(|r| self.rejected(phase, r))
    }

    /// Sends a motion command and waits until the robot reports it done.
    fn command(&mut self, kind: MotionKind, pose: Pose7, deadline_ms: u64) -> Result<(), SafeStop> {
        let phase = if kind == MotionKind::Grasp {
            CyclePhase::Grasp
        } else {
            CyclePhase::Move
        };
        self.seq += 1;
        let seq = self.seq;
        let now = monotonic_ns();
        let mut command = MotionCommand::new(
            seq,
            now,
            kind,
            pose,
            now.saturating_add(deadline_ms.saturating_mul(1_000_000)),
        );
        command.frame_id = self.frame_id();
        self.published.set(self.published.get() + 1);
        if self.ports.commands.send_copy(command).is_err() {
            return Err(self.stop(
                phase,
                CycleOutcome::PeerLost,
                format_args!("cannot send motion command {seq}"),
            ));
        }
        self.ports.commands_sent.notify();
        let (state, t0, t1) =
            self.wait(phase, deadline_ms, "robot state for the command", |s| {
                s.poll_robot(|r| r.last_done_seq >= seq || r.fault != 0)
            })?;
        checks::check_robot_answer(&state, seq, kind).map_err(|r| self.rejected(phase, r))?;
        self.robot = Some(state);
        self.event(phase, t0.min(now), t1, self.frame_id());
        Ok(())
    }

    /// The final grasp of the last spline state.
    fn grasp(&mut self) -> Result<u64, SafeStop> {
        let pose = self.spline.grasp.world_from_palm;
        self.check_workspace(CyclePhase::Grasp, &pose)?;
        self.command(MotionKind::Grasp, pose, self.cfg.deadlines.grasp_ms)?;
        Ok(self.seq)
    }

    fn event(&self, phase: CyclePhase, start: u64, end: u64, frame_id: u64) {
        let mut e = CycleEvent::new(
            self.settings.episode,
            self.cycle,
            phase,
            start,
            end,
            CycleOutcome::Ok,
        );
        e.frame_id = frame_id;
        self.published.set(self.published.get() + 1);
        let _ = self.ports.events.send_copy(e);
        self.ports.events_sent.notify();
    }

    /// The safe state: `Stop` to the robot, the reason published and printed.
    fn enter_safe_state(&mut self, stop: &SafeStop) {
        self.seq += 1;
        let now = monotonic_ns();
        let mut command = MotionCommand::new(self.seq, now, MotionKind::Stop, Pose7::IDENTITY, now);
        command.frame_id = self.frame_id();
        let _ = self.ports.commands.send_copy(command);
        self.ports.commands_sent.notify();
        let mut e = CycleEvent::new(
            self.settings.episode,
            stop.cycle,
            CyclePhase::SafeStop,
            now,
            monotonic_ns(),
            stop.outcome,
        );
        e.frame_id = self.frame_id();
        e.set_reason_truncated(&stop.reason);
        let _ = self.ports.events.send_copy(e);
        self.ports.events_sent.notify();
        let mut line: heapless::String<200> = heapless::String::new();
        let _ = write!(
            line,
            "episode: safe stop in {:?} of cycle {} ({:?}): {}",
            stop.phase, stop.cycle, stop.outcome, stop.reason
        );
        print_line(&line);
    }
}

/// Writes one line to stdout without allocating (stdout's buffer exists since `ready`).
fn print_line(line: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(line.as_bytes());
    let _ = out.write_all(b"\n");
    let _ = out.flush();
}
