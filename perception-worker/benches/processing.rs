//! Criterion benchmarks of the ONNX backend's per-frame work on one 640 × 480 RGB frame:
//!
//! - `processing/*`: the pre- and post-processing of the three models, each stage as the
//!   models run it (`onnx::image` with the same sizes and filters), and all of them together
//!   (`processing/total`). The target is ≤ 2 ms per frame on one core for the total.
//!   - `depth_pre`: bicubic resize to 518 × 518 into the normalised tensor (Depth Anything V2,
//!     static export);
//!   - `depth_post`: the finiteness check of the 518 × 518 output and its bilinear upsampling
//!     to 640 × 480 into a disparity grid;
//!   - `detector_pre`: bilinear resize to 1200 × 800 (Grounding DINO, the manifest's default
//!     input size);
//!   - `detector_post`: the finiteness check of `logits` [900, 256] and `boxes` [900, 4] and
//!     `detector::select` (sigmoid, box and text thresholds, box to pixels);
//!   - `encoder_pre`: bilinear resize to 1024 × 1024 (SAM 2 encoder);
//!   - `decoder_post`: the finiteness check of the best 256 × 256 logit plane, its bilinear
//!     upsampling to 640 × 480 and the threshold at 0 into a mask.
//! - `perceive/*`: the whole `OnnxPerception::perceive_rgb` on the project's stand-in models
//!   (`.cache/test-models/models.toml`, made by `tools/setup-onnx.sh`), with and without depth:
//!   pre-processing, ONNX Runtime on the small models, post-processing.
//!
//! Run on one core: `taskset -c 1 cargo bench -p perception-worker --bench processing`.
//!
//! `processing/*` is measured in the thread's CPU time (`CLOCK_THREAD_CPUTIME_ID`), not wall
//! time: the work is single-threaded, and on a machine shared with builds the wall time mostly
//! measures the scheduler (the same unchanged stage varied 2× between runs). `perceive/*`, where
//! ONNX Runtime may use other threads, is wall time.

// A benchmark's setup failing is a defect of the benchmark; panicking with a message is the
// right report, so the workspace's unwrap/expect lints do not apply here.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::path::Path;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use dlo_core::grid::{Grid, Mask};
use perception_worker::onnx::detector::{self, sub_sentence_masks, TokenisedPrompt};
use perception_worker::onnx::image::{Filter, ImageResize, PlaneResize};
use perception_worker::onnx::{Manifest, OnnxPerception};

const W: usize = 640;
const H: usize = 480;
const QUERIES: usize = 900;
const TEXT_LEN: usize = 256;

/// A deterministic, textured 640 × 480 RGB8 frame (a bright bar on a gradient).
fn frame() -> Vec<u8> {
    let mut rgb = Vec::with_capacity(W * H * 3);
    for v in 0..H {
        for u in 0..W {
            let bar = (200..420).contains(&u) && (100..160).contains(&v);
            if bar {
                rgb.extend([240u8, 240, 240]);
            } else {
                rgb.extend([(u / 4 + 20) as u8, (v / 3 + 10) as u8, ((u + v) % 97) as u8]);
            }
        }
    }
    rgb
}

/// A plane of `w` × `h` smooth values around 0 (a model's output).
fn plane(w: usize, h: usize) -> Vec<f32> {
    (0..w * h)
        .map(|i| ((i % w) as f32 * 0.05).sin() * 4.0 + ((i / w) as f32 * 0.03).cos())
        .collect()
}

/// "[CLS] white bent string . [SEP]" with its masks.
fn prompt() -> TokenisedPrompt {
    let special = [true, false, false, false, true, true];
    let (text_token_mask, position_ids) = sub_sentence_masks(&special);
    TokenisedPrompt {
        caption: "white bent string.".into(),
        input_ids: vec![101, 2317, 6260, 5164, 1012, 102],
        attention_mask: vec![true; 6],
        position_ids,
        token_type_ids: vec![0; 6],
        text_token_mask,
        is_word: special.iter().map(|s| !s).collect(),
    }
}

/// Grounding DINO's raw outputs: every query below the box threshold but one.
fn detector_outputs() -> (Vec<f32>, Vec<f32>) {
    let mut logits: Vec<f32> = (0..QUERIES * TEXT_LEN)
        .map(|i| -4.0 - (i % 13) as f32 * 0.1)
        .collect();
    logits[417 * TEXT_LEN + 2] = 2.0;
    let boxes: Vec<f32> = (0..QUERIES * 4)
        .map(|i| 0.1 + (i % 7) as f32 * 0.05)
        .collect();
    (logits, boxes)
}

/// The calling thread's CPU time, in nanoseconds.
struct ThreadCpuTime;

fn thread_cpu_ns() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec; the clock id is a constant Linux defines.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    t.tv_sec as f64 * 1e9 + t.tv_nsec as f64
}

impl Measurement for ThreadCpuTime {
    type Intermediate = f64;
    type Value = f64;
    fn start(&self) -> f64 {
        thread_cpu_ns()
    }
    fn end(&self, start: f64) -> f64 {
        thread_cpu_ns() - start
    }
    fn add(&self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    fn zero(&self) -> f64 {
        0.0
    }
    fn to_f64(&self, v: &f64) -> f64 {
        *v
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &CpuFormatter
    }
}

/// Nanoseconds shown as ns, µs or ms of CPU time.
struct CpuFormatter;

impl ValueFormatter for CpuFormatter {
    fn scale_values(&self, typical: f64, values: &mut [f64]) -> &'static str {
        let (div, unit) = match typical {
            t if t < 1e3 => (1.0, "ns cpu"),
            t if t < 1e6 => (1e3, "µs cpu"),
            _ => (1e6, "ms cpu"),
        };
        values.iter_mut().for_each(|v| *v /= div);
        unit
    }
    fn scale_throughputs(&self, _: f64, _: &Throughput, values: &mut [f64]) -> &'static str {
        self.scale_values(values.first().copied().unwrap_or(0.0), values)
    }
    fn scale_for_machines(&self, _: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn all_finite(v: &[f32]) -> bool {
    !v.iter().any(|x| !x.is_finite())
}

/// Every pre- and post-processing stage of one frame, with its buffers, as the models hold them.
struct Stages {
    rgb: Vec<u8>,
    depth_resize: ImageResize,
    depth_up: PlaneResize,
    depth_out: Vec<f32>,
    detector_resize: ImageResize,
    logits: Vec<f32>,
    boxes: Vec<f32>,
    prompt: TokenisedPrompt,
    encoder_resize: ImageResize,
    decoder_up: PlaneResize,
    masks: Vec<f32>,
    /// Each model's input tensor, as each model keeps its own.
    inputs: [Vec<f32>; 3],
}

impl Stages {
    fn new() -> Stages {
        let (logits, boxes) = detector_outputs();
        let one = plane(256, 256);
        Stages {
            rgb: frame(),
            depth_resize: ImageResize::new((W, H), (518, 518), Filter::Cubic),
            depth_up: PlaneResize::new((518, 518), (W, H)),
            depth_out: plane(518, 518),
            detector_resize: ImageResize::new((W, H), (1200, 800), Filter::Linear),
            logits,
            boxes,
            prompt: prompt(),
            encoder_resize: ImageResize::new((W, H), (1024, 1024), Filter::Linear),
            decoder_up: PlaneResize::new((256, 256), (W, H)),
            masks: [one.clone(), one.clone(), one].concat(),
            inputs: Default::default(),
        }
    }

    fn depth_pre(&mut self) {
        self.depth_resize.run(&self.rgb, &mut self.inputs[0]);
        black_box(&self.inputs[0]);
    }

    fn depth_post(&mut self) -> Grid<f32> {
        assert!(all_finite(&self.depth_out));
        let mut grid = Grid::filled(W, H, 0.0f32);
        let data = grid.data_mut();
        self.depth_up.run(&self.depth_out, |i, v| data[i] = v);
        grid
    }

    fn detector_pre(&mut self) {
        self.detector_resize.run(&self.rgb, &mut self.inputs[1]);
        black_box(&self.inputs[1]);
    }

    fn detector_post(&self) -> Option<[f32; 4]> {
        assert!(all_finite(&self.logits) && all_finite(&self.boxes));
        detector::select(
            &self.logits,
            &self.boxes,
            QUERIES,
            TEXT_LEN,
            &self.prompt,
            (0.35, 0.25),
            (W, H),
        )
        .map(|(_, b, ..)| b)
    }

    fn encoder_pre(&mut self) {
        self.encoder_resize.run(&self.rgb, &mut self.inputs[2]);
        black_box(&self.inputs[2]);
    }

    fn decoder_post(&mut self) -> Mask {
        let logits = &self.masks[256 * 256..2 * 256 * 256];
        assert!(all_finite(logits));
        let mut mask: Mask = Grid::filled(W, H, false);
        let data = mask.data_mut();
        self.decoder_up.run(logits, |i, v| data[i] = v > 0.0);
        mask
    }
}

fn bench_processing(c: &mut Criterion<ThreadCpuTime>) {
    let mut s = Stages::new();
    assert!(s.detector_post().is_some(), "the bench's detection");
    let mut group = c.benchmark_group("processing");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    group.bench_function("depth_pre", |b| b.iter(|| s.depth_pre()));
    group.bench_function("depth_post", |b| b.iter(|| s.depth_post()));
    group.bench_function("detector_pre", |b| b.iter(|| s.detector_pre()));
    group.bench_function("detector_post", |b| b.iter(|| s.detector_post()));
    group.bench_function("encoder_pre", |b| b.iter(|| s.encoder_pre()));
    group.bench_function("decoder_post", |b| b.iter(|| s.decoder_post()));
    // The floor: writing the three input tensors (3 × 518², 3 × 1200 × 800, 3 × 1024², 27 MB of
    // f32) without computing anything.
    let mut floors = [518 * 518, 1200 * 800, 1024 * 1024].map(|n| vec![0.0f32; 3 * n]);
    group.bench_function("write_floor", |b| {
        b.iter(|| {
            for (k, t) in floors.iter_mut().enumerate() {
                t.fill(k as f32);
                black_box(&t);
            }
        })
    });
    group.bench_function("total", |b| {
        b.iter(|| {
            s.depth_pre();
            black_box(s.depth_post());
            s.detector_pre();
            black_box(s.detector_post());
            s.encoder_pre();
            black_box(s.decoder_post());
        })
    });
    group.finish();
}

fn bench_perceive(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.cache/test-models/models.toml");
    let manifest =
        Manifest::read(&path).unwrap_or_else(|e| panic!("{e} (run tools/setup-onnx.sh first)"));
    let mut p = OnnxPerception::load(&manifest, "white bent string.", (W, H)).expect("load");
    let rgb = frame();
    assert!(
        p.perceive_rgb(&rgb, W, H, true, None)
            .expect("perceive")
            .detected
    );
    let mut group = c.benchmark_group("perceive");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    group.bench_function("standin_with_depth", |b| {
        b.iter(|| {
            p.perceive_rgb(black_box(&rgb), W, H, true, None)
                .expect("perceive")
        })
    });
    group.bench_function("standin_without_depth", |b| {
        b.iter(|| {
            p.perceive_rgb(black_box(&rgb), W, H, false, None)
                .expect("perceive")
        })
    });
    group.finish();
}

criterion_group! {
    name = processing;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = bench_processing
}
criterion_group!(perceive, bench_perceive);
criterion_main!(processing, perceive);
