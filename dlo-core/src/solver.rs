//! L-BFGS on a combined cost-and-gradient objective.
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

use std::cell::RefCell;

use argmin::core::{CostFunction, Error as ArgminError, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;

/// A smooth objective that returns its value and writes its gradient into `grad`.
pub trait Objective {
    /// Value at `x`; `grad` (same length as `x`) receives the gradient.
    fn evaluate(&self, x: &[f64], grad: &mut [f64]) -> f64;
}

/// What [`minimize`] found.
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
