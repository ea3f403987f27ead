//! The bodies of the fuzz targets, one module per parser family of outside input.
//!
//! Each module's `run(data)` is one fuzz input: it feeds `data` to the project's parser and
//! asserts what must hold for any input: no panic, an error that names the file, field or topic
//! at fault, and where the format allows it, a property (what parses, re-serialises and parses
//! to the same value). `fuzz_targets/*.rs` hand them to libFuzzer (`cargo +nightly fuzz run`,
//! `tools/fuzz.sh`); `tests/replay.rs` replays the committed corpus and seeded mutations of it
//! through the same bodies on the stable toolchain.
//!
//! | target | parser |
//! |---|---|
//! | [`capture_json`] | a capture folder's `camera.json` and `frames.json` (`dlo_capture::load_capture`) |
//! | [`capture_images`] | its mask and RGB PNGs and the depth `.npy` (`Capture::load_frames`, `load_rgb`, `load_depth`) |
//! | [`spline_json`] | the spline JSON (`dlo_capture::SplineFile::read`) |
//! | [`method_config`] | the method's TOML (`dlo_core::config::Config::from_toml_str`) |
//! | [`graph_toml`] | `graph.toml` (`dlo_graph::GraphConfig::from_toml_str`) and what the processes derive from it |
//! | [`model_manifest`] | the ONNX models' manifest (`perception_worker::onnx::Manifest::parse`) |
//! | [`recording`] | an MCAP recording (`dlo_recorder::Recording::read`), its typed decoding and profile |
//! | [`shm_payload`] | shared-memory payloads from another process: `Payload::from_bytes`, the wire enums, `dlo_ipc::convert`, the rt-loop's and the ros-adapter's checks |
//! | [`ros_messages`] | the ros-adapter's state machine fed ROS messages (images, camera_info, TF, joint states, wrench) and motion commands |
#![allow(clippy::unwrap_used, clippy::expect_used)] // a fuzz target's assertions are its point

pub mod capture_images;
pub mod capture_json;
pub mod graph_toml;
pub mod method_config;
pub mod model_manifest;
pub mod recording;
pub mod ros_messages;
pub mod seeds;
pub mod shm_payload;
pub mod spline_json;

use std::fmt::Display;
use std::path::{Path, PathBuf};

/// A target's body: one input.
pub type Body = fn(&[u8]);

/// Every target: its name (the `fuzz_targets/` binary and `corpus/` folder) and its body.
pub const TARGETS: &[(&str, Body)] = &[
    ("capture_json", capture_json::run),
    ("capture_images", capture_images::run),
    ("spline_json", spline_json::run),
    ("method_config", method_config::run),
    ("graph_toml", graph_toml::run),
    ("model_manifest", model_manifest::run),
    ("recording", recording::run),
    ("shm_payload", shm_payload::run),
    ("ros_messages", ros_messages::run),
];

/// A folder of this process for the files a target writes (the parsers that read a path get
/// their input there): under `$DLOGRASP_FUZZ_SCRATCH` (tools/fuzz.sh points it at a tmpfs and
/// removes it afterwards), else the system's temporary folder. One per target and thread, so
/// parallel tests do not share files.
pub fn scratch(target: &str) -> PathBuf {
    let base = std::env::var_os("DLOGRASP_FUZZ_SCRATCH")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let thread = format!("{:?}", std::thread::current().id());
    let thread: String = thread.chars().filter(char::is_ascii_digit).collect();
    let dir = base.join(format!(
        "dlograsp-fuzz-{}-{target}-{thread}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).expect("the scratch folder can be created");
    dir
}

/// Writes `bytes` to `path`; the scratch folder is the harness's own, so failing is a harness
/// defect.
pub fn put(path: &Path, bytes: &[u8]) {
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).expect("scratch subfolder");
    }
    std::fs::write(path, bytes).expect("scratch file");
}

/// Asserts that an error message is not empty and names one of `names` (the file,
/// field or topic at fault).
pub fn assert_names(error: &dyn Display, names: &[&str]) {
    let message = error.to_string();
    assert!(!message.trim().is_empty(), "an empty error message");
    assert!(
        names.iter().any(|n| message.contains(n)),
        "the error `{message}` names none of {names:?}"
    );
}
