//! `dlograsp import-bag` on bags written by ROS 1's own `rosbag` Python package
//! (`tests/ros/write_bag.py`, genuine message classes) from a simulated episode: the robot
//! rests at each view and moves between them while the camera streams and TF runs at 100 Hz.
//! The import must find exactly the views, pose them as the capture did (to TF's jitter), keep
//! their pixels, take the intrinsics from camera_info, and make a capture that reconstructs as
//! the original; bad bags and outputs are refused with the file named.
//!
//! Needs ROS 1's Python packages (`tools/setup-ros.sh`); without them the tests fail saying so.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

use common::{dlograsp, s};
use serde_json::Value;

/// The system Python with Debian's ROS packages (not a pyenv one).
const PYTHON: &str = "/usr/bin/python3";

/// The jitter write_bag.py puts on the arm's TF edge (its defaults), per axis and as an angle.
const NOISE_M: f64 = 5e-5;
const NOISE_RAD: f64 = 5e-5;

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "failed: {}\n{}",
        String::from_utf8_lossy(&out.stderr),
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn err(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "succeeded: {}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).trim().to_owned()
}

fn json(path: &Path) -> Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// This test binary's scratch folder, emptied once per run.
fn work() -> &'static Path {
    static WORK: OnceLock<PathBuf> = OnceLock::new();
    WORK.get_or_init(|| {
        let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("import_bag");
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    })
}

/// Fails (never skips) without ROS 1's Python packages.
fn require_ros() {
    let probe = Command::new(PYTHON)
        .args([
            "-c",
            "import rosbag, rospy, sensor_msgs.msg, tf2_msgs.msg, geometry_msgs.msg, PIL",
        ])
        .output();
    match probe {
        Ok(out) if out.status.success() => {}
        Ok(out) => panic!(
            "ROS 1's Python packages are missing ({}): run tools/setup-ros.sh",
            String::from_utf8_lossy(&out.stderr).trim()
        ),
        Err(e) => panic!("{PYTHON} does not run ({e}): run tools/setup-ros.sh"),
    }
}

/// A simulated episode (white cable on black, s-curve) as a capture folder, made once.
fn capture() -> &'static Path {
    static CAPTURE: OnceLock<PathBuf> = OnceLock::new();
    CAPTURE.get_or_init(|| {
        let dir = work().join("episode");
        ok(&dlograsp(&[
            "simulate",
            s(&dir),
            "--dlo",
            "cable",
            "--texture",
            "black",
            "--layout",
            "s-curve",
            "--seed",
            "1",
        ]));
        let frames = json(&dir.join("frames.json"));
        let poses: Vec<[f64; 3]> = frames["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| translation(&f["world_from_camera"]))
            .collect();
        assert!(poses.len() >= 3, "{} views", poses.len());
        // The test's premise: the robot moves between every two views.
        for w in poses.windows(2) {
            assert!(distance(w[0], w[1]) > 0.01, "{poses:?}");
        }
        dir
    })
}

/// Writes `name` in the work folder from the capture with write_bag.py and `args`.
fn write_bag(name: &str, args: &[&str]) -> PathBuf {
    require_ros();
    let bag = work().join(name);
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros/write_bag.py");
    let out = Command::new(PYTHON)
        .arg(&script)
        .arg(capture())
        .arg(&bag)
        .args(args)
        .output()
        .unwrap();
    let line = ok(&out);
    assert!(line.contains("\"views\""), "{line}");
    bag
}

/// A short uncompressed bag of the first two views at 10 Hz, shared by the error tests.
fn small_bag() -> &'static Path {
    static BAG: OnceLock<PathBuf> = OnceLock::new();
    BAG.get_or_init(|| write_bag("small.bag", &["--views", "2", "--rate-hz", "10"]))
}

fn translation(pose: &Value) -> [f64; 3] {
    let t = pose["translation"].as_array().unwrap();
    [0, 1, 2].map(|i| t[i].as_f64().unwrap())
}

fn rotation(pose: &Value) -> [f64; 4] {
    let q = pose["rotation_xyzw"].as_array().unwrap();
    [0, 1, 2, 3].map(|i| q[i].as_f64().unwrap())
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f64>().sqrt()
}

/// The angle between two unit quaternions (either sign).
fn angle(a: [f64; 4], b: [f64; 4]) -> f64 {
    let dot: f64 = (0..4).map(|i| a[i] * b[i]).sum();
    2.0 * dot.abs().min(1.0).acos()
}

fn pixels(path: &Path) -> Vec<u8> {
    image::open(path).unwrap().to_rgb8().into_raw()
}

/// The imported capture against the original's first `n` views: the same number of frames,
/// poses within TF's jitter, the same pixels, the same camera.
fn assert_matches_original(imported: &Path, n: usize) {
    let original = capture();
    let ours = json(&imported.join("frames.json"));
    let theirs = json(&original.join("frames.json"));
    let ours_f = ours["frames"].as_array().unwrap();
    let theirs_f = &theirs["frames"].as_array().unwrap()[..n];
    assert_eq!(ours_f.len(), n, "frames: {ours:#}");
    assert!(ours.get("prompt").is_none() && ours.get("depth").is_none());
    // The camera's position: the arm's jitter (a box of NOISE_M, and NOISE_RAD turning the
    // 4.5 cm camera mount) plus rounding.
    let max_m = NOISE_M * 3f64.sqrt() + NOISE_RAD * 0.05 + 1e-6;
    let max_rad = NOISE_RAD + 1e-6;
    for (i, (a, b)) in ours_f.iter().zip(theirs_f).enumerate() {
        let (pa, pb) = (&a["world_from_camera"], &b["world_from_camera"]);
        let d = distance(translation(pa), translation(pb));
        let r = angle(rotation(pa), rotation(pb));
        assert!(d <= max_m, "frame {i}: {d} m from the capture's pose");
        assert!(r <= max_rad, "frame {i}: {r} rad from the capture's pose");
        assert!(a.get("mask").is_none());
        assert_eq!(
            pixels(&imported.join(a["image"].as_str().unwrap())),
            pixels(&original.join(b["image"].as_str().unwrap())),
            "frame {i}: the pixels differ from the view's"
        );
    }
    assert_eq!(
        json(&imported.join("camera.json")),
        json(&original.join("camera.json"))
    );
}

#[test]
fn a_recorded_episode_imports_to_its_views_with_their_poses_pixels_and_camera() {
    let bag = write_bag("episode.bag", &["--compression", "lz4"]);
    let out_dir = work().join("imported");
    let line = ok(&dlograsp(&["import-bag", s(&bag), "--out", s(&out_dir)]));
    let n = json(&capture().join("frames.json"))["frames"]
        .as_array()
        .unwrap()
        .len();
    assert!(
        line.contains(&format!("{n} rest stops, wrote {n} frames")),
        "{line}"
    );
    assert!(line.contains("/hsrb/hand_camera/image_raw"), "{line}");
    assert_matches_original(&out_dir, n);
    // No temporary folder is left beside the output.
    let leftovers: Vec<_> = std::fs::read_dir(work())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(".imported"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // With the original's masks and depth, the imported capture reconstructs as the original.
    let mut frames = json(&out_dir.join("frames.json"));
    let original = json(&capture().join("frames.json"));
    for (ours, theirs) in frames["frames"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .zip(original["frames"].as_array().unwrap())
    {
        let mask = capture().join(theirs["mask"].as_str().unwrap());
        ours["mask"] = Value::String(s(&mask).to_string());
    }
    let mut depth = original["depth"].clone();
    depth["file"] = Value::String(s(&capture().join(depth["file"].as_str().unwrap())).into());
    frames["depth"] = depth;
    std::fs::write(
        out_dir.join("frames.json"),
        serde_json::to_vec_pretty(&frames).unwrap(),
    )
    .unwrap();
    let a = work().join("imported-spline.json");
    let b = work().join("original-spline.json");
    ok(&dlograsp(&["reconstruct", s(&out_dir), "--out", s(&a)]));
    ok(&dlograsp(&["reconstruct", s(capture()), "--out", s(&b)]));
    let m: Value =
        serde_json::from_str(&ok(&dlograsp(&["evaluate", s(&a), s(&b), "--json"]))).unwrap();
    // The poses differ by TF's jitter (≤ 0.1 mm, 0.003°), which the refinement turns into
    // about half a millimetre (median; 1.5 mm at most, measured).
    let error = &m["error_m"];
    assert!(
        error["median"].as_f64().unwrap() < 1e-3 && error["max"].as_f64().unwrap() < 3e-3,
        "the reconstructions differ: {m:#}"
    );
    assert!(m["coverage"].as_f64().unwrap() > 0.99, "{m:#}");
}

#[test]
fn bgr8_in_bz2_chunks_on_other_topics_and_frames_imports_with_the_options() {
    let bag = write_bag(
        "renamed.bag",
        &[
            "--views",
            "2",
            "--rate-hz",
            "10",
            "--compression",
            "bz2",
            "--encoding",
            "bgr8",
            "--image-topic",
            "/cam/image",
            "--camera-info-topic",
            "/cam/info",
            "--camera-frame",
            "cam_optical",
            "--map-frame",
            "world",
        ],
    );
    let out_dir = work().join("renamed");
    let line = ok(&dlograsp(&[
        "import-bag",
        s(&bag),
        "--out",
        s(&out_dir),
        "--image-topic",
        "/cam/image",
        "--camera-info-topic",
        "/cam/info",
        "--camera-frame",
        "cam_optical",
        "--map-frame",
        "world",
    ]));
    assert!(line.contains("2 rest stops, wrote 2 frames"), "{line}");
    assert_matches_original(&out_dir, 2);
}

#[test]
fn a_bag_without_the_image_topic_is_refused_with_the_topics_it_has() {
    let bag = small_bag();
    let out_dir = work().join("no-topic");
    let e = err(&dlograsp(&[
        "import-bag",
        s(bag),
        "--out",
        s(&out_dir),
        "--image-topic",
        "/hsrb/head_rgbd_sensor/rgb/image_raw",
    ]));
    assert!(e.contains(s(bag)), "{e}");
    assert!(
        e.contains(
            "no image topic `/hsrb/head_rgbd_sensor/rgb/image_raw` (give it with --image-topic)"
        ),
        "{e}"
    );
    for listed in [
        "/hsrb/hand_camera/image_raw (sensor_msgs/Image)",
        "/hsrb/hand_camera/camera_info (sensor_msgs/CameraInfo)",
        "/hsrb/joint_states (sensor_msgs/JointState)",
        "/tf (tf2_msgs/TFMessage)",
        "/tf_static (tf2_msgs/TFMessage)",
    ] {
        assert!(e.contains(listed), "{listed} not in: {e}");
    }
    assert!(!out_dir.exists());
    let e = err(&dlograsp(&[
        "import-bag",
        s(bag),
        "--out",
        s(&out_dir),
        "--camera-info-topic",
        "/hsrb/hand_camera/info",
    ]));
    assert!(
        e.contains(
            "no camera_info topic `/hsrb/hand_camera/info` (give it with --camera-info-topic)"
        ),
        "{e}"
    );
}

#[test]
fn an_image_encoding_other_than_rgb8_and_bgr8_is_named_with_its_message() {
    let bag = write_bag(
        "mono.bag",
        &["--views", "2", "--rate-hz", "10", "--encoding", "mono8"],
    );
    let out_dir = work().join("mono");
    let e = err(&dlograsp(&["import-bag", s(&bag), "--out", s(&out_dir)]));
    assert_eq!(
        e,
        format!(
            "error: {}: `/hsrb/hand_camera/image_raw` message 0: encoding `mono8` (the import takes rgb8 or bgr8)",
            s(&bag)
        )
    );
    assert!(!out_dir.exists());
}

#[test]
fn a_truncated_bag_is_refused_naming_the_file_and_where_it_ends() {
    let whole = std::fs::read(small_bag()).unwrap();
    // In the chunk section (among the images), and in the index section at the end.
    for (name, len) in [
        ("cut-chunks.bag", whole.len() * 3 / 5),
        ("cut-index.bag", whole.len() - 10),
    ] {
        let bag = work().join(name);
        std::fs::write(&bag, &whole[..len]).unwrap();
        let out_dir = work().join(format!("{name}.capture"));
        let e = err(&dlograsp(&["import-bag", s(&bag), "--out", s(&out_dir)]));
        assert!(
            e.starts_with(&format!("error: {}: truncated at byte ", s(&bag))),
            "{e}"
        );
        assert!(e.contains(&format!(" of {len}: ")), "{e}");
        assert!(!out_dir.exists(), "{name}: a capture was left");
    }
}

#[test]
fn an_existing_capture_is_kept_unless_overwrite_is_given() {
    let bag = small_bag();
    let out_dir = work().join("existing");
    std::fs::create_dir_all(&out_dir).unwrap();
    std::fs::write(out_dir.join("notes.txt"), "mine").unwrap();
    let e = err(&dlograsp(&["import-bag", s(bag), "--out", s(&out_dir)]));
    assert_eq!(
        e,
        format!(
            "error: {}: exists and is not empty; pass --overwrite to replace it",
            s(&out_dir)
        )
    );
    assert_eq!(
        std::fs::read_to_string(out_dir.join("notes.txt")).unwrap(),
        "mine"
    );
    ok(&dlograsp(&[
        "import-bag",
        s(bag),
        "--out",
        s(&out_dir),
        "--overwrite",
    ]));
    assert!(!out_dir.join("notes.txt").exists());
    assert_matches_original(&out_dir, 2);
    // An empty folder is no capture to keep.
    let empty = work().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    ok(&dlograsp(&["import-bag", s(bag), "--out", s(&empty)]));
    assert_matches_original(&empty, 2);
}

#[test]
fn a_camera_never_at_rest_by_the_thresholds_is_an_error_with_what_was_seen() {
    let out_dir = work().join("never-at-rest");
    // 0.01 mm/s: below the jitter of the arm's TF.
    let e = err(&dlograsp(&[
        "import-bag",
        s(small_bag()),
        "--out",
        s(&out_dir),
        "--max-speed-mm-s",
        "0.01",
    ]));
    assert!(
        e.contains("0 rest stop(s) among") && e.contains("a capture needs at least 2"),
        "{e}"
    );
    assert!(e.contains("the calmest window moved"), "{e}");
    assert!(!out_dir.exists());
}

#[test]
fn a_missing_file_and_a_file_that_is_no_bag_are_named() {
    let missing = work().join("nothing-here.bag");
    let e = err(&dlograsp(&[
        "import-bag",
        s(&missing),
        "--out",
        s(&work().join("x")),
    ]));
    assert!(
        e.starts_with(&format!("error: {}: ", s(&missing))) && e.contains("No such file"),
        "{e}"
    );
    let text = work().join("notes.bag");
    std::fs::write(&text, "not a bag at all\n").unwrap();
    let e = err(&dlograsp(&[
        "import-bag",
        s(&text),
        "--out",
        s(&work().join("y")),
    ]));
    assert_eq!(
        e,
        format!(
            "error: {}: not a ROS 1 bag: it does not start with `#ROSBAG V2.0`",
            s(&text)
        )
    );
}
