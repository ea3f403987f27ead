//! Evaluation metrics (thesis 5.5, plus coverage and length ratio; docs/results.md).
//!
//! Reconstruction error: the estimate sampled every 1 mm of arc length, each sample's distance to
//! the closest point of the reference; min, Q25, median, Q75, max (quantiles with linear
//! interpolation, as NumPy's default). Because that metric rewards a short estimate, coverage (the
//! fraction of the reference length within 5 mm of the estimate) and the length ratio are
//! reported too. Grasp-point error: the vector from the grasp point to the closest reference point.
//!
//! [`common_offset`] splits the error into the translation common to the whole estimate and what
//! is left after it (issue 12). A bias shared by every view's pose — the hand–eye calibration, the
//! arm's error over nearby poses, the drift before the first view — moves the whole
//! reconstruction without changing what any image sees, so no refinement from the images can
//! remove it; what is left is the error in the estimate's shape, which the views do constrain.
//! [`common_motion`] takes out a common rotation too (a yaw drift before the first view, a
//! rotation of the hand–eye calibration shared by views that look alike), leaving the error that
//! no rigid motion of the whole estimate explains.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use crate::bspline::BSpline;

/// Arc-length spacing of the error samples (m).
pub const SAMPLE_SPACING_M: f64 = 0.001;
/// A reference point within this distance of the estimate is covered (m).
pub const COVERAGE_RADIUS_M: f64 = 0.005;

/// Order statistics of a set of distances (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Minimum.
    pub min: f64,
    /// First quartile.
    pub q25: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q75: f64,
    /// Maximum.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

impl ErrorStats {
    /// Statistics of `values`; `None` when empty or any is non-finite.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let mut s = values.to_vec();
        s.sort_by(f64::total_cmp);
        Some(Self {
            min: s[0],
            q25: quantile(&s, 0.25),
            median: quantile(&s, 0.5),
            q75: quantile(&s, 0.75),
            max: s[s.len() - 1],
            mean: s.iter().sum::<f64>() / s.len() as f64,
        })
    }
}

/// Linear-interpolation quantile of sorted values (NumPy's default, `method="linear"`): the value
/// at position `q · (n − 1)`, `q` clamped to `[0, 1]`. `sorted` must be ascending and non-empty.
///
/// The quantile of the evaluation: the error statistics here and the report's box plots and
/// percentiles use it. (The depth-affine initialisation keeps its own rounding of the same
/// interpolation until the golden recording is regenerated; see `init`.)
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Grasp-point error: the vector from the grasp point to the closest reference point (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspError {
    /// Per-axis components (x, y, z).
    pub vector: Vector3<f64>,
    /// Its norm.
    pub norm: f64,
}

/// All metrics of one estimate against one reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Metrics {
    /// Distances of the estimate's 1-mm samples to the reference.
    pub error: ErrorStats,
    /// Fraction of the reference length within 5 mm of the estimate.
    pub coverage: f64,
    /// Estimate length / reference length.
    pub length_ratio: f64,
    /// Estimate length (m).
    pub estimate_length_m: f64,
    /// Reference length (m).
    pub reference_length_m: f64,
    /// Grasp-point error, when a grasp point was given.
    pub grasp: Option<GraspError>,
}

fn arc_samples(spline: &BSpline) -> Vec<Point3<f64>> {
    spline
        .resample_by_arc_length(SAMPLE_SPACING_M)
        .into_iter()
        .map(|u| spline.point(u))
        .collect()
}

/// The estimate's error with the translation common to all of it taken out: see
/// [`common_offset`].
#[derive(Debug, Clone, PartialEq)]
pub struct CommonOffset {
    /// The translation (m) that, added to the estimate, brings its samples (every 5 mm) closest to the
    /// reference in the least-squares sense (reference − estimate, like the grasp error).
    pub offset: Vector3<f64>,
    /// The metrics of the estimate moved by `offset` (its error, coverage).
    pub shifted: Metrics,
}

/// Iterations of [`common_offset`]'s alignment at most; it stops earlier when the offset moves by
/// less than [`OFFSET_TOLERANCE_M`].
pub const OFFSET_ITERATIONS: usize = 50;
/// [`common_offset`] has converged when an iteration moves the offset by less than this (m).
pub const OFFSET_TOLERANCE_M: f64 = 1e-6;
/// The alignments of [`common_offset`] and [`common_motion`] fit every this-many of the
/// estimate's 1-mm samples (5 mm apart: still hundreds on a DLO); the metrics after them use all.
pub const OFFSET_SAMPLE_STRIDE: usize = 5;

fn alignment_samples(estimate: &BSpline) -> Vec<Point3<f64>> {
    arc_samples(estimate)
        .into_iter()
        .step_by(OFFSET_SAMPLE_STRIDE)
        .collect()
}

/// The translation common to the whole `estimate` against `reference`, and the metrics after it
/// is removed: translation-only ICP, each iteration moving the estimate by the mean of its
/// samples' vectors to their closest reference points (the least-squares translation for those
/// correspondences), from zero until it moves by less than [`OFFSET_TOLERANCE_M`]. Along a
/// straight reference the offset along it is not determined (any shift along the line fits as
/// well); it is then where the mean correspondence puts it. `None` for an estimate without
/// samples.
pub fn common_offset(estimate: &BSpline, reference: &BSpline) -> Option<CommonOffset> {
    let samples = alignment_samples(estimate);
    if samples.is_empty() {
        return None;
    }
    let mut offset = Vector3::zeros();
    for _ in 0..OFFSET_ITERATIONS {
        let mean = samples
            .iter()
            .map(|p| reference.closest_point(&(p + offset)).point - p)
            .sum::<Vector3<f64>>()
            / samples.len() as f64;
        let step = (mean - offset).norm();
        offset = mean;
        if step < OFFSET_TOLERANCE_M {
            break;
        }
    }
    let mut shifted = estimate.clone();
    for c in shifted.control_points_mut() {
        *c += offset;
    }
    Some(CommonOffset {
        offset,
        shifted: evaluate(&shifted, reference, None),
    })
}

/// The estimate's error with the rigid motion common to all of it taken out: see
/// [`common_motion`].
#[derive(Debug, Clone, PartialEq)]
pub struct CommonMotion {
    /// The rotation of the motion that brings the estimate closest to the reference (about the
    /// world origin, then `translation`).
    pub rotation: Rotation3<f64>,
    /// Its translation (m).
    pub translation: Vector3<f64>,
    /// The metrics of the estimate so moved.
    pub moved: Metrics,
}

/// The rigid motion common to the whole `estimate` against `reference`, and the metrics after
/// it is removed: ICP from the identity, each iteration the least-squares rigid motion
/// (Kabsch, through the SVD of the correspondences' covariance, a reflection excluded) from the
/// estimate's samples (every 5 mm) to their closest reference points, until the samples move by less
/// than [`OFFSET_TOLERANCE_M`] or after [`OFFSET_ITERATIONS`]. A rotation about a straight
/// estimate's own axis is not determined and changes nothing. `None` for an estimate without
/// samples.
pub fn common_motion(estimate: &BSpline, reference: &BSpline) -> Option<CommonMotion> {
    let samples = alignment_samples(estimate);
    if samples.is_empty() {
        return None;
    }
    let n = samples.len() as f64;
    let centroid = samples.iter().map(|p| p.coords).sum::<Vector3<f64>>() / n;
    let (mut rotation, mut translation) = (Rotation3::identity(), Vector3::zeros());
    let moved_by = |r: &Rotation3<f64>, t: &Vector3<f64>, p: &Point3<f64>| r * p + t;
    for _ in 0..OFFSET_ITERATIONS {
        let targets: Vec<Vector3<f64>> = samples
            .iter()
            .map(|p| {
                reference
                    .closest_point(&moved_by(&rotation, &translation, p))
                    .point
                    .coords
            })
            .collect();
        let target_centroid = targets.iter().sum::<Vector3<f64>>() / n;
        let covariance = samples
            .iter()
            .zip(&targets)
            .map(|(p, q)| (p.coords - centroid) * (q - target_centroid).transpose())
            .sum::<Matrix3<f64>>();
        let svd = covariance.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            break;
        };
        let mut fix = Matrix3::identity();
        fix[(2, 2)] = (v_t.transpose() * u.transpose()).determinant().signum();
        let next = Rotation3::from_matrix_unchecked(v_t.transpose() * fix * u.transpose());
        let next_t = target_centroid - next * centroid;
        let moved = samples
            .iter()
            .map(|p| (moved_by(&next, &next_t, p) - moved_by(&rotation, &translation, p)).norm())
            .fold(0.0, f64::max);
        (rotation, translation) = (next, next_t);
        if moved < OFFSET_TOLERANCE_M {
            break;
        }
    }
    let mut moved = estimate.clone();
    for c in moved.control_points_mut() {
        *c = moved_by(&rotation, &translation, c);
    }
    Some(CommonMotion {
        rotation,
        translation,
        moved: evaluate(&moved, reference, None),
    })
}

/// Evaluates `estimate` against `reference`, with the grasp point if there is one.
pub fn evaluate(
    estimate: &BSpline,
    reference: &BSpline,
    grasp_point: Option<Point3<f64>>,
) -> Metrics {
    let distances: Vec<f64> = arc_samples(estimate)
        .iter()
        .map(|p| reference.closest_point(p).distance)
        .collect();
    let reference_samples = arc_samples(reference);
    let covered = reference_samples
        .iter()
        .filter(|p| estimate.closest_point(p).distance <= COVERAGE_RADIUS_M)
        .count();
    let estimate_length_m = estimate.arc_length();
    let reference_length_m = reference.arc_length();
    let nan = f64::NAN;
    Metrics {
        error: ErrorStats::of(&distances).unwrap_or(ErrorStats {
            min: nan,
            q25: nan,
            median: nan,
            q75: nan,
            max: nan,
            mean: nan,
        }),
        coverage: covered as f64 / reference_samples.len().max(1) as f64,
        length_ratio: estimate_length_m / reference_length_m,
        estimate_length_m,
        reference_length_m,
        grasp: grasp_point.map(|g| {
            let vector = reference.closest_point(&g).point - g;
            GraspError {
                vector,
                norm: vector.norm(),
            }
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn line(from: [f64; 3], to: [f64; 3]) -> BSpline {
        let (a, b) = (Vector3::from(from), Vector3::from(to));
        let ctrl = (0..5)
            .map(|i| Point3::from(a + (b - a) * (i as f64 / 4.0)))
            .collect();
        BSpline::clamped_uniform(ctrl).unwrap()
    }

    #[test]
    fn quantiles_match_numpy_linear() {
        let s = [1.0, 2.0, 3.0, 4.0];
        assert_relative_eq!(quantile(&s, 0.25), 1.75);
        assert_relative_eq!(quantile(&s, 0.5), 2.5);
        assert_relative_eq!(quantile(&s, 0.75), 3.25);
        assert!(ErrorStats::of(&[]).is_none());
        assert!(ErrorStats::of(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn parallel_offset_line_has_constant_error() {
        let reference = line([0.0, 0.0, 0.0], [0.5, 0.0, 0.0]);
        let estimate = line([0.0, 0.003, 0.0], [0.5, 0.003, 0.0]);
        let m = evaluate(&estimate, &reference, Some(Point3::new(0.25, 0.003, 0.001)));
        assert_relative_eq!(m.error.median, 0.003, epsilon = 1e-7);
        assert_relative_eq!(m.error.max, 0.003, epsilon = 1e-7);
        assert_relative_eq!(m.coverage, 1.0);
        assert_relative_eq!(m.length_ratio, 1.0, epsilon = 1e-9);
        let g = m.grasp.unwrap();
        assert_relative_eq!(g.vector, Vector3::new(0.0, -0.003, -0.001), epsilon = 1e-7);
    }

    /// A wave in 3D: a translation in any direction changes its distance to itself.
    fn wave(shift: Vector3<f64>, wobble: f64) -> BSpline {
        let ctrl = (0..16)
            .map(|i| {
                let t = i as f64 / 15.0;
                Point3::new(
                    0.4 * t,
                    0.08 * (std::f64::consts::TAU * t).sin() + wobble * (9.0 * t).sin(),
                    0.03 * (std::f64::consts::PI * t).sin(),
                ) + shift
            })
            .collect();
        BSpline::clamped_uniform(ctrl).unwrap()
    }

    #[test]
    fn the_common_offset_of_a_translated_estimate_is_its_translation_and_nothing_is_left() {
        let reference = wave(Vector3::zeros(), 0.0);
        let shift = Vector3::new(0.002, -0.003, 0.008);
        let estimate = wave(shift, 0.0);
        let before = evaluate(&estimate, &reference, None);
        assert!(
            before.error.median > 0.004 && before.coverage < 0.5,
            "{before:?}"
        );
        let c = common_offset(&estimate, &reference).unwrap();
        assert_relative_eq!(c.offset, -shift, epsilon = 2e-5);
        assert!(c.shifted.error.max < 1e-4, "{:?}", c.shifted.error);
        assert_relative_eq!(c.shifted.coverage, 1.0);
        assert_relative_eq!(c.shifted.length_ratio, before.length_ratio, epsilon = 1e-9);
    }

    #[test]
    fn what_the_common_offset_leaves_is_the_shape_error() {
        // a wobble of 2 mm on top of a 6 mm shift: the shift goes, the wobble stays
        let reference = wave(Vector3::zeros(), 0.0);
        let estimate = wave(Vector3::new(0.0, 0.0, -0.006), 0.002);
        let before = evaluate(&estimate, &reference, None);
        let c = common_offset(&estimate, &reference).unwrap();
        assert_relative_eq!(c.offset.z, 0.006, epsilon = 3e-4);
        assert!(c.shifted.error.median < before.error.median / 2.0, "{c:?}");
        assert!(
            c.shifted.error.max > 0.001 && c.shifted.error.max < 0.0025,
            "{:?}",
            c.shifted.error
        );
        // an estimate on the reference has no offset to take out
        let on = common_offset(&reference, &reference).unwrap();
        assert!(on.offset.norm() < 1e-6, "{:?}", on.offset);
    }

    #[test]
    fn the_common_motion_of_a_moved_estimate_is_that_motion_and_nothing_is_left() {
        let reference = wave(Vector3::zeros(), 0.0);
        let rotation = Rotation3::from_euler_angles(0.01, -0.02, 0.015);
        let translation = Vector3::new(0.003, 0.001, -0.004);
        let mut estimate = reference.clone();
        for c in estimate.control_points_mut() {
            *c = rotation * *c + translation;
        }
        let before = evaluate(&estimate, &reference, None);
        assert!(before.error.median > 0.003, "{before:?}");
        let shift_only = common_offset(&estimate, &reference).unwrap();
        let c = common_motion(&estimate, &reference).unwrap();
        // the inverse motion, and the estimate back on the reference
        assert!(c.rotation.angle_to(&rotation.inverse()) < 1e-4, "{c:?}");
        assert_relative_eq!(
            c.translation,
            -(rotation.inverse() * translation),
            epsilon = 5e-5
        );
        assert!(c.moved.error.max < 1e-4, "{:?}", c.moved.error);
        assert!(shift_only.shifted.error.median > 10.0 * c.moved.error.median);
        // a shape error stays
        let wobbly = wave(Vector3::zeros(), 0.002);
        let w = common_motion(&wobbly, &reference).unwrap();
        assert!(w.moved.error.max > 0.001, "{:?}", w.moved.error);
    }

    #[test]
    fn a_short_estimate_has_low_error_but_low_coverage() {
        let reference = line([0.0, 0.0, 0.0], [0.8, 0.0, 0.0]);
        let estimate = line([0.2, 0.0, 0.0], [0.4, 0.0, 0.0]);
        let m = evaluate(&estimate, &reference, None);
        assert!(m.error.max < 1e-7);
        // [0.195, 0.405] of 0.8 m is covered.
        assert_relative_eq!(m.coverage, 0.21 / 0.8, epsilon = 0.01);
        assert_relative_eq!(m.length_ratio, 0.25, epsilon = 1e-9);
        assert!(m.grasp.is_none());
    }
}
