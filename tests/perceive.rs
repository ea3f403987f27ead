//! `dlograsp perceive` end to end on rendered simulator images, with ONNX Runtime and the
//! project's stand-in models (tools/setup-onnx.sh): the masks and disparity it writes make a
//! capture folder that `reconstruct` turns into a spline near the truth, and bad input is one
//! line naming the file.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on failure by design

mod common;

use std::path::{Path, PathBuf};
use std::process::Output;

use common::{dlograsp, s};

fn models() -> PathBuf {
    let m = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.cache/test-models/models.toml");
    assert!(
        m.is_file(),
        "{}: run tools/setup-onnx.sh first",
        m.display()
    );
    m
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn err(out: &Output) -> String {
    assert!(!out.status.success(), "succeeded");
    String::from_utf8_lossy(&out.stderr).trim().to_owned()
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn mask(path: &Path) -> Vec<bool> {
    image::open(path)
        .unwrap()
        .to_luma8()
        .into_raw()
        .into_iter()
        .map(|p| p != 0)
        .collect()
}

fn iou(a: &[bool], b: &[bool]) -> f64 {
    let inter = a.iter().zip(b).filter(|(x, y)| **x && **y).count();
    let union = a.iter().zip(b).filter(|(x, y)| **x || **y).count();
    inter as f64 / union.max(1) as f64
}

/// A simulated episode of the white cable on the black cloth (the stand-in segments bright
/// pixels), its emulated masks moved aside and `frames.json` stripped of masks and depth, as
/// a capture of RGB images and poses only.
fn images_only_capture(dir: &Path) -> (PathBuf, Vec<Vec<bool>>) {
    let capture = dir.join("episode");
    ok(&dlograsp(&[
        "simulate",
        s(&capture),
        "--dlo",
        "cable",
        "--texture",
        "black",
        "--layout",
        "s-curve",
        "--seed",
        "1",
        // Exact poses: this is about the perception; the robot's errors have their own tests.
        "--robot",
        "exact",
    ]));
    let frames_path = capture.join("frames.json");
    let mut frames = json(&frames_path);
    let n = frames["frames"].as_array().unwrap().len();
    let emulated: Vec<Vec<bool>> = (0..n)
        .map(|i| mask(&capture.join(format!("mask/{i:03}.png"))))
        .collect();
    std::fs::rename(capture.join("mask"), dir.join("emulated-mask")).unwrap();
    std::fs::remove_dir_all(capture.join("depth")).unwrap();
    for f in frames["frames"].as_array_mut().unwrap() {
        f.as_object_mut().unwrap().remove("mask");
    }
    frames.as_object_mut().unwrap().remove("depth");
    std::fs::write(&frames_path, serde_json::to_vec_pretty(&frames).unwrap()).unwrap();
    (capture, emulated)
}

#[test]
fn perceived_masks_and_disparity_reconstruct_the_simulated_cable() {
    let dir = tempfile::tempdir().unwrap();
    let (capture, emulated) = images_only_capture(dir.path());
    let before = json(&capture.join("frames.json"));
    let out = ok(&dlograsp(&[
        "perceive",
        s(&capture),
        "--models",
        s(&models()),
    ]));
    // The prompt is the capture's own (the simulator writes the thesis' prompt for the DLO).
    assert!(
        out.starts_with("prompt \"white bent string.\" (Capture)"),
        "{out}"
    );
    let frames = json(&capture.join("frames.json"));
    let n = emulated.len();
    assert_eq!(frames["frames"].as_array().unwrap().len(), n);
    assert_eq!(frames["depth"]["kind"], "disparity");
    assert_eq!(frames["depth"]["file"], "depth/000.npy");
    for i in 0..n {
        let f = &frames["frames"][i];
        assert_eq!(f["mask"], format!("mask/{i:03}.png"));
        // images and poses are kept as they were
        assert_eq!(f["image"], before["frames"][i]["image"]);
        assert_eq!(
            f["world_from_camera"],
            before["frames"][i]["world_from_camera"]
        );
        // the stand-in's bright-pixel mask agrees with the simulator's modelled one
        let got = mask(&capture.join(format!("mask/{i:03}.png")));
        let overlap = iou(&got, &emulated[i]);
        assert!(
            overlap > 0.5,
            "frame {i}: IoU {overlap:.2} with the emulated mask"
        );
        assert!(out.contains(&format!("frame {i}: detected")), "{out}");
    }
    assert!(out.contains("depth: 1 run(s)"), "{out}");
    assert!(out.contains(&format!("sam2_decoder: {n} run(s)")), "{out}");

    // Refused a second time without --overwrite: nothing recorded is replaced silently.
    let e = err(&dlograsp(&[
        "perceive",
        s(&capture),
        "--models",
        s(&models()),
    ]));
    assert!(
        e.contains("frames[0] already has a mask; pass --overwrite"),
        "{e}"
    );

    // reconstruct runs on the folder, and the spline is near the truth.
    let spline = dir.path().join("spline.json");
    ok(&dlograsp(&[
        "reconstruct",
        s(&capture),
        "--out",
        s(&spline),
    ]));
    let metrics: serde_json::Value = serde_json::from_str(&ok(&dlograsp(&[
        "evaluate",
        s(&spline),
        s(&capture.join("reference.json")),
        "--json",
    ])))
    .unwrap();
    let median_mm = metrics["error_m"]["median"].as_f64().unwrap() * 1e3;
    eprintln!("perceived capture: median error {median_mm:.2} mm");
    assert!(median_mm < 6.0, "median error {median_mm} mm: {metrics}");
}

#[test]
fn bad_input_to_perceive_is_one_line_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let (capture, _) = images_only_capture(dir.path());
    let m = s(&models()).to_owned();

    let e = err(&dlograsp(&[
        "perceive",
        s(&capture),
        "--models",
        "nope.toml",
    ]));
    assert!(
        e.contains("nope.toml: cannot read the model manifest"),
        "{e}"
    );
    let e = err(&dlograsp(&[
        "perceive",
        s(&capture),
        "--models",
        &m,
        "--prompt",
        " ... ",
    ]));
    assert!(e.contains("tokenises to nothing"), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");

    // No prompt anywhere: --dlo picks the thesis' prompt, an unknown one is named.
    let frames_path = capture.join("frames.json");
    let mut frames = json(&frames_path);
    frames.as_object_mut().unwrap().remove("prompt");
    std::fs::write(&frames_path, serde_json::to_vec_pretty(&frames).unwrap()).unwrap();
    let e = err(&dlograsp(&["perceive", s(&capture), "--models", &m]));
    assert!(e.contains("no prompt: the capture has no `prompt`"), "{e}");
    let e = err(&dlograsp(&[
        "perceive",
        s(&capture),
        "--models",
        &m,
        "--dlo",
        "rope",
    ]));
    assert!(
        e.contains("--dlo rope: expected one of cable, tube, double-tube"),
        "{e}"
    );

    // An image of another size than camera.json: named, and nothing is written.
    let small = image::RgbImage::new(32, 24);
    small.save(capture.join("rgb/001.png")).unwrap();
    let e = err(&dlograsp(&[
        "perceive",
        s(&capture),
        "--models",
        &m,
        "--dlo",
        "cable",
    ]));
    assert!(
        e.contains("rgb/001.png: image is 32x24, but camera.json says 640x480"),
        "{e}"
    );
    assert!(!capture.join("mask").exists());
    assert_eq!(json(&frames_path), frames);
}
