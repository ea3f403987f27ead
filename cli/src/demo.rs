//! `dlograsp demo`: the main job until the closed-loop simulator lands. Synthesises scenes with
//! known ground truth — exact, and with perception and pose errors — reconstructs each with
//! `thesis` and `default`, evaluates both against the truth and prints them side by side, with the
//! thesis' real-robot figures beside them.

use std::path::Path;

use dlo_core::config::Config;
use dlo_core::metrics::{quantile, Metrics};
use hsr_sim::{write_synthetic_capture, NoiseSpec, SynthOptions};

use crate::evaluate;
use crate::reconstruct;

/// One scene's outcome under one configuration.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// Scene seed.
    pub seed: u64,
    /// `clean` or `noisy`.
    pub condition: &'static str,
    /// Configuration name.
    pub config: String,
    /// Metrics, or the error that stopped the reconstruction.
    pub result: Result<Metrics, String>,
    /// Compute time (ms).
    pub compute_ms: f64,
}

/// Reconstructs and evaluates `scenes` synthetic scenes with both configurations.
pub fn evaluate_scenes(out: &Path, scenes: u64) -> anyhow::Result<Vec<Outcome>> {
    let mut outcomes = Vec::new();
    for (condition, noise) in [("clean", None), ("noisy", Some(NoiseSpec::moderate()))] {
        for seed in 1..=scenes {
            let dir = out.join(format!("{condition}-{seed:02}"));
            let capture = dir.join("capture");
            write_synthetic_capture(
                &capture,
                &SynthOptions {
                    seed,
                    noise,
                    ..SynthOptions::default()
                },
            )?;
            for config in [Config::thesis(), Config::default_config()] {
                let name = config.name.clone();
                let spline = dir.join(format!("{name}.json"));
                let report = dir.join(format!("report-{name}"));
                let (result, compute_ms) =
                    match reconstruct::run(&capture, &spline, config, Some(&report)) {
                        Ok(summary) => (
                            evaluate::run(&spline, &capture.join("reference.json"))
                                .map_err(|e| format!("{e:#}")),
                            summary.compute_ms,
                        ),
                        Err(e) => (Err(format!("{e:#}")), 0.0),
                    };
                outcomes.push(Outcome {
                    seed,
                    condition,
                    config: name,
                    result,
                    compute_ms,
                });
            }
        }
    }
    Ok(outcomes)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

/// The side-by-side table of `outcomes` (markdown).
pub fn table(outcomes: &[Outcome]) -> String {
    let mut s = String::from(
        "| scene | masks and poses | config | median error (mm) | Q75 (mm) | coverage (%) | length ratio | grasp |z| (mm) | grasp norm (mm) | ms |\n\
         |---|---|---|---|---|---|---|---|---|---|\n",
    );
    for o in outcomes {
        match &o.result {
            Ok(m) => {
                let g = m
                    .grasp
                    .map_or((f64::NAN, f64::NAN), |g| (g.vector.z.abs(), g.norm));
                s += &format!(
                    "| {} | {} | {} | {:.2} | {:.2} | {:.1} | {:.3} | {:.2} | {:.2} | {:.1} |\n",
                    o.seed,
                    o.condition,
                    o.config,
                    m.error.median * 1e3,
                    m.error.q75 * 1e3,
                    m.coverage * 100.0,
                    m.length_ratio,
                    g.0 * 1e3,
                    g.1 * 1e3,
                    o.compute_ms
                );
            }
            Err(e) => {
                s += &format!(
                    "| {} | {} | failed: {} | | | | | | |\n",
                    o.seed, o.config, e
                )
            }
        }
    }
    s += "\n| masks and poses | config | scenes ok | median of median errors (mm) | median coverage (%) | median length ratio | median grasp |z| (mm) | median ms |\n|---|---|---|---|---|---|---|---|\n";
    for condition in ["clean", "noisy"] {
        for name in ["thesis", "default"] {
            let group: Vec<&Outcome> = outcomes
                .iter()
                .filter(|o| o.config == name && o.condition == condition)
                .collect();
            let ok: Vec<&Metrics> = group
                .iter()
                .filter_map(|o| o.result.as_ref().ok())
                .collect();
            s += &format!(
                "| {} | {} | {}/{} | {:.2} | {:.1} | {:.3} | {:.2} | {:.1} |\n",
                condition,
                name,
                ok.len(),
                group.len(),
                median(ok.iter().map(|m| m.error.median * 1e3).collect()),
                median(ok.iter().map(|m| m.coverage * 100.0).collect()),
                median(ok.iter().map(|m| m.length_ratio).collect()),
                median(
                    ok.iter()
                        .filter_map(|m| m.grasp.map(|g| g.vector.z.abs() * 1e3))
                        .collect()
                ),
                median(
                    group
                        .iter()
                        .filter(|o| o.result.is_ok())
                        .map(|o| o.compute_ms)
                        .collect()
                ),
            );
        }
    }
    s += "\n`noisy`: ragged mask boundaries, one gap and one false-positive blob per view, reported \
          poses off by 1 mm / 0.1° (σ) from frame 1 on (`hsr_sim::NoiseSpec::moderate`).\n";
    s += "\nThe thesis on the real robot (42 trials): median reconstruction error 15–22 mm, \
          grasp-point z error median ≈ 16 mm, grasp success 64 %.\n";
    s
}

/// Runs the demo and prints the table; also writes it to `OUT/summary.md`.
pub fn run(out: &Path, scenes: u64) -> anyhow::Result<()> {
    std::fs::create_dir_all(out)?;
    let outcomes = evaluate_scenes(out, scenes)?;
    let t = table(&outcomes);
    dlo_capture::write_atomic(&out.join("summary.md"), t.as_bytes())?;
    print!("{t}");
    println!("\n(reports, splines and captures under {})", out.display());
    Ok(())
}
