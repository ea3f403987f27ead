//! The quality gate: whether an estimate may be acted on, with reasons a person can act on.
//!
//! A wrong estimate that looks confident is the worst outcome on the robot, so the gate looks
//! at what makes an estimate *unobservable* or *implausible*, not at how low its cost is:
//!
//! * **observability** — the views must see the DLO from different directions: the largest
//!   angle between two views' camera centres, seen from the estimate's centroid (the
//!   triangulation angle), is at least `min_parallax_deg`. With no baseline the depth scale of
//!   the initialisation is a guess.
//! * **informative depth** — the anchor view's relative depth must be finite on the DLO: at
//!   least `min_depth_coverage` of its skeleton pixels (non-finite pixels are left out of the
//!   depth fit and counted); the initialisation back-projects only where it is, so a hole would
//!   leave part of the DLO out of the estimate.
//! * **thin masks** — a DLO's image is thin: a view's mask area over its skeleton length (its
//!   mean width, px) cannot exceed the widest DLO (`max_diameter_m`) at the nearest distance the
//!   hand camera can have to it (`min_depth_m`), `fx · D / z`. A mask of the table or of the
//!   whole image fails this.
//! * **plausibility** — the length within `length_m`, every control point finite.
//! * **the grasp's part**, of the *final* estimate only (the one a grasp is made from; earlier
//!   ones are still to be refined), within `grasp_window_m` of the grasp point along the DLO —
//!   where the fingers close and the approach aims: no bend tighter than `min_bend_radius_m`
//!   (a fold: tighter than any DLO's own radius), and each view's residual there, the median
//!   distance (px) from its projection to the view's skeleton, at most `max_view_residual_px`.
//!   A view whose mask does not show this DLO where its pose says (a swapped mask, a wrong pose)
//!   stays far from it and is named.
//!
//! The gate never changes an estimate; it says whether to use it ([`Quality::accepted`]) and
//! why not ([`Quality::reasons`]). The `thesis` configuration has none (`enabled = false`).
//!
//! Two things come with the verdict:
//!
//! * **the consensus of the views** — the estimator ([`crate::estimator`]) drops a view that
//!   disagrees with all the others after a refinement (over the residual limit near the grasp
//!   point while every other view agrees within a quarter of it) and refits without it, at
//!   most `max_dropped_views` per episode and never one of the initialisation's two views (the
//!   estimate rests on them). A dropped view is named in [`Quality::views`]
//!   ([`ViewQuality::dropped_at`]).
//! * **the grasp point's uncertainty** ([`Quality::grasp_sigma_m`], [`grasp_sigma_m`]) across
//!   the DLO, laterally and vertically, from the curvature of the views' distances to it: small
//!   with parallax, unbounded where the views share a line of sight. It is reported, not judged.
//!
//! What the limits of `default` rest on, measured on the bench (`default` against the same
//! configuration ungated, seeds 1–3): the gross checks (parallax, depth, thin masks, length)
//! refused no episode there; they are for inputs that are broken. The view residual is a gross
//! disagreement at 40 px: 6 px over the whole estimate refused 8 grasps that succeed on seed 2
//! (modelled masks with gaps and false branches), and 6 px near the grasp point (mean or median)
//! still 1–2 per seed, with residuals up to 23 px in views whose grasps succeed; a swapped mask
//! reads 178 px. A bend limit (3 mm, or a 0.5 mm fold on an arc-length measure, whole or near the
//! grasp) refused successful grasps too, so `default` has it off (`min_bend_radius_m = 0`); the
//! measure stays in the verdict (`min_bend_radius_m`, `grasp_bend_radius_m`).

use nalgebra::Point3;
use serde::Deserialize;

use crate::bspline::BSpline;
use crate::camera::Camera;
use crate::pipeline::PreparedView;

/// `[quality]`: the gate's limits.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QualityConfig {
    /// Whether the gate judges at all (the thesis had none).
    pub enabled: bool,
    /// The smallest triangulation angle between two views, at the estimate (degrees).
    pub min_parallax_deg: f64,
    /// The widest DLO (m), for the thin-mask check.
    pub max_diameter_m: f64,
    /// The nearest the hand camera comes to the DLO (m), for the thin-mask check.
    pub min_depth_m: f64,
    /// The largest median distance of the projection to a view's skeleton (px at 640 px width;
    /// scaled with the capture's width, never below [`MIN_RESIDUAL_LIMIT_PX`]).
    pub max_view_residual_px: f64,
    /// The DLO's length range (m).
    pub length_m: [f64; 2],
    /// The tightest bend (m).
    pub min_bend_radius_m: f64,
    /// The least fraction of the anchor's skeleton pixels with a finite depth.
    pub min_depth_coverage: f64,
    /// The part of the estimate the residuals and the bend of the final estimate are judged
    /// on: within this length of the grasp point (m), where the fingers close and the approach
    /// aims.
    pub grasp_window_m: f64,
    /// Whether a view that disagrees with the consensus of the others (its residual near the
    /// grasp point over the limit while most views are within it) is dropped and the spline
    /// refitted without it, instead of being averaged in ([`crate::estimator`]).
    pub drop_disagreeing: bool,
    /// The most views dropped so in one episode: more disagreement than that means the
    /// estimate, not a view, is wrong.
    pub max_dropped_views: usize,
    /// How many more views a refused estimate is given before the episode ends in the safe
    /// state (the next cycle's view, or one after the last): in the graph and the simulator's
    /// runner alike. A refused estimate is never grasped from.
    pub recovery_views: usize,
}

impl Default for QualityConfig {
    fn default() -> Self {
        QualityConfig {
            enabled: true,
            min_parallax_deg: 2.0,
            max_diameter_m: 0.03,
            min_depth_m: 0.15,
            max_view_residual_px: 40.0,
            length_m: [0.05, 3.0],
            min_bend_radius_m: 0.0,
            min_depth_coverage: 0.9,
            grasp_window_m: 0.05,
            drop_disagreeing: true,
            max_dropped_views: 1,
            recovery_views: 1,
        }
    }
}

impl QualityConfig {
    /// The per-view residual limit (px) in the rectified `camera`: `max_view_residual_px` is
    /// given at 640 px width and scales with the capture, down to the pixel grid's own error (a
    /// skeleton up to a pixel off the centreline, a projection rounded to a pixel: a perfect
    /// estimate reads about 1 px), three times over.
    pub fn residual_limit_px(&self, camera: &Camera) -> f64 {
        (self.max_view_residual_px * camera.width() as f64 / 640.0).max(MIN_RESIDUAL_LIMIT_PX)
    }
}

/// One view as the gate saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewQuality {
    /// The frame.
    pub frame: usize,
    /// Median distance of the projection of the estimate's part near the grasp point to the
    /// view's skeleton (px); NaN when that part is not in the image.
    pub residual_px: f64,
    /// The same over the whole estimate (px).
    pub residual_all_px: f64,
    /// The mask's mean width (px): area over skeleton length.
    pub width_px: f64,
    /// `None`: the view is in the estimate; `Some(i)`: it disagreed with the others when frame
    /// `i` came, and was dropped (`residual_px` is the one it had then; `residual_all_px` is not
    /// kept, NaN).
    pub dropped_at: Option<usize>,
}

/// One of the gate's checks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Check {
    /// Every control point finite.
    Finite,
    /// Parallax between the views.
    Parallax,
    /// The anchor's depth on the DLO.
    Depth,
    /// Thin masks.
    ThinMask,
    /// Each view's residual near the grasp point.
    ViewResidual,
    /// The length.
    Length,
    /// The bend near the grasp point.
    Bend,
}

/// The gate's verdict on an estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct Quality {
    /// Whether the estimate may be used.
    pub accepted: bool,
    /// Why not, one sentence each (empty when accepted).
    pub reasons: Vec<String>,
    /// The checks that failed, one per reason.
    pub failed: Vec<Check>,
    /// Every view used.
    pub views: Vec<ViewQuality>,
    /// The largest triangulation angle between two views (degrees).
    pub parallax_deg: f64,
    /// The estimate's length (m).
    pub length_m: f64,
    /// Its tightest bend (m).
    pub min_bend_radius_m: f64,
    /// Its tightest bend near the grasp point (m).
    pub grasp_bend_radius_m: f64,
    /// The anchor's skeleton pixels with a finite depth, and all of them.
    pub depth_on_dlo: Option<(usize, usize)>,
    /// One standard deviation of the grasp point across the DLO (m): `[lateral, vertical]`, in
    /// the plane normal to its tangent (horizontal, then the direction up out of it), from the
    /// curvature of the views' squared distances to the grasp point
    /// ([`grasp_sigma_m`]); infinite where the views leave a direction unobservable.
    pub grasp_sigma_m: [f64; 2],
}

/// The smallest per-view residual limit (px), whatever the resolution: three times the pixel
/// grid's own error. Measured: good estimates of 160 × 120 captures read 1.8–2.2 px.
pub const MIN_RESIDUAL_LIMIT_PX: f64 = 3.0;

/// Samples along the spline for the residuals and the bend.
const SAMPLES: usize = 200;

/// The arc-length step of the bend measure (m): a fold (the curve turning back) reads
/// `BEND_STEP_M / 2`, a bend of radius `r ≫ BEND_STEP_M` reads `r`.
pub const BEND_STEP_M: f64 = 0.0005;

/// The tightest bend radius of `spline` (m), of its shape and not of its parametrisation: at
/// points [`BEND_STEP_M`] apart along the curve, the circle through three neighbours, `s / (2
/// sin(θ/2))` for the turn `θ` between the two steps. The points come from the tabulated
/// resampling ([`BSpline::resample_by_arc_length_tabulated`]: the exact one's arc lengths to
/// the quadrature's accuracy, at a quarter of its cost).
pub fn min_bend_radius(spline: &BSpline) -> f64 {
    let points: Vec<Point3<f64>> = spline
        .resample_by_arc_length_tabulated(BEND_STEP_M)
        .into_iter()
        .map(|u| spline.point(u))
        .collect();
    bend_radius_over(&points)
}

/// [`min_bend_radius`] over `points` along a curve, [`BEND_STEP_M`] apart.
fn bend_radius_over(points: &[Point3<f64>]) -> f64 {
    points
        .windows(3)
        .filter_map(|w| {
            let (a, b) = (w[1] - w[0], w[2] - w[1]);
            let (na, nb) = (a.norm(), b.norm());
            if na < BEND_STEP_M / 4.0 || nb < BEND_STEP_M / 4.0 {
                return None;
            }
            let turn = (a.dot(&b) / (na * nb)).clamp(-1.0, 1.0).acos();
            let half = (turn / 2.0).sin();
            Some(if half <= 1e-12 {
                f64::INFINITY
            } else {
                0.5 * (na + nb) / (2.0 * half)
            })
        })
        .fold(f64::INFINITY, f64::min)
}

/// The parameters of the part of `spline` within `half_m` of the parameter `u` along its
/// length, [`BEND_STEP_M`] apart.
///
/// They come from the tabulated inversion ([`BSpline::params_at_arc_lengths_tabulated`], issue
/// 14): each at its arc length to 1e-10 of the spline's length, as the exact inversion's are
/// (it took 0.8 ms of a gate's call for its 200 points).
pub fn window(spline: &BSpline, u: f64, half_m: f64) -> Vec<f64> {
    let (u0, _) = spline.domain();
    let total = spline.arc_length();
    let at = spline.arc_length_between(u0, u);
    let (from, to) = ((at - half_m).max(0.0), (at + half_m).min(total));
    let n = (((to - from) / BEND_STEP_M).ceil() as usize).max(1);
    spline
        .params_at_arc_lengths_tabulated((0..=n).map(|i| from + (to - from) * i as f64 / n as f64))
}

/// The largest angle (degrees) between two views' camera centres seen from `at`.
pub fn parallax_deg(views: &[PreparedView], at: &Point3<f64>) -> f64 {
    let dirs: Vec<_> = views
        .iter()
        .filter_map(|v| (Point3::from(v.world_from_camera.translation()) - at).try_normalize(1e-12))
        .collect();
    let mut best: f64 = 0.0;
    for (i, a) in dirs.iter().enumerate() {
        for b in &dirs[i + 1..] {
            best = best.max(a.dot(b).clamp(-1.0, 1.0).acos());
        }
    }
    best.to_degrees()
}

/// The median distance (px) of `points` (on the estimate, in the world), projected into
/// `view`, to its skeleton; NaN when none projects into the image. The median, not the mean: a
/// gap in the view's mask (a skeleton missing under part of the estimate) reads far without the
/// estimate being wrong, and a gap shorter than half the part does not move the median.
pub fn view_residual_px(points: &[Point3<f64>], view: &PreparedView, camera: &Camera) -> f64 {
    let mut distances = view_distances(points, view, camera);
    if distances.is_empty() {
        return f64::NAN;
    }
    distances.sort_by(f64::total_cmp);
    distances[distances.len() / 2]
}

/// The distances (px) of `points` projected into `view` to its skeleton, of those that project
/// into the image.
fn view_distances(points: &[Point3<f64>], view: &PreparedView, camera: &Camera) -> Vec<f64> {
    let camera_from_world = view.correction.apply(&view.world_from_camera.inverse());
    let d = &view.skeleton_distance;
    points
        .iter()
        .filter_map(|p| {
            let px = camera.project_pinhole(&camera_from_world.transform_point(p))?;
            let (x, y) = (px.x.round(), px.y.round());
            if x < 0.0 || y < 0.0 {
                return None;
            }
            let v = d.get(x as usize, y as usize)?;
            v.is_finite().then_some(f64::from(*v))
        })
        .collect()
}

/// Judges `spline` against the `views` it was estimated from, in the rectified `camera`, with
/// the anchor's skeleton pixels of finite depth and all of them (`depth_on_dlo`); the per-view
/// residuals are checked when it is the `final_estimate`. The views the estimator `dropped` are
/// listed in the verdict (they no longer count).
#[allow(
    clippy::too_many_arguments,
    reason = "the estimator's state, one argument per part the gate looks at"
)]
pub fn assess(
    config: &QualityConfig,
    spline: &BSpline,
    views: &[PreparedView],
    camera: &Camera,
    depth_on_dlo: Option<(usize, usize)>,
    grasp_u: f64,
    final_estimate: bool,
    dropped: &[ViewQuality],
) -> Quality {
    let length_m = spline.arc_length();
    let near_grasp = window(spline, grasp_u, config.grasp_window_m);
    let grasp_points: Vec<Point3<f64>> = near_grasp.iter().map(|&u| spline.point(u)).collect();
    let (u0, u1) = spline.domain();
    let points: Vec<Point3<f64>> = (0..SAMPLES)
        .map(|i| spline.point(u0 + (u1 - u0) * i as f64 / (SAMPLES - 1) as f64))
        .collect();
    let centroid = Point3::from(
        points
            .iter()
            .map(|p| p.coords)
            .sum::<nalgebra::Vector3<f64>>()
            / points.len() as f64,
    );
    let parallax = parallax_deg(views, &centroid);
    let bend = min_bend_radius(spline);
    let grasp_bend = bend_radius_over(&grasp_points);
    let per_view: Vec<ViewQuality> = views
        .iter()
        .map(|v| view_quality(v, &grasp_points, &points, camera))
        .collect();
    let grasp_sigma = grasp_sigma_m(
        &spline.point(grasp_u),
        &spline.derivative1(grasp_u),
        &grasp_points,
        views,
        camera,
    );
    let mut reasons = Vec::new();
    let mut failed = Vec::new();
    let mut fail = |check: Check, reason: String| {
        failed.push(check);
        reasons.push(reason);
    };
    if config.enabled {
        let finite = spline
            .control_points()
            .iter()
            .all(|p| p.coords.iter().all(|c| c.is_finite()));
        if !finite {
            fail(
                Check::Finite,
                "the estimate has a non-finite control point".to_string(),
            );
        }
        if parallax < config.min_parallax_deg {
            fail(Check::Parallax, format!(
                "no parallax: the views see the DLO at most {parallax:.1}° apart (at least {:.1}° needed), so its depth is not observable",
                config.min_parallax_deg
            ));
        }
        if let Some((finite, total)) = depth_on_dlo {
            let share = finite as f64 / total.max(1) as f64;
            if share < config.min_depth_coverage {
                fail(Check::Depth, format!(
                    "the anchor view's depth is finite on only {:.0} % of the DLO ({finite} of {total} skeleton pixels, at least {:.0} % needed): the estimate would leave the rest out",
                    share * 100.0,
                    config.min_depth_coverage * 100.0
                ));
            }
        }
        let widest_px = camera.fx() * config.max_diameter_m / config.min_depth_m;
        for v in &per_view {
            if v.width_px > widest_px {
                fail(Check::ThinMask, format!(
                    "frame {}: its mask is {:.0} px wide on average, more than a {:.0} mm DLO at {:.2} m ({widest_px:.0} px): not a thin object",
                    v.frame,
                    v.width_px,
                    config.max_diameter_m * 1e3,
                    config.min_depth_m
                ));
            }
        }
        let limit_px = config.residual_limit_px(camera);
        // NaN: the view does not see the grasp's part of the DLO; it says nothing about it.
        for v in per_view.iter().filter(|_| final_estimate) {
            if v.residual_px > limit_px {
                fail(Check::ViewResidual, format!(
                    "frame {}: the estimate lies {:.1} px from its skeleton near the grasp point (at most {limit_px:.1} px): the view disagrees with the others (a wrong mask or pose)",
                    v.frame, v.residual_px
                ));
            }
        }
        let [lo, hi] = config.length_m;
        if !(lo..=hi).contains(&length_m) {
            fail(
                Check::Length,
                format!(
                    "the estimate is {length_m:.3} m long, outside the DLO's {lo:.2}–{hi:.2} m"
                ),
            );
        }
        if final_estimate && grasp_bend < config.min_bend_radius_m {
            fail(Check::Bend, format!(
                "the estimate bends with a {:.1} mm radius near the grasp point, tighter than {:.1} mm: no cable or tube kinks like that",
                grasp_bend * 1e3,
                config.min_bend_radius_m * 1e3
            ));
        }
    }
    let mut views_seen = per_view;
    views_seen.extend(dropped.iter().cloned());
    views_seen.sort_by_key(|v| v.frame);
    Quality {
        accepted: reasons.is_empty(),
        reasons,
        failed,
        views: views_seen,
        parallax_deg: parallax,
        length_m,
        min_bend_radius_m: bend,
        grasp_bend_radius_m: grasp_bend,
        depth_on_dlo,
        grasp_sigma_m: grasp_sigma,
    }
}

/// The gate's view of `view` now, for the estimate's `points` near the grasp point and
/// `all_points` over its whole length.
pub fn view_quality(
    view: &PreparedView,
    grasp_points: &[Point3<f64>],
    all_points: &[Point3<f64>],
    camera: &Camera,
) -> ViewQuality {
    ViewQuality {
        frame: view.frame,
        residual_px: view_residual_px(grasp_points, view, camera),
        residual_all_px: view_residual_px(all_points, view, camera),
        width_px: view.mask.count() as f64 / view.skeleton.count().max(1) as f64,
        dropped_at: None,
    }
}

/// The pixel quantisation's own variance (px²): a uniform error over one pixel.
const PIXEL_VARIANCE_PX2: f64 = 1.0 / 12.0;

/// One standard deviation (m) of the grasp point across the DLO, `[lateral, vertical]`, from
/// the curvature of the views' squared distances to it.
///
/// Each view measures the grasp point once: moving it by `δ` moves its projection across the
/// view's skeleton by `nᵀ J δ` to first order (`J` the projection's Jacobian, `n` the image
/// normal of the projected curve; the skeleton runs along the projection, so moving along it
/// changes nothing). With the view's noise `σᵥ` from its distances near the grasp point
/// (`points`: their median over 0.6745, robust to a gap; at least the pixel grid's `1/12` px² of
/// variance), the curvature of `Σ (nᵀ J δ)² / σᵥ²`
/// is `H = Σ Jᵀ n nᵀ J / σᵥ²`, and the grasp point's covariance is `H⁻¹`. One measurement per
/// view, not one per sample: a skeleton's error is shared along the DLO (a mask too wide on one
/// side is so for centimetres), so the samples near the grasp point are not independent; this
/// errs on the cautious side.
///
/// Along the DLO there is no image evidence at all (where the grasp point lies along it is a
/// choice of arc length), so `H` is taken in the plane normal to the `tangent`: `lateral` is
/// the horizontal direction across the DLO, `vertical` the one out of the table. A direction
/// no view constrains — views that all share one line of sight, as when they share one pose —
/// reads infinite.
pub fn grasp_sigma_m(
    at: &Point3<f64>,
    tangent: &nalgebra::Vector3<f64>,
    points: &[Point3<f64>],
    views: &[PreparedView],
    camera: &Camera,
) -> [f64; 2] {
    use nalgebra::{Matrix2, Matrix3, Vector3};
    let Some(t) = tangent.try_normalize(1e-12) else {
        return [f64::INFINITY; 2];
    };
    // The normal plane: horizontal across the DLO, then the one orthogonal to both, upwards.
    let lateral = t
        .cross(&Vector3::z())
        .try_normalize(1e-9)
        .unwrap_or_else(|| t.cross(&Vector3::x()).normalize());
    let mut vertical = t.cross(&lateral);
    if vertical.z < 0.0 {
        vertical = -vertical;
    }
    let mut h = Matrix3::zeros();
    for view in views {
        let camera_from_world = view.correction.apply(&view.world_from_camera.inverse());
        let in_camera = |p: &Point3<f64>| camera_from_world.transform_point(p);
        let Some((px, jacobian)) = camera.project_pinhole_with_jacobian(&in_camera(at)) else {
            continue;
        };
        let step = t * 1e-3;
        let (Some(a), Some(b)) = (
            camera.project_pinhole(&in_camera(&(at - step))),
            camera.project_pinhole(&in_camera(&(at + step))),
        ) else {
            continue;
        };
        let Some(along) = (b - a).try_normalize(1e-12) else {
            continue;
        };
        if px.x < 0.0
            || px.y < 0.0
            || px.x >= camera.width() as f64
            || px.y >= camera.height() as f64
        {
            continue;
        }
        // The median distance over 0.6745 is the standard deviation of a normal error whose
        // absolute value it is, robust to a gap in the mask as the residual is.
        let median = view_residual_px(points, view, camera);
        if !median.is_finite() {
            continue;
        }
        let variance = (median / 0.6745).powi(2).max(PIXEL_VARIANCE_PX2);
        let normal = nalgebra::Vector2::new(-along.y, along.x);
        let row = normal.transpose()
            * jacobian
            * camera_from_world.rotation().to_rotation_matrix().matrix();
        h += row.transpose() * row / variance;
    }
    let basis = nalgebra::Matrix3x2::from_columns(&[lateral, vertical]);
    let h2: Matrix2<f64> = basis.transpose() * h * basis;
    // Normalised, so that the singularity test does not depend on the units.
    let scale = h2.trace();
    if !(scale > 0.0 && scale.is_finite()) {
        return [f64::INFINITY; 2];
    }
    let unit = h2 / scale;
    match unit.try_inverse() {
        Some(inv) if unit.determinant() > 1e-9 => {
            let covariance = inv / scale;
            [covariance[(0, 0)], covariance[(1, 1)]].map(|v| {
                if v > 0.0 {
                    v.sqrt()
                } else {
                    f64::INFINITY
                }
            })
        }
        _ => [f64::INFINITY; 2],
    }
}

impl Quality {
    /// `estimate rejected: …` (every reason), or `accepted`.
    pub fn line(&self) -> String {
        if self.accepted {
            "accepted".into()
        } else {
            format!("estimate rejected: {}", self.reasons.join("; "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spline(points: &[[f64; 3]]) -> BSpline {
        BSpline::clamped_uniform(
            points
                .iter()
                .map(|p| Point3::new(p[0], p[1], p[2]))
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn the_bend_measure_reads_a_circles_radius_a_line_as_straight_and_a_fold_as_a_kink() {
        // Control points on a circle of 0.1 m: the spline inside it bends with about that radius.
        let circle: Vec<[f64; 3]> = (0..24)
            .map(|i| {
                let a = i as f64 / 23.0 * std::f64::consts::PI;
                [0.1 * a.cos(), 0.1 * a.sin(), 0.0]
            })
            .collect();
        let r = min_bend_radius(&spline(&circle));
        assert!((0.08..0.12).contains(&r), "{r}");
        let line = spline(&[
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.2, 0.0, 0.0],
            [0.3, 0.0, 0.0],
        ]);
        assert!(min_bend_radius(&line) > 1e3);
        // Out and straight back: a fold, far tighter than any DLO bends.
        let fold = spline(&[
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.2, 0.0, 0.0],
            [0.1, 0.0, 0.0],
            [0.0, 0.0, 0.0],
        ]);
        assert!(
            min_bend_radius(&fold) < 0.0005,
            "{}",
            min_bend_radius(&fold)
        );
        // The tabulated points read what the exact resampling's read, to 1e-9 (relative; a
        // point's place along the curve moves a three-point radius only to second order).
        for s in [spline(&circle), line, fold] {
            let exact: Vec<Point3<f64>> = s
                .resample_by_arc_length(BEND_STEP_M)
                .into_iter()
                .map(|u| s.point(u))
                .collect();
            let (fast, exact) = (min_bend_radius(&s), bend_radius_over(&exact));
            assert!(
                (fast - exact).abs() <= 1e-9 * exact || (fast > 1e3 && exact > 1e3),
                "{fast} against {exact}"
            );
        }
    }

    #[test]
    fn the_thesis_has_no_gate_and_ours_refuses_an_implausible_length() {
        let thesis = crate::config::Config::thesis().quality;
        assert!(!thesis.enabled);
        let ours = crate::config::Config::default_config().quality;
        assert!(ours.enabled);
        let camera = Camera::new(64, 48, 50.0, 50.0, 32.0, 24.0, Default::default()).unwrap();
        let long = spline(&[
            [0.0, 0.0, 0.0],
            [10.0, 0.0, 0.0],
            [20.0, 0.0, 0.0],
            [29.0, 0.0, 0.0],
        ]);
        let q = assess(&ours, &long, &[], &camera, None, 0.5, true, &[]);
        assert!(!q.accepted);
        assert!(
            q.reasons.iter().any(|r| r.contains("29.000 m long")),
            "{:?}",
            q.reasons
        );
        let q = assess(&thesis, &long, &[], &camera, None, 0.5, true, &[]);
        assert!(q.accepted && q.reasons.is_empty());
    }
}
