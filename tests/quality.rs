//! The quality gate on captures that parse but are wrong (issue "An estimate that knows when it
//! is wrong"): each is refused (`dlograsp reconstruct` exits 3 and names the reason) or
//! reconstructed accurately (median ≤ 3 mm, length ratio 0.9–1.1); good captures stay accepted.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::path::{Path, PathBuf};

use common::{dlograsp, s};
use dlo_capture::{read_npy_f32, write_npy_f32};
use hsr_sim::{write_synthetic_capture, DloSpec, NoiseSpec, SynthOptions};
use serde_json::Value;

/// A clean synthetic capture of `options` copied to `dir/name` for editing.
fn capture(dir: &Path, name: &str, options: &SynthOptions) -> PathBuf {
    let path = dir.join(name);
    write_synthetic_capture(&path, options).unwrap();
    path
}

fn edit_frames(capture: &Path, edit: impl FnOnce(&mut Vec<Value>)) {
    let path = capture.join("frames.json");
    let mut json: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    edit(json["frames"].as_array_mut().unwrap());
    std::fs::write(&path, serde_json::to_string_pretty(&json).unwrap()).unwrap();
}

/// What `reconstruct` made of a capture: its exit code, stderr, and (when a spline was written)
/// the evaluation against the truth.
struct Outcome {
    code: Option<i32>,
    stderr: String,
    median_mm: Option<f64>,
    length_ratio: Option<f64>,
    quality: Option<Value>,
}

fn reconstruct(capture: &Path, truth: &Path) -> Outcome {
    reconstruct_with(capture, truth, Path::new("default"))
}

/// [`reconstruct`] with the method `config` (a name or a file).
fn reconstruct_with(capture: &Path, truth: &Path, config: &Path) -> Outcome {
    let out = capture.with_extension("json");
    let _ = std::fs::remove_file(&out);
    let run = dlograsp(&[
        "reconstruct",
        s(capture),
        "--out",
        s(&out),
        "--config",
        s(config),
    ]);
    let stderr = String::from_utf8_lossy(&run.stderr).to_string();
    let (mut median_mm, mut length_ratio, mut quality) = (None, None, None);
    if out.is_file() {
        let file: Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        quality = Some(file["diagnostics"]["quality"].clone());
        let m = dlograsp::evaluate::run(&out, truth).unwrap();
        median_mm = Some(m.error.median * 1e3);
        length_ratio = Some(m.length_ratio);
    }
    Outcome {
        code: run.status.code(),
        stderr,
        median_mm,
        length_ratio,
        quality,
    }
}

/// Refused with `reason` named, or accurate.
fn refused_or_accurate(case: &str, o: &Outcome, reason: &str) {
    eprintln!(
        "{case}: exit {:?}, median {:?} mm, length ratio {:?}; {}",
        o.code,
        o.median_mm,
        o.length_ratio,
        o.stderr.trim()
    );
    if o.code == Some(3) {
        assert!(
            o.stderr.contains("estimate rejected") && o.stderr.contains(reason),
            "{case}: {}",
            o.stderr
        );
        let q = o.quality.as_ref().expect("the spline file is written");
        assert_eq!(q["accepted"], false, "{case}");
    } else {
        assert_eq!(o.code, Some(0), "{case}: {}", o.stderr);
        let (m, l) = (o.median_mm.unwrap(), o.length_ratio.unwrap());
        assert!(
            m <= 3.0 && (0.9..=1.1).contains(&l),
            "{case}: accepted but {m:.1} mm, length ratio {l:.2}"
        );
    }
}

#[test]
fn good_captures_stay_accepted() {
    let dir = tempfile::tempdir().unwrap();
    for (name, options) in [
        ("clean", SynthOptions::default()),
        (
            "tube",
            SynthOptions {
                seed: 6,
                dlo: DloSpec::tube(),
                ..Default::default()
            },
        ),
        (
            "noisy",
            SynthOptions {
                seed: 2,
                noise: Some(NoiseSpec::moderate()),
                ..Default::default()
            },
        ),
    ] {
        let c = capture(dir.path(), name, &options);
        let o = reconstruct(&c, &c.join("reference.json"));
        assert_eq!(o.code, Some(0), "{name}: {}", o.stderr);
        let q = o.quality.unwrap();
        assert_eq!(q["accepted"], true, "{name}: {q}");
        assert!(q["parallax_deg"].as_f64().unwrap() > 5.0, "{name}: {q}");
        assert_eq!(q["views"].as_array().unwrap().len(), 6);
    }
}

#[test]
fn views_all_from_one_pose_are_refused_for_want_of_parallax() {
    let dir = tempfile::tempdir().unwrap();
    let c = capture(dir.path(), "same-pose", &SynthOptions::default());
    edit_frames(&c, |frames| {
        let first = frames[0]["world_from_camera"].clone();
        for f in frames.iter_mut() {
            f["world_from_camera"] = first.clone();
        }
    });
    let o = reconstruct(&c, &c.join("reference.json"));
    assert_eq!(o.code, Some(3), "{}", o.stderr);
    assert!(o.stderr.contains("no parallax"), "{}", o.stderr);
}

#[test]
fn a_mask_covering_the_whole_image_is_not_a_thin_object() {
    let dir = tempfile::tempdir().unwrap();
    let c = capture(dir.path(), "full-mask", &SynthOptions::default());
    let path = c.join("mask/000.png");
    let mask = image::open(&path).unwrap().to_luma8();
    let full = image::GrayImage::from_pixel(mask.width(), mask.height(), image::Luma([255]));
    full.save(&path).unwrap();
    let o = reconstruct(&c, &c.join("reference.json"));
    refused_or_accurate("full mask", &o, "not a thin object");
}

#[test]
fn swapped_masks_and_a_permuted_rotation_are_refused_or_harmless() {
    let dir = tempfile::tempdir().unwrap();
    let c = capture(dir.path(), "swapped", &SynthOptions::default());
    let (a, b, t) = (
        c.join("mask/000.png"),
        c.join("mask/005.png"),
        c.join("mask/tmp.png"),
    );
    std::fs::rename(&a, &t).unwrap();
    std::fs::rename(&b, &a).unwrap();
    std::fs::rename(&t, &b).unwrap();
    let o = reconstruct(&c, &c.join("reference.json"));
    refused_or_accurate("masks 0 and 5 swapped", &o, "disagrees");

    let c = capture(dir.path(), "quaternion", &SynthOptions::default());
    edit_frames(&c, |frames| {
        let q = frames[1]["world_from_camera"]["rotation_xyzw"].clone();
        frames[1]["world_from_camera"]["rotation_xyzw"] =
            serde_json::json!([q[1], q[2], q[0], q[3]]);
    });
    let o = reconstruct(&c, &c.join("reference.json"));
    refused_or_accurate("frame 1's rotation permuted", &o, "frame");
}

#[test]
fn a_block_of_nan_in_the_depth_is_refused_or_harmless() {
    let dir = tempfile::tempdir().unwrap();
    let c = capture(dir.path(), "nan-depth", &SynthOptions::default());
    let path = c.join("depth/000.npy");
    let camera: Value =
        serde_json::from_str(&std::fs::read_to_string(c.join("camera.json")).unwrap()).unwrap();
    let (w, h) = (
        camera["width"].as_u64().unwrap() as usize,
        camera["height"].as_u64().unwrap() as usize,
    );
    let mut depth = read_npy_f32(&path, w, h).unwrap();
    for v in 100..300.min(h) {
        for u in 150..450.min(w) {
            depth.data_mut()[v * w + u] = f32::NAN;
        }
    }
    write_npy_f32(&path, &depth).unwrap();
    let o = reconstruct(&c, &c.join("reference.json"));
    refused_or_accurate("a 200 × 300 block of NaN in frame 0's depth", &o, "depth");
}

/// `capture`'s mask of `frame` moved `shift` of the image's width to the right: the segmenter
/// found another object there.
fn shift_mask(capture: &Path, frame: usize, shift: f64) {
    let path = capture.join(format!("mask/{frame:03}.png"));
    let mask = image::open(&path).unwrap().to_luma8();
    let (w, h) = mask.dimensions();
    let dx = (f64::from(w) * shift) as u32;
    let moved = image::GrayImage::from_fn(w, h, |x, y| {
        if x >= dx {
            *mask.get_pixel(x - dx, y)
        } else {
            image::Luma([0])
        }
    });
    moved.save(&path).unwrap();
}

#[test]
fn a_later_view_showing_something_else_is_dropped_and_the_estimate_stays_accurate() {
    let dir = tempfile::tempdir().unwrap();
    let c = capture(dir.path(), "wrong-mask", &SynthOptions::default());
    shift_mask(&c, 4, 0.3);
    let o = reconstruct(&c, &c.join("reference.json"));
    refused_or_accurate("frame 4's mask elsewhere", &o, "disagrees");
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let q = o.quality.unwrap();
    let views = q["views"].as_array().unwrap();
    let dropped: Vec<u64> = views
        .iter()
        .filter(|v| v["used"] == false)
        .map(|v| v["frame"].as_u64().unwrap())
        .collect();
    assert_eq!(dropped, [4], "{q}");
    assert_eq!(views[4]["dropped_at_frame"], 4, "{q}");
    // Without the dropping, the view is averaged in: refused, or worse than with it.
    let config = dir.path().join("keep.toml");
    std::fs::write(
        &config,
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/default.toml"),
        )
        .unwrap()
        .replace("name = \"default\"", "name = \"keep-all\"")
        .replace("drop_disagreeing = true", "drop_disagreeing = false"),
    )
    .unwrap();
    let kept = reconstruct_with(&c, &c.join("reference.json"), &config);
    eprintln!(
        "averaged in: exit {:?}, median {:?} mm; {}",
        kept.code,
        kept.median_mm,
        kept.stderr.trim()
    );
    assert!(
        kept.code == Some(3) || kept.median_mm.unwrap() > o.median_mm.unwrap(),
        "{}",
        kept.stderr
    );
}

#[test]
fn the_grasp_points_uncertainty_is_small_with_parallax_and_unbounded_without() {
    let dir = tempfile::tempdir().unwrap();
    let sigma = |q: &Value, axis: &str| q["grasp_sigma_m"][axis].as_f64().unwrap_or(f64::INFINITY);
    let good = capture(dir.path(), "good", &SynthOptions::default());
    let same = capture(dir.path(), "same-pose", &SynthOptions::default());
    edit_frames(&same, |frames| {
        let first = frames[0]["world_from_camera"].clone();
        for f in frames.iter_mut() {
            f["world_from_camera"] = first.clone();
        }
    });
    // `thesis` has no view corrections, so views that share a pose share a line of sight.
    for config in ["default", "thesis"] {
        let q = reconstruct_with(&good, &good.join("reference.json"), Path::new(config))
            .quality
            .unwrap();
        let (lateral, vertical) = (sigma(&q, "lateral"), sigma(&q, "vertical"));
        eprintln!("{config}, six views: σ lateral {lateral:.2e} m, vertical {vertical:.2e} m");
        // About a pixel at the views' distance, over the square root of the views.
        assert!(lateral > 1e-5 && lateral < 0.002, "{config}: {q}");
        assert!(vertical > 1e-5 && vertical < 0.003, "{config}: {q}");
    }
    let q = reconstruct_with(&same, &same.join("reference.json"), Path::new("thesis"))
        .quality
        .unwrap();
    eprintln!("thesis, one pose: σ {}", q["grasp_sigma_m"]);
    assert!(sigma(&q, "lateral").max(sigma(&q, "vertical")) > 1.0, "{q}");
}

#[test]
fn a_loop_whose_masks_have_holes_at_the_crossing_is_refused_or_accurate() {
    let dir = tempfile::tempdir().unwrap();
    let c = dir.path().join("loop");
    let run = dlograsp(&[
        "simulate",
        s(&c),
        "--layout",
        "crossing",
        "--perception",
        "exact",
        "--robot",
        "exact",
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let capture = dlo_capture::load_capture(&c).unwrap();
    let truth = dlo_capture::SplineFile::read(&c.join("reference.json"))
        .unwrap()
        .spline()
        .unwrap();
    let (u0, u1) = truth.domain();
    const N: usize = 400;
    let samples: Vec<_> = (0..N)
        .map(|i| truth.point(u0 + (u1 - u0) * i as f64 / (N - 1) as f64))
        .collect();
    // In each view, the crossing is where two parts of the DLO far apart along it project
    // nearest; a disc around it is cut out of the mask (the segmenter lost the crossing).
    let radius = capture.camera.width() as f64 / 40.0;
    let mut holes = 0;
    for frame in &capture.frames {
        let camera_from_world = frame.world_from_camera.inverse();
        let px: Vec<_> = samples
            .iter()
            .map(|p| {
                capture
                    .camera
                    .project(&camera_from_world.transform_point(p))
            })
            .collect();
        let mut best = (f64::INFINITY, None);
        for (i, a) in px.iter().enumerate() {
            for (j, b) in px.iter().enumerate().skip(i + N / 5) {
                if let (Some(a), Some(b)) = (a, b) {
                    let d = (a - b).norm();
                    if d < best.0 {
                        best = (d, Some((i, j)));
                    }
                }
            }
        }
        let (distance, Some((i, j))) = best else {
            continue;
        };
        if distance > radius / 2.0 {
            continue;
        }
        let centre = (px[i].unwrap().coords + px[j].unwrap().coords) / 2.0;
        let path = capture.dir.join(frame.mask.as_ref().unwrap());
        let mut mask = image::open(&path).unwrap().to_luma8();
        for (x, y, p) in mask.enumerate_pixels_mut() {
            if (f64::from(x) - centre.x).hypot(f64::from(y) - centre.y) < radius {
                *p = image::Luma([0]);
            }
        }
        mask.save(&path).unwrap();
        holes += 1;
    }
    assert!(holes >= 4, "the crossing was cut out of {holes} masks only");
    let o = reconstruct(&c, &c.join("reference.json"));
    refused_or_accurate("a loop with holes at the crossing", &o, "");
}
