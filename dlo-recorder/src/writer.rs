//! Writing a recording.
//!
//! # File layout, and why
//!
//! A recording must survive its recorder being killed at any instant, a copy that was cut, and a
//! flipped byte, with every message written before the damage still readable and the damage
//! reported with its byte offset. The writer therefore uses these MCAP options:
//!
//! * **One chunk per message, flushed at once.** Each message is the only record of its chunk,
//!   and the chunk is closed and handed to the operating system before [`RecordingWriter::write`]
//!   returns. A chunk carries the CRC-32 of its content, so each message is individually
//!   protected: a flipped byte anywhere in a message (or in the schema and channel definitions,
//!   which sit in the first chunk) is detected, and the messages before it are untouched. Without
//!   chunks, MCAP message records carry no checksum at all and a flipped pixel would go unnoticed
//!   until the data-section CRC at the very end, which a killed recorder never writes.
//!   After a SIGKILL the file ends after the last complete message (or inside the one being
//!   written); nothing written before is lost. There is no `fsync` per message: the data is in the
//!   kernel's page cache, which survives the process but not a power cut ([`finish`] syncs).
//! * **Chunks buffered in memory, the file append-only** (`disable_seeking`). The writer never
//!   seeks back to patch a chunk header, so the file never holds a placeholder header that a
//!   crash would leave behind: what is on disk is always a prefix of a valid recording.
//! * **No compression.** The recorder runs beside the pipeline on the robot's computer and
//!   should cost it as little CPU as possible; a one-message chunk would also compress as its own
//!   little stream. An uncompressed chunk is exactly its bytes: a cut chunk is never a
//!   half-finished compression stream, and the reader needs no decoder (the zstd and lz4 C
//!   libraries stay out of the build). Compress finished recordings for archiving if needed.
//! * **No message indexes and no chunk indexes.** With one message per chunk they would repeat
//!   what the chunks already say, add unchecked records between the chunks, and grow the
//!   writer's memory with every message (the chunk index is kept until the footer). A recording
//!   is read from start to end, so nothing needs them. The summary keeps the schemas, channels and
//!   statistics (message counts), protected by the summary CRC; the data section has its CRC in
//!   the data-end record.
//!
//! The cost is about 80 bytes of record headers per message (0.01 % of a 640×480 RGB frame, most
//! of a 96-byte motion command) and one `write` system call per message.
//!
//! [`finish`]: RecordingWriter::finish

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use mcap::records::MessageHeader;
use mcap::{McapError, WriteOptions, Writer};
use shm_schema::services::{ServiceSpec, ALL};
use shm_schema::SCHEMA_VERSION;

use crate::catalog::{
    self, ChannelLayout, ENCODING, META_PAYLOAD, META_SCHEMA_VERSION, META_SLICE_ELEMENT,
    META_USER_HEADER, PROFILE,
};
use crate::RecordError;

/// The MCAP header's `library` field of recordings written by this crate.
pub const LIBRARY: &str = concat!("dlo-recorder/", env!("CARGO_PKG_VERSION"));

/// Write buffer in front of the file; one message is at most one frame (~0.9 MiB), written
/// through it in one call.
const BUFFER_BYTES: usize = 256 * 1024;

/// The file, with the count of bytes handed to it. The MCAP writer asks for its position to
/// place records; with seeking disabled it never moves it, and any other seek is refused so
/// that the file stays append-only.
struct AppendOnly {
    file: BufWriter<File>,
    /// Shared with [`RecordingWriter`]: the MCAP writer gives no access to its sink until
    /// it is consumed.
    written: Arc<AtomicU64>,
}

impl AppendOnly {
    fn position(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }
}

impl Write for AppendOnly {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.written.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for AppendOnly {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        let here = self.position();
        match pos {
            SeekFrom::Current(0) | SeekFrom::End(0) => Ok(here),
            SeekFrom::Start(at) if at == here => Ok(here),
            other => Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                format!("the recording is written append-only; refused seek {other:?}"),
            )),
        }
    }
}

struct ChannelState {
    layout: ChannelLayout,
    id: u16,
    next_sequence: u32,
    messages: u64,
}

/// What a finished recording holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RecordSummary {
    /// The file.
    pub path: PathBuf,
    /// Messages per topic, every service of [`ALL`] (zero where none arrived).
    pub messages: BTreeMap<&'static str, u64>,
    /// Size of the finished file in bytes.
    pub bytes: u64,
    /// Messages the recorder did not get, per service whose messages are numbered (camera
    /// frames, masks, motion commands), counted from the gaps between the numbers it received;
    /// only services with a gap. Filled by [`crate::record`]; empty from
    /// [`RecordingWriter::finish`].
    pub missing: BTreeMap<&'static str, u64>,
}

impl RecordSummary {
    /// Messages on all topics.
    pub fn total_messages(&self) -> u64 {
        self.messages.values().sum()
    }
}

impl core::fmt::Display for RecordSummary {
    /// One line: `recorded 12 messages (1843521 bytes) to run.mcap: dlograsp/camera/frames 2, …`,
    /// and `; not received: dlograsp/camera/frames 3` where numbered messages were missed.
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "recorded {} messages ({} bytes) to {}",
            self.total_messages(),
            self.bytes,
            self.path.display()
        )?;
        let mut sep = ": ";
        for (topic, n) in self.messages.iter().filter(|(_, n)| **n > 0) {
            write!(f, "{sep}{topic} {n}")?;
            sep = ", ";
        }
        let mut sep = "; not received: ";
        for (topic, n) in &self.missing {
            write!(f, "{sep}{topic} {n}")?;
            sep = ", ";
        }
        Ok(())
    }
}

/// Writes a recording: one channel per service of [`ALL`], each message flushed as it comes.
/// See the module docs for the layout.
pub struct RecordingWriter {
    path: PathBuf,
    mcap: Writer<AppendOnly>,
    written: Arc<AtomicU64>,
    channels: Vec<ChannelState>,
    scratch: Vec<u8>,
}

impl core::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("path", &self.path)
            .field("bytes_written", &self.bytes_written())
            .finish_non_exhaustive()
    }
}

fn write_error(path: &Path, error: McapError) -> RecordError {
    let detail = match error {
        // The MCAP error's own text does not carry the OS reason ("No space left on device").
        McapError::Io(io) => io.to_string(),
        other => other.to_string(),
    };
    RecordError::Write {
        path: path.to_path_buf(),
        detail,
    }
}

impl RecordingWriter {
    /// Creates (or truncates) `path` and writes the header, the schemas and the channels of every
    /// service of [`ALL`]; they are on disk when this returns.
    pub fn create(path: &Path) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|e| RecordError::io(path, "cannot create", e))?;
        let written = Arc::new(AtomicU64::new(0));
        let sink = AppendOnly {
            file: BufWriter::with_capacity(BUFFER_BYTES, file),
            written: Arc::clone(&written),
        };
        let options = WriteOptions::new()
            .profile(PROFILE)
            .library(LIBRARY)
            .compression(None)
            .use_chunks(true)
            .chunk_size(None)
            .disable_seeking(true)
            .emit_message_indexes(false)
            .emit_chunk_indexes(false)
            .emit_attachment_indexes(false)
            .emit_metadata_indexes(false);
        let mut mcap = options.create(sink).map_err(|e| write_error(path, e))?;

        let mut channels = Vec::with_capacity(ALL.len());
        for spec in ALL {
            let layout = catalog::layout(spec).ok_or_else(|| RecordError::UnknownService {
                service: spec.name.to_string(),
            })?;
            let schema_id = mcap
                .add_schema(
                    layout.type_name,
                    ENCODING,
                    layout.schema_description().as_bytes(),
                )
                .map_err(|e| write_error(path, e))?;
            let mut metadata = BTreeMap::new();
            metadata.insert(META_SCHEMA_VERSION.to_string(), SCHEMA_VERSION.to_string());
            metadata.insert(META_PAYLOAD.to_string(), layout.payload_name().to_string());
            if let Some(element) = layout.slice {
                metadata.insert(META_USER_HEADER.to_string(), layout.type_name.to_string());
                metadata.insert(META_SLICE_ELEMENT.to_string(), element.name().to_string());
            }
            let id = mcap
                .add_channel(schema_id, spec.name, ENCODING, &metadata)
                .map_err(|e| write_error(path, e))?;
            channels.push(ChannelState {
                layout,
                id,
                next_sequence: 0,
                messages: 0,
            });
        }
        mcap.flush().map_err(|e| write_error(path, e))?;
        Ok(RecordingWriter {
            path: path.to_path_buf(),
            mcap,
            written,
            channels,
            scratch: Vec::new(),
        })
    }

    /// Appends one message of `spec`'s service and flushes it to the file: `data` is the
    /// payload's bytes ([`shm_schema::Payload::as_bytes`]) for fixed services, the header's bytes
    /// followed by the slice's raw bytes for slice services. `log_time_ns` is the time of
    /// receipt, `publish_time_ns` the payload's own stamp. The sequence number counts the
    /// channel's messages from 0.
    pub fn write(
        &mut self,
        spec: &ServiceSpec,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let channel = self
            .channels
            .iter_mut()
            .find(|c| c.layout.spec.name == spec.name)
            .ok_or_else(|| RecordError::UnknownService {
                service: spec.name.to_string(),
            })?;
        channel
            .layout
            .check_len(data.len())
            .map_err(|detail| RecordError::Payload {
                topic: channel.layout.spec.name,
                detail,
            })?;
        let header = MessageHeader {
            channel_id: channel.id,
            sequence: channel.next_sequence,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.mcap
            .write_to_known_channel(&header, data)
            .and_then(|()| self.mcap.flush())
            .map_err(|e| write_error(&self.path, e))?;
        channel.next_sequence = channel.next_sequence.wrapping_add(1);
        channel.messages += 1;
        Ok(())
    }

    /// Like [`write`](Self::write), with the message assembled by `fill` in a buffer the writer
    /// keeps (cleared before each call), so that a header and its slice need no allocation.
    pub fn write_with(
        &mut self,
        spec: &ServiceSpec,
        log_time_ns: u64,
        publish_time_ns: u64,
        fill: impl FnOnce(&mut Vec<u8>),
    ) -> Result<(), RecordError> {
        let mut scratch = core::mem::take(&mut self.scratch);
        scratch.clear();
        fill(&mut scratch);
        let result = self.write(spec, log_time_ns, publish_time_ns, &scratch);
        self.scratch = scratch;
        result
    }

    /// Bytes handed to the file so far. After each [`write`](Self::write) this is the file's
    /// size: a copy cut at this length holds every message written up to now.
    pub fn bytes_written(&self) -> u64 {
        self.written.load(Ordering::Relaxed)
    }

    /// Messages written so far on `topic` (0 for a topic that is not a service of [`ALL`]).
    pub fn messages_on(&self, topic: &str) -> u64 {
        self.channels
            .iter()
            .find(|c| c.layout.spec.name == topic)
            .map_or(0, |c| c.messages)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the data-end record, the summary (schemas, channels, statistics) and the footer,
    /// and syncs the file to disk.
    pub fn finish(mut self) -> Result<RecordSummary, RecordError> {
        self.mcap.finish().map_err(|e| write_error(&self.path, e))?;
        let messages = self
            .channels
            .iter()
            .map(|c| (c.layout.spec.name, c.messages))
            .collect();
        let path = self.path.clone();
        let sink = self.mcap.into_inner();
        let bytes = sink.position();
        let file = sink
            .file
            .into_inner()
            .map_err(|e| RecordError::io(&path, "cannot write", e.into_error()))?;
        file.sync_all()
            .map_err(|e| RecordError::io(&path, "cannot sync", e))?;
        Ok(RecordSummary {
            path,
            messages,
            bytes,
            missing: BTreeMap::new(),
        })
    }
}
