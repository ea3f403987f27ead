//! The enums carried in `u32` fields.
//!
//! A message field read from shared memory may hold any bit pattern, so enum-valued fields are
//! stored as `u32` and converted with `TryFrom<u32>`; the error names the enum and the value.
//! Values start at 1: zero (untouched memory) is never valid.

use crate::SchemaError;

macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal, )+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $value, )+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];

            /// The value as stored in shared memory.
            pub const fn as_u32(self) -> u32 {
                self as u32
            }
        }

        impl From<$name> for u32 {
            fn from(value: $name) -> u32 {
                value as u32
            }
        }

        impl TryFrom<u32> for $name {
            type Error = SchemaError;

            fn try_from(value: u32) -> Result<Self, SchemaError> {
                match value {
                    $( $value => Ok($name::$variant), )+
                    _ => Err(SchemaError::InvalidEnumValue {
                        enum_name: stringify!($name),
                        value,
                    }),
                }
            }
        }
    };
}

wire_enum! {
    /// Pixel encoding of a camera frame ([`crate::FrameHeader::encoding`]).
    pub enum ImageEncoding {
        /// 3 bytes per pixel, red, green, blue.
        Rgb8 = 1,
        /// 1 byte per pixel, grey.
        Mono8 = 2,
    }
}

impl ImageEncoding {
    /// Bytes per pixel.
    pub const fn bytes_per_pixel(self) -> usize {
        match self {
            ImageEncoding::Rgb8 => 3,
            ImageEncoding::Mono8 => 1,
        }
    }
}

wire_enum! {
    /// What a [`crate::MaskHeader`] slice holds.
    pub enum MaskKind {
        /// Segmentation mask of the DLO: 0 background, 255 DLO.
        Mask = 1,
        /// One-pixel-wide skeleton of the mask: 0 background, 255 skeleton.
        Skeleton = 2,
    }
}

wire_enum! {
    /// What the `f32` values of a [`crate::DepthHeader`] slice mean.
    pub enum DepthKind {
        /// Relative depth (affine-invariant, unknown scale and shift).
        Depth = 1,
        /// Relative inverse depth (disparity), what Depth Anything V2 predicts.
        Disparity = 2,
    }
}

wire_enum! {
    /// What a [`crate::SimTruth`] holds.
    pub enum TruthKind {
        /// The true palm pose after the motion command `id` settled.
        Palm = 1,
        /// The true camera pose of camera frame `id`.
        Camera = 2,
        /// The true palm pose when the gripper closed for command `id`, and the verdict.
        Grasp = 3,
        /// The true camera pose of an image the simulated HSR streamed on ROS (`hsr-ros-sim`):
        /// `id` is the image's ROS header seq and `stamp_ns` the monotonic instant it was taken,
        /// by which [`crate::SimTruth::for_frame`] finds the camera frame it became.
        CameraImage = 4,
    }
}

wire_enum! {
    /// State of a [`crate::SplineState`].
    pub enum SplineStatus {
        /// Fitted from the first two frames (initialisation).
        Initialised = 1,
        /// Refined with at least one further frame.
        Refined = 2,
        /// The optimiser failed; the spline must not be used (rt-loop goes to a safe state).
        Invalid = 3,
        /// The quality gate refused the estimate ([`crate::SplineState::rejected`] says why):
        /// never grasped from; its spline and hover target stand only to plan a recovery view.
        Rejected = 4,
    }
}

wire_enum! {
    /// What a [`crate::MotionCommand`] asks for.
    pub enum MotionKind {
        /// Move the palm to `world_from_palm`, gripper open.
        Move = 1,
        /// Move the palm to `world_from_palm`, then close the gripper.
        Grasp = 2,
        /// Stop all motion and open the gripper (safe state); the pose is ignored.
        Stop = 3,
    }
}

wire_enum! {
    /// Phase of a look-and-move cycle that a [`crate::CycleEvent`] times.
    pub enum CyclePhase {
        /// Waiting for and receiving a camera frame.
        Capture = 1,
        /// Segmentation (mask, skeleton) and, for frame 0, relative depth.
        Perceive = 2,
        /// Spline initialisation or refinement.
        Optimise = 3,
        /// Control law: the next palm pose.
        Plan = 4,
        /// Executing a move command.
        Move = 5,
        /// The final grasp.
        Grasp = 6,
        /// Entering the safe state.
        SafeStop = 7,
        /// A whole cycle, from capture to the end of the move.
        Cycle = 8,
        /// Depth Anything V2's inference within a perception (the perception-worker's).
        DepthInference = 9,
        /// Grounding DINO's inference within a perception.
        DetectorInference = 10,
        /// The SAM 2 encoder's inference within a perception.
        EncoderInference = 11,
        /// The SAM 2 decoder's inference within a perception.
        DecoderInference = 12,
        /// The pre- and post-processing of all models of one perception together (resizes,
        /// normalisation, tokens, thresholds, upsampling): the interval starts with the frame's
        /// perception and lasts their sum.
        PrePostProcessing = 13,
    }
}

wire_enum! {
    /// How a phase ended ([`crate::CycleEvent::outcome`]).
    pub enum CycleOutcome {
        /// Finished in time with a valid result.
        Ok = 1,
        /// The phase's deadline passed.
        DeadlineMissed = 2,
        /// A peer process stopped responding or died.
        PeerLost = 3,
        /// The pose attached to a frame or state was too old.
        StalePose = 4,
        /// A NaN or infinity in an input or result.
        NonFinite = 5,
        /// The spline failed validation.
        InvalidSpline = 6,
        /// The commanded pose lies outside the robot's workspace.
        OutOfWorkspace = 7,
        /// The robot reported a fault.
        RobotFault = 8,
        /// The operator stopped the run (SIGINT/SIGTERM).
        Interrupted = 9,
        /// The perception found no DLO in the view, nor in the retries from the same pose.
        NoDetection = 10,
        /// The quality gate refused the estimate, and no recovery view was left.
        Rejected = 11,
    }
}

wire_enum! {
    /// Why the robot refused a motion command ([`crate::RobotState::fault`]; 0 there means no
    /// fault, so zero stays invalid here too). Any fault puts the rt-loop into the safe state.
    pub enum RobotFault {
        /// The commanded palm position is out of the arm's reach: refused, no motion.
        OutOfReach = 1,
        /// The command is not a finite pose, not a unit quaternion, of an unknown kind or of
        /// another schema version: refused, no motion.
        InvalidCommand = 2,
        /// The ros-adapter refused the command: the palm target lies outside the graph file's
        /// workspace box. No goal was sent.
        OutsideWorkspace = 3,
        /// The ros-adapter refused the command: the palm would move further in one step than
        /// its step limit (`[ros] max_step_m`). No goal was sent.
        StepTooLarge = 4,
        /// The robot's run-stop button is pressed: the ros-adapter is in the safe state.
        RunStop = 5,
        /// The hand camera fell silent (no image within `[ros] camera_timeout_ms`): the
        /// ros-adapter is in the safe state.
        CameraSilent = 6,
        /// The camera's or the palm's pose in the world could not be had from TF at the image
        /// stamp within `[ros] max_tf_age_ms` / `tf_wait_ms`: the ros-adapter is in the safe
        /// state.
        StaleTf = 7,
        /// The robot's side reported that a hand goal or gripper command failed, or did not
        /// report by the command's deadline: the ros-adapter is in the safe state. The
        /// simulated robot refuses with it, without motion, a command it takes up after the
        /// command's deadline.
        GoalFailed = 8,
        /// The ROS master stopped answering: the ros-adapter is in the safe state.
        MasterLost = 9,
        /// The wrist force sensor measured a contact force beyond `[ros] max_contact_force_n`
        /// (relative to its reading before the command) while a hand goal or gripper command
        /// was out: the ros-adapter is in the safe state.
        ContactForce = 10,
        /// The robot's driver fell silent: no joint states within `[ros]
        /// joint_states_timeout_ms`, or no wrist wrench within `wrench_timeout_ms`. The
        /// ros-adapter is in the safe state.
        RobotSilent = 11,
        /// A contact-guarded grasp (the method's `[grasp.descent]`) felt no contact down to
        /// `max_below_m` below the planned fingertips: the gripper stays open and nothing more
        /// moves. The estimate is higher than the table by more than the descent allows.
        NoContact = 12,
    }
}

impl RobotFault {
    /// What the fault means, for messages: `out of reach`, `invalid command`, …
    pub const fn name(self) -> &'static str {
        match self {
            RobotFault::OutOfReach => "out of reach",
            RobotFault::InvalidCommand => "invalid command",
            RobotFault::OutsideWorkspace => "outside the workspace",
            RobotFault::StepTooLarge => "step too large",
            RobotFault::RunStop => "run-stop pressed",
            RobotFault::CameraSilent => "camera silent",
            RobotFault::StaleTf => "stale TF",
            RobotFault::GoalFailed => "goal failed",
            RobotFault::MasterLost => "ROS master lost",
            RobotFault::ContactForce => "contact force",
            RobotFault::RobotSilent => "robot silent",
            RobotFault::NoContact => "no contact in the guarded descent",
        }
    }
}

impl core::fmt::Display for RobotFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<E>(all: &[E], name: &str, invalid: &[u32])
    where
        E: Copy + PartialEq + core::fmt::Debug + Into<u32> + TryFrom<u32, Error = SchemaError>,
    {
        let mut seen = Vec::new();
        for &e in all {
            let v: u32 = e.into();
            assert_ne!(v, 0, "{name}: zero must stay invalid");
            assert!(!seen.contains(&v), "{name}: duplicate value {v}");
            seen.push(v);
            assert_eq!(E::try_from(v), Ok(e));
        }
        for &v in invalid {
            let err = E::try_from(v).unwrap_err();
            match &err {
                SchemaError::InvalidEnumValue { enum_name, value } => {
                    assert_eq!(*enum_name, name);
                    assert_eq!(*value, v);
                }
                other => panic!("{name}: unexpected error {other:?}"),
            }
            let msg = err.to_string();
            assert!(msg.contains(name) && msg.contains(&v.to_string()), "{msg}");
        }
    }

    #[test]
    fn enum_values_are_pinned() {
        assert_eq!(ImageEncoding::Rgb8.as_u32(), 1);
        assert_eq!(ImageEncoding::Mono8.as_u32(), 2);
        assert_eq!(DepthKind::Depth.as_u32(), 1);
        assert_eq!(DepthKind::Disparity.as_u32(), 2);
        assert_eq!(MotionKind::Move.as_u32(), 1);
        assert_eq!(MotionKind::Grasp.as_u32(), 2);
        assert_eq!(MotionKind::Stop.as_u32(), 3);
        assert_eq!(CyclePhase::SafeStop.as_u32(), 7);
        assert_eq!(CycleOutcome::OutOfWorkspace.as_u32(), 7);
        assert_eq!(RobotFault::OutOfReach.as_u32(), 1);
        assert_eq!(RobotFault::InvalidCommand.as_u32(), 2);
        assert_eq!(RobotFault::OutsideWorkspace.as_u32(), 3);
        assert_eq!(RobotFault::StepTooLarge.as_u32(), 4);
        assert_eq!(RobotFault::RunStop.as_u32(), 5);
        assert_eq!(RobotFault::CameraSilent.as_u32(), 6);
        assert_eq!(RobotFault::StaleTf.as_u32(), 7);
        assert_eq!(RobotFault::GoalFailed.as_u32(), 8);
        assert_eq!(RobotFault::MasterLost.as_u32(), 9);
        assert_eq!(RobotFault::ContactForce.as_u32(), 10);
        assert_eq!(RobotFault::RobotSilent.as_u32(), 11);
        assert_eq!(RobotFault::NoContact.as_u32(), 12);
    }

    #[test]
    fn enums_round_trip_and_reject_unknown_values() {
        round_trip(ImageEncoding::ALL, "ImageEncoding", &[0, 3, u32::MAX]);
        round_trip(MaskKind::ALL, "MaskKind", &[0, 3]);
        round_trip(DepthKind::ALL, "DepthKind", &[0, 3]);
        round_trip(SplineStatus::ALL, "SplineStatus", &[0, 5]);
        round_trip(MotionKind::ALL, "MotionKind", &[0, 4, 255]);
        round_trip(CyclePhase::ALL, "CyclePhase", &[0, 14]);
        round_trip(CycleOutcome::ALL, "CycleOutcome", &[0, 12]);
        round_trip(RobotFault::ALL, "RobotFault", &[0, 13]);
        assert_eq!(CyclePhase::ALL.len(), 13);
        assert_eq!(CycleOutcome::ALL.len(), 11);
    }

    #[test]
    fn robot_faults_are_named() {
        assert_eq!(RobotFault::OutOfReach.to_string(), "out of reach");
        assert_eq!(RobotFault::InvalidCommand.name(), "invalid command");
    }

    #[test]
    fn bytes_per_pixel() {
        assert_eq!(ImageEncoding::Rgb8.bytes_per_pixel(), 3);
        assert_eq!(ImageEncoding::Mono8.bytes_per_pixel(), 1);
    }
}
