//! The `carve` command: the ground-truth reference spline of a capture folder (thesis 5.4).
//!
//! Every frame of the capture (its mask and pose) carves the thesis' table volume
//! ([`CarveParams::for_table`] with the default table: centre (0.6, 0.0) m, side 0.55 m, top at
//! 0.45 m); a reference B-spline is fitted to the carved voxels ([`fit_reference`], default
//! [`ReferenceParams`]; fewer control points when the carved volume is too short for 40),
//! optionally ordered by guide points, and written as a spline file
//! (docs/formats.md, "The spline JSON") whose diagnostics say where it came from.
//!
//! Guide file: `{"points": [[x, y, z], ...]}`, world frame (`map`), metres, in order along the
//! DLO; the spline's ends are pulled onto the first and last point.

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use dlo_capture::{load_capture, SplineFile};
use nalgebra::Point3;

use dlo_core::carve::{
    carve, fit_reference, CarveError, CarveParams, CarveView, ReferenceParams,
    POINTS_PER_CONTROL_POINT,
};

/// Centre (x, y) of the thesis' table top in `map` (m).
pub const TABLE_CENTRE_XY: (f64, f64) = (0.6, 0.0);
/// Side of the thesis' (Ikea Lack) table top (m).
pub const TABLE_SIDE_M: f64 = 0.55;
/// Height of the thesis' table top (m).
pub const TABLE_TOP_Z: f64 = 0.45;

/// Reads a guide file `{"points": [[x, y, z], ...]}` (at least 2 points); errors name the file
/// and the field.
pub fn read_guide(path: &Path) -> Result<Vec<Point3<f64>>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read the guide file", path.display()))?;
    let value: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: not valid JSON", path.display()))?;
    let field = |name: &str, reason: &str| anyhow!("{}: field `{name}`: {reason}", path.display());
    let points = value
        .get("points")
        .ok_or_else(|| {
            field(
                "points",
                "is missing; expected {\"points\": [[x, y, z], ...]}",
            )
        })?
        .as_array()
        .ok_or_else(|| field("points", "is not an array of [x, y, z] points"))?;
    if points.len() < 2 {
        return Err(field(
            "points",
            "needs at least 2 points (the DLO's ends, in order)",
        ));
    }
    points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let xyz: Option<Vec<f64>> = p
                .as_array()
                .filter(|a| a.len() == 3)
                .and_then(|a| a.iter().map(serde_json::Value::as_f64).collect());
            match xyz.as_deref() {
                Some([x, y, z]) => Ok(Point3::new(*x, *y, *z)),
                _ => Err(field(
                    &format!("points[{i}]"),
                    "is not [x, y, z] (three numbers, metres, frame map)",
                )),
            }
        })
        .collect()
}

/// Carves all frames of the capture in `capture_dir`, fits the reference spline (ordered by the
/// guide file's points when given) and writes it as a spline file to `out`. `voxel_m` overrides
/// the 2 mm voxel. Returns a one-line summary.
pub fn run(
    capture_dir: &Path,
    out: &Path,
    voxel_m: Option<f64>,
    guide: Option<&Path>,
) -> Result<String> {
    let capture = load_capture(capture_dir)?;
    let frames = capture.load_frames()?;
    let guide_points = guide.map(read_guide).transpose()?;
    let mut params = CarveParams::for_table(TABLE_CENTRE_XY, TABLE_SIDE_M, TABLE_TOP_Z);
    if let Some(v) = voxel_m {
        params.voxel_m = v;
    }
    let views: Vec<CarveView<'_>> = frames
        .iter()
        .map(|f| CarveView {
            camera: &capture.camera,
            mask: &f.mask,
            world_from_camera: f.world_from_camera,
        })
        .collect();
    let frames_json = capture_dir.join("frames.json");
    let carved = carve(&views, &params).with_context(|| {
        format!(
            "{}: carving the {} frames",
            frames_json.display(),
            views.len()
        )
    })?;
    let context = || match guide {
        Some(g) => format!(
            "fitting the reference to the carved volume, ordered by {}",
            g.display()
        ),
        None => "fitting the reference to the carved volume".to_string(),
    };
    let mut reference = ReferenceParams::default();
    let fit = match fit_reference(&carved, guide_points.as_deref(), &reference) {
        // A short carved DLO: as many control points as its slices support.
        Err(CarveError::TooFewPoints { got, .. }) if got / POINTS_PER_CONTROL_POINT >= 4 => {
            reference.fit.n_control_points = got / POINTS_PER_CONTROL_POINT;
            fit_reference(&carved, guide_points.as_deref(), &reference)
        }
        other => other,
    }
    .with_context(context)?;
    let b = params.bounds;
    let diagnostics = serde_json::json!({
        "source": "carve",
        "capture": capture_dir.display().to_string(),
        "views": views.len(),
        "voxels": carved.voxels.len(),
        "voxel_m": carved.voxel_m,
        "min_views": params.min_views,
        "bounds": {
            "min": [b.min.x, b.min.y, b.min.z],
            "max": [b.max.x, b.max.y, b.max.z],
        },
        "removed_by_view": carved.stats.removed_by_view,
        "sample_m": reference.sample_m,
        "control_points": reference.fit.n_control_points,
        "guide": guide.map(|g| g.display().to_string()),
        "guide_points": guide_points.as_ref().map(Vec::len),
        "path_length_m": fit.path_length_m,
        "used_fraction": fit.used_fraction,
        "off_path_fraction": fit.off_path_fraction,
    });
    SplineFile::new(&fit.spline, None, diagnostics).write(out)?;
    let mut summary = format!(
        "carved {} voxels of {} mm from {} views; reference {:.3} m, {} control points -> {}",
        carved.voxels.len(),
        carved.voxel_m * 1000.0,
        views.len(),
        fit.spline.arc_length(),
        fit.spline.control_points().len(),
        out.display()
    );
    if fit.off_path_fraction > 0.05 {
        let why = if guide.is_some() {
            "far from the guide: check the guide points, or add carve-only views to tighten the hull"
        } else {
            "a loop, a branch or a loose hull; give guide points or add carve-only views"
        };
        summary.push_str(&format!(
            " (warning: {:.0} % of the volume is off the ordering path: {why})",
            fit.off_path_fraction * 100.0
        ));
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlo_core::metrics::evaluate;
    use hsr_sim::{write_synthetic_capture, SynthOptions};
    use std::path::PathBuf;

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("carve-cli-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn carves_a_synthetic_capture() {
        let dir = temp_dir("capture");
        let summary = write_synthetic_capture(&dir, &SynthOptions::default()).unwrap();
        let out = dir.join("carved.json");
        let line = run(&dir, &out, Some(0.003), None).unwrap();
        assert!(
            line.contains("from 6 views") && line.contains("carved.json"),
            "{line}"
        );
        let file = SplineFile::read(&out).unwrap();
        assert_eq!(file.diagnostics["source"], "carve");
        assert_eq!(file.diagnostics["views"], 6);
        assert_eq!(file.diagnostics["voxel_m"], 0.003);
        let m = evaluate(&file.spline().unwrap(), &summary.reference, None);
        // Only the episode's six views, all from the robot's side: the hull is loose and its
        // axis millimetres off (measured: median 3.5 mm, coverage 0.76, 16 % off the path, so
        // the summary warns); with side views see the `sim` module of hsr-sim/tests/carve.rs.
        assert!(m.error.median < 0.006 && m.coverage > 0.6, "{m:?}");
        assert!(line.contains("warning"), "{line}");
        // with guide points along the true centreline (and its true ends)
        let r = &summary.reference;
        let points: Vec<[f64; 3]> = r
            .resample_n(10)
            .into_iter()
            .map(|u| r.point(u).into())
            .collect();
        let guide = dir.join("guide.json");
        std::fs::write(&guide, serde_json::json!({ "points": points }).to_string()).unwrap();
        let line = run(&dir, &out, Some(0.003), Some(&guide)).unwrap();
        assert!(line.contains("far from the guide"), "{line}");
        let file = SplineFile::read(&out).unwrap();
        assert_eq!(file.diagnostics["guide_points"], 10);
        let spline = file.spline().unwrap();
        let guided = evaluate(&spline, &summary.reference, None);
        let (a, b) = spline.domain();
        let ends = [(spline.point(a), points[0]), (spline.point(b), points[9])];
        for (p, g) in ends {
            assert!((p - Point3::from(g)).norm() < 0.002, "{p:?} {g:?}");
        }
        // the loose hull again (measured: median 3.2 mm, coverage 0.85), but the ends are pinned
        assert!(
            guided.coverage > 0.8 && guided.error.median < 0.006,
            "{guided:?}"
        );
        // guide errors name the file and field
        std::fs::write(&guide, r#"{"points": [[0.5, 0.0, 0.45], [0.6, 0.1]]}"#).unwrap();
        let e = run(&dir, &out, None, Some(&guide)).unwrap_err().to_string();
        assert!(e.contains("guide.json") && e.contains("points[1]"), "{e}");
        std::fs::write(&guide, r#"{"pts": []}"#).unwrap();
        let e = run(&dir, &out, None, Some(&guide)).unwrap_err().to_string();
        assert!(e.contains("guide.json") && e.contains("`points`"), "{e}");
        std::fs::write(&guide, r#"{"points": [[0.5, 0.0, 0.45]]}"#).unwrap();
        let e = run(&dir, &out, None, Some(&guide)).unwrap_err().to_string();
        assert!(e.contains("at least 2"), "{e}");
        std::fs::write(&guide, "{").unwrap();
        let e = format!("{:#}", run(&dir, &out, None, Some(&guide)).unwrap_err());
        assert!(e.contains("guide.json") && e.contains("JSON"), "{e}");
        let e = run(&dir, &out, None, Some(&dir.join("none.json")))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none.json"), "{e}");
        // a bad voxel names the parameter; a missing capture names the file
        let e = format!("{:#}", run(&dir, &out, Some(-1.0), None).unwrap_err());
        assert!(e.contains("frames.json") && e.contains("voxel_m"), "{e}");
        let e = run(&dir.join("missing"), &out, None, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("camera.json"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
