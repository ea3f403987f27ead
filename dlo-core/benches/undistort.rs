//! Criterion benchmarks of the undistortion map (issue 14): its build, which `reconstruct` pays
//! once per process before the first frame (the `undistort_map` stage), and the per-frame mask
//! remap, on the simulator's 640 × 480 capture camera (the `camera.json` that
//! `dlograsp simulate` writes: f = 460 px, principal point (321.5, 238.5), the brief's
//! wide-angle lens with k3).
//!
//! - `undistort_map/new`: `UndistortMap::new`;
//! - `undistort_map/remap_mask_*`: `remap_mask` of an empty mask, of a cable-sized band
//!   (200 × 40 px in the middle) and of a full mask.
//!
//! Each is measured twice: in wall time (`undistort_map`) and in the benchmark thread's CPU
//! time (`undistort_map_cpu`, `CLOCK_THREAD_CPUTIME_ID`). The development machine is two cores
//! shared with other builds, where the wall time of the same binary varies by a third between
//! runs with the load; the CPU time does not count the time the thread waits for a core, so it
//! is the figure that compares two binaries there (it still sees the caches shared with the
//! other load).
//!
//! Run with `cargo bench -p dlo-core --bench undistort`.

// A benchmark's setup failing is a defect of the benchmark; panicking with a message is the
// right report, so the workspace's unwrap/expect lints do not apply here.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use dlo_core::camera::{Camera, Distortion};
use dlo_core::grid::{Grid, Mask};
use dlo_core::undistort::UndistortMap;

/// The simulator's capture camera.
fn camera() -> Camera {
    let d = Distortion::from_array([-0.28, 0.08, 0.0004, -0.0003, -0.01]);
    Camera::new(640, 480, 460.0, 460.0, 321.5, 238.5, d).expect("camera")
}

/// The CPU time of the calling thread, reported like a wall time (a `Duration`).
struct ThreadCpuTime(WallTime);

fn thread_cpu_now() -> Duration {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec; the clock id is a constant the kernel knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(t.tv_sec as u64, t.tv_nsec as u32)
}

impl Measurement for ThreadCpuTime {
    type Intermediate = Duration;
    type Value = Duration;

    fn start(&self) -> Duration {
        thread_cpu_now()
    }
    fn end(&self, start: Duration) -> Duration {
        thread_cpu_now().saturating_sub(start)
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, value: &Duration) -> f64 {
        value.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        // nanoseconds, as the wall time's
        self.0.formatter()
    }
}

fn benches<M: Measurement>(group: &mut BenchmarkGroup<'_, M>) {
    let cam = camera();
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    group.bench_function("new", |bch| {
        bch.iter(|| UndistortMap::new(black_box(&cam)));
    });
    let map = UndistortMap::new(&cam);
    let band: Mask = Grid::from_fn(640, 480, |u, v| {
        (220..420).contains(&u) && (220..260).contains(&v)
    });
    for (name, mask) in [
        ("remap_mask_empty", Mask::filled(640, 480, false)),
        ("remap_mask_band", band),
        ("remap_mask_full", Mask::filled(640, 480, true)),
    ] {
        group.bench_function(name, |bch| {
            bch.iter(|| map.remap_mask(black_box(&mask)).expect("same size"));
        });
    }
}

fn bench_wall(c: &mut Criterion) {
    let mut group = c.benchmark_group("undistort_map");
    benches(&mut group);
    group.finish();
}

fn bench_cpu(c: &mut Criterion<ThreadCpuTime>) {
    let mut group = c.benchmark_group("undistort_map_cpu");
    benches(&mut group);
    group.finish();
}

criterion_group!(wall, bench_wall);
criterion_group! {
    name = cpu;
    config = Criterion::default().with_measurement(ThreadCpuTime(WallTime));
    targets = bench_cpu
}
criterion_main!(wall, cpu);
