//! Criterion benchmarks of the per-frame and per-episode work of the reconstruction, on inputs
//! made in memory by the simulator exactly as `hsr_sim::synth::write_synthetic_capture` makes a
//! capture (seed 1, cable, four cycles, γ = 0.25, frame-0 disparity `d = a/Z + b`), without any
//! file or PNG decoding:
//!
//! - `mask/*`: EDTs and Zhang–Suen thinning of frame 0's rectified 640 × 480 mask, and the whole
//!   `Reconstructor::prepare` (remap + thinning + EDTs) of the raw frame;
//! - `refine_cycle/*`: one refinement cycle against six views, from the spline of the previous
//!   cycle, per configuration;
//! - `reconstruct/*`: the whole six-frame `pipeline::reconstruct`, per configuration;
//! - `arc_resample/bend_step`: a 0.5 mm resampling of `default`'s spline, exact
//!   (`resample_by_arc_length`), and `bend_step_tabulated` from a table of panels
//!   (`resample_by_arc_length_tabulated`), the one the quality gate's bend radius measures.
//!
//! Run with `cargo bench -p hsr-sim --bench pipeline`.

// A benchmark's setup failing is a defect of the benchmark; panicking with a message is the
// right report, so the workspace's unwrap/expect lints do not apply here.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use dlo_core::clock::MonotonicClock;
use dlo_core::config::Config;
use dlo_core::edt::{distance_to_background, distance_to_foreground};
use dlo_core::pipeline::{reconstruct, PreparedView, Reconstructor};
use dlo_core::thinning::zhang_suen;
use hsr_sim::{synthesize, SynthOptions, Synthetic};

/// The frames and frame-0 disparity `write_synthetic_capture` writes for its default options.
fn episode() -> Synthetic {
    synthesize(&SynthOptions::default()).expect("synthetic episode")
}

/// `thesis`, `default`, and `default` with the thesis' solver and budget (L-BFGS 30 / 60 / 60
/// iterations where `default` has Levenberg–Marquardt's 10 / 20 / 20 steps).
fn configs() -> [(&'static str, Config); 3] {
    let thesis = Config::thesis();
    let mut lbfgs = Config::default_config();
    lbfgs.refine.solver = thesis.refine.solver;
    lbfgs.refine.rigid = thesis.refine.rigid;
    lbfgs.refine.coarse = thesis.refine.coarse;
    lbfgs.refine.fine = thesis.refine.fine;
    [
        ("thesis", thesis),
        ("default", Config::default_config()),
        ("default-lbfgs", lbfgs),
    ]
}

fn bench_mask(c: &mut Criterion) {
    let ep = episode();
    let reconstructor = Reconstructor::new(ep.camera.clone(), Config::default_config());
    let view0 = reconstructor.prepare(0, &ep.frames[0]).expect("prepare");
    let mask = &view0.mask;
    assert_eq!((mask.width(), mask.height()), (640, 480));

    let mut group = c.benchmark_group("mask");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    group.bench_function("edt_to_foreground", |bch| {
        bch.iter(|| distance_to_foreground(black_box(mask)).expect("non-empty"));
    });
    group.bench_function("edt_to_skeleton", |bch| {
        bch.iter(|| distance_to_foreground(black_box(&view0.skeleton)).expect("non-empty"));
    });
    group.bench_function("edt_to_background", |bch| {
        bch.iter(|| distance_to_background(black_box(mask)));
    });
    group.bench_function("zhang_suen", |bch| {
        bch.iter(|| zhang_suen(black_box(mask)));
    });
    group.bench_function("prepare", |bch| {
        bch.iter(|| {
            reconstructor
                .prepare(0, black_box(&ep.frames[0]))
                .expect("prepare")
        });
    });
    group.finish();
}

fn bench_refine_cycle(c: &mut Criterion) {
    let ep = episode();
    let mut group = c.benchmark_group("refine_cycle");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    for (name, config) in configs() {
        let reconstructor = Reconstructor::new(ep.camera.clone(), config);
        let mut views: Vec<PreparedView> = ep
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| reconstructor.prepare(i, f).expect("prepare"))
            .collect();
        assert_eq!(views.len(), 6);
        let init = reconstructor
            .initialise(&views[0], &views[1], &ep.depth)
            .expect("initialise");
        // The cycles with views ..=2, ..=3, ..=4 give the spline the six-view cycle starts from.
        let mut spline = init.spline;
        for i in 2..5 {
            spline = reconstructor.refine(&spline, &mut views[..=i]).0;
        }
        group.bench_function(name, |bch| {
            bch.iter(|| reconstructor.refine(black_box(&spline), black_box(&mut views[..6])));
        });
    }
    group.finish();
}

fn bench_reconstruct(c: &mut Criterion) {
    let ep = episode();
    let clock = MonotonicClock::new();
    let mut group = c.benchmark_group("reconstruct");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(13));
    for (name, config) in configs() {
        group.bench_function(name, |bch| {
            bch.iter(|| {
                reconstruct(
                    ep.camera.clone(),
                    black_box(&ep.frames),
                    black_box(&ep.depth),
                    config.clone(),
                    &clock,
                )
                .expect("reconstruct")
            });
        });
    }
    group.finish();
}

/// A 0.5 mm resampling of the reconstructed spline (`default`): exact (one Newton solve per
/// point, each step an adaptive Gauss–Legendre integral) and from the table of panels that the
/// quality gate's bend radius uses.
fn bench_arc_resample(c: &mut Criterion) {
    let ep = episode();
    let clock = MonotonicClock::new();
    let spline = reconstruct(
        ep.camera.clone(),
        &ep.frames,
        &ep.depth,
        Config::default_config(),
        &clock,
    )
    .expect("reconstruct")
    .spline;
    let step = dlo_core::quality::BEND_STEP_M;
    let mut group = c.benchmark_group("arc_resample");
    group.bench_function("bend_step", |bch| {
        bch.iter(|| black_box(&spline).resample_by_arc_length(step));
    });
    group.bench_function("bend_step_tabulated", |bch| {
        bch.iter(|| black_box(&spline).resample_by_arc_length_tabulated(step));
    });
    group.finish();
}

criterion_group!(
    benches,
    bench_mask,
    bench_refine_cycle,
    bench_reconstruct,
    bench_arc_resample
);
criterion_main!(benches);
