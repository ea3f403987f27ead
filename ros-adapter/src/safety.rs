//! The adapter's own goal checks, independent of the rt-loop's: what leaves for the robot is
//! decided here and nowhere else.
//!
//! A motion command becomes a hand goal only if it is of this schema version and a known kind,
//! its palm pose is finite with a unit quaternion, its position lies inside the graph file's
//! workspace box (`[rt_loop] workspace_min/max`, inclusive) and it is at most the step limit
//! (`[ros] max_step_m`) from where the palm was last reported. Anything else is a [`Refusal`]:
//! no goal is published and the robot state carries its [`RobotFault`]. The rt-loop checks the
//! box too; this check holds even if the rt-loop (or whatever else writes the motion-command
//! service) is wrong.
//!
//! ```
//! use ros_adapter::safety::{GoalLimits, Refusal};
//! use shm_schema::{MotionCommand, MotionKind, Pose7};
//!
//! let limits = GoalLimits { workspace_min: [0.0; 3], workspace_max: [1.0; 3], max_step_m: 0.3 };
//! let mut pose = Pose7::IDENTITY;
//! pose.translation = [0.5, 0.5, 0.5];
//! let command = MotionCommand::new(1, 0, MotionKind::Move, pose, 0);
//! assert!(limits.check(&command, [0.5, 0.5, 0.4]).is_ok());
//! assert!(matches!(limits.check(&command, [0.0, 0.0, 0.0]), Err(Refusal::StepTooLarge { .. })));
//! ```

use dlo_core::pose::{Palm, Pose, World};
use dlo_ipc::convert::pose_from_wire;
use shm_schema::{MotionCommand, MotionKind, RobotFault, SCHEMA_VERSION};

/// The limits a goal must keep.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GoalLimits {
    /// Lower corner of the box the palm may be sent into (m, map).
    pub workspace_min: [f64; 3],
    /// Upper corner.
    pub workspace_max: [f64; 3],
    /// The farthest one goal may move the palm (m).
    pub max_step_m: f64,
}

/// Why a command was not sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// Another schema version, an unknown kind, a non-finite pose or not a unit quaternion.
    #[error("command {seq}: {reason}")]
    Invalid {
        /// The command.
        seq: u64,
        /// What is wrong.
        reason: String,
    },
    /// The palm target is outside the workspace box.
    #[error("command {seq}: target ({:.3}, {:.3}, {:.3}) m is outside the workspace", target[0], target[1], target[2])]
    OutsideWorkspace {
        /// The command.
        seq: u64,
        /// The target position.
        target: [f64; 3],
    },
    /// The palm would move farther than the step limit.
    #[error("command {seq}: a step of {step_m:.3} m exceeds the limit of {max_step_m:.3} m")]
    StepTooLarge {
        /// The command.
        seq: u64,
        /// The distance asked for.
        step_m: f64,
        /// The limit.
        max_step_m: f64,
    },
}

impl Refusal {
    /// The fault the robot state reports for it.
    pub fn fault(&self) -> RobotFault {
        match self {
            Refusal::Invalid { .. } => RobotFault::InvalidCommand,
            Refusal::OutsideWorkspace { .. } => RobotFault::OutsideWorkspace,
            Refusal::StepTooLarge { .. } => RobotFault::StepTooLarge,
        }
    }
}

/// What a checked command asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Checked {
    /// Stop: nothing is sent.
    Stop,
    /// Send the palm there (gripper open).
    Move(Pose<World, Palm>),
    /// Send the palm there, then close the gripper.
    Grasp(Pose<World, Palm>),
}

impl GoalLimits {
    /// Whether `p` (m, map) lies in the workspace box (its faces included).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|i| self.workspace_min[i] <= p[i] && p[i] <= self.workspace_max[i])
    }

    /// Checks `command` against the limits, the palm last reported at `palm_m`.
    pub fn check(&self, command: &MotionCommand, palm_m: [f64; 3]) -> Result<Checked, Refusal> {
        let seq = command.seq;
        let invalid = |reason: String| Refusal::Invalid { seq, reason };
        if command.schema_version != SCHEMA_VERSION {
            return Err(invalid(format!(
                "schema version {} (this adapter speaks {SCHEMA_VERSION})",
                command.schema_version
            )));
        }
        let kind = command.kind().map_err(|e| invalid(e.to_string()))?;
        if kind == MotionKind::Stop {
            return Ok(Checked::Stop);
        }
        let target: Pose<World, Palm> =
            pose_from_wire(&command.world_from_palm, "MotionCommand::world_from_palm")
                .map_err(|e| invalid(e.to_string()))?;
        let p = target.translation_array();
        if !self.contains(p) {
            return Err(Refusal::OutsideWorkspace { seq, target: p });
        }
        let step_m = (0..3)
            .map(|i| (p[i] - palm_m[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        // Written so that a NaN palm position refuses too.
        if step_m.is_nan() || step_m > self.max_step_m {
            return Err(Refusal::StepTooLarge {
                seq,
                step_m,
                max_step_m: self.max_step_m,
            });
        }
        Ok(match kind {
            MotionKind::Grasp => Checked::Grasp(target),
            _ => Checked::Move(target),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::Pose7;

    const LIMITS: GoalLimits = GoalLimits {
        workspace_min: [0.0, -0.5, 0.3],
        workspace_max: [1.0, 0.5, 1.3],
        max_step_m: 0.25,
    };
    const PALM: [f64; 3] = [0.5, 0.0, 0.8];

    fn command(kind: MotionKind, t: [f64; 3]) -> MotionCommand {
        let pose = Pose7 {
            translation: t,
            rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
        };
        MotionCommand::new(4, 0, kind, pose, 0)
    }

    #[test]
    fn a_goal_inside_the_box_and_the_step_passes() {
        let c = command(MotionKind::Move, [0.6, 0.1, 0.7]);
        match LIMITS.check(&c, PALM).unwrap() {
            Checked::Move(p) => assert_eq!(p.translation_array(), [0.6, 0.1, 0.7]),
            other => panic!("{other:?}"),
        }
        let c = command(MotionKind::Grasp, [0.5, 0.0, 0.6]);
        assert!(matches!(LIMITS.check(&c, PALM), Ok(Checked::Grasp(_))));
        // The box is inclusive: its corner is allowed.
        let c = command(MotionKind::Move, [0.5, 0.0, 1.05]);
        assert!(LIMITS.check(&c, PALM).is_ok());
    }

    #[test]
    fn a_goal_outside_the_box_is_refused_on_every_axis() {
        for t in [
            [-0.01, 0.0, 0.8],
            [1.01, 0.0, 0.8],
            [0.5, -0.51, 0.8],
            [0.5, 0.51, 0.8],
            [0.5, 0.0, 0.29],
            [0.5, 0.0, 1.31],
        ] {
            let e = LIMITS.check(&command(MotionKind::Move, t), t).unwrap_err();
            assert_eq!(e, Refusal::OutsideWorkspace { seq: 4, target: t });
            assert_eq!(e.fault(), RobotFault::OutsideWorkspace);
        }
    }

    #[test]
    fn a_goal_beyond_the_step_limit_is_refused() {
        let e = LIMITS
            .check(&command(MotionKind::Move, [0.8, 0.0, 0.8]), PALM)
            .unwrap_err();
        match e {
            Refusal::StepTooLarge { step_m, .. } => assert!((step_m - 0.3).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
        assert_eq!(e.fault(), RobotFault::StepTooLarge);
        assert!(
            e.to_string()
                .contains("0.300 m exceeds the limit of 0.250 m"),
            "{e}"
        );
        // An unknown palm position (NaN) refuses every step.
        let e = LIMITS
            .check(&command(MotionKind::Move, PALM), [f64::NAN; 3])
            .unwrap_err();
        assert!(matches!(e, Refusal::StepTooLarge { .. }));
    }

    #[test]
    fn invalid_commands_are_refused_and_stop_passes_whatever_its_pose() {
        let mut c = command(MotionKind::Move, PALM);
        c.world_from_palm.translation[0] = f64::NAN;
        assert_eq!(
            LIMITS.check(&c, PALM).unwrap_err().fault(),
            RobotFault::InvalidCommand
        );
        let mut c = command(MotionKind::Move, PALM);
        c.world_from_palm.rotation_xyzw = [0.0, 0.0, 0.0, 2.0];
        assert!(matches!(
            LIMITS.check(&c, PALM),
            Err(Refusal::Invalid { .. })
        ));
        let mut c = command(MotionKind::Move, PALM);
        c.kind = 42;
        assert!(matches!(
            LIMITS.check(&c, PALM),
            Err(Refusal::Invalid { .. })
        ));
        let mut c = command(MotionKind::Move, PALM);
        c.schema_version += 1;
        assert!(matches!(
            LIMITS.check(&c, PALM),
            Err(Refusal::Invalid { .. })
        ));
        let mut c = command(MotionKind::Stop, [9.0; 3]);
        c.world_from_palm.translation[0] = f64::NAN;
        assert_eq!(LIMITS.check(&c, PALM), Ok(Checked::Stop));
    }
}
