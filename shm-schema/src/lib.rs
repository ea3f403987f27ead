//! Payload types and service definitions for the shared-memory IPC between the DLOGrasp
//! processes (camera capture, perception-worker, spline-optimiser, rt-loop, ros-adapter).
//!
//! # Why these types look the way they do
//!
//! * **Zero-copy.** iceoryx2 hands a publisher a *loan* of shared memory; the publisher writes the
//!   message into it and sends an offset, and every subscriber reads the same bytes in place.
//!   Nothing is serialised, so a message must be usable exactly as it lies in memory: every type
//!   here is `#[repr(C)]`, holds no pointers or heap data, and derives
//!   [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend). Images travel as `[u8]` (depth as `[f32]`)
//!   slices behind a user header ([`FrameHeader`], [`MaskHeader`], [`DepthHeader`]), so the
//!   producer writes the pixels straight into the loan: the copy into the loan is the only copy.
//! * **Fixed layout.** Variable-length parts (control points, knots, frame ids, a reason text) are
//!   fixed-capacity arrays with an explicit length field. Every layout is free of implicit padding
//!   (explicit `reserved` fields where needed), so a message's bytes are fully determined by its
//!   fields: a recording replayed later is byte-for-byte identical, and no uninitialised padding
//!   leaks into shared memory. The tests pin the size and alignment of every type.
//! * **Enums as `u32`.** A field written by another process may hold any bit pattern; a Rust enum
//!   read from such memory would be undefined behaviour. Enum-valued fields are therefore `u32`,
//!   converted with `TryFrom<u32>` into the enums of [`kinds`], whose errors name the value.
//!   Zero is never a valid value, so zeroed memory is detected.
//! * **Versioning.** Each type has a pinned type name that contains the schema version (for
//!   example `dlograsp/FrameHeader/v2`); iceoryx2 refuses to connect ports whose payload type
//!   name, size or alignment differ. In addition every service carries the attribute
//!   `schema_version` ([`SCHEMA_VERSION_KEY`]) and every message the field `schema_version`.
//!   Opening a service created by a process built from another schema version fails with
//!   [`SchemaError::IncompatibleSchema`] instead of misreading bytes. Any change of a layout,
//!   a field's meaning or an enum value bumps [`SCHEMA_VERSION`] and the `/vN` of the type names
//!   (version 2: [`SplineState`] gained `rejected`, `dropped_views` and `answers_frame`;
//!   [`kinds::SplineStatus::Rejected`] and [`kinds::CycleOutcome::Rejected`] were added).
//!
//! Service names and their quality of service (buffer sizes, history, port counts) are defined
//! once, in [`services`].
//!
//! # Example
//!
//! ```
//! use shm_schema::{MotionCommand, MotionKind, Pose7};
//!
//! let command = MotionCommand::new(7, 1_000, MotionKind::Move, Pose7::IDENTITY, 2_000);
//! assert_eq!(command.kind(), Ok(MotionKind::Move));
//! assert!(command.world_from_palm.is_finite());
//! ```
#![warn(missing_docs)]

mod bytes;
mod cycle;
mod error;
mod geometry;
mod image;
pub mod kinds;
mod layout;
mod motion;
pub mod services;
mod sim;
mod spline;

pub use bytes::{Payload, PayloadBytesError};
pub use cycle::{CycleEvent, REASON_CAPACITY};
pub use error::SchemaError;
pub use geometry::{CameraIntrinsics, Pose7};
pub use image::{DepthHeader, FrameHeader, MaskHeader};
pub use kinds::{
    CycleOutcome, CyclePhase, DepthKind, ImageEncoding, MaskKind, MotionKind, RobotFault,
    SplineStatus, TruthKind,
};
pub use motion::{MotionCommand, RobotState};
pub use services::{ServiceSpec, SCHEMA_VERSION_KEY};
pub use sim::{SimTruth, IMAGE_TRUTH_TOLERANCE_NS};
pub use spline::{
    quality, GraspState, SplineState, MAX_CONTROL_POINTS, MAX_FRAMES, MAX_KNOTS, SPLINE_DEGREE,
};

/// Version of the schema in this crate: the layouts, field meanings and enum values of every
/// payload, and the service definitions. Bumped on any change; see the crate docs.
pub const SCHEMA_VERSION: u32 = 2;

/// Converts a `bool` into the `u32` flag used in shared memory (`1` true, `0` false).
pub(crate) const fn flag(value: bool) -> u32 {
    if value {
        1
    } else {
        0
    }
}
