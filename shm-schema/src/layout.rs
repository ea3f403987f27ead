//! Compile-time proof that every layout is free of implicit padding: each size equals the sum of
//! its fields' sizes, listed by hand in declaration order. A field added, removed or retyped
//! without updating this list (and [`crate::SCHEMA_VERSION`]) fails the build.

use core::mem::size_of;

use crate::{
    CameraIntrinsics, CycleEvent, DepthHeader, FrameHeader, GraspState, MaskHeader, MotionCommand,
    Pose7, RobotState, SimTruth, SplineState, MAX_CONTROL_POINTS, MAX_FRAMES, MAX_KNOTS,
    REASON_CAPACITY,
};

const U32: usize = 4;
const U64: usize = 8;
const F64: usize = 8;
const POSE: usize = size_of::<Pose7>();

const _: () = assert!(size_of::<Pose7>() == 3 * F64 + 4 * F64);
const _: () = assert!(size_of::<CameraIntrinsics>() == 2 * U32 + 4 * F64 + 5 * F64);
const _: () = assert!(
    size_of::<FrameHeader>() == 2 * U32 + 2 * U64 + 2 * U32 + POSE + size_of::<CameraIntrinsics>()
);
const _: () = assert!(size_of::<MaskHeader>() == 2 * U32 + 3 * U64 + 2 * U32);
const _: () = assert!(size_of::<DepthHeader>() == 2 * U32 + 3 * U64 + 2 * U32);
const _: () = assert!(size_of::<GraspState>() == 2 * U32 + 3 * F64 + F64 + 2 * POSE);
const _: () = assert!(
    size_of::<SplineState>()
        == 2 * U32
            + 2 * U64
            + 2 * U32
            + MAX_FRAMES * U64
            + 2 * U32
            + MAX_CONTROL_POINTS * 3 * F64
            + MAX_KNOTS * F64
            + F64
            + 4 * U32
            + U64
            + size_of::<GraspState>()
);
const _: () = assert!(size_of::<MotionCommand>() == 2 * U32 + 4 * U64 + POSE);
const _: () = assert!(size_of::<RobotState>() == 2 * U32 + 2 * U64 + POSE + 2 * U32);
const _: () = assert!(size_of::<SimTruth>() == 2 * U32 + 2 * U64 + POSE + 2 * U32);
const _: () = assert!(size_of::<CycleEvent>() == 2 * U32 + 4 * U64 + 4 * U32 + REASON_CAPACITY);

#[cfg(test)]
mod tests {
    use core::mem::{align_of, offset_of, size_of};

    use iceoryx2::prelude::ZeroCopySend;

    use crate::*;

    #[test]
    fn sizes_and_alignments_are_pinned() {
        // (size, align), computed by hand from the field lists.
        assert_eq!((size_of::<Pose7>(), align_of::<Pose7>()), (56, 8));
        assert_eq!(
            (
                size_of::<CameraIntrinsics>(),
                align_of::<CameraIntrinsics>()
            ),
            (80, 8)
        );
        assert_eq!(
            (size_of::<FrameHeader>(), align_of::<FrameHeader>()),
            (168, 8)
        );
        assert_eq!((size_of::<MaskHeader>(), align_of::<MaskHeader>()), (40, 8));
        assert_eq!(
            (size_of::<DepthHeader>(), align_of::<DepthHeader>()),
            (40, 8)
        );
        assert_eq!(
            (size_of::<GraspState>(), align_of::<GraspState>()),
            (152, 8)
        );
        assert_eq!(
            (size_of::<SplineState>(), align_of::<SplineState>()),
            (2432, 8)
        );
        assert_eq!(
            (size_of::<MotionCommand>(), align_of::<MotionCommand>()),
            (96, 8)
        );
        assert_eq!((size_of::<RobotState>(), align_of::<RobotState>()), (88, 8));
        assert_eq!((size_of::<SimTruth>(), align_of::<SimTruth>()), (88, 8));
        assert_eq!(
            (size_of::<CycleEvent>(), align_of::<CycleEvent>()),
            (176, 8)
        );
    }

    #[test]
    fn field_offsets_are_pinned() {
        // The offsets a reader in another language relies on.
        assert_eq!(offset_of!(FrameHeader, frame_id), 8);
        assert_eq!(offset_of!(FrameHeader, width), 24);
        assert_eq!(offset_of!(FrameHeader, world_from_camera), 32);
        assert_eq!(offset_of!(FrameHeader, camera), 88);
        assert_eq!(offset_of!(CameraIntrinsics, distortion), 40);
        assert_eq!(offset_of!(MaskHeader, source_stamp_ns), 24);
        assert_eq!(offset_of!(SplineState, frame_ids), 32);
        assert_eq!(offset_of!(SplineState, n_control), 160);
        assert_eq!(offset_of!(SplineState, control_points), 168);
        assert_eq!(offset_of!(SplineState, knots), 1704);
        assert_eq!(offset_of!(SplineState, cost), 2248);
        assert_eq!(offset_of!(SplineState, rejected), 2264);
        assert_eq!(offset_of!(SplineState, answers_frame), 2272);
        assert_eq!(offset_of!(SplineState, grasp), 2280);
        assert_eq!(offset_of!(GraspState, world_from_palm), 40);
        assert_eq!(offset_of!(MotionCommand, world_from_palm), 40);
        assert_eq!(offset_of!(RobotState, moving), 80);
        assert_eq!(offset_of!(CycleEvent, reason_len), 48);
        assert_eq!(offset_of!(CycleEvent, reason), 56);
    }

    #[test]
    fn schema_version_is_the_first_field() {
        // A reader can check the version before interpreting anything else.
        assert_eq!(offset_of!(FrameHeader, schema_version), 0);
        assert_eq!(offset_of!(MaskHeader, schema_version), 0);
        assert_eq!(offset_of!(DepthHeader, schema_version), 0);
        assert_eq!(offset_of!(SplineState, schema_version), 0);
        assert_eq!(offset_of!(MotionCommand, schema_version), 0);
        assert_eq!(offset_of!(RobotState, schema_version), 0);
        assert_eq!(offset_of!(CycleEvent, schema_version), 0);
        assert_eq!(offset_of!(SimTruth, schema_version), 0);
    }

    fn name<T: ZeroCopySend>() -> &'static str {
        // SAFETY: `type_name` is only `unsafe` to implement; calling it has no preconditions.
        unsafe { <T as ZeroCopySend>::type_name() }
    }

    #[test]
    fn type_names_are_pinned_and_carry_the_version() {
        let names = [
            (name::<Pose7>(), "Pose7"),
            (name::<CameraIntrinsics>(), "CameraIntrinsics"),
            (name::<FrameHeader>(), "FrameHeader"),
            (name::<MaskHeader>(), "MaskHeader"),
            (name::<DepthHeader>(), "DepthHeader"),
            (name::<GraspState>(), "GraspState"),
            (name::<SplineState>(), "SplineState"),
            (name::<MotionCommand>(), "MotionCommand"),
            (name::<RobotState>(), "RobotState"),
            (name::<CycleEvent>(), "CycleEvent"),
            (name::<SimTruth>(), "SimTruth"),
        ];
        for (pinned, ty) in names {
            assert_eq!(pinned, format!("dlograsp/{ty}/v{SCHEMA_VERSION}"));
        }
    }
}
