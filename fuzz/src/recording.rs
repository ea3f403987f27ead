//! A recording (docs/formats.md, "The recording"): `dlo_recorder::Recording::read`, the typed
//! decoding of every message by its service, and the latency profile (`dlograsp profile`).
//!
//! Input: the file's bytes. Whatever they are:
//! * an error or a damage report names the file, and damage lies inside the input;
//! * the input cut anywhere reads to a prefix of the messages of the whole (what was completely
//!   written before the cut is never lost, the recorder's promise);
//! * every message decodes as its service's payload or says why, and what decodes passes
//!   through the same checks as a payload from shared memory ([`crate::shm_payload`]);
//! * the profile is computed or refused with a reason.

use std::path::Path;

use dlo_recorder::catalog::{layout, SliceElement};
use dlo_recorder::{Profile, RecordedMessage, Recording};
use shm_schema::services::ALL;
use shm_schema::{
    CycleEvent, DepthHeader, FrameHeader, MaskHeader, MotionCommand, RobotState, SimTruth,
    SplineState,
};

use crate::shm_payload;

/// What the harness calls the file.
const NAME: &str = "run.mcap";

fn read(data: &[u8]) -> Result<Recording, dlo_recorder::RecordError> {
    Recording::read(data, Path::new(NAME))
}

/// Decodes `m` as the payload of its service and checks what decodes.
fn decode(m: &RecordedMessage) {
    let Some(spec) = ALL.iter().find(|s| s.name == &*m.topic) else {
        return;
    };
    let Some(layout) = layout(spec) else {
        return;
    };
    let named = |e: &dlo_recorder::DecodeError| crate::assert_names(e, &[&m.topic]);
    macro_rules! fixed {
        ($t:ty, $check:path) => {
            match m.decode::<$t>() {
                Ok(p) => $check(&p),
                Err(e) => named(&e),
            }
        };
    }
    macro_rules! sliced {
        ($t:ty, $check:path) => {
            match m.decode_slice::<$t>() {
                Ok((h, slice)) => $check(&h, slice),
                Err(e) => named(&e),
            }
        };
    }
    match layout.type_name {
        n if n == <FrameHeader as shm_schema::Payload>::TYPE_NAME => {
            sliced!(FrameHeader, shm_payload::check_frame)
        }
        n if n == <MaskHeader as shm_schema::Payload>::TYPE_NAME => {
            sliced!(MaskHeader, shm_payload::check_mask)
        }
        n if n == <DepthHeader as shm_schema::Payload>::TYPE_NAME => {
            match m.decode_f32_slice::<DepthHeader>() {
                Ok((h, values)) => shm_payload::check_depth(&h, &values),
                Err(e) => named(&e),
            }
        }
        n if n == <SplineState as shm_schema::Payload>::TYPE_NAME => {
            fixed!(SplineState, shm_payload::check_spline)
        }
        n if n == <MotionCommand as shm_schema::Payload>::TYPE_NAME => {
            fixed!(MotionCommand, shm_payload::check_command)
        }
        n if n == <RobotState as shm_schema::Payload>::TYPE_NAME => {
            fixed!(RobotState, shm_payload::check_robot)
        }
        n if n == <CycleEvent as shm_schema::Payload>::TYPE_NAME => {
            fixed!(CycleEvent, shm_payload::check_cycle)
        }
        n if n == <SimTruth as shm_schema::Payload>::TYPE_NAME => {
            fixed!(SimTruth, shm_payload::check_truth)
        }
        _ => {}
    }
    if let Some(name) = &m.slice_element {
        if SliceElement::from_name(name).is_none() {
            assert!(m.decode_slice::<FrameHeader>().is_err());
        }
    }
}

/// One input.
pub fn run(data: &[u8]) {
    let recording = match read(data) {
        Ok(r) => r,
        Err(e) => {
            crate::assert_names(&e, &[NAME]);
            return;
        }
    };
    if let Some(d) = &recording.damage {
        assert!(d.offset <= data.len() as u64, "damage beyond the input");
        assert!(!d.reason.is_empty());
        assert_eq!(d.path, Path::new(NAME));
    }
    // A cut at a point that depends on the input: the messages read are a prefix.
    let cut = (data.len() / 2).max(1).min(data.len());
    let cut = if data.len() > 16 {
        (cut + data[data.len() - 1] as usize * 131) % data.len()
    } else {
        cut
    };
    if let Ok(prefix) = read(&data[..cut]) {
        assert!(
            prefix.messages.len() <= recording.messages.len()
                && prefix.messages[..] == recording.messages[..prefix.messages.len()],
            "the input cut at byte {cut} reads messages the whole does not begin with"
        );
        if cut < data.len() && recording.is_complete() {
            assert!(!prefix.is_complete(), "a cut recording reads as complete");
        }
    }
    for m in &recording.messages {
        decode(m);
    }
    match Profile::from_recording(&recording) {
        Ok(p) => {
            let _ = p.csv();
            let _ = p.markdown_table();
        }
        Err(e) => assert!(!e.to_string().is_empty(), "an empty profile error"),
    }
}
