//! Smoothing least-squares fit of a clamped cubic B-spline with a fixed number of control points
//! to ordered 3D points (the initial centreline, thesis sections 3.5 and 4.1; settings of section
//! 5.3: 20 control points, `s = 1e-5`).
//!
//! # Criterion (the same as FITPACK's)
//! The thesis fits with SciPy's `make_splprep`, a front end to Dierckx's FITPACK algorithm. FITPACK
//! minimises the roughness `η = Σ_i |D_i|²`, where `D_i = g'''(t_i+) − g'''(t_i−)` is the jump of the
//! third derivative at interior knot `t_i` (all three coordinates together), subject to the
//! fidelity constraint `F = Σ_j |g(u_j) − p_j|² ≤ s` (thesis section 3.5, all weights 1).
//! Both are quadratic in the control points `c`: with the collocation matrix `B` (`B[j][i] =
//! B_i(u_j)`) and the jump matrix `J` (`J[k][i]` = jump of `B_i'''` at the `k`-th interior knot)
//! the Lagrange conditions are, per coordinate,
//! `(BᵀB + λ JᵀJ) c = Bᵀp`. The residual `F(λ)` grows monotonically from the least-squares value
//! `F(0)` to the residual `F(∞)` of the best single cubic polynomial (the only splines with no
//! jumps), so the constrained optimum is the `λ` with `F(λ) = s`:
//! - `F(0) ≥ s`: the constraint cannot be met with this many control points; the pure
//!   least-squares spline is returned with `penalty_weight = 0`. (FITPACK would add knots here; we
//!   keep the count fixed because the thesis asks for exactly 20 control points. FITPACK also ends
//!   up with the least-squares spline when it hits its knot limit `nest`.)
//! - `F(∞) ≤ s`: every jump can be zero; the least-squares cubic polynomial, written on this
//!   knot vector, is returned with `penalty_weight = ∞` (FITPACK returns the polynomial on knots
//!   without interior knots in this case).
//! - otherwise the largest `λ` with `F(λ) ≤ s` is found by bracketing in `log λ` and the Illinois
//!   variant of regula falsi, until `s (1 − 10⁻³) ≤ F ≤ s` — FITPACK's default tolerance
//!   `|F − s| ≤ 0.001 s` (it iterates on `p = 1/λ` by rational interpolation instead).
//!
//! # What differs from FITPACK
//! - **Fixed knot count.** FITPACK chooses the number of knots (adding knots one or a few at a
//!   time where the residual is largest) until `F ≤ s` can be met; here the count is the caller's
//!   (`n_control_points`, so `n − 4` interior knots).
//! - **Knot placement.** FITPACK places knots at data parameters in the intervals with the
//!   largest residuals. Here they are placed once, by de Boor's averaging of the data parameters
//!   (Piegl & Tiller, The NURBS Book, Eq. 9.69), which puts about the same number of data points
//!   into every span and guarantees that every span contains data, so `BᵀB` is positive definite
//!   (Schoenberg–Whitney). For a given knot vector the solution is FITPACK's.
//! - **Scale of λ.** FITPACK scales its jumps by a constant; that does not change the solution
//!   for a given `s`, only the reported multiplier. `penalty_weight` is the `λ` of the equation
//!   above with the true third-derivative jumps (per unit parameter, parameter range `[0, 1]`).
//! - **`s = 0`** gives the least-squares spline with the given count (FITPACK would interpolate).
//! - **Parameters** are the normalised cumulative chord length, as FITPACK's `parcur` / SciPy's
//!   default `u`. Consecutive duplicate points (closer than 10⁻¹² of the total chord length) are
//!   merged for the parameterisation, which FITPACK requires to be strictly increasing; each input
//!   point still enters the residual, duplicates with their shared parameter.
//!
//! With the thesis' `s = 1e-5` m² and a few hundred back-projected points with millimetre noise,
//! `F(0)` is usually already above `s`, so the fit is the 20-point least-squares spline.
//!
//! ```
//! use dlo_core::fit::{fit_smoothing, FitParams};
//! use nalgebra::Point3;
//!
//! let pts: Vec<Point3<f64>> = (0..100)
//!     .map(|i| {
//!         let a = i as f64 / 99.0 * 2.0;
//!         Point3::new(0.2 * a.cos(), 0.2 * a.sin(), 0.05 * a)
//!     })
//!     .collect();
//! let report = fit_smoothing(&pts, &FitParams { n_control_points: 20, smoothing: 1e-5 }).unwrap();
//! assert_eq!(report.spline.control_points().len(), 20);
//! assert!(report.residual_ss <= 1e-5);
//! ```

use crate::bspline::{BSpline, DEGREE};
use nalgebra::{Cholesky, DMatrix, Dyn, Point3};

/// Settings of [`fit_smoothing`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitParams {
    /// Number of control points of the result (≥ 4; the thesis uses 20).
    pub n_control_points: usize,
    /// FITPACK's smoothing bound `s` on `Σ_j |g(u_j) − p_j|²` (m²; the thesis uses 1e-5).
    pub smoothing: f64,
}

/// Result of [`fit_smoothing`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// The fitted spline (clamped, domain `[0, 1]`).
    pub spline: BSpline,
    /// The data parameters u_j (normalised chord length, [0, 1]); one per input point.
    pub params: Vec<f64>,
    /// Σ_j |g(u_j) − p_j|²  (m²)
    pub residual_ss: f64,
    /// The Lagrange weight λ of the jump penalty that was used (0 = pure least squares;
    /// `f64::INFINITY` = all jumps zero, i.e. the least-squares cubic polynomial).
    pub penalty_weight: f64,
}

/// Why [`fit_smoothing`] could not fit.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum FitError {
    /// A cubic spline needs at least 4 control points; ask for more.
    #[error("a cubic B-spline needs at least 4 control points, got {got}")]
    TooFewControlPoints {
        /// The requested number of control points.
        got: usize,
    },
    /// Fewer distinct points (after merging consecutive duplicates) than control points; pass
    /// more points or ask for fewer control points.
    #[error("{got} distinct points, need at least {need} (one per control point)")]
    TooFewPoints {
        /// Number of distinct points.
        got: usize,
        /// Number needed (the number of control points).
        need: usize,
    },
    /// Input point `index` has a NaN or infinite coordinate; drop or repair it.
    #[error("point {index} has a non-finite coordinate")]
    NonFinite {
        /// Index of the first non-finite point.
        index: usize,
    },
    /// The smoothing bound `s` is negative or NaN; pass `s ≥ 0`.
    #[error("smoothing must be a non-negative number")]
    NegativeSmoothing,
    /// The normal equations could not be solved (numerically singular, or coordinates so large
    /// that the computation overflowed); check the input for degenerate or huge values.
    #[error("normal equations are singular")]
    Singular,
}

/// Fits a clamped cubic B-spline with `params.n_control_points` control points to the ordered
/// `points`, minimising the third-derivative jumps subject to `residual ≤ params.smoothing`
/// (FITPACK's criterion; see the module docs for how it differs from FITPACK).
pub fn fit_smoothing(points: &[Point3<f64>], params: &FitParams) -> Result<FitReport, FitError> {
    let n = params.n_control_points;
    if n < DEGREE + 1 {
        return Err(FitError::TooFewControlPoints { got: n });
    }
    if params.smoothing.is_nan() || params.smoothing < 0.0 {
        return Err(FitError::NegativeSmoothing);
    }
    if let Some(index) = points
        .iter()
        .position(|p| p.coords.iter().any(|c| !c.is_finite()))
    {
        return Err(FitError::NonFinite { index });
    }
    let (u, distinct) = chord_length_params(points).ok_or(FitError::Singular)?;
    if distinct.len() < n {
        return Err(FitError::TooFewPoints {
            got: distinct.len(),
            need: n,
        });
    }
    let knots = averaged_knots(&distinct, n);
    fit_fixed_knots(points, &u, knots, params.smoothing)
}

/// Normalised cumulative chord-length parameters, one per point, and the distinct parameter
/// values (consecutive points closer than 1e-12 of the total chord length share a parameter).
/// `None` when the chord length overflows.
fn chord_length_params(points: &[Point3<f64>]) -> Option<(Vec<f64>, Vec<f64>)> {
    if points.is_empty() {
        return Some((Vec::new(), Vec::new()));
    }
    let gaps: Vec<f64> = points.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
    let raw_total: f64 = gaps.iter().sum();
    if !raw_total.is_finite() {
        return None;
    }
    let merge = 1e-12 * raw_total;
    let mut cum = Vec::with_capacity(points.len());
    cum.push(0.0);
    let mut acc = 0.0;
    for g in &gaps {
        if *g > merge {
            acc += g;
        }
        cum.push(acc);
    }
    if acc <= 0.0 {
        // All points coincide: a single distinct parameter.
        return Some((vec![0.0; points.len()], vec![0.0]));
    }
    let mut u: Vec<f64> = cum.iter().map(|c| c / acc).collect();
    // Exact ends despite rounding; every point after the last real step sits at 1.
    for v in u.iter_mut().rev() {
        if *v >= 1.0 - 1e-15 {
            *v = 1.0;
        } else {
            break;
        }
    }
    let mut distinct = Vec::with_capacity(u.len());
    for &v in &u {
        if distinct.last().is_none_or(|&last| v > last) {
            distinct.push(v);
        }
    }
    Some((u, distinct))
}

/// Clamped knots on `[0, 1]` with `n − 4` interior knots by de Boor's averaging of the distinct,
/// strictly increasing parameters `ubar` (Piegl & Tiller Eq. 9.69); needs `ubar.len() ≥ n`.
fn averaged_knots(ubar: &[f64], n: usize) -> Vec<f64> {
    let m = ubar.len();
    let d = m as f64 / (n - DEGREE) as f64;
    let mut knots = Vec::with_capacity(n + DEGREE + 1);
    knots.extend([0.0; DEGREE + 1]);
    for j in 1..n - DEGREE {
        let x = j as f64 * d;
        let i = (x.floor() as usize).clamp(1, m - 1);
        let alpha = x - i as f64;
        knots.push((1.0 - alpha) * ubar[i - 1] + alpha * ubar[i]);
    }
    knots.extend([1.0; DEGREE + 1]);
    knots
}

/// The normal-equation pieces of one fit on a fixed knot vector.
struct Problem<'a> {
    points: &'a [Point3<f64>],
    /// `(first, B_first..first+3 (u_j))` for every point.
    rows: Vec<(usize, [f64; 4])>,
    btb: DMatrix<f64>,
    btp: DMatrix<f64>,
    jtj: DMatrix<f64>,
    n: usize,
}

impl Problem<'_> {
    /// Control points (n × 3) for penalty `lambda` (`None` when Cholesky fails or the result is
    /// not finite).
    fn solve(&self, lambda: f64) -> Option<DMatrix<f64>> {
        let a = if lambda > 0.0 {
            &self.btb + &self.jtj * lambda
        } else {
            self.btb.clone()
        };
        let chol = Cholesky::<f64, Dyn>::new(a)?;
        let c = chol.solve(&self.btp);
        c.iter().all(|v| v.is_finite()).then_some(c)
    }

    /// `Σ_j |g(u_j) − p_j|²` for control points `c` (n × 3).
    fn residual(&self, c: &DMatrix<f64>) -> f64 {
        self.rows
            .iter()
            .zip(self.points)
            .map(|((first, w), p)| {
                (0..3)
                    .map(|a| {
                        let g: f64 = (0..4).map(|j| w[j] * c[(first + j, a)]).sum();
                        (g - p[a]).powi(2)
                    })
                    .sum::<f64>()
            })
            .sum()
    }

    /// The least-squares cubic polynomial (all jumps zero) as B-spline control points: the
    /// coefficients of a polynomial are its blossom at `(t_{i+1}, t_{i+2}, t_{i+3})`.
    fn solve_polynomial(&self, knots: &[f64]) -> Option<DMatrix<f64>> {
        let (a, b) = (knots[DEGREE], knots[self.n]);
        let map = |t: f64| (2.0 * t - a - b) / (b - a);
        // P[i] = blossoms of 1, x, x², x³ (x on [-1, 1]) at the three knots after t_i.
        let p = DMatrix::from_fn(self.n, 4, |i, k| {
            let (x, y, z) = (map(knots[i + 1]), map(knots[i + 2]), map(knots[i + 3]));
            match k {
                0 => 1.0,
                1 => (x + y + z) / 3.0,
                2 => (x * y + y * z + x * z) / 3.0,
                _ => x * y * z,
            }
        });
        let mut g = DMatrix::<f64>::zeros(4, 4);
        let mut rhs = DMatrix::<f64>::zeros(4, 3);
        for ((first, w), pt) in self.rows.iter().zip(self.points) {
            let mut q = [0.0; 4];
            for (j, wj) in w.iter().enumerate() {
                for (k, qk) in q.iter_mut().enumerate() {
                    *qk += wj * p[(first + j, k)];
                }
            }
            for r in 0..4 {
                for c in 0..4 {
                    g[(r, c)] += q[r] * q[c];
                }
                for ax in 0..3 {
                    rhs[(r, ax)] += q[r] * pt[ax];
                }
            }
        }
        let coef = Cholesky::<f64, Dyn>::new(g)?.solve(&rhs);
        let c = &p * coef;
        c.iter().all(|v| v.is_finite()).then_some(c)
    }
}

/// Smoothing fit on a fixed, valid clamped knot vector with data parameters `u` (one per point,
/// inside the domain); see the module docs for the λ search.
fn fit_fixed_knots(
    points: &[Point3<f64>],
    u: &[f64],
    knots: Vec<f64>,
    smoothing: f64,
) -> Result<FitReport, FitError> {
    let n = knots.len() - DEGREE - 1;
    let shape =
        BSpline::new(knots.clone(), vec![Point3::origin(); n]).map_err(|_| FitError::Singular)?;

    let mut btb = DMatrix::<f64>::zeros(n, n);
    let mut btp = DMatrix::<f64>::zeros(n, 3);
    let mut rows = Vec::with_capacity(points.len());
    for (p, &uj) in points.iter().zip(u) {
        let e = shape.basis(uj);
        let w = e.values[0];
        for a in 0..4 {
            for b in 0..4 {
                btb[(e.first + a, e.first + b)] += w[a] * w[b];
            }
            for ax in 0..3 {
                btp[(e.first + a, ax)] += w[a] * p[ax];
            }
        }
        rows.push((e.first, w));
    }

    // Jump matrix: the third derivative is constant on each span.
    let thirds: Vec<(usize, [f64; 4])> = shape
        .nonempty_spans()
        .map(|(_, lo, hi)| {
            let (first, d) = shape.basis_derivatives::<4>(0.5 * (lo + hi));
            (first, d[3])
        })
        .collect();
    let n_jumps = thirds.len().saturating_sub(1);
    let mut jmat = DMatrix::<f64>::zeros(n_jumps, n);
    for (k, pair) in thirds.windows(2).enumerate() {
        let (fl, dl) = pair[0];
        let (fr, dr) = pair[1];
        for j in 0..4 {
            jmat[(k, fr + j)] += dr[j];
            jmat[(k, fl + j)] -= dl[j];
        }
    }
    let jtj = jmat.transpose() * &jmat;
    let problem = Problem {
        points,
        rows,
        btb,
        btp,
        jtj,
        n,
    };

    let finish = |c: &DMatrix<f64>, lambda: f64| -> Result<FitReport, FitError> {
        let ctrl: Vec<Point3<f64>> = (0..n)
            .map(|i| Point3::new(c[(i, 0)], c[(i, 1)], c[(i, 2)]))
            .collect();
        let spline = BSpline::new(knots.clone(), ctrl).map_err(|_| FitError::Singular)?;
        let residual_ss = problem.residual(c);
        if !residual_ss.is_finite() {
            return Err(FitError::Singular);
        }
        Ok(FitReport {
            spline,
            params: u.to_vec(),
            residual_ss,
            penalty_weight: lambda,
        })
    };

    let c0 = problem.solve(0.0).ok_or(FitError::Singular)?;
    let r0 = problem.residual(&c0);
    if n_jumps == 0 || r0 >= smoothing {
        return finish(&c0, 0.0);
    }
    let c_poly = problem.solve_polynomial(&knots).ok_or(FitError::Singular)?;
    let r_poly = problem.residual(&c_poly);
    if r_poly <= smoothing {
        return finish(&c_poly, f64::INFINITY);
    }

    // λ = 10^x · scale, with scale balancing the two quadratic forms.
    let trace_j = problem.jtj.trace();
    let scale = if trace_j > 0.0 {
        problem.btb.trace() / trace_j
    } else {
        1.0
    };
    let eval = |x: f64| -> (f64, Option<DMatrix<f64>>) {
        match problem.solve(10f64.powf(x) * scale) {
            Some(c) => (problem.residual(&c), Some(c)),
            // Too ill-conditioned: only happens for huge λ, where F → F(∞).
            None => (r_poly, None),
        }
    };
    const STEP: f64 = 1.0;
    const X_MIN: f64 = -40.0;
    const X_MAX: f64 = 20.0;
    let (r_mid, c_mid) = eval(0.0);
    let (mut x_lo, mut r_lo, mut c_lo, mut x_hi, mut r_hi);
    if r_mid <= smoothing && c_mid.is_some() {
        (x_lo, r_lo, c_lo) = (0.0, r_mid, c_mid);
        x_hi = f64::NAN;
        r_hi = f64::NAN;
        let mut x = 0.0;
        while x < X_MAX {
            x += STEP;
            let (r, c) = eval(x);
            if r <= smoothing && c.is_some() {
                (x_lo, r_lo, c_lo) = (x, r, c);
            } else {
                (x_hi, r_hi) = (x, r);
                break;
            }
        }
        if x_hi.is_nan() {
            let c = c_lo.ok_or(FitError::Singular)?;
            return finish(&c, 10f64.powf(x_lo) * scale);
        }
    } else {
        (x_hi, r_hi) = (0.0, r_mid);
        x_lo = f64::NAN;
        r_lo = f64::NAN;
        c_lo = None;
        let mut x = 0.0;
        while x > X_MIN {
            x -= STEP;
            let (r, c) = eval(x);
            if r <= smoothing && c.is_some() {
                (x_lo, r_lo, c_lo) = (x, r, c);
                break;
            }
            (x_hi, r_hi) = (x, r);
        }
        if x_lo.is_nan() {
            // s is within rounding of F(0): the least-squares spline is the answer.
            return finish(&c0, 0.0);
        }
    }

    // Illinois regula falsi on g(x) = F(10^x scale) − s, keeping the feasible end.
    const REL_TOL: f64 = 1e-3;
    let (mut g_lo, mut g_hi) = (r_lo - smoothing, r_hi - smoothing);
    let mut side = 0i8;
    for _ in 0..200 {
        if r_lo >= (1.0 - REL_TOL) * smoothing || x_hi - x_lo < 1e-12 {
            break;
        }
        let mut x = (x_lo * g_hi - x_hi * g_lo) / (g_hi - g_lo);
        if !(x > x_lo && x < x_hi) {
            x = 0.5 * (x_lo + x_hi);
        }
        let (r, c) = eval(x);
        if r <= smoothing && c.is_some() {
            (x_lo, r_lo, c_lo) = (x, r, c);
            g_lo = r - smoothing;
            if side == -1 {
                g_hi *= 0.5;
            }
            side = -1;
        } else {
            x_hi = x;
            g_hi = r - smoothing;
            if side == 1 {
                g_lo *= 0.5;
            }
            side = 1;
        }
    }
    let c = c_lo.ok_or(FitError::Singular)?;
    finish(&c, 10f64.powf(x_lo) * scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn p3(x: f64, y: f64, z: f64) -> Point3<f64> {
        Point3::new(x, y, z)
    }

    /// Deterministic standard normal samples (xorshift64* + Box–Muller).
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            let v = self.0.wrapping_mul(0x2545_f491_4f6c_dd1d);
            ((v >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (a, b) = (self.uniform(), self.uniform());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        }
    }

    const RADIUS: f64 = 0.1;
    const ANGLE: f64 = 5.0;
    const SIGMA: f64 = 0.5e-3;
    const M: usize = 300;

    /// A 5 rad arc of radius 0.1 m in the z = 0.3 plane with isotropic noise σ = 0.5 mm.
    fn noisy_arc(seed: u64) -> Vec<Point3<f64>> {
        let mut rng = Rng(seed);
        (0..M)
            .map(|i| {
                let a = ANGLE * i as f64 / (M - 1) as f64;
                p3(
                    RADIUS * a.cos() + SIGMA * rng.normal(),
                    RADIUS * a.sin() + SIGMA * rng.normal(),
                    0.3 + SIGMA * rng.normal(),
                )
            })
            .collect()
    }

    /// Distance from `q` to the true arc (the circle in the z = 0.3 plane, angles 0..5 rad).
    fn arc_distance(q: &Point3<f64>) -> f64 {
        let ang = q.y.atan2(q.x).rem_euclid(std::f64::consts::TAU);
        let ang = if ang > 0.5 * (ANGLE + std::f64::consts::TAU) {
            0.0
        } else {
            ang.min(ANGLE)
        };
        (q - p3(RADIUS * ang.cos(), RADIUS * ang.sin(), 0.3)).norm()
    }

    fn jump_sum(s: &BSpline) -> f64 {
        s.third_derivative_jumps()
            .iter()
            .map(|d| d.norm_squared())
            .sum()
    }

    fn fit(points: &[Point3<f64>], n: usize, s: f64) -> FitReport {
        fit_smoothing(
            points,
            &FitParams {
                n_control_points: n,
                smoothing: s,
            },
        )
        .unwrap()
    }

    #[test]
    fn straight_line_is_reproduced_exactly_with_s_zero() {
        // Uneven samples of a segment: chord length is then exactly the line's parameter, and
        // the spline with control points at the Greville abscissae is the line itself.
        let (a, b) = (p3(0.1, -0.2, 0.4), p3(0.6, 0.3, 0.2));
        let fr: Vec<f64> = (0..40).map(|i| (i as f64 / 39.0).powf(1.3)).collect();
        let pts: Vec<_> = fr.iter().map(|&t| a + (b - a) * t).collect();
        let r = fit(&pts, 9, 0.0);
        assert_eq!(r.penalty_weight, 0.0);
        assert!(r.residual_ss < 1e-24, "{}", r.residual_ss);
        let t = r.spline.knots();
        for (i, c) in r.spline.control_points().iter().enumerate() {
            let xi = (t[i + 1] + t[i + 2] + t[i + 3]) / 3.0;
            assert!((c - (a + (b - a) * xi)).norm() < 1e-9, "ctrl {i}");
        }
        for (u, f) in r.params.iter().zip(&fr) {
            assert!((u - f).abs() < 1e-12);
        }
    }

    /// A random spline and data parameters with 3 random values in every span plus both ends.
    fn arb_spline_and_params() -> impl Strategy<Value = (BSpline, Vec<f64>)> {
        (4usize..14).prop_flat_map(|n| {
            (
                prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0), n),
                prop::collection::vec(0.2f64..1.0, n - 3),
                prop::collection::vec(0.02f64..0.98, 3 * (n - 3)),
            )
                .prop_map(|(pts, gaps, fracs)| {
                    let total: f64 = gaps.iter().sum();
                    let mut knots = vec![0.0; 4];
                    let mut acc = 0.0;
                    for g in &gaps[..gaps.len() - 1] {
                        acc += g / total;
                        knots.push(acc);
                    }
                    knots.extend([1.0; 4]);
                    let mut u = vec![0.0, 1.0];
                    for (k, f) in fracs.iter().enumerate() {
                        let span = 3 + k / 3;
                        u.push(knots[span] + f * (knots[span + 1] - knots[span]));
                    }
                    u.sort_by(f64::total_cmp);
                    let ctrl = pts.into_iter().map(|(x, y, z)| p3(x, y, z)).collect();
                    (BSpline::new(knots, ctrl).unwrap(), u)
                })
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]

        #[test]
        fn fixed_knots_reproduce_a_known_spline((s, u) in arb_spline_and_params()) {
            let pts: Vec<_> = u.iter().map(|&v| s.point(v)).collect();
            let r = fit_fixed_knots(&pts, &u, s.knots().to_vec(), 0.0).unwrap();
            prop_assert_eq!(r.penalty_weight, 0.0);
            for (c, e) in r.spline.control_points().iter().zip(s.control_points()) {
                prop_assert!((c - e).norm() < 1e-9, "{} vs {}", c, e);
            }
            prop_assert!(r.residual_ss < 1e-18);
        }

        #[test]
        fn knots_are_valid_and_every_span_has_data(
            n in 4usize..25,
            extra in 0usize..60,
            steps in prop::collection::vec(0.001f64..1.0, 90),
        ) {
            let m = n + extra;
            let mut acc = 0.0;
            let ubar: Vec<f64> = steps[..m]
                .iter()
                .enumerate()
                .map(|(i, s)| { if i > 0 { acc += s; } acc })
                .collect();
            let total = *ubar.last().unwrap();
            let ubar: Vec<f64> = ubar.iter().map(|v| v / total).collect();
            let knots = averaged_knots(&ubar, n);
            prop_assert_eq!(knots.len(), n + 4);
            let shape = BSpline::new(knots.clone(), vec![Point3::origin(); n]);
            prop_assert!(shape.is_ok());
            for i in 3..n {
                prop_assert!(knots[i + 1] > knots[i], "span {} empty", i);
                // A data parameter in the closed span.
                prop_assert!(
                    ubar.iter().any(|&v| v >= knots[i] && v <= knots[i + 1]),
                    "no data in span {}", i
                );
            }
        }

    }

    proptest! {
        // Each case runs five full fits.
        #![proptest_config(ProptestConfig::with_cases(12))]

        #[test]
        fn residual_is_monotone_in_lambda(seed in 1u64..1000) {
            // The λ search relies on F(λ) being non-decreasing.
            let pts = noisy_arc(seed);
            let (u, distinct) = chord_length_params(&pts).unwrap();
            let knots = averaged_knots(&distinct, 12);
            let r_small = fit_fixed_knots(&pts, &u, knots.clone(), 0.0).unwrap().residual_ss;
            let mut prev = r_small;
            for s_mult in [1.05, 1.3, 2.0, 5.0] {
                let r = fit_fixed_knots(&pts, &u, knots.clone(), s_mult * r_small).unwrap();
                prop_assert!(r.residual_ss >= prev * (1.0 - 1e-12));
                prev = r.residual_ss;
            }
        }
    }

    #[test]
    fn noisy_circle_arc_stays_within_noise_level() {
        // s = (m − n)·3σ², the expected residual of a least-squares fit with n free control
        // points to data with isotropic noise σ, and s = m·3σ², the residual of the true curve.
        for seed in 1..=6 {
            let pts = noisy_arc(seed);
            let data_dev: Vec<f64> = pts.iter().map(arc_distance).collect();
            let data_rms = (data_dev.iter().map(|d| d * d).sum::<f64>() / M as f64).sqrt();
            for dof in [M - 20, M] {
                let s = dof as f64 * 3.0 * SIGMA * SIGMA;
                let r = fit(&pts, 20, s);
                assert!(r.residual_ss <= s, "seed {seed}");
                if r.penalty_weight > 0.0 {
                    assert!(r.residual_ss >= (1.0 - 1.1e-3) * s);
                }
                let (mut interior_max, mut max_err, mut sum_sq, n) = (0.0f64, 0.0f64, 0.0, 1000);
                for k in 0..=n {
                    let u = k as f64 / n as f64;
                    let d = arc_distance(&r.spline.point(u));
                    max_err = max_err.max(d);
                    if (0.05..=0.95).contains(&u) {
                        interior_max = interior_max.max(d);
                    }
                    sum_sq += d * d;
                }
                let rms = (sum_sq / (n + 1) as f64).sqrt();
                // Away from the ends the curve is within 2σ of the truth everywhere, and on
                // average much closer to it than the data are.
                assert!(interior_max < 2.0 * SIGMA, "seed {seed}: {interior_max}");
                assert!(
                    rms < 0.5 * data_rms,
                    "seed {seed}: rms {rms} vs data {data_rms}"
                );
                // The end spans rest on few points, and smoothing moves misfit there where it
                // is cheapest: a looser bound.
                assert!(max_err < 6.0 * SIGMA, "seed {seed}: max {max_err}");
                // Length close to the true arc length 0.5 m.
                let l = r.spline.arc_length();
                assert!((l - ANGLE * RADIUS).abs() < 2e-3, "{l}");
            }
        }
    }

    #[test]
    fn larger_s_is_smoother_and_residual_tracks_s() {
        let pts = noisy_arc(11);
        let s1 = M as f64 * 3.0 * SIGMA * SIGMA;
        let lsq = fit(&pts, 20, 0.0);
        let a = fit(&pts, 20, s1);
        let b = fit(&pts, 20, 2.0 * s1);
        assert_eq!(lsq.penalty_weight, 0.0);
        for (r, s) in [(&a, s1), (&b, 2.0 * s1)] {
            assert!(r.residual_ss <= s, "{} > {s}", r.residual_ss);
            assert!(
                (r.residual_ss - s).abs() <= 1.1e-3 * s,
                "{} vs {s}",
                r.residual_ss
            );
        }
        assert!(b.penalty_weight > a.penalty_weight);
        let (j0, ja, jb) = (
            jump_sum(&lsq.spline),
            jump_sum(&a.spline),
            jump_sum(&b.spline),
        );
        assert!(ja < j0 && jb < ja, "{j0} {ja} {jb}");
    }

    #[test]
    fn huge_s_gives_the_least_squares_cubic() {
        let pts = noisy_arc(3);
        let r = fit(&pts, 12, 1.0);
        assert_eq!(r.penalty_weight, f64::INFINITY);
        assert!(r.residual_ss <= 1.0);
        let j_lsq = jump_sum(&fit(&pts, 12, 0.0).spline);
        assert!(
            jump_sum(&r.spline) < 1e-16 * j_lsq.max(1.0),
            "{}",
            jump_sum(&r.spline)
        );
        // It is the best cubic: a fit with 4 control points (one Bézier piece) gives the same
        // residual.
        let bez = fit(&pts, 4, 0.0);
        assert!((bez.residual_ss - r.residual_ss).abs() < 1e-12 * r.residual_ss.max(1e-300));
        let g = r.spline.point(0.37) - bez.spline.point(0.37);
        assert!(g.norm() < 1e-9);
        // s = +∞ is allowed and gives the same.
        assert_eq!(fit(&pts, 12, f64::INFINITY).penalty_weight, f64::INFINITY);
    }

    #[test]
    fn thesis_setting_on_noisy_data_is_least_squares() {
        // 20 control points, s = 1e-5 m² and 300 points with 0.5 mm noise: F(0) ≈ 300·3·σ² ≈
        // 2e-4 > s, so λ = 0 (see module docs).
        let pts = noisy_arc(5);
        let r = fit(&pts, 20, 1e-5);
        assert_eq!(r.penalty_weight, 0.0);
        assert!(r.residual_ss > 1e-5);
    }

    #[test]
    fn endpoint_behaviour() {
        let pts: Vec<_> = (0..120)
            .map(|i| {
                let a = 2.5 * i as f64 / 119.0;
                p3(RADIUS * a.cos(), RADIUS * a.sin(), 0.3 + 0.02 * a)
            })
            .collect();
        let r = fit(&pts, 20, 1e-9);
        assert_eq!(r.params.len(), pts.len());
        assert_eq!(r.params[0], 0.0);
        assert_eq!(*r.params.last().unwrap(), 1.0);
        assert_eq!(r.spline.domain(), (0.0, 1.0));
        let c = r.spline.control_points();
        // Clamped: the curve starts at the first and ends at the last control point ...
        assert!((r.spline.point(0.0) - c[0]).norm() < 1e-15);
        assert!((r.spline.point(1.0) - c[19]).norm() < 1e-15);
        // ... which lie on the first / last data point up to the residual.
        let tol = r.residual_ss.sqrt() + 1e-6;
        assert!((c[0] - pts[0]).norm() < tol);
        assert!((c[19] - pts[119]).norm() < tol);
        // The end tangent follows the data direction.
        let t0 = r.spline.derivative1(0.0).normalize();
        let data_t0: Vector3<f64> = (pts[1] - pts[0]).normalize();
        assert!(t0.dot(&data_t0) > 0.999);
    }

    #[test]
    fn duplicates_are_merged_for_parameters() {
        let mut pts: Vec<_> = (0..10).map(|i| p3(i as f64 * 0.01, 0.0, 0.0)).collect();
        pts.insert(4, pts[3]);
        pts.insert(0, pts[0]);
        let r = fit(&pts, 6, 0.0);
        assert_eq!(r.params.len(), 12);
        assert_eq!(r.params[0], r.params[1]);
        assert_eq!(r.params[4], r.params[5]);
        assert!((r.params[6] - 4.0 / 9.0).abs() < 1e-12);
        assert!(r.residual_ss < 1e-24);
        // Distinct count: 5 distinct points repeated are not enough for 6 control points.
        let few: Vec<_> = (0..10).map(|i| p3((i / 2) as f64, 0.0, 0.0)).collect();
        assert_eq!(
            fit_smoothing(
                &few,
                &FitParams {
                    n_control_points: 6,
                    smoothing: 0.0
                }
            ),
            Err(FitError::TooFewPoints { got: 5, need: 6 })
        );
        let same = vec![p3(1.0, 1.0, 1.0); 10];
        assert_eq!(
            fit_smoothing(
                &same,
                &FitParams {
                    n_control_points: 4,
                    smoothing: 0.0
                }
            ),
            Err(FitError::TooFewPoints { got: 1, need: 4 })
        );
    }

    #[test]
    fn minimum_points_interpolate() {
        // Exactly n distinct points: the least-squares spline interpolates them.
        let pts: Vec<_> = (0..8)
            .map(|i| {
                let t = i as f64;
                p3(t, (t * 0.7).sin(), 0.1 * t * t)
            })
            .collect();
        let r = fit(&pts, 8, 0.0);
        assert!(r.residual_ss < 1e-20, "{}", r.residual_ss);
    }

    #[test]
    fn error_cases() {
        let good = noisy_arc(1);
        let params = |n, s| FitParams {
            n_control_points: n,
            smoothing: s,
        };
        let mut bad = good.clone();
        bad[3].y = f64::NAN;
        assert_eq!(
            fit_smoothing(&bad, &params(20, 1e-5)),
            Err(FitError::NonFinite { index: 3 })
        );
        bad[3].y = 0.0;
        bad[7].z = f64::NEG_INFINITY;
        assert_eq!(
            fit_smoothing(&bad, &params(20, 1e-5)),
            Err(FitError::NonFinite { index: 7 })
        );
        assert_eq!(
            fit_smoothing(&good, &params(3, 1e-5)),
            Err(FitError::TooFewControlPoints { got: 3 })
        );
        assert_eq!(
            fit_smoothing(&good[..19], &params(20, 1e-5)),
            Err(FitError::TooFewPoints { got: 19, need: 20 })
        );
        assert_eq!(
            fit_smoothing(&[], &params(4, 0.0)),
            Err(FitError::TooFewPoints { got: 0, need: 4 })
        );
        assert_eq!(
            fit_smoothing(&good, &params(20, -1e-9)),
            Err(FitError::NegativeSmoothing)
        );
        assert_eq!(
            fit_smoothing(&good, &params(20, f64::NAN)),
            Err(FitError::NegativeSmoothing)
        );
        let huge: Vec<_> = good.iter().map(|p| p * 1e300).collect();
        assert_eq!(
            fit_smoothing(&huge, &params(20, 1e-5)),
            Err(FitError::Singular)
        );
    }
}
