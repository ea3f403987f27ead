//! L-BFGS on a combined cost-and-gradient objective, and Levenberg–Marquardt on one that also
//! gives a Gauss–Newton Hessian.
//!
//! The thesis uses SciPy's L-BFGS-B for the depth affine and the refinement. We use argmin's
//! L-BFGS with a Moré–Thuente line search (a well-kept crate; argmin has no L-BFGS-B). The only
//! bound the thesis needs, a positive depth scale, is removed by optimising its logarithm (see
//! [`crate::init`]); the refinement is unbounded in the thesis too.
//!
//! argmin asks for cost and gradient separately; our objectives compute both in one pass, so
//! [`minimize`] caches the last evaluation and keeps the best point seen, which is also what it
//! returns when the line search gives up on a non-smooth step (e.g. a sample crossing a pixel
//! cell border of the distance map).
//!
//! [`minimize_lm`] is the damped Gauss–Newton method for the refinement's sums of (robustified)
//! squares (issue 14): each step solves `(H + μI) h = −g` with the objective's own Gauss–Newton
//! `H` (for 60 parameters a dense Cholesky costs microseconds), and is taken only when the true
//! cost falls; `μ` follows the gain ratio as in Madsen, Nielsen & Tingleff, *Methods for
//! non-linear least squares problems* (2004), Algorithm 3.16. It is written here rather than
//! taken from a crate because the refinement's cost is not a residual vector: its robust terms
//! are reweighted and summed per sample into `H` directly (IRLS), which the residual-and-Jacobian
//! interface of e.g. the `levenberg-marquardt` crate cannot express without a dense Jacobian.

use std::cell::RefCell;

use argmin::core::{CostFunction, Error as ArgminError, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::{DMatrix, DVector};

/// A smooth objective that returns its value and writes its gradient into `grad`.
pub trait Objective {
    /// Value at `x`; `grad` (same length as `x`) receives the gradient.
    fn evaluate(&self, x: &[f64], grad: &mut [f64]) -> f64;
}

/// An [`Objective`] that also gives a Gauss–Newton approximation of its Hessian: positive
/// semi-definite, exact for the quadratic terms.
pub trait GaussNewton: Objective {
    /// Value at `x`; `grad` receives the gradient and `hessian` (n × n, any content on entry) the
    /// Gauss–Newton Hessian.
    fn linearize(&self, x: &[f64], grad: &mut [f64], hessian: &mut DMatrix<f64>) -> f64;
}

/// What [`minimize`] and [`minimize_lm`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// The best point evaluated.
    pub x: Vec<f64>,
    /// The objective at `x`.
    pub cost: f64,
    /// The objective at the start.
    pub initial_cost: f64,
    /// L-BFGS iterations done.
    pub iterations: u64,
    /// Objective evaluations done.
    pub evaluations: u64,
}

struct Cached<'a, O: Objective> {
    objective: &'a O,
    state: RefCell<CacheState>,
}

struct CacheState {
    last_x: Vec<f64>,
    last_cost: f64,
    last_grad: Vec<f64>,
    best_x: Vec<f64>,
    best_cost: f64,
    evaluations: u64,
}

impl<O: Objective> Cached<'_, O> {
    fn eval(&self, x: &[f64]) -> (f64, Vec<f64>) {
        let mut s = self.state.borrow_mut();
        if s.evaluations > 0 && s.last_x.as_slice() == x {
            return (s.last_cost, s.last_grad.clone());
        }
        let mut grad = vec![0.0; x.len()];
        let cost = self.objective.evaluate(x, &mut grad);
        s.evaluations += 1;
        s.last_x.clear();
        s.last_x.extend_from_slice(x);
        s.last_cost = cost;
        s.last_grad.clone_from(&grad);
        if cost.is_finite() && cost < s.best_cost {
            s.best_cost = cost;
            s.best_x.clear();
            s.best_x.extend_from_slice(x);
        }
        (cost, grad)
    }
}

/// Iterations stop when the cost changes by less than this between iterations; our costs are in
/// pixels (order 0.1–10), so this is far below anything that moves a sample.
pub const COST_TOLERANCE: f64 = 1e-7;

/// Minimises `objective` from `x0` with at most `max_iters` L-BFGS iterations (memory 7).
/// Never fails: when the solver stops on an error the best point seen is returned.
pub fn minimize<O: Objective>(objective: &O, x0: Vec<f64>, max_iters: u64) -> Solution {
    let n = x0.len();
    let problem = Cached {
        objective,
        state: RefCell::new(CacheState {
            last_x: Vec::with_capacity(n),
            last_cost: f64::INFINITY,
            last_grad: vec![0.0; n],
            best_x: x0.clone(),
            best_cost: f64::INFINITY,
            evaluations: 0,
        }),
    };
    let initial_cost = problem.eval(&x0).0;
    let mut iterations = 0;
    if max_iters > 0 && n > 0 {
        let solver = LBFGS::new(MoreThuenteLineSearch::new(), 7)
            .with_tolerance_grad(1e-9)
            .and_then(|s| s.with_tolerance_cost(COST_TOLERANCE));
        if let Ok(solver) = solver {
            let run = Executor::new(&problem, solver)
                .configure(|state| state.param(x0).max_iters(max_iters))
                .run();
            if let Ok(result) = run {
                iterations = result.state().get_iter();
            }
        }
    }
    let s = problem.state.into_inner();
    Solution {
        x: s.best_x,
        cost: s.best_cost,
        initial_cost,
        iterations,
        evaluations: s.evaluations,
    }
}

/// [`minimize_lm`] stops when `μ` exceeds this times the Hessian's largest diagonal entry: no step
/// short enough to trust lowers the cost.
const LM_MAX_DAMPING: f64 = 1e12;

/// When [`minimize_lm_until`] takes a minimisation to have stalled: `steps` accepted steps in a
/// row each lowered the cost by less than `rel` of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stall {
    /// The relative decrease below which a step counts as stalled (0: none does).
    pub rel: f64,
    /// How many stalled steps in a row end the minimisation.
    pub steps: u32,
}

impl Stall {
    /// No stall test: only the budget and the other tests of [`minimize_lm`] end it.
    pub const NEVER: Stall = Stall { rel: 0.0, steps: 1 };

    /// Stalled after [`STALL_STEPS`] steps of less than `rel` each.
    pub fn after(rel: f64) -> Stall {
        Stall {
            rel,
            steps: STALL_STEPS,
        }
    }
}

/// The stalled steps in a row that end a stage ([`Stall::after`]): one step of little gain may
/// precede a large one (the damping had to fall first), three in a row rarely do.
pub const STALL_STEPS: u32 = 3;

/// Minimises `objective` from `x0` with Levenberg–Marquardt, at most `max_iters` trial steps
/// (each one evaluation, after the one at `x0`). Stops when a step lowers the cost by less than
/// [`COST_TOLERANCE`], the gradient vanishes, or no damped step lowers it. Never fails, never
/// returns a point worse than `x0`. `iterations` counts the accepted steps.
pub fn minimize_lm<O: GaussNewton>(objective: &O, x0: Vec<f64>, max_iters: u64) -> Solution {
    minimize_lm_until(objective, x0, max_iters, Stall::NEVER)
}

/// [`minimize_lm`] that also stops once it has stalled ([`Stall`]): it then creeps along a flat
/// valley, each step buying less than `stall.rel` of the cost.
pub fn minimize_lm_until<O: GaussNewton>(
    objective: &O,
    x0: Vec<f64>,
    max_iters: u64,
    stall: Stall,
) -> Solution {
    let n = x0.len();
    let mut x = DVector::from_vec(x0);
    let mut grad = DVector::zeros(n);
    let mut hessian = DMatrix::zeros(n, n);
    let mut cost = objective.linearize(x.as_slice(), grad.as_mut_slice(), &mut hessian);
    let initial_cost = cost;
    let (mut evaluations, mut iterations) = (1u64, 0u64);
    let mut trial_grad = DVector::zeros(n);
    let mut trial_hessian = DMatrix::zeros(n, n);
    let scale = |h: &DMatrix<f64>| h.diagonal().iter().fold(0.0f64, |m, d| m.max(*d));
    let mut mu = 1e-3 * scale(&hessian).max(f64::MIN_POSITIVE);
    let mut nu = 2.0;
    let mut stalled = 0u32;
    while cost.is_finite() && n > 0 && evaluations <= max_iters {
        if grad.amax() <= 1e-12 {
            break;
        }
        let mut damped = hessian.clone();
        for i in 0..n {
            damped[(i, i)] += mu;
        }
        let step = damped.cholesky().map(|c| c.solve(&(-&grad)));
        let Some(step) = step.filter(|h| h.iter().all(|v| v.is_finite())) else {
            mu *= nu;
            nu *= 2.0;
            if mu > LM_MAX_DAMPING * scale(&hessian).max(1.0) {
                break;
            }
            continue;
        };
        if step.norm() <= 1e-12 * (x.norm() + 1e-12) {
            break;
        }
        let trial = &x + &step;
        let trial_cost = objective.linearize(
            trial.as_slice(),
            trial_grad.as_mut_slice(),
            &mut trial_hessian,
        );
        evaluations += 1;
        // the decrease the quadratic model predicts: −gᵀh − ½hᵀHh = ½hᵀ(μh − g)
        let predicted = 0.5 * step.dot(&(&step * mu - &grad));
        let gain = (cost - trial_cost) / predicted;
        if trial_cost.is_finite() && trial_cost < cost && gain > 0.0 {
            let decrease = cost - trial_cost;
            stalled = if decrease < stall.rel * trial_cost {
                stalled + 1
            } else {
                0
            };
            x = trial;
            cost = trial_cost;
            std::mem::swap(&mut grad, &mut trial_grad);
            std::mem::swap(&mut hessian, &mut trial_hessian);
            iterations += 1;
            mu *= (1.0 - (2.0 * gain - 1.0).powi(3)).max(1.0 / 3.0);
            nu = 2.0;
            if decrease < COST_TOLERANCE || stalled >= stall.steps.max(1) {
                break;
            }
        } else {
            mu *= nu;
            nu *= 2.0;
            if mu > LM_MAX_DAMPING * scale(&hessian).max(1.0) {
                break;
            }
        }
    }
    Solution {
        x: x.data.into(),
        cost,
        initial_cost,
        iterations,
        evaluations,
    }
}

// argmin takes the problem by value; a reference to our cached wrapper is enough.
impl<O: Objective> CostFunction for &Cached<'_, O> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> Result<f64, ArgminError> {
        Ok(self.eval(x).0)
    }
}

impl<O: Objective> Gradient for &Cached<'_, O> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, x: &Vec<f64>) -> Result<Vec<f64>, ArgminError> {
        Ok(self.eval(x).1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rosenbrock;
    impl Objective for Rosenbrock {
        fn evaluate(&self, x: &[f64], g: &mut [f64]) -> f64 {
            let (a, b) = (x[0], x[1]);
            g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
            g[1] = 200.0 * (b - a * a);
            (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
        }
    }

    #[test]
    fn finds_the_rosenbrock_minimum() {
        let s = minimize(&Rosenbrock, vec![-1.2, 1.0], 200);
        assert!(
            (s.x[0] - 1.0).abs() < 1e-6 && (s.x[1] - 1.0).abs() < 1e-6,
            "{s:?}"
        );
        assert!(s.cost < 1e-10 && s.initial_cost > 1.0);
        assert!(s.iterations > 5);
    }

    impl GaussNewton for Rosenbrock {
        // residuals r = (1 − a, 10 (b − a²)); H = JᵀJ·2
        fn linearize(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
            let a = x[0];
            let j = nalgebra::Matrix2::new(-1.0, 0.0, -20.0 * a, 10.0);
            let jtj = j.transpose() * j * 2.0;
            h.copy_from(&jtj);
            self.evaluate(x, g)
        }
    }

    #[test]
    fn levenberg_marquardt_finds_the_rosenbrock_minimum_in_fewer_evaluations() {
        let lm = minimize_lm(&Rosenbrock, vec![-1.2, 1.0], 200);
        assert!(
            (lm.x[0] - 1.0).abs() < 1e-5 && (lm.x[1] - 1.0).abs() < 1e-5,
            "{lm:?}"
        );
        assert!(lm.initial_cost > 1.0 && lm.cost < 1e-9, "{lm:?}");
        let bfgs = minimize(&Rosenbrock, vec![-1.2, 1.0], 200);
        assert!(lm.evaluations < bfgs.evaluations, "{lm:?} {bfgs:?}");
    }

    /// A quadratic `½ (x − c)ᵀ A (x − c) + 2`: one undamped Gauss–Newton step is exact, so LM
    /// lands on `c` within a few steps of shrinking damping.
    struct Quadratic;
    impl Objective for Quadratic {
        fn evaluate(&self, x: &[f64], g: &mut [f64]) -> f64 {
            let (d0, d1) = (x[0] - 3.0, x[1] + 1.0);
            g[0] = 4.0 * d0 + d1;
            g[1] = d0 + 2.0 * d1;
            0.5 * (4.0 * d0 * d0 + 2.0 * d0 * d1 + 2.0 * d1 * d1) + 2.0
        }
    }
    impl GaussNewton for Quadratic {
        fn linearize(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
            h.copy_from(&nalgebra::Matrix2::new(4.0, 1.0, 1.0, 2.0));
            self.evaluate(x, g)
        }
    }

    /// `1 + (x − 1)²` with a Gauss–Newton Hessian 1000× too steep: every step goes a
    /// thousandth of the way, lowering the cost by about 0.1 % of it (the excess decays by a
    /// factor 0.998 a step).
    struct Creeping;
    impl Objective for Creeping {
        fn evaluate(&self, x: &[f64], g: &mut [f64]) -> f64 {
            g[0] = 2.0 * (x[0] - 1.0);
            1.0 + (x[0] - 1.0).powi(2)
        }
    }
    impl GaussNewton for Creeping {
        fn linearize(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
            h[(0, 0)] = 2000.0;
            self.evaluate(x, g)
        }
    }

    #[test]
    fn a_stalled_minimisation_ends_after_three_small_steps_not_at_its_budget() {
        // Without a stall test the creep runs its whole budget (each step gains ~1e-3 of the
        // cost, far above COST_TOLERANCE).
        let never = minimize_lm(&Creeping, vec![0.0], 100);
        assert_eq!(never.evaluations, 101, "{never:?}");
        assert_eq!(never.iterations, 100, "{never:?}");
        // Steps of ~1e-3 each are stalled below 1e-2: three of them, then it stops.
        let stalled = minimize_lm_until(&Creeping, vec![0.0], 100, Stall::after(1e-2));
        assert_eq!(stalled.iterations, STALL_STEPS as u64, "{stalled:?}");
        assert_eq!(stalled.evaluations, 1 + STALL_STEPS as u64, "{stalled:?}");
        let first_three = minimize_lm(&Creeping, vec![0.0], STALL_STEPS as u64);
        assert_eq!(stalled, first_three, "the same steps, only fewer");
        // Above the limit they are not stalled: the budget ends it.
        let going = minimize_lm_until(&Creeping, vec![0.0], 100, Stall::after(1e-4));
        assert_eq!(going, never);
    }

    #[test]
    fn levenberg_marquardt_solves_a_quadratic_and_respects_its_budget() {
        let s = minimize_lm(&Quadratic, vec![0.0, 0.0], 50);
        assert!(
            (s.x[0] - 3.0).abs() < 1e-6 && (s.x[1] + 1.0).abs() < 1e-6,
            "{s:?}"
        );
        assert!((s.cost - 2.0).abs() < 1e-10 && s.evaluations <= 10, "{s:?}");
        let none = minimize_lm(&Quadratic, vec![0.0, 0.0], 0);
        assert_eq!(none.evaluations, 1);
        assert_eq!(none.x, vec![0.0, 0.0]);
        let one = minimize_lm(&Quadratic, vec![0.0, 0.0], 1);
        assert!(
            one.evaluations == 2 && one.cost < one.initial_cost,
            "{one:?}"
        );
    }

    /// A Hessian that lies (it claims a curvature 100× too small): steps overshoot, are refused,
    /// and the damping brings the cost down anyway, never above the start.
    struct Liar;
    impl Objective for Liar {
        fn evaluate(&self, x: &[f64], g: &mut [f64]) -> f64 {
            g[0] = 200.0 * x[0];
            100.0 * x[0] * x[0]
        }
    }
    impl GaussNewton for Liar {
        fn linearize(&self, x: &[f64], g: &mut [f64], h: &mut DMatrix<f64>) -> f64 {
            h[(0, 0)] = 2.0;
            self.evaluate(x, g)
        }
    }

    #[test]
    fn levenberg_marquardt_refuses_steps_that_raise_the_cost() {
        let s = minimize_lm(&Liar, vec![1.0], 100);
        assert!(s.cost < 1e-6 && s.cost <= s.initial_cost, "{s:?}");
        assert!(
            s.evaluations > s.iterations + 1,
            "some steps were refused: {s:?}"
        );
    }

    struct Abs;
    impl Objective for Abs {
        fn evaluate(&self, x: &[f64], g: &mut [f64]) -> f64 {
            g[0] = x[0].signum();
            x[0].abs() + 3.0
        }
    }

    #[test]
    fn non_smooth_objective_returns_the_best_point_seen() {
        let s = minimize(&Abs, vec![2.0], 50);
        assert!(s.cost <= 5.0 && s.cost >= 3.0);
        assert!(s.x[0].abs() <= 2.0);
        let zero = minimize(&Abs, vec![2.0], 0);
        assert_eq!(zero.x, vec![2.0]);
        assert_eq!(zero.cost, 5.0);
    }
}
