//! Pinhole camera with Brown–Conrady (ROS `plumb_bob`) lens distortion (thesis section 3.3).
//!
//! The reconstruction (thesis chapter 4) works in *rectified* images: the pinhole model of
//! Eq. 4.3 (`u = fx·x/z + cx`, `v = fy·y/z + cy`) and its inverse Eq. 4.1 only hold there. The
//! robot's hand camera delivers *raw* images, whose pixels are displaced by the lens according to
//! Eq. 3.1. This module keeps both sides in one type:
//!
//! - [`Camera::project_pinhole`] / [`Camera::back_project_pinhole`] / [`Camera::ray_pinhole`]:
//!   K only, for pixels of the rectified image (same K, zero distortion: [`Camera::rectified`]);
//! - [`Camera::project`]: the full model, camera-frame point → raw pixel;
//! - [`Camera::distort_pixel`] (rectified → raw, Eq. 3.1 evaluated directly) and
//!   [`Camera::undistort_pixel`] (raw → rectified, Eq. 3.1 inverted by Newton–Raphson with the
//!   analytic Jacobian, as the thesis does in step 2 of section 3.3).
//!
//! Normalised coordinates are `(x, y) = (X/Z, Y/Z)` in the optical frame (x right, y down,
//! z forward); pixel centres sit at integer coordinates (docs/formats.md, "Conventions").
//!
//! Note: the thesis writes Eq. 4.1 as `p = D·K·[u, v, 1]ᵀ`; the back-projection needs the
//! *inverse* of K, `p = D·K⁻¹·[u, v, 1]ᵀ`, which is what [`Camera::back_project_pinhole`] does.
//!
//! ```
//! use dlo_core::camera::{Camera, Distortion};
//! use nalgebra::{Point2, Point3};
//!
//! let d = Distortion::from_array([-0.28, 0.07, 1e-4, -2e-4, 0.0]);
//! let cam = Camera::new(640, 480, 520.0, 520.0, 320.0, 240.0, d).unwrap();
//! let p = Point3::new(0.2, -0.1, 1.5);
//! let raw = cam.project(&p).unwrap();
//! let rect = cam.project_pinhole(&p).unwrap();
//! // the raw pixel, undistorted, is the pixel of the rectified image
//! assert!((cam.undistort_pixel(raw) - rect).norm() < 1e-6);
//! // and back-projecting it at the point's depth gives the point again
//! assert!((cam.back_project_pinhole(rect, 1.5) - p).norm() < 1e-9);
//! ```

use nalgebra::{Matrix2, Matrix2x3, Matrix3, Point2, Point3, Vector2, Vector3};

/// Points with `z` at or below this (metres, along the optical axis) are not projected.
const MIN_DEPTH_M: f64 = 1e-9;
/// Newton–Raphson iteration limit for [`Camera::undistort_normalized`].
const NEWTON_MAX_ITERATIONS: usize = 20;
/// Newton–Raphson stops once the residual of Eq. 3.1 is below this (normalised units).
const NEWTON_TOLERANCE: f64 = 1e-12;
/// Step halvings tried when a full Newton step does not reduce the residual.
const NEWTON_MAX_HALVINGS: usize = 10;

/// Brown–Conrady (`plumb_bob`) lens distortion coefficients, in ROS order `[k1, k2, p1, p2, k3]`:
/// radial `k1, k2, k3`, tangential `p1, p2` (thesis Eq. 3.1).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Distortion {
    /// Radial coefficient of `r²`.
    pub k1: f64,
    /// Radial coefficient of `r⁴`.
    pub k2: f64,
    /// First tangential coefficient.
    pub p1: f64,
    /// Second tangential coefficient.
    pub p2: f64,
    /// Radial coefficient of `r⁶`.
    pub k3: f64,
}

impl Distortion {
    /// No distortion (a rectified image).
    pub const NONE: Distortion = Distortion {
        k1: 0.0,
        k2: 0.0,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };

    /// From ROS `camera_info` `D` order `[k1, k2, p1, p2, k3]`.
    pub fn from_array(d: [f64; 5]) -> Self {
        Self {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d[4],
        }
    }

    /// In ROS `camera_info` `D` order `[k1, k2, p1, p2, k3]`.
    pub fn to_array(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Whether all five coefficients are exactly zero (the image is already rectified).
    pub fn is_zero(&self) -> bool {
        self.to_array().iter().all(|&c| c == 0.0)
    }

    /// Whether all five coefficients are finite.
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|c| c.is_finite())
    }
}

/// Why [`Camera::new`] rejected intrinsics. Field names are those of `camera.json`.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CameraError {
    /// A parameter is NaN or infinite (for `"distortion"`: at least one coefficient).
    #[error("camera parameter `{field}` is not finite: fix it in camera.json / camera_info")]
    NonFinite {
        /// The offending field: `"fx"`, `"fy"`, `"cx"`, `"cy"` or `"distortion"`.
        field: &'static str,
    },
    /// A focal length is zero or negative.
    #[error("camera parameter `{field}` must be > 0 (focal length in pixels): fix it in camera.json / camera_info")]
    NonPositive {
        /// The offending field: `"fx"` or `"fy"`.
        field: &'static str,
    },
    /// `width` or `height` is zero.
    #[error("camera image size is zero (`width` or `height`): give the image size in pixels")]
    ZeroSize,
}

/// Validated camera intrinsics: image size, K (`fx, fy, cx, cy` in pixels) and lens distortion.
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    width: usize,
    height: usize,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    distortion: Distortion,
}

impl Camera {
    /// Validates and builds a camera.
    ///
    /// Errors: [`CameraError::ZeroSize`] when `width` or `height` is 0; [`CameraError::NonFinite`]
    /// for a NaN/infinite `fx`, `fy`, `cx`, `cy` or distortion coefficient;
    /// [`CameraError::NonPositive`] for `fx <= 0` or `fy <= 0`. Checked in that order.
    pub fn new(
        width: usize,
        height: usize,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        distortion: Distortion,
    ) -> Result<Self, CameraError> {
        if width == 0 || height == 0 {
            return Err(CameraError::ZeroSize);
        }
        for (field, value) in [("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)] {
            if !value.is_finite() {
                return Err(CameraError::NonFinite { field });
            }
        }
        if !distortion.is_finite() {
            return Err(CameraError::NonFinite {
                field: "distortion",
            });
        }
        for (field, value) in [("fx", fx), ("fy", fy)] {
            if value <= 0.0 {
                return Err(CameraError::NonPositive { field });
            }
        }
        Ok(Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion,
        })
    }

    /// Image width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Image height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Horizontal focal length in pixels.
    pub fn fx(&self) -> f64 {
        self.fx
    }

    /// Vertical focal length in pixels.
    pub fn fy(&self) -> f64 {
        self.fy
    }

    /// Principal point, column (pixels).
    pub fn cx(&self) -> f64 {
        self.cx
    }

    /// Principal point, row (pixels).
    pub fn cy(&self) -> f64 {
        self.cy
    }

    /// The lens distortion coefficients.
    pub fn distortion(&self) -> Distortion {
        self.distortion
    }

    /// The camera matrix K.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.fx, 0.0, self.cx, //
            0.0, self.fy, self.cy, //
            0.0, 0.0, 1.0,
        )
    }

    /// Same size and K, zero distortion: the camera of the rectified image.
    pub fn rectified(&self) -> Camera {
        Camera {
            distortion: Distortion::NONE,
            ..self.clone()
        }
    }

    /// Eq. 3.1: undistorted normalised coordinates → distorted normalised coordinates.
    pub fn distort_normalized(&self, xu: Vector2<f64>) -> Vector2<f64> {
        let Distortion { k1, k2, p1, p2, k3 } = self.distortion;
        let (x, y) = (xu.x, xu.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Eq. 3.1 and its Jacobian `∂x_d/∂x_u` (2×2, analytic) at `xu`.
    pub fn distort_normalized_with_jacobian(
        &self,
        xu: Vector2<f64>,
    ) -> (Vector2<f64>, Matrix2<f64>) {
        let Distortion { k1, k2, p1, p2, k3 } = self.distortion;
        let (x, y) = (xu.x, xu.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        // d(radial)/d(r²)
        let d_radial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2);
        let xd = Vector2::new(
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        );
        let dxd_dx = radial + 2.0 * x * x * d_radial + 2.0 * p1 * y + 6.0 * p2 * x;
        let cross = 2.0 * x * y * d_radial + 2.0 * p1 * x + 2.0 * p2 * y;
        let dyd_dy = radial + 2.0 * y * y * d_radial + 6.0 * p1 * y + 2.0 * p2 * x;
        (xd, Matrix2::new(dxd_dx, cross, cross, dyd_dy))
    }

    /// Inverse of Eq. 3.1: distorted normalised coordinates → undistorted ones.
    ///
    /// Newton–Raphson with the analytic Jacobian, starting at `xd`, at most 20 iterations, until
    /// the residual `|distort(x) − xd|` is below 1e-12; a full step that does not reduce the
    /// residual is halved (up to 10 times). If it does not converge (a point far outside the
    /// lens' valid range, where Eq. 3.1 folds over), the iterate with the smallest residual is
    /// returned. With zero distortion this is the identity.
    pub fn undistort_normalized(&self, xd: Vector2<f64>) -> Vector2<f64> {
        if self.distortion.is_zero() {
            return xd;
        }
        let mut x = xd;
        let (fx0, mut jac) = self.distort_normalized_with_jacobian(x);
        let mut residual = fx0 - xd;
        let mut residual_norm = residual.norm();
        for _ in 0..NEWTON_MAX_ITERATIONS {
            if residual_norm.is_nan() || residual_norm <= NEWTON_TOLERANCE {
                break;
            }
            let Some(jac_inv) = jac.try_inverse() else {
                break;
            };
            let step = jac_inv * residual;
            let mut scale = 1.0;
            let mut improved = false;
            for _ in 0..=NEWTON_MAX_HALVINGS {
                let candidate = x - step * scale;
                let (f_c, jac_c) = self.distort_normalized_with_jacobian(candidate);
                let r_c = f_c - xd;
                let n_c = r_c.norm();
                if n_c < residual_norm {
                    x = candidate;
                    jac = jac_c;
                    residual = r_c;
                    residual_norm = n_c;
                    improved = true;
                    break;
                }
                scale *= 0.5;
            }
            if !improved {
                break;
            }
        }
        // `x` only ever moves to a strictly better iterate, so it is the best one seen.
        x
    }

    /// Full model: camera-frame point → raw (distorted) pixel. `None` when `z <= 1e-9`
    /// (behind or on the camera plane) or `z` is NaN.
    pub fn project(&self, p_cam: &Point3<f64>) -> Option<Point2<f64>> {
        if p_cam.z.is_nan() || p_cam.z <= MIN_DEPTH_M {
            return None;
        }
        let xu = Vector2::new(p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        Some(self.normalized_to_pixel(self.distort_normalized(xu)))
    }

    /// K only (Eq. 4.3): camera-frame point → pixel of the rectified image. `None` when
    /// `z <= 1e-9` or `z` is NaN.
    pub fn project_pinhole(&self, p_cam: &Point3<f64>) -> Option<Point2<f64>> {
        if p_cam.z.is_nan() || p_cam.z <= MIN_DEPTH_M {
            return None;
        }
        Some(Point2::new(
            self.fx * p_cam.x / p_cam.z + self.cx,
            self.fy * p_cam.y / p_cam.z + self.cy,
        ))
    }

    /// As [`Camera::project_pinhole`], plus the Jacobian `∂(u, v)/∂(x, y, z)` of the pixel with
    /// respect to the camera-frame point.
    pub fn project_pinhole_with_jacobian(
        &self,
        p_cam: &Point3<f64>,
    ) -> Option<(Point2<f64>, Matrix2x3<f64>)> {
        let uv = self.project_pinhole(p_cam)?;
        Some((uv, self.pinhole_jacobian(p_cam)))
    }

    /// The Jacobian `∂(u, v)/∂(x, y, z)` of [`Camera::project_pinhole`] at a camera-frame point
    /// in front of the camera.
    pub(crate) fn pinhole_jacobian(&self, p_cam: &Point3<f64>) -> Matrix2x3<f64> {
        let inv_z = 1.0 / p_cam.z;
        let inv_z2 = inv_z * inv_z;
        Matrix2x3::new(
            self.fx * inv_z,
            0.0,
            -self.fx * p_cam.x * inv_z2,
            0.0,
            self.fy * inv_z,
            -self.fy * p_cam.y * inv_z2,
        )
    }

    /// Raw (distorted) pixel → pixel of the rectified image (same K), by
    /// [`Camera::undistort_normalized`].
    pub fn undistort_pixel(&self, raw: Point2<f64>) -> Point2<f64> {
        let xd = self.pixel_to_normalized(raw);
        self.normalized_to_pixel(self.undistort_normalized(xd))
    }

    /// Pixel of the rectified image → raw (distorted) pixel, by Eq. 3.1 directly.
    pub fn distort_pixel(&self, rectified: Point2<f64>) -> Point2<f64> {
        self.distort_normalized_to_pixel(self.pixel_to_normalized(rectified))
    }

    /// The second half of [`Camera::distort_pixel`]: Eq. 3.1 at the rectified pixel's normalised
    /// coordinates `xu` (as [`Camera::pixel_to_normalized`] gives them), then K.
    pub(crate) fn distort_normalized_to_pixel(&self, xu: Vector2<f64>) -> Point2<f64> {
        self.normalized_to_pixel(self.distort_normalized(xu))
    }

    /// Eq. 4.1 (with K⁻¹): pixel of the rectified image and depth `z` (metres along the optical
    /// axis, not along the ray) → camera-frame point.
    pub fn back_project_pinhole(&self, rectified: Point2<f64>, z: f64) -> Point3<f64> {
        Point3::from(self.ray_pinhole(rectified) * z)
    }

    /// Direction `(x, y, 1)` (not unit length) of the ray through a pixel of the rectified
    /// image, in the camera frame.
    pub fn ray_pinhole(&self, rectified: Point2<f64>) -> Vector3<f64> {
        let n = self.pixel_to_normalized(rectified);
        Vector3::new(n.x, n.y, 1.0)
    }

    /// Pixel → normalised coordinates with K⁻¹.
    pub(crate) fn pixel_to_normalized(&self, px: Point2<f64>) -> Vector2<f64> {
        Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy)
    }

    /// Normalised coordinates → pixel with K.
    fn normalized_to_pixel(&self, n: Vector2<f64>) -> Point2<f64> {
        Point2::new(self.fx * n.x + self.cx, self.fy * n.y + self.cy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The realistic wide-angle lens of the brief.
    fn wide() -> Camera {
        let d = Distortion::from_array([-0.28, 0.07, 1e-4, -2e-4, 0.0]);
        Camera::new(640, 480, 520.0, 520.0, 320.0, 240.0, d).unwrap()
    }

    /// A lens with all five coefficients and fx != fy, for the hand-computed values.
    fn known() -> Camera {
        let d = Distortion::from_array([-0.28, 0.07, 1e-4, -2e-4, 0.01]);
        Camera::new(640, 480, 520.0, 510.0, 320.0, 240.0, d).unwrap()
    }

    #[test]
    fn distortion_array_order_is_ros() {
        let d = Distortion::from_array([1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!((d.k1, d.k2, d.p1, d.p2, d.k3), (1.0, 2.0, 3.0, 4.0, 5.0));
        assert_eq!(d.to_array(), [1.0, 2.0, 3.0, 4.0, 5.0]);
        assert!(Distortion::NONE.is_zero());
        assert!(Distortion::default().is_zero());
        assert!(!Distortion::from_array([0.0, 0.0, 0.0, 0.0, 1e-12]).is_zero());
    }

    #[test]
    fn distort_normalized_known_answer() {
        // By hand for (0.3, -0.2): r² = 0.13, radial = 1 − 0.0364 + 0.001183 + 0.00002197
        // = 0.96480497; x_d = 0.289441491 − 1.2e-5 − 6.2e-5; y_d = −0.192960994 + 2.1e-5 + 2.4e-5.
        let xd = known().distort_normalized(Vector2::new(0.3, -0.2));
        assert!((xd.x - 0.289_367_491).abs() < 1e-12, "{xd}");
        assert!((xd.y - -0.192_915_994).abs() < 1e-12, "{xd}");
    }

    #[test]
    fn project_known_answer() {
        // (0.6, -0.4, 2.0) has normalised coordinates (0.3, -0.2), see above.
        let cam = known();
        let p = Point3::new(0.6, -0.4, 2.0);
        let raw = cam.project(&p).unwrap();
        assert!((raw.x - 470.471_095_32).abs() < 1e-7, "{raw}");
        assert!((raw.y - 141.612_843_06).abs() < 1e-7, "{raw}");
        let rect = cam.project_pinhole(&p).unwrap();
        assert!((rect - Point2::new(476.0, 138.0)).norm() < 1e-12, "{rect}");
        // and the inverse by Newton–Raphson
        let back = cam.undistort_pixel(Point2::new(470.471_095_32, 141.612_843_06));
        assert!((back - Point2::new(476.0, 138.0)).norm() < 1e-6, "{back}");
    }

    #[test]
    fn undistort_converges_at_the_raw_corners() {
        let cam = wide();
        for raw in [
            Point2::new(0.0, 0.0),
            Point2::new(639.0, 0.0),
            Point2::new(0.0, 479.0),
            Point2::new(639.0, 479.0),
        ] {
            let rect = cam.undistort_pixel(raw);
            // barrel distortion: the rectified position is further from the centre
            let c = Point2::new(320.0, 240.0);
            assert!(
                (rect - c).norm() > (raw - c).norm() + 50.0,
                "{raw} -> {rect}"
            );
            assert!(
                (cam.distort_pixel(rect) - raw).norm() < 1e-9,
                "{raw} -> {rect}"
            );
        }
    }

    #[test]
    fn undistort_returns_best_iterate_when_eq_3_1_folds_over() {
        // k1 = -0.5: r_d = r(1 - 0.5 r²) peaks at r_d ≈ 0.544, so r_d = 1 has no preimage.
        let d = Distortion::from_array([-0.5, 0.0, 0.0, 0.0, 0.0]);
        let cam = Camera::new(640, 480, 500.0, 500.0, 320.0, 240.0, d).unwrap();
        let xd = Vector2::new(1.0, 0.0);
        let xu = cam.undistort_normalized(xd);
        assert!(xu.x.is_finite() && xu.y.is_finite());
        // never worse than the start
        let start_residual = (cam.distort_normalized(xd) - xd).norm();
        assert!((cam.distort_normalized(xu) - xd).norm() <= start_residual);
    }

    #[test]
    fn zero_distortion_is_identity() {
        let cam = wide().rectified();
        assert!(cam.distortion().is_zero());
        assert_eq!(cam.fx(), 520.0);
        let px = Point2::new(12.25, 400.5);
        assert_eq!(cam.undistort_pixel(px), cam.distort_pixel(px));
        assert!((cam.undistort_pixel(px) - px).norm() < 1e-12);
        let p = Point3::new(0.3, 0.1, 1.2);
        assert_eq!(cam.project(&p), cam.project_pinhole(&p));
    }

    #[test]
    fn behind_camera_is_none() {
        let cam = wide();
        for z in [0.0, -1.0, 1e-10, f64::NAN] {
            let p = Point3::new(0.1, 0.1, z);
            assert_eq!(cam.project(&p), None);
            assert_eq!(cam.project_pinhole(&p), None);
            assert!(cam.project_pinhole_with_jacobian(&p).is_none());
        }
        assert!(cam.project(&Point3::new(0.0, 0.0, 2e-9)).is_some());
    }

    #[test]
    fn back_projection_depth_is_along_the_optical_axis() {
        let cam = wide();
        let p = cam.back_project_pinhole(Point2::new(580.0, 240.0), 2.0);
        assert!((p - Point3::new(1.0, 0.0, 2.0)).norm() < 1e-12, "{p}");
        let r = cam.ray_pinhole(Point2::new(320.0, 500.0));
        assert!((r - Vector3::new(0.0, 0.5, 1.0)).norm() < 1e-12, "{r}");
        assert_eq!(cam.k_matrix() * r, Vector3::new(320.0, 500.0, 1.0));
    }

    #[test]
    fn pinhole_jacobian_matches_finite_differences() {
        let cam = known();
        for p in [
            Point3::new(0.6, -0.4, 2.0),
            Point3::new(-0.1, 0.3, 0.4),
            Point3::new(1.5, 1.0, 1.1),
        ] {
            let (_, jac) = cam.project_pinhole_with_jacobian(&p).unwrap();
            let h = 1e-6;
            for k in 0..3 {
                let mut dp = Vector3::zeros();
                dp[k] = h;
                let plus = cam.project_pinhole(&(p + dp)).unwrap();
                let minus = cam.project_pinhole(&(p - dp)).unwrap();
                let fd = (plus - minus) / (2.0 * h);
                for r in 0..2 {
                    let tol = 1e-5 * (1.0 + jac[(r, k)].abs());
                    assert!(
                        (fd[r] - jac[(r, k)]).abs() < tol,
                        "p {p} k {k}: {fd} vs {jac}"
                    );
                }
            }
        }
    }

    #[test]
    fn distortion_jacobian_matches_finite_differences() {
        let cam = known();
        for xu in [
            Vector2::new(0.3, -0.2),
            Vector2::new(-0.6, 0.45),
            Vector2::new(0.0, 0.0),
        ] {
            let (xd, jac) = cam.distort_normalized_with_jacobian(xu);
            assert_eq!(xd, cam.distort_normalized(xu));
            let h = 1e-6;
            for k in 0..2 {
                let mut dx = Vector2::zeros();
                dx[k] = h;
                let fd =
                    (cam.distort_normalized(xu + dx) - cam.distort_normalized(xu - dx)) / (2.0 * h);
                for r in 0..2 {
                    assert!((fd[r] - jac[(r, k)]).abs() < 1e-8, "xu {xu}: {fd} vs {jac}");
                }
            }
        }
    }

    #[test]
    fn construction_errors() {
        let d = Distortion::NONE;
        let new = |w, h, fx, fy, cx, cy, d| Camera::new(w, h, fx, fy, cx, cy, d);
        assert_eq!(
            new(0, 480, 1.0, 1.0, 0.0, 0.0, d),
            Err(CameraError::ZeroSize)
        );
        assert_eq!(
            new(640, 0, 1.0, 1.0, 0.0, 0.0, d),
            Err(CameraError::ZeroSize)
        );
        let nf = |field| Err(CameraError::NonFinite { field });
        assert_eq!(new(640, 480, f64::NAN, 1.0, 0.0, 0.0, d), nf("fx"));
        assert_eq!(new(640, 480, 1.0, f64::INFINITY, 0.0, 0.0, d), nf("fy"));
        assert_eq!(new(640, 480, 1.0, 1.0, f64::NAN, 0.0, d), nf("cx"));
        assert_eq!(new(640, 480, 1.0, 1.0, 0.0, -f64::INFINITY, d), nf("cy"));
        let bad_d = Distortion::from_array([0.0, 0.0, f64::NAN, 0.0, 0.0]);
        assert_eq!(new(640, 480, 1.0, 1.0, 0.0, 0.0, bad_d), nf("distortion"));
        let np = |field| Err(CameraError::NonPositive { field });
        assert_eq!(new(640, 480, 0.0, 1.0, 0.0, 0.0, d), np("fx"));
        assert_eq!(new(640, 480, 1.0, -5.0, 0.0, 0.0, d), np("fy"));
        assert!(new(1, 1, 1.0, 1.0, -3.0, 7.0, d).is_ok());
        let msg = CameraError::NonPositive { field: "fy" }.to_string();
        assert!(msg.contains("fy"), "{msg}");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn raw_undistort_distort_round_trip(u in 0.0f64..639.0, v in 0.0f64..479.0) {
            let cam = wide();
            let raw = Point2::new(u, v);
            let rect = cam.undistort_pixel(raw);
            prop_assert!((cam.distort_pixel(rect) - raw).norm() < 1e-6, "{} -> {}", raw, rect);
        }

        #[test]
        fn rectified_distort_undistort_round_trip(u in 0.0f64..639.0, v in 0.0f64..479.0) {
            let cam = wide();
            let rect = Point2::new(u, v);
            let raw = cam.distort_pixel(rect);
            prop_assert!((cam.undistort_pixel(raw) - rect).norm() < 1e-6, "{} -> {}", rect, raw);
        }

        #[test]
        fn project_back_project_round_trip(
            u in 0.0f64..639.0, v in 0.0f64..479.0, z in 0.05f64..10.0,
        ) {
            let cam = wide();
            let raw = Point2::new(u, v);
            let p = cam.back_project_pinhole(cam.undistort_pixel(raw), z);
            prop_assert!((p.z - z).abs() < 1e-12);
            let reprojected = cam.project(&p).unwrap();
            prop_assert!((reprojected - raw).norm() < 1e-6, "{} -> {}", raw, reprojected);
            let rect = cam.project_pinhole(&p).unwrap();
            prop_assert!((rect - cam.undistort_pixel(raw)).norm() < 1e-9);
        }
    }
}
