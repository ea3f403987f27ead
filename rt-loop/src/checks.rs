//! What the rt-loop accepts: its checks of the spline states, poses, targets and robot answers
//! it receives, as plain functions of their inputs (no shared memory, no clock of their own),
//! each giving the [`Rejection`] that ends the episode in the safe state.
//!
//! None allocates: reasons are formatted into fixed-capacity strings.

use core::fmt::Write as _;

use dlo_core::grasp::control_step;
use dlo_core::pose::{Palm, Pose, World};
use dlo_ipc::convert::{pose_from_wire, pose_to_wire};
use shm_schema::{
    CycleOutcome, FrameHeader, MotionKind, Pose7, RobotState, SplineState, SplineStatus,
    MAX_CONTROL_POINTS, SCHEMA_VERSION,
};

use crate::Reason;

/// Why an input was refused: the outcome it ends the episode with, and what was wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct Rejection {
    /// The kind of failure.
    pub outcome: CycleOutcome,
    /// What was wrong (cut at the capacity of a cycle event's reason).
    pub reason: Reason,
}

/// A rejection with the reason formatted from `reason`.
pub fn reject(outcome: CycleOutcome, reason: core::fmt::Arguments) -> Rejection {
    let mut r = Reason::new();
    if r.write_fmt(reason).is_err() {
        // Cut at the capacity: keep what fitted.
    }
    Rejection { outcome, reason: r }
}

/// What a well-formed spline state says of its estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Estimate {
    /// The quality gate accepted it: it may be planned from and grasped.
    Accepted,
    /// The quality gate refused it (`checks`: the [`shm_schema::quality`] bits): it may be
    /// planned from for a recovery view, never grasped.
    Rejected {
        /// Which checks failed.
        checks: u32,
    },
}

/// Whether the spline state of frame `frame_id` may be used: status `Initialised`, `Refined`
/// or `Rejected` (then only for a recovery view), this schema version, a clamped cubic's knot
/// count, finite control points, knots and grasp poses, and a grasp.
pub fn check_spline_state(state: &SplineState, frame_id: u64) -> Result<Estimate, Rejection> {
    let id = frame_id;
    let estimate = match state.status() {
        Ok(SplineStatus::Initialised | SplineStatus::Refined) => Estimate::Accepted,
        Ok(SplineStatus::Rejected) => Estimate::Rejected {
            checks: state.rejected,
        },
        Ok(SplineStatus::Invalid) => {
            return Err(reject(
                CycleOutcome::InvalidSpline,
                format_args!("the optimiser found no usable spline at frame {id}"),
            ));
        }
        Err(_) => {
            return Err(reject(
                CycleOutcome::InvalidSpline,
                format_args!("spline state of frame {id} has status {}", state.status),
            ));
        }
    };
    let n = state.n_control as usize;
    if state.schema_version != SCHEMA_VERSION
        || n < 4
        || state.n_knots as usize != n + 4
        || n > MAX_CONTROL_POINTS
    {
        return Err(reject(
            CycleOutcome::InvalidSpline,
            format_args!(
                "spline state of frame {id}: {n} control points, {} knots",
                state.n_knots
            ),
        ));
    }
    let finite = state
        .control_points()
        .iter()
        .flatten()
        .all(|v| v.is_finite())
        && state.knots().iter().all(|v| v.is_finite())
        && state.grasp.world_from_palm.is_finite()
        && state.grasp.hover_world_from_palm.is_finite();
    if !finite {
        return Err(reject(
            CycleOutcome::NonFinite,
            format_args!("spline state of frame {id} is not finite"),
        ));
    }
    if !state.grasp.is_valid() {
        return Err(reject(
            CycleOutcome::InvalidSpline,
            format_args!("spline state of frame {id} has no grasp"),
        ));
    }
    Ok(estimate)
}

/// The safe stop of an estimate of frame `frame_id` that the quality gate refused (`checks`)
/// with no recovery view left.
pub fn refused_estimate(checks: u32, frame_id: u64) -> Rejection {
    let mut r = Reason::new();
    let _ = write!(
        r,
        "the quality gate refused the estimate of frame {frame_id}, no recovery view left:"
    );
    let mut names = shm_schema::quality::names(checks).peekable();
    if names.peek().is_none() {
        let _ = write!(r, " checks {checks:#x}");
    }
    let mut first = true;
    for name in names {
        // Cut at the capacity: keep what fitted.
        let _ = write!(r, "{}{name}", if first { " " } else { ", " });
        first = false;
    }
    Rejection {
        outcome: CycleOutcome::Rejected,
        reason: r,
    }
}

/// Whether a camera frame's pose may be used: finite.
pub fn check_frame(frame: &FrameHeader) -> Result<(), Rejection> {
    if !frame.world_from_camera.is_finite() {
        return Err(reject(
            CycleOutcome::NonFinite,
            format_args!("frame {} has a non-finite camera pose", frame.frame_id),
        ));
    }
    Ok(())
}

/// Whether a robot state stamped `stamp_ns` is young enough at `now_ns` to plan from.
pub fn check_pose_age(stamp_ns: u64, now_ns: u64, max_age_ms: u64) -> Result<(), Rejection> {
    let age_ms = now_ns.saturating_sub(stamp_ns) / 1_000_000;
    if age_ms > max_age_ms {
        return Err(reject(
            CycleOutcome::StalePose,
            format_args!("the robot's pose is {age_ms} ms old (limit {max_age_ms} ms)"),
        ));
    }
    Ok(())
}

/// The control law's next palm pose, `gamma` of the way from the robot's reported pose
/// `current` to the `hover` target; both must be finite unit poses, and so must the result.
pub fn plan_step(current: &Pose7, hover: &Pose7, gamma: f64) -> Result<Pose7, Rejection> {
    let current: Pose<World, Palm> = pose_from_wire(current, "RobotState::world_from_palm")
        .map_err(|_| {
            reject(
                CycleOutcome::NonFinite,
                format_args!("the robot's reported pose is not a finite unit pose"),
            )
        })?;
    let target: Pose<World, Palm> = pose_from_wire(hover, "GraspState::hover_world_from_palm")
        .map_err(|_| {
            reject(
                CycleOutcome::NonFinite,
                format_args!("the hover target is not a finite unit pose"),
            )
        })?;
    let command = pose_to_wire(&control_step(&current, &target, gamma));
    if !command.is_finite() {
        return Err(reject(
            CycleOutcome::NonFinite,
            format_args!("the control law gave a non-finite pose"),
        ));
    }
    Ok(command)
}

/// Whether `pose`'s position lies in the box `min..=max` (a non-finite position does not).
pub fn check_workspace(pose: &Pose7, min: &[f64; 3], max: &[f64; 3]) -> Result<(), Rejection> {
    let t = pose.translation;
    if !(0..3).all(|i| t[i] >= min[i] && t[i] <= max[i]) {
        return Err(reject(
            CycleOutcome::OutOfWorkspace,
            format_args!(
                "target ({:.3}, {:.3}, {:.3}) m is outside the workspace",
                t[0], t[1], t[2]
            ),
        ));
    }
    Ok(())
}

/// Whether a robot state is of this schema version (checked for every state received).
pub fn check_robot_schema(state: &RobotState) -> Result<(), Rejection> {
    if state.schema_version != SCHEMA_VERSION {
        return Err(reject(
            CycleOutcome::RobotFault,
            format_args!("robot state of schema version {}", state.schema_version),
        ));
    }
    Ok(())
}

/// Whether the robot's answer `state` to command `seq` of `kind` completes it: no fault (the
/// fault is named), the gripper closed after a grasp, a finite reported pose.
pub fn check_robot_answer(state: &RobotState, seq: u64, kind: MotionKind) -> Result<(), Rejection> {
    if state.fault != 0 {
        let name = match state.fault() {
            Ok(Some(fault)) => fault.name(),
            _ => "unknown fault code",
        };
        return Err(reject(
            CycleOutcome::RobotFault,
            format_args!(
                "the robot refused command {seq}: {name} (fault {})",
                state.fault
            ),
        ));
    }
    if kind == MotionKind::Grasp && !state.is_gripper_closed() {
        return Err(reject(
            CycleOutcome::RobotFault,
            format_args!("the gripper did not close for command {seq}"),
        ));
    }
    if !state.world_from_palm.is_finite() {
        return Err(reject(
            CycleOutcome::NonFinite,
            format_args!("the robot reported a non-finite pose"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::{GraspState, ImageEncoding, RobotFault};

    /// A palm pose at `t`, pointing down (180° about x).
    fn palm(t: [f64; 3]) -> Pose7 {
        Pose7 {
            translation: t,
            rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
        }
    }

    /// A valid refined state of frame 3: four control points on a line, a grasp.
    fn state() -> SplineState {
        let knots = [0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
        let control = [
            [0.4, 0.0, 0.5],
            [0.5, 0.0, 0.5],
            [0.6, 0.0, 0.5],
            [0.7, 0.0, 0.5],
        ];
        let mut s = SplineState::from_parts(&knots, &control).unwrap();
        s.status = SplineStatus::Refined.as_u32();
        s.set_frame_ids(&[0, 1, 2, 3]).unwrap();
        s.grasp = GraspState::new(
            [0.55, 0.0, 0.5],
            0.0,
            palm([0.55, 0.0, 0.5]),
            palm([0.55, 0.0, 0.6]),
        );
        s
    }

    fn refused<T: core::fmt::Debug>(r: Result<T, Rejection>) -> (CycleOutcome, String) {
        let r = r.unwrap_err();
        (r.outcome, r.reason.as_str().to_string())
    }

    #[test]
    fn a_valid_spline_state_is_accepted() {
        assert_eq!(check_spline_state(&state(), 3), Ok(Estimate::Accepted));
        let mut initialised = state();
        initialised.status = SplineStatus::Initialised.as_u32();
        assert_eq!(check_spline_state(&initialised, 3), Ok(Estimate::Accepted));
    }

    #[test]
    fn a_rejected_estimate_is_well_formed_but_refused_with_its_checks_named() {
        use shm_schema::quality;
        let mut s = state();
        s.status = SplineStatus::Rejected.as_u32();
        s.rejected = quality::PARALLAX | quality::VIEW_RESIDUAL;
        assert_eq!(
            check_spline_state(&s, 3),
            Ok(Estimate::Rejected {
                checks: quality::PARALLAX | quality::VIEW_RESIDUAL
            })
        );
        let stop = refused_estimate(s.rejected, 3);
        assert_eq!(stop.outcome, CycleOutcome::Rejected);
        assert_eq!(
            stop.reason.as_str(),
            "the quality gate refused the estimate of frame 3, no recovery view left: no parallax, a view disagrees"
        );
        // A rejected state must still be well-formed to be planned from.
        s.grasp = GraspState::NONE;
        assert_eq!(
            refused(check_spline_state(&s, 3)).0,
            CycleOutcome::InvalidSpline
        );
    }

    #[test]
    fn an_invalid_spline_state_is_refused_naming_the_frame() {
        let mut s = state();
        s.status = SplineStatus::Invalid.as_u32();
        assert_eq!(
            refused(check_spline_state(&s, 3)),
            (
                CycleOutcome::InvalidSpline,
                "the optimiser found no usable spline at frame 3".into()
            )
        );
        s.status = 0;
        assert_eq!(
            refused(check_spline_state(&s, 3)),
            (
                CycleOutcome::InvalidSpline,
                "spline state of frame 3 has status 0".into()
            )
        );
    }

    #[test]
    fn a_malformed_spline_state_is_refused() {
        let mut s = state();
        s.n_knots = 7;
        assert_eq!(
            refused(check_spline_state(&s, 3)),
            (
                CycleOutcome::InvalidSpline,
                "spline state of frame 3: 4 control points, 7 knots".into()
            )
        );
        let mut s = state();
        s.n_control = 3;
        s.n_knots = 7;
        assert_eq!(
            refused(check_spline_state(&s, 3)).0,
            CycleOutcome::InvalidSpline
        );
        let mut s = state();
        s.n_control = (MAX_CONTROL_POINTS + 1) as u32;
        s.n_knots = s.n_control + 4;
        assert_eq!(
            refused(check_spline_state(&s, 3)).0,
            CycleOutcome::InvalidSpline
        );
        let mut s = state();
        s.schema_version = SCHEMA_VERSION + 1;
        assert_eq!(
            refused(check_spline_state(&s, 3)).0,
            CycleOutcome::InvalidSpline
        );
        let mut s = state();
        s.grasp = GraspState::NONE;
        assert_eq!(
            refused(check_spline_state(&s, 3)),
            (
                CycleOutcome::InvalidSpline,
                "spline state of frame 3 has no grasp".into()
            )
        );
    }

    #[test]
    fn a_non_finite_value_anywhere_in_a_spline_state_is_refused() {
        let edits: [fn(&mut SplineState); 5] = [
            |s| s.control_points[2][1] = f64::NAN,
            |s| s.knots[7] = f64::INFINITY,
            |s| s.grasp.world_from_palm.translation[0] = f64::NAN,
            |s| s.grasp.hover_world_from_palm.rotation_xyzw[3] = f64::NEG_INFINITY,
            |s| s.control_points[0][0] = f64::NEG_INFINITY,
        ];
        for (k, edit) in edits.iter().enumerate() {
            let mut s = state();
            edit(&mut s);
            assert_eq!(
                refused(check_spline_state(&s, 3)),
                (
                    CycleOutcome::NonFinite,
                    "spline state of frame 3 is not finite".into()
                ),
                "edit {k}"
            );
        }
        // Beyond the used length, the arrays do not count.
        let mut s = state();
        s.control_points[10][0] = f64::NAN;
        assert_eq!(check_spline_state(&s, 3), Ok(Estimate::Accepted));
    }

    #[test]
    fn the_workspace_is_a_closed_box() {
        let (lo, hi) = ([0.0, -0.5, 0.3], [1.0, 0.5, 1.2]);
        assert_eq!(check_workspace(&palm([0.5, 0.0, 0.8]), &lo, &hi), Ok(()));
        assert_eq!(check_workspace(&palm(lo), &lo, &hi), Ok(()));
        assert_eq!(check_workspace(&palm(hi), &lo, &hi), Ok(()));
        assert_eq!(
            refused(check_workspace(&palm([0.5, 0.0, 1.25]), &lo, &hi)),
            (
                CycleOutcome::OutOfWorkspace,
                "target (0.500, 0.000, 1.250) m is outside the workspace".into()
            )
        );
        for t in [
            [-0.001, 0.0, 0.8],
            [0.5, 0.51, 0.8],
            [0.5, 0.0, 0.29],
            [f64::NAN, 0.0, 0.8],
            [0.5, f64::INFINITY, 0.8],
        ] {
            assert_eq!(
                refused(check_workspace(&palm(t), &lo, &hi)).0,
                CycleOutcome::OutOfWorkspace,
                "{t:?}"
            );
        }
    }

    #[test]
    fn a_pose_older_than_the_limit_is_stale() {
        let ms = 1_000_000;
        assert_eq!(check_pose_age(100 * ms, 150 * ms, 50), Ok(()));
        assert_eq!(
            refused(check_pose_age(100 * ms, 151 * ms, 50)),
            (
                CycleOutcome::StalePose,
                "the robot's pose is 51 ms old (limit 50 ms)".into()
            )
        );
        // A stamp from the future (another clock) is not stale, it is 0 ms old.
        assert_eq!(check_pose_age(200 * ms, 150 * ms, 50), Ok(()));
    }

    #[test]
    fn the_plan_goes_gamma_of_the_way_and_refuses_non_unit_poses() {
        let step = plan_step(&palm([0.0, 0.0, 1.0]), &palm([0.4, 0.0, 0.6]), 0.25).unwrap();
        for (got, expected) in step.translation.iter().zip([0.1, 0.0, 0.9]) {
            assert!((got - expected).abs() < 1e-12, "{step:?}");
        }
        let mut bad = palm([0.0, 0.0, 1.0]);
        bad.rotation_xyzw = [1.0, 1.0, 0.0, 0.0];
        let r = plan_step(&bad, &palm([0.4, 0.0, 0.6]), 0.25).unwrap_err();
        assert_eq!(r.outcome, CycleOutcome::NonFinite);
        assert_eq!(
            r.reason.as_str(),
            "the robot's reported pose is not a finite unit pose"
        );
        let r = plan_step(&palm([0.0, 0.0, 1.0]), &palm([f64::NAN, 0.0, 0.6]), 0.25).unwrap_err();
        assert_eq!(
            r.reason.as_str(),
            "the hover target is not a finite unit pose"
        );
        let r = plan_step(&palm([0.0, 0.0, 1.0]), &palm([0.4, 0.0, 0.6]), f64::NAN).unwrap_err();
        assert_eq!(r.reason.as_str(), "the control law gave a non-finite pose");
    }

    #[test]
    fn a_frame_with_a_non_finite_pose_is_refused() {
        let camera = Default::default();
        let mut frame = FrameHeader::new(
            4,
            0,
            64,
            48,
            ImageEncoding::Rgb8,
            palm([0.5, 0.0, 1.0]),
            camera,
        );
        assert_eq!(check_frame(&frame), Ok(()));
        frame.world_from_camera.rotation_xyzw[0] = f64::NAN;
        assert_eq!(
            refused(check_frame(&frame)),
            (
                CycleOutcome::NonFinite,
                "frame 4 has a non-finite camera pose".into()
            )
        );
    }

    #[test]
    fn the_robots_answer_names_its_fault() {
        let answer = |fault: u32, closed: bool| {
            RobotState::new(0, 5, palm([0.5, 0.0, 0.8]), false, closed, fault)
        };
        assert_eq!(
            check_robot_answer(&answer(0, false), 5, MotionKind::Move),
            Ok(())
        );
        assert_eq!(
            refused(check_robot_answer(
                &answer(RobotFault::OutOfReach.as_u32(), false),
                5,
                MotionKind::Move
            )),
            (
                CycleOutcome::RobotFault,
                "the robot refused command 5: out of reach (fault 1)".into()
            )
        );
        assert_eq!(
            refused(check_robot_answer(
                &answer(RobotFault::InvalidCommand.as_u32(), false),
                5,
                MotionKind::Move
            ))
            .1,
            "the robot refused command 5: invalid command (fault 2)"
        );
        assert_eq!(
            refused(check_robot_answer(&answer(99, false), 5, MotionKind::Move)).1,
            "the robot refused command 5: unknown fault code (fault 99)"
        );
        // A grasp must close the gripper.
        assert_eq!(
            check_robot_answer(&answer(0, true), 5, MotionKind::Grasp),
            Ok(())
        );
        assert_eq!(
            refused(check_robot_answer(&answer(0, false), 5, MotionKind::Grasp)),
            (
                CycleOutcome::RobotFault,
                "the gripper did not close for command 5".into()
            )
        );
        let mut lost = answer(0, false);
        lost.world_from_palm.translation[2] = f64::NAN;
        assert_eq!(
            refused(check_robot_answer(&lost, 5, MotionKind::Move)),
            (
                CycleOutcome::NonFinite,
                "the robot reported a non-finite pose".into()
            )
        );
    }

    #[test]
    fn a_robot_state_of_another_schema_is_a_fault() {
        let mut state = RobotState::default();
        assert_eq!(check_robot_schema(&state), Ok(()));
        state.schema_version = 7;
        assert_eq!(
            refused(check_robot_schema(&state)),
            (
                CycleOutcome::RobotFault,
                "robot state of schema version 7".into()
            )
        );
    }

    #[test]
    fn a_long_reason_keeps_the_pieces_that_fitted() {
        let (a, b) = ("a".repeat(100), "b".repeat(100));
        let r = reject(CycleOutcome::PeerLost, format_args!("{a}{b}"));
        assert_eq!(r.reason.as_str(), a);
    }
}
