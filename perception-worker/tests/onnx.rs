//! The ONNX backend run for real (ONNX Runtime from the pinned wheel) on the project's stand-in
//! models (tools/test-models/make_test_models.py), whose outputs are a known function of their
//! input: the resize conventions, the normalisation, the box-to-prompt coordinates, the choice
//! of detection and mask, and the upsampling are checked against those answers.
//!
//! Needs `tools/setup-onnx.sh` (the README's test command runs it).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use perception_worker::onnx::image::{IMAGENET_MEAN, IMAGENET_STD};
use perception_worker::onnx::runtime::{self, RuntimeError};
use perception_worker::onnx::{
    depth, DepthModel, Detector, Manifest, OnnxError, OnnxPerception, PromptTokenizer,
    SegmentPrompt, Segmenter, TrackedPrompt,
};

fn models() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.cache/test-models");
    assert!(
        dir.join("models.toml").is_file(),
        "{}: no stand-in models: run tools/setup-onnx.sh first",
        dir.display()
    );
    dir
}

fn manifest(name: &str) -> Manifest {
    Manifest::read(&models().join(name)).unwrap()
}

fn env(m: &Manifest) -> ort::environment::Environment {
    runtime::environment(&runtime::library_for(&m.runtime).unwrap()).unwrap()
}

const W: usize = 640;
const H: usize = 480;

/// A dark image (grey 20) with a bright rectangle (grey 240) over columns `x` and rows `y`.
fn rectangle(x: std::ops::Range<usize>, y: std::ops::Range<usize>) -> Vec<u8> {
    let mut rgb = vec![20u8; W * H * 3];
    for v in y {
        for u in x.clone() {
            rgb[(v * W + u) * 3..(v * W + u) * 3 + 3].fill(240);
        }
    }
    rgb
}

/// The stand-in depth's known function of a pixel: relu(n_R + 0.5 n_G + 0.25 n_B + 3).
fn standin_disparity(px: [f32; 3]) -> f32 {
    let n = |c: usize| (px[c] / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
    (n(0) + 0.5 * n(1) + 0.25 * n(2) + 3.0).max(0.0)
}

/// An image whose channels are affine in the pixel: R = u/4 + 40, G = 200 − v/3, B = 60.
fn ramp() -> Vec<u8> {
    let mut rgb = Vec::with_capacity(W * H * 3);
    for v in 0..H {
        for u in 0..W {
            let r = (u as f32 / 4.0 + 40.0).round() as u8;
            let g = (200.0 - v as f32 / 3.0).round() as u8;
            rgb.extend([r, g, 60]);
        }
    }
    rgb
}

fn depth_at(file: &str, rgb: &[u8]) -> (DepthModel, dlo_core::grid::Grid<f32>) {
    let m = manifest("models.toml");
    let path = models().join(file);
    let session = runtime::session(&env(&m), &m.runtime, &path).unwrap();
    let mut model = DepthModel::new(session, &path).unwrap();
    let mut times = Default::default();
    let grid = model.run(rgb, W, H, &mut times).unwrap();
    (model, grid)
}

#[test]
fn depth_is_the_known_function_of_each_pixel_through_both_resize_rules() {
    // A smooth image survives bicubic down and bilinear up unchanged away from the edges, so the
    // disparity at each pixel is the stand-in's function of that pixel's value: channel order,
    // ImageNet mean/std and the half-pixel conventions all enter.
    let rgb = ramp();
    for (file, dynamic) in [("depth_static.onnx", false), ("depth_dynamic.onnx", true)] {
        let (model, grid) = depth_at(file, &rgb);
        assert_eq!(model.is_dynamic(), dynamic);
        assert_eq!((grid.width(), grid.height()), (W, H));
        let mut worst = 0.0f32;
        for v in (8..H - 8).step_by(7) {
            for u in (8..W - 8).step_by(5) {
                // the ramp before rounding to u8 is what the resizes reproduce
                let px = [u as f32 / 4.0 + 40.0, 200.0 - v as f32 / 3.0, 60.0];
                worst = worst.max((grid.at(u, v) - standin_disparity(px)).abs());
            }
        }
        // rounding the ramp to u8 moves a value by at most ½ grey level: 0.5/255/0.224 ≈ 0.009
        assert!(worst < 0.012, "{file}: worst error {worst}");
    }
}

#[test]
fn a_dynamic_depth_export_gets_the_official_input_size() {
    assert_eq!(depth::input_size(W, H, true), (686, 518));
}

fn detector(prompt: &str, thresholds: (f32, f32)) -> Detector {
    let m = manifest("models.toml");
    let session = runtime::session(&env(&m), &m.runtime, &m.detector.file).unwrap();
    let tokenizer = PromptTokenizer::read(&m.detector.tokenizer).unwrap();
    Detector::new(
        session,
        &m.detector.file,
        tokenizer,
        prompt,
        (1200, 800),
        thresholds,
    )
    .unwrap()
}

#[test]
fn the_prompt_is_tokenised_with_the_exports_masks() {
    let d = detector("White Bent String", (0.35, 0.25));
    let p = d.prompt();
    assert_eq!(p.caption, "white bent string.");
    // [CLS] white bent string . [SEP]
    assert_eq!(p.len(), 6);
    assert_eq!(p.position_ids, [0, 0, 1, 2, 3, 0]);
    assert_eq!(p.is_word, [false, true, true, true, false, false]);
    assert!(p.attention_mask.iter().all(|&a| a));
    assert_eq!(d.input_size(), (1200, 800));
}

#[test]
fn the_detector_finds_the_bright_rectangle_in_pixels_and_skips_the_decoy() {
    let mut d = detector("white bent string", (0.35, 0.25));
    let rgb = rectangle(100..300, 150..250);
    let mut times = Default::default();
    let det = d.run(&rgb, W, H, &mut times).unwrap().expect("a detection");
    // Query 1 scores higher (+6 on [CLS]) but has no prompt word above the text threshold:
    // its box [0.2, 0.2, 0.1, 0.1] would be (96, 72)-(160, 120).
    let want = [100.0, 150.0, 300.0, 250.0];
    for (g, w) in det.box_px.iter().zip(want) {
        assert!((g - w).abs() <= 1.5, "box {:?}, want {want:?}", det.box_px);
    }
    assert!((det.score - 1.0 / (1.0 + (-4.0f32).exp())).abs() < 1e-5);
    assert_eq!(det.phrase, "white bent string");
    assert_eq!(times.runs, 1);
    // Above query 0's score only the decoy remains, which the text threshold refuses.
    let mut strict = detector("white bent string", (0.99, 0.25));
    assert_eq!(
        strict.run(&rgb, W, H, &mut Default::default()).unwrap(),
        None
    );
}

fn segmenter() -> Segmenter {
    let m = manifest("models.toml");
    let e = env(&m);
    let s = &m.segmenter;
    Segmenter::new(
        runtime::session(&e, &m.runtime, &s.encoder).unwrap(),
        &s.encoder,
        runtime::session(&e, &m.runtime, &s.decoder).unwrap(),
        &s.decoder,
    )
    .unwrap()
}

/// Pixels where `mask` disagrees with `want`, ignoring a band of `band` px around `want`'s
/// edges (the stand-in's 4-px cells upsampled from 256 to the image).
fn disagreements(
    mask: &dlo_core::grid::Mask,
    want: impl Fn(usize, usize) -> bool,
    band: usize,
) -> usize {
    let mut n = 0;
    for v in band..H - band {
        for u in band..W - band {
            let near_edge = (0..=2 * band).any(|d| {
                let (uu, vv) = (u + d - band, v + d - band);
                want(uu, v) != want(u, v) || want(u, vv) != want(u, v)
            });
            if !near_edge && *mask.at(u, v) != want(u, v) {
                n += 1;
            }
        }
    }
    n
}

#[test]
fn sam2_segments_inside_the_box_it_is_given_and_picks_the_best_iou() {
    // Bright rectangle x 100..300, y 150..250; box (50, 100)-(200, 300): the stand-in's best
    // mask (index 1 of 3, IoU 0.9) is bright AND inside the box, so a wrong box scaling to the
    // 1024 frame, wrong labels, or the first mask instead of the best all fail.
    let mut s = segmenter();
    let rgb = rectangle(100..300, 150..250);
    let prompt = SegmentPrompt::from_box([50.0, 100.0, 200.0, 300.0]);
    let (mut te, mut td) = Default::default();
    let mask = s.run(&rgb, W, H, &prompt, &mut te, &mut td).unwrap();
    assert_eq!((mask.width(), mask.height()), (W, H));
    let want = |u: usize, v: usize| (100..200).contains(&u) && (150..250).contains(&v);
    assert_eq!(disagreements(&mask, want, 3), 0);
    let area = mask.count() as f64;
    assert!((area / (100.0 * 100.0) - 1.0).abs() < 0.05, "area {area}");
    assert_eq!((te.runs, td.runs), (1, 1));
}

#[test]
fn the_whole_backend_masks_the_object_and_gives_depth_only_when_asked() {
    let m = manifest("models.toml");
    let mut p = OnnxPerception::load(&m, "white bent string.", (W, H)).unwrap();
    let rgb = rectangle(200..420, 100..160);
    let first = p.perceive_rgb(&rgb, W, H, true, None).unwrap();
    assert!(first.detected);
    let want = |u: usize, v: usize| (200..420).contains(&u) && (100..160).contains(&v);
    assert_eq!(disagreements(&first.mask, want, 3), 0);
    let d = first.disparity.expect("depth on request");
    assert!((d.at(300, 300) - standin_disparity([20.0; 3])).abs() < 1e-3);
    let report = p.last_report().unwrap();
    assert!(report.detection.is_some());
    assert_eq!(report.times.depth.runs, 1);
    // Later frames: no depth, and the same frame perceived twice gives the same mask.
    let second = p.perceive_rgb(&rgb, W, H, false, None).unwrap();
    assert_eq!(second.disparity, None);
    assert_eq!(second.mask, first.mask);
    assert_eq!(p.last_report().unwrap().times.depth.runs, 0);
    // Nothing bright: no detection, an empty mask, no error.
    let dark = vec![20u8; W * H * 3];
    let none = p.perceive_rgb(&dark, W, H, false, None).unwrap();
    assert!(!none.detected);
    assert_eq!(none.mask.count(), 0);
    // A frame whose bytes do not fill its size is an error naming both.
    let e = p.perceive_rgb(&rgb[..100], W, H, false, None).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the frame has 100 bytes, 640 x 480 RGB8 needs 921600"
    );
}

fn load_error(edit: impl Fn(&mut Manifest)) -> String {
    let mut m = manifest("models.toml");
    edit(&mut m);
    match OnnxPerception::load(&m, "white bent string", (64, 48)) {
        Ok(_) => panic!("loaded"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_models_and_prompts_are_one_line_each() {
    let dir = models();
    let e = load_error(|m| m.depth.file = dir.join("corrupt.onnx"));
    assert!(
        e.starts_with(&format!(
            "{}: cannot load the model:",
            dir.join("corrupt.onnx").display()
        )),
        "{e}"
    );
    let e = load_error(|m| m.depth.file = dir.join("missing.onnx"));
    assert!(
        e.ends_with("missing.onnx: cannot load the model: no such file"),
        "{e}"
    );
    let e = load_error(|m| m.depth.file = dir.join("depth_wrong_signature.onnx"));
    assert!(
        e.ends_with("input `image` has shape [1, 3, 512, 512], the export has [1, 3, 518, 518]"),
        "{e}"
    );
    assert!(
        e.contains("depth_wrong_signature.onnx: not Depth Anything V2"),
        "{e}"
    );
    // A model in the wrong slot: SAM 2's encoder as the depth model.
    let e = load_error(|m| m.depth.file = m.segmenter.encoder.clone());
    assert!(
        e.ends_with("input `image` has shape [1, 3, 1024, 1024], the export has [1, 3, 518, 518]"),
        "{e}"
    );
    let e = load_error(|m| m.detector.tokenizer = dir.join("none.json"));
    assert!(
        e.ends_with("none.json: cannot read the tokenizer: no such file"),
        "{e}"
    );
    let e = load_error(|m| m.detector.tokenizer = dir.join("models.toml"));
    assert!(e.contains("models.toml: cannot read the tokenizer:"), "{e}");
    for nothing in ["", "...", "   ?"] {
        let mut m = manifest("models.toml");
        m.runtime.intra_threads = 1;
        let e = match OnnxPerception::load(&m, nothing, (64, 48)) {
            Err(OnnxError::Prompt(e)) => e.to_string(),
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("{nothing:?} loaded"),
        };
        assert!(e.contains("tokenises to nothing"), "{e}");
    }
}

#[test]
fn an_output_with_nan_is_an_error_not_a_depth() {
    let m = manifest("models.toml");
    let path = models().join("depth_nan.onnx");
    let session = runtime::session(&env(&m), &m.runtime, &path).unwrap();
    let mut model = DepthModel::new(session, &path).unwrap();
    let e = model
        .run(&ramp(), W, H, &mut Default::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.ends_with("depth_nan.onnx: output `depth` is not finite (NaN or infinity)"),
        "{e}"
    );
}

#[test]
fn a_listed_provider_that_cannot_register_is_an_error_not_a_fall_back() {
    // The PyPI CPU wheel has no CUDA: listing it must fail rather than run on the CPU.
    let mut m = manifest("models.toml");
    m.runtime.execution_providers = vec![
        perception_worker::onnx::Provider::Cuda,
        perception_worker::onnx::Provider::Cpu,
    ];
    let e = runtime::session(&env(&m), &m.runtime, &m.depth.file).unwrap_err();
    match &e {
        RuntimeError::Provider { provider, .. } => assert_eq!(*provider, "cuda"),
        other => panic!("{other}"),
    }
    assert!(
        e.to_string()
            .contains("execution provider `cuda` cannot be registered"),
        "{e}"
    );
}

#[test]
fn a_tracked_prompt_replaces_the_detector_until_it_loses_the_dlo() {
    use perception_worker::onnx::{PromptedBy, Strategy};
    let m = manifest("models.toml");
    let mut p = OnnxPerception::load(&m, "white bent string.", (W, H)).unwrap();
    assert_eq!(p.strategy(), Strategy::Tracked);
    let rgb = rectangle(200..420, 100..160);
    let want = |u: usize, v: usize| (200..420).contains(&u) && (100..160).contains(&v);
    // The projection of the estimate: a box around the object, points on it.
    let on_it = TrackedPrompt {
        prompt: SegmentPrompt {
            box_px: [190.0, 90.0, 430.0, 170.0],
            positive: vec![],
            negative: vec![[310.0, 300.0]],
        },
        checkpoints: vec![[250.0, 130.0], [310.0, 130.0], [380.0, 130.0]],
        tolerance_px: 7.5,
    };
    let out = p.perceive_rgb(&rgb, W, H, false, Some(&on_it)).unwrap();
    let report = p.last_report().unwrap();
    assert_eq!(report.prompted_by, Some(PromptedBy::Estimate));
    assert_eq!(report.times.detector.runs, 0, "no detector while tracking");
    assert_eq!(disagreements(&out.mask, want, 3), 0);
    // An estimate that projects beside the object: the mask misses its points, so the
    // detector is asked and its box gives the object.
    let beside = TrackedPrompt {
        prompt: SegmentPrompt::from_box([20.0, 300.0, 200.0, 400.0]),
        checkpoints: vec![[100.0, 350.0]],
        tolerance_px: 7.5,
    };
    let out = p.perceive_rgb(&rgb, W, H, false, Some(&beside)).unwrap();
    let report = p.last_report().unwrap();
    assert_eq!(report.prompted_by, Some(PromptedBy::DetectorAfterLoss));
    assert_eq!(report.times.detector.runs, 1);
    assert_eq!(disagreements(&out.mask, want, 3), 0);
    // The thesis' strategy ignores the estimate and detects every frame.
    let mut thesis = p.with_strategy(Strategy::EveryFrame);
    thesis
        .perceive_rgb(&rgb, W, H, false, Some(&on_it))
        .unwrap();
    assert_eq!(
        thesis.last_report().unwrap().prompted_by,
        Some(PromptedBy::Detector)
    );
}
