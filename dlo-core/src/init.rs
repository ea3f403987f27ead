//! Initialisation from two views (thesis 4.1): recover the unknown affine of frame 0's relative
//! depth by minimising the one-sided Chamfer distance of the re-projected frame-0 points to the
//! frame-1 mask (Eqs. 4.1–4.4), then back-project the longest skeleton branch and fit a spline.
//!
//! Two affine models are supported. The thesis applies `D' = αD + β` to the model output as if it
//! were depth (`DepthKind::Depth`). Depth Anything V2's relative models predict affine-invariant
//! *inverse* depth, for which the right model is `1/Z = α·d + β` (`DepthKind::Disparity`).
//!
//! Parametrisation: rather than `(α, β)` with bounds, we optimise `(ln m, s)` where `m` is the
//! value of the corrected quantity (depth or inverse depth) at the median of the relative map and
//! `s` its relative slope, `value = m·(1 + s·r)` with `r = (d − d_med)/d_spread`. This is the same
//! affine family; the logarithm keeps the scale positive (the bound of L-BFGS-B), and both
//! parameters are of order one, which conditions L-BFGS. A coarse grid over `(ln m, s)` seeds the
//! solver, since the Chamfer cost has many local minima over a depth range of 0.1–4 m.
//!
//! **Order.** A relative depth model orders the pixels correctly even where its scale is wrong:
//! Depth Anything V2's inverse depth is larger for the nearer pixel. Only an affine with `α > 0`
//! (`s > 0`) keeps that order; one with `α < 0` turns the scene inside out (the far end of the
//! DLO near the camera), and on the two views' masks such a mirror can fit the Chamfer cost as
//! well as the truth. With `order_preserving` the search optimises `(ln m, ln s)`, so only
//! order-keeping affines exist for it (`depth.order_preserving`; the thesis' bounds leave the
//! sign free, and so does `thesis`).

use nalgebra::{Point2, Point3, Vector3};

use crate::camera::Camera;
use crate::grid::{Grid, Mask};
use crate::pose::{CameraOptical, Pose, World};
use crate::sampling::sample_bilinear;
use crate::solver::{minimize, Objective};

/// What a relative depth map holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthKind {
    /// Depth up to an affine: `Z = α·D + β`.
    Depth,
    /// Inverse depth up to an affine: `1/Z = α·d + β` (Depth Anything V2 relative models).
    Disparity,
}

/// The recovered affine of a relative depth map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthAffine {
    /// Which quantity the affine maps to.
    pub kind: DepthKind,
    /// Scale α.
    pub alpha: f64,
    /// Shift β.
    pub beta: f64,
}

/// Depths closer than this to the camera (m) are invalid.
pub const MIN_DEPTH_M: f64 = 0.02;

impl DepthAffine {
    /// Metric depth `Z` (m, along the optical axis) of relative value `d`, or `None` when the
    /// affine maps it to a non-positive or non-finite depth.
    pub fn depth(&self, d: f64) -> Option<f64> {
        let z = match self.kind {
            DepthKind::Depth => self.alpha * d + self.beta,
            DepthKind::Disparity => 1.0 / (self.alpha * d + self.beta),
        };
        (z.is_finite() && z >= MIN_DEPTH_M).then_some(z)
    }
}

/// Why the depth affine could not be recovered.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum AffineError {
    /// Frame 0's mask has no pixel with a finite relative depth value; check the depth file and mask.
    #[error("no masked pixel of frame 0 has a finite relative depth value")]
    NoDepthInMask,
    /// No affine puts the frame-0 points in front of camera 1; check the poses.
    #[error("no depth affine puts the frame-0 points in front of camera 1 (check the poses)")]
    NoValidAffine,
}

/// The recovered affine and how well it aligns the two views.
#[derive(Debug, Clone, PartialEq)]
pub struct AffineEstimate {
    /// The affine.
    pub affine: DepthAffine,
    /// Mean distance (px) of the re-projected frame-0 points to the frame-1 mask.
    pub chamfer_px: f64,
    /// Number of frame-0 points in the cost.
    pub points: usize,
    /// L-BFGS iterations.
    pub iterations: u64,
}

/// Points of the coarse grid search (the solver then uses all).
const GRID_POINTS: usize = 250;

/// Cost (px) of a point that lands behind camera 1 or at an invalid depth.
const INVALID_COST_PX: f64 = 200.0;

struct AffineCost<'a> {
    kind: DepthKind,
    /// The second parameter is `ln s` (order-preserving), not `s`.
    log_slope: bool,
    /// Rays (x, y, 1) of the frame-0 pixels in camera 0, rotated into camera 1.
    rays_in_1: Vec<Vector3<f64>>,
    /// Normalised relative values r.
    r: Vec<f64>,
    /// Camera-0 origin in camera 1.
    t_10: Vector3<f64>,
    camera: &'a Camera,
    dt1: &'a Grid<f32>,
}

impl AffineCost<'_> {
    /// Depth and its derivatives with respect to (ln m, s) for normalised value r.
    fn depth(&self, ln_m: f64, s: f64, r: f64) -> Option<(f64, f64, f64)> {
        let m = ln_m.exp();
        let value = m * (1.0 + s * r);
        match self.kind {
            DepthKind::Depth => (value >= MIN_DEPTH_M).then_some((value, value, m * r)),
            DepthKind::Disparity => {
                let z = 1.0 / value;
                (value > 0.0 && z >= MIN_DEPTH_M).then(|| (z, -z, -m * r * z * z))
            }
        }
    }
}

impl AffineCost<'_> {
    /// [`Objective::evaluate`]'s cost alone, bit for bit: the coarse grid's 336 candidates need
    /// no gradient (issue 14).
    fn value(&self, x: &[f64]) -> f64 {
        self.cost_and_gradient::<false>(x, &mut [0.0; 2])
    }

    /// The cost at `x` and, with `GRADIENT`, its gradient into `grad`. Without it, the
    /// gradient's terms and the projection's Jacobian are not computed; the cost's sums are the
    /// same terms in the same order either way.
    fn cost_and_gradient<const GRADIENT: bool>(&self, x: &[f64], grad: &mut [f64]) -> f64 {
        let (ln_m, s) = (x[0], if self.log_slope { x[1].exp() } else { x[1] });
        grad[0] = 0.0;
        grad[1] = 0.0;
        let mut total = 0.0;
        for (ray, &r) in self.rays_in_1.iter().zip(&self.r) {
            let Some((z, dz_dlnm, dz_ds)) = self.depth(ln_m, s, r) else {
                total += INVALID_COST_PX;
                continue;
            };
            let p1 = Point3::from(ray * z + self.t_10);
            let Some(uv) = self.camera.project_pinhole(&p1) else {
                total += INVALID_COST_PX;
                continue;
            };
            if p1.z < MIN_DEPTH_M {
                total += INVALID_COST_PX;
                continue;
            }
            let sample = sample_bilinear(self.dt1, uv.x, uv.y);
            total += sample.value;
            if GRADIENT {
                // d(value)/dZ = ∇DT · J · ray
                let d_uv = self.camera.pinhole_jacobian(&p1) * ray;
                let dv_dz = sample.d_du * d_uv.x + sample.d_dv * d_uv.y;
                grad[0] += dv_dz * dz_dlnm;
                grad[1] += dv_dz * dz_ds;
            }
        }
        let n = self.r.len().max(1) as f64;
        grad[0] /= n;
        grad[1] /= n;
        if self.log_slope {
            // d/d(ln s) = s · d/ds
            grad[1] *= s;
        }
        total / n
    }
}

impl Objective for AffineCost<'_> {
    fn evaluate(&self, x: &[f64], grad: &mut [f64]) -> f64 {
        self.cost_and_gradient::<true>(x, grad)
    }
}

/// Linear-interpolation quantile of sorted values, written `a·(1 − t) + b·t`.
///
/// Deliberately not [`crate::metrics::quantile`] (`a + (b − a)·t`): the two round differently
/// in the last bit, which moves the median and spread normalisation below, hence every
/// initialisation, and `tests/golden/run` no longer replays byte for byte. Switch to it only
/// together with regenerating that recording.
fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let t = pos - lo as f64;
    sorted[lo] * (1.0 - t) + sorted[hi] * t
}

/// Recovers the affine of frame 0's relative depth (thesis 4.1.1).
///
/// `camera` is the rectified camera; `relative` (frame 0), `mask0` and `dt1` (the distance to
/// frame 1's mask foreground) are rectified images of its size. At most `max_points` masked pixels,
/// evenly subsampled, enter the cost. With `order_preserving` only affines with `α > 0` are
/// searched (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn estimate_affine(
    camera: &Camera,
    relative: &Grid<f32>,
    mask0: &Mask,
    world_from_camera0: &Pose<World, CameraOptical>,
    dt1: &Grid<f32>,
    world_from_camera1: &Pose<World, CameraOptical>,
    kind: DepthKind,
    max_points: usize,
    order_preserving: bool,
) -> Result<AffineEstimate, AffineError> {
    let pixels: Vec<(usize, usize, f64)> = mask0
        .foreground()
        .filter_map(|(u, v)| {
            let d = f64::from(*relative.at(u, v));
            d.is_finite().then_some((u, v, d))
        })
        .collect();
    if pixels.is_empty() {
        return Err(AffineError::NoDepthInMask);
    }
    let stride = pixels.len().div_ceil(max_points.max(1));
    let chosen: Vec<&(usize, usize, f64)> = pixels.iter().step_by(stride).collect();

    let mut sorted: Vec<f64> = chosen.iter().map(|p| p.2).collect();
    sorted.sort_by(f64::total_cmp);
    let d_med = quantile_sorted(&sorted, 0.5);
    let spread = quantile_sorted(&sorted, 0.9) - quantile_sorted(&sorted, 0.1);
    let d_spread = if spread > 1e-12 * d_med.abs().max(1.0) {
        spread
    } else {
        1.0
    };

    let camera1_from_camera0 = world_from_camera1.inverse() * *world_from_camera0;
    let rot = camera1_from_camera0.rotation();
    let rays_in_1: Vec<Vector3<f64>> = chosen
        .iter()
        .map(|&&(u, v, _)| rot * camera.ray_pinhole(Point2::new(u as f64, v as f64)))
        .collect();
    let r: Vec<f64> = chosen.iter().map(|p| (p.2 - d_med) / d_spread).collect();
    let cost = AffineCost {
        kind,
        log_slope: order_preserving,
        rays_in_1,
        r,
        t_10: camera1_from_camera0.translation(),
        camera,
        dt1,
    };

    // Coarse grid over the median depth (0.08–4 m) and the relative slope, on a subsample.
    let coarse = AffineCost {
        kind,
        log_slope: order_preserving,
        rays_in_1: cost
            .rays_in_1
            .iter()
            .step_by(cost.r.len().div_ceil(GRID_POINTS))
            .copied()
            .collect(),
        r: cost
            .r
            .iter()
            .step_by(cost.r.len().div_ceil(GRID_POINTS))
            .copied()
            .collect(),
        t_10: cost.t_10,
        camera,
        dt1,
    };
    let mut seeds: Vec<(f64, [f64; 2])> = Vec::new();
    const DEPTH_STEPS: usize = 48;
    for i in 0..DEPTH_STEPS {
        let z_med = 0.08 * (4.0f64 / 0.08).powf(i as f64 / (DEPTH_STEPS - 1) as f64);
        let ln_m = match kind {
            DepthKind::Depth => z_med.ln(),
            DepthKind::Disparity => -z_med.ln(),
        };
        // The relative slope over -0.9..0.9 in steps of 0.15; order-preserving, its positive
        // half and 0.05 for a nearly flat map.
        let slopes = (-6..=6).map(|k| k as f64 * 0.15);
        let slopes: Vec<f64> = if order_preserving {
            std::iter::once(0.05)
                .chain(slopes.filter(|&s| s > 0.0))
                .map(f64::ln)
                .collect()
        } else {
            slopes.collect()
        };
        for &s in &slopes {
            let x = [ln_m, s];
            let c = coarse.value(&x);
            if c.is_finite() {
                seeds.push((c, x));
            }
        }
    }
    seeds.sort_by(|a, b| a.0.total_cmp(&b.0));
    let best = seeds
        .iter()
        .take(3)
        .map(|(_, x)| minimize(&cost, x.to_vec(), 60))
        .min_by(|a, b| a.cost.total_cmp(&b.cost))
        .ok_or(AffineError::NoValidAffine)?;
    if best.cost.is_nan() || best.cost >= INVALID_COST_PX {
        return Err(AffineError::NoValidAffine);
    }
    let (m, s) = (
        best.x[0].exp(),
        if order_preserving {
            best.x[1].exp()
        } else {
            best.x[1]
        },
    );
    // value = m (1 + s (d - d_med)/d_spread) = α d + β
    let alpha = m * s / d_spread;
    let beta = m - alpha * d_med;
    Ok(AffineEstimate {
        affine: DepthAffine { kind, alpha, beta },
        chamfer_px: best.cost,
        points: chosen.len(),
        iterations: best.iterations,
    })
}

/// Metric depth at a rectified pixel: the relative value there, or the median of the finite
/// values of its 3×3 neighbourhood, mapped through the affine.
pub fn depth_at(relative: &Grid<f32>, affine: &DepthAffine, u: usize, v: usize) -> Option<f64> {
    let centre = f64::from(*relative.at(u, v));
    if centre.is_finite() {
        return affine.depth(centre);
    }
    let mut near: Vec<f64> = Vec::with_capacity(9);
    for dv in -1i64..=1 {
        for du in -1i64..=1 {
            let (uu, vv) = (u as i64 + du, v as i64 + dv);
            if relative.contains(uu, vv) {
                let d = f64::from(*relative.at(uu as usize, vv as usize));
                if d.is_finite() {
                    near.push(d);
                }
            }
        }
    }
    if near.is_empty() {
        return None;
    }
    near.sort_by(f64::total_cmp);
    affine.depth(near[near.len() / 2])
}

/// Back-projects ordered rectified pixels with the corrected depth into the world (Eq. 4.1);
/// pixels without a valid depth are skipped.
///
/// The depth of a mask pixel is that of the DLO's *surface*, about one radius in front of its
/// centreline. With `inside_distance` (the mask's distance to background, px) each point is moved
/// back along its ray by the radius that the local mask width gives, `R = Z·(d − ½)/f`, so the
/// points lie on the centreline (the thesis back-projects the surface).
pub fn back_project_branch(
    camera: &Camera,
    relative: &Grid<f32>,
    affine: &DepthAffine,
    world_from_camera: &Pose<World, CameraOptical>,
    pixels: &[(usize, usize)],
    inside_distance: Option<&Grid<f32>>,
) -> Vec<Point3<f64>> {
    pixels
        .iter()
        .filter_map(|&(u, v)| {
            let z = depth_at(relative, affine, u, v)?;
            let ray = camera.ray_pinhole(Point2::new(u as f64, v as f64));
            let mut p_cam = Point3::from(ray * z);
            if let Some(inside) = inside_distance {
                let d = f64::from(*inside.at(u, v));
                if d.is_finite() && d > 0.5 {
                    let radius = z * (d - 0.5) / camera.fx();
                    p_cam += ray.normalize() * radius;
                }
            }
            Some(world_from_camera.transform_point(&p_cam))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// The coarse grid's cost alone is the full evaluation's cost, bit for bit, also where
        /// points fall behind the camera, off the image or at an invalid depth.
        #[test]
        fn the_value_alone_is_the_evaluated_cost(
            ln_m in -3.0f64..2.0, s in -1.5f64..1.5,
            rays in prop::collection::vec((-0.8f64..0.8, -0.6f64..0.6, -0.4f64..1.2), 1..60),
            t in (-0.3f64..0.3, -0.3f64..0.3, -0.5f64..0.5),
            disparity in any::<bool>(), log_slope in any::<bool>(),
        ) {
            let camera = Camera::new(64, 48, 50.0, 52.0, 31.5, 23.5, Distortion::NONE).unwrap();
            let dt1 = Grid::from_fn(64, 48, |u, v| ((u * 7 + v * 3) % 11) as f32 * 0.7);
            let n = rays.len() as f64;
            let cost = AffineCost {
                kind: if disparity { DepthKind::Disparity } else { DepthKind::Depth },
                log_slope,
                rays_in_1: rays.iter().map(|&(x, y, z)| Vector3::new(x, y, z)).collect(),
                r: (0..rays.len()).map(|i| 2.0 * i as f64 / n - 1.0).collect(),
                t_10: Vector3::new(t.0, t.1, t.2),
                camera: &camera,
                dt1: &dt1,
            };
            let x = [ln_m, s];
            let mut grad = [0.0; 2];
            prop_assert_eq!(cost.value(&x).to_bits(), cost.evaluate(&x, &mut grad).to_bits());
        }
    }
}
