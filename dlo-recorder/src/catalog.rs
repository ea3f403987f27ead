//! What the recorder knows about each service of [`shm_schema::services::ALL`]: the type its
//! messages hold, their size, whether a slice follows, and which field is the publish stamp.
//!
//! The service table in shm-schema names services and their QoS but not their Rust types (those
//! live in the typed `open_or_create_*` functions). This module is the one place that pairs them
//! for recording; a test fails if a service is added to `ALL` without an entry here.

use core::mem::size_of;

use shm_schema::services::{
    ServiceSpec, CAMERA_FRAMES, CYCLE_EVENTS, DEPTH, MASKS, MOTION_COMMANDS, ROBOT_STATE,
    SIM_CAMERA_TRUTH, SIM_ROBOT_TRUTH, SPLINE_STATES,
};
use shm_schema::{
    CycleEvent, DepthHeader, FrameHeader, MaskHeader, MotionCommand, Payload, RobotState, SimTruth,
    SplineState, SCHEMA_VERSION,
};

/// Schema and message encoding of every recorded message: the payload's `#[repr(C)]` bytes as
/// they lie in shared memory (little-endian on every platform the graph runs on).
pub const ENCODING: &str = "dlograsp-repr-c";

/// Profile written into the MCAP header of a recording.
pub const PROFILE: &str = "dlograsp";

/// Channel metadata key: the schema version of the writer ([`SCHEMA_VERSION`], decimal).
pub const META_SCHEMA_VERSION: &str = "schema_version";
/// Channel metadata key: the iceoryx2 payload type (a type name, or `[u8]` / `[f32]`).
pub const META_PAYLOAD: &str = "payload";
/// Channel metadata key of slice services: the type name of the user header.
pub const META_USER_HEADER: &str = "user_header";
/// Channel metadata key of slice services: the slice's element type (`u8` or `f32`).
pub const META_SLICE_ELEMENT: &str = "slice_element";

/// Element type of a slice payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SliceElement {
    /// Bytes: pixels of frames and masks.
    U8,
    /// 32-bit floats, little-endian: relative depth.
    F32,
}

impl SliceElement {
    /// The name stored in the channel metadata (`u8`, `f32`).
    pub const fn name(self) -> &'static str {
        match self {
            SliceElement::U8 => "u8",
            SliceElement::F32 => "f32",
        }
    }

    /// Size of one element in bytes.
    pub const fn size(self) -> usize {
        match self {
            SliceElement::U8 => 1,
            SliceElement::F32 => 4,
        }
    }

    /// The element of a metadata name, if known.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "u8" => Some(SliceElement::U8),
            "f32" => Some(SliceElement::F32),
            _ => None,
        }
    }
}

/// How the messages of one service are laid out in a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelLayout {
    /// The service (its name is the MCAP topic).
    pub spec: ServiceSpec,
    /// Pinned type name of the payload (fixed services) or of the user header (slice services);
    /// the name of the channel's MCAP schema.
    pub type_name: &'static str,
    /// Size of that type in bytes.
    pub type_size: usize,
    /// For slice services: the element type of the slice that follows the header.
    pub slice: Option<SliceElement>,
}

impl ChannelLayout {
    /// The iceoryx2 payload type as stored in the `payload` metadata.
    pub fn payload_name(&self) -> &'static str {
        match self.slice {
            None => self.type_name,
            Some(SliceElement::U8) => "[u8]",
            Some(SliceElement::F32) => "[f32]",
        }
    }

    /// Checks that `len` bytes can be one message of this channel: exactly the payload's size,
    /// or the header followed by whole elements, at most `max_slice_len` of them.
    pub fn check_len(&self, len: usize) -> Result<(), String> {
        match self.slice {
            None if len == self.type_size => Ok(()),
            None => Err(format!(
                "{} is {} bytes, got {len}",
                self.type_name, self.type_size
            )),
            Some(element) => {
                let Some(rest) = len.checked_sub(self.type_size) else {
                    return Err(format!(
                        "{len} bytes cannot hold the {}-byte header {}",
                        self.type_size, self.type_name
                    ));
                };
                if rest % element.size() != 0 {
                    return Err(format!(
                        "the {rest} bytes after the header are not whole `{}` elements",
                        element.name()
                    ));
                }
                let elements = rest / element.size();
                if elements > self.spec.max_slice_len {
                    return Err(format!(
                        "{elements} `{}` elements exceed the service's max_slice_len {}",
                        element.name(),
                        self.spec.max_slice_len
                    ));
                }
                Ok(())
            }
        }
    }

    /// The text of the channel's MCAP schema: what the bytes are and where the fields are
    /// defined.
    pub fn schema_description(&self) -> String {
        let mut text = format!(
            "{}: #[repr(C)] little-endian layout of {} bytes without padding, schema version {}; \
             field order, types and meaning: see shm-schema (Rust type `shm_schema::{}`).",
            self.type_name,
            self.type_size,
            SCHEMA_VERSION,
            short_name(self.type_name),
        );
        if let Some(element) = self.slice {
            text.push_str(&format!(
                " On this service the header is followed by the slice payload: raw `{}` \
                 elements, row-major, as in shared memory.",
                element.name()
            ));
        }
        text
    }
}

/// `FrameHeader` of `dlograsp/FrameHeader/v2`.
fn short_name(type_name: &str) -> &str {
    type_name.split('/').nth(1).unwrap_or(type_name)
}

fn fixed<T: Payload>(spec: ServiceSpec) -> ChannelLayout {
    ChannelLayout {
        spec,
        type_name: T::TYPE_NAME,
        type_size: size_of::<T>(),
        slice: None,
    }
}

fn slice<H: Payload>(spec: ServiceSpec, element: SliceElement) -> ChannelLayout {
    ChannelLayout {
        spec,
        type_name: H::TYPE_NAME,
        type_size: size_of::<H>(),
        slice: Some(element),
    }
}

/// The layout of a service of [`shm_schema::services::ALL`], by name; `None` for a service the
/// recorder does not know.
pub fn layout(spec: &ServiceSpec) -> Option<ChannelLayout> {
    let name = spec.name;
    Some(if name == CAMERA_FRAMES.name {
        slice::<FrameHeader>(CAMERA_FRAMES, SliceElement::U8)
    } else if name == MASKS.name {
        slice::<MaskHeader>(MASKS, SliceElement::U8)
    } else if name == DEPTH.name {
        slice::<DepthHeader>(DEPTH, SliceElement::F32)
    } else if name == SPLINE_STATES.name {
        fixed::<SplineState>(SPLINE_STATES)
    } else if name == MOTION_COMMANDS.name {
        fixed::<MotionCommand>(MOTION_COMMANDS)
    } else if name == ROBOT_STATE.name {
        fixed::<RobotState>(ROBOT_STATE)
    } else if name == CYCLE_EVENTS.name {
        fixed::<CycleEvent>(CYCLE_EVENTS)
    } else if name == SIM_ROBOT_TRUTH.name {
        fixed::<SimTruth>(SIM_ROBOT_TRUTH)
    } else if name == SIM_CAMERA_TRUTH.name {
        fixed::<SimTruth>(SIM_CAMERA_TRUTH)
    } else {
        return None;
    })
}

/// The stamp a message is published under (the MCAP `publish_time` of its record), and the
/// number of a message on a service whose publisher numbers them one by one.
pub trait PublishStamp {
    /// Monotonic nanoseconds: `stamp_ns`, or `start_ns` for a [`CycleEvent`].
    fn publish_stamp_ns(&self) -> u64;

    /// The message's number where its publisher counts them one by one (camera frames and
    /// masks by frame id, motion commands by sequence number), so that a gap shows a message
    /// the recorder did not get; `None` elsewhere.
    fn sequence(&self) -> Option<u64> {
        None
    }
}

macro_rules! stamp_field {
    ($($ty:ty => $field:ident $(numbered by $seq:ident)?),+ $(,)?) => {
        $(impl PublishStamp for $ty {
            fn publish_stamp_ns(&self) -> u64 {
                self.$field
            }
            $(fn sequence(&self) -> Option<u64> {
                Some(self.$seq)
            })?
        })+
    };
}

stamp_field!(
    FrameHeader => stamp_ns numbered by frame_id,
    MaskHeader => stamp_ns numbered by frame_id,
    DepthHeader => stamp_ns,
    SplineState => stamp_ns,
    MotionCommand => stamp_ns numbered by seq,
    RobotState => stamp_ns,
    SimTruth => stamp_ns,
    CycleEvent => start_ns,
);

/// The messages missing between the numbered messages of one service.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Gaps {
    last: Option<u64>,
    /// Messages missing so far.
    pub(crate) missing: u64,
}

impl Gaps {
    /// Takes the number of the next message received; returns how many are missing right
    /// before it. A number not above the last one (a restarted publisher) starts over.
    pub(crate) fn see(&mut self, n: u64) -> u64 {
        let gap = match self.last {
            Some(last) if n > last => n - last - 1,
            _ => 0,
        };
        self.last = Some(n);
        self.missing += gap;
        gap
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::services::ALL;

    #[test]
    fn gaps_count_the_numbers_skipped_between_messages() {
        let mut g = Gaps::default();
        assert_eq!(
            g.see(0),
            0,
            "the first message: nothing before it is counted"
        );
        assert_eq!(g.see(1), 0);
        assert_eq!(g.see(4), 2);
        assert_eq!(g.see(5), 0);
        assert_eq!(g.missing, 2);
        // A restarted publisher counts from the start again: no gap, and the next one counts.
        assert_eq!(g.see(0), 0);
        assert_eq!(g.see(3), 2);
        assert_eq!(g.missing, 4);
        let mut late = Gaps::default();
        assert_eq!(
            late.see(7),
            0,
            "a recorder that starts late does not count what came before"
        );
    }

    #[test]
    fn every_service_has_a_layout() {
        for spec in ALL {
            let layout = layout(spec).unwrap_or_else(|| panic!("no layout for {}", spec.name));
            assert_eq!(layout.spec, *spec);
            assert_eq!(
                layout.slice.is_some(),
                spec.max_slice_len > 0,
                "{}",
                spec.name
            );
            assert!(layout.type_name.ends_with(&format!("/v{SCHEMA_VERSION}")));
        }
        let unknown = ServiceSpec {
            name: "dlograsp/nobody",
            ..SPLINE_STATES
        };
        assert_eq!(layout(&unknown), None);
    }

    #[test]
    fn lengths_are_checked_against_the_layout() {
        let frames = layout(&CAMERA_FRAMES).unwrap();
        let header = size_of::<FrameHeader>();
        assert_eq!(frames.payload_name(), "[u8]");
        assert!(frames.check_len(header).is_ok(), "an empty image");
        assert!(frames.check_len(header + 640 * 480 * 3).is_ok());
        let err = frames.check_len(header + 640 * 480 * 3 + 1).unwrap_err();
        assert!(err.contains("max_slice_len"), "{err}");
        assert!(frames.check_len(header - 1).is_err());

        let depth = layout(&DEPTH).unwrap();
        let header = size_of::<DepthHeader>();
        assert_eq!(depth.payload_name(), "[f32]");
        assert!(depth.check_len(header + 8).is_ok());
        let err = depth.check_len(header + 6).unwrap_err();
        assert!(err.contains("`f32`"), "{err}");

        let states = layout(&SPLINE_STATES).unwrap();
        assert_eq!(states.payload_name(), "dlograsp/SplineState/v2");
        assert!(states.check_len(size_of::<SplineState>()).is_ok());
        let err = states.check_len(10).unwrap_err();
        assert!(err.contains("dlograsp/SplineState/v2"), "{err}");
    }

    #[test]
    fn schema_texts_name_type_size_and_version() {
        let text = layout(&MASKS).unwrap().schema_description();
        assert!(
            text.starts_with("dlograsp/MaskHeader/v2: #[repr(C)] little-endian layout of 40 bytes"),
            "{text}"
        );
        assert!(text.contains("schema version 2") && text.contains("shm_schema::MaskHeader"));
        assert!(text.contains("`u8` elements"), "{text}");
        let text = layout(&MOTION_COMMANDS).unwrap().schema_description();
        assert!(
            text.contains("96 bytes") && !text.contains("slice"),
            "{text}"
        );
    }

    #[test]
    fn cycle_events_are_stamped_at_their_start() {
        use shm_schema::{CycleOutcome, CyclePhase};
        let event = CycleEvent::new(1, 2, CyclePhase::Plan, 100, 250, CycleOutcome::Ok);
        assert_eq!(event.publish_stamp_ns(), 100);
    }
}
