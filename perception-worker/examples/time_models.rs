//! Times the ONNX perception on the models of a manifest: loads them with
//! `OnnxPerception::load` (which warms each model up once), runs `perceive_rgb` with depth `N`
//! times on a 640 × 480 test image (a bright bar on a textured background), and prints each
//! model's median pre-processing, inference and post-processing times from
//! `last_report().times`, then the process's median CPU time per frame (all threads: on a
//! machine shared with other work the wall times above include waiting for a core).
//!
//! ```text
//! cargo run --release -p perception-worker --example time_models -- MANIFEST [N] [PROMPT]
//! ```
//!
//! `N` defaults to 10, `PROMPT` to "white bent string.". The SAM 2 models run only on frames
//! where the detector finds the prompt; with random weights it may find nothing, which is
//! reported (their rows then read "did not run").

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use perception_worker::onnx::{FrameTimes, Manifest, OnnxPerception, StageTimes};

const W: usize = 640;
const H: usize = 480;

/// A 640 × 480 RGB8 image: a bright bar (columns 200–420, rows 100–160) on a gradient.
fn image() -> Vec<u8> {
    let mut rgb = Vec::with_capacity(W * H * 3);
    for v in 0..H {
        for u in 0..W {
            if (200..420).contains(&u) && (100..160).contains(&v) {
                rgb.extend([240u8, 240, 240]);
            } else {
                let px = [u / 4 + 20, v / 3 + 10, (u + v) % 97];
                rgb.extend(px.map(|c| u8::try_from(c).unwrap_or(u8::MAX)));
            }
        }
    }
    rgb
}

/// The CPU time the process has used so far, all threads.
fn process_cpu() -> Duration {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid, writable timespec; the clock id is a constant Linux defines.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut t) };
    if rc != 0 {
        return Duration::ZERO;
    }
    Duration::new(
        u64::try_from(t.tv_sec).unwrap_or(0),
        u32::try_from(t.tv_nsec).unwrap_or(0),
    )
}

fn median(mut v: Vec<Duration>) -> Option<Duration> {
    v.sort_unstable();
    v.get(v.len() / 2).copied()
}

fn ms(d: Option<Duration>) -> String {
    d.map_or_else(|| "-".into(), |d| format!("{:.2}", d.as_secs_f64() * 1e3))
}

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1);
    let usage = "usage: time_models MANIFEST [N] [PROMPT]";
    let manifest_path = PathBuf::from(args.next().ok_or(usage)?);
    let n: usize = match args.next() {
        Some(s) => s
            .parse()
            .map_err(|_| format!("N must be a positive count, not {s:?} ({usage})"))?,
        None => 10,
    };
    if n == 0 {
        return Err(format!("N must be at least 1 ({usage})"));
    }
    let prompt = args.next().unwrap_or_else(|| "white bent string.".into());
    let manifest = Manifest::read(&manifest_path).map_err(|e| e.to_string())?;
    let t = std::time::Instant::now();
    let mut perception =
        OnnxPerception::load(&manifest, &prompt, (W, H)).map_err(|e| e.to_string())?;
    println!(
        "loaded and warmed up in {:.2} s ({} intra-op threads, providers {:?})",
        t.elapsed().as_secs_f64(),
        manifest.runtime.intra_threads,
        manifest
            .runtime
            .execution_providers
            .iter()
            .map(|p| p.name())
            .collect::<Vec<_>>()
    );
    let rgb = image();
    let mut frames: Vec<FrameTimes> = Vec::with_capacity(n);
    let mut cpu: Vec<Duration> = Vec::with_capacity(n);
    let mut detected = 0;
    for _ in 0..n {
        let c0 = process_cpu();
        let perceived = perception
            .perceive_rgb(&rgb, W, H, true, None)
            .map_err(|e| e.to_string())?;
        cpu.push(process_cpu().saturating_sub(c0));
        detected += usize::from(perceived.detected);
        let report = perception
            .last_report()
            .ok_or("perceive_rgb left no report")?;
        frames.push(report.times);
    }
    println!("{n} frames of {W} x {H}, the prompt detected in {detected}");
    println!(
        "{:<14} {:>5} {:>10} {:>10} {:>10}",
        "model", "runs", "pre ms", "infer ms", "post ms"
    );
    for (i, name) in ["depth", "detector", "sam2_encoder", "sam2_decoder"]
        .into_iter()
        .enumerate()
    {
        let ran: Vec<StageTimes> = frames
            .iter()
            .map(|f| f.by_model()[i].1)
            .filter(|s| s.runs > 0)
            .collect();
        if ran.is_empty() {
            println!("{name:<14} {:>5} did not run", 0);
            continue;
        }
        let stage = |f: fn(&StageTimes) -> Duration| median(ran.iter().map(f).collect());
        println!(
            "{name:<14} {:>5} {:>10} {:>10} {:>10}",
            ran.len(),
            ms(stage(|s| s.pre)),
            ms(stage(|s| s.infer)),
            ms(stage(|s| s.post))
        );
    }
    println!(
        "process CPU time per frame (all threads): median {} ms",
        ms(median(cpu))
    );
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("time_models: {e}");
            ExitCode::FAILURE
        }
    }
}
