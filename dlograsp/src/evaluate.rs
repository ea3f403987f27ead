//! `dlograsp evaluate spline.json reference.json [--json]`.

use std::path::Path;

use dlo_capture::SplineFile;
use dlo_core::metrics::{evaluate, Metrics};
use serde_json::json;

/// Reads both files and computes the metrics of the thesis (5.5) plus coverage and length ratio.
pub fn run(spline: &Path, reference: &Path) -> anyhow::Result<Metrics> {
    let estimate = SplineFile::read(spline)?;
    let reference = SplineFile::read(reference)?;
    Ok(evaluate(
        &estimate.spline()?,
        &reference.spline()?,
        estimate.grasp_point(),
    ))
}

/// The metrics as JSON (lengths in m).
pub fn metrics_json(m: &Metrics) -> serde_json::Value {
    let e = &m.error;
    json!({
        "error_m": {"min": e.min, "q25": e.q25, "median": e.median, "q75": e.q75, "max": e.max, "mean": e.mean},
        "coverage": m.coverage,
        "length_ratio": m.length_ratio,
        "estimate_length_m": m.estimate_length_m,
        "reference_length_m": m.reference_length_m,
        "grasp_error_m": m.grasp.map(|g| json!({"x": g.vector.x, "y": g.vector.y, "z": g.vector.z, "norm": g.norm})),
    })
}

/// The metrics as a small table (mm).
pub fn metrics_table(m: &Metrics) -> String {
    let e = &m.error;
    let mm = |v: f64| v * 1000.0;
    let mut s = format!(
        "reconstruction error (mm): min {:.2}  q25 {:.2}  median {:.2}  q75 {:.2}  max {:.2}\n\
         coverage (5 mm): {:.1} %   length ratio: {:.3} ({:.1} / {:.1} mm)\n",
        mm(e.min),
        mm(e.q25),
        mm(e.median),
        mm(e.q75),
        mm(e.max),
        m.coverage * 100.0,
        m.length_ratio,
        mm(m.estimate_length_m),
        mm(m.reference_length_m)
    );
    if let Some(g) = m.grasp {
        s += &format!(
            "grasp-point error (mm): x {:+.2}  y {:+.2}  z {:+.2}  norm {:.2}\n",
            mm(g.vector.x),
            mm(g.vector.y),
            mm(g.vector.z),
            mm(g.norm)
        );
    }
    s
}
