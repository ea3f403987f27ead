//! End-to-end tests of the `dlograsp` binary: a synthetic capture goes through `reconstruct` and
//! `evaluate`; every kind of bad input gives a one-line error naming the file and field, a
//! non-zero exit code, and no output file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on failure by design

mod common;

use std::path::{Path, PathBuf};

use common::{dlograsp, s};

fn synth(dir: &Path, seed: u64) -> PathBuf {
    let capture = dir.join(format!("capture-{seed}"));
    let out = dlograsp(&["synth", s(&capture), "--seed", &seed.to_string()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    capture
}

fn edit_json(path: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn reconstruct_and_evaluate_a_synthetic_capture() {
    let dir = tempfile::tempdir().unwrap();
    let capture = synth(dir.path(), 4);
    let spline = dir.path().join("spline.json");
    let report = dir.path().join("report");
    let out = dlograsp(&[
        "reconstruct",
        s(&capture),
        "--out",
        s(&spline),
        "--report",
        s(&report),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("config default") && stdout.contains("4 cycles"),
        "{stdout}"
    );

    // The spline file follows docs/formats.md.
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&spline).unwrap()).unwrap();
    assert_eq!(v["version"], 1);
    assert_eq!(v["frame"], "map");
    assert_eq!(v["degree"], 3);
    let n_ctrl = v["control_points"].as_array().unwrap().len();
    assert_eq!(n_ctrl, 20);
    assert_eq!(v["knots"].as_array().unwrap().len(), n_ctrl + 4);
    assert!(v["grasp"]["world_from_palm"]["rotation_xyzw"].is_array());
    assert_eq!(v["diagnostics"]["cycles"].as_array().unwrap().len(), 4);

    // The report has an overlay per frame and a summary with timings.
    for i in 0..6 {
        let png = report.join(format!("frame-{i:03}.png"));
        let img = image::open(&png).unwrap();
        assert_eq!((img.width(), img.height()), (640, 480));
    }
    let md = std::fs::read_to_string(report.join("summary.md")).unwrap();
    assert!(
        md.contains("refine[5]") && md.contains("initialise"),
        "{md}"
    );

    // evaluate: the table and the JSON agree and the reconstruction is good.
    let out = dlograsp(&[
        "evaluate",
        s(&spline),
        s(&capture.join("reference.json")),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let median = m["error_m"]["median"].as_f64().unwrap();
    assert!(median < 0.004, "median error {median} m");
    assert!(m["coverage"].as_f64().unwrap() > 0.8);
    assert!(m["grasp_error_m"]["norm"].as_f64().unwrap() < 0.01);
    let out = dlograsp(&["evaluate", s(&spline), s(&capture.join("reference.json"))]);
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(
        table.contains("median") && table.contains("coverage"),
        "{table}"
    );
}

#[test]
fn a_view_without_a_detection_is_skipped_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let capture = synth(dir.path(), 2);
    let d = dir.path();
    let empty = |c: &Path, frame: usize| {
        image::GrayImage::new(640, 480)
            .save(c.join(format!("mask/{frame:03}.png")))
            .unwrap()
    };
    let run = |name: &str, frames: &[usize]| {
        let broken = d.join(name);
        copy_dir(&capture, &broken);
        for &f in frames {
            empty(&broken, f);
        }
        let spline = d.join(format!("{name}.json"));
        let out = dlograsp(&["reconstruct", s(&broken), "--out", s(&spline)]);
        assert!(
            out.status.success(),
            "{name}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&spline).unwrap()).unwrap();
        (String::from_utf8_lossy(&out.stdout).into_owned(), v)
    };
    // The segmenter found nothing in frame 3: that view is skipped, the others refine.
    let (stdout, v) = run("frame-3-empty", &[3]);
    assert!(stdout.contains("3 cycles"), "{stdout}");
    let views = v["diagnostics"]["views"].as_array().unwrap();
    let uses: Vec<&str> = views.iter().map(|v| v["use"].as_str().unwrap()).collect();
    assert_eq!(
        uses,
        [
            "anchor",
            "initialised",
            "refined",
            "skipped",
            "refined",
            "refined"
        ]
    );
    let reason = views[3]["reason"].as_str().unwrap();
    assert!(
        reason.contains("frame 3") && reason.contains("no DLO pixel"),
        "{reason}"
    );
    // Nothing in frame 1 either: frame 2 is the initialisation's second view.
    let (_, v) = run("frames-1-3-empty", &[1, 3]);
    let uses: Vec<&str> = v["diagnostics"]["views"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["use"].as_str().unwrap())
        .collect();
    assert_eq!(
        uses,
        [
            "anchor",
            "skipped",
            "initialised",
            "skipped",
            "refined",
            "refined"
        ]
    );
    // Nothing anywhere: there is nothing to initialise from, and the error says why per frame.
    assert_refused(
        &capture,
        d,
        "all-empty",
        |c| (0..6).for_each(|f| empty(c, f)),
        &["no initial spline", "frame 0", "frame 5", "no DLO pixel"],
    );
}

/// Runs `reconstruct` on a broken copy of `capture` and checks the error line and that nothing
/// was written.
fn assert_refused(
    capture: &Path,
    scratch: &Path,
    name: &str,
    breaker: impl FnOnce(&Path),
    needles: &[&str],
) {
    let broken = scratch.join(name);
    copy_dir(capture, &broken);
    breaker(&broken);
    let spline = scratch.join(format!("{name}.json"));
    let out = dlograsp(&["reconstruct", s(&broken), "--out", s(&spline)]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{name}: accepted");
    assert_eq!(
        stderr.trim().lines().count(),
        1,
        "{name}: not one line: {stderr}"
    );
    for n in needles {
        assert!(stderr.contains(n), "{name}: {stderr:?} lacks {n:?}");
    }
    assert!(!spline.exists(), "{name}: output written");
}

#[test]
fn bad_input_is_refused_with_a_line_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let capture = synth(dir.path(), 2);
    let d = dir.path();
    assert_refused(
        &capture,
        d,
        "missing-mask",
        |c| std::fs::remove_file(c.join("mask/003.png")).unwrap(),
        &["003.png"],
    );
    assert_refused(
        &capture,
        d,
        "wrong-size-mask",
        |c| {
            image::GrayImage::new(320, 240)
                .save(c.join("mask/002.png"))
                .unwrap()
        },
        &["002.png", "320x240", "640x480"],
    );
    assert_refused(
        &capture,
        d,
        "non-finite-pose",
        |c| {
            edit_json(&c.join("frames.json"), |v| {
                v["frames"][2]["world_from_camera"]["translation"][1] = serde_json::Value::Null
            })
        },
        &["frames.json", "frames[2].world_from_camera.translation"],
    );
    assert_refused(
        &capture,
        d,
        "zero-quaternion",
        |c| {
            edit_json(&c.join("frames.json"), |v| {
                v["frames"][1]["world_from_camera"]["rotation_xyzw"] =
                    serde_json::json!([0, 0, 0, 0])
            })
        },
        &["frames.json", "frames[1].world_from_camera.rotation_xyzw"],
    );
    assert_refused(
        &capture,
        d,
        "depth-shape",
        |c| {
            let g = dlo_core::grid::Grid::filled(480, 640, 1.0f32);
            dlo_capture::write_npy_f32(&c.join("depth/000.npy"), &g).unwrap();
        },
        &["000.npy", "shape", "[480, 640]"],
    );
    assert_refused(
        &capture,
        d,
        "frames-version",
        |c| {
            edit_json(&c.join("frames.json"), |v| {
                v["version"] = serde_json::json!(2)
            })
        },
        &["frames.json", "version", "2"],
    );
    assert_refused(
        &capture,
        d,
        "no-depth",
        |c| {
            edit_json(&c.join("frames.json"), |v| {
                v.as_object_mut()
                    .unwrap()
                    .remove("depth")
                    .map(|_| ())
                    .unwrap()
            })
        },
        &["frames.json", "depth", "Depth Anything"],
    );
    assert_refused(
        &capture,
        d,
        "rgb-only",
        |c| {
            edit_json(&c.join("frames.json"), |v| {
                let f = v["frames"][0].as_object_mut().unwrap();
                f.remove("mask");
                f.insert("image".into(), serde_json::json!("rgb/000.png"));
            })
        },
        &["frames[0].mask", "dlograsp perceive"],
    );
    assert_refused(
        &capture,
        d,
        "bad-camera",
        |c| {
            edit_json(&c.join("camera.json"), |v| {
                v["fx"] = serde_json::json!(-3.0)
            })
        },
        &["camera.json", "fx"],
    );
}

#[test]
fn a_failed_run_keeps_the_previous_output() {
    let dir = tempfile::tempdir().unwrap();
    let capture = synth(dir.path(), 3);
    let spline = dir.path().join("spline.json");
    std::fs::write(&spline, b"previous").unwrap();
    std::fs::remove_file(capture.join("mask/004.png")).unwrap();
    let out = dlograsp(&["reconstruct", s(&capture), "--out", s(&spline)]);
    assert!(!out.status.success());
    assert_eq!(std::fs::read(&spline).unwrap(), b"previous");
}

#[test]
fn config_files_are_validated() {
    let dir = tempfile::tempdir().unwrap();
    let capture = synth(dir.path(), 5);
    let cfg = dir.path().join("mine.toml");
    std::fs::write(
        &cfg,
        dlo_core::config::DEFAULT_TOML.replace("lambda_drift", "lambda_drfit"),
    )
    .unwrap();
    let spline = dir.path().join("s.json");
    let out = dlograsp(&[
        "reconstruct",
        s(&capture),
        "--out",
        s(&spline),
        "--config",
        s(&cfg),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        stderr.contains("mine.toml") && stderr.contains("lambda_drfit"),
        "{stderr}"
    );
    assert!(!spline.exists());
    // A valid copy of a shipped file works and reports its name.
    std::fs::write(&cfg, dlo_core::config::THESIS_TOML).unwrap();
    let out = dlograsp(&[
        "reconstruct",
        s(&capture),
        "--out",
        s(&spline),
        "--config",
        s(&cfg),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("config thesis"));
}
