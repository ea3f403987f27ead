//! Reading a recording.
//!
//! The reader walks the file record by record and checks everything a recording written by
//! [`RecordingWriter`](crate::RecordingWriter) holds: the magic bytes, the header, every chunk's
//! sizes, CRC and time range, the records inside it, the data section's CRC, the summary's CRC,
//! its message counts, the footer and the closing magic. It accepts exactly the records such a
//! recording has, so a damaged opcode cannot make it skip a message silently.
//!
//! It stops at the first record it cannot read or verify and returns what came before it,
//! together with a [`Damage`] naming the file, the record's byte offset and what is wrong. Since
//! the writer puts every message in a chunk of its own, "what came before" is every message
//! whose chunk was completely and correctly written: a recorder killed mid-write loses at most
//! the message it was writing, a flipped byte costs the message it falls in and the ones after
//! it (nothing after a damaged record can be trusted to be aligned). A file that is not an MCAP
//! file at all is an error.
//!
//! One kind of damage is found only in a finished recording: a flipped byte in the text of the
//! header record (its profile and library strings), which lies outside every chunk and is covered
//! only by the data-section CRC at the end; the damage is then reported at the data-end record.
//! Every message is still read: each passed its own chunk's CRC.

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::records::{op, Record, SchemaHeader, Statistics};
use mcap::MAGIC;

use crate::lengths::parse_record;

use crate::catalog::META_SLICE_ELEMENT;
use crate::{Damage, RecordError, RecordedMessage};

/// Largest record the reader accepts: far above any message of the graph (a 640×480 depth image
/// is 1.2 MB); a longer length field is damage, not a reason to allocate gigabytes.
pub const MAX_RECORD_BYTES: u64 = 64 * 1024 * 1024;

/// Read buffer in front of the file.
const BUFFER_BYTES: usize = 1024 * 1024;

/// Bytes of an opcode and a record length.
const RECORD_PREFIX: u64 = 9;

/// A recording, read from start to end (or up to its first damage).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recording {
    /// The file it was read from.
    pub path: PathBuf,
    /// Every message read, in file order (the order the recorder received them).
    pub messages: Vec<RecordedMessage>,
    /// Why reading stopped early, if it did; `None` for a complete, verified recording.
    pub damage: Option<Damage>,
}

impl Recording {
    /// Reads the recording at `path`. A file that cannot be opened or is not an MCAP file is an
    /// error naming the path; a recording that is cut or corrupt is read up to the damage, which
    /// is reported in [`Recording::damage`].
    pub fn open(path: &Path) -> Result<Recording, RecordError> {
        let file = File::open(path).map_err(|e| RecordError::io(path, "cannot open", e))?;
        Self::read(BufReader::with_capacity(BUFFER_BYTES, file), path)
    }

    /// Reads a recording from `input`; `path` names it in errors and damage reports.
    pub fn read<R: Read>(input: R, path: &Path) -> Result<Recording, RecordError> {
        Parser {
            input,
            path,
            offset: 0,
            hasher: crc32fast::Hasher::new(),
            in_summary: false,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            messages: Vec::new(),
        }
        .run()
    }

    /// The messages on `topic`, in file order.
    pub fn messages_on<'a>(
        &'a self,
        topic: &'a str,
    ) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        self.messages.iter().filter(move |m| &*m.topic == topic)
    }

    /// Whether the recording was read to its verified end.
    pub fn is_complete(&self) -> bool {
        self.damage.is_none()
    }
}

/// Where reading stopped: byte offset and reason.
type Stop = (u64, String);

#[derive(Debug, Clone, PartialEq, Eq)]
struct ChannelInfo {
    topic: Arc<str>,
    type_name: Arc<str>,
    slice_element: Option<Arc<str>>,
}

struct Parser<'p, R> {
    input: R,
    path: &'p Path,
    /// Offset of the next unread byte.
    offset: u64,
    /// CRC of the data section (from the magic up to the data-end record), then of the summary
    /// section (up to the footer's CRC field).
    hasher: crc32fast::Hasher,
    in_summary: bool,
    schemas: HashMap<u16, Arc<str>>,
    channels: HashMap<u16, ChannelInfo>,
    messages: Vec<RecordedMessage>,
}

/// A human name of a record type.
fn record_name(opcode: u8) -> String {
    match opcode {
        op::HEADER => "header".into(),
        op::FOOTER => "footer".into(),
        op::SCHEMA => "schema".into(),
        op::CHANNEL => "channel".into(),
        op::MESSAGE => "message".into(),
        op::CHUNK => "chunk".into(),
        op::MESSAGE_INDEX => "message-index".into(),
        op::CHUNK_INDEX => "chunk-index".into(),
        op::ATTACHMENT => "attachment".into(),
        op::ATTACHMENT_INDEX => "attachment-index".into(),
        op::STATISTICS => "statistics".into(),
        op::METADATA => "metadata".into(),
        op::METADATA_INDEX => "metadata-index".into(),
        op::SUMMARY_OFFSET => "summary-offset".into(),
        op::DATA_END => "data-end".into(),
        other => format!("unknown (opcode {other:#04x})"),
    }
}

fn u64_at(bytes: &[u8], at: usize) -> u64 {
    let mut b = [0u8; 8];
    b.copy_from_slice(&bytes[at..at + 8]);
    u64::from_le_bytes(b)
}

impl<R: Read> Parser<'_, R> {
    /// Reads until `buf` is full or the input ends; returns the bytes read.
    fn fill(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut n = 0;
        while n < buf.len() {
            match self.input.read(&mut buf[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(n)
    }

    fn run(mut self) -> Result<Recording, RecordError> {
        let mut magic = [0u8; 8];
        let n = self
            .fill(&mut magic)
            .map_err(|e| RecordError::io(self.path, "cannot read", e))?;
        if n == 0 {
            return Err(RecordError::NotMcap {
                path: self.path.to_path_buf(),
                reason: "the file is empty".into(),
            });
        }
        if magic[..n] != MAGIC[..n] {
            return Err(RecordError::NotMcap {
                path: self.path.to_path_buf(),
                reason: "it does not start with the MCAP magic bytes `\\x89MCAP0\\r\\n`".into(),
            });
        }
        self.hasher.update(&magic[..n]);
        self.offset = n as u64;
        let stop = if n < MAGIC.len() {
            Err((
                0,
                format!("the file ends after {n} bytes, inside the MCAP magic bytes"),
            ))
        } else {
            self.data_section()
        };
        Ok(Recording {
            path: self.path.to_path_buf(),
            damage: stop.err().map(|(offset, reason)| Damage {
                path: self.path.to_path_buf(),
                offset,
                reason,
            }),
            messages: self.messages,
        })
    }

    /// The next record (opcode and body), or `None` at the end of the input between records.
    /// Hashes what it read into the running section CRC (the data-end record and the footer's
    /// CRC field excepted, as the format defines).
    fn next_record(&mut self) -> Result<Option<(u8, Vec<u8>)>, Stop> {
        let at = self.offset;
        let mut prefix = [0u8; RECORD_PREFIX as usize];
        let n = self
            .fill(&mut prefix)
            .map_err(|e| (at, format!("cannot read further: {e}")))?;
        if n == 0 {
            return Ok(None);
        }
        if n < prefix.len() {
            return Err((
                at,
                format!(
                    "the file ends at byte {} inside the opcode and length of a record: \
                     the recorder was killed while writing it, or the file was cut",
                    at + n as u64
                ),
            ));
        }
        let opcode = prefix[0];
        let len = u64_at(&prefix, 1);
        if len > MAX_RECORD_BYTES {
            return Err((
                at,
                format!(
                    "the {} record claims {len} bytes, more than any record of a recording \
                     ({MAX_RECORD_BYTES}): its length field is corrupt",
                    record_name(opcode)
                ),
            ));
        }
        // At most MAX_RECORD_BYTES (64 MiB), so it fits usize.
        let mut body = vec![0u8; len as usize];
        let m = self
            .fill(&mut body)
            .map_err(|e| (at, format!("cannot read further: {e}")))?;
        if (m as u64) < len {
            return Err((
                at,
                format!(
                    "the file ends at byte {} inside a {} record of {len} bytes that starts here: \
                     the recorder was killed while writing it, the file was cut, or the record's \
                     length field is corrupt",
                    at + RECORD_PREFIX + m as u64,
                    record_name(opcode)
                ),
            ));
        }
        match (self.in_summary, opcode) {
            (false, op::DATA_END) => {}
            (true, op::FOOTER) => {
                self.hasher.update(&prefix);
                self.hasher.update(&body[..body.len().min(16)]);
            }
            _ => {
                self.hasher.update(&prefix);
                self.hasher.update(&body);
            }
        }
        self.offset += RECORD_PREFIX + len;
        Ok(Some((opcode, body)))
    }

    fn data_section(&mut self) -> Result<(), Stop> {
        let at = self.offset;
        let Some((opcode, body)) = self.next_record()? else {
            return Err((
                at,
                format!("the file ends at byte {at}, before the MCAP header record"),
            ));
        };
        if opcode != op::HEADER {
            return Err((
                at,
                format!(
                    "expected the MCAP header record, found a {} record",
                    record_name(opcode)
                ),
            ));
        }
        parse_record(opcode, &body)
            .map_err(|e| (at, format!("the header record is malformed: {e}")))?;
        loop {
            let at = self.offset;
            match self.next_record()? {
                None => {
                    return Err((
                        at,
                        format!(
                            "the file ends at byte {at} after the last complete message, without \
                             the data-end record, summary and footer: the recorder was killed, \
                             or the file was cut"
                        ),
                    ))
                }
                Some((op::CHUNK, body)) => self.chunk(at, &body)?,
                Some((op::DATA_END, body)) => {
                    self.data_end(at, &body)?;
                    return self.summary_section();
                }
                Some((other, _)) => {
                    return Err((
                        at,
                        format!(
                            "unexpected {} record in the data section (a recording holds only \
                             chunks there): the record's opcode is corrupt, or the file was not \
                             written by the recorder",
                            record_name(other)
                        ),
                    ))
                }
            }
        }
    }

    fn chunk(&mut self, at: u64, body: &[u8]) -> Result<(), Stop> {
        let malformed = |e: String| (at, format!("the chunk record is malformed: {e}"));
        let Record::Chunk { header, data } = parse_record(op::CHUNK, body).map_err(malformed)?
        else {
            return Err((at, "the chunk record is malformed".into()));
        };
        if !header.compression.is_empty() {
            return Err((
                at,
                format!(
                    "the chunk is compressed with `{}`; recordings are written uncompressed and \
                     this reader decodes no compression",
                    header.compression
                ),
            ));
        }
        // message_start_time, message_end_time, uncompressed_size, uncompressed_crc, the
        // compression string (length prefix + bytes), compressed_size.
        let header_len = 8 + 8 + 8 + 4 + 4 + header.compression.len() as u64 + 8;
        if body.len() as u64 != header_len + header.compressed_size
            || header.uncompressed_size != header.compressed_size
        {
            return Err((
                at,
                format!(
                    "the chunk's sizes disagree (record body {} bytes, header {header_len} bytes, \
                     records {} bytes, uncompressed {} bytes): its header is corrupt",
                    body.len(),
                    header.compressed_size,
                    header.uncompressed_size
                ),
            ));
        }
        let computed = crc32fast::hash(&data);
        if computed != header.uncompressed_crc {
            return Err((
                at,
                format!(
                    "the chunk fails its CRC check (stored {:08x}, computed {computed:08x}): \
                     its bytes are corrupt",
                    header.uncompressed_crc
                ),
            ));
        }

        let mut messages = Vec::new();
        let mut pos = 0usize;
        while pos < data.len() {
            let rest = &data[pos..];
            if rest.len() < RECORD_PREFIX as usize {
                return Err((
                    at,
                    "the chunk ends inside a record's opcode and length".into(),
                ));
            }
            let opcode = rest[0];
            let len = u64_at(rest, 1);
            let end = RECORD_PREFIX
                .checked_add(len)
                .filter(|end| *end <= rest.len() as u64)
                .ok_or_else(|| {
                    (
                        at,
                        format!(
                            "a {} record inside the chunk runs past the chunk's end",
                            record_name(opcode)
                        ),
                    )
                })? as usize;
            let inner = &rest[RECORD_PREFIX as usize..end];
            let record = parse_record(opcode, inner).map_err(|e| {
                (
                    at,
                    format!(
                        "a {} record inside the chunk is malformed: {e}",
                        record_name(opcode)
                    ),
                )
            })?;
            match record {
                Record::Schema { header, .. } => self.add_schema(at, header)?,
                Record::Channel(channel) => self.add_channel(at, channel)?,
                Record::Message { header, data } => {
                    let channel = self.channels.get(&header.channel_id).ok_or_else(|| {
                        (
                            at,
                            format!(
                                "a message refers to channel {} which is not defined before it",
                                header.channel_id
                            ),
                        )
                    })?;
                    messages.push(RecordedMessage {
                        topic: Arc::clone(&channel.topic),
                        type_name: Arc::clone(&channel.type_name),
                        slice_element: channel.slice_element.clone(),
                        log_time_ns: header.log_time,
                        publish_time_ns: header.publish_time,
                        sequence: header.sequence,
                        data: data.into_owned(),
                    });
                }
                _ => {
                    return Err((
                        at,
                        format!("unexpected {} record inside the chunk", record_name(opcode)),
                    ))
                }
            }
            pos += end;
        }

        let bounds = messages
            .iter()
            .map(|m| m.log_time_ns)
            .fold(None, |acc: Option<(u64, u64)>, t| {
                Some(acc.map_or((t, t), |(lo, hi)| (lo.min(t), hi.max(t))))
            })
            .unwrap_or((0, 0));
        if (header.message_start_time, header.message_end_time) != bounds {
            return Err((
                at,
                format!(
                    "the chunk's time range {}..{} does not match its messages' {}..{}: its \
                     header is corrupt",
                    header.message_start_time, header.message_end_time, bounds.0, bounds.1
                ),
            ));
        }
        self.messages.extend(messages);
        Ok(())
    }

    fn add_schema(&mut self, at: u64, header: SchemaHeader) -> Result<(), Stop> {
        if header.id == 0 {
            return Err((at, format!("schema `{}` has the invalid id 0", header.name)));
        }
        match self.schemas.get(&header.id) {
            Some(known) if **known != *header.name => Err((
                at,
                format!(
                    "schema id {} is defined twice (`{known}`, `{}`)",
                    header.id, header.name
                ),
            )),
            Some(_) => Ok(()),
            None => {
                self.schemas.insert(header.id, header.name.into());
                Ok(())
            }
        }
    }

    fn add_channel(&mut self, at: u64, channel: mcap::records::Channel) -> Result<(), Stop> {
        let type_name = self.schemas.get(&channel.schema_id).ok_or_else(|| {
            (
                at,
                format!(
                    "channel `{}` refers to schema {} which is not defined before it",
                    channel.topic, channel.schema_id
                ),
            )
        })?;
        let info = ChannelInfo {
            topic: channel.topic.as_str().into(),
            type_name: Arc::clone(type_name),
            slice_element: channel
                .metadata
                .get(META_SLICE_ELEMENT)
                .map(|s| s.as_str().into()),
        };
        match self.channels.get(&channel.id) {
            Some(known) if *known != info => Err((
                at,
                format!(
                    "channel id {} is defined twice (`{}`, `{}`)",
                    channel.id, known.topic, info.topic
                ),
            )),
            Some(_) => Ok(()),
            None => {
                self.channels.insert(channel.id, info);
                Ok(())
            }
        }
    }

    fn data_end(&mut self, at: u64, body: &[u8]) -> Result<(), Stop> {
        let Ok(Record::DataEnd(end)) = parse_record(op::DATA_END, body) else {
            return Err((at, "the data-end record is malformed".into()));
        };
        let computed = core::mem::replace(&mut self.hasher, crc32fast::Hasher::new()).finalize();
        self.in_summary = true;
        if end.data_section_crc != computed {
            return Err((
                at,
                format!(
                    "the data section fails its CRC check (stored {:08x}, computed {computed:08x}): \
                     a byte before this offset outside the messages (which all passed their own \
                     checks) is corrupt",
                    end.data_section_crc
                ),
            ));
        }
        Ok(())
    }

    fn summary_section(&mut self) -> Result<(), Stop> {
        let summary_start = self.offset;
        let mut statistics: Option<(u64, Statistics)> = None;
        let mut any = false;
        loop {
            let at = self.offset;
            let Some((opcode, body)) = self.next_record()? else {
                return Err((
                    at,
                    format!(
                        "the file ends at byte {at} inside the summary section, before the \
                         footer: the file was cut"
                    ),
                ));
            };
            match opcode {
                op::FOOTER => return self.footer(at, &body, summary_start, any, statistics),
                op::SCHEMA
                | op::CHANNEL
                | op::STATISTICS
                | op::CHUNK_INDEX
                | op::ATTACHMENT_INDEX
                | op::METADATA_INDEX
                | op::SUMMARY_OFFSET => {
                    let record = parse_record(opcode, &body).map_err(|e| {
                        (
                            at,
                            format!(
                                "the summary's {} record is malformed: {e}",
                                record_name(opcode)
                            ),
                        )
                    })?;
                    if let Record::Statistics(s) = record {
                        statistics = Some((at, s));
                    }
                    any = true;
                }
                other => {
                    return Err((
                        at,
                        format!(
                            "unexpected {} record in the summary section",
                            record_name(other)
                        ),
                    ))
                }
            }
        }
    }

    fn footer(
        &mut self,
        at: u64,
        body: &[u8],
        summary_start: u64,
        any_summary: bool,
        statistics: Option<(u64, Statistics)>,
    ) -> Result<(), Stop> {
        if body.len() != 20 {
            return Err((
                at,
                format!("the footer record is {} bytes, not 20", body.len()),
            ));
        }
        let stored_start = u64_at(body, 0);
        let stored_crc = u32::from_le_bytes([body[16], body[17], body[18], body[19]]);
        let computed = core::mem::replace(&mut self.hasher, crc32fast::Hasher::new()).finalize();
        if stored_crc != computed {
            return Err((
                summary_start,
                format!(
                    "the summary section fails its CRC check (stored {stored_crc:08x}, computed \
                     {computed:08x}): a byte between offsets {summary_start} and {} is corrupt",
                    self.offset
                ),
            ));
        }
        let expected_start = if any_summary { summary_start } else { 0 };
        if stored_start != expected_start {
            return Err((
                at,
                format!(
                    "the footer places the summary at byte {stored_start}, it starts at \
                     {expected_start}"
                ),
            ));
        }
        if let Some((stats_at, stats)) = statistics {
            let mut read: HashMap<&str, u64> = HashMap::new();
            for m in &self.messages {
                *read.entry(&m.topic).or_default() += 1;
            }
            let mismatch = stats.channel_message_counts.iter().find(|(id, count)| {
                let topic = self.channels.get(id).map(|c| &*c.topic);
                topic.and_then(|t| read.get(t)).copied().unwrap_or(0) != **count
            });
            if stats.message_count != self.messages.len() as u64 || mismatch.is_some() {
                return Err((
                    stats_at,
                    format!(
                        "the summary counts {} messages, the data section holds {}",
                        stats.message_count,
                        self.messages.len()
                    ),
                ));
            }
        }
        let end = self.offset;
        let mut magic = [0u8; 8];
        let n = self
            .fill(&mut magic)
            .map_err(|e| (end, format!("cannot read further: {e}")))?;
        if n < magic.len() {
            return Err((
                end,
                format!(
                    "the file ends at byte {} inside the closing magic bytes: the file was cut",
                    end + n as u64
                ),
            ));
        }
        if magic != MAGIC {
            return Err((end, "the closing magic bytes are corrupt".into()));
        }
        let mut extra = 0u64;
        let mut buf = [0u8; 4096];
        loop {
            match self.fill(&mut buf) {
                Ok(0) => break,
                Ok(k) => extra += k as u64,
                Err(e) => return Err((end + 8, format!("cannot read further: {e}"))),
            }
        }
        if extra > 0 {
            return Err((
                end + 8,
                format!("{extra} bytes follow the closing magic bytes"),
            ));
        }
        Ok(())
    }
}
