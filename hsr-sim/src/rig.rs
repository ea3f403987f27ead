//! The HSR hand camera and the look-and-move views of an episode.
//!
//! The hand camera is modelled as a 640 × 480 wide-angle pinhole camera with barrel distortion,
//! mounted on `hand_palm_link` looking along the palm z axis (the approach direction). The two
//! initialisation views follow thesis 4.1.1: a frontal view of the table, then a predefined view
//! raised and tilted down. Every further view is one step of the control law (thesis 4.3) towards
//! the hover pose above a grasp point.

use dlo_core::camera::{Camera, Distortion};
use dlo_core::grasp::{control_step, downward_orientation};
use dlo_core::pose::{look_at, CameraOptical, Palm, Pose, World};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::perception::gaussian;

/// The simulated hand camera: 640 × 480, f = 460 px (≈ 70° horizontal field of view), barrel
/// distortion typical of a wide-angle board lens.
pub fn hand_camera() -> Camera {
    // Constants are valid; construction cannot fail.
    #[allow(clippy::unwrap_used)]
    Camera::new(
        640,
        480,
        460.0,
        460.0,
        321.5,
        238.5,
        Distortion {
            k1: -0.28,
            k2: 0.08,
            p1: 0.0004,
            p2: -0.0003,
            k3: -0.01,
        },
    )
    .unwrap()
}

/// The hand camera with its resolution divided by `divisor` (1: the camera itself), e.g. for
/// small recordings: focal lengths divided, the principal point moved so that the image covers
/// the same field of view (pixel centres at integer coordinates), distortion unchanged.
pub fn hand_camera_scaled(divisor: u32) -> Camera {
    scale_camera(&hand_camera(), divisor)
}

/// `full` with its resolution divided by `divisor`, as [`hand_camera_scaled`] does it.
pub fn scale_camera(full: &Camera, divisor: u32) -> Camera {
    let k = f64::from(divisor.max(1));
    // The full camera is valid and scaling keeps it so (sizes ≥ 1, positive focal lengths).
    #[allow(clippy::unwrap_used)]
    Camera::new(
        (full.width() / divisor.max(1) as usize).max(1),
        (full.height() / divisor.max(1) as usize).max(1),
        full.fx() / k,
        full.fy() / k,
        (full.cx() + 0.5) / k - 0.5,
        (full.cy() + 0.5) / k - 0.5,
        full.distortion(),
    )
    .unwrap()
}

/// Where the camera sits on the palm: 3 cm off the palm centre along palm y, axes aligned with
/// the palm's (optical z = palm z, the approach axis).
pub fn palm_from_camera() -> Pose<Palm, CameraOptical> {
    Pose::from_parts(Vector3::new(0.0, 0.03, 0.0), UnitQuaternion::identity())
}

/// How wrong the hand camera's calibration is: the method uses the nominal intrinsics
/// ([`hand_camera`]) and mounting ([`palm_from_camera`]); the true ones differ by an error drawn
/// once per episode (a calibration does not change during a trial).
///
/// - **Extrinsic (hand–eye)**: a rigid perturbation of `palm_from_camera`, `extrinsic_sigma_m`
///   per axis and `extrinsic_sigma_rad` per axis (a rotation vector in the camera frame).
/// - **Intrinsic**: `fx`, `fy` each scaled by `1 + focal_sigma_rel · N(0, 1)`, `cx`, `cy` each
///   moved by `principal_sigma_px · N(0, 1)` (full-resolution pixels); distortion unchanged.
///
/// The numbers and their sources are in [`crate::robot::RobotSpec::hsr`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraErrorSpec {
    /// Standard deviation of the mounting's position per axis, m.
    pub extrinsic_sigma_m: f64,
    /// Standard deviation of the mounting's rotation per axis, rad.
    pub extrinsic_sigma_rad: f64,
    /// Relative standard deviation of each focal length.
    pub focal_sigma_rel: f64,
    /// Standard deviation of each principal-point coordinate, px (640 × 480).
    pub principal_sigma_px: f64,
}

impl CameraErrorSpec {
    /// A perfectly calibrated camera.
    pub fn exact() -> Self {
        Self {
            extrinsic_sigma_m: 0.0,
            extrinsic_sigma_rad: 0.0,
            focal_sigma_rel: 0.0,
            principal_sigma_px: 0.0,
        }
    }

    /// The true camera of one episode, drawn from `seed` (the draws are made whatever the
    /// sigmas, so that turning one error off leaves the others' draws unchanged).
    pub fn draw(&self, seed: u64) -> TrueCamera {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut n = || gaussian(&mut rng);
        let (dt, dr) = (
            Vector3::new(n(), n(), n()) * self.extrinsic_sigma_m,
            Vector3::new(n(), n(), n()) * self.extrinsic_sigma_rad,
        );
        let (dfx, dfy, dcx, dcy) = (n(), n(), n(), n());
        let nominal = palm_from_camera();
        let palm_from_camera = if dt == Vector3::zeros() && dr == Vector3::zeros() {
            nominal
        } else {
            nominal * Pose::from_parts(dt, UnitQuaternion::from_scaled_axis(dr))
        };
        let intrinsics = if self.focal_sigma_rel == 0.0 && self.principal_sigma_px == 0.0 {
            None
        } else {
            Some(IntrinsicsError {
                fx_scale: 1.0 + self.focal_sigma_rel * dfx,
                fy_scale: 1.0 + self.focal_sigma_rel * dfy,
                cx_px: self.principal_sigma_px * dcx,
                cy_px: self.principal_sigma_px * dcy,
            })
        };
        TrueCamera {
            palm_from_camera,
            intrinsics,
        }
    }
}

/// How the true intrinsics differ from the nominal ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsError {
    /// True `fx` over nominal.
    pub fx_scale: f64,
    /// True `fy` over nominal.
    pub fy_scale: f64,
    /// True `cx` minus nominal, px at 640 × 480.
    pub cx_px: f64,
    /// True `cy` minus nominal, px at 640 × 480.
    pub cy_px: f64,
}

/// The hand camera as it truly is in one episode ([`CameraErrorSpec::draw`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueCamera {
    /// The true mounting.
    pub palm_from_camera: Pose<Palm, CameraOptical>,
    /// The intrinsics' error; `None`: the nominal ones exactly.
    pub intrinsics: Option<IntrinsicsError>,
}

impl TrueCamera {
    /// The nominal camera, exactly.
    pub fn nominal() -> Self {
        Self {
            palm_from_camera: palm_from_camera(),
            intrinsics: None,
        }
    }

    /// The rig that places the camera truly.
    pub fn rig(&self) -> Rig {
        Rig {
            palm_from_camera: self.palm_from_camera,
        }
    }

    /// The camera that renders the images when the method assumes `nominal`: the true one, or
    /// `nominal` itself when the intrinsics are exact.
    pub fn render_camera(&self, nominal: &Camera) -> Camera {
        self.camera(nominal).unwrap_or_else(|| nominal.clone())
    }

    /// The true camera whose nominal calibration is `nominal` (the hand camera at any
    /// resolution: the principal point's error scales with the width over 640); `None` when the
    /// intrinsics are exact (render with the nominal camera).
    pub fn camera(&self, nominal: &Camera) -> Option<Camera> {
        let e = self.intrinsics?;
        let k = nominal.width() as f64 / 640.0;
        Camera::new(
            nominal.width(),
            nominal.height(),
            nominal.fx() * e.fx_scale,
            nominal.fy() * e.fy_scale,
            nominal.cx() + e.cx_px * k,
            nominal.cy() + e.cy_px * k,
            nominal.distortion(),
        )
        .ok()
    }
}

/// The robot's camera rig: palm poses ↔ camera poses.
#[derive(Debug, Clone, Copy)]
pub struct Rig {
    /// Camera mounting.
    pub palm_from_camera: Pose<Palm, CameraOptical>,
}

impl Default for Rig {
    fn default() -> Self {
        Self {
            palm_from_camera: palm_from_camera(),
        }
    }
}

impl Rig {
    /// The camera pose for a palm pose.
    pub fn camera(&self, world_from_palm: &Pose<World, Palm>) -> Pose<World, CameraOptical> {
        world_from_palm * &self.palm_from_camera
    }

    /// The palm pose whose camera looks from `eye` at `target` ([`look_at`]: image x level).
    pub fn palm_looking(&self, eye: Point3<f64>, target: Point3<f64>) -> Pose<World, Palm> {
        look_at(eye, target) * self.palm_from_camera.inverse()
    }

    /// Frame 0's palm pose: in front of the table, looking at its centre (thesis Fig. 4.3a).
    pub fn initial_palm(&self, table_centre: Point3<f64>) -> Pose<World, Palm> {
        self.palm_looking(
            table_centre + Vector3::new(-0.42, 0.0, 0.42),
            table_centre + Vector3::new(0.02, 0.0, 0.0),
        )
    }

    /// Frame 1's palm pose: the predefined offset, raised and tilted further down (Fig. 4.3b).
    pub fn second_palm(&self, table_centre: Point3<f64>) -> Pose<World, Palm> {
        self.palm_looking(
            table_centre + Vector3::new(-0.32, 0.06, 0.56),
            table_centre + Vector3::new(0.0, 0.0, 0.0),
        )
    }
}

/// The hover palm pose above `grasp_point` with the fingertips `offset_m` above it (no yaw).
pub fn hover_palm(grasp_point: &Point3<f64>, offset_m: f64) -> Pose<World, Palm> {
    Pose::from_parts(
        grasp_point.coords + Vector3::new(0.0, 0.0, offset_m),
        downward_orientation(),
    )
}

/// `cycles` control-law steps of fraction `gamma` from `start` towards `target`.
pub fn approach(
    start: &Pose<World, Palm>,
    target: &Pose<World, Palm>,
    gamma: f64,
    cycles: usize,
) -> Vec<Pose<World, Palm>> {
    let mut poses = Vec::with_capacity(cycles);
    let mut current = *start;
    for _ in 0..cycles {
        current = control_step(&current, target, gamma);
        poses.push(current);
    }
    poses
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scaled_camera_sees_the_same_rays() {
        let (full, quarter) = (hand_camera(), hand_camera_scaled(4));
        assert_eq!((quarter.width(), quarter.height()), (160, 120));
        assert_eq!(hand_camera_scaled(1), full);
        // The centre of quarter pixel (u', v') is the centre of the 4×4 block it covers.
        let (u, v) = (4.0 * 10.0 + 1.5, 4.0 * 20.0 + 1.5);
        let a = full.fx().recip() * (u - full.cx());
        let b = quarter.fx().recip() * (10.0 - quarter.cx());
        assert!((a - b).abs() < 1e-12, "{a} {b}");
        let a = full.fy().recip() * (v - full.cy());
        let b = quarter.fy().recip() * (20.0 - quarter.cy());
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }
    use approx::assert_relative_eq;

    #[test]
    fn rig_round_trips_and_views_see_the_table_centre() {
        let rig = Rig::default();
        let centre = Point3::new(0.6, 0.0, 0.45);
        let cam = hand_camera();
        for palm in [rig.initial_palm(centre), rig.second_palm(centre)] {
            let c = rig.camera(&palm);
            let p = c.inverse().transform_point(&centre);
            let uv = cam.project(&p).unwrap();
            assert!(
                (uv.x - 321.5).abs() < 40.0 && (uv.y - 238.5).abs() < 40.0,
                "{uv:?}"
            );
        }
        let eye = Point3::new(0.2, 0.1, 0.9);
        let palm = rig.palm_looking(eye, centre);
        assert_relative_eq!(rig.camera(&palm).translation(), eye.coords, epsilon = 1e-12);
    }
}
