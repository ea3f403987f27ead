//! The bytes of a payload, for recording and replay.
//!
//! Every payload type is `#[repr(C)]`, free of implicit padding (proved at compile time in
//! `layout.rs`) and made only of integers and floats, so its in-memory bytes are fully defined
//! and any byte string of the right length is a valid value. That makes a message's bytes a
//! faithful record of it: a recorder stores them as they lie in shared memory and a replay reads
//! them back unchanged.

use core::mem::size_of;

use iceoryx2::prelude::ZeroCopySend;

use crate::{
    CycleEvent, DepthHeader, FrameHeader, MaskHeader, MotionCommand, RobotState, SimTruth,
    SplineState,
};

/// A byte string of the wrong length for the payload type.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{type_name}: expected {expected} bytes, got {got}")]
pub struct PayloadBytesError {
    /// The payload's pinned type name.
    pub type_name: &'static str,
    /// Its size.
    pub expected: usize,
    /// The length given.
    pub got: usize,
}

/// A payload (or user header) whose bytes can be viewed and rebuilt.
///
/// # Safety
/// Implemented only here, for types that are `#[repr(C)]`, have no implicit padding and consist
/// of integer and float fields only (every bit pattern valid).
pub unsafe trait Payload: Copy + ZeroCopySend + 'static {
    /// The pinned type name (`dlograsp/<Type>/v<N>`).
    const TYPE_NAME: &'static str;

    /// The value's bytes as they lie in memory.
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: the trait's contract: no padding, so all `size_of::<Self>()` bytes are
        // initialised; `u8` has no alignment requirement.
        unsafe {
            core::slice::from_raw_parts((self as *const Self).cast::<u8>(), size_of::<Self>())
        }
    }

    /// Rebuilds a value from exactly `size_of::<Self>()` bytes (any alignment).
    fn from_bytes(bytes: &[u8]) -> Result<Self, PayloadBytesError> {
        if bytes.len() != size_of::<Self>() {
            return Err(PayloadBytesError {
                type_name: Self::TYPE_NAME,
                expected: size_of::<Self>(),
                got: bytes.len(),
            });
        }
        // SAFETY: the length is checked; every bit pattern is a valid value (trait contract);
        // `read_unaligned` has no alignment requirement.
        Ok(unsafe { bytes.as_ptr().cast::<Self>().read_unaligned() })
    }

    /// Sets every field that holds a wall-clock time (publish stamps, deadlines) to zero and
    /// keeps everything else. Replay reproduces a message's content bit for bit but not the
    /// time it took; comparing `without_stamps` values compares the content exactly.
    fn without_stamps(&self) -> Self;
}

macro_rules! payload {
    ($ty:ty, $name:literal, |$v:ident| $clear:block) => {
        // SAFETY: `#[repr(C)]`, padding-free (layout.rs), integer and float fields only.
        unsafe impl Payload for $ty {
            const TYPE_NAME: &'static str = $name;

            fn without_stamps(&self) -> Self {
                let mut $v = *self;
                $clear
                $v
            }
        }
    };
}

payload!(FrameHeader, "dlograsp/FrameHeader/v2", |v| {
    v.stamp_ns = 0;
});
payload!(MaskHeader, "dlograsp/MaskHeader/v2", |v| {
    v.stamp_ns = 0;
    v.source_stamp_ns = 0;
});
payload!(DepthHeader, "dlograsp/DepthHeader/v2", |v| {
    v.stamp_ns = 0;
    v.source_stamp_ns = 0;
});
payload!(SplineState, "dlograsp/SplineState/v2", |v| {
    v.stamp_ns = 0;
});
payload!(MotionCommand, "dlograsp/MotionCommand/v2", |v| {
    v.stamp_ns = 0;
    v.deadline_ns = 0;
});
payload!(RobotState, "dlograsp/RobotState/v2", |v| {
    v.stamp_ns = 0;
});
payload!(CycleEvent, "dlograsp/CycleEvent/v2", |v| {
    v.start_ns = 0;
    v.end_ns = 0;
});
payload!(SimTruth, "dlograsp/SimTruth/v2", |v| {
    v.stamp_ns = 0;
});

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{MotionKind, Pose7, SCHEMA_VERSION};

    fn pinned<T: Payload>() {
        // SAFETY: calling `type_name` has no preconditions.
        let name = unsafe { <T as ZeroCopySend>::type_name() };
        assert_eq!(name, T::TYPE_NAME);
        assert!(T::TYPE_NAME.ends_with(&format!("/v{SCHEMA_VERSION}")));
    }

    #[test]
    fn type_names_match_iceoryx2s() {
        pinned::<FrameHeader>();
        pinned::<MaskHeader>();
        pinned::<DepthHeader>();
        pinned::<SplineState>();
        pinned::<MotionCommand>();
        pinned::<RobotState>();
        pinned::<CycleEvent>();
        pinned::<SimTruth>();
    }

    #[test]
    fn bytes_round_trip_at_any_alignment() {
        let pose = Pose7 {
            translation: [0.5, -0.25, 1.0],
            rotation_xyzw: [0.0, 1.0, 0.0, 0.0],
        };
        let command = MotionCommand::new(9, 123, MotionKind::Grasp, pose, 456);
        let bytes = command.as_bytes();
        assert_eq!(bytes.len(), 96);
        let mut shifted = vec![0u8; bytes.len() + 1];
        shifted[1..].copy_from_slice(bytes);
        assert_eq!(MotionCommand::from_bytes(&shifted[1..]), Ok(command));
        let err = MotionCommand::from_bytes(&shifted).unwrap_err();
        assert_eq!(
            err.to_string(),
            "dlograsp/MotionCommand/v2: expected 96 bytes, got 97"
        );
    }

    #[test]
    fn without_stamps_clears_only_the_times() {
        let pose = Pose7::IDENTITY;
        let c = MotionCommand::new(9, 123, MotionKind::Move, pose, 456).without_stamps();
        assert_eq!((c.stamp_ns, c.deadline_ns, c.seq), (0, 0, 9));
        let mut s = SplineState::EMPTY;
        s.stamp_ns = 77;
        s.cost = 1.5;
        let s = s.without_stamps();
        assert_eq!((s.stamp_ns, s.cost), (0, 1.5));
    }
}
