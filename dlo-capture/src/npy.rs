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
    let values: Vec<f32> = match descr.as_str() {
        "'<f4'" => file
            .into_vec::<f32>()
            .map_err(|e| npy_err(path, format!("truncated or corrupt data: {e}")))?,
        "'<f8'" => file
            .into_vec::<f64>()
            .map_err(|e| npy_err(path, format!("truncated or corrupt data: {e}")))?
            .into_iter()
            .map(|v| v as f32)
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

/// Brackets a float array's header nests at most: the dict and the shape tuple.
const MAX_HEADER_NESTING: usize = 2;

/// Refuses a header whose brackets nest deeper than [`MAX_HEADER_NESTING`] before `npyz` parses
/// it: its Python-literal parser takes time exponential in the nesting (14 nested `{` took 11 s;
/// found by `fuzz/`, target `capture_images`). Bytes that are not a `.npy` header are left to
/// `npyz`'s own errors.
fn check_header_nesting(bytes: &[u8]) -> Result<(), String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Ok(());
    }
    let (len, start): (usize, usize) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        _ if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Ok(()),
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
