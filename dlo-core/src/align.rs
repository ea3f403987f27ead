//! View alignment: small corrections of the reported camera poses against the current spline,
//! for the pose errors of a mobile manipulator (not in the thesis; its section 5.7 names the
//! odometry drift of earlier poses as a cause of the dominant z error).
//!
//! The HSR reaches with its whole body, so the base rolls and its odometry drifts between views:
//! mostly in the table plane (x, y, yaw). Views disagree by millimetres and tenths of a degree,
//! and with the short baselines of look-and-move a few pixels of disagreement become centimetres
//! of depth. Each earlier view gets a planar rigid correction of the world points it sees,
//! `p ↦ R_z(ψ)(p − c) + c + (t_x, t_y, 0)` about the spline's centroid `c`, that best aligns the
//! spline's projection with that view's skeleton (the thesis' projection cost, robust), with a
//! Gaussian prior of `σ_t`, `σ_ψ`:
//!
//! `E(t, ψ) = mean_j ρ(D(π(T_v C(p_j)))) + κ (|t|²/σ_t² + ψ²/σ_ψ²)`, with `κ` = [`PRIOR_PX`].
//!
//! Drift is a random walk, so each new view is aligned against the spline of the views before it,
//! with the prior centred on the previous view's correction; its correction is kept for the rest of
//! the episode. The spline stays in the frame of the first views (the robot's belief when the
//! episode started); the newest view's correction maps it into the robot's current belief, in
//! which the control law and the grasp are commanded. The cost has three parameters; its gradient
//! is taken by central differences.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};

use crate::bspline::BSpline;
use crate::camera::Camera;
use crate::grid::Grid;
use crate::pose::{CameraOptical, Pose, World};
use crate::sampling::sample_bilinear;
use crate::solver::{minimize, Objective};

/// A planar correction of the world as one view saw it (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ViewCorrection {
    /// Translation along world x, m.
    pub tx: f64,
    /// Translation along world y, m.
    pub ty: f64,
    /// Rotation about the vertical through `centre`, rad.
    pub yaw: f64,
    /// Centre of the rotation (world), m.
    pub centre: Point3<f64>,
}

impl ViewCorrection {
    /// No correction.
    pub fn identity() -> Self {
        Self::default()
    }

    /// The rotation `R_z(ψ)`.
    pub fn rotation(&self) -> Rotation3<f64> {
        Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw)
    }

    /// The translation `t = (t_x, t_y, 0)`.
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::new(self.tx, self.ty, 0.0)
    }

    fn from_params(x: &[f64], centre: Point3<f64>) -> Self {
        Self {
            tx: x[0],
            ty: x[1],
            yaw: x[2],
            centre,
        }
    }

    /// Where the correction takes the point `p`: `R (p − c) + c + t`.
    pub fn apply_point(&self, p: &Point3<f64>) -> Point3<f64> {
        let c = self.centre.coords;
        Point3::from(self.rotation() * (p.coords - c) + c + self.translation())
    }

    /// The spline moved by the correction (a rigid motion of its control points is exactly the
    /// motion of the curve).
    pub fn apply_spline(&self, spline: &BSpline) -> BSpline {
        let mut out = spline.clone();
        for c in out.control_points_mut() {
            *c = self.apply_point(c);
        }
        out
    }

    /// The same correction written about another centre.
    pub fn about(&self, centre: Point3<f64>) -> Self {
        let r = self.rotation();
        let c = self.centre.coords;
        // R p + (c − R c + t) = R p + (c' − R c' + t')
        let t = c - r * c + self.translation() - (centre.coords - r * centre.coords);
        Self {
            tx: t.x,
            ty: t.y,
            yaw: self.yaw,
            centre,
        }
    }

    /// The view's camera-from-world pose with the correction applied: `T_v ∘ C`.
    pub fn apply(
        &self,
        camera_from_world: &Pose<CameraOptical, World>,
    ) -> Pose<CameraOptical, World> {
        let rz = self.rotation();
        let c = self.centre.coords;
        // C(p) = R (p − c) + c + t = R p + (c − R c + t)
        let shift = c - rz * c + self.translation();
        let iso = camera_from_world.isometry();
        let rot = iso.rotation.to_rotation_matrix();
        let new_rot = rot * rz;
        let new_trans = rot * shift + iso.translation.vector;
        Pose::from_parts(
            new_trans,
            nalgebra::UnitQuaternion::from_rotation_matrix(&new_rot),
        )
    }
}

/// The prior's weight: one standard deviation of correction costs this many pixels of mean
/// projection distance.
pub const PRIOR_PX: f64 = 0.5;

/// Smallest improvement of the view's cost (px of mean robust distance) for which a correction
/// is taken.
pub const MIN_GAIN_PX: f64 = 0.05;

/// Samples of the spline used to align a view.
const ALIGN_SAMPLES: usize = 100;

/// Iterations of the 3-parameter L-BFGS.
const ALIGN_ITERS: u64 = 30;

/// How strongly the correction is held back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignPrior {
    /// σ of the translation per axis, m.
    pub sigma_m: f64,
    /// σ of the yaw, rad.
    pub sigma_rad: f64,
    /// Scale (px) of the bounded (Geman–McClure) loss; 0 = plain distance.
    pub robust_scale_px: f64,
}

struct AlignCost<'a> {
    camera: &'a Camera,
    rot: Matrix3<f64>,
    trans: Vector3<f64>,
    distance: &'a Grid<f32>,
    points: Vec<Point3<f64>>,
    centre: Point3<f64>,
    prior: AlignPrior,
    /// The prior's mean (tx, ty, yaw).
    mean: [f64; 3],
}

impl AlignCost<'_> {
    fn cost(&self, x: &[f64]) -> f64 {
        let corr = ViewCorrection::from_params(x, self.centre);
        let rz = corr.rotation();
        let t = corr.translation();
        let c = self.centre.coords;
        let (w, h) = (
            self.camera.width() as f64 - 1.0,
            self.camera.height() as f64 - 1.0,
        );
        let tau = self.prior.robust_scale_px;
        let (mut sum, mut n) = (0.0, 0usize);
        for p in &self.points {
            let q = rz * (p.coords - c) + c + t;
            let pc = Point3::from(self.rot * q + self.trans);
            if pc.z <= 0.03 {
                continue;
            }
            let Some(uv) = self.camera.project_pinhole(&pc) else {
                continue;
            };
            if uv.x < 0.0 || uv.y < 0.0 || uv.x > w || uv.y > h {
                continue;
            }
            let d = sample_bilinear(self.distance, uv.x, uv.y).value;
            // Geman–McClure: quadratic near the skeleton, flat far from it, so that samples over
            // a gap or a missed end of this one view's mask do not drag the view along the DLO.
            sum += if tau > 0.0 {
                let d2 = d * d;
                tau * d2 / (d2 + tau * tau)
            } else {
                d
            };
            n += 1;
        }
        let data = if n == 0 { 0.0 } else { sum / n as f64 };
        let p = &self.prior;
        let d: [f64; 3] = std::array::from_fn(|k| x[k] - self.mean[k]);
        let metres = d[0] * d[0] + d[1] * d[1];
        let radians = d[2] * d[2];
        data + PRIOR_PX * (metres / (p.sigma_m * p.sigma_m) + radians / (p.sigma_rad * p.sigma_rad))
    }
}

impl Objective for AlignCost<'_> {
    fn evaluate(&self, x: &[f64], grad: &mut [f64]) -> f64 {
        let steps = [1e-5; 3];
        let mut probe = [x[0], x[1], x[2]];
        for k in 0..3 {
            probe[k] = x[k] + steps[k];
            let up = self.cost(&probe);
            probe[k] = x[k] - steps[k];
            let down = self.cost(&probe);
            probe[k] = x[k];
            grad[k] = (up - down) / (2.0 * steps[k]);
        }
        self.cost(x)
    }
}

/// The correction of one view against `spline` (see the module docs), its prior centred on
/// `around` (the previous view's correction: drift changes little from one view to the next).
/// `camera` is the rectified camera, `distance` the view's distance-to-skeleton map.
pub fn align_view(
    spline: &BSpline,
    camera: &Camera,
    camera_from_world: &Pose<CameraOptical, World>,
    distance: &Grid<f32>,
    prior: &AlignPrior,
    around: &ViewCorrection,
) -> ViewCorrection {
    let points: Vec<Point3<f64>> = spline
        .resample_n(ALIGN_SAMPLES)
        .into_iter()
        .map(|u| spline.point(u))
        .collect();
    let centre = Point3::from(
        points.iter().map(|p| p.coords).sum::<Vector3<f64>>() / points.len().max(1) as f64,
    );
    // The drift is a random walk: the prior is centred on the previous view's correction.
    let around = around.about(centre);
    let mean = [around.tx, around.ty, around.yaw];
    let iso = camera_from_world.isometry();
    let cost = AlignCost {
        camera,
        rot: *iso.rotation.to_rotation_matrix().matrix(),
        trans: iso.translation.vector,
        distance,
        points,
        centre,
        prior: *prior,
        mean,
    };
    let x = minimize(&cost, mean.to_vec(), ALIGN_ITERS).x;
    // Keep the prior's mean unless moving explains the view clearly better: with consistent
    // poses the optimum differs from it only by the noise of one view's skeleton.
    let gain = cost.cost(&mean) - cost.cost(&x);
    if x.len() == 3 && x.iter().all(|v| v.is_finite()) && gain >= MIN_GAIN_PX {
        ViewCorrection::from_params(&x, centre)
    } else {
        around
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Distortion;
    use crate::edt::distance_to_foreground;
    use crate::grid::Grid;

    fn camera() -> Camera {
        Camera::new(640, 480, 460.0, 460.0, 320.0, 240.0, Distortion::default()).unwrap()
    }

    fn curve() -> BSpline {
        let ctrl = (0..8)
            .map(|i| {
                let t = i as f64 / 7.0;
                Point3::new(0.5 + 0.25 * t, -0.1 + 0.2 * (3.0 * t).sin() * t, 0.455)
            })
            .collect();
        BSpline::clamped_uniform(ctrl).unwrap()
    }

    /// A camera above the table looking down, and the skeleton map of `spline` seen from it.
    fn view(spline: &BSpline, truth: &ViewCorrection) -> (Pose<CameraOptical, World>, Grid<f32>) {
        let world_from_camera: Pose<World, CameraOptical> = Pose::from_parts(
            Vector3::new(0.62, 0.0, 0.85),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI),
        );
        let cam = camera();
        let reported = world_from_camera.inverse();
        // The true view is the reported one corrected by `truth`: render with it.
        let true_pose = truth.apply(&reported);
        let mut mask = Grid::filled(640, 480, false);
        for u in spline.resample_n(4000) {
            let pc = true_pose.transform_point(&spline.point(u));
            if let Some(uv) = cam.project_pinhole(&pc) {
                let (x, y) = (uv.x.round() as i64, uv.y.round() as i64);
                if mask.contains(x, y) {
                    mask.set(x as usize, y as usize, true);
                }
            }
        }
        (reported, distance_to_foreground(&mask).unwrap())
    }

    #[test]
    fn a_planar_pose_error_is_recovered() {
        let spline = curve();
        let pts: Vec<Point3<f64>> = spline
            .resample_n(100)
            .into_iter()
            .map(|u| spline.point(u))
            .collect();
        let centre = Point3::from(pts.iter().map(|p| p.coords).sum::<Vector3<f64>>() / 100.0);
        let truth = ViewCorrection {
            tx: 0.004,
            ty: -0.003,
            yaw: 0.4f64.to_radians(),
            centre,
        };
        let (reported, distance) = view(&spline, &truth);
        // A weak prior: the data alone must find the error.
        let prior = AlignPrior {
            sigma_m: 0.03,
            sigma_rad: 3f64.to_radians(),
            robust_scale_px: 4.0,
        };
        let got = align_view(
            &spline,
            &camera(),
            &reported,
            &distance,
            &prior,
            &ViewCorrection::identity(),
        );
        assert!((got.tx - truth.tx).abs() < 0.0008, "{got:?}");
        assert!((got.ty - truth.ty).abs() < 0.0008, "{got:?}");
        assert!(
            (got.yaw - truth.yaw).abs() < 0.15f64.to_radians(),
            "{got:?}"
        );
        // No error: no correction to speak of.
        let (reported, distance) = view(
            &spline,
            &ViewCorrection {
                centre,
                ..Default::default()
            },
        );
        let got = align_view(
            &spline,
            &camera(),
            &reported,
            &distance,
            &prior,
            &ViewCorrection::identity(),
        );
        assert!(
            got.tx.abs() < 3e-4 && got.ty.abs() < 3e-4 && got.yaw.abs() < 0.1f64.to_radians(),
            "{got:?}"
        );
    }

    #[test]
    fn a_correction_about_another_centre_is_the_same_motion() {
        let c = ViewCorrection {
            tx: 0.01,
            ty: -0.02,
            yaw: 0.2,
            centre: Point3::new(0.6, 0.1, 0.45),
        };
        let d = c.about(Point3::new(-0.3, 0.5, 0.0));
        for p in [Point3::new(0.0, 0.0, 0.0), Point3::new(0.7, -0.2, 0.46)] {
            assert!((c.apply_point(&p) - d.apply_point(&p)).norm() < 1e-12);
        }
        let s = curve();
        let moved = c.apply_spline(&s);
        let u = 0.37;
        assert!((moved.point(u) - c.apply_point(&s.point(u))).norm() < 1e-12);
    }

    #[test]
    fn applying_a_correction_moves_the_world_as_documented() {
        let c = ViewCorrection {
            tx: 0.01,
            ty: 0.02,
            yaw: 0.3,
            centre: Point3::new(0.6, 0.1, 0.45),
        };
        let pose: Pose<CameraOptical, World> = Pose::from_parts(
            Vector3::new(0.1, -0.2, 0.7),
            nalgebra::UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0),
        );
        let p = Point3::new(0.7, -0.05, 0.46);
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
        let q = rz * (p - c.centre) + c.centre.coords + Vector3::new(0.01, 0.02, 0.0);
        let expected = pose.transform_point(&Point3::from(q));
        let got = c.apply(&pose).transform_point(&p);
        assert!((expected - got).norm() < 1e-12);
    }
}
