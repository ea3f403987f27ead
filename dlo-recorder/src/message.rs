//! One recorded message and its typed decoding.

use core::mem::size_of;
use std::sync::Arc;

use shm_schema::Payload;

use crate::catalog::SliceElement;
use crate::DecodeError;

/// A message as read from a recording, in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordedMessage {
    /// The topic: the service name, e.g. `dlograsp/camera/frames`.
    pub topic: Arc<str>,
    /// The type of the bytes: the payload's pinned type name (fixed services) or the user
    /// header's (slice services), e.g. `dlograsp/SplineState/v2`.
    pub type_name: Arc<str>,
    /// For slice services, the slice's element type as stored in the channel metadata
    /// (`u8`, `f32`); `None` for fixed-size payloads.
    pub slice_element: Option<Arc<str>>,
    /// The recorder's monotonic clock at receipt, nanoseconds.
    pub log_time_ns: u64,
    /// The payload's own stamp (`stamp_ns`, `start_ns` for cycle events), nanoseconds.
    pub publish_time_ns: u64,
    /// Number of the message on its channel, from 0.
    pub sequence: u32,
    /// The bytes: the payload's, or the header's followed by the slice's.
    pub data: Vec<u8>,
}

impl RecordedMessage {
    fn check_type(&self, expected: &'static str) -> Result<(), DecodeError> {
        if &*self.type_name == expected {
            Ok(())
        } else {
            Err(DecodeError::WrongType {
                topic: self.topic.to_string(),
                sequence: self.sequence,
                expected,
                found: self.type_name.to_string(),
            })
        }
    }

    fn length_error(&self, detail: String) -> DecodeError {
        DecodeError::Length {
            topic: self.topic.to_string(),
            sequence: self.sequence,
            detail,
        }
    }

    /// The fixed-size payload `T` (spline states, motion commands, robot states, cycle events,
    /// simulator truth), bit for bit as it was in shared memory.
    pub fn decode<T: Payload>(&self) -> Result<T, DecodeError> {
        self.check_type(T::TYPE_NAME)?;
        if let Some(element) = &self.slice_element {
            return Err(DecodeError::Shape {
                topic: self.topic.to_string(),
                sequence: self.sequence,
                detail: format!(
                    "`{}` is the header of a `[{element}]` slice payload: use decode_slice",
                    T::TYPE_NAME
                ),
            });
        }
        T::from_bytes(&self.data).map_err(|e| self.length_error(e.to_string()))
    }

    /// The user header `H` and the slice's raw bytes (frames, masks: pixels; depth: `f32`
    /// little-endian, see [`decode_f32_slice`](Self::decode_f32_slice)).
    pub fn decode_slice<H: Payload>(&self) -> Result<(H, &[u8]), DecodeError> {
        self.check_type(H::TYPE_NAME)?;
        let Some(name) = &self.slice_element else {
            return Err(DecodeError::Shape {
                topic: self.topic.to_string(),
                sequence: self.sequence,
                detail: format!(
                    "`{}` is a fixed-size payload without a slice: use decode",
                    H::TYPE_NAME
                ),
            });
        };
        let element = SliceElement::from_name(name).ok_or_else(|| DecodeError::Shape {
            topic: self.topic.to_string(),
            sequence: self.sequence,
            detail: format!("unknown slice element type `{name}` (known: u8, f32)"),
        })?;
        let header_len = size_of::<H>();
        if self.data.len() < header_len {
            return Err(self.length_error(format!(
                "{} bytes cannot hold the {header_len}-byte header `{}`",
                self.data.len(),
                H::TYPE_NAME
            )));
        }
        let (head, slice) = self.data.split_at(header_len);
        if slice.len() % element.size() != 0 {
            return Err(self.length_error(format!(
                "the {} bytes after the header are not whole `{name}` elements",
                slice.len()
            )));
        }
        let header = H::from_bytes(head).map_err(|e| self.length_error(e.to_string()))?;
        Ok((header, slice))
    }

    /// The user header `H` and the slice as `f32` values (depth).
    pub fn decode_f32_slice<H: Payload>(&self) -> Result<(H, Vec<f32>), DecodeError> {
        let (header, bytes) = self.decode_slice::<H>()?;
        if self.slice_element.as_deref() != Some(SliceElement::F32.name()) {
            return Err(DecodeError::Shape {
                topic: self.topic.to_string(),
                sequence: self.sequence,
                detail: format!(
                    "the slice holds `{}`, not `f32`",
                    self.slice_element.as_deref().unwrap_or("nothing")
                ),
            });
        }
        let values = bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        Ok((header, values))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::{
        DepthHeader, DepthKind, FrameHeader, MaskHeader, MaskKind, MotionCommand, MotionKind, Pose7,
    };

    fn message(type_name: &str, slice: Option<&str>, data: Vec<u8>) -> RecordedMessage {
        RecordedMessage {
            topic: "dlograsp/test".into(),
            type_name: type_name.into(),
            slice_element: slice.map(Into::into),
            log_time_ns: 1,
            publish_time_ns: 2,
            sequence: 7,
            data,
        }
    }

    #[test]
    fn fixed_payloads_decode_and_mismatches_name_topic_and_sequence() {
        let command = MotionCommand::new(3, 10, MotionKind::Move, Pose7::IDENTITY, 20);
        let m = message(MotionCommand::TYPE_NAME, None, command.as_bytes().to_vec());
        assert_eq!(m.decode::<MotionCommand>().unwrap(), command);

        let err = m.decode::<shm_schema::RobotState>().unwrap_err();
        assert_eq!(
            err.to_string(),
            "topic `dlograsp/test`, message 7: holds `dlograsp/MotionCommand/v2`, not `dlograsp/RobotState/v2`"
        );
        let err = m.decode_slice::<MotionCommand>().unwrap_err();
        assert!(err.to_string().contains("use decode"), "{err}");

        let short = message(MotionCommand::TYPE_NAME, None, vec![0; 95]);
        let err = short.decode::<MotionCommand>().unwrap_err();
        assert!(
            matches!(err, DecodeError::Length { sequence: 7, .. }),
            "{err:?}"
        );
        assert!(
            err.to_string().contains("expected 96 bytes, got 95"),
            "{err}"
        );
    }

    #[test]
    fn slices_decode_into_header_and_bytes() {
        let header = MaskHeader::new(MaskKind::Mask, 4, 20, 10, 3, 2);
        let mut data = header.as_bytes().to_vec();
        data.extend_from_slice(&[0, 255, 0, 255, 255, 0]);
        let m = message(MaskHeader::TYPE_NAME, Some("u8"), data);
        let (h, pixels) = m.decode_slice::<MaskHeader>().unwrap();
        assert_eq!(h, header);
        assert_eq!(pixels, &[0, 255, 0, 255, 255, 0]);
        let err = m.decode::<MaskHeader>().unwrap_err();
        assert!(err.to_string().contains("use decode_slice"), "{err}");
        assert!(m.decode_f32_slice::<MaskHeader>().is_err());
        assert!(m.decode_slice::<FrameHeader>().is_err());

        let header = DepthHeader::new(DepthKind::Disparity, 0, 5, 4, 2, 1);
        let mut data = header.as_bytes().to_vec();
        data.extend_from_slice(&1.5f32.to_le_bytes());
        data.extend_from_slice(&(-0.25f32).to_le_bytes());
        let m = message(DepthHeader::TYPE_NAME, Some("f32"), data.clone());
        let (h, values) = m.decode_f32_slice::<DepthHeader>().unwrap();
        assert_eq!((h, values), (header, vec![1.5, -0.25]));

        data.push(0);
        let ragged = message(DepthHeader::TYPE_NAME, Some("f32"), data);
        let err = ragged.decode_slice::<DepthHeader>().unwrap_err();
        assert!(
            err.to_string().contains("not whole `f32` elements"),
            "{err}"
        );
        let odd = message(
            DepthHeader::TYPE_NAME,
            Some("i16"),
            header.as_bytes().to_vec(),
        );
        assert!(odd
            .decode_slice::<DepthHeader>()
            .unwrap_err()
            .to_string()
            .contains("`i16`"));
        let tiny = message(DepthHeader::TYPE_NAME, Some("f32"), vec![1, 2]);
        assert!(matches!(
            tiny.decode_slice::<DepthHeader>(),
            Err(DecodeError::Length { .. })
        ));
    }
}
