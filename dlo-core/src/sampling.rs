//! Sub-pixel sampling of a distance map and the one-sided Chamfer distance (thesis section 3.6,
//! Eqs. 3.4 and 3.5).
//!
//! Projected spline samples fall between pixel centres. Rounding them would make the Chamfer
//! residual piecewise constant, useless to a gradient-based optimiser, so the distance transform
//! is interpolated bilinearly (Eq. 3.5): with `u = u0 + γ`, `v = v0 + η`, `u0 = ⌊u⌋`,
//! `v0 = ⌊v⌋`,
//!
//! ```text
//! DT~(u, v) = (1 − η) [(1 − γ) DT(u0, v0)     + γ DT(u0 + 1, v0)]
//!           +      η  [(1 − γ) DT(u0, v0 + 1) + γ DT(u0 + 1, v0 + 1)]
//! ```
//!
//! [`sample_bilinear`] also returns the analytic gradient of that expression, which is what the
//! refinement's Jacobian needs (the chain rule through the projection is the caller's).
//!
//! Outside the image the distance map is unknown; a point there gets the value at the nearest
//! point of the image rectangle plus its Euclidean distance to it. That keeps the residual
//! continuous across the image border, growing away from the image, with a gradient that points
//! back inside, so a projection that drifts off the image is pulled back rather than stuck on a
//! flat clamp.
//!
//! ```
//! use dlo_core::grid::Grid;
//! use dlo_core::sampling::sample_bilinear;
//! let dt = Grid::from_vec(2, 2, vec![0.0_f32, 1.0, 2.0, 3.0]).unwrap();
//! let s = sample_bilinear(&dt, 0.5, 0.5);
//! assert_eq!((s.value, s.d_du, s.d_dv), (1.5, 1.0, 2.0));
//! ```

use crate::grid::Grid;

/// Bilinear value and gradient of a distance map at sub-pixel `(u, v)` (Eq. 3.5), pixel centres
/// at integers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// interpolated value (px for a distance map)
    pub value: f64,
    /// ∂value/∂u
    pub d_du: f64,
    /// ∂value/∂v
    pub d_dv: f64,
}

/// Samples `grid` at `(u, v)`.
///
/// Inside `[0, w−1]×[0, h−1]`: Eq. 3.5 and its analytic gradient. The interpolant is piecewise
/// bilinear, so the gradient jumps across cell borders; at exact integer coordinates the cell to
/// the lower-right is used, except on the last row/column, which use the cell before it.
/// Outside: the value at the nearest point of that rectangle plus the Euclidean distance to it,
/// and the gradient of that.
///
/// Degenerate grids do not panic: a grid one pixel wide (high) is constant along u (v); a grid
/// with no pixel gives `value = f64::INFINITY` and a zero gradient (no distance is known). NaN
/// coordinates give NaN values; non-finite grid values propagate.
#[inline(always)]
pub fn sample_bilinear(grid: &Grid<f32>, u: f64, v: f64) -> Sample {
    let (w, h) = (grid.width(), grid.height());
    if w == 0 || h == 0 {
        return Sample {
            value: f64::INFINITY,
            d_du: 0.0,
            d_dv: 0.0,
        };
    }
    let u_max = (w - 1) as f64;
    let v_max = (h - 1) as f64;
    let uc = u.clamp(0.0, u_max);
    let vc = v.clamp(0.0, v_max);
    let inner = sample_inside(grid, uc, vc);
    let (du, dv) = (u - uc, v - vc);
    if du == 0.0 && dv == 0.0 {
        return inner;
    }
    let dist = du.hypot(dv);
    // where a coordinate was clamped, the inner value no longer depends on it
    Sample {
        value: inner.value + dist,
        d_du: if du == 0.0 { inner.d_du } else { 0.0 } + du / dist,
        d_dv: if dv == 0.0 { inner.d_dv } else { 0.0 } + dv / dist,
    }
}

/// Eq. 3.5 at a point of `[0, w−1]×[0, h−1]` of a non-empty grid.
#[inline(always)]
fn sample_inside(grid: &Grid<f32>, u: f64, v: f64) -> Sample {
    let (u0, u1, g) = cell(u, grid.width());
    let (v0, v1, e) = cell(v, grid.height());
    let d00 = f64::from(*grid.at(u0, v0));
    let d10 = f64::from(*grid.at(u1, v0));
    let d01 = f64::from(*grid.at(u0, v1));
    let d11 = f64::from(*grid.at(u1, v1));
    Sample {
        value: (1.0 - e) * ((1.0 - g) * d00 + g * d10) + e * ((1.0 - g) * d01 + g * d11),
        d_du: (1.0 - e) * (d10 - d00) + e * (d11 - d01),
        d_dv: (1.0 - g) * (d01 - d00) + g * (d11 - d10),
    }
}

/// The interpolation cell along one axis of length `n ≥ 1` for `x ∈ [0, n−1]`: indices of its
/// two ends and the fractional position in it. With `n = 1` both ends are pixel 0, which makes
/// the interpolant constant along this axis.
#[inline(always)]
fn cell(x: f64, n: usize) -> (usize, usize, f64) {
    if n < 2 {
        return (0, 0, 0.0);
    }
    // the float-to-int cast saturates (NaN → 0), so this cannot index out of bounds
    let i0 = (crate::rounding::floor(x) as usize).min(n - 2);
    (i0, i0 + 1, x - i0 as f64)
}

/// One-sided Chamfer distance (Eq. 3.4 with Eq. 3.5): mean sampled value over the points; 0 for
/// no points.
pub fn chamfer(grid: &Grid<f32>, points: &[(f64, f64)]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let sum: f64 = points
        .iter()
        .map(|&(u, v)| sample_bilinear(grid, u, v).value)
        .sum();
    sum / points.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A 5×4 grid with distinct, non-planar values.
    fn grid() -> Grid<f32> {
        Grid::from_fn(5, 4, |u, v| {
            (u as f32 * 1.5 + v as f32 * 0.75 + ((u * v) % 3) as f32).sqrt()
        })
    }

    #[test]
    fn pixel_centres_give_the_grid_values() {
        let g = grid();
        for v in 0..4 {
            for u in 0..5 {
                let s = sample_bilinear(&g, u as f64, v as f64);
                assert_eq!(s.value, f64::from(*g.at(u, v)), "({u}, {v})");
            }
        }
    }

    #[test]
    fn known_values_in_a_cell() {
        let g = Grid::from_vec(2, 2, vec![0.0_f32, 1.0, 2.0, 3.0]).unwrap();
        // edge midpoints and centre
        assert_eq!(sample_bilinear(&g, 0.5, 0.0).value, 0.5);
        assert_eq!(sample_bilinear(&g, 0.0, 0.5).value, 1.0);
        assert_eq!(sample_bilinear(&g, 1.0, 0.5).value, 2.0);
        let s = sample_bilinear(&g, 0.25, 0.75);
        // (1 - .75)[.75·0 + .25·1] + .75[.75·2 + .25·3] = .0625 + 1.6875
        assert!((s.value - 1.75).abs() < 1e-12);
        // a non-planar cell: the gradient depends on the position
        let g = Grid::from_vec(2, 2, vec![0.0_f32, 0.0, 0.0, 4.0]).unwrap();
        let s = sample_bilinear(&g, 0.5, 0.25);
        assert_eq!((s.value, s.d_du, s.d_dv), (0.5, 1.0, 2.0));
        // last column / row use the cell before them: the gradient is that cell's
        let s = sample_bilinear(&g, 1.0, 1.0);
        assert_eq!((s.value, s.d_du, s.d_dv), (4.0, 4.0, 4.0));
        // at an exact integer coordinate the cell to the lower right is used
        let g = Grid::from_vec(3, 1, vec![0.0_f32, 1.0, 5.0]).unwrap();
        assert_eq!(sample_bilinear(&g, 1.0, 0.0).d_du, 4.0);
        assert_eq!(sample_bilinear(&g, 0.999, 0.0).d_du, 1.0);
    }

    #[test]
    fn outside_adds_the_distance_to_the_image() {
        let g = grid();
        // left of the image: value at (0, 2) plus 3, gradient −1 along u
        let s = sample_bilinear(&g, -3.0, 2.0);
        let at_edge = sample_bilinear(&g, 0.0, 2.0);
        assert!((s.value - (at_edge.value + 3.0)).abs() < 1e-12);
        assert_eq!(s.d_du, -1.0);
        assert_eq!(s.d_dv, at_edge.d_dv);
        // beyond the bottom-right corner by (3, 4): distance 5
        let s = sample_bilinear(&g, 7.0, 7.0);
        assert!((s.value - (f64::from(*g.at(4, 3)) + 5.0)).abs() < 1e-6);
        assert!((s.d_du - 0.6).abs() < 1e-12 && (s.d_dv - 0.8).abs() < 1e-12);
    }

    #[test]
    fn small_grids_do_not_panic() {
        let empty = Grid::<f32>::filled(0, 0, 0.0);
        assert_eq!(sample_bilinear(&empty, 0.3, 0.1).value, f64::INFINITY);
        let one = Grid::filled(1, 1, 2.0_f32);
        let s = sample_bilinear(&one, 0.0, 0.0);
        assert_eq!((s.value, s.d_du, s.d_dv), (2.0, 0.0, 0.0));
        let s = sample_bilinear(&one, 3.0, -4.0);
        assert_eq!((s.value, s.d_du, s.d_dv), (7.0, 0.6, -0.8));
        let row = Grid::from_vec(3, 1, vec![1.0_f32, 2.0, 4.0]).unwrap();
        let s = sample_bilinear(&row, 1.5, 0.0);
        assert_eq!((s.value, s.d_du, s.d_dv), (3.0, 2.0, 0.0));
        let s = sample_bilinear(&row, 1.5, 2.0);
        assert_eq!((s.value, s.d_du, s.d_dv), (5.0, 2.0, 1.0));
        let col = Grid::from_vec(1, 3, vec![1.0_f32, 2.0, 4.0]).unwrap();
        assert_eq!(sample_bilinear(&col, 0.0, 0.5).value, 1.5);
        assert!(sample_bilinear(&col, f64::NAN, 0.5).value.is_nan());
        assert!(sample_bilinear(&col, 1e300, -1e300).value.is_finite());
    }

    #[test]
    fn chamfer_is_the_mean_sampled_value() {
        let g = Grid::from_vec(2, 2, vec![0.0_f32, 1.0, 2.0, 3.0]).unwrap();
        assert_eq!(chamfer(&g, &[]), 0.0);
        assert_eq!(chamfer(&g, &[(0.0, 0.0), (1.0, 1.0), (0.5, 0.5)]), 1.5);
        // an outside point counts with its extra distance: 3 + 2
        assert_eq!(chamfer(&g, &[(0.0, 0.0), (3.0, 1.0)]), 2.5);
    }

    #[test]
    fn continuous_across_cell_borders_and_the_image_border() {
        let g = grid();
        let eps = 1e-9;
        let borders = [
            (2.0, 1.3),
            (1.7, 2.0),
            (3.0, 3.0),
            (0.0, 1.5),
            (4.0, 0.5),
            (2.5, 0.0),
            (1.2, 3.0),
            (0.0, 0.0),
            (4.0, 3.0),
        ];
        for (u, v) in borders {
            let c = sample_bilinear(&g, u, v).value;
            for (du, dv) in [(eps, 0.0), (-eps, 0.0), (0.0, eps), (0.0, -eps), (eps, eps)] {
                let n = sample_bilinear(&g, u + du, v + dv).value;
                assert!((n - c).abs() < 1e-7, "jump at ({u}, {v}): {c} vs {n}");
            }
        }
    }

    /// Central finite difference of the value.
    fn fd(g: &Grid<f32>, u: f64, v: f64, h: f64) -> (f64, f64) {
        let f = |u, v| sample_bilinear(g, u, v).value;
        (
            (f(u + h, v) - f(u - h, v)) / (2.0 * h),
            (f(u, v + h) - f(u, v - h)) / (2.0 * h),
        )
    }

    /// Keeps a coordinate at least `margin` away from the integers (cell borders).
    fn off_border(x: f64, margin: f64) -> bool {
        let f = x - x.floor();
        f > margin && f < 1.0 - margin
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn gradient_matches_finite_differences_inside(u in 0.0..4.0f64, v in 0.0..3.0f64) {
            prop_assume!(off_border(u, 1e-3) && off_border(v, 1e-3));
            let g = grid();
            let s = sample_bilinear(&g, u, v);
            let (gu, gv) = fd(&g, u, v, 1e-5);
            prop_assert!((s.d_du - gu).abs() < 1e-6, "d_du {} vs {}", s.d_du, gu);
            prop_assert!((s.d_dv - gv).abs() < 1e-6, "d_dv {} vs {}", s.d_dv, gv);
        }

        #[test]
        fn gradient_matches_finite_differences_outside(
            (u, v) in prop_oneof![
                (-6.0..0.0f64, -6.0..9.0f64), // left
                (4.0..10.0f64, -6.0..9.0f64), // right
                (-6.0..10.0f64, -6.0..0.0f64), // above
                (-6.0..10.0f64, 3.0..9.0f64), // below
            ],
        ) {
            // away from the image border lines and from the cell borders of the clamped point
            prop_assume!(off_border(u, 1e-3) && off_border(v, 1e-3));
            prop_assume!(u.abs() > 1e-3 && (u - 4.0).abs() > 1e-3);
            prop_assume!(v.abs() > 1e-3 && (v - 3.0).abs() > 1e-3);
            let g = grid();
            let s = sample_bilinear(&g, u, v);
            let (gu, gv) = fd(&g, u, v, 1e-6);
            prop_assert!((s.d_du - gu).abs() < 1e-5, "d_du {} vs {}", s.d_du, gu);
            prop_assert!((s.d_dv - gv).abs() < 1e-5, "d_dv {} vs {}", s.d_dv, gv);
            // grows away from the image: the gradient points outwards
            let (cu, cv) = (u.clamp(0.0, 4.0), v.clamp(0.0, 3.0));
            let outward = (u - cu) * s.d_du + (v - cv) * s.d_dv;
            prop_assert!(outward > 0.0);
            // and the value exceeds the clamped one by the distance
            let c = sample_bilinear(&g, cu, cv).value;
            prop_assert!((s.value - c - (u - cu).hypot(v - cv)).abs() < 1e-9);
        }

        #[test]
        fn value_lies_within_the_cell_corners(u in 0.0..4.0f64, v in 0.0..3.0f64) {
            let g = grid();
            let (u0, v0) = ((u.floor() as usize).min(3), (v.floor() as usize).min(2));
            let corners = [g.at(u0, v0), g.at(u0 + 1, v0), g.at(u0, v0 + 1), g.at(u0 + 1, v0 + 1)];
            let lo = corners.iter().copied().fold(f32::INFINITY, |a, &b| a.min(b)) as f64;
            let hi = corners.iter().copied().fold(f32::NEG_INFINITY, |a, &b| a.max(b)) as f64;
            let s = sample_bilinear(&g, u, v).value;
            prop_assert!(s >= lo - 1e-9 && s <= hi + 1e-9);
        }
    }
}
