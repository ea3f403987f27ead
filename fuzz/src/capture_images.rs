//! A capture folder's images: the mask PNG, the RGB PNG and the depth `.npy` of a 16 × 12
//! camera, read by `Capture::load_frames`, `Capture::load_rgb` and `Capture::load_depth`.
//!
//! Input: a selector byte (`0` mask, `1` RGB image, `2` depth, modulo 3), then the file's
//! bytes, written as frame 0's `mask/000.png`, `rgb/000.png` or `depth/000.npy` of a folder
//! whose JSON is valid and whose frame 1 is a valid mask. What reads must have the camera's
//! size; what is refused names the file.

use std::sync::OnceLock;

use dlo_capture::{load_capture, CaptureWriter, FrameRecord};
use dlo_core::camera::{Camera, Distortion};
use dlo_core::grid::Grid;
use dlo_core::init::DepthKind;
use dlo_core::pose::Pose;

use crate::{assert_names, put, scratch};

/// The camera's size.
pub const WIDTH: usize = 16;
/// The camera's size.
pub const HEIGHT: usize = 12;

/// The folder the target writes into: a capture of two frames, with an RGB image and depth.
pub fn write_folder(dir: &std::path::Path) {
    let camera = Camera::new(
        WIDTH,
        HEIGHT,
        20.0,
        20.0,
        7.5,
        5.5,
        Distortion::from_array([0.0; 5]),
    )
    .expect("a valid camera");
    let mask = Grid::from_fn(WIDTH, HEIGHT, |u, v| u == v);
    let rgb: Vec<u8> = (0..WIDTH * HEIGHT * 3).map(|i| (i * 7) as u8).collect();
    let frame = FrameRecord {
        mask: &mask,
        rgb: Some(&rgb),
        world_from_camera: Pose::identity(),
    };
    let depth = Grid::from_fn(WIDTH, HEIGHT, |u, v| 1.0 + (u + v) as f32 * 0.01);
    CaptureWriter::new(dir)
        .write(
            &camera,
            &[frame, frame],
            Some((0, &depth, DepthKind::Depth)),
            Some("cable"),
        )
        .expect("the capture writes");
}

/// One input.
pub fn run(data: &[u8]) {
    static FOLDER: OnceLock<std::path::PathBuf> = OnceLock::new();
    let dir = FOLDER.get_or_init(|| {
        let dir = scratch("capture_images");
        write_folder(&dir);
        dir
    });
    let Some((&selector, bytes)) = data.split_first() else {
        return;
    };
    let capture = load_capture(dir).expect("the harness's capture loads");
    match selector % 3 {
        0 => {
            let path = dir.join("mask/000.png");
            put(&path, bytes);
            match capture.load_frames() {
                Ok(frames) => {
                    assert_eq!(frames.len(), 2);
                    let m = &frames[0].mask;
                    assert_eq!((m.width(), m.height()), (WIDTH, HEIGHT));
                }
                Err(e) => assert_names(&e, &["mask/000.png"]),
            }
        }
        1 => {
            let path = dir.join("rgb/000.png");
            put(&path, bytes);
            match capture.load_rgb(0) {
                Ok(rgb) => assert_eq!(rgb.len(), WIDTH * HEIGHT * 3),
                Err(e) => assert_names(&e, &["rgb/000.png"]),
            }
        }
        _ => {
            let path = dir.join("depth/000.npy");
            put(&path, bytes);
            match capture.load_depth() {
                Ok(depth) => {
                    assert_eq!(depth.frame, 0);
                    let v = &depth.values;
                    assert_eq!((v.width(), v.height()), (WIDTH, HEIGHT));
                }
                Err(e) => assert_names(&e, &["depth/000.npy"]),
            }
        }
    }
}
