//! A capture folder's JSON: `camera.json` and `frames.json` (docs/formats.md, "The capture
//! folder"), read by `dlo_capture::load_capture`.
//!
//! Input: the bytes of `camera.json`, a NUL byte, the bytes of `frames.json` (JSON text holds
//! no raw NUL, so the split is unambiguous; without a NUL, `frames.json` is empty). A folder
//! that loads must hold what the reader promises (two frames or more, a depth frame among
//! them); a refused one names `camera.json` or `frames.json`. The masks and depth it names are
//! then read when they lie in the folder (their decoding is [`crate::capture_images`]'s).

use std::path::{Component, Path};

use dlo_capture::load_capture;

use crate::{assert_names, put, scratch};

/// Whether `path` (as named in `frames.json`, joined to the folder) stays inside `dir`: the
/// harness reads nothing else (a name like `/dev/zero` would only test the OS).
fn inside(dir: &Path, path: &Path) -> bool {
    path.strip_prefix(dir)
        .is_ok_and(|rel| rel.components().all(|c| matches!(c, Component::Normal(_))))
}

/// One input.
pub fn run(data: &[u8]) {
    let (camera, frames) = match data.iter().position(|&b| b == 0) {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    let dir = scratch("capture_json");
    put(&dir.join("camera.json"), camera);
    put(&dir.join("frames.json"), frames);
    let capture = match load_capture(&dir) {
        Ok(c) => c,
        Err(e) => {
            assert_names(&e, &["camera.json", "frames.json"]);
            return;
        }
    };
    assert!(capture.frames.len() >= 2, "a capture needs two frames");
    assert!(capture.camera.width() > 0 && capture.camera.height() > 0);
    if let Some(depth) = &capture.depth {
        assert!(depth.frame < capture.frames.len());
    }
    let files = capture
        .frames
        .iter()
        .flat_map(|f| [f.mask.as_deref(), f.image.as_deref()])
        .flatten()
        .chain(capture.depth.as_ref().map(|d| d.file.as_path()));
    if files.into_iter().all(|p| inside(&dir, p)) {
        if let Err(e) = capture.load_frames() {
            assert_names(&e, &["frames.json", dir.to_str().unwrap_or("/")]);
        }
        if let Err(e) = capture.load_depth() {
            assert_names(&e, &["frames.json", dir.to_str().unwrap_or("/")]);
        }
        if let Err(e) = capture.load_rgb(0) {
            assert_names(&e, &["frames.json", dir.to_str().unwrap_or("/")]);
        }
    }
}
