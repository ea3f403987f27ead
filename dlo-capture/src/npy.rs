//! Little-endian float `.npy` arrays of shape (height, width), read and written with `npyz`.

use std::path::Path;

use dlo_core::grid::Grid;
use npyz::WriterBuilder;

use crate::{write_atomic, CaptureError};

fn npy_err(path: &Path, reason: impl Into<String>) -> CaptureError {
    CaptureError::Npy {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Reads a C-order float32 (or float64, converted) array of shape `(height, width)`.
pub fn read_npy_f32(path: &Path, width: usize, height: usize) -> Result<Grid<f32>, CaptureError> {
    let bytes = std::fs::read(path).map_err(|e| CaptureError::io(path, e))?;
    check_header_nesting(&bytes).map_err(|reason| npy_err(path, reason))?;
    let file = npyz::NpyFile::new(&bytes[..])
        .map_err(|e| npy_err(path, format!("not a .npy file: {e}")))?;
    if file.order() != npyz::Order::C {
        return Err(npy_err(
            path,
            "array is in Fortran order; save it in C order",
        ));
    }
    let shape = file.shape().to_vec();
    if shape != [height as u64, width as u64] {
        return Err(npy_err(
            path,
            format!("shape is {shape:?}, expected [{height}, {width}] (height, width) as in camera.json"),
        ));
    }
    let descr = file.dtype().descr();
    // The values are decoded from the bytes after the header in one pass (npyz's reader yields a
    // `Result` per value: 3.5 ms of `reconstruct`'s 75 for a 640 × 480 depth map, issue 14).
    let data = header_span(&bytes).map_or(&[][..], |(start, len)| {
        bytes.get(start.saturating_add(len)..).unwrap_or(&[])
    });
    let n = width * height;
    let truncated = |size: usize| {
        npy_err(
            path,
            format!(
                "truncated or corrupt data: {} bytes after the header, {n} values of {size} bytes \
                 expected",
                data.len()
            ),
        )
    };
    let values: Vec<f32> = match descr.as_str() {
        "'<f4'" => data
            .get(..n * 4)
            .ok_or_else(|| truncated(4))?
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect(),
        "'<f8'" => data
            .get(..n * 8)
            .ok_or_else(|| truncated(8))?
            .chunks_exact(8)
            .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32)
            .collect(),
        other => {
            return Err(npy_err(
                path,
                format!("dtype is {other}, expected little-endian float32 ('<f4')"),
            ))
        }
    };
    Grid::from_vec(width, height, values)
        .ok_or_else(|| npy_err(path, "data length does not match the shape"))
}

/// Where a `.npy` file's header text lies, `(start, len)`: after the magic, the version and
/// the header's length (two bytes in version 1, four after); `None` for bytes that do not begin
/// so. The data follows the header.
fn header_span(bytes: &[u8]) -> Option<(usize, usize)> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return None;
    }
    match bytes[6] {
        1 => Some((usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10)),
        _ if bytes.len() >= 12 => Some((
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        )),
        _ => None,
    }
    .map(|(len, start)| (start, len))
}

/// Brackets a float array's header nests at most: the dict and the shape tuple.
const MAX_HEADER_NESTING: usize = 2;

/// Refuses a header whose brackets nest deeper than [`MAX_HEADER_NESTING`] before `npyz` parses
/// it: its Python-literal parser takes time exponential in the nesting (14 nested `{` took 11 s;
/// found by `fuzz/`, target `capture_images`). Bytes that are not a `.npy` header are left to
/// `npyz`'s own errors.
fn check_header_nesting(bytes: &[u8]) -> Result<(), String> {
    let Some((start, len)) = header_span(bytes) else {
        return Ok(());
    };
    let header = &bytes[start..bytes.len().min(start.saturating_add(len))];
    let mut depth = 0usize;
    for &b in header {
        match b {
            b'{' | b'(' | b'[' => {
                depth += 1;
                if depth > MAX_HEADER_NESTING {
                    return Err(format!(
                        "the header nests brackets more than {MAX_HEADER_NESTING} deep; a float \
                         array's header is {{'descr': '<f4', 'fortran_order': False, 'shape': (H, W)}}"
                    ));
                }
            }
            b'}' | b')' | b']' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    Ok(())
}

/// Writes `grid` as a C-order `<f4` array of shape `(height, width)`, atomically.
pub fn write_npy_f32(path: &Path, grid: &Grid<f32>) -> Result<(), CaptureError> {
    let mut bytes = Vec::new();
    {
        let mut w = npyz::WriteOptions::new()
            .default_dtype()
            .shape(&[grid.height() as u64, grid.width() as u64])
            .writer(&mut bytes)
            .begin_nd()
            .map_err(|e| CaptureError::io(path, e))?;
        w.extend(grid.data().iter().copied())
            .map_err(|e| CaptureError::io(path, e))?;
        w.finish().map_err(|e| CaptureError::io(path, e))?;
    }
    write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_shape_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.npy");
        let g = Grid::from_fn(4, 3, |u, v| (u * 10 + v) as f32 + 0.5);
        write_npy_f32(&p, &g).unwrap();
        assert_eq!(read_npy_f32(&p, 4, 3).unwrap(), g);
        let err = read_npy_f32(&p, 3, 4).unwrap_err().to_string();
        assert!(err.contains("d.npy") && err.contains("shape"), "{err}");
    }

    /// A `.npy` file of `values` in the shape, written by npyz.
    fn npy_bytes<T: npyz::AutoSerialize>(
        shape: &[u64],
        values: impl IntoIterator<Item = T>,
    ) -> Vec<u8> {
        let mut bytes = Vec::new();
        let mut writer = npyz::WriteOptions::new()
            .default_dtype()
            .shape(shape)
            .writer(&mut bytes)
            .begin_nd()
            .unwrap();
        writer.extend(values).unwrap();
        writer.finish().unwrap();
        bytes
    }

    /// The values decoded from the bytes after the header are npyz's own, bit for bit: float32
    /// and float64 (converted), a version-1 and a version-2 header, NaN and infinities, and
    /// bytes after the data (ignored, as npyz ignores them).
    #[test]
    fn decoded_values_are_npyzs() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.npy");
        let (w, h) = (7, 5);
        let f64s: Vec<f64> = (0..w * h)
            .map(|i| match i {
                3 => f64::NAN,
                4 => f64::INFINITY,
                5 => -0.0,
                _ => (i as f64 * 0.37).sin() * 1e3,
            })
            .collect();
        for version in [1u8, 2] {
            for double in [false, true] {
                let shape = [h as u64, w as u64];
                let mut bytes = if double {
                    npy_bytes(&shape, f64s.iter().copied())
                } else {
                    npy_bytes(&shape, f64s.iter().map(|&v| v as f32))
                };
                if version == 2 {
                    // the same header text behind a four-byte length: version 2.0
                    let len = u16::from_le_bytes([bytes[8], bytes[9]]);
                    let mut v2 = b"\x93NUMPY\x02\x00".to_vec();
                    v2.extend_from_slice(&u32::from(len).to_le_bytes());
                    v2.extend_from_slice(&bytes[10..]);
                    bytes = v2;
                }
                bytes.extend_from_slice(b"trailing");
                std::fs::write(&p, &bytes).unwrap();
                let got = read_npy_f32(&p, w, h).unwrap();
                let want: Vec<f32> = if double {
                    npyz::NpyFile::new(&bytes[..])
                        .unwrap()
                        .into_vec::<f64>()
                        .unwrap()
                        .into_iter()
                        .map(|v| v as f32)
                        .collect()
                } else {
                    npyz::NpyFile::new(&bytes[..])
                        .unwrap()
                        .into_vec::<f32>()
                        .unwrap()
                };
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(got.data()),
                    bits(&want),
                    "version {version}, f64 {double}"
                );
            }
        }
    }

    #[test]
    fn truncated_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.npy");
        write_npy_f32(&p, &Grid::filled(8, 8, 1.0)).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 10]).unwrap();
        let err = read_npy_f32(&p, 8, 8).unwrap_err().to_string();
        assert!(err.contains("d.npy"), "{err}");
        std::fs::write(&p, b"garbage").unwrap();
        assert!(read_npy_f32(&p, 8, 8)
            .unwrap_err()
            .to_string()
            .contains("not a .npy"));
    }

    #[test]
    fn a_deeply_nested_header_is_refused_at_once() {
        // The fuzzer's input, shortened: `fortran_order` set to 14 nested dicts made npyz's
        // header parser run for 11 s.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("d.npy");
        let header = format!(
            "{{'descr': '<f4', 'fortran_order': {}False, 'shape': (12, 16), }}",
            "{".repeat(14)
        );
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
        bytes.extend_from_slice(header.as_bytes());
        std::fs::write(&p, &bytes).unwrap();
        let e = read_npy_f32(&p, 16, 12).unwrap_err().to_string();
        assert!(e.contains("d.npy") && e.contains("nests brackets"), "{e}");
        std::fs::write(&p, b"garbage").unwrap();
        assert!(read_npy_f32(&p, 8, 8)
            .unwrap_err()
            .to_string()
            .contains("not a .npy"));
    }
}
