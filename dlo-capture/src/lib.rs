#![warn(missing_docs)]
//! Capture folders and spline files of DLOGrasp (docs/formats.md, version 1).
//!
//! Reading validates everything before any computation starts, and every error names the file
//! and the field, so that a user can fix a capture by reading one line. Writing is atomic: a file
//! is written under a temporary name in the same folder and renamed into place, so an
//! interrupted or failed run never leaves a half-written output behind.

mod atomic;
mod error;
mod fields;
mod folder;
mod json;
mod npy;
mod spline_file;

pub use atomic::write_atomic;
pub use error::CaptureError;
pub use folder::{
    load_capture, write_perception, Capture, CaptureFrame, CaptureWriter, DepthSpec, FrameRecord,
    ImageRecord, FRAMES_VERSION,
};
pub use npy::{read_npy_f32, write_npy_f32};
pub use spline_file::{GraspRecord, SplineFile, SPLINE_VERSION};
