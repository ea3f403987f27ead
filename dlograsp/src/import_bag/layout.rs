//! The record layout of a ROS 1 bag (format 2.0), checked before the `rosbag` crate reads it.
//!
//! A bag is the line `#ROSBAG V2.0\n` and then records, each a header (`u32` length, then
//! `u32`-length-prefixed `name=value` fields, one of them `op`) and data (`u32` length, bytes).
//! The first record, the bag header (`op` 3), says where the index section starts
//! (`index_pos`) and how many connections and chunks the bag has; the chunk section before it
//! holds chunks (`op` 5) and their index data (`op` 4), the index section connections (`op` 7)
//! and chunk infos (`op` 6). The recorder writes `index_pos` when it closes the bag.
//!
//! `rosbag` slices its memory map at `index_pos` without a check, so a cut file or a bag
//! whose recorder was killed would panic inside it. This walk reads only the record headers
//! (seeking over the data) and refuses such a file with the byte offset of the first record
//! that is not all there.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use super::ImportError;

/// The first line of a bag of format 2.0.
pub const MAGIC: &[u8; 13] = b"#ROSBAG V2.0\n";

/// The largest record header read (a header is a few fields; a connection's holds the message
/// definition, a few kB).
const MAX_HEADER_BYTES: u32 = 1 << 20;

const OP_BAG_HEADER: u8 = 0x03;
const OP_CHUNK: u8 = 0x05;
const OP_INDEX_DATA: u8 = 0x04;
const OP_CONNECTION: u8 = 0x07;
const OP_CHUNK_INFO: u8 = 0x06;

/// Where the records of a checked bag are.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Layout {
    /// The file's length in bytes.
    pub len: u64,
    /// Where the index section starts.
    pub index_pos: u64,
    /// The byte offset of every record of the chunk section, in file order (what `rosbag`'s
    /// chunk iterator yields, one for one).
    pub chunk_section: Vec<u64>,
}

impl Layout {
    /// Where the `i`-th record of the chunk section starts, for messages.
    pub fn chunk_record_offset(&self, i: usize) -> u64 {
        self.chunk_section.get(i).copied().unwrap_or(self.index_pos)
    }
}

/// One record's header fields and extent.
struct Record {
    op: u8,
    fields: Vec<(String, Vec<u8>)>,
    end: u64,
}

struct Walker<'a> {
    path: &'a Path,
    file: BufReader<File>,
    len: u64,
}

impl Walker<'_> {
    fn truncated(&self, offset: u64, what: String) -> ImportError {
        ImportError::Truncated {
            path: self.path.to_path_buf(),
            offset,
            len: self.len,
            what,
        }
    }

    fn damaged(&self, offset: u64, reason: impl Into<String>) -> ImportError {
        ImportError::Damaged {
            path: self.path.to_path_buf(),
            offset,
            reason: reason.into(),
        }
    }

    fn u32_at(&mut self, at: u64, what: &str) -> Result<u32, ImportError> {
        if at + 4 > self.len {
            return Err(self.truncated(at, format!("the file ends inside {what}")));
        }
        let mut b = [0u8; 4];
        self.file
            .read_exact(&mut b)
            .map_err(|e| ImportError::io(self.path, e))?;
        Ok(u32::from_le_bytes(b))
    }

    /// The record at `at`: its header read, its data skipped.
    fn record(&mut self, at: u64) -> Result<Record, ImportError> {
        self.file
            .seek(SeekFrom::Start(at))
            .map_err(|e| ImportError::io(self.path, e))?;
        let header_len = self.u32_at(at, "a record's header length")?;
        if header_len > MAX_HEADER_BYTES {
            return Err(self.damaged(
                at,
                format!("a record header of {header_len} bytes (more than {MAX_HEADER_BYTES})"),
            ));
        }
        let data_at = at + 4 + u64::from(header_len);
        if data_at + 4 > self.len {
            return Err(self.truncated(
                at,
                format!("the record there has a header of {header_len} bytes"),
            ));
        }
        let mut header = vec![0u8; header_len as usize];
        self.file
            .read_exact(&mut header)
            .map_err(|e| ImportError::io(self.path, e))?;
        let data_len = self.u32_at(data_at, "a record's data length")?;
        let end = data_at + 4 + u64::from(data_len);
        if end > self.len {
            return Err(self.truncated(at, format!("the record there needs {} bytes", end - at)));
        }
        let fields = parse_fields(&header).map_err(|reason| self.damaged(at, reason))?;
        let op = match fields.iter().find(|(name, _)| name == "op") {
            Some((_, v)) if v.len() == 1 => v[0],
            _ => return Err(self.damaged(at, "a record header without a one-byte `op` field")),
        };
        Ok(Record { op, fields, end })
    }
}

/// The `name=value` fields of a record header.
fn parse_fields(mut header: &[u8]) -> Result<Vec<(String, Vec<u8>)>, String> {
    let mut fields = Vec::new();
    while !header.is_empty() {
        let Some((len, rest)) = header.split_first_chunk::<4>() else {
            return Err("a record header field is cut".into());
        };
        let len = u32::from_le_bytes(*len) as usize;
        if rest.len() < len {
            return Err("a record header field is longer than its header".into());
        }
        let (field, rest) = rest.split_at(len);
        let Some(eq) = field.iter().position(|&b| b == b'=') else {
            return Err("a record header field without `=`".into());
        };
        fields.push((
            String::from_utf8_lossy(&field[..eq]).into_owned(),
            field[eq + 1..].to_vec(),
        ));
        header = rest;
    }
    Ok(fields)
}

fn field_u64(fields: &[(String, Vec<u8>)], name: &str) -> Option<u64> {
    let (_, v) = fields.iter().find(|(n, _)| n == name)?;
    match v.len() {
        8 => Some(u64::from_le_bytes(v.as_slice().try_into().ok()?)),
        4 => Some(u64::from(u32::from_le_bytes(v.as_slice().try_into().ok()?))),
        _ => None,
    }
}

/// Checks that `path` is a complete bag of format 2.0: the magic line, the bag header, every
/// record of the chunk section up to `index_pos` and of the index section up to the end of
/// the file, as many chunks and connections as the header says.
pub fn check(path: &Path) -> Result<Layout, ImportError> {
    let file = File::open(path).map_err(|e| ImportError::io(path, e))?;
    let len = file.metadata().map_err(|e| ImportError::io(path, e))?.len();
    let mut w = Walker {
        path,
        file: BufReader::new(file),
        len,
    };
    let mut magic = [0u8; 13];
    let n = w
        .file
        .read(&mut magic)
        .map_err(|e| ImportError::io(path, e))?;
    if n < magic.len() || &magic != MAGIC {
        let reason = if magic.starts_with(b"#ROSBAG V") {
            let line = magic.split(|&b| b == b'\n').next().unwrap_or(&magic);
            format!(
                "it is a `{}` file; this reads format 2.0 (ROS 1 since C Turtle)",
                String::from_utf8_lossy(line)
            )
        } else {
            "it does not start with `#ROSBAG V2.0`".to_string()
        };
        return Err(ImportError::NotABag {
            path: path.to_path_buf(),
            reason,
        });
    }
    let start = MAGIC.len() as u64;
    let header = w.record(start)?;
    if header.op != OP_BAG_HEADER {
        return Err(w.damaged(start, "the first record is not the bag header"));
    }
    let (Some(index_pos), Some(conn_count), Some(chunk_count)) = (
        field_u64(&header.fields, "index_pos"),
        field_u64(&header.fields, "conn_count"),
        field_u64(&header.fields, "chunk_count"),
    ) else {
        return Err(w.damaged(
            start,
            "the bag header lacks `index_pos`, `conn_count` or `chunk_count`",
        ));
    };
    if index_pos == 0 {
        return Err(ImportError::Unindexed {
            path: path.to_path_buf(),
        });
    }
    if index_pos < header.end {
        return Err(w.damaged(
            start,
            format!("the index position {index_pos} lies inside the bag header"),
        ));
    }
    let mut chunk_section = Vec::new();
    let mut chunks = 0;
    let mut at = header.end;
    while at < index_pos.min(len) {
        let r = w.record(at).map_err(|e| match e {
            ImportError::Truncated {
                path,
                offset,
                len,
                what,
            } => ImportError::Truncated {
                path,
                offset,
                len,
                what: format!("{what}; {chunks} of the bag's {chunk_count} chunks lie before it"),
            },
            e => e,
        })?;
        match r.op {
            OP_CHUNK => chunks += 1,
            OP_INDEX_DATA => {}
            op => {
                return Err(w.damaged(at, format!("a record of op {op:#04x} in the chunk section")))
            }
        }
        if r.end > index_pos {
            return Err(w.damaged(
                at,
                format!("a chunk-section record runs past the index at byte {index_pos}"),
            ));
        }
        chunk_section.push(at);
        at = r.end;
    }
    if index_pos > len {
        return Err(w.truncated(
            len,
            format!("the index section is missing (the bag header puts it at byte {index_pos})"),
        ));
    }
    let mut connections = 0;
    let mut infos = 0;
    let mut at = index_pos;
    while at < len {
        let r = w.record(at)?;
        match r.op {
            OP_CONNECTION => connections += 1,
            OP_CHUNK_INFO => infos += 1,
            op => {
                return Err(w.damaged(at, format!("a record of op {op:#04x} in the index section")))
            }
        }
        at = r.end;
    }
    if chunks != chunk_count || infos != chunk_count || connections != conn_count {
        return Err(w.truncated(
            len,
            format!(
                "records: the bag header promises {chunk_count} chunks and {conn_count} \
                 connections, the file holds {chunks} chunks, {infos} chunk infos and \
                 {connections} connections"
            ),
        ));
    }
    Ok(Layout {
        len,
        index_pos,
        chunk_section,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, value: &[u8]) -> Vec<u8> {
        let mut f = ((name.len() + 1 + value.len()) as u32)
            .to_le_bytes()
            .to_vec();
        f.extend_from_slice(name.as_bytes());
        f.push(b'=');
        f.extend_from_slice(value);
        f
    }

    fn record(fields: &[Vec<u8>], data: &[u8]) -> Vec<u8> {
        let header: Vec<u8> = fields.concat();
        let mut r = (header.len() as u32).to_le_bytes().to_vec();
        r.extend(header);
        r.extend((data.len() as u32).to_le_bytes());
        r.extend_from_slice(data);
        r
    }

    /// A bag with one empty chunk and one connection, its index at `index_pos` (None: where
    /// it is).
    fn bag(index_pos: Option<u64>) -> Vec<u8> {
        let header = |pos: u64| {
            record(
                &[
                    field("op", &[OP_BAG_HEADER]),
                    field("index_pos", &pos.to_le_bytes()),
                    field("conn_count", &1u32.to_le_bytes()),
                    field("chunk_count", &1u32.to_le_bytes()),
                ],
                &[b' '; 16],
            )
        };
        let chunk = record(
            &[
                field("op", &[OP_CHUNK]),
                field("compression", b"none"),
                field("size", &0u32.to_le_bytes()),
            ],
            &[],
        );
        let connection = record(
            &[
                field("op", &[OP_CONNECTION]),
                field("conn", &0u32.to_le_bytes()),
            ],
            &field("type", b"std_msgs/Bool"),
        );
        let info = record(&[field("op", &[OP_CHUNK_INFO])], &[]);
        let at = (MAGIC.len() + header(0).len() + chunk.len()) as u64;
        [
            MAGIC.to_vec(),
            header(index_pos.unwrap_or(at)),
            chunk,
            connection,
            info,
        ]
        .concat()
    }

    fn check_bytes(bytes: &[u8]) -> Result<Layout, ImportError> {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.bag");
        std::fs::write(&path, bytes).unwrap();
        check(&path)
    }

    #[test]
    fn a_whole_bag_gives_its_records() {
        let bytes = bag(None);
        let layout = check_bytes(&bytes).unwrap();
        assert_eq!(layout.len, bytes.len() as u64);
        assert_eq!(layout.chunk_section.len(), 1);
        // The magic, then the bag header: its length, 69 bytes of fields, its data's length
        // and 16 bytes of padding.
        assert_eq!(layout.chunk_record_offset(0), 13 + 4 + 69 + 4 + 16);
    }

    #[test]
    fn every_cut_is_refused_with_its_offset() {
        let bytes = bag(None);
        let whole = check_bytes(&bytes).unwrap();
        for len in 13..bytes.len() {
            match check_bytes(&bytes[..len]) {
                Err(ImportError::Truncated { offset, len: l, .. }) => {
                    assert_eq!(l, len as u64);
                    assert!(offset <= len as u64, "{offset} > {len}");
                }
                other => panic!("cut at {len}: {other:?}"),
            }
        }
        assert!(whole.index_pos < bytes.len() as u64);
    }

    #[test]
    fn an_unclosed_bag_and_other_files_are_named() {
        assert!(matches!(
            check_bytes(&bag(Some(0))),
            Err(ImportError::Unindexed { .. })
        ));
        let e = check_bytes(b"#ROSBAG V1.2\nrest").unwrap_err().to_string();
        assert!(e.contains("`#ROSBAG V1.2` file"), "{e}");
        let e = check_bytes(b"hello").unwrap_err().to_string();
        assert!(
            e.ends_with("not a ROS 1 bag: it does not start with `#ROSBAG V2.0`"),
            "{e}"
        );
    }
}
