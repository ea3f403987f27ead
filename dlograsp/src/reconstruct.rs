//! `dlograsp reconstruct CAPTURE --out spline.json [--config ..] [--report DIR]`; the spline
//! file carries the quality gate's verdict, and a refused estimate exits 3 ([`crate::Rejected`]).

use std::path::Path;

use anyhow::Context;
use dlo_capture::{load_capture, SplineFile};
use dlo_core::clock::Clock;
use dlo_core::clock::MonotonicClock;
use dlo_core::config::Config;
use dlo_core::estimator::ViewUse;
use dlo_core::pipeline::{reconstruct, Reconstruction};
use serde_json::json;

/// What a reconstruction produced, for the command's one-line answer.
#[derive(Debug, Clone)]
pub struct Summary {
    /// Configuration name.
    pub config: String,
    /// The output file.
    pub out: std::path::PathBuf,
    /// Spline length (m).
    pub length_m: f64,
    /// Cycles run.
    pub cycles: usize,
    /// Mean projection distance after the last cycle (px).
    pub chamfer_px: f64,
    /// Time of the whole reconstruction, decoding excluded (ms).
    pub compute_ms: f64,
    /// The result.
    pub reconstruction: Reconstruction,
}

impl Summary {
    /// `wrote spline.json: config default, 4 cycles, length 0.792 m, chamfer 0.41 px, 23.1 ms`.
    pub fn one_line(&self) -> String {
        format!(
            "wrote {}: config {}, {} cycles, length {:.3} m, final chamfer {:.2} px, {:.1} ms",
            self.out.display(),
            self.config,
            self.cycles,
            self.length_m,
            self.chamfer_px,
            self.compute_ms
        )
    }
}

/// The diagnostics recorded in the spline file.
pub fn diagnostics(r: &Reconstruction, config: &Config) -> serde_json::Value {
    json!({
        "config": config.name,
        "depth_affine": {
            "kind": format!("{:?}", r.init.affine.affine.kind).to_lowercase(),
            "alpha": r.init.affine.affine.alpha,
            "beta": r.init.affine.affine.beta,
            "chamfer_px": r.init.affine.chamfer_px,
            "points": r.init.affine.points,
        },
        "initial": {
            "branch_px": r.init.branch.len(),
            "points": r.init.points.len(),
            "fit_residual_ss_m2": r.init.fit_residual_ss,
            "length_m": r.init.spline.arc_length(),
        },
        "views": r.records.iter().map(|v| match &v.used {
            ViewUse::Skipped { stage, reason } => json!({
                "frame": v.frame, "use": v.used.name(), "stage": stage, "reason": reason.to_string(),
            }),
            ViewUse::Dropped { residual_px, at_frame } => json!({
                "frame": v.frame, "use": v.used.name(), "residual_px": residual_px,
                "dropped_at_frame": at_frame,
            }),
            used => json!({"frame": v.frame, "use": used.name()}),
        }).collect::<Vec<_>>(),
        "cycles": r.cycles.iter().map(|c| json!({
            "frame": c.frame,
            "chamfer_before_px": c.refine.chamfer_before_px,
            "chamfer_after_px": c.refine.chamfer_after_px,
            "length_m": c.spline.arc_length(),
            "stages": c.refine.stages.iter().map(|s| json!({
                "stage": s.stage, "samples": s.samples, "iterations": s.iterations,
                "evaluations": s.evaluations, "cost_start": s.cost_start, "cost_end": s.cost_end,
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "quality": {
            "accepted": r.quality.accepted,
            "reasons": r.quality.reasons,
            "parallax_deg": r.quality.parallax_deg,
            "length_m": r.quality.length_m,
            "min_bend_radius_m": r.quality.min_bend_radius_m,
            "grasp_bend_radius_m": r.quality.grasp_bend_radius_m,
            "depth_finite_on_dlo_px": r.quality.depth_on_dlo.map(|d| d.0),
            "dlo_px_of_depth_view": r.quality.depth_on_dlo.map(|d| d.1),
            // Infinite (unobservable) is written as null.
            "grasp_sigma_m": {
                "lateral": r.quality.grasp_sigma_m[0],
                "vertical": r.quality.grasp_sigma_m[1],
            },
            "views": r.quality.views.iter().map(|v| json!({
                "frame": v.frame,
                "used": v.dropped_at.is_none(),
                "dropped_at_frame": v.dropped_at,
                "residual_px": v.residual_px,
                "residual_all_px": v.residual_all_px,
                "width_px": v.width_px,
            })).collect::<Vec<_>>(),
        },
        "timings_ms": r.timings.iter().map(|t| json!({"stage": t.stage, "ms": t.ns as f64 / 1e6})).collect::<Vec<_>>(),
    })
}

/// Reads the capture, reconstructs, writes the spline file (and the report).
pub fn run(
    capture_dir: &Path,
    out: &Path,
    config: Config,
    report: Option<&Path>,
) -> anyhow::Result<Summary> {
    let capture = load_capture(capture_dir)?;
    let frames = capture.load_frames()?;
    let depth = capture.load_depth()?;
    let clock = MonotonicClock::new();
    let start = clock.now_ns();
    let reconstruction = reconstruct(
        capture.camera.clone(),
        &frames,
        &depth,
        config.clone(),
        &clock,
    )
    .with_context(|| format!("{}", capture_dir.display()))?;
    let compute_ms = clock.now_ns().saturating_sub(start) as f64 / 1e6;
    // A refused estimate carries no grasp: nothing may be grasped from it.
    let file = SplineFile::new(
        &reconstruction.spline,
        reconstruction
            .quality
            .accepted
            .then_some(&reconstruction.grasp),
        diagnostics(&reconstruction, &config),
    );
    file.write(out)?;
    if let Some(dir) = report {
        crate::report::write(dir, &reconstruction, &config, compute_ms)?;
    }
    let chamfer_px = reconstruction
        .cycles
        .last()
        .map_or(reconstruction.init.affine.chamfer_px, |c| {
            c.refine.chamfer_after_px
        });
    Ok(Summary {
        config: config.name.clone(),
        out: out.to_path_buf(),
        length_m: reconstruction.spline.arc_length(),
        cycles: reconstruction.cycles.len(),
        chamfer_px,
        compute_ms,
        reconstruction,
    })
}
