//! Cycle events: one per phase of a look-and-move cycle, with its start and end stamps and its
//! outcome, so that a recording alone yields the timing profile and the reason of every safe stop.

use iceoryx2::prelude::ZeroCopySend;

use crate::kinds::{CycleOutcome, CyclePhase};
use crate::{SchemaError, SCHEMA_VERSION};

/// Capacity of [`CycleEvent::reason`] in bytes (UTF-8).
pub const REASON_CAPACITY: usize = 120;

/// The timing and outcome of one phase of a cycle.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/CycleEvent/v2")]
pub struct CycleEvent {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// A [`CyclePhase`] value.
    pub phase: u32,
    /// Episode number.
    pub episode: u64,
    /// `frame_id` of the camera frame the phase works on (0: none).
    pub frame_id: u64,
    /// Monotonic stamp when the phase started, nanoseconds.
    pub start_ns: u64,
    /// Monotonic stamp when the phase ended, nanoseconds.
    pub end_ns: u64,
    /// Look-and-move cycle within the episode.
    pub cycle: u32,
    /// A [`CycleOutcome`] value.
    pub outcome: u32,
    /// Number of valid bytes of `reason`.
    pub reason_len: u32,
    /// Always 0: explicit padding, so the layout has no uninitialised bytes.
    pub reserved: u32,
    /// Human-readable reason (UTF-8), e.g. why a safe stop happened; `reason_len` bytes valid,
    /// the rest zero.
    pub reason: [u8; REASON_CAPACITY],
}

impl CycleEvent {
    /// An event of the current schema version with an empty reason.
    pub fn new(
        episode: u64,
        cycle: u32,
        phase: CyclePhase,
        start_ns: u64,
        end_ns: u64,
        outcome: CycleOutcome,
    ) -> Self {
        CycleEvent {
            schema_version: SCHEMA_VERSION,
            phase: phase.as_u32(),
            episode,
            frame_id: 0,
            start_ns,
            end_ns,
            cycle,
            outcome: outcome.as_u32(),
            reason_len: 0,
            reserved: 0,
            reason: [0; REASON_CAPACITY],
        }
    }

    /// Sets the reason; fails (and leaves the reason unchanged) if it is longer than
    /// [`REASON_CAPACITY`] bytes.
    pub fn set_reason(&mut self, reason: &str) -> Result<(), SchemaError> {
        if reason.len() > REASON_CAPACITY {
            return Err(SchemaError::Capacity {
                field: "CycleEvent::reason",
                len: reason.len(),
                capacity: REASON_CAPACITY,
            });
        }
        self.write_reason(reason.as_bytes());
        Ok(())
    }

    /// Sets the reason, cut at a character boundary to at most [`REASON_CAPACITY`] bytes.
    /// Returns whether it was cut. Meant for the safe-stop path, which must not fail.
    pub fn set_reason_truncated(&mut self, reason: &str) -> bool {
        let mut end = reason.len().min(REASON_CAPACITY);
        while !reason.is_char_boundary(end) {
            end -= 1;
        }
        self.write_reason(&reason.as_bytes()[..end]);
        end < reason.len()
    }

    fn write_reason(&mut self, bytes: &[u8]) {
        self.reason = [0; REASON_CAPACITY];
        self.reason[..bytes.len()].copy_from_slice(bytes);
        // At most REASON_CAPACITY (120).
        self.reason_len = bytes.len() as u32;
    }

    /// The reason. Bytes from a faulty writer are tolerated: the text ends before the first
    /// invalid UTF-8 sequence, and a length beyond the capacity is clamped.
    pub fn reason(&self) -> &str {
        let bytes = &self.reason[..(self.reason_len as usize).min(REASON_CAPACITY)];
        match core::str::from_utf8(bytes) {
            Ok(text) => text,
            Err(e) => core::str::from_utf8(&bytes[..e.valid_up_to()]).unwrap_or_default(),
        }
    }

    /// The phase, checked.
    pub fn phase(&self) -> Result<CyclePhase, SchemaError> {
        CyclePhase::try_from(self.phase)
    }

    /// The outcome, checked.
    pub fn outcome(&self) -> Result<CycleOutcome, SchemaError> {
        CycleOutcome::try_from(self.outcome)
    }

    /// Duration of the phase in nanoseconds (0 if the stamps are reversed).
    pub fn duration_ns(&self) -> u64 {
        self.end_ns.saturating_sub(self.start_ns)
    }
}

impl Default for CycleEvent {
    /// All zeros except `schema_version`; `phase` and `outcome` are 0, which is invalid until set.
    fn default() -> Self {
        CycleEvent {
            schema_version: SCHEMA_VERSION,
            phase: 0,
            episode: 0,
            frame_id: 0,
            start_ns: 0,
            end_ns: 0,
            cycle: 0,
            outcome: 0,
            reason_len: 0,
            reserved: 0,
            reason: [0; REASON_CAPACITY],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event() -> CycleEvent {
        CycleEvent::new(1, 2, CyclePhase::Plan, 100, 250, CycleOutcome::StalePose)
    }

    #[test]
    fn reason_round_trips_and_is_bounded() {
        let mut e = event();
        assert_eq!(e.reason(), "");
        e.set_reason("pose of frame 7 is 80 ms old").unwrap();
        assert_eq!(e.reason(), "pose of frame 7 is 80 ms old");
        assert_eq!(e.phase(), Ok(CyclePhase::Plan));
        assert_eq!(e.outcome(), Ok(CycleOutcome::StalePose));
        assert_eq!(e.duration_ns(), 150);

        let exact = "x".repeat(REASON_CAPACITY);
        e.set_reason(&exact).unwrap();
        assert_eq!(e.reason(), exact);

        let long = "y".repeat(REASON_CAPACITY + 1);
        let err = e.set_reason(&long).unwrap_err();
        assert_eq!(
            err,
            SchemaError::Capacity {
                field: "CycleEvent::reason",
                len: 121,
                capacity: 120
            }
        );
        assert_eq!(
            e.reason(),
            exact,
            "a failed set leaves the reason unchanged"
        );

        e.set_reason("short").unwrap();
        assert!(e.reason[5..].iter().all(|b| *b == 0), "old bytes cleared");
    }

    #[test]
    fn truncation_respects_char_boundaries() {
        let mut e = event();
        // 119 ASCII bytes then a 2-byte 'é': the 'é' would end at byte 121, so it is dropped.
        let text = format!("{}é", "a".repeat(119));
        assert!(e.set_reason_truncated(&text));
        assert_eq!(e.reason(), "a".repeat(119));
        assert!(!e.set_reason_truncated("fits"));
        assert_eq!(e.reason(), "fits");
    }

    #[test]
    fn invalid_utf8_and_lengths_are_tolerated() {
        let mut e = event();
        e.reason[..4].copy_from_slice(&[b'o', b'k', 0xFF, b'x']);
        e.reason_len = 4;
        assert_eq!(e.reason(), "ok");
        e.reason_len = 9999;
        assert_eq!(e.reason().len(), 2);
    }
}
