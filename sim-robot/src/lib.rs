//! The simulated HSR in the process graph.
//!
//! It owns the simulator's robot model ([`SimRobot`]: reach, odometry drift, arm error) and
//! gripper, starts at the rig's initial pose in front of the scene's table, and then does what
//! the real robot's adapter would: executes the rt-loop's motion commands and reports its
//! state. Once a move settles it reports the pose *it believes* for the view there (drift, the
//! arm's error and the image–pose skew included: `hsr_sim::robot`) on the robot-state service,
//! and the true pose at that view's exposure on the simulator's own truth service, which only
//! the simulated camera and the recorder read; a grasp's truth is the settled palm. A grasp
//! command moves and closes the gripper; the gripper model's verdict goes out with the truth.
//! When the method's configuration (`[method] config`) has a `[grasp.descent]`, the grasp is
//! contact-guarded ([`hsr_sim::contact::guarded_grasp`], the wrist sensor's model): from above
//! the planned pose down until the fingertips feel the table, and closed there; a descent that
//! feels nothing is the fault `NoContact`, the gripper open. A command out of reach or not
//! finite is refused without motion and reported as a fault.
//!
//! It draws its random errors from the same stream, in the same order, as the in-process
//! episode runner (`hsr_sim::episode`), so both runs move the robot identically.

use dlo_core::config::DescentConfig;
use dlo_core::pose::{Palm, Pose, World};
use dlo_graph::{GraphConfig, MethodError, MissingSim};
use dlo_ipc::convert::{pose_from_wire, pose_to_wire};
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, GraphError, Notify, PortError, WakeError, WakeOn};
use hsr_sim::contact::{guarded_grasp, ForceSensor, GuardedEnd};
use hsr_sim::episode::{stream_seed, ROBOT_STREAM, WRENCH_STREAM};
use hsr_sim::gripper::{GraspOutcome, Gripper};
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::rig::Rig;
use hsr_sim::robot::{MoveError, RobotSpec, SimRobot};
use nalgebra::Point3;
use shm_schema::services::{self, MOTION_COMMANDS, ROBOT_STATE, SIM_ROBOT_TRUTH};
use shm_schema::{
    MotionCommand, MotionKind, RobotFault, RobotState, SchemaError, SimTruth, TruthKind,
    SCHEMA_VERSION,
};

/// The simulated robot could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimRobotError {
    /// Robot source `sim` without a `[sim]` section.
    #[error(transparent)]
    MissingSim(#[from] MissingSim),
    /// `[sim] scene` is not a scene id (e.g. `cable-black-s-curve-s1`).
    #[error("sim.scene `{scene}`: {reason}")]
    Scene {
        /// The value.
        scene: String,
        /// Why it is not a scene.
        reason: String,
    },
    /// `[sim] robot` is not a robot model (`hsr` or `exact`, with overrides such as
    /// `hsr,arm_mm=0`).
    #[error("sim.robot `{robot}`: {reason}")]
    Robot {
        /// The value.
        robot: String,
        /// Why it is not a robot.
        reason: String,
    },
    /// `[method] config` (whose `[grasp.descent]` the robot executes) could not be read.
    #[error(transparent)]
    Method(#[from] MethodError),
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// A service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created or used.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up or waited on.
    #[error(transparent)]
    Wake(#[from] WakeError),
}

/// What the robot did in a run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RobotSummary {
    /// Motion commands received.
    pub commands: u64,
    /// Moves executed.
    pub moves: u64,
    /// The gripper verdict, if a grasp was executed (hsr-sim `GraspOutcome::code`).
    pub grasp_code: Option<u32>,
}

/// The scene and robot of `config`'s `[sim]` section, and the rig's start pose.
pub fn setup(config: &GraphConfig) -> Result<(Scene, RobotSpec, Pose<World, Palm>), SimRobotError> {
    let sim = config.sim("sim-robot")?;
    let spec = SceneSpec::parse_id(&sim.scene).map_err(|reason| SimRobotError::Scene {
        scene: sim.scene.clone(),
        reason,
    })?;
    let robot = RobotSpec::parse(&sim.robot).map_err(|reason| SimRobotError::Robot {
        robot: sim.robot.clone(),
        reason,
    })?;
    let scene = Scene::generate(spec);
    let centre = Point3::new(
        scene.table.centre.x,
        scene.table.centre.y,
        scene.table.height_m,
    );
    let start = Rig::default().initial_palm(centre);
    Ok((scene, robot, start))
}

/// What a command did.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Done {
    /// Refused without motion, for this reason.
    Refused(RobotFault),
    /// Nothing to do: a `Stop`, or anything after the gripper closed.
    Held,
    /// Moved, gripper open.
    Moved,
    /// Moved and closed the gripper: the gripper model's verdict.
    Closed(GraspOutcome),
    /// A guarded descent felt nothing down to its limit: moved, gripper open, a fault.
    NoContact,
}

/// How the robot grasps: its gripper over the scene, with the method's contact-guarded descent
/// (`[grasp.descent]` of `[method] config`) when it has one.
struct Hand<'a> {
    gripper: Gripper,
    scene: &'a Scene,
    descent: Option<DescentConfig>,
    sensor: ForceSensor,
    /// The sensor's noise ([`WRENCH_STREAM`], as the episode runner draws it).
    seed: u64,
}

impl Hand<'_> {
    /// Grasps at `target` (the robot's belief).
    fn grasp(&self, robot: &mut SimRobot, target: &Pose<World, Palm>) -> Result<Done, MoveError> {
        let Some(plan) = &self.descent else {
            robot.move_to(target)?;
            return Ok(Done::Closed(
                self.gripper.close(&robot.true_palm(), self.scene),
            ));
        };
        let g = guarded_grasp(
            robot,
            target,
            plan,
            &self.sensor,
            &self.gripper,
            self.scene,
            self.seed,
        )?;
        Ok(match g.end {
            GuardedEnd::Closed(outcome) => Done::Closed(outcome),
            GuardedEnd::NoContact => Done::NoContact,
        })
    }
}

/// Executes `command` on the robot model at `now_ns` (no motion unless it is a valid,
/// reachable move taken up before its deadline).
///
/// A command past its `deadline_ns` is refused without motion (`GoalFailed`): the rt-loop
/// gave up waiting for it at that deadline and is in the safe state, so a robot that was held
/// up (a stalled process, a full queue) must not execute it late — its `Stop` may not even be
/// sent yet.
fn execute(
    robot: &mut SimRobot,
    command: &MotionCommand,
    closed: bool,
    now_ns: u64,
    hand: &Hand,
) -> Done {
    let kind = match command.kind() {
        Ok(k) if command.schema_version == SCHEMA_VERSION => k,
        _ => return Done::Refused(RobotFault::InvalidCommand),
    };
    if kind == MotionKind::Stop || closed {
        return Done::Held;
    }
    if command.deadline_ns != 0 && now_ns > command.deadline_ns {
        return Done::Refused(RobotFault::GoalFailed);
    }
    let Ok(target) =
        pose_from_wire::<World, Palm>(&command.world_from_palm, "MotionCommand::world_from_palm")
    else {
        return Done::Refused(RobotFault::InvalidCommand);
    };
    let done = if kind == MotionKind::Grasp {
        hand.grasp(robot, &target)
    } else {
        robot.move_to(&target).map(|()| Done::Moved)
    };
    match done {
        Ok(done) => done,
        Err(MoveError::OutOfReach { .. }) => Done::Refused(RobotFault::OutOfReach),
        Err(_) => Done::Refused(RobotFault::InvalidCommand),
    }
}

/// Runs the simulated robot until a stop is requested (SIGINT/SIGTERM).
pub fn run(config: &GraphConfig) -> Result<RobotSummary, SimRobotError> {
    let (scene, spec, start) = setup(config)?;
    let hand = Hand {
        gripper: Gripper::default(),
        scene: &scene,
        descent: config.method_config()?.grasp.descent,
        sensor: ForceSensor::hsr(),
        seed: stream_seed(&scene, WRENCH_STREAM),
    };
    let mut robot = SimRobot::new(spec, start, stream_seed(&scene, ROBOT_STREAM));
    let node = config.graph.node("sim-robot")?;
    let states = services::open_or_create_robot_state(&node.node)?
        .publisher_builder()
        .create()
        .map_err(|e| PortError::create(&ROBOT_STATE, "publisher", e))?;
    let truths = services::open_or_create_sim_robot_truth(&node.node)?
        .publisher_builder()
        .create()
        .map_err(|e| PortError::create(&SIM_ROBOT_TRUTH, "publisher", e))?;
    let commands = services::open_or_create_motion_commands(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&MOTION_COMMANDS, "subscriber", e))?;
    let on_commands = WakeOn::new(&node, &MOTION_COMMANDS)?;
    let states_sent = Notify::new(&node, &ROBOT_STATE)?;
    let truths_sent = Notify::new(&node, &SIM_ROBOT_TRUTH)?;
    dlo_ipc::graph::announce_ready("sim-robot");

    let publish = |seq: u64,
                   reported: &Pose<World, Palm>,
                   truth: (TruthKind, &Pose<World, Palm>, u32),
                   closed: bool,
                   fault: u32|
     -> Result<(), PortError> {
        // Truth first: the camera renders when the state arrives and needs it by then.
        let t = SimTruth::new(truth.0, seq, monotonic_ns(), pose_to_wire(truth.1), truth.2);
        truths
            .send_copy(t)
            .map_err(|e| PortError::transfer(&SIM_ROBOT_TRUTH, "send", e))?;
        truths_sent.notify();
        let s = RobotState::new(
            monotonic_ns(),
            seq,
            pose_to_wire(reported),
            false,
            closed,
            fault,
        );
        states
            .send_copy(s)
            .map_err(|e| PortError::transfer(&ROBOT_STATE, "send", e))?;
        states_sent.notify();
        Ok(())
    };

    let mut summary = RobotSummary::default();
    let mut reported = robot.report_palm();
    let mut closed = false;
    let mut last_done = 0u64;
    publish(
        0,
        &reported,
        (TruthKind::Palm, &robot.view_palm(), 0),
        false,
        0,
    )?;
    while !dlo_ipc::stop::requested() {
        let Some(sample) = commands
            .receive()
            .map_err(|e| PortError::transfer(&MOTION_COMMANDS, "receive", e))?
        else {
            on_commands.wait(TICK)?;
            continue;
        };
        let command = *sample.payload();
        drop(sample);
        summary.commands += 1;
        match execute(&mut robot, &command, closed, monotonic_ns(), &hand) {
            Done::Refused(fault) => {
                let truth = robot.view_palm();
                publish(
                    command.seq,
                    &reported,
                    (TruthKind::Palm, &truth, 0),
                    closed,
                    fault.as_u32(),
                )?;
            }
            Done::Held => {
                // The safe state: nothing moves, the gripper stays as it is, and the state
                // still names the last executed motion (no new view is due).
                let truth = if closed {
                    robot.true_palm()
                } else {
                    robot.view_palm()
                };
                publish(
                    last_done,
                    &reported,
                    (TruthKind::Palm, &truth, 0),
                    closed,
                    0,
                )?;
            }
            Done::Moved => {
                summary.moves += 1;
                last_done = command.seq;
                reported = robot.report_palm();
                let truth = robot.view_palm();
                publish(
                    command.seq,
                    &reported,
                    (TruthKind::Palm, &truth, 0),
                    false,
                    0,
                )?;
            }
            Done::Closed(outcome) => {
                summary.moves += 1;
                last_done = command.seq;
                reported = robot.report_palm();
                let truth = robot.true_palm();
                closed = true;
                summary.grasp_code = Some(outcome.code());
                let t = (TruthKind::Grasp, &truth, outcome.code());
                publish(command.seq, &reported, t, true, 0)?;
            }
            Done::NoContact => {
                summary.moves += 1;
                reported = robot.report_palm();
                let truth = robot.true_palm();
                publish(
                    command.seq,
                    &reported,
                    (TruthKind::Palm, &truth, 0),
                    false,
                    RobotFault::NoContact.as_u32(),
                )?;
            }
        }
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::Pose7;

    const START: [f64; 3] = [0.3, 0.0, 0.9];

    /// A robot that reports the truth (no drift, no arm error), at `START` pointing down.
    fn robot() -> SimRobot {
        let start = pose_from_wire(&palm(START), "start").unwrap();
        SimRobot::new(RobotSpec::exact(), start, 7)
    }

    /// A straight cable along world x at y = 0 on the scene's table (the table top's height).
    fn scene() -> (Scene, f64) {
        let mut scene = Scene::generate(SceneSpec::parse_id("cable-black-arc-s1").unwrap());
        let top = scene.table.height_m;
        scene.strands = vec![hsr_sim::scene::Dlo {
            centreline: (0..=400)
                .map(|i| Point3::new(0.4 + i as f64 * 0.001, 0.0, top + 0.00375))
                .collect(),
            diameter_m: 0.0075,
        }];
        (scene, top)
    }

    fn hand(scene: &Scene, descent: Option<DescentConfig>) -> Hand<'_> {
        Hand {
            gripper: Gripper::default(),
            scene,
            descent,
            sensor: ForceSensor::hsr(),
            seed: 3,
        }
    }

    /// `execute` with the unguarded hand over [`scene`].
    fn run(robot: &mut SimRobot, command: &MotionCommand, closed: bool, now_ns: u64) -> Done {
        let (scene, _) = scene();
        execute(robot, command, closed, now_ns, &hand(&scene, None))
    }

    fn palm(t: [f64; 3]) -> Pose7 {
        Pose7 {
            translation: t,
            rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
        }
    }

    fn command(kind: MotionKind, pose: Pose7) -> MotionCommand {
        MotionCommand::new(1, 0, kind, pose, 0)
    }

    fn at(robot: &SimRobot) -> [f64; 3] {
        robot.true_palm().translation_array()
    }

    #[test]
    fn a_move_within_reach_goes_there() {
        let mut r = robot();
        let target = [0.5, 0.1, 0.7];
        assert_eq!(
            run(&mut r, &command(MotionKind::Move, palm(target)), false, 0),
            Done::Moved
        );
        assert_eq!(at(&r), target);
    }

    #[test]
    fn a_grasp_within_reach_moves_and_closes() {
        let mut r = robot();
        let target = [0.6, 0.0, 0.5];
        assert!(matches!(
            run(&mut r, &command(MotionKind::Grasp, palm(target)), false, 0),
            Done::Closed(_)
        ));
        assert_eq!(at(&r), target);
    }

    #[test]
    fn a_guarded_grasp_closes_on_the_table_or_faults_with_the_gripper_open() {
        let (scene, top) = scene();
        let plan = dlo_core::config::Config::default_config()
            .grasp
            .descent
            .unwrap();
        // Planned 20 mm above the cable's centreline: the descent finds the table and closes
        // `press_m` into it, catching the cable.
        let tip = |r: &SimRobot| r.true_palm().translation().z - 0.083;
        let mut r = robot();
        let planned = palm([0.6, 0.0, top + 0.00375 + 0.02 + 0.083]);
        match execute(
            &mut r,
            &command(MotionKind::Grasp, planned),
            false,
            0,
            &hand(&scene, Some(plan)),
        ) {
            Done::Closed(o) => assert!(o.success(), "{o:?}"),
            other => panic!("{other:?}"),
        }
        assert!(
            (tip(&r) - (top - plan.press_m)).abs() < 5e-4,
            "{}",
            tip(&r) - top
        );
        // Planned 60 mm above the table with 40 mm allowed below the plan: nothing is felt;
        // the palm stops at the limit, open.
        let mut r = robot();
        let planned = palm([0.6, 0.0, top + 0.06 + 0.083]);
        assert_eq!(
            execute(
                &mut r,
                &command(MotionKind::Grasp, planned),
                false,
                0,
                &hand(&scene, Some(plan))
            ),
            Done::NoContact
        );
        assert!((tip(&r) - (top + 0.06 - plan.max_below_m)).abs() < 1e-9);
    }

    #[test]
    fn a_target_out_of_reach_is_refused_without_motion() {
        let reach = RobotSpec::exact().reach_max;
        for target in [
            [0.5, 0.0, reach.z + 0.01],
            [reach.x + 0.01, 0.0, 0.7],
            [0.5, -reach.y - 0.5, 0.7],
        ] {
            let mut r = robot();
            for kind in [MotionKind::Move, MotionKind::Grasp] {
                assert_eq!(
                    run(&mut r, &command(kind, palm(target)), false, 0),
                    Done::Refused(RobotFault::OutOfReach),
                    "{target:?}"
                );
                assert_eq!(at(&r), START, "no motion");
            }
        }
    }

    #[test]
    fn a_non_finite_or_non_unit_command_is_refused_without_motion() {
        let mut nan = palm([0.5, 0.0, 0.7]);
        nan.translation[1] = f64::NAN;
        let mut infinite = palm([0.5, 0.0, 0.7]);
        infinite.rotation_xyzw[3] = f64::INFINITY;
        let mut not_unit = palm([0.5, 0.0, 0.7]);
        not_unit.rotation_xyzw = [1.0, 0.0, 0.0, 1.0];
        for pose in [nan, infinite, not_unit] {
            let mut r = robot();
            assert_eq!(
                run(&mut r, &command(MotionKind::Move, pose), false, 0),
                Done::Refused(RobotFault::InvalidCommand),
                "{pose:?}"
            );
            assert_eq!(at(&r), START, "no motion");
        }
    }

    #[test]
    fn an_unknown_kind_or_schema_is_refused() {
        let mut r = robot();
        let mut unknown = command(MotionKind::Move, palm([0.5, 0.0, 0.7]));
        unknown.kind = 42;
        assert_eq!(
            run(&mut r, &unknown, false, 0),
            Done::Refused(RobotFault::InvalidCommand)
        );
        let mut other = command(MotionKind::Move, palm([0.5, 0.0, 0.7]));
        other.schema_version = SCHEMA_VERSION + 1;
        assert_eq!(
            run(&mut r, &other, false, 0),
            Done::Refused(RobotFault::InvalidCommand)
        );
        assert_eq!(at(&r), START);
    }

    #[test]
    fn stop_and_anything_after_the_grasp_hold_still() {
        let mut r = robot();
        // The pose of a `Stop` is ignored, even a non-finite one.
        let mut stop = command(MotionKind::Stop, palm([0.5, 0.0, 0.7]));
        stop.world_from_palm.translation[0] = f64::NAN;
        assert_eq!(run(&mut r, &stop, false, 0), Done::Held);
        assert_eq!(
            run(
                &mut r,
                &command(MotionKind::Move, palm([0.5, 0.0, 0.7])),
                true,
                0
            ),
            Done::Held
        );
        assert_eq!(at(&r), START);
    }

    #[test]
    fn a_command_taken_up_after_its_deadline_is_refused_without_motion() {
        // A robot held up past a command's deadline (the rt-loop has stopped waiting and is in
        // the safe state) must not execute it late: found by a grasp that closed the gripper
        // after the safe stop once a stalled sim-robot went on (tests/faults.rs).
        for kind in [MotionKind::Move, MotionKind::Grasp] {
            let mut r = robot();
            let late = MotionCommand::new(1, 0, kind, palm([0.5, 0.0, 0.7]), 1_000);
            assert_eq!(
                run(&mut r, &late, false, 1_001),
                Done::Refused(RobotFault::GoalFailed),
                "{kind:?}"
            );
            assert_eq!(at(&r), START, "no motion");
            let done = run(&mut r, &late, false, 1_000);
            assert!(
                matches!(
                    (kind, done),
                    (MotionKind::Grasp, Done::Closed(_)) | (MotionKind::Move, Done::Moved)
                ),
                "at its deadline it still may: {done:?}"
            );
        }
    }
}
