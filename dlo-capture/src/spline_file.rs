//! The spline JSON of a reconstruction (docs/formats.md, "The spline JSON").

use std::path::Path;

use dlo_core::bspline::{BSpline, SplineError, DEGREE};
use dlo_core::grasp::Grasp;
use dlo_core::pose::{Palm, Pose, World};
use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::folder::{json_bytes, pose_from_json, pose_to_json};
use crate::json::PoseJson;
use crate::{write_atomic, CaptureError};

/// The spline file version this program reads and writes.
pub const SPLINE_VERSION: u64 = 1;

/// The grasp of a spline file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GraspRecord {
    /// Grasp point on the centreline (m).
    pub position: [f64; 3],
    /// Wrist yaw (rad).
    pub yaw_rad: f64,
    /// The commanded `hand_palm_link` pose.
    world_from_palm: PoseJson,
}

impl GraspRecord {
    /// From a planned grasp.
    pub fn from_grasp(g: &Grasp) -> Self {
        Self {
            position: [g.position.x, g.position.y, g.position.z],
            yaw_rad: g.yaw_rad,
            world_from_palm: pose_to_json(&g.world_from_palm),
        }
    }
}

/// A spline file: the B-spline, optionally its grasp, and free-form diagnostics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplineFile {
    /// Format version (1).
    pub version: u64,
    /// Frame of the coordinates (`map`).
    pub frame: String,
    /// Spline degree (3).
    pub degree: usize,
    /// Full clamped knot vector.
    pub knots: Vec<f64>,
    /// Control points (m).
    pub control_points: Vec<[f64; 3]>,
    /// The grasp, if planned.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grasp: Option<GraspRecord>,
    /// Anything else the writer wants to record.
    #[serde(default)]
    pub diagnostics: serde_json::Value,
}

impl SplineFile {
    /// A file for `spline` (and its grasp), in frame `map`.
    pub fn new(spline: &BSpline, grasp: Option<&Grasp>, diagnostics: serde_json::Value) -> Self {
        Self {
            version: SPLINE_VERSION,
            frame: "map".into(),
            degree: DEGREE,
            knots: spline.knots().to_vec(),
            control_points: spline
                .control_points()
                .iter()
                .map(|p| [p.x, p.y, p.z])
                .collect(),
            grasp: grasp.map(GraspRecord::from_grasp),
            diagnostics,
        }
    }

    /// Reads and validates a spline file.
    pub fn read(path: &Path) -> Result<Self, CaptureError> {
        let text = std::fs::read_to_string(path).map_err(|e| CaptureError::io(path, e))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| CaptureError::Json {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?;
        match value.get("version").and_then(serde_json::Value::as_u64) {
            Some(SPLINE_VERSION) => {}
            Some(found) => {
                return Err(CaptureError::Version {
                    path: path.to_path_buf(),
                    found,
                    supported: SPLINE_VERSION,
                })
            }
            None => {
                return Err(CaptureError::field(
                    path,
                    "version",
                    "missing or not a whole number",
                ))
            }
        }
        let file: SplineFile = serde_json::from_value(value).map_err(|e| CaptureError::Json {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if file.degree != DEGREE {
            return Err(CaptureError::field(
                path,
                "degree",
                format!("is {}, only cubic (3) splines are supported", file.degree),
            ));
        }
        file.spline_at(path)?;
        if let Some(g) = &file.grasp {
            if g.position.iter().any(|v| !v.is_finite()) {
                return Err(CaptureError::field(
                    path,
                    "grasp.position",
                    "must be finite",
                ));
            }
            pose_from_json::<World, Palm>(path, "grasp.world_from_palm", &g.world_from_palm)?;
        }
        Ok(file)
    }

    fn spline_at(&self, path: &Path) -> Result<BSpline, CaptureError> {
        let ctrl = self
            .control_points
            .iter()
            .map(|c| Point3::new(c[0], c[1], c[2]))
            .collect();
        BSpline::new(self.knots.clone(), ctrl).map_err(|e| {
            let field = match e {
                SplineError::TooFewControlPoints { .. } => "control_points",
                SplineError::NonFinite { what } => what,
                _ => "knots",
            };
            CaptureError::field(path, field, e.to_string())
        })
    }

    /// The B-spline (validated by [`SplineFile::read`]).
    pub fn spline(&self) -> Result<BSpline, CaptureError> {
        self.spline_at(Path::new("<spline>"))
    }

    /// The grasp point, if any.
    pub fn grasp_point(&self) -> Option<Point3<f64>> {
        self.grasp
            .as_ref()
            .map(|g| Point3::new(g.position[0], g.position[1], g.position[2]))
    }

    /// The grasp's palm pose, if any.
    pub fn world_from_palm(&self) -> Option<Pose<World, Palm>> {
        self.grasp.as_ref().and_then(|g| {
            Pose::from_translation_xyzw(
                g.world_from_palm.translation,
                g.world_from_palm.rotation_xyzw,
            )
            .ok()
        })
    }

    /// Writes the file atomically.
    pub fn write(&self, path: &Path) -> Result<(), CaptureError> {
        write_atomic(path, &json_bytes(self))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> BSpline {
        BSpline::clamped_uniform(
            (0..6)
                .map(|i| Point3::new(i as f64 * 0.1, (i as f64).sin() * 0.05, 0.46))
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.json");
        let s = sample();
        SplineFile::new(&s, None, serde_json::json!({"note": 1}))
            .write(&p)
            .unwrap();
        let back = SplineFile::read(&p).unwrap();
        assert_eq!(back.spline().unwrap(), s);
        assert_eq!(back.knots.len(), back.control_points.len() + DEGREE + 1);
    }

    #[test]
    fn bad_files_name_the_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.json");
        let mut f = SplineFile::new(&sample(), None, serde_json::Value::Null);
        f.version = 2;
        f.write(&p).unwrap();
        let e = SplineFile::read(&p).unwrap_err().to_string();
        assert!(e.contains("s.json") && e.contains("version"), "{e}");
        let mut f = SplineFile::new(&sample(), None, serde_json::Value::Null);
        f.knots.pop();
        f.write(&p).unwrap();
        let e = SplineFile::read(&p).unwrap_err().to_string();
        assert!(e.contains("knots"), "{e}");
        let mut f = SplineFile::new(&sample(), None, serde_json::Value::Null);
        f.control_points[2][1] = f64::NAN;
        // NaN is not JSON: serde writes null, which must fail to parse as a number.
        f.write(&p).unwrap();
        let e = SplineFile::read(&p).unwrap_err().to_string();
        assert!(e.contains("s.json"), "{e}");
    }
}
