//! Refinement of the 3D spline against the skeletons of every view (thesis 4.4).
//!
//! The objective is the thesis' `L_proj + L_curve + L_drift` (one-sided Chamfer of projected spline
//! samples to each view's skeleton distance map, weights `w_l = η^(n−l)`, squared second
//! derivative, squared control-point drift), minimised rigid → coarse → fine with analytic
//! gradients and L-BFGS. Our configuration adds four optional terms (all zero in `thesis`):
//!
//! - a one-sided length-loss penalty `λ_len·max(0, 1 − L/L₀)²`, against the shrinkage that the
//!   one-sided Chamfer term allows (thesis 5.7);
//! - a reverse Chamfer ("coverage") term: every skeleton pixel should lie near the projected
//!   spline, with a bounded loss `τ·ln(1 + d²/τ²)` so that false-positive blobs and a second tube
//!   pull with bounded force; it lets the spline grow where the first mask was incomplete;
//! - a bounded (Cauchy-like) loss `τ·ln(1 + d/τ)` on the projection term instead of the plain
//!   distance, so that a sample over a gap of the mask is not dragged to a far skeleton;
//! - a support plane `λ_plane·ln(1 + (z − z̄)²/σ²)` per sample (mean over the samples, `z̄` their
//!   mean height): a DLO resting on a table lies in a horizontal plane, and the views' short
//!   baselines leave the estimate's height the loosest of its axes (docs/results.md, "The support
//!   plane"); the loss is bounded at about a crossing's rise.
//!
//! [`refine_with_height`] adds one more, from outside the cameras: a quadratic prior
//! `((z − z_felt)/σ)²` on a height linear in the control points' (the surface the
//! contact-guarded descent felt under the grasp point, plus the DLO's radius; [`HeightPrior`]):
//! the height at one parameter, or the samples' mean, the support plane's `z̄` ([`HeightAt`]).
//! With `z = Σ c_k z_k` its gradient is `2/σ² (z − z_felt) c` and its Hessian `2/σ² c cᵀ`, exact.
//!
//! Only samples that project into a view at the start of a stage count for it (a close-up view
//! sees part of the DLO and says nothing about the rest); the set stays fixed during the stage so
//! that the objective is smooth for L-BFGS. `L₀` and the drift anchor are the spline at the start
//! of the cycle (the spline of the previous cycle, from which the thesis starts each refinement).
//!
//! With `solver = "levenberg_marquardt"` (issue 14) the stages run
//! [`crate::solver::minimize_lm`] on the same objective, whose Gauss–Newton Hessian is summed
//! here alongside the gradient, term by term:
//!
//! - projection: the distance map's gradient `n` is the direction to the nearest skeleton pixel,
//!   so a sample's distance is `d ≈ nᵀ(uv − s)` to first order, and its loss `ρ(d)` gets the
//!   reweighted (IRLS) curvature `ρ'(d)/d · JᵀnnᵀJ`, with `d` no less than
//!   [`GN_MIN_DISTANCE_PX`] (the plain distance, `ρ(d) = d`, would have an unbounded one on the
//!   skeleton);
//! - coverage: point-to-line, `2 ρ'(d²) · JᵀnnᵀJ` with `n` the normal from the polyline's nearest
//!   point to the pixel (the full 2D residual at the polyline's ends), shared between the
//!   segment's two end samples with their weights `1 − t` and `t`;
//! - the length loss, `2λ/L₀² ∇L ∇Lᵀ` while the spline is short of `L₀`;
//! - the support plane, `λ/n Σ ρ'(e)/e · aaᵀ` on the heights, `a = ∂(z_j − z̄)/∂z` (the mean's
//!   share included); the curvature and drift terms are quadratic, their Hessians exact.
//!
//! For 20 control points `H` is 60 × 60, built from 3 × 3 blocks per sample and per coverage
//! segment; the control points' 4-wide B-spline support makes it banded, but dense Cholesky on
//! it costs less than one evaluation of the projection term.

use std::cell::RefCell;

use nalgebra::{DMatrix, Matrix2, Matrix2x3, Matrix3, Point3, Vector2, Vector3};

use crate::bspline::{BSpline, BasisEval};
use crate::camera::Camera;
use crate::config::{RefineConfig, RefineSolver, StageConfig};
use crate::grid::Grid;
use crate::pose::{CameraOptical, Pose, World};
use crate::sampling::sample_bilinear;
use crate::solver::{minimize, minimize_lm_until, GaussNewton, Objective, Solution, Stall};

/// One view as the refinement sees it.
#[derive(Debug, Clone, Copy)]
pub struct RefineView<'a> {
    /// The view's pose.
    pub camera_from_world: Pose<CameraOptical, World>,
    /// Distance (px) to the view's skeleton, rectified image.
    pub skeleton_distance: &'a Grid<f32>,
    /// Skeleton pixels (rectified, evenly subsampled) for the coverage term.
    pub skeleton_pixels: &'a [(f64, f64)],
}

/// The work of one stage.
#[derive(Debug, Clone, PartialEq)]
pub struct StageReport {
    /// `rigid`, `coarse` or `fine`.
    pub stage: &'static str,
    /// Spline samples per view.
    pub samples: usize,
    /// Solver iterations (L-BFGS iterations, or accepted Levenberg–Marquardt steps).
    pub iterations: u64,
    /// Objective evaluations.
    pub evaluations: u64,
    /// Objective before the stage.
    pub cost_start: f64,
    /// Objective after the stage.
    pub cost_end: f64,
}

/// The work of one refinement.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RefineReport {
    /// The three stages in order.
    pub stages: Vec<StageReport>,
    /// Mean projection distance (px) over the visible samples of all views, before.
    pub chamfer_before_px: f64,
    /// The same, after.
    pub chamfer_after_px: f64,
}

/// A sample nearer than this to a camera (m) is not visible in it.
const MIN_VIEW_DEPTH_M: f64 = 0.03;

/// The least distance (px) by which the projection term's Gauss–Newton weight `ρ'(d)/d` divides:
/// on the skeleton the distance map is no finer than its pixels.
pub const GN_MIN_DISTANCE_PX: f64 = 1.0;

struct ViewTerm<'a> {
    rot: Matrix3<f64>,
    trans: Vector3<f64>,
    distance: &'a Grid<f32>,
    skeleton: &'a [(f64, f64)],
    /// w_l / W
    weight: f64,
    visible: Vec<bool>,
    n_visible: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    /// x is a translation of all control points.
    Rigid,
    /// x is the control points.
    Free,
}

struct Scratch {
    points: Vec<Point3<f64>>,
    grad_points: Vec<Vector3<f64>>,
    ctrl: Vec<Point3<f64>>,
    grad_ctrl: Vec<Vector3<f64>>,
    projected: Vec<Option<(Vector2<f64>, Matrix2x3<f64>)>>,
    /// (index of the first sample, start, direction, squared length) of each coverage segment.
    segments: Vec<(usize, Vector2<f64>, Vector2<f64>, f64)>,
    /// Per coverage segment, the box `[lo_u, lo_v, hi_u, hi_v]` of its points as the search
    /// computes them (see [`nearest_on_polyline`]).
    boxes: Vec<[f64; 4]>,
    /// Per block of [`SEGMENT_BLOCK`] coverage segments, the box of their boxes.
    blocks: Vec<[f64; 4]>,
    /// Per block, the lower bound of the current pixel's squared distance.
    bounds: Vec<f64>,
    /// The Gauss–Newton Hessian's parts, when it is asked for (see [`Hessian`]).
    hessian: Hessian,
}

/// The Gauss–Newton Hessian of [`RefineCost`] as it is summed: 3 × 3 blocks per sample and per
/// coverage segment (between its two end samples), then chained to the control points.
#[derive(Default)]
struct Hessian {
    /// Per sample, its own block.
    points: Vec<Matrix3<f64>>,
    /// Per coverage segment `k`, the block between samples `idx[k]` and `idx[k + 1]`.
    cross: Vec<Matrix3<f64>>,
    /// Per coverage segment, this view's 2 × 2 image-space sums `Σ w(1−t)²P`, `Σ w(1−t)tP`,
    /// `Σ w t²P` (`P` the residual's projector).
    segment: Vec<[Matrix2<f64>; 3]>,
    /// `∇L` per sample, for the length term.
    length: Vec<Vector3<f64>>,
    /// `∇L` per control-point coordinate.
    length_ctrl: Vec<f64>,
    /// The control points' Hessian.
    ctrl: DMatrix<f64>,
}

fn add_block(h: &mut DMatrix<f64>, k: usize, l: usize, block: &Matrix3<f64>) {
    let mut at = h.fixed_view_mut::<3, 3>(3 * k, 3 * l);
    at += block;
}

/// Consecutive coverage segments whose boxes are joined into one block's box
/// ([`block_boxes`]): a pixel's search skips a whole block on one bound.
const SEGMENT_BLOCK: usize = 8;

/// The squared distance from `q` to the box `[lo_u, lo_v, hi_u, hi_v]`, rounded as computed:
/// monotone in each bound, so never more for a box that holds another.
#[inline]
fn box_bound(b: &[f64; 4], q: Vector2<f64>) -> f64 {
    let gu = (b[0] - q.x).max(q.x - b[2]).max(0.0);
    let gv = (b[1] - q.y).max(q.y - b[3]).max(0.0);
    gu * gu + gv * gv
}

/// The box of each [`SEGMENT_BLOCK`] consecutive `boxes` into `blocks`: their exact union, or
/// the whole plane where one of them has a NaN (`min`/`max` would drop it, and a NaN box must
/// never be skipped).
fn block_boxes(boxes: &[[f64; 4]], blocks: &mut Vec<[f64; 4]>) {
    blocks.clear();
    blocks.extend(boxes.chunks(SEGMENT_BLOCK).map(|chunk| {
        if chunk.iter().flatten().any(|x| x.is_nan()) {
            return [
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::INFINITY,
            ];
        }
        chunk.iter().fold(
            [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ],
            |u, b| {
                [
                    u[0].min(b[0]),
                    u[1].min(b[1]),
                    u[2].max(b[2]),
                    u[3].max(b[3]),
                ]
            },
        )
    }));
}

/// The nearest point of the polyline `segments` to `q`: `(d², segment, t, point)` of the first
/// segment (in order) with the smallest `d²`, or `None` without segments — bit for bit what the
/// search over all segments gives, but computing the projection only on the segments that can
/// win.
///
/// The point of segment `(a, ab)` at `t ∈ [0, 1]` is computed as `a + ab·t`; each coordinate of
/// it lies between those of `a` and of `a + ab·1` (rounding is monotone), the segment's `box`.
/// The squared distance from `q` to the box, rounded the same way (each difference, square and
/// sum rounded, all monotone), is therefore a lower bound of the segment's computed `d²` in
/// floating point; the bound to a block's box (`blocks`, [`block_boxes`] of `boxes`), which
/// holds its segments' boxes, is a lower bound of theirs. Any segment's computed `d²` is an
/// upper bound of the minimum: the one of the segment with the smallest bound in the block with
/// the smallest bound is taken first, then the smallest found so far. A block or segment whose
/// bound exceeds it cannot attain the minimum and is skipped; the others are evaluated in order
/// with the strict `<` of the full search, which selects the same (first) minimal segment with
/// the same computed values. A NaN bound skips nothing, and a NaN `d²` bounds nothing.
#[allow(clippy::type_complexity)]
fn nearest_on_polyline(
    q: Vector2<f64>,
    segments: &[(usize, Vector2<f64>, Vector2<f64>, f64)],
    boxes: &[[f64; 4]],
    blocks: &[[f64; 4]],
    bounds: &mut Vec<f64>,
) -> Option<(f64, usize, f64, Vector2<f64>)> {
    let point_on = |&(_, a, ab, len2): &(usize, Vector2<f64>, Vector2<f64>, f64)| {
        let t = if len2 > 0.0 {
            ((q - a).dot(&ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let c = a + ab * t;
        ((q - c).norm_squared(), t, c)
    };
    bounds.clear();
    bounds.extend(blocks.iter().map(|b| box_bound(b, q)));
    let (first_block, _) = bounds
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    let block_of = |b: usize| b * SEGMENT_BLOCK..((b + 1) * SEGMENT_BLOCK).min(segments.len());
    let first = block_of(first_block)
        .min_by(|&x, &y| box_bound(&boxes[x], q).total_cmp(&box_bound(&boxes[y], q)))?;
    // `min` keeps the other operand where one is NaN: a NaN d² leaves the limit at ∞
    let mut limit = f64::INFINITY.min(point_on(&segments[first]).0);
    let mut best: Option<(f64, usize, f64, Vector2<f64>)> = None;
    let mut best_d2 = f64::INFINITY;
    for (b, &block_bound) in bounds.iter().enumerate() {
        if block_bound > limit {
            continue;
        }
        for i in block_of(b) {
            if box_bound(&boxes[i], q) > limit {
                continue;
            }
            let seg = &segments[i];
            let (d2, t, c) = point_on(seg);
            if d2 < best_d2 {
                best_d2 = d2;
                limit = limit.min(d2);
                best = Some((d2, seg.0, t, c));
            }
        }
    }
    best
}

/// A height the cameras do not see: the surface felt by the contact-guarded descent under the
/// grasp point, plus the DLO's radius. [`refine_with_height`] holds the spline's height where
/// [`HeightAt`] says to `z_m` by the quadratic prior `((z − z_m)/σ)²`, in the objective's units:
/// one σ off costs what one pixel of one view's mean projection distance does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightPrior {
    /// Which height is held.
    pub at: HeightAt,
    /// The height it is held to (m, world z).
    pub z_m: f64,
    /// The height's uncertainty (m, 1 σ).
    pub sigma_m: f64,
}

/// Which height of the spline a [`HeightPrior`] holds; each is linear in the control points'
/// heights, so the prior's gradient and Hessian are exact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeightAt {
    /// The height at one spline parameter (the grasp point's, where the surface was felt).
    Parameter(f64),
    /// The mean height of each stage's samples: the support plane's `z̄` (the table under the
    /// grasp point is the table under the whole DLO; the plane's bounded loss leaves a crossing
    /// free to rise).
    Mean,
}

/// A [`HeightPrior`] over one stage's samples: `w (Σ c_k z_k − z₀)²`.
struct HeldHeight {
    /// The held height's nonzero weights `(k, c_k)` over the control points' heights.
    weights: Vec<(usize, f64)>,
    /// The height it is held to (m).
    z0: f64,
    /// `1/σ²`.
    w: f64,
}

struct RefineCost<'a> {
    camera: &'a Camera,
    /// The height prior, when one is held ([`RefineCost::hold_height`]).
    height: Option<HeldHeight>,
    views: Vec<ViewTerm<'a>>,
    bases: Vec<BasisEval>,
    /// Every `coverage_stride`-th sample (and the last) forms the coverage polyline.
    coverage_stride: usize,
    anchor: Vec<Point3<f64>>,
    length0: f64,
    mode: Mode,
    config: RefineConfig,
    scratch: RefCell<Scratch>,
}

fn samples_of(bases: &[BasisEval], ctrl: &[Point3<f64>], out: &mut Vec<Point3<f64>>) {
    out.clear();
    out.extend(bases.iter().map(|b| {
        let mut p = Vector3::zeros();
        for (j, w) in b.values[0].iter().enumerate() {
            p += ctrl[b.first + j].coords * *w;
        }
        Point3::from(p)
    }));
}

fn polyline_length(points: &[Point3<f64>]) -> f64 {
    points.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

impl RefineCost<'_> {
    fn n_samples(&self) -> usize {
        self.bases.len()
    }

    fn unpack(&self, x: &[f64], ctrl: &mut Vec<Point3<f64>>) {
        ctrl.clear();
        match self.mode {
            Mode::Rigid => {
                let t = Vector3::new(x[0], x[1], x[2]);
                ctrl.extend(self.anchor.iter().map(|c| c + t));
            }
            Mode::Free => {
                ctrl.extend(x.chunks_exact(3).map(|c| Point3::new(c[0], c[1], c[2])));
            }
        }
    }

    /// Mean projection distance (px) over the visible samples of all views.
    fn chamfer_px(&self, ctrl: &[Point3<f64>]) -> f64 {
        let mut points = Vec::new();
        samples_of(&self.bases, ctrl, &mut points);
        let (mut sum, mut n) = (0.0, 0usize);
        for view in &self.views {
            for (p, _) in points.iter().zip(&view.visible).filter(|(_, &v)| v) {
                let pc = Point3::from(view.rot * p.coords + view.trans);
                if let Some(uv) = self.camera.project_pinhole(&pc) {
                    sum += sample_bilinear(view.distance, uv.x, uv.y).value;
                    n += 1;
                }
            }
        }
        if n == 0 {
            0.0
        } else {
            sum / n as f64
        }
    }
}

impl Objective for RefineCost<'_> {
    fn evaluate(&self, x: &[f64], grad: &mut [f64]) -> f64 {
        self.cost_gradient_hessian(x, grad, None)
    }
}

impl GaussNewton for RefineCost<'_> {
    fn linearize(&self, x: &[f64], grad: &mut [f64], hessian: &mut DMatrix<f64>) -> f64 {
        self.cost_gradient_hessian(x, grad, Some(hessian))
    }
}

impl RefineCost<'_> {
    /// The objective at `x`, its gradient into `grad` and, when `hessian` is given, its
    /// Gauss–Newton Hessian into it. The value and gradient do not depend on whether the Hessian
    /// is asked for (its sums are separate), bit for bit.
    fn cost_gradient_hessian(
        &self,
        x: &[f64],
        grad: &mut [f64],
        hessian: Option<&mut DMatrix<f64>>,
    ) -> f64 {
        let mut guard = self.scratch.borrow_mut();
        let s = &mut *guard;
        self.unpack(x, &mut s.ctrl);
        samples_of(&self.bases, &s.ctrl, &mut s.points);
        let ns = self.n_samples();
        s.grad_points.clear();
        s.grad_points.resize(ns, Vector3::zeros());
        s.grad_ctrl.clear();
        s.grad_ctrl.resize(s.ctrl.len(), Vector3::zeros());
        let cfg = &self.config;
        let mut total = 0.0;
        let want_h = hessian.is_some();
        let h = &mut s.hessian;
        if want_h {
            h.points.clear();
            h.points.resize(ns, Matrix3::zeros());
        }

        // Projection term.
        let tau = cfg.robust_scale_px;
        for view in &self.views {
            if view.n_visible == 0 {
                continue;
            }
            let coef = view.weight / view.n_visible as f64;
            for (j, p) in s.points.iter().enumerate() {
                if !view.visible[j] {
                    continue;
                }
                let pc = Point3::from(view.rot * p.coords + view.trans);
                let Some((uv, jac)) = (pc.z > MIN_VIEW_DEPTH_M)
                    .then(|| self.camera.project_pinhole_with_jacobian(&pc))
                    .flatten()
                else {
                    // Behind the camera: a constant cost, no pull (the stage started with it visible).
                    total += coef * 100.0;
                    continue;
                };
                let sample = sample_bilinear(view.distance, uv.x, uv.y);
                let (value, slope) = if tau > 0.0 {
                    (
                        tau * (sample.value / tau).ln_1p(),
                        1.0 / (1.0 + sample.value / tau),
                    )
                } else {
                    (sample.value, 1.0)
                };
                total += coef * value;
                let g_uv = Vector2::new(sample.d_du, sample.d_dv) * (coef * slope);
                s.grad_points[j] += view.rot.transpose() * (jac.transpose() * g_uv);
                if want_h {
                    let a = view.rot.transpose()
                        * (jac.transpose() * Vector2::new(sample.d_du, sample.d_dv));
                    let w = coef * slope / sample.value.max(GN_MIN_DISTANCE_PX);
                    h.points[j] += a * a.transpose() * w;
                }
            }
        }

        // Coverage term: skeleton pixels to the projected polyline through every
        // `coverage_stride`-th sample and the last (the Hessian's chain below uses them too).
        let coverage_idx: Vec<usize> = if cfg.lambda_coverage > 0.0 {
            let mut idx: Vec<usize> = (0..ns).step_by(self.coverage_stride).collect();
            if idx.last() != Some(&(ns - 1)) {
                idx.push(ns - 1);
            }
            idx
        } else {
            Vec::new()
        };
        if cfg.lambda_coverage > 0.0 {
            let tau_c = cfg.coverage_scale_px;
            let idx = &coverage_idx;
            if want_h {
                h.cross.clear();
                h.cross.resize(idx.len() - 1, Matrix3::zeros());
            }
            for view in &self.views {
                if view.skeleton.is_empty() {
                    continue;
                }
                s.projected.clear();
                s.projected.extend(idx.iter().map(|&j| {
                    let pc = Point3::from(view.rot * s.points[j].coords + view.trans);
                    if pc.z <= MIN_VIEW_DEPTH_M {
                        return None;
                    }
                    self.camera
                        .project_pinhole_with_jacobian(&pc)
                        .map(|(uv, jac)| (uv.coords, jac * view.rot))
                }));
                // The polyline's segments between projected samples, once per view.
                s.segments.clear();
                s.boxes.clear();
                for k in 0..s.projected.len().saturating_sub(1) {
                    if let (Some((a, _)), Some((b, _))) = (&s.projected[k], &s.projected[k + 1]) {
                        let ab = b - a;
                        s.segments.push((k, *a, ab, ab.norm_squared()));
                        // the computed end a + ab·1, which need not be b
                        let e = a + ab;
                        s.boxes
                            .push([a.x.min(e.x), a.y.min(e.y), a.x.max(e.x), a.y.max(e.y)]);
                    }
                }
                block_boxes(&s.boxes, &mut s.blocks);
                let coef = cfg.lambda_coverage * view.weight / view.skeleton.len() as f64;
                if want_h {
                    h.segment.clear();
                    h.segment.resize(idx.len() - 1, [Matrix2::zeros(); 3]);
                }
                for &(qu, qv) in view.skeleton {
                    let q = Vector2::new(qu, qv);
                    // Nearest point on the polyline.
                    let best =
                        nearest_on_polyline(q, &s.segments, &s.boxes, &s.blocks, &mut s.bounds);
                    let Some((d2, k, t, c)) = best else { continue };
                    // Geman–McClure τ d²/(d² + τ²): a skeleton pixel far from the spline (another
                    // part of the DLO that the spline does not reach yet, a blob) pulls with a
                    // force that vanishes like 1/d³ instead of growing the projection towards it.
                    let t2 = tau_c * tau_c;
                    total += coef * tau_c * d2 / (d2 + t2);
                    // d/dc of τ d²/(d² + τ²) = 2 τ³ (c − q) / (d² + τ²)²
                    let g_c = (c - q) * (coef * 2.0 * tau_c * t2 / ((d2 + t2) * (d2 + t2)));
                    if let (Some((_, ma)), Some((_, mb))) = (&s.projected[k], &s.projected[k + 1]) {
                        s.grad_points[idx[k]] += ma.transpose() * (g_c * (1.0 - t));
                        s.grad_points[idx[k + 1]] += mb.transpose() * (g_c * t);
                    }
                    if want_h {
                        let w = coef * 2.0 * tau_c * t2 / ((d2 + t2) * (d2 + t2));
                        // point-to-line inside the segment (sliding along it changes nothing to
                        // first order), point-to-point at its clamped ends
                        let p = if t > 0.0 && t < 1.0 && d2 > 1e-12 {
                            let n = (c - q) / d2.sqrt();
                            n * n.transpose()
                        } else {
                            Matrix2::identity()
                        } * w;
                        let acc = &mut h.segment[k];
                        acc[0] += p * ((1.0 - t) * (1.0 - t));
                        acc[1] += p * ((1.0 - t) * t);
                        acc[2] += p * (t * t);
                    }
                }
                if want_h {
                    for (k, acc) in h.segment.iter().enumerate() {
                        if let (Some((_, ma)), Some((_, mb))) =
                            (&s.projected[k], &s.projected[k + 1])
                        {
                            h.points[idx[k]] += ma.transpose() * acc[0] * ma;
                            h.cross[k] += ma.transpose() * acc[1] * mb;
                            h.points[idx[k + 1]] += mb.transpose() * acc[2] * mb;
                        }
                    }
                }
            }
        }

        // Length-loss term.
        if cfg.lambda_length > 0.0 && self.length0 > 0.0 {
            let length = polyline_length(&s.points);
            let deficit = 1.0 - length / self.length0;
            if deficit > 0.0 {
                total += cfg.lambda_length * deficit * deficit;
                let d_length = -2.0 * cfg.lambda_length * deficit / self.length0;
                for j in 0..ns.saturating_sub(1) {
                    let seg = s.points[j + 1] - s.points[j];
                    let n = seg.norm();
                    if n > 0.0 {
                        let dir = seg / n * d_length;
                        s.grad_points[j + 1] += dir;
                        s.grad_points[j] -= dir;
                    }
                }
                if want_h {
                    h.length.clear();
                    h.length.resize(ns, Vector3::zeros());
                    for j in 0..ns.saturating_sub(1) {
                        let seg = s.points[j + 1] - s.points[j];
                        let n = seg.norm();
                        if n > 0.0 {
                            h.length[j + 1] += seg / n;
                            h.length[j] -= seg / n;
                        }
                    }
                    h.length_ctrl.clear();
                    h.length_ctrl.resize(3 * s.ctrl.len(), 0.0);
                    for (g, b) in h.length.iter().zip(&self.bases) {
                        for (i, w) in b.values[0].iter().enumerate() {
                            for d in 0..3 {
                                h.length_ctrl[3 * (b.first + i) + d] += g[d] * w;
                            }
                        }
                    }
                }
            }
        }

        // Support-plane term: (λ/n) Σ ρ(z_j − z̄), ρ(e) = ln(1 + e²/σ²) (a sample σ off the plane
        // costs λ ln 2 / n, like a pixel of the other terms), z̄ the samples' mean height;
        // dC/dz_k = (λ/n) (ρ'(e_k) − mean ρ').
        let mut plane_weights = Vec::new();
        if cfg.lambda_plane > 0.0 && ns > 1 {
            let sigma2 = cfg.plane_scale_m * cfg.plane_scale_m;
            let mean_z = s.points.iter().map(|p| p.z).sum::<f64>() / ns as f64;
            let coef = cfg.lambda_plane / ns as f64;
            let slopes: Vec<f64> = s
                .points
                .iter()
                .map(|p| {
                    let e = p.z - mean_z;
                    total += coef * (e * e / sigma2).ln_1p();
                    2.0 * e / (sigma2 + e * e)
                })
                .collect();
            let mean_slope = slopes.iter().sum::<f64>() / ns as f64;
            for (g, slope) in s.grad_points.iter_mut().zip(&slopes) {
                g.z += coef * (slope - mean_slope);
            }
            if want_h {
                // Gauss–Newton: (λ/n) Σ_j w_j a_j a_jᵀ, a_j = ∂e_j/∂z = δ_j − 1/n, w_j = ρ'(e)/e
                plane_weights = s
                    .points
                    .iter()
                    .map(|p| {
                        let e = p.z - mean_z;
                        coef * 2.0 / (sigma2 + e * e)
                    })
                    .collect();
            }
        }

        // Chain sample gradients to control points; add the curvature term on the way.
        let curve_coef = cfg.lambda_curve / ns as f64;
        for (j, b) in self.bases.iter().enumerate() {
            let mut g2 = Vector3::zeros();
            if curve_coef > 0.0 {
                for (i, w) in b.values[2].iter().enumerate() {
                    g2 += s.ctrl[b.first + i].coords * *w;
                }
                total += curve_coef * g2.norm_squared();
            }
            for i in 0..4 {
                let k = b.first + i;
                s.grad_ctrl[k] +=
                    s.grad_points[j] * b.values[0][i] + g2 * (2.0 * curve_coef * b.values[2][i]);
            }
        }

        // Drift term.
        let drift_coef = cfg.lambda_drift / s.ctrl.len() as f64;
        for (k, (c, c0)) in s.ctrl.iter().zip(&self.anchor).enumerate() {
            let d = c - c0;
            total += drift_coef * d.norm_squared();
            s.grad_ctrl[k] += d * (2.0 * drift_coef);
        }

        // Height prior: w (z − z₀)², z = Σ c_k z_k linear in the control points' heights.
        if let Some(HeldHeight { weights, z0, w }) = &self.height {
            let z: f64 = weights.iter().map(|&(k, c)| c * s.ctrl[k].z).sum();
            let e = z - z0;
            total += w * e * e;
            for &(k, c) in weights {
                s.grad_ctrl[k].z += 2.0 * w * e * c;
            }
        }

        if let Some(out) = hessian {
            let nc = s.ctrl.len();
            h.ctrl.resize_mut(3 * nc, 3 * nc, 0.0);
            h.ctrl.fill(0.0);
            // the samples' own blocks and the curvature term (exact: quadratic in the points)
            for (b, hp) in self.bases.iter().zip(&h.points) {
                for i in 0..4 {
                    for l in 0..4 {
                        let block = hp * (b.values[0][i] * b.values[0][l])
                            + Matrix3::identity()
                                * (2.0 * curve_coef * b.values[2][i] * b.values[2][l]);
                        add_block(&mut h.ctrl, b.first + i, b.first + l, &block);
                    }
                }
            }
            // the coverage segments' blocks between their end samples
            for (k, hc) in h
                .cross
                .iter()
                .enumerate()
                .take(coverage_idx.len().saturating_sub(1))
            {
                let (ba, bb) = (
                    &self.bases[coverage_idx[k]],
                    &self.bases[coverage_idx[k + 1]],
                );
                for i in 0..4 {
                    for l in 0..4 {
                        let block = hc * (ba.values[0][i] * bb.values[0][l]);
                        add_block(&mut h.ctrl, ba.first + i, bb.first + l, &block);
                        add_block(&mut h.ctrl, bb.first + l, ba.first + i, &block.transpose());
                    }
                }
            }
            // the support plane, on the heights: Σ_j w_j (b_j − b̄)(b_j − b̄)ᵀ with b_j sample
            // j's basis weights over the control points and b̄ their mean
            if !plane_weights.is_empty() {
                let n = self.bases.len() as f64;
                let mut mean_basis = vec![0.0; nc];
                let mut weighted_basis = vec![0.0; nc];
                let w_total: f64 = plane_weights.iter().sum();
                for (b, w) in self.bases.iter().zip(&plane_weights) {
                    for (i, v) in b.values[0].iter().enumerate() {
                        mean_basis[b.first + i] += v / n;
                        weighted_basis[b.first + i] += w * v;
                    }
                    for i in 0..4 {
                        for l in 0..4 {
                            let (k, m) = (b.first + i, b.first + l);
                            h.ctrl[(3 * k + 2, 3 * m + 2)] += w * b.values[0][i] * b.values[0][l];
                        }
                    }
                }
                for k in 0..nc {
                    for m in 0..nc {
                        h.ctrl[(3 * k + 2, 3 * m + 2)] += w_total * mean_basis[k] * mean_basis[m]
                            - mean_basis[k] * weighted_basis[m]
                            - weighted_basis[k] * mean_basis[m];
                    }
                }
            }
            // the length loss, while short: 2λ/L₀² ∇L∇Lᵀ
            if cfg.lambda_length > 0.0
                && self.length0 > 0.0
                && 1.0 - polyline_length(&s.points) / self.length0 > 0.0
            {
                let g = nalgebra::DVector::from_column_slice(&h.length_ctrl);
                h.ctrl +=
                    &g * g.transpose() * (2.0 * cfg.lambda_length / (self.length0 * self.length0));
            }
            for i in 0..3 * nc {
                h.ctrl[(i, i)] += 2.0 * drift_coef;
            }
            // the height prior: exact, 2w c cᵀ on the heights
            if let Some(HeldHeight { weights, w, .. }) = &self.height {
                for &(k, ck) in weights {
                    for &(m, cm) in weights {
                        h.ctrl[(3 * k + 2, 3 * m + 2)] += 2.0 * w * ck * cm;
                    }
                }
            }
            match self.mode {
                Mode::Rigid => {
                    // x moves every control point alike: the sum of all blocks
                    let mut sum = Matrix3::zeros();
                    for k in 0..nc {
                        for l in 0..nc {
                            sum += h.ctrl.fixed_view::<3, 3>(3 * k, 3 * l);
                        }
                    }
                    out.resize_mut(3, 3, 0.0);
                    out.copy_from(&sum);
                }
                Mode::Free => {
                    out.resize_mut(3 * nc, 3 * nc, 0.0);
                    out.copy_from(&h.ctrl);
                }
            }
        }

        match self.mode {
            Mode::Rigid => {
                let sum: Vector3<f64> = s.grad_ctrl.iter().sum();
                grad[..3].copy_from_slice(sum.as_slice());
            }
            Mode::Free => {
                for (k, g) in s.grad_ctrl.iter().enumerate() {
                    grad[3 * k..3 * k + 3].copy_from_slice(g.as_slice());
                }
            }
        }
        total
    }
}

fn uniform_params(spline: &BSpline, n: usize) -> Vec<f64> {
    let (u0, u1) = spline.domain();
    (0..n)
        .map(|j| u0 + (u1 - u0) * j as f64 / (n - 1) as f64)
        .collect()
}

impl RefineCost<'_> {
    /// Holds the height `prior` names in this cost ([`HeightAt`] over this stage's samples).
    fn hold_height(&mut self, spline: &BSpline, prior: &HeightPrior) {
        let mut c = vec![0.0; spline.control_points().len()];
        let mut add = |b: &BasisEval, scale: f64| {
            for (i, v) in b.values[0].iter().enumerate() {
                c[b.first + i] += v * scale;
            }
        };
        match prior.at {
            HeightAt::Parameter(u) => add(&spline.basis(u), 1.0),
            HeightAt::Mean => {
                let n = self.bases.len().max(1) as f64;
                for b in &self.bases {
                    add(b, 1.0 / n);
                }
            }
        }
        self.height = Some(HeldHeight {
            weights: c
                .into_iter()
                .enumerate()
                .filter(|&(_, c)| c != 0.0)
                .collect(),
            z0: prior.z_m,
            w: 1.0 / (prior.sigma_m * prior.sigma_m),
        });
    }
}

fn build_cost<'a>(
    spline: &BSpline,
    anchor: &[Point3<f64>],
    camera: &'a Camera,
    views: &[RefineView<'a>],
    config: &RefineConfig,
    stage: &StageConfig,
    mode: Mode,
) -> RefineCost<'a> {
    let ns = stage.samples.max(2);
    let bases: Vec<BasisEval> = uniform_params(spline, ns)
        .iter()
        .map(|&u| spline.basis(u))
        .collect();
    let mut start_points = Vec::new();
    samples_of(&bases, spline.control_points(), &mut start_points);
    let mut anchor_points = Vec::new();
    samples_of(&bases, anchor, &mut anchor_points);
    let n = views.len();
    let raw_weights: Vec<f64> = (0..n)
        .map(|l| config.view_decay.powi((n - 1 - l) as i32))
        .collect();
    let w_total: f64 = raw_weights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let (w, h) = (camera.width() as f64 - 1.0, camera.height() as f64 - 1.0);
    let terms = views
        .iter()
        .zip(&raw_weights)
        .map(|(view, &wl)| {
            let iso = view.camera_from_world.isometry();
            let rot = *iso.rotation.to_rotation_matrix().matrix();
            let trans = iso.translation.vector;
            let visible: Vec<bool> = start_points
                .iter()
                .map(|p| {
                    let pc = Point3::from(rot * p.coords + trans);
                    pc.z > MIN_VIEW_DEPTH_M
                        && camera
                            .project_pinhole(&pc)
                            .is_some_and(|uv| uv.x >= 0.0 && uv.y >= 0.0 && uv.x <= w && uv.y <= h)
                })
                .collect();
            let n_visible = visible.iter().filter(|&&v| v).count();
            ViewTerm {
                rot,
                trans,
                distance: view.skeleton_distance,
                skeleton: view.skeleton_pixels,
                weight: wl / w_total,
                visible,
                n_visible,
            }
        })
        .collect();
    RefineCost {
        camera,
        height: None,
        views: terms,
        coverage_stride: ns.div_ceil(40).max(1),
        length0: polyline_length(&anchor_points),
        anchor: anchor.to_vec(),
        mode,
        config: *config,
        scratch: RefCell::new(Scratch {
            points: Vec::with_capacity(ns),
            grad_points: Vec::with_capacity(ns),
            ctrl: Vec::with_capacity(anchor.len()),
            grad_ctrl: Vec::with_capacity(anchor.len()),
            projected: Vec::with_capacity(64),
            segments: Vec::with_capacity(64),
            boxes: Vec::with_capacity(64),
            blocks: Vec::with_capacity(8),
            bounds: Vec::with_capacity(8),
            hessian: Hessian::default(),
        }),
        bases,
    }
}

/// A stage's minimisation with `config`'s solver, at most `max_iters` iterations or trial
/// steps; Levenberg–Marquardt also ends once it has stalled (`lm_stall_rel`).
fn solve(cost: &RefineCost<'_>, x0: Vec<f64>, max_iters: u64, config: &RefineConfig) -> Solution {
    match config.solver {
        RefineSolver::Lbfgs => minimize(cost, x0, max_iters),
        RefineSolver::LevenbergMarquardt => {
            minimize_lm_until(cost, x0, max_iters, Stall::after(config.lm_stall_rel))
        }
    }
}

/// Refines `spline` against `views` (rectified `camera`), rigid → coarse → fine (thesis 4.4).
/// Views are in capture order; the last is the newest (weight 1).
pub fn refine(
    spline: &BSpline,
    camera: &Camera,
    views: &[RefineView<'_>],
    config: &RefineConfig,
) -> (BSpline, RefineReport) {
    refine_with_height(spline, camera, views, config, None)
}

/// [`refine`] with the objective's terms and, when given, the height prior `height` in every
/// stage.
pub fn refine_with_height(
    spline: &BSpline,
    camera: &Camera,
    views: &[RefineView<'_>],
    config: &RefineConfig,
    height: Option<&HeightPrior>,
) -> (BSpline, RefineReport) {
    let anchor: Vec<Point3<f64>> = spline.control_points().to_vec();
    let mut current = spline.clone();
    let mut report = RefineReport::default();

    // Rigid: translation only.
    let mut cost = build_cost(
        &current,
        &anchor,
        camera,
        views,
        config,
        &config.rigid,
        Mode::Rigid,
    );
    if let Some(prior) = height {
        cost.hold_height(&current, prior);
    }
    report.chamfer_before_px = cost.chamfer_px(current.control_points());
    let sol = solve(&cost, vec![0.0; 3], config.rigid.max_iters, config);
    let t = Vector3::new(sol.x[0], sol.x[1], sol.x[2]);
    for c in current.control_points_mut() {
        *c += t;
    }
    report.stages.push(StageReport {
        stage: "rigid",
        samples: config.rigid.samples,
        iterations: sol.iterations,
        evaluations: sol.evaluations,
        cost_start: sol.initial_cost,
        cost_end: sol.cost,
    });

    for (name, stage) in [("coarse", &config.coarse), ("fine", &config.fine)] {
        let mut cost = build_cost(&current, &anchor, camera, views, config, stage, Mode::Free);
        if let Some(prior) = height {
            cost.hold_height(&current, prior);
        }
        let x0: Vec<f64> = current
            .control_points()
            .iter()
            .flat_map(|c| [c.x, c.y, c.z])
            .collect();
        let sol = solve(&cost, x0, stage.max_iters, config);
        for (c, x) in current
            .control_points_mut()
            .iter_mut()
            .zip(sol.x.chunks_exact(3))
        {
            *c = Point3::new(x[0], x[1], x[2]);
        }
        report.stages.push(StageReport {
            stage: name,
            samples: stage.samples,
            iterations: sol.iterations,
            evaluations: sol.evaluations,
            cost_start: sol.initial_cost,
            cost_end: sol.cost,
        });
    }
    let cost = build_cost(
        &current,
        &anchor,
        camera,
        views,
        config,
        &config.rigid,
        Mode::Rigid,
    );
    report.chamfer_after_px = cost.chamfer_px(current.control_points());
    (current, report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use crate::config::Config;
    use crate::edt::distance_to_foreground;
    use crate::pose::look_at;
    use proptest::prelude::*;

    type ArcView = (
        Camera,
        Pose<CameraOptical, World>,
        Grid<f32>,
        Vec<(f64, f64)>,
    );

    /// A 320 × 240 camera, and the skeleton (a one-pixel curve, its distance map and its pixels)
    /// of an arc on the table z = 0 seen from `eye`.
    fn arc_view(eye: Point3<f64>) -> ArcView {
        let camera = Camera::new(320, 240, 250.0, 250.0, 160.0, 120.0, Distortion::NONE).unwrap();
        let camera_from_world = look_at(eye, Point3::new(0.0, 0.0, 0.0)).inverse();
        let mut mask = Grid::filled(320, 240, false);
        for i in 0..=2000 {
            let a = i as f64 / 2000.0 * 2.0;
            let p = Point3::new(0.1 * a.cos() - 0.05, 0.1 * a.sin() - 0.05, 0.0);
            let c = camera_from_world.transform_point(&p);
            if let Some(uv) = camera.project_pinhole(&c) {
                let (u, v) = (uv.x.round() as i64, uv.y.round() as i64);
                if mask.contains(u, v) {
                    mask.set(u as usize, v as usize, true);
                }
            }
        }
        let pixels = mask
            .foreground()
            .step_by(3)
            .map(|(u, v)| (u as f64, v as f64))
            .collect();
        (
            camera,
            camera_from_world,
            distance_to_foreground(&mask).unwrap(),
            pixels,
        )
    }

    /// An arc 4 mm above and beside the drawn one, with a wobble: every term is active.
    fn displaced_arc() -> BSpline {
        BSpline::clamped_uniform(
            (0..12)
                .map(|i| {
                    let a = i as f64 / 11.0 * 2.0;
                    Point3::new(
                        0.1 * a.cos() - 0.046,
                        0.1 * a.sin() - 0.05 + 0.002 * (5.0 * a).sin(),
                        0.004,
                    )
                })
                .collect(),
        )
        .unwrap()
    }

    /// A view from above the table looking up, away from it: no sample is visible in it.
    fn looking_away<'a>(dt: &'a Grid<f32>, px: &'a [(f64, f64)]) -> RefineView<'a> {
        RefineView {
            camera_from_world: look_at(Point3::new(0.0, 0.0, 0.4), Point3::new(0.0, 0.0, 1.0))
                .inverse(),
            skeleton_distance: dt,
            skeleton_pixels: px,
        }
    }

    fn flat(spline: &BSpline) -> Vec<f64> {
        spline
            .control_points()
            .iter()
            .flat_map(|c| [c.x, c.y, c.z])
            .collect()
    }

    #[test]
    fn the_support_plane_gradient_matches_central_differences_off_the_plane() {
        // no view sees the spline; a spline that rises 1–9 mm off its mean height
        let (camera, _, dt, px) = arc_view(Point3::new(0.0, -0.2, 0.4));
        let views = [looking_away(&dt, &px)];
        let mut spline = displaced_arc();
        for (i, c) in spline.control_points_mut().iter_mut().enumerate() {
            c.z += 0.001 * (i % 5) as f64 + 0.004 * (i as f64 * 0.7).sin();
        }
        let config = RefineConfig {
            lambda_length: 0.0,
            lambda_curve: 0.0,
            lambda_drift: 0.0,
            lambda_plane: 2.0,
            ..Config::default_config().refine
        };
        let anchor = spline.control_points().to_vec();
        let cost = build_cost(
            &spline,
            &anchor,
            &camera,
            &views,
            &config,
            &config.fine,
            Mode::Free,
        );
        let x = flat(&spline);
        let mut g = vec![0.0; x.len()];
        let value = cost.evaluate(&x, &mut g);
        assert!(value > 0.1, "{value}");
        let top = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for k in 0..x.len() {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += 1e-7;
            xm[k] -= 1e-7;
            let mut scratch = vec![0.0; x.len()];
            let fd = (cost.evaluate(&xp, &mut scratch) - cost.evaluate(&xm, &mut scratch)) / 2e-7;
            assert!(
                (fd - g[k]).abs() <= 1e-5 * top,
                "{k}: {fd} against {}",
                g[k]
            );
            if k % 3 != 2 {
                assert_eq!(g[k], 0.0, "only heights are pulled");
            }
        }
        // the pull flattens: a Gauss–Newton step lowers the cost
        let mut h = DMatrix::zeros(x.len(), x.len());
        cost.linearize(&x, &mut g, &mut h);
        let lm = crate::solver::minimize_lm(&cost, x.clone(), 10);
        assert!(lm.cost < value / 10.0, "{lm:?}");
    }

    #[test]
    fn the_hessian_leaves_value_and_gradient_bit_for_bit_and_is_symmetric_and_positive() {
        let views: Vec<_> = [Point3::new(0.0, -0.2, 0.4), Point3::new(0.15, 0.1, 0.35)]
            .into_iter()
            .map(arc_view)
            .collect();
        let refine_views: Vec<RefineView<'_>> = views
            .iter()
            .map(|(_, pose, dt, px)| RefineView {
                camera_from_world: *pose,
                skeleton_distance: dt,
                skeleton_pixels: px,
            })
            .collect();
        let spline = displaced_arc();
        let config = Config::default_config().refine;
        for (mode, stage) in [(Mode::Free, &config.fine), (Mode::Rigid, &config.rigid)] {
            let anchor: Vec<_> = spline
                .control_points()
                .iter()
                .map(|c| c + Vector3::new(0.0, 0.0, 0.001))
                .collect();
            let cost = build_cost(
                &spline,
                &anchor,
                &views[0].0,
                &refine_views,
                &config,
                stage,
                mode,
            );
            let x = if mode == Mode::Free {
                flat(&spline)
            } else {
                vec![0.001, -0.002, 0.0005]
            };
            let (mut g0, mut g1) = (vec![0.0; x.len()], vec![0.0; x.len()]);
            let mut h = DMatrix::zeros(1, 1);
            let v0 = cost.evaluate(&x, &mut g0);
            let v1 = cost.linearize(&x, &mut g1, &mut h);
            assert_eq!(v0.to_bits(), v1.to_bits());
            assert!(g0.iter().zip(&g1).all(|(a, b)| a.to_bits() == b.to_bits()));
            assert_eq!(h.shape(), (x.len(), x.len()));
            assert!(
                (&h - h.transpose()).amax() <= 1e-9 * h.amax(),
                "not symmetric"
            );
            let eigen = h.clone().symmetric_eigen().eigenvalues;
            assert!(
                eigen.min() > 0.0,
                "{mode:?}: not positive definite: {eigen}"
            );
            // the projection and coverage terms are there: more than the drift's 2λ/n alone
            assert!(h.amax() > 100.0 * 2.0 * config.lambda_drift, "{}", h.amax());
        }
    }

    #[test]
    fn the_hessian_of_the_quadratic_terms_and_of_the_plane_on_it_is_exact() {
        // a camera that sees none of the spline: only the curvature and drift terms are left
        let (camera, _, dt, px) = arc_view(Point3::new(0.0, -0.2, 0.4));
        let views = [looking_away(&dt, &px)];
        let spline = displaced_arc();
        let anchor: Vec<_> = spline
            .control_points()
            .iter()
            .map(|c| c + Vector3::new(0.002, 0.0, -0.001))
            .collect();
        // and no length loss, whose one-sided kink sits at the start (the anchor is as long); the
        // support plane, with every sample on it (the arc is flat): its loss is quadratic there
        let config = RefineConfig {
            lambda_length: 0.0,
            lambda_plane: 1.0,
            ..Config::default_config().refine
        };
        let cost = build_cost(
            &spline,
            &anchor,
            &camera,
            &views,
            &config,
            &config.fine,
            Mode::Free,
        );
        assert_eq!(cost.views[0].n_visible, 0);
        let x = flat(&spline);
        let n = x.len();
        let mut g = vec![0.0; n];
        let mut h = DMatrix::zeros(n, n);
        cost.linearize(&x, &mut g, &mut h);
        // central differences of the gradient; exact for a quadratic up to rounding
        let step = 1e-6;
        for k in 0..n {
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[k] += step;
            xm[k] -= step;
            let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
            cost.evaluate(&xp, &mut gp);
            cost.evaluate(&xm, &mut gm);
            for i in 0..n {
                let fd = (gp[i] - gm[i]) / (2.0 * step);
                assert!(
                    (fd - h[(i, k)]).abs() <= 1e-5 * h.amax(),
                    "({i}, {k}): {fd} against {}",
                    h[(i, k)]
                );
            }
        }
        // translating every point alike costs only the drift: 2 λ_drift per axis
        let rigid = build_cost(
            &spline,
            &anchor,
            &camera,
            &views,
            &config,
            &config.rigid,
            Mode::Rigid,
        );
        let mut hr = DMatrix::zeros(3, 3);
        rigid.linearize(&[0.0; 3], &mut [0.0; 3], &mut hr);
        let expected = DMatrix::<f64>::identity(3, 3) * (2.0 * config.lambda_drift);
        assert!((&hr - expected).amax() < 1e-9, "{hr}");
    }

    #[test]
    fn the_height_prior_is_exact_in_gradient_and_hessian_and_holds_the_height() {
        // no view sees the spline: the curvature, drift and the prior are the whole objective
        let (camera, _, dt, px) = arc_view(Point3::new(0.0, -0.2, 0.4));
        let views = [looking_away(&dt, &px)];
        let spline = displaced_arc();
        let anchor = spline.control_points().to_vec();
        let config = RefineConfig {
            lambda_length: 0.0,
            lambda_plane: 0.0,
            ..Config::default_config().refine
        };
        // the height a prior holds, over a stage's samples of `spline`
        let held_height = |at: HeightAt, spline: &BSpline, stage: &StageConfig| match at {
            HeightAt::Parameter(u) => spline.point(u).z,
            HeightAt::Mean => {
                let cost = build_cost(spline, &anchor, &camera, &views, &config, stage, Mode::Free);
                let mut points = Vec::new();
                samples_of(&cost.bases, spline.control_points(), &mut points);
                points.iter().map(|p| p.z).sum::<f64>() / points.len() as f64
            }
        };
        for at in [HeightAt::Parameter(0.37), HeightAt::Mean] {
            let mut cost = build_cost(
                &spline,
                &anchor,
                &camera,
                &views,
                &config,
                &config.fine,
                Mode::Free,
            );
            let x = flat(&spline);
            let n = x.len();
            let (mut g0, mut h0) = (vec![0.0; n], DMatrix::zeros(n, n));
            let v0 = cost.linearize(&x, &mut g0, &mut h0);
            // held 3 mm below where it is, σ = 1 mm: the prior adds (3 mm / 1 mm)² = 9
            let sigma = 0.001;
            let z_m = held_height(at, &spline, &config.fine) - 0.003;
            let prior = HeightPrior {
                at,
                z_m,
                sigma_m: sigma,
            };
            cost.hold_height(&spline, &prior);
            let (mut g, mut h) = (vec![0.0; n], DMatrix::zeros(n, n));
            let v = cost.linearize(&x, &mut g, &mut h);
            assert!((v - v0 - 9.0).abs() < 1e-9, "{at:?}: {v} - {v0}");
            for k in 0..n {
                let (mut xp, mut xm) = (x.clone(), x.clone());
                xp[k] += 1e-7;
                xm[k] -= 1e-7;
                let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
                let fd = (cost.evaluate(&xp, &mut gp) - cost.evaluate(&xm, &mut gm)) / 2e-7;
                assert!(
                    (fd - g[k]).abs() <= 1e-6 * (1.0 + g[k].abs()),
                    "{at:?} {k}: {fd} against {}",
                    g[k]
                );
                if k % 3 != 2 {
                    assert_eq!(g[k], g0[k], "{at:?} {k}: the prior pulls heights only");
                }
                for i in 0..n {
                    let fd = (gp[i] - gm[i]) / 2e-7;
                    assert!(
                        (fd - h[(i, k)]).abs() <= 1e-5 * h.amax(),
                        "{at:?} ({i}, {k}): {fd} against {}",
                        h[(i, k)]
                    );
                }
            }
            // the whole refinement with that prior brings the height it holds to within a
            // fraction of σ; without it nothing moves the height
            let refine_views = [looking_away(&dt, &px)];
            let (held, _) =
                refine_with_height(&spline, &camera, &refine_views, &config, Some(&prior));
            let e = held_height(at, &held, &config.fine) - z_m;
            assert!(e.abs() < 0.2 * sigma, "{at:?}: {e}");
            let (free, _) = refine_with_height(&spline, &camera, &refine_views, &config, None);
            let e = held_height(at, &free, &config.fine) - held_height(at, &spline, &config.fine);
            assert!(e.abs() < 1e-6, "{at:?}: {e}");
        }
    }

    /// The search over all segments, as the coverage term did it before.
    fn nearest_brute(
        q: Vector2<f64>,
        segments: &[(usize, Vector2<f64>, Vector2<f64>, f64)],
    ) -> Option<(f64, usize, f64, Vector2<f64>)> {
        let mut best: Option<(f64, usize, f64, Vector2<f64>)> = None;
        let mut best_d2 = f64::INFINITY;
        for &(k, a, ab, len2) in segments {
            let t = if len2 > 0.0 {
                ((q - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = a + ab * t;
            let d2 = (q - c).norm_squared();
            if d2 < best_d2 {
                best_d2 = d2;
                best = Some((d2, k, t, c));
            }
        }
        best
    }

    fn bits(r: Option<(f64, usize, f64, Vector2<f64>)>) -> Option<(u64, usize, u64, u64, u64)> {
        r.map(|(d2, k, t, c)| (d2.to_bits(), k, t.to_bits(), c.x.to_bits(), c.y.to_bits()))
    }

    fn check(points: &[(f64, f64)], queries: &[(f64, f64)]) {
        let mut segments = Vec::new();
        let mut boxes = Vec::new();
        for (k, w) in points.windows(2).enumerate() {
            let (a, b) = (Vector2::new(w[0].0, w[0].1), Vector2::new(w[1].0, w[1].1));
            let ab = b - a;
            segments.push((k, a, ab, ab.norm_squared()));
            let e = a + ab;
            boxes.push([a.x.min(e.x), a.y.min(e.y), a.x.max(e.x), a.y.max(e.y)]);
        }
        let (mut blocks, mut bounds) = (Vec::new(), Vec::new());
        block_boxes(&boxes, &mut blocks);
        for &(u, v) in queries {
            let q = Vector2::new(u, v);
            assert_eq!(
                bits(nearest_on_polyline(
                    q,
                    &segments,
                    &boxes,
                    &blocks,
                    &mut bounds
                )),
                bits(nearest_brute(q, &segments)),
                "q = {q:?}"
            );
        }
    }

    #[test]
    fn pruned_search_matches_the_full_search_on_ties() {
        // a square traced twice, a repeated point, and queries on vertices, edges and centres
        let points = [
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (0.0, 10.0),
            (0.0, 0.0),
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
        ];
        let queries: Vec<(f64, f64)> = (-3..=13)
            .flat_map(|u| (-3..=13).map(move |v| (u as f64, v as f64)))
            .chain([(5.0, 5.0), (0.1, 0.1), (f64::NAN, 1.0)])
            .collect();
        check(&points, &queries);
        check(&[], &queries);
        check(&[(3.0, 4.0)], &queries);
        // a NaN and an infinite vertex (their segments' d² is NaN), in blocks of their own and
        // shared with finite segments
        let mut odd: Vec<(f64, f64)> = (0..20).map(|i| (f64::from(i), f64::from(i % 3))).collect();
        odd[3] = (f64::NAN, 1.0);
        odd[12] = (f64::INFINITY, 2.0);
        check(&odd, &queries);
    }

    proptest! {
        #[test]
        fn pruned_search_matches_the_full_search(
            points in prop::collection::vec((-50.0f64..700.0, -50.0f64..500.0), 0..45),
            grid_points in prop::collection::vec((0i32..20, 0i32..20), 0..20),
            queries in prop::collection::vec((-60.0f64..710.0, -60.0f64..510.0), 1..40),
            grid_queries in prop::collection::vec((-2i32..22, -2i32..22), 1..40),
        ) {
            check(&points, &queries);
            // on a coarse integer grid: many exact ties between segments
            let gp: Vec<(f64, f64)> = grid_points.iter().map(|&(u, v)| (f64::from(u), f64::from(v))).collect();
            let gq: Vec<(f64, f64)> = grid_queries.iter().map(|&(u, v)| (f64::from(u) * 0.5, f64::from(v) * 0.5)).collect();
            check(&gp, &gq);
        }
    }
}
