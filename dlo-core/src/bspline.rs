//! Clamped cubic B-spline curves in 3D: evaluation, derivatives, arc length, resampling and
//! closest points.
//!
//! The DLO centreline is modelled as a cubic B-spline `g(u) = Σ_i c_i B_{i,3}(u)` (thesis section
//! 3.5, Eq. 3.2) with an explicit, clamped knot vector `t_0 = … = t_3 < … < t_n = … = t_{n+3}`
//! (`n` control points, `n + 4` knots; docs/formats.md, "Conventions"). Clamping makes the curve start
//! at the first and end at the last control point, and the parameter domain is `[t_3, t_n]`.
//!
//! Why each part exists:
//! - [`BSpline::basis`] returns the four non-zero basis functions and their first two derivatives
//!   at `u` (de Boor's triangular scheme, The NURBS Book algorithm A2.3, on fixed-size arrays).
//!   Because `g` is linear in the control points, these numbers are also the Jacobians of `g`,
//!   `g'` and `g''` with respect to the control points, which is what the refinement (thesis
//!   section 4.4: Chamfer term on sampled points, curvature term on `g''`) differentiates. It is
//!   called ~10^5 times per optimisation, so it never allocates.
//! - Arc length (adaptive Gauss–Legendre per knot span) drives the evaluation protocol (thesis
//!   section 5.5: sample every 1 mm of arc length), the arc-length midpoint (the better grasp
//!   point) and equal-length resampling.
//! - [`BSpline::closest_point`] is the *global* closest point (coarse scan of every span, then
//!   golden-section and Newton refinement of every discrete local minimum), needed for the
//!   reconstruction-error metric and the grasp-point error.
//! - [`BSpline::parameter_midpoint`] is the thesis' grasp point, Eq. 4.5 (middle of the domain).
//!
//! ```
//! use dlo_core::bspline::BSpline;
//! use nalgebra::Point3;
//!
//! // Collinear, evenly spaced control points on uniform clamped knots: a straight line.
//! let ctrl: Vec<Point3<f64>> = (0..5).map(|i| Point3::new(i as f64, 0.0, 0.0)).collect();
//! let spline = BSpline::clamped_uniform(ctrl).unwrap();
//! assert!((spline.arc_length() - 4.0).abs() < 1e-12);
//! let mid = spline.point(spline.arc_length_midpoint());
//! assert!((mid.x - 2.0).abs() < 1e-9);
//! ```

use nalgebra::{Point3, Vector3};

/// Polynomial degree of every spline in this crate (cubic; thesis section 3.5).
pub const DEGREE: usize = 3;

/// Gauss–Legendre nodes on `[-1, 1]` (positive half; the rule is symmetric), 8-point rule.
const GL_NODES: [f64; 4] = [
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_3,
];
/// Gauss–Legendre weights matching [`GL_NODES`].
const GL_WEIGHTS: [f64; 4] = [
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_5,
    0.101_228_536_290_376_26,
];
/// Relative tolerance of the adaptive arc-length quadrature (difference between one 8-point rule
/// and two half-interval rules; the error of the accepted value is far below this).
const ARC_REL_TOL: f64 = 1e-11;
/// Maximum bisection depth of the adaptive quadrature.
const ARC_MAX_DEPTH: u32 = 40;
/// Maximum number of subdivisions of the adaptive quadrature per call (a safety cap).
const ARC_MAX_SUBDIVISIONS: usize = 2000;
/// Samples per non-empty knot span in the coarse scan of [`BSpline::closest_point`].
const CLOSEST_SAMPLES_PER_SPAN: usize = 16;
/// Panels per non-empty span of [`BSpline::resample_by_arc_length_tabulated`]'s arc-length
/// table: a panel is short enough that one 8-point Gauss–Legendre rule over a part of it is exact
/// to rounding for a cubic's speed, and the Hermite guess is within a Newton step of the point.
pub const ARC_PANELS: usize = 8;
/// Upper bound on the number of parameters [`BSpline::resample_by_arc_length`] returns.
pub const MAX_RESAMPLE: usize = 10_000_000;

/// Why a knot vector / control polygon pair is not a valid clamped cubic B-spline.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SplineError {
    /// A cubic spline needs at least 4 control points; pass more points.
    #[error("a cubic B-spline needs at least 4 control points, got {got}")]
    TooFewControlPoints {
        /// Number of control points given.
        got: usize,
    },
    /// The knot vector must have exactly `control points + 4` entries; rebuild it for this
    /// number of control points.
    #[error("expected {expected} knots (control points + 4), got {got}")]
    KnotCount {
        /// `control_points.len() + DEGREE + 1`.
        expected: usize,
        /// Number of knots given.
        got: usize,
    },
    /// Knots must be non-decreasing; `knots[index] < knots[index - 1]`. Sort the knots.
    #[error("knots decrease at index {index}")]
    KnotsDecreasing {
        /// First index whose knot is smaller than its predecessor.
        index: usize,
    },
    /// The knot vector is not clamped: its first 4 and its last 4 values must be equal.
    #[error("knot vector is not clamped (first 4 and last 4 knots must be equal)")]
    NotClamped,
    /// The parameter domain `[t_3, t_n]` is empty (all knots equal); spread the knots.
    #[error("parameter domain [t_3, t_n] is empty")]
    EmptyDomain,
    /// A knot or a control point coordinate is NaN or infinite; clean the input.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// `"knots"` or `"control_points"`.
        what: &'static str,
    },
}

/// The non-zero basis functions at one parameter and their derivatives.
///
/// The 4 non-zero basis functions at `u` are `first..first + 4`; `values[d][j]` is the `d`-th
/// derivative (`d` = 0, 1, 2) of basis function `first + j`. Since
/// `g(u) = Σ_j values[0][j] c[first + j]`, these are also the derivatives of `g`, `g'`, `g''`
/// with respect to the control points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasisEval {
    /// Index of the first non-zero basis function (the span index minus 3).
    pub first: usize,
    /// `values[d][j]`: `d`-th derivative with respect to `u` of basis function `first + j`.
    pub values: [[f64; 4]; 3],
}

/// Result of [`BSpline::closest_point`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPoint {
    /// Parameter of the closest point.
    pub u: f64,
    /// The closest point on the curve, `g(u)`.
    pub point: Point3<f64>,
    /// Euclidean distance from the query to `point` (m).
    pub distance: f64,
}

/// A clamped cubic B-spline curve in 3D with explicit knots and control points.
///
/// Invariants (checked by [`BSpline::new`]): at least 4 control points, `n + 4` non-decreasing
/// finite knots whose first 4 and last 4 values are equal, a non-empty domain, finite control
/// points. [`BSpline::control_points_mut`] lets an optimiser move the control points in place;
/// keeping them finite is then the caller's job.
#[derive(Debug, Clone, PartialEq)]
pub struct BSpline {
    knots: Vec<f64>,
    control_points: Vec<Point3<f64>>,
}

/// A part of a non-empty span in [`BSpline::resample_by_arc_length_tabulated`]'s table.
#[derive(Debug, Clone, Copy)]
struct Panel {
    /// The span's index (`[t_span, t_span+1)`).
    span: usize,
    /// Its parameter range.
    u0: f64,
    u1: f64,
    /// The arc length from the domain start to `u0`, and the panel's own.
    s0: f64,
    len: f64,
    /// The speed at `u0` and at `u1`.
    v0: f64,
    v1: f64,
}

/// Cumulative arc length over the non-empty spans, built once per resampling call.
struct ArcTable {
    /// `(t_i, t_{i+1})` of every non-empty span, in order.
    spans: Vec<(f64, f64)>,
    /// `cum[k]` = arc length from the domain start to the start of span `k`; one extra entry at
    /// the end holds the total length.
    cum: Vec<f64>,
}

impl ArcTable {
    fn total(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }
}

impl BSpline {
    /// Validates and wraps a knot vector and control points (see the type's invariants).
    pub fn new(knots: Vec<f64>, control_points: Vec<Point3<f64>>) -> Result<Self, SplineError> {
        let n = control_points.len();
        if n < DEGREE + 1 {
            return Err(SplineError::TooFewControlPoints { got: n });
        }
        let expected = n + DEGREE + 1;
        if knots.len() != expected {
            return Err(SplineError::KnotCount {
                expected,
                got: knots.len(),
            });
        }
        if knots.iter().any(|t| !t.is_finite()) {
            return Err(SplineError::NonFinite { what: "knots" });
        }
        if control_points
            .iter()
            .any(|p| p.coords.iter().any(|c| !c.is_finite()))
        {
            return Err(SplineError::NonFinite {
                what: "control_points",
            });
        }
        if let Some(index) = (1..knots.len()).find(|&i| knots[i] < knots[i - 1]) {
            return Err(SplineError::KnotsDecreasing { index });
        }
        let clamped_start = knots[..=DEGREE].iter().all(|&t| t == knots[0]);
        let clamped_end = knots[n..].iter().all(|&t| t == knots[n]);
        if !clamped_start || !clamped_end {
            return Err(SplineError::NotClamped);
        }
        if knots[DEGREE] >= knots[n] {
            return Err(SplineError::EmptyDomain);
        }
        Ok(Self {
            knots,
            control_points,
        })
    }

    /// A spline on the clamped knot vector on `[0, 1]` with uniform interior knots
    /// `j / (n − 3)`, `j = 1 … n − 4`.
    pub fn clamped_uniform(control_points: Vec<Point3<f64>>) -> Result<Self, SplineError> {
        let n = control_points.len();
        if n < DEGREE + 1 {
            return Err(SplineError::TooFewControlPoints { got: n });
        }
        let spans = (n - DEGREE) as f64;
        let mut knots = Vec::with_capacity(n + DEGREE + 1);
        knots.extend([0.0; DEGREE + 1]);
        knots.extend((1..n - DEGREE).map(|j| j as f64 / spans));
        knots.extend([1.0; DEGREE + 1]);
        Self::new(knots, control_points)
    }

    /// The full knot vector (`n + 4` values).
    pub fn knots(&self) -> &[f64] {
        &self.knots
    }

    /// The control points `c_0 … c_{n−1}`.
    pub fn control_points(&self) -> &[Point3<f64>] {
        &self.control_points
    }

    /// Mutable control points (for optimisers); the count cannot change.
    pub fn control_points_mut(&mut self) -> &mut [Point3<f64>] {
        &mut self.control_points
    }

    /// The parameter domain `(t_3, t_n)`.
    pub fn domain(&self) -> (f64, f64) {
        (self.knots[DEGREE], self.knots[self.control_points.len()])
    }

    /// `u` clamped into the domain; NaN maps to the domain start.
    fn clamp_param(&self, u: f64) -> f64 {
        let (a, b) = self.domain();
        if u.is_nan() {
            a
        } else {
            u.clamp(a, b)
        }
    }

    /// Index `i` of the span `[t_i, t_{i+1})` that holds `u` (already clamped), `3 ≤ i ≤ n − 1`;
    /// at the right end (and on empty spans) the last non-empty span at or before `u`.
    fn span(&self, u: f64) -> usize {
        let n = self.control_points.len();
        let k = self.knots.partition_point(|&t| t <= u);
        let mut span = k.saturating_sub(1).clamp(DEGREE, n - 1);
        while span > DEGREE && self.knots[span] >= self.knots[span + 1] {
            span -= 1;
        }
        span
    }

    /// First index and the derivatives `0..ND` of the 4 non-zero basis functions at `u`.
    ///
    /// `ND` ≤ 4 (the third derivative is the highest non-zero one of a cubic).
    pub(crate) fn basis_derivatives<const ND: usize>(&self, u: f64) -> (usize, [[f64; 4]; ND]) {
        let u = self.clamp_param(u);
        let span = self.span(u);
        (span - DEGREE, ders_basis::<ND>(&self.knots, span, u))
    }

    /// Cox–de Boor basis (thesis section 3.5) with first and second derivatives at `u`.
    ///
    /// `u` is clamped into the domain (NaN → domain start); at the right end the last non-empty
    /// span is used, so `g(t_n)` is the last control point.
    pub fn basis(&self, u: f64) -> BasisEval {
        let (first, values) = self.basis_derivatives::<3>(u);
        BasisEval { first, values }
    }

    /// `Σ_j w[j] c[first + j]` as a vector.
    fn combine(&self, first: usize, w: &[f64; 4]) -> Vector3<f64> {
        let mut acc = Vector3::zeros();
        for (j, wj) in w.iter().enumerate() {
            acc += self.control_points[first + j].coords * *wj;
        }
        acc
    }

    /// The curve point `g(u)` (u clamped into the domain).
    pub fn point(&self, u: f64) -> Point3<f64> {
        let (first, d) = self.basis_derivatives::<1>(u);
        Point3::from(self.combine(first, &d[0]))
    }

    /// The first derivative `g'(u)` (u clamped into the domain).
    pub fn derivative1(&self, u: f64) -> Vector3<f64> {
        let u = self.clamp_param(u);
        let span = self.span(u);
        self.combine(span - DEGREE, &first_derivative_basis(&self.knots, span, u))
    }

    /// The second derivative `g''(u)` (u clamped into the domain).
    pub fn derivative2(&self, u: f64) -> Vector3<f64> {
        let (first, d) = self.basis_derivatives::<3>(u);
        self.combine(first, &d[2])
    }

    /// Jumps `g'''(τ+) − g'''(τ−)` of the third derivative at each distinct interior knot value
    /// `τ` (in increasing order): the roughness measure FITPACK minimises (thesis section 3.5).
    /// Empty for a single polynomial piece.
    pub fn third_derivative_jumps(&self) -> Vec<Vector3<f64>> {
        let thirds: Vec<Vector3<f64>> = self
            .nonempty_spans()
            .map(|(_, lo, hi)| {
                let (first, d) = self.basis_derivatives::<4>(0.5 * (lo + hi));
                self.combine(first, &d[3])
            })
            .collect();
        thirds.windows(2).map(|w| w[1] - w[0]).collect()
    }

    /// `(i, t_i, t_{i+1})` for every non-empty span of the domain, in order.
    pub(crate) fn nonempty_spans(&self) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        let n = self.control_points.len();
        (DEGREE..n).filter_map(move |i| {
            let (lo, hi) = (self.knots[i], self.knots[i + 1]);
            (lo < hi).then_some((i, lo, hi))
        })
    }

    /// Speed `|g'(u)|`.
    fn speed(&self, u: f64) -> f64 {
        self.derivative1(u).norm()
    }

    /// [`BSpline::speed`] bit for bit, where `u` is expected in the non-empty span `i`
    /// (`[t_i, t_{i+1})`, `DEGREE ≤ i < n`): there `u` is inside the domain (its clamp is itself)
    /// and `span(u)` is `i`, so the search for the span is skipped; elsewhere (a node rounded
    /// onto the span's end, NaN) it is done.
    #[inline]
    fn speed_in_span(&self, i: usize, u: f64) -> f64 {
        if self.knots[i] <= u && u < self.knots[i + 1] {
            let d = first_derivative_basis(&self.knots, i, u);
            self.combine(i - DEGREE, &d).norm()
        } else {
            self.speed(u)
        }
    }

    /// 8-point Gauss–Legendre estimate of `∫_a^b |g'|`, `[a, b]` inside the non-empty span `i`.
    fn gauss_legendre(&self, i: usize, a: f64, b: f64) -> f64 {
        let c = 0.5 * (a + b);
        let h = 0.5 * (b - a);
        let mut sum = 0.0;
        for (x, w) in GL_NODES.iter().zip(GL_WEIGHTS.iter()) {
            sum += w * (self.speed_in_span(i, c - h * x) + self.speed_in_span(i, c + h * x));
        }
        sum * h
    }

    /// Adaptive Gauss–Legendre integral of the speed over `[a, b]` (inside one span, `a ≤ b`).
    ///
    /// The tolerance has a floor of 1e-14 of the span's control-polygon length (an upper bound
    /// of its arc length), so rounding noise in `|g'|` cannot force endless subdivision, and the
    /// number of subdivisions is capped.
    fn integrate_speed(&self, a: f64, b: f64) -> f64 {
        if b <= a {
            return 0.0;
        }
        let span = self.span(self.clamp_param(0.5 * (a + b)));
        let first = span - DEGREE;
        let polygon: f64 = (0..DEGREE)
            .map(|j| (self.control_points[first + j + 1] - self.control_points[first + j]).norm())
            .sum();
        if polygon <= 0.0 {
            return 0.0;
        }
        let whole = self.gauss_legendre(span, a, b);
        let tol = (ARC_REL_TOL * whole.abs()).max(1e-14 * polygon);
        let mut budget = ARC_MAX_SUBDIVISIONS;
        self.integrate_rec(span, a, b, whole, tol, ARC_MAX_DEPTH, &mut budget)
    }

    #[allow(clippy::too_many_arguments)]
    fn integrate_rec(
        &self,
        span: usize,
        a: f64,
        b: f64,
        whole: f64,
        tol: f64,
        depth: u32,
        budget: &mut usize,
    ) -> f64 {
        let m = 0.5 * (a + b);
        let left = self.gauss_legendre(span, a, m);
        let right = self.gauss_legendre(span, m, b);
        let both = left + right;
        if depth == 0 || *budget == 0 || (both - whole).abs() <= tol || m <= a || m >= b {
            return both;
        }
        *budget -= 1;
        self.integrate_rec(span, a, m, left, 0.5 * tol, depth - 1, budget)
            + self.integrate_rec(span, m, b, right, 0.5 * tol, depth - 1, budget)
    }

    /// Total arc length of the curve over its domain (m).
    pub fn arc_length(&self) -> f64 {
        let (a, b) = self.domain();
        self.arc_length_between(a, b)
    }

    /// Arc length from `u0` to `u1` (both clamped into the domain); negative when `u1 < u0`.
    pub fn arc_length_between(&self, u0: f64, u1: f64) -> f64 {
        let u0 = self.clamp_param(u0);
        let u1 = self.clamp_param(u1);
        if u1 < u0 {
            return -self.arc_length_between(u1, u0);
        }
        self.nonempty_spans()
            .filter(|&(_, lo, hi)| hi > u0 && lo < u1)
            .map(|(_, lo, hi)| self.integrate_speed(lo.max(u0), hi.min(u1)))
            .sum()
    }

    fn arc_table(&self) -> ArcTable {
        let spans: Vec<(f64, f64)> = self.nonempty_spans().map(|(_, lo, hi)| (lo, hi)).collect();
        let mut cum = Vec::with_capacity(spans.len() + 1);
        cum.push(0.0);
        let mut acc = 0.0;
        for &(lo, hi) in &spans {
            acc += self.integrate_speed(lo, hi);
            cum.push(acc);
        }
        ArcTable { spans, cum }
    }

    /// Parameter at arc length `s` from the domain start, using a prebuilt table.
    fn param_at_with_table(&self, table: &ArcTable, s: f64) -> f64 {
        let (a, b) = self.domain();
        let total = table.total();
        if s.is_nan() || s <= 0.0 || total <= 0.0 {
            return a;
        }
        if s >= total {
            return b;
        }
        let nspans = table.spans.len();
        let k = table.cum[..nspans]
            .partition_point(|&c| c <= s)
            .saturating_sub(1);
        let (lo, hi) = table.spans[k];
        let len = table.cum[k + 1] - table.cum[k];
        self.solve_in_span(lo, hi, len, s - table.cum[k], total)
    }

    /// Solves `∫_lo^u |g'| = target` for `u ∈ [lo, hi]` (Newton, safeguarded by bisection).
    fn solve_in_span(&self, lo: f64, hi: f64, len: f64, target: f64, total: f64) -> f64 {
        if target <= 0.0 || len <= 0.0 {
            return lo;
        }
        if target >= len {
            return hi;
        }
        let tol = 1e-13 * total;
        let u = lo + (hi - lo) * (target / len);
        let f = self.integrate_speed(lo, u) - target;
        let integral = |x: f64, y: f64| self.integrate_speed(x, y);
        newton_on_arc_length((lo, hi), (u, f), tol, 200, |u| self.speed(u), integral).0
    }

    /// Parameter whose arc length from the domain start is `s` (clamped to `[0, L]`; NaN → 0).
    /// Newton's method on the arc-length function, safeguarded by bisection.
    pub fn param_at_arc_length(&self, s: f64) -> f64 {
        let table = self.arc_table();
        self.param_at_with_table(&table, s)
    }

    /// [`BSpline::param_at_arc_length`] of each of `lengths`, bit for bit, with the arc-length
    /// table (an adaptive integral over every span) built once instead of once per length.
    pub fn params_at_arc_lengths(&self, lengths: impl IntoIterator<Item = f64>) -> Vec<f64> {
        let table = self.arc_table();
        lengths
            .into_iter()
            .map(|s| self.param_at_with_table(&table, s))
            .collect()
    }

    /// Parameters at arc lengths `0, spacing, 2·spacing, …` (below `L`) plus the domain end, so
    /// consecutive points are at most `spacing` apart along the curve.
    ///
    /// A `spacing` that is not positive (or NaN) gives just the two ends; the count is capped at
    /// [`MAX_RESAMPLE`] by widening the spacing.
    pub fn resample_by_arc_length(&self, spacing: f64) -> Vec<f64> {
        let (a, b) = self.domain();
        let table = self.arc_table();
        let total = table.total();
        if spacing.is_nan() || spacing <= 0.0 || total <= 0.0 {
            return vec![a, b];
        }
        let spacing = spacing.max(total / (MAX_RESAMPLE - 1) as f64);
        let mut out = Vec::new();
        let end = total * (1.0 - 1e-12);
        let mut k = 0usize;
        loop {
            let s = k as f64 * spacing;
            if s >= end || out.len() >= MAX_RESAMPLE - 1 {
                break;
            }
            out.push(if k == 0 {
                a
            } else {
                self.param_at_with_table(&table, s)
            });
            k += 1;
        }
        out.push(b);
        out
    }

    /// [`BSpline::resample_by_arc_length`] to within the arc-length quadrature's accuracy, not
    /// bit for bit, at a fraction of its cost, for a dense resampling (the quality gate's bend
    /// measure at 0.5 mm).
    ///
    /// Each non-empty span is cut into [`ARC_PANELS`] panels whose lengths are integrated as the
    /// exact resampling integrates a span (adaptively), so the panels' ends lie where its points
    /// would. A point inside a panel starts from the cubic Hermite interpolant of `u(s)` on the
    /// panel (its slope is one over the speed) and is corrected by Newton steps. Each step
    /// integrates only from the previous point or the panel's start, over a fraction of a panel,
    /// with one 8-point Gauss–Legendre rule, where that rule over the whole panel already agrees
    /// with the adaptive integral to 1e-13 (the speed is smooth there; a panel near a cusp is
    /// solved for as the exact resampling does). The exact resampling instead integrates
    /// adaptively from the span's start for every Newton step of every point.
    ///
    /// Its points lie at `k · spacing` along the curve as the exact resampling's do, to the
    /// quadrature's accuracy (1e-10 of the length; a property test checks it, and found the exact
    /// resampling 4e-8 off once in 3000 random splines, where this one was within). The point count
    /// can differ by one only when the length is a whole number of spacings to that accuracy.
    pub fn resample_by_arc_length_tabulated(&self, spacing: f64) -> Vec<f64> {
        let (a, b) = self.domain();
        let (panels, total) = self.arc_panels();
        if spacing.is_nan() || spacing <= 0.0 || total <= 0.0 {
            return vec![a, b];
        }
        let spacing = spacing.max(total / (MAX_RESAMPLE - 1) as f64);
        let end = total * (1.0 - 1e-12);
        let lengths = (1..)
            .map(|k| k as f64 * spacing)
            .take_while(|&s| s < end)
            .take(MAX_RESAMPLE - 2);
        let mut out = vec![a];
        out.extend(self.invert_in_panels(&panels, total, lengths));
        out.push(b);
        out
    }

    /// [`BSpline::params_at_arc_lengths`] of `lengths`, from the same table of panels as
    /// [`BSpline::resample_by_arc_length_tabulated`] and to its accuracy (1e-10 of the length,
    /// not bit for bit), at a fraction of the cost for many close ascending lengths: the quality
    /// gate's window of points around the grasp point. A length that is not positive (or NaN)
    /// gives the domain's start, one at or past the length its end; a length below its
    /// predecessor is solved for from its panel's start, as the first of a panel is.
    pub fn params_at_arc_lengths_tabulated(
        &self,
        lengths: impl IntoIterator<Item = f64>,
    ) -> Vec<f64> {
        let (panels, total) = self.arc_panels();
        self.invert_in_panels(&panels, total, lengths)
    }

    /// The table of [`BSpline::resample_by_arc_length_tabulated`]: each non-empty span cut into
    /// [`ARC_PANELS`] panels, their lengths integrated adaptively; and the total length.
    fn arc_panels(&self) -> (Vec<Panel>, f64) {
        let mut panels: Vec<Panel> = Vec::new();
        let mut total = 0.0;
        for (i, lo, hi) in self.nonempty_spans() {
            let mut u0 = lo;
            let mut v0 = self.speed_in_span(i, lo);
            for j in 1..=ARC_PANELS {
                let u1 = if j == ARC_PANELS {
                    hi
                } else {
                    lo + (hi - lo) * j as f64 / ARC_PANELS as f64
                };
                let len = self.integrate_speed(u0, u1);
                let v1 = self.speed(u1);
                panels.push(Panel {
                    span: i,
                    u0,
                    u1,
                    s0: total,
                    len,
                    v0,
                    v1,
                });
                total += len;
                (u0, v0) = (u1, v1);
            }
        }
        (panels, total)
    }

    /// The parameters at `lengths` from the domain start, panel by panel (see
    /// [`BSpline::resample_by_arc_length_tabulated`]).
    fn invert_in_panels(
        &self,
        panels: &[Panel],
        total: f64,
        lengths: impl IntoIterator<Item = f64>,
    ) -> Vec<f64> {
        let (a, b) = self.domain();
        let tol = 1e-13 * total;
        // the panel of the last length, whether one rule integrates it well (once asked), and
        // the last point placed in it (Newton's increments start from it)
        let mut k = 0;
        let mut smooth: Option<bool> = None;
        let (mut from_u, mut from_s) = (a, 0.0);
        lengths
            .into_iter()
            .map(|s| {
                if s.is_nan() || s <= 0.0 || total <= 0.0 {
                    return a;
                }
                if s >= total {
                    return b;
                }
                // the panel holding s: onwards from the last one, or searched for afresh
                if s < panels[k].s0 {
                    k = panels.partition_point(|p| p.s0 <= s).saturating_sub(1);
                    smooth = None;
                }
                while k + 1 < panels.len() && s >= panels[k].s0 + panels[k].len {
                    k += 1;
                    smooth = None;
                }
                let panel = &panels[k];
                // One rule over the whole panel as good as the adaptive integral: the speed is
                // smooth on the panel's scale (no near-cusp), and over a part of it the rule is
                // better still. Elsewhere the points are solved for as the exact resampling does.
                let smooth = *smooth.get_or_insert_with(|| {
                    (from_u, from_s) = (panel.u0, 0.0);
                    (self.gauss_legendre(panel.span, panel.u0, panel.u1) - panel.len).abs()
                        <= 1e-13 * panel.len
                });
                let target = s - panel.s0;
                if from_s > target {
                    (from_u, from_s) = (panel.u0, 0.0);
                }
                let u = if smooth {
                    self.invert_in_panel(panel, (from_u, from_s), target, tol)
                } else {
                    let u = self.solve_in_span(panel.u0, panel.u1, panel.len, target, total);
                    (u, target)
                };
                (from_u, from_s) = u;
                u.0
            })
            .collect()
    }

    /// The parameter `u` of `panel` whose arc length from the panel's start is `target`
    /// (`0 ≤ target < len`), and that arc length as computed; `from` is a point of the panel at
    /// or before it with its arc length from the panel's start.
    /// Newton from the panel's Hermite interpolant of `u(s)`, safeguarded by bisection; every
    /// integral is one Gauss–Legendre rule, so the panel must be smooth (see the caller).
    fn invert_in_panel(
        &self,
        panel: &Panel,
        (from_u, from_s): (f64, f64),
        target: f64,
        tol: f64,
    ) -> (f64, f64) {
        let Panel {
            span: i,
            u0,
            u1,
            len,
            v0,
            v1,
            ..
        } = *panel;
        let h = u1 - u0;
        let t = target / len;
        let guess = if v0 > 0.0 && v1 > 0.0 {
            // cubic Hermite on [0, len] of u(s): u(0) = u0, u(len) = u1, u' = 1 / speed
            let (t2, t3) = (t * t, t * t * t);
            (2.0 * t3 - 3.0 * t2 + 1.0) * u0
                + (t3 - 2.0 * t2 + t) * len / v0
                + (-2.0 * t3 + 3.0 * t2) * u1
                + (t3 - t2) * len / v1
        } else {
            u0 + h * t
        };
        let u = if guess > from_u && guess < u1 {
            guess
        } else {
            0.5 * (from_u + u1)
        };
        // f(u) = ∫_u0^u speed − target, from the last point known
        let f = from_s + self.gauss_legendre(i, from_u, u) - target;
        let (u, f) = newton_on_arc_length(
            (from_u, u1),
            (u, f),
            tol,
            100,
            |u| self.speed_in_span(i, u),
            |x, y| self.gauss_legendre(i, x, y),
        );
        (u, f + target)
    }

    /// `n` parameters equally spaced in arc length, both ends included (`n < 2` is taken as 2).
    pub fn resample_n(&self, n: usize) -> Vec<f64> {
        let n = n.max(2);
        let (a, b) = self.domain();
        let table = self.arc_table();
        let total = table.total();
        (0..n)
            .map(|k| {
                if k == 0 {
                    a
                } else if k == n - 1 {
                    b
                } else {
                    self.param_at_with_table(&table, total * k as f64 / (n - 1) as f64)
                }
            })
            .collect()
    }

    /// The global closest point of the curve to `p`.
    ///
    /// Every non-empty span is scanned at 16 parameters; every discrete local minimum of the
    /// sampled distance is refined by golden-section search on its two neighbouring intervals
    /// and polished by Newton's method on `(g − p)·g' = 0`. The best refined candidate wins, so
    /// the result is the global minimum unless two minima lie within one sampling interval
    /// (1/16 of a span); it is accurate to ~1e-9 m. A query with a NaN coordinate gives a NaN
    /// distance.
    pub fn closest_point(&self, p: &Point3<f64>) -> ClosestPoint {
        let (_, b) = self.domain();
        let mut us: Vec<f64> = Vec::new();
        for (_, lo, hi) in self.nonempty_spans() {
            let h = (hi - lo) / CLOSEST_SAMPLES_PER_SPAN as f64;
            us.extend((0..CLOSEST_SAMPLES_PER_SPAN).map(|k| lo + h * k as f64));
        }
        us.push(b);
        let d2: Vec<f64> = us
            .iter()
            .map(|&u| (self.point(u) - p).norm_squared())
            .collect();
        let last = us.len() - 1;
        let mut best_u = us[0];
        let mut best_d2 = d2[0];
        for i in 0..=last {
            let left_ok = i == 0 || d2[i] <= d2[i - 1];
            let right_ok = i == last || d2[i] <= d2[i + 1];
            if !(left_ok && right_ok) {
                continue;
            }
            let lo = us[i.saturating_sub(1)];
            let hi = us[(i + 1).min(last)];
            let (u, dd) = self.refine_closest(p, lo, hi, us[i], d2[i]);
            if dd < best_d2 {
                best_d2 = dd;
                best_u = u;
            }
        }
        let point = self.point(best_u);
        ClosestPoint {
            u: best_u,
            point,
            distance: (point - p).norm(),
        }
    }

    /// Minimises `|g(u) − p|²` on `[lo, hi]` starting from the sample `(u0, d0)`.
    fn refine_closest(&self, p: &Point3<f64>, lo: f64, hi: f64, u0: f64, d0: f64) -> (f64, f64) {
        let dist2 = |u: f64| (self.point(u) - p).norm_squared();
        let (mut best_u, mut best_d) = (u0, d0);
        // Golden-section search.
        const INV_PHI: f64 = 0.618_033_988_749_894_8;
        let (mut a, mut b) = (lo, hi);
        let mut x1 = b - INV_PHI * (b - a);
        let mut x2 = a + INV_PHI * (b - a);
        let mut f1 = dist2(x1);
        let mut f2 = dist2(x2);
        for _ in 0..40 {
            if f1 <= f2 {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - INV_PHI * (b - a);
                f1 = dist2(x1);
            } else {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + INV_PHI * (b - a);
                f2 = dist2(x2);
            }
        }
        for (u, f) in [(x1, f1), (x2, f2), (lo, dist2(lo)), (hi, dist2(hi))] {
            if f < best_d {
                best_u = u;
                best_d = f;
            }
        }
        // Newton polish on h(u) = (g − p)·g', h' = |g'|² + (g − p)·g''.
        let grad = |u: f64| {
            let (first, d) = self.basis_derivatives::<3>(u);
            let r = self.combine(first, &d[0]) - p.coords;
            let g1 = self.combine(first, &d[1]);
            let g2 = self.combine(first, &d[2]);
            (r.dot(&g1), g1.norm_squared() + r.dot(&g2), r.norm_squared())
        };
        let mut u = best_u;
        let (mut h, mut dh, _) = grad(u);
        for _ in 0..12 {
            if h == 0.0 || dh <= 0.0 {
                break;
            }
            let next = u - h / dh;
            if !(next >= lo && next <= hi) {
                break;
            }
            let (hn, dhn, dn) = grad(next);
            if hn.abs() >= h.abs() {
                break;
            }
            u = next;
            h = hn;
            dh = dhn;
            // Near the minimum |g − p|² is flat to rounding; the smaller |h| is the better
            // parameter as long as the distance is not measurably worse.
            if dn <= best_d * (1.0 + 1e-12) {
                best_u = u;
                best_d = dn;
            }
        }
        (best_u, best_d)
    }

    /// Parameter of the arc-length midpoint (the point halfway along the curve).
    pub fn arc_length_midpoint(&self) -> f64 {
        let table = self.arc_table();
        let half = 0.5 * table.total();
        self.param_at_with_table(&table, half)
    }

    /// Parameter midpoint of the domain, `(t_3 + t_n) / 2`: the thesis' grasp point (Eq. 4.5).
    pub fn parameter_midpoint(&self) -> f64 {
        let (a, b) = self.domain();
        0.5 * (a + b)
    }
}

/// Newton's method on `f(u) = ∫ speed − target` inside the bracket `(a, b)`, from `u` with its
/// value `f`, safeguarded by bisection: at most `steps` steps, until `|f| ≤ tol` or the bracket
/// is spent. `speed` is `f`'s derivative, `integral(x, y)` the arc length over `[x, y]`
/// (`x ≤ y`), which each step adds to `f`. Returns `u` and `f` there.
fn newton_on_arc_length(
    (mut a, mut b): (f64, f64),
    (mut u, mut f): (f64, f64),
    tol: f64,
    steps: usize,
    speed: impl Fn(f64) -> f64,
    integral: impl Fn(f64, f64) -> f64,
) -> (f64, f64) {
    for _ in 0..steps {
        if f.abs() <= tol {
            break;
        }
        if f < 0.0 {
            a = u;
        } else {
            b = u;
        }
        if b - a <= 4.0 * f64::EPSILON * a.abs().max(b.abs()).max(1.0) {
            break;
        }
        let v = speed(u);
        let newton = if v > 0.0 { u - f / v } else { f64::NAN };
        let next = if newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        f += if next >= u {
            integral(u, next)
        } else {
            -integral(next, u)
        };
        u = next;
    }
    (u, f)
}

/// A2.3's table `ndu` up to degree `degree` (≤ 3) at `u` in `span`, with its `left` and
/// `right` knot distances: the lower triangle holds the knot differences, the upper one the
/// basis functions (`ndu[r][j]`, degree `j`).
#[inline]
#[allow(clippy::type_complexity)]
fn basis_triangle(
    knots: &[f64],
    span: usize,
    u: f64,
    degree: usize,
) -> (
    [[f64; DEGREE + 1]; DEGREE + 1],
    [f64; DEGREE + 1],
    [f64; DEGREE + 1],
) {
    let mut ndu = [[0.0f64; DEGREE + 1]; DEGREE + 1];
    let mut left = [0.0f64; DEGREE + 1];
    let mut right = [0.0f64; DEGREE + 1];
    ndu[0][0] = 1.0;
    for j in 1..=degree {
        left[j] = u - knots[span + 1 - j];
        right[j] = knots[span + j] - u;
        let mut saved = 0.0;
        for r in 0..j {
            ndu[j][r] = right[r + 1] + left[j - r];
            let temp = ndu[r][j - 1] / ndu[j][r];
            ndu[r][j] = saved + right[r + 1] * temp;
            saved = left[j - r] * temp;
        }
        ndu[j][j] = saved;
    }
    (ndu, left, right)
}

/// The first derivatives of the 4 non-zero cubic basis functions at `u` in `span`, bit for bit
/// `ders_basis::<2>(knots, span, u)[1]`, with only the operations that row needs: A2.3 for
/// `k = 1` reads the degree-2 basis and the degree-3 knot differences (`1/d` and `−1/d`, the
/// same reciprocal negated — division rounds symmetrically), not the degree-3 basis. Six
/// divisions instead of twelve, for the arc length's speed `|g'|` (issue 14).
#[inline]
fn first_derivative_basis(knots: &[f64], span: usize, u: f64) -> [f64; 4] {
    const P: usize = DEGREE;
    // ders_basis' rows up to degree 2, unchanged
    let (ndu, mut left, mut right) = basis_triangle(knots, span, u, P - 1);
    left[P] = u - knots[span + 1 - P];
    right[P] = knots[span + P] - u;
    let inv: [f64; P] = std::array::from_fn(|r| 1.0 / (right[r + 1] + left[P - r]));
    let mut ders = [0.0f64; P + 1];
    for (r, out) in ders.iter_mut().enumerate() {
        // A2.3's `d`: assigned from the left term where there is one, else from 0
        let mut d = 0.0;
        if r >= 1 {
            d = inv[r - 1] * ndu[r - 1][P - 1];
        }
        if r < P {
            d += -inv[r] * ndu[r][P - 1];
        }
        *out = d * P as f64;
    }
    ders
}

/// De Boor's triangular scheme with derivatives for degree 3 (The NURBS Book, algorithm A2.3),
/// on fixed-size arrays. Returns `ders[k][j]`, the `k`-th derivative of basis `span − 3 + j`.
#[inline]
fn ders_basis<const ND: usize>(knots: &[f64], span: usize, u: f64) -> [[f64; 4]; ND] {
    const P: usize = DEGREE;
    let (ndu, _, _) = basis_triangle(knots, span, u, P);
    let mut ders = [[0.0f64; 4]; ND];
    if ND == 0 {
        return ders;
    }
    for j in 0..=P {
        ders[0][j] = ndu[j][P];
    }
    let mut a = [[0.0f64; P + 1]; 2];
    for r in 0..=P {
        let (mut s1, mut s2) = (0usize, 1usize);
        a[0][0] = 1.0;
        for k in 1..ND.min(P + 1) {
            let mut d = 0.0;
            let rk = r as isize - k as isize;
            let pk = P - k;
            if rk >= 0 {
                let rku = rk as usize;
                a[s2][0] = a[s1][0] / ndu[pk + 1][rku];
                d = a[s2][0] * ndu[rku][pk];
            }
            let j1 = if rk >= -1 { 1 } else { (-rk) as usize };
            let j2 = if r <= pk + 1 { k - 1 } else { P - r };
            for j in j1..=j2 {
                let idx = (rk + j as isize) as usize;
                a[s2][j] = (a[s1][j] - a[s1][j - 1]) / ndu[pk + 1][idx];
                d += a[s2][j] * ndu[idx][pk];
            }
            if r <= pk {
                a[s2][k] = -a[s1][k - 1] / ndu[pk + 1][r];
                d += a[s2][k] * ndu[r][pk];
            }
            ders[k][r] = d;
            std::mem::swap(&mut s1, &mut s2);
        }
    }
    let mut fac = P as f64;
    for (k, row) in ders.iter_mut().enumerate().skip(1) {
        for v in row.iter_mut() {
            *v *= fac;
        }
        fac *= (P - k) as f64;
    }
    ders
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn p3(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    /// A wiggly 3D test curve with non-uniform knots.
    fn wiggly() -> BSpline {
        let knots = vec![0.0, 0.0, 0.0, 0.0, 0.2, 0.35, 0.7, 1.0, 1.0, 1.0, 1.0];
        let ctrl = vec![
            p3(0.0, 0.0, 0.0),
            p3(0.1, 0.3, 0.05),
            p3(0.4, 0.2, -0.1),
            p3(0.5, -0.2, 0.2),
            p3(0.8, 0.1, 0.1),
            p3(0.9, 0.4, 0.0),
            p3(1.2, 0.3, 0.3),
        ];
        BSpline::new(knots, ctrl).unwrap()
    }

    fn bezier() -> BSpline {
        let knots = vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0];
        let ctrl = vec![
            p3(0.0, 0.0, 0.0),
            p3(1.0, 2.0, 0.0),
            p3(3.0, -1.0, 1.0),
            p3(4.0, 0.0, 2.0),
        ];
        BSpline::new(knots, ctrl).unwrap()
    }

    fn dense_polyline_length(s: &BSpline, n: usize) -> f64 {
        let (a, b) = s.domain();
        let mut prev = s.point(a);
        let mut len = 0.0;
        for k in 1..=n {
            let p = s.point(a + (b - a) * k as f64 / n as f64);
            len += (p - prev).norm();
            prev = p;
        }
        len
    }

    /// Strategy: a random spline with 4..10 control points in a unit-ish cube and random
    /// strictly increasing interior knots on [0, 1].
    fn arb_spline() -> impl Strategy<Value = BSpline> {
        (4usize..10).prop_flat_map(|n| {
            (
                prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), n),
                prop::collection::vec(0.05f64..1.0, n - 3),
            )
                .prop_map(|(pts, gaps)| {
                    let total: f64 = gaps.iter().sum();
                    let mut knots = vec![0.0; 4];
                    let mut acc = 0.0;
                    for g in &gaps[..gaps.len() - 1] {
                        acc += g / total;
                        knots.push(acc);
                    }
                    knots.extend([1.0; 4]);
                    let ctrl = pts.into_iter().map(|(x, y, z)| p3(x, y, z)).collect();
                    BSpline::new(knots, ctrl).unwrap()
                })
        })
    }

    #[test]
    fn gauss_legendre_rule_is_exact_for_degree_15() {
        let wsum: f64 = GL_WEIGHTS.iter().sum();
        assert!((wsum - 1.0).abs() < 1e-15);
        // ∫_{-1}^{1} x^14 dx = 2/15.
        let q: f64 = GL_NODES
            .iter()
            .zip(GL_WEIGHTS.iter())
            .map(|(x, w)| 2.0 * w * x.powi(14))
            .sum();
        assert!((q - 2.0 / 15.0).abs() < 1e-15, "{q}");
    }

    #[test]
    fn bezier_matches_bernstein_and_its_derivatives() {
        let s = bezier();
        let c = s.control_points().to_vec();
        for k in 0..=20 {
            let u = k as f64 / 20.0;
            let v = 1.0 - u;
            let b = [v * v * v, 3.0 * u * v * v, 3.0 * u * u * v, u * u * u];
            let db = [
                -3.0 * v * v,
                3.0 * v * v - 6.0 * u * v,
                6.0 * u * v - 3.0 * u * u,
                3.0 * u * u,
            ];
            let ddb = [6.0 * v, -12.0 * v + 6.0 * u, 6.0 * v - 12.0 * u, 6.0 * u];
            let e = s.basis(u);
            assert_eq!(e.first, 0);
            for j in 0..4 {
                assert!((e.values[0][j] - b[j]).abs() < 1e-14, "B{j}({u})");
                assert!((e.values[1][j] - db[j]).abs() < 1e-13, "B'{j}({u})");
                assert!((e.values[2][j] - ddb[j]).abs() < 1e-12, "B''{j}({u})");
            }
            let mut expect = Vector3::zeros();
            for j in 0..4 {
                expect += c[j].coords * b[j];
            }
            assert!((s.point(u).coords - expect).norm() < 1e-13);
        }
        // Clamped ends interpolate the end control points, tangents along the end legs.
        assert_eq!(s.point(0.0), c[0]);
        assert!((s.point(1.0) - c[3]).norm() < 1e-15);
        assert!((s.derivative1(0.0) - 3.0 * (c[1] - c[0])).norm() < 1e-13);
        assert!((s.derivative1(1.0) - 3.0 * (c[3] - c[2])).norm() < 1e-13);
        // Third derivative of a single polynomial piece has no jumps.
        assert!(s.third_derivative_jumps().is_empty());
    }

    #[test]
    fn collinear_even_control_points_give_a_straight_line() {
        // On uniform clamped knots, evenly spaced collinear control points are not uniform in
        // u (the Greville abscissae are not uniform), but the curve is the segment.
        let ctrl: Vec<_> = (0..8).map(|i| p3(i as f64 * 0.5, 1.0, -2.0)).collect();
        let s = BSpline::clamped_uniform(ctrl).unwrap();
        assert!((s.arc_length() - 3.5).abs() < 1e-12, "{}", s.arc_length());
        for k in 0..=50 {
            let p = s.point(k as f64 / 50.0);
            assert!((p.y - 1.0).abs() < 1e-14 && (p.z + 2.0).abs() < 1e-14);
        }
        // Arc-length parameters map to points exactly `s` along the line.
        for &d in &[0.0, 0.3, 1.75, 3.2, 3.5] {
            let p = s.point(s.param_at_arc_length(d));
            assert!((p.x - d).abs() < 1e-10, "{d}: {}", p.x);
        }
        let mid = s.point(s.arc_length_midpoint());
        assert!((mid.x - 1.75).abs() < 1e-10);
        // Symmetric control polygon: parameter midpoint is the arc-length midpoint here.
        assert!((s.parameter_midpoint() - 0.5).abs() < 1e-15);
        assert!((s.point(0.5).x - 1.75).abs() < 1e-12);
    }

    #[test]
    fn linear_precision_on_greville_abscissae() {
        // Control points at the Greville abscissae make g(u) = u · direction exactly.
        let s0 = wiggly();
        let t = s0.knots().to_vec();
        let ctrl: Vec<_> = (0..7)
            .map(|i| {
                let xi = (t[i + 1] + t[i + 2] + t[i + 3]) / 3.0;
                p3(2.0 * xi, -xi, 0.5)
            })
            .collect();
        let s = BSpline::new(t, ctrl).unwrap();
        for k in 0..=37 {
            let u = k as f64 / 37.0;
            assert!((s.point(u) - p3(2.0 * u, -u, 0.5)).norm() < 1e-14);
            assert!((s.derivative1(u) - Vector3::new(2.0, -1.0, 0.0)).norm() < 1e-12);
            assert!(s.derivative2(u).norm() < 1e-10);
        }
        assert!((s.arc_length() - 5f64.sqrt()).abs() < 1e-12);
    }

    #[test]
    fn arc_length_matches_dense_polyline() {
        let s = wiggly();
        let poly = dense_polyline_length(&s, 200_000);
        let l = s.arc_length();
        // The polyline underestimates by O(h²); at this density the gap is < 1e-9.
        assert!(l >= poly - 1e-12, "{l} < {poly}");
        assert!((l - poly) / l < 1e-9, "{l} vs {poly}");
        // Additivity.
        let m = 0.43;
        let split = s.arc_length_between(0.0, m) + s.arc_length_between(m, 1.0);
        assert!((split - l).abs() < 1e-13);
        assert!((s.arc_length_between(m, 0.0) + s.arc_length_between(0.0, m)).abs() < 1e-15);
    }

    #[test]
    fn arc_length_of_circle_quadrant_via_bezier_error_bound() {
        // A Bezier approximation of a quarter circle of radius 1 (handle 0.5523): its length is
        // within 1e-3 of π/2, and the quadrature agrees with a dense polyline to 1e-10.
        let k = 0.552_284_749_8;
        let s = BSpline::new(
            vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0],
            vec![
                p3(1.0, 0.0, 0.0),
                p3(1.0, k, 0.0),
                p3(k, 1.0, 0.0),
                p3(0.0, 1.0, 0.0),
            ],
        )
        .unwrap();
        let l = s.arc_length();
        assert!((l - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
        let poly = dense_polyline_length(&s, 100_000);
        assert!((l - poly).abs() / l < 1e-9);
    }

    #[test]
    fn right_end_and_out_of_domain_are_clamped() {
        let s = wiggly();
        let last = *s.control_points().last().unwrap();
        assert!((s.point(1.0) - last).norm() < 1e-14);
        assert_eq!(s.point(2.0), s.point(1.0));
        assert_eq!(s.point(-1.0), s.point(0.0));
        assert_eq!(s.point(f64::NAN), s.point(0.0));
        let e = s.basis(1.0);
        assert_eq!(e.first, s.control_points().len() - 4);
        assert!((e.values[0][3] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn repeated_end_knot_uses_last_nonempty_span() {
        // Five equal knots at the end: the span before the domain end is empty.
        let knots = vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0];
        let ctrl = vec![
            p3(0.0, 0.0, 0.0),
            p3(1.0, 0.0, 0.0),
            p3(1.0, 1.0, 0.0),
            p3(0.0, 1.0, 0.0),
            p3(5.0, 5.0, 5.0),
        ];
        let s = BSpline::new(knots, ctrl).unwrap();
        assert_eq!(s.domain(), (0.0, 1.0));
        // The fifth control point has no influence on [0, 1].
        assert!((s.point(1.0) - p3(0.0, 1.0, 0.0)).norm() < 1e-15);
        assert_eq!(s.basis(1.0).first, 0);
    }

    #[test]
    fn interior_double_knot_reduces_continuity_but_evaluates() {
        let knots = vec![0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0];
        let ctrl: Vec<_> = (0..6).map(|i| p3(i as f64, (i * i) as f64, 0.0)).collect();
        let s = BSpline::new(knots, ctrl).unwrap();
        let e = s.basis(0.5);
        let sum: f64 = e.values[0].iter().sum();
        assert!((sum - 1.0).abs() < 1e-14);
        // C1 at a double knot: first derivative continuous.
        let dl = s.derivative1(0.5 - 1e-9);
        let dr = s.derivative1(0.5);
        assert!((dl - dr).norm() < 1e-6);
    }

    #[test]
    fn resample_n_is_equally_spaced_in_arc_length() {
        let s = wiggly();
        let us = s.resample_n(11);
        assert_eq!(us.len(), 11);
        assert_eq!(us[0], 0.0);
        assert_eq!(us[10], 1.0);
        let l = s.arc_length();
        for w in us.windows(2) {
            let d = s.arc_length_between(w[0], w[1]);
            assert!((d - l / 10.0).abs() < 1e-11, "{d}");
        }
        assert_eq!(s.resample_n(0).len(), 2);
    }

    #[test]
    fn resample_degenerate_inputs() {
        let s = wiggly();
        assert_eq!(s.resample_by_arc_length(0.0), vec![0.0, 1.0]);
        assert_eq!(s.resample_by_arc_length(-1.0), vec![0.0, 1.0]);
        assert_eq!(s.resample_by_arc_length(f64::NAN), vec![0.0, 1.0]);
        assert_eq!(s.resample_by_arc_length(f64::INFINITY), vec![0.0, 1.0]);
        // Zero-length curve (all control points equal).
        let z = BSpline::clamped_uniform(vec![p3(1.0, 2.0, 3.0); 5]).unwrap();
        assert_eq!(z.arc_length(), 0.0);
        assert_eq!(z.resample_by_arc_length(0.001), vec![0.0, 1.0]);
        assert_eq!(z.param_at_arc_length(0.5), 0.0);
        let c = z.closest_point(&p3(0.0, 0.0, 0.0));
        assert!((c.distance - 14f64.sqrt()).abs() < 1e-12);
        assert!(s.closest_point(&p3(f64::NAN, 0.0, 0.0)).distance.is_nan());
    }

    #[test]
    fn closest_point_known_answers() {
        // Straight line along x from 0 to 3.5.
        let ctrl: Vec<_> = (0..8).map(|i| p3(i as f64 * 0.5, 0.0, 0.0)).collect();
        let s = BSpline::clamped_uniform(ctrl).unwrap();
        let c = s.closest_point(&p3(1.3, 0.4, -0.3));
        assert!((c.distance - 0.5).abs() < 1e-12);
        assert!((c.point - p3(1.3, 0.0, 0.0)).norm() < 1e-10);
        // Beyond the end: the end point.
        let c = s.closest_point(&p3(5.0, 0.0, 0.0));
        assert!((c.u - 1.0).abs() < 1e-15 && (c.distance - 1.5).abs() < 1e-12);
        let c = s.closest_point(&p3(-2.0, 1.0, 0.0));
        assert!(c.u.abs() < 1e-15);
        // On the curve: distance ~ 0.
        let w = wiggly();
        let q = w.point(0.618);
        let c = w.closest_point(&q);
        assert!(c.distance < 1e-9 && (c.u - 0.618).abs() < 1e-7, "{c:?}");
    }

    #[test]
    fn closest_point_is_global_not_local() {
        // A U shape: the query sits near the far arm; a local search started at the near arm
        // would stop there.
        let s = BSpline::clamped_uniform(vec![
            p3(0.0, 0.0, 0.0),
            p3(0.0, 1.0, 0.0),
            p3(0.0, 2.0, 0.0),
            p3(1.0, 2.5, 0.0),
            p3(2.0, 2.0, 0.0),
            p3(2.0, 1.0, 0.0),
            p3(2.0, 0.0, 0.0),
        ])
        .unwrap();
        let q = p3(1.9, 0.5, 0.0);
        let c = s.closest_point(&q);
        assert!(c.point.x > 1.5, "{c:?}");
        assert!(c.distance < 0.12);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn the_first_derivative_basis_is_a2_3s_bit_for_bit(
            s in arb_spline(),
            us in prop::collection::vec(-0.2f64..1.2, 1..20),
        ) {
            let at_knots = s.knots.iter().flat_map(|&t| [t, t.next_down(), t.next_up()]);
            for u in us.into_iter().chain(at_knots).chain([-0.0]) {
                let u = s.clamp_param(u);
                let span = s.span(u);
                let fast = first_derivative_basis(&s.knots, span, u).map(f64::to_bits);
                let full = ders_basis::<2>(&s.knots, span, u)[1].map(f64::to_bits);
                prop_assert_eq!(fast, full, "u {}", u);
            }
        }

        #[test]
        fn the_speed_in_a_span_is_the_speed_bit_for_bit(
            s in arb_spline(),
            us in prop::collection::vec(-0.2f64..1.2, 1..20),
        ) {
            // at random parameters, at every knot and its floating-point neighbours, and NaN
            let at_knots = s.knots.iter().flat_map(|&t| [t, t.next_down(), t.next_up()]);
            let all: Vec<f64> = us.into_iter().chain(at_knots).chain([f64::NAN, -0.0]).collect();
            for (i, _, _) in s.nonempty_spans() {
                for &u in &all {
                    prop_assert_eq!(s.speed_in_span(i, u).to_bits(), s.speed(u).to_bits(), "span {} u {}", i, u);
                }
            }
        }

        #[test]
        fn partition_of_unity_and_derivative_sums(s in arb_spline(), u in 0.0f64..=1.0) {
            let e = s.basis(u);
            let sum0: f64 = e.values[0].iter().sum();
            let sum1: f64 = e.values[1].iter().sum();
            let sum2: f64 = e.values[2].iter().sum();
            prop_assert!((sum0 - 1.0).abs() < 1e-13);
            prop_assert!(sum1.abs() < 1e-9 * (1.0 + e.values[1].iter().map(|v| v.abs()).sum::<f64>()));
            prop_assert!(sum2.abs() < 1e-9 * (1.0 + e.values[2].iter().map(|v| v.abs()).sum::<f64>()));
            prop_assert!(e.values[0].iter().all(|&v| v >= -1e-15));
            prop_assert!(e.first + 4 <= s.control_points().len());
            // g' · Jacobian consistency: the spline's derivative equals Σ B'_j c_j.
            let mut d1 = Vector3::zeros();
            for j in 0..4 {
                d1 += s.control_points()[e.first + j].coords * e.values[1][j];
            }
            prop_assert!((d1 - s.derivative1(u)).norm() < 1e-12 * (1.0 + d1.norm()));
        }

        #[test]
        fn derivatives_match_finite_differences(s in arb_spline(), u in 0.01f64..0.99) {
            // Stay away from knots, where g'' has kinks and central differences straddle them.
            let knots = s.knots();
            let h = 1e-5;
            prop_assume!(knots.iter().all(|t| (t - u).abs() > 2.0 * h));
            let fd1 = (s.point(u + h) - s.point(u - h)) / (2.0 * h);
            let fd2 = (s.derivative1(u + h) - s.derivative1(u - h)) / (2.0 * h);
            let d1 = s.derivative1(u);
            let d2 = s.derivative2(u);
            prop_assert!((fd1 - d1).norm() <= 1e-6 * (1.0 + d1.norm()), "{fd1} vs {d1}");
            prop_assert!((fd2 - d2).norm() <= 1e-5 * (1.0 + d2.norm()), "{fd2} vs {d2}");
            // Third derivative is piecewise constant: second-derivative slope equals it.
            let (first, d) = s.basis_derivatives::<4>(u);
            let d3 = s.combine(first, &d[3]);
            let fd3 = (s.derivative2(u + h) - s.derivative2(u - h)) / (2.0 * h);
            prop_assert!((fd3 - d3).norm() <= 1e-5 * (1.0 + d3.norm()));
        }

        #[test]
        fn param_at_arc_length_round_trip(s in arb_spline(), frac in 0.0f64..=1.0) {
            let l = s.arc_length();
            let target = frac * l;
            let u = s.param_at_arc_length(target);
            let back = s.arc_length_between(0.0, u);
            prop_assert!((back - target).abs() <= 1e-10 * (1.0 + l), "{back} vs {target}");
        }

        #[test]
        fn params_at_arc_lengths_are_param_at_arc_length_bit_for_bit(
            s in arb_spline(),
            fracs in proptest::collection::vec(-0.2f64..1.2, 1..12),
        ) {
            let l = s.arc_length();
            let mut lengths: Vec<f64> = fracs.iter().map(|f| f * l).collect();
            lengths.extend([0.0, l, f64::NAN, -1.0, 2.0 * l + 1.0]);
            let batch = s.params_at_arc_lengths(lengths.iter().copied());
            prop_assert_eq!(batch.len(), lengths.len());
            for (u, &len) in batch.iter().zip(&lengths) {
                prop_assert_eq!(u.to_bits(), s.param_at_arc_length(len).to_bits(), "at {}", len);
            }
        }

        #[test]
        fn resample_spacing_property(s in arb_spline(), spacing in 0.05f64..0.7) {
            let us = s.resample_by_arc_length(spacing);
            let l = s.arc_length();
            prop_assert_eq!(us[0], 0.0);
            prop_assert_eq!(*us.last().unwrap(), 1.0);
            let expected = (l / spacing).ceil() as usize + 1;
            prop_assert!(us.len() == expected || us.len() == expected - 1, "{} vs {}", us.len(), expected);
            for (k, w) in us.windows(2).enumerate() {
                prop_assert!(w[1] > w[0]);
                let d = s.arc_length_between(w[0], w[1]);
                prop_assert!(d <= spacing * (1.0 + 1e-9));
                if k + 2 < us.len() {
                    prop_assert!((d - spacing).abs() <= 1e-9, "{d} vs {spacing}");
                }
            }
        }

        #[test]
        fn the_tabulated_resampling_places_its_points_as_the_exact_one(
            s in arb_spline(),
            spacing in 0.0005f64..0.3,
        ) {
            let exact = s.resample_by_arc_length(spacing);
            let fast = s.resample_by_arc_length_tabulated(spacing);
            let l = s.arc_length();
            prop_assert_eq!(fast[0], 0.0);
            prop_assert_eq!(*fast.last().unwrap(), 1.0);
            prop_assert!(fast.windows(2).all(|w| w[1] > w[0]));
            let n = exact.len().min(fast.len());
            prop_assert!(exact.len().abs_diff(fast.len()) <= 1, "{} vs {}", exact.len(), fast.len());
            if exact.len() != fast.len() {
                // only where the length is a whole number of spacings
                let r = l / spacing;
                prop_assert!((r - r.round()).abs() <= 1e-9 * r.max(1.0), "{} spacings", r);
            }
            // at k · spacing along the curve, to the quadrature's accuracy (the measuring integral
            // has its 1e-11 relative tolerance too; the exact points are in the message)
            for k in 1..n - 1 {
                let want = k as f64 * spacing;
                let (e, f) = (s.arc_length_between(0.0, exact[k]), s.arc_length_between(0.0, fast[k]));
                prop_assert!((f - want).abs() <= 1e-10 * (1.0 + l), "point {}: {} vs {} (exact {})", k, f, want, e);
            }
        }

        /// Any lengths, ascending (a window of close points, as the quality gate asks for) or
        /// not, outside the curve or on it: each parameter lies at its length along the curve to
        /// the quadrature's accuracy, and the ends are the domain's.
        #[test]
        fn tabulated_params_lie_at_their_arc_lengths(
            s in arb_spline(),
            start in -0.1f64..1.2,
            step in 0.0001f64..0.05,
            n in 1usize..300,
            shuffled in prop::collection::vec(-0.2f64..1.6, 0..20),
        ) {
            let l = s.arc_length();
            let window: Vec<f64> = (0..n).map(|i| (start + i as f64 * step) * l).collect();
            let lengths: Vec<f64> = window.iter().copied().chain(shuffled.iter().map(|x| x * l)).collect();
            let us = s.params_at_arc_lengths_tabulated(lengths.iter().copied());
            prop_assert_eq!(us.len(), lengths.len());
            for (k, (&u, &want)) in us.iter().zip(&lengths).enumerate() {
                if want <= 0.0 {
                    prop_assert_eq!(u, 0.0, "length {} of {}", k, want);
                } else if want >= l * (1.0 + 1e-12) {
                    prop_assert_eq!(u, 1.0, "length {} of {}", k, want);
                } else {
                    let got = s.arc_length_between(0.0, u);
                    prop_assert!((got - want).abs() <= 1e-10 * (1.0 + l), "length {}: {} vs {}", k, got, want);
                }
            }
        }

        #[test]
        fn closest_point_beats_brute_force(
            s in arb_spline(),
            q in (-1.5f64..1.5, -1.5f64..1.5, -1.5f64..1.5),
        ) {
            let q = p3(q.0, q.1, q.2);
            let c = s.closest_point(&q);
            prop_assert!((s.point(c.u) - c.point).norm() < 1e-15);
            prop_assert!(((c.point - q).norm() - c.distance).abs() < 1e-15);
            let n = 5_000;
            let brute = (0..=n)
                .map(|k| (s.point(k as f64 / n as f64) - q).norm())
                .fold(f64::INFINITY, f64::min);
            prop_assert!(c.distance <= brute + 1e-12, "{} > brute {}", c.distance, brute);
            // Interior minimum: first-order optimality.
            let (a, b) = s.domain();
            if c.u > a + 1e-9 && c.u < b - 1e-9 {
                let g1 = s.derivative1(c.u);
                let h = (c.point - q).dot(&g1);
                prop_assert!(h.abs() <= 1e-9 * (1.0 + g1.norm()), "h = {h}");
            }
        }
    }

    #[test]
    fn error_cases() {
        let four = vec![p3(0.0, 0.0, 0.0); 4];
        assert_eq!(
            BSpline::new(vec![0.0; 7], vec![p3(0.0, 0.0, 0.0); 3]),
            Err(SplineError::TooFewControlPoints { got: 3 })
        );
        assert_eq!(
            BSpline::clamped_uniform(vec![]),
            Err(SplineError::TooFewControlPoints { got: 0 })
        );
        assert_eq!(
            BSpline::new(vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0], four.clone()),
            Err(SplineError::KnotCount {
                expected: 8,
                got: 7
            })
        );
        assert_eq!(
            BSpline::new(
                vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 0.5, 1.0],
                vec![p3(0.0, 0.0, 0.0); 6]
            ),
            Err(SplineError::KnotsDecreasing { index: 8 })
        );
        assert_eq!(
            BSpline::new(vec![0.0, 0.0, 0.0, 0.1, 1.0, 1.0, 1.0, 1.0], four.clone()),
            Err(SplineError::NotClamped)
        );
        assert_eq!(
            BSpline::new(vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.1], four.clone()),
            Err(SplineError::NotClamped)
        );
        assert_eq!(
            BSpline::new(vec![2.0; 8], four.clone()),
            Err(SplineError::EmptyDomain)
        );
        assert_eq!(
            BSpline::new(
                vec![0.0, 0.0, 0.0, 0.0, f64::NAN, 1.0, 1.0, 1.0, 1.0],
                vec![p3(0.0, 0.0, 0.0); 5]
            ),
            Err(SplineError::NonFinite { what: "knots" })
        );
        let mut bad = four.clone();
        bad[2].y = f64::INFINITY;
        assert_eq!(
            BSpline::new(vec![0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0], bad),
            Err(SplineError::NonFinite {
                what: "control_points"
            })
        );
    }

    #[test]
    fn control_points_mut_moves_the_curve() {
        let mut s = bezier();
        let before = s.point(0.5);
        for c in s.control_points_mut() {
            c.z += 1.0;
        }
        assert!((s.point(0.5) - before - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-14);
    }
}
