//! User headers of the image-like services. The pixels themselves travel as the slice payload
//! of the sample (`[u8]` for frames and masks, `[f32]` for depth), row-major, origin top-left,
//! so that the producer writes them straight into the loaned shared memory.

use iceoryx2::prelude::ZeroCopySend;

use crate::geometry::{CameraIntrinsics, Pose7};
use crate::kinds::{DepthKind, ImageEncoding, MaskKind};
use crate::{SchemaError, SCHEMA_VERSION};

/// Header of a camera frame; the payload is `[u8]` of `width * height * bytes_per_pixel`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/FrameHeader/v2")]
pub struct FrameHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Pixel encoding, an [`ImageEncoding`] value.
    pub encoding: u32,
    /// Sequence number of the frame, increasing by one per captured frame.
    pub frame_id: u64,
    /// Monotonic capture stamp, nanoseconds.
    pub stamp_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Pose of the (optical) camera frame in the world (`map`) at `stamp_ns`.
    pub world_from_camera: Pose7,
    /// Intrinsics of the camera for this frame.
    pub camera: CameraIntrinsics,
}

impl FrameHeader {
    /// A header for an image of the given size and encoding; the intrinsics' size is set to the
    /// image size, the rest of the intrinsics is left to the caller.
    pub fn new(
        frame_id: u64,
        stamp_ns: u64,
        width: u32,
        height: u32,
        encoding: ImageEncoding,
        world_from_camera: Pose7,
        camera: CameraIntrinsics,
    ) -> Self {
        FrameHeader {
            schema_version: SCHEMA_VERSION,
            encoding: encoding.as_u32(),
            frame_id,
            stamp_ns,
            width,
            height,
            world_from_camera,
            camera,
        }
    }

    /// The encoding, checked.
    pub fn encoding(&self) -> Result<ImageEncoding, SchemaError> {
        ImageEncoding::try_from(self.encoding)
    }

    /// Number of payload bytes the header describes; `usize::MAX` (which no payload has) when
    /// the size overflows it (`u32::MAX` squared times 3 did; found by `fuzz/`, target
    /// `shm_payload`).
    pub fn payload_len(&self) -> Result<usize, SchemaError> {
        let bytes_per_pixel = self.encoding()?.bytes_per_pixel();
        Ok((self.width as usize)
            .saturating_mul(self.height as usize)
            .saturating_mul(bytes_per_pixel))
    }
}

impl Default for FrameHeader {
    /// All zeros except `schema_version` (iceoryx2 default-initialises the header of every
    /// loan); enum fields are 0, which is invalid until set.
    fn default() -> Self {
        FrameHeader {
            schema_version: SCHEMA_VERSION,
            encoding: 0,
            frame_id: 0,
            stamp_ns: 0,
            width: 0,
            height: 0,
            world_from_camera: Pose7::IDENTITY,
            camera: CameraIntrinsics::default(),
        }
    }
}

/// Header of a mask or skeleton image; the payload is `[u8]` of `width * height`, 0 or 255.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/MaskHeader/v2")]
pub struct MaskHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// A [`MaskKind`] value: mask or skeleton.
    pub kind: u32,
    /// `frame_id` of the camera frame the mask was computed from.
    pub frame_id: u64,
    /// Monotonic stamp when the mask was finished, nanoseconds.
    pub stamp_ns: u64,
    /// `stamp_ns` of the source camera frame (capture time), nanoseconds.
    pub source_stamp_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl MaskHeader {
    /// A header of the current schema version.
    pub fn new(
        kind: MaskKind,
        frame_id: u64,
        stamp_ns: u64,
        source_stamp_ns: u64,
        width: u32,
        height: u32,
    ) -> Self {
        MaskHeader {
            schema_version: SCHEMA_VERSION,
            kind: kind.as_u32(),
            frame_id,
            stamp_ns,
            source_stamp_ns,
            width,
            height,
        }
    }

    /// The kind, checked.
    pub fn kind(&self) -> Result<MaskKind, SchemaError> {
        MaskKind::try_from(self.kind)
    }

    /// Number of payload bytes (one per pixel).
    pub fn payload_len(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

impl Default for MaskHeader {
    /// All zeros except `schema_version` (iceoryx2 default-initialises the header of every
    /// loan); enum fields are 0, which is invalid until set.
    fn default() -> Self {
        MaskHeader {
            schema_version: SCHEMA_VERSION,
            kind: 0,
            frame_id: 0,
            stamp_ns: 0,
            source_stamp_ns: 0,
            width: 0,
            height: 0,
        }
    }
}

/// Header of a relative depth image; the payload is `[f32]` of `width * height`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/DepthHeader/v2")]
pub struct DepthHeader {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// A [`DepthKind`] value: relative depth or disparity.
    pub kind: u32,
    /// `frame_id` of the camera frame the depth was computed from.
    pub frame_id: u64,
    /// Monotonic stamp when the depth was finished, nanoseconds.
    pub stamp_ns: u64,
    /// `stamp_ns` of the source camera frame, nanoseconds.
    pub source_stamp_ns: u64,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl DepthHeader {
    /// A header of the current schema version.
    pub fn new(
        kind: DepthKind,
        frame_id: u64,
        stamp_ns: u64,
        source_stamp_ns: u64,
        width: u32,
        height: u32,
    ) -> Self {
        DepthHeader {
            schema_version: SCHEMA_VERSION,
            kind: kind.as_u32(),
            frame_id,
            stamp_ns,
            source_stamp_ns,
            width,
            height,
        }
    }

    /// The kind, checked.
    pub fn kind(&self) -> Result<DepthKind, SchemaError> {
        DepthKind::try_from(self.kind)
    }

    /// Number of `f32` payload elements (one per pixel).
    pub fn payload_len(&self) -> usize {
        self.width as usize * self.height as usize
    }
}

impl Default for DepthHeader {
    /// All zeros except `schema_version` (iceoryx2 default-initialises the header of every
    /// loan); enum fields are 0, which is invalid until set.
    fn default() -> Self {
        DepthHeader {
            schema_version: SCHEMA_VERSION,
            kind: 0,
            frame_id: 0,
            stamp_ns: 0,
            source_stamp_ns: 0,
            width: 0,
            height: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CameraIntrinsics, Pose7};

    #[test]
    fn a_huge_frame_size_saturates_instead_of_overflowing() {
        // The fuzzer's input: width and height u32::MAX, encoding RGB8.
        let camera = CameraIntrinsics {
            width: 1,
            height: 1,
            fx: 1.0,
            fy: 1.0,
            cx: 0.0,
            cy: 0.0,
            distortion: [0.0; 5],
        };
        let mut h = FrameHeader::new(0, 0, 2, 1, ImageEncoding::Rgb8, Pose7::IDENTITY, camera);
        assert_eq!(h.payload_len(), Ok(6));
        h.width = u32::MAX;
        h.height = u32::MAX;
        assert_eq!(h.payload_len(), Ok(usize::MAX));
    }
}
