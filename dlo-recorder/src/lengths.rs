//! The length prefixes of a record body, checked before `mcap` parses it.
//!
//! `mcap::parse_record` allocates a string or byte field to the length its prefix claims before
//! it finds that the body is shorter: a 40-byte header record claiming a 3.7 GB profile string
//! made the reader allocate 3.7 GB (found by `fuzz/`, target `recording`). Every length prefix
//! of every record type is therefore checked here against the bytes left in the body, so no
//! field can claim more than the record holds (itself at most
//! [`MAX_RECORD_BYTES`](crate::reader::MAX_RECORD_BYTES)).

use mcap::records::op;

/// A field of a record body, in order.
#[derive(Clone, Copy)]
enum Field {
    /// `n` bytes of fixed-size fields.
    Fixed(usize),
    /// A `u32` length, then that many bytes (strings, byte arrays, maps, arrays).
    Len32,
    /// A `u64` length, then that many bytes.
    Len64,
    /// A `u32` length, then string–string pairs filling it (metadata).
    StringMap,
}

use Field::{Fixed, Len32, Len64, StringMap};

/// The fields of a record type, as far as its length prefixes reach (`MESSAGE`'s data is the
/// rest of the body and needs no check).
fn layout(opcode: u8) -> &'static [Field] {
    match opcode {
        op::HEADER => &[Len32, Len32],
        op::SCHEMA => &[Fixed(2), Len32, Len32, Len32],
        op::CHANNEL => &[Fixed(4), Len32, Len32, StringMap],
        op::CHUNK => &[Fixed(28), Len32, Len64],
        op::MESSAGE_INDEX => &[Fixed(2), Len32],
        op::CHUNK_INDEX => &[Fixed(32), Len32, Fixed(8), Len32],
        op::ATTACHMENT => &[Fixed(16), Len32, Len32, Len64],
        op::ATTACHMENT_INDEX => &[Fixed(40), Len32, Len32],
        op::STATISTICS => &[Fixed(42), Len32],
        op::METADATA => &[Len32, StringMap],
        op::METADATA_INDEX => &[Fixed(16), Len32],
        _ => &[],
    }
}

/// Takes a length prefix of `width` bytes at `*at` and the bytes it claims; errors name the
/// field by position.
fn take<'a>(
    body: &'a [u8],
    at: &mut usize,
    width: usize,
    field: usize,
) -> Result<&'a [u8], String> {
    let prefix = body
        .get(*at..*at + width)
        .ok_or_else(|| format!("field {field} ends inside its length"))?;
    let mut b = [0u8; 8];
    b[..width].copy_from_slice(prefix);
    let len = u64::from_le_bytes(b);
    let start = *at + width;
    let left = (body.len() - start) as u64;
    if len > left {
        return Err(format!(
            "field {field} claims {len} bytes, {left} are left in the record"
        ));
    }
    *at = start + len as usize;
    Ok(&body[start..*at])
}

/// Checks that every length prefix of a record of type `opcode` fits in `body`.
pub(crate) fn check(opcode: u8, body: &[u8]) -> Result<(), String> {
    let mut at = 0;
    for (i, field) in layout(opcode).iter().enumerate() {
        match *field {
            Fixed(n) => {
                if body.len() < at + n {
                    return Err(format!("the record ends inside field {i}"));
                }
                at += n;
            }
            Len32 => {
                take(body, &mut at, 4, i)?;
            }
            Len64 => {
                take(body, &mut at, 8, i)?;
            }
            StringMap => {
                let map = take(body, &mut at, 4, i)?;
                let mut k = 0;
                while k < map.len() {
                    take(map, &mut k, 4, i)?;
                    take(map, &mut k, 4, i)?;
                }
            }
        }
    }
    Ok(())
}

/// `mcap::parse_record`, after [`check`].
pub(crate) fn parse_record(opcode: u8, body: &[u8]) -> Result<mcap::records::Record<'_>, String> {
    check(opcode, body)?;
    mcap::parse_record(opcode, body).map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_header_claiming_gigabytes_is_refused_before_any_allocation() {
        // As the fuzzer found it: a profile string of 0xdcdcdcdc bytes in a 12-byte header.
        let mut body = vec![0xdc, 0xdc, 0xdc, 0xdc];
        body.extend_from_slice(b"dlograsp");
        let e = parse_record(op::HEADER, &body).unwrap_err();
        assert!(e.contains("claims 3705461980 bytes, 8 are left"), "{e}");
    }

    #[test]
    fn well_formed_records_pass() {
        let mut header = Vec::new();
        for s in ["dlograsp", "lib"] {
            header.extend_from_slice(&(s.len() as u32).to_le_bytes());
            header.extend_from_slice(s.as_bytes());
        }
        assert!(parse_record(op::HEADER, &header).is_ok());
        let mut map = Vec::new();
        for s in ["k", "v"] {
            map.extend_from_slice(&(s.len() as u32).to_le_bytes());
            map.extend_from_slice(s.as_bytes());
        }
        let mut metadata = Vec::new();
        metadata.extend_from_slice(&1u32.to_le_bytes());
        metadata.push(b'm');
        metadata.extend_from_slice(&(map.len() as u32).to_le_bytes());
        metadata.extend_from_slice(&map);
        assert_eq!(check(op::METADATA, &metadata), Ok(()));
        metadata[5] = 0xff; // the map's length beyond the record
        assert!(check(op::METADATA, &metadata).is_err());
    }
}
