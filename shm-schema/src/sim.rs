//! Ground truth of the built-in simulator, published on services of their own so that nothing
//! the method reads can contain it. Only the simulator's processes write it; the simulated
//! camera renders at the true pose, the emulated segmenter traces the true view, and the report
//! judges the grasp. On the robot these services do not exist.

use iceoryx2::prelude::ZeroCopySend;

use crate::geometry::Pose7;
use crate::kinds::TruthKind;
use crate::{SchemaError, SCHEMA_VERSION};

/// One piece of simulator ground truth.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/SimTruth/v1")]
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
}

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
