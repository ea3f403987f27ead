//! Motion commands from the rt-loop to the robot (ros-adapter or simulator) and the robot state
//! coming back.

use iceoryx2::prelude::ZeroCopySend;

use crate::geometry::Pose7;
use crate::kinds::{MotionKind, RobotFault};
use crate::{flag, SchemaError, SCHEMA_VERSION};

/// A command to the robot.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/MotionCommand/v2")]
pub struct MotionCommand {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// A [`MotionKind`] value.
    pub kind: u32,
    /// Sequence number of the command, increasing by one; echoed in [`RobotState::last_done_seq`].
    pub seq: u64,
    /// Monotonic stamp when the command was issued, nanoseconds.
    pub stamp_ns: u64,
    /// Monotonic stamp by which the motion must be done, nanoseconds; the robot stops and
    /// reports a fault if it is not.
    pub deadline_ns: u64,
    /// `frame_id` of the latest camera frame the command stems from.
    pub frame_id: u64,
    /// Target pose of `hand_palm_link` in the world (ignored for [`MotionKind::Stop`]).
    pub world_from_palm: Pose7,
}

impl MotionCommand {
    /// A command of the current schema version; `frame_id` is 0, set it if the command stems
    /// from a frame.
    pub fn new(
        seq: u64,
        stamp_ns: u64,
        kind: MotionKind,
        world_from_palm: Pose7,
        deadline_ns: u64,
    ) -> Self {
        MotionCommand {
            schema_version: SCHEMA_VERSION,
            kind: kind.as_u32(),
            seq,
            stamp_ns,
            deadline_ns,
            frame_id: 0,
            world_from_palm,
        }
    }

    /// The kind, checked.
    pub fn kind(&self) -> Result<MotionKind, SchemaError> {
        MotionKind::try_from(self.kind)
    }
}

impl Default for MotionCommand {
    /// All zeros except `schema_version`; `kind` is 0, which is invalid until set.
    fn default() -> Self {
        MotionCommand {
            schema_version: SCHEMA_VERSION,
            kind: 0,
            seq: 0,
            stamp_ns: 0,
            deadline_ns: 0,
            frame_id: 0,
            world_from_palm: Pose7::IDENTITY,
        }
    }
}

/// The robot's state as reported by the ros-adapter or the simulator.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/RobotState/v2")]
pub struct RobotState {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Fault code of the robot: 0 means no fault, else a [`RobotFault`]. Any other value puts
    /// the rt-loop into the safe state.
    pub fault: u32,
    /// Monotonic stamp of the state, nanoseconds.
    pub stamp_ns: u64,
    /// `seq` of the last [`MotionCommand`] completed (0: none yet).
    pub last_done_seq: u64,
    /// Pose of `hand_palm_link` in the world.
    pub world_from_palm: Pose7,
    /// 1 while the arm or base moves, else 0.
    pub moving: u32,
    /// 1 if the gripper is closed, else 0.
    pub gripper_closed: u32,
}

impl RobotState {
    /// A state of the current schema version.
    pub fn new(
        stamp_ns: u64,
        last_done_seq: u64,
        world_from_palm: Pose7,
        moving: bool,
        gripper_closed: bool,
        fault: u32,
    ) -> Self {
        RobotState {
            schema_version: SCHEMA_VERSION,
            fault,
            stamp_ns,
            last_done_seq,
            world_from_palm,
            moving: flag(moving),
            gripper_closed: flag(gripper_closed),
        }
    }

    /// Whether the robot moves.
    pub fn is_moving(&self) -> bool {
        self.moving != 0
    }

    /// Whether the gripper is closed.
    pub fn is_gripper_closed(&self) -> bool {
        self.gripper_closed != 0
    }

    /// Whether the robot reports a fault.
    pub fn has_fault(&self) -> bool {
        self.fault != 0
    }

    /// The fault the robot reports: `Ok(None)` for none, an error for a code that is not a
    /// [`RobotFault`].
    pub fn fault(&self) -> Result<Option<RobotFault>, SchemaError> {
        match self.fault {
            0 => Ok(None),
            code => RobotFault::try_from(code).map(Some),
        }
    }
}

impl Default for RobotState {
    /// All zeros except `schema_version`; the pose is the identity.
    fn default() -> Self {
        RobotState::new(0, 0, Pose7::IDENTITY, false, false, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constructors_fill_every_field() {
        let c = MotionCommand::new(3, 10, MotionKind::Grasp, Pose7::IDENTITY, 99);
        assert_eq!(c.schema_version, SCHEMA_VERSION);
        assert_eq!(c.kind(), Ok(MotionKind::Grasp));
        assert_eq!(
            (c.seq, c.stamp_ns, c.deadline_ns, c.frame_id),
            (3, 10, 99, 0)
        );

        let mut bad = c;
        bad.kind = 42;
        assert_eq!(
            bad.kind(),
            Err(SchemaError::InvalidEnumValue {
                enum_name: "MotionKind",
                value: 42
            })
        );

        let r = RobotState::new(5, 3, Pose7::IDENTITY, true, false, 0);
        assert!(r.is_moving() && !r.is_gripper_closed() && !r.has_fault());
        assert_eq!((r.moving, r.gripper_closed), (1, 0));
        assert_eq!(r.fault(), Ok(None));
        let r = RobotState::new(5, 3, Pose7::IDENTITY, false, true, 17);
        assert!(!r.is_moving() && r.is_gripper_closed() && r.has_fault());
        assert!(r.fault().is_err());
        let r = RobotState::new(5, 3, Pose7::IDENTITY, false, false, 1);
        assert_eq!(r.fault(), Ok(Some(RobotFault::OutOfReach)));
    }
}
