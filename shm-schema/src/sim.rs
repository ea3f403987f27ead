//! Ground truth of the built-in simulator, published on services of their own so that nothing
//! the method reads can contain it. Only the simulator's processes write it; the simulated
//! camera renders at the true pose, the emulated segmenter traces the true view, and the report
//! judges the grasp. On the robot these services do not exist.

use iceoryx2::prelude::ZeroCopySend;

use crate::geometry::Pose7;
use crate::kinds::TruthKind;
use crate::FrameHeader;
use crate::{SchemaError, SCHEMA_VERSION};

/// One piece of simulator ground truth.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/SimTruth/v2")]
pub struct SimTruth {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// A [`TruthKind`] value: what `id` and `pose` are.
    pub kind: u32,
    /// The motion command's `seq` ([`TruthKind::Palm`], [`TruthKind::Grasp`]) or the camera
    /// frame's `frame_id` ([`TruthKind::Camera`]).
    pub id: u64,
    /// Monotonic stamp, nanoseconds.
    pub stamp_ns: u64,
    /// The true `world_from_palm` (palm kinds) or `world_from_camera` (camera kind).
    pub pose: Pose7,
    /// [`TruthKind::Grasp`]: the simulator's gripper verdict (hsr-sim `GraspOutcome` code:
    /// 1 success, larger values name the failure); 0 otherwise.
    pub grasp_code: u32,
    /// Always 0: explicit padding.
    pub reserved: u32,
}

impl SimTruth {
    /// A truth of the current schema version.
    pub fn new(kind: TruthKind, id: u64, stamp_ns: u64, pose: Pose7, grasp_code: u32) -> Self {
        SimTruth {
            schema_version: SCHEMA_VERSION,
            kind: kind.as_u32(),
            id,
            stamp_ns,
            pose,
            grasp_code,
            reserved: 0,
        }
    }

    /// The kind, checked.
    pub fn kind(&self) -> Result<TruthKind, SchemaError> {
        TruthKind::try_from(self.kind)
    }

    /// The camera truth of the frame `frame` among `truths`: the [`TruthKind::Camera`] truth
    /// of its `frame_id`, else the [`TruthKind::CameraImage`] truth taken nearest to its
    /// capture instant, within [`IMAGE_TRUTH_TOLERANCE_NS`] (a frame from ROS carries the
    /// image's stamp, not an id the simulator knows).
    pub fn for_frame<'a>(
        truths: impl IntoIterator<Item = &'a SimTruth> + Clone,
        frame: &FrameHeader,
    ) -> Option<&'a SimTruth> {
        let kind_is = |t: &SimTruth, k: TruthKind| t.kind() == Ok(k);
        if let Some(t) = truths
            .clone()
            .into_iter()
            .find(|t| kind_is(t, TruthKind::Camera) && t.id == frame.frame_id)
        {
            return Some(t);
        }
        truths
            .into_iter()
            .filter(|t| kind_is(t, TruthKind::CameraImage))
            .map(|t| (t.stamp_ns.abs_diff(frame.stamp_ns), t))
            .filter(|(gap, _)| *gap <= IMAGE_TRUTH_TOLERANCE_NS)
            .min_by_key(|(gap, _)| *gap)
            .map(|(_, t)| t)
    }
}

/// How far a frame's capture instant may be from the instant an image truth was taken.
///
/// Both are read from `CLOCK_MONOTONIC`: the simulator stamps the image and its truth at one
/// instant, and the ros-adapter recovers the instant from the image's ROS stamp and the
/// transport delay it saw, so they differ by the reads' jitter (microseconds). Images are
/// tens of milliseconds apart, so 2 ms cannot pick a neighbour.
pub const IMAGE_TRUTH_TOLERANCE_NS: u64 = 2_000_000;

impl Default for SimTruth {
    /// All zeros except `schema_version`; `kind` 0 is invalid until set.
    fn default() -> Self {
        SimTruth {
            schema_version: SCHEMA_VERSION,
            kind: 0,
            id: 0,
            stamp_ns: 0,
            pose: Pose7::IDENTITY,
            grasp_code: 0,
            reserved: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CameraIntrinsics, ImageEncoding};

    fn frame(frame_id: u64, stamp_ns: u64) -> FrameHeader {
        FrameHeader::new(
            frame_id,
            stamp_ns,
            64,
            48,
            ImageEncoding::Rgb8,
            Pose7::IDENTITY,
            CameraIntrinsics::default(),
        )
    }

    #[test]
    fn a_frame_finds_its_own_truth_by_id_else_the_image_taken_at_its_instant() {
        let image =
            |seq, stamp| SimTruth::new(TruthKind::CameraImage, seq, stamp, Pose7::IDENTITY, 0);
        let truths = [
            SimTruth::new(TruthKind::Camera, 3, 5, Pose7::IDENTITY, 0),
            image(40, 1_000_000_000),
            image(41, 1_066_000_000),
            image(42, 1_133_000_000),
        ];
        assert_eq!(
            SimTruth::for_frame(&truths, &frame(3, 1_066_000_000))
                .unwrap()
                .id,
            3
        );
        // No camera truth of frame 0: the image taken within the tolerance.
        let found = SimTruth::for_frame(&truths, &frame(0, 1_066_000_900)).unwrap();
        assert_eq!((found.kind(), found.id), (Ok(TruthKind::CameraImage), 41));
        assert_eq!(
            SimTruth::for_frame(&truths, &frame(0, 1_131_500_000))
                .unwrap()
                .id,
            42
        );
        // Between images, beyond the tolerance of both: none rather than a neighbour.
        assert!(SimTruth::for_frame(&truths, &frame(0, 1_100_000_000)).is_none());
        // A palm truth never stands in for a camera's.
        let palm = [SimTruth::new(TruthKind::Palm, 0, 7, Pose7::IDENTITY, 0)];
        assert!(SimTruth::for_frame(&palm, &frame(0, 7)).is_none());
    }
}
