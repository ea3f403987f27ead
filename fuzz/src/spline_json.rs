//! The spline JSON (docs/formats.md, "The spline JSON"), read by `SplineFile::read`: a
//! reconstruction's output, and the reference `evaluate` measures against.
//!
//! Input: the file's bytes. A file that reads gives a valid spline and palm pose, and written
//! back and read again it is the same value; a refused one names the file.

use dlo_capture::SplineFile;

use crate::{assert_names, put, scratch};

/// One input.
pub fn run(data: &[u8]) {
    let dir = scratch("spline_json");
    let path = dir.join("spline.json");
    put(&path, data);
    let file = match SplineFile::read(&path) {
        Ok(f) => f,
        Err(e) => {
            assert_names(&e, &["spline.json"]);
            return;
        }
    };
    let spline = file.spline().expect("a read file's spline is valid");
    assert_eq!(spline.knots(), &file.knots[..]);
    if file.grasp.is_some() {
        assert!(file.world_from_palm().is_some(), "a read grasp has a pose");
        assert!(file.grasp_point().is_some());
    }
    let again = dir.join("again.json");
    file.write(&again).expect("a read file writes");
    let back = SplineFile::read(&again).expect("what was read and written reads again");
    assert_eq!(back, file, "write and read changed the file");
}
