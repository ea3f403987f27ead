//! The recorder of the DLOGrasp process graph, the reader of its recordings, and the latency
//! profile a recording yields.
//!
//! * [`record`]: subscribes to every service of [`shm_schema::services::ALL`] on a graph's
//!   prefix and writes each sample, as it arrives, into an [MCAP](https://mcap.dev) file: one
//!   schema per payload type (its pinned type name), one channel per service (topic = service
//!   name), the message bytes exactly as they lay in shared memory. `log_time` is the
//!   recorder's monotonic clock at receipt, `publish_time` the payload's own stamp.
//! * [`RecordingWriter`]: the file format, chosen so that a recorder killed at any instant, a
//!   file cut at any byte, or a flipped byte loses nothing that was completely written before
//!   the damage (see the [`writer`] module for the layout and why).
//! * [`Recording`]: reads a recording, checks every record, and stops at the first damage with a
//!   [`Damage`] naming the file and the byte offset; [`RecordedMessage::decode`] and
//!   [`RecordedMessage::decode_slice`] give the typed payloads back, bit for bit.
//! * [`profile`]: per-stage latencies (capture → mask → spline → command, cycles and their
//!   phases) from the stamps of a recording, in HDR histograms.
//!
//! # Example
//!
//! ```
//! use dlo_recorder::{Recording, RecordingWriter};
//! use shm_schema::services::MOTION_COMMANDS;
//! use shm_schema::{MotionCommand, MotionKind, Payload, Pose7};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("run.mcap");
//! let command = MotionCommand::new(1, 5_000, MotionKind::Move, Pose7::IDENTITY, 9_000);
//!
//! let mut writer = RecordingWriter::create(&path)?;
//! writer.write(&MOTION_COMMANDS, 5_100, command.stamp_ns, command.as_bytes())?;
//! writer.finish()?;
//!
//! let recording = Recording::open(&path)?;
//! assert!(recording.damage.is_none());
//! let read: MotionCommand = recording.messages_on(MOTION_COMMANDS.name).next().unwrap().decode()?;
//! assert_eq!(read, command);
//! # Ok(())
//! # }
//! ```
#![warn(missing_docs)]

pub mod catalog;
mod error;
mod lengths;
mod message;
pub mod profile;
pub mod reader;
mod record;
pub mod writer;

pub use catalog::{ChannelLayout, SliceElement};
pub use error::{Damage, DecodeError, RecordError};
pub use message::RecordedMessage;
pub use profile::{Profile, ProfileError, ProfileRow, StageSamples};
pub use reader::Recording;
pub use record::record;
pub use writer::{RecordSummary, RecordingWriter};
