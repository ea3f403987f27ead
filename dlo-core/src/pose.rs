//! Rigid poses typed by their frames, and the orientation interpolation of the control law
//! (thesis section 4.3).
//!
//! A pose is named `a_from_b` and maps coordinates in frame `b` to frame `a`:
//! `p_a = a_from_b * p_b` (docs/formats.md, "Conventions"). [`Pose<To, From>`] carries both frames in
//! its type, so `world_from_palm * palm_from_camera` is a `Pose<World, CameraOptical>`, and
//! chaining poses whose inner frames differ is a compile error rather than a wrong grasp.
//!
//! ```
//! use dlo_core::pose::{CameraOptical, Palm, Pose, World};
//! use nalgebra::{Point3, UnitQuaternion, Vector3};
//!
//! let world_from_palm: Pose<World, Palm> =
//!     Pose::from_parts(Vector3::new(1.0, 0.0, 0.8), UnitQuaternion::identity());
//! let palm_from_camera: Pose<Palm, CameraOptical> =
//!     Pose::from_translation_xyzw([0.0, 0.05, 0.0], [0.0, 0.0, 0.0, 1.0]).unwrap();
//! let world_from_camera: Pose<World, CameraOptical> = world_from_palm * palm_from_camera;
//! let p_world = world_from_camera.transform_point(&Point3::new(0.0, 0.0, 0.5));
//! assert!((p_world - Point3::new(1.0, 0.05, 1.3)).norm() < 1e-12);
//! let camera_from_world: Pose<CameraOptical, World> = world_from_camera.inverse();
//! # let _ = camera_from_world;
//! ```
//!
//! Composing mismatched frames does not compile:
//!
//! ```compile_fail,E0308
//! use dlo_core::pose::{CameraOptical, Palm, Pose, World};
//! let world_from_palm: Pose<World, Palm> = Pose::identity();
//! let world_from_camera: Pose<World, CameraOptical> = Pose::identity();
//! // `Palm` (inner frame of the left) is not `World` (outer frame of the right)
//! let _ = world_from_palm * world_from_camera;
//! ```
//!
//! The control law moves the gripper a fraction γ of the way to the target pose: position by
//! linear interpolation, orientation by `q0 ⊗ (q0⁻¹ ⊗ q1)^γ` ([`slerp`], [`Pose::interpolate`]).
//! A camera placed to look at a point — the simulator's views, the carving views, test scenes —
//! is [`look_at`].

use nalgebra::{
    Isometry3, Matrix3, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use std::marker::PhantomData;
use std::ops::Mul;

/// Accepted deviation of `|q|` from 1 in [`Pose::from_translation_xyzw`].
const UNIT_QUATERNION_TOLERANCE: f64 = 1e-3;

/// How far from 1 the norm of a quaternion may be for it to count as unit to rounding: a few ulp,
/// what normalising in f64 leaves.
pub const UNIT_TO_ROUNDING: f64 = 4.0 * f64::EPSILON;
/// Below this `|sin(θ/2)|` of the relative rotation, [`slerp`] uses the small-angle series.
const SLERP_SMALL_ANGLE: f64 = 1e-8;

/// A coordinate frame, as a zero-sized marker type.
pub trait Frame: Copy + Clone + std::fmt::Debug + Default + PartialEq + 'static {
    /// The frame's name in TF / ROS (e.g. `"map"`).
    const NAME: &'static str;
}

/// The world frame `map` (z up, REP 103).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct World;

/// The optical frame of the hand camera (x right, y down, z forward).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CameraOptical;

/// `hand_palm_link`, the frame the gripper is commanded in.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Palm;

impl Frame for World {
    const NAME: &'static str = "map";
}

impl Frame for CameraOptical {
    const NAME: &'static str = "camera_optical";
}

impl Frame for Palm {
    const NAME: &'static str = "hand_palm_link";
}

/// Why [`Pose::from_translation_xyzw`] rejected its input.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PoseError {
    /// A component is NaN or infinite.
    #[error("pose `{field}` has a non-finite component: check the recorded pose / TF")]
    NonFinite {
        /// `"translation"` or `"rotation_xyzw"`.
        field: &'static str,
    },
    /// The quaternion's norm is more than 1e-3 away from 1, so it is not a rotation (check the
    /// `[x, y, z, w]` order and that it was not truncated).
    #[error(
        "pose `rotation_xyzw` has norm {norm}, not 1 (within 1e-3): \
         give a unit quaternion in [x, y, z, w] order"
    )]
    NotUnitQuaternion {
        /// The quaternion's norm.
        norm: f64,
    },
}

/// A rigid transform `to_from_from`: maps coordinates in frame `From` to frame `To`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose<To: Frame, From: Frame> {
    iso: Isometry3<f64>,
    frames: PhantomData<(To, From)>,
}

impl<To: Frame, From: Frame> Pose<To, From> {
    /// The identity (both frames coincide).
    pub fn identity() -> Self {
        Self::from_isometry(Isometry3::identity())
    }

    /// Wraps an isometry that maps `From` coordinates to `To` coordinates.
    pub fn from_isometry(iso: Isometry3<f64>) -> Self {
        Self {
            iso,
            frames: PhantomData,
        }
    }

    /// From the position of `From`'s origin in `To` and the rotation `To ← From`.
    pub fn from_parts(translation: Vector3<f64>, rotation: UnitQuaternion<f64>) -> Self {
        Self::from_isometry(Isometry3::from_parts(
            Translation3::from(translation),
            rotation,
        ))
    }

    /// The same pose with its rotation renormalised (towards a fixed point of normalisation where
    /// one exists; normalisation can also alternate between two neighbouring values). Its norm is
    /// then 1 to rounding, so writing it as xyzw and reading it back with
    /// [`Pose::from_translation_xyzw`] gives it bit for bit.
    pub fn canonical(&self) -> Self {
        let mut q = self.rotation();
        for _ in 0..8 {
            let next = UnitQuaternion::new_normalize(q.into_inner());
            if next == q {
                break;
            }
            q = next;
        }
        Self::from_parts(self.translation(), q)
    }

    /// From a translation and a quaternion in ROS order `[x, y, z, w]`. A quaternion that is unit
    /// to rounding (norm within [`UNIT_TO_ROUNDING`] of 1) is taken bit for bit, so that a pose
    /// written as xyzw reads back identical (a replayed capture reproduces a live run exactly); one
    /// whose norm is within 1e-3 of 1 is normalised; otherwise [`PoseError::NotUnitQuaternion`]. Non-finite
    /// components give [`PoseError::NonFinite`] (translation checked first).
    pub fn from_translation_xyzw(
        translation: [f64; 3],
        rotation_xyzw: [f64; 4],
    ) -> Result<Self, PoseError> {
        if !translation.iter().all(|c| c.is_finite()) {
            return Err(PoseError::NonFinite {
                field: "translation",
            });
        }
        if !rotation_xyzw.iter().all(|c| c.is_finite()) {
            return Err(PoseError::NonFinite {
                field: "rotation_xyzw",
            });
        }
        let [x, y, z, w] = rotation_xyzw;
        let q = Quaternion::new(w, x, y, z);
        let norm = q.norm();
        if (norm - 1.0).abs() > UNIT_QUATERNION_TOLERANCE {
            return Err(PoseError::NotUnitQuaternion { norm });
        }
        let rotation = if (norm - 1.0).abs() <= UNIT_TO_ROUNDING {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::new_normalize(q)
        };
        Ok(Self::from_parts(Vector3::from(translation), rotation))
    }

    /// The translation `[x, y, z]` (metres): `From`'s origin in `To`.
    pub fn translation_array(&self) -> [f64; 3] {
        let t = &self.iso.translation.vector;
        [t.x, t.y, t.z]
    }

    /// The rotation as a quaternion in ROS order `[x, y, z, w]`.
    pub fn rotation_xyzw(&self) -> [f64; 4] {
        let q = &self.iso.rotation;
        [q.i, q.j, q.k, q.w]
    }

    /// The translation (metres): `From`'s origin in `To`.
    pub fn translation(&self) -> Vector3<f64> {
        self.iso.translation.vector
    }

    /// The rotation `To ← From`.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.iso.rotation
    }

    /// The underlying isometry.
    pub fn isometry(&self) -> &Isometry3<f64> {
        &self.iso
    }

    /// The inverse transform `from_from_to`.
    pub fn inverse(&self) -> Pose<From, To> {
        Pose::from_isometry(self.iso.inverse())
    }

    /// A point in `From` coordinates, expressed in `To`.
    pub fn transform_point(&self, p: &Point3<f64>) -> Point3<f64> {
        self.iso.transform_point(p)
    }

    /// A free vector (direction) in `From` coordinates, expressed in `To` (rotation only).
    pub fn transform_vector(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.iso.transform_vector(v)
    }

    /// The control law of thesis section 4.3: the pose a fraction `t` of the way to `target`.
    /// Position `(1 − t)·p0 + t·p1`, orientation [`slerp`] `q0 ⊗ (q0⁻¹ ⊗ q1)^t` (shorter arc).
    /// `t = 0` gives `self`, `t = 1` gives `target`; `t` outside `[0, 1]` extrapolates.
    pub fn interpolate(&self, target: &Self, t: f64) -> Self {
        let p = self.translation().lerp(&target.translation(), t);
        Self::from_parts(p, slerp(&self.rotation(), &target.rotation(), t))
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<Pose<B, C>> for Pose<A, B> {
    type Output = Pose<A, C>;

    /// `a_from_b * b_from_c = a_from_c`.
    fn mul(self, rhs: Pose<B, C>) -> Pose<A, C> {
        Pose::from_isometry(self.iso * rhs.iso)
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<&Pose<B, C>> for &Pose<A, B> {
    type Output = Pose<A, C>;

    /// `a_from_b * b_from_c = a_from_c`.
    fn mul(self, rhs: &Pose<B, C>) -> Pose<A, C> {
        Pose::from_isometry(self.iso * rhs.iso)
    }
}

/// Below this norm of `z × world z`, the optical axis counts as vertical in [`look_at`].
const LOOK_AT_VERTICAL: f64 = 1e-9;

/// The camera pose at `eye` whose optical axis points at `target`, with the image level.
///
/// Convention (the optical frame, x right, y down, z forward): optical z is the unit vector from
/// `eye` to `target`; optical x is horizontal, `z × world z` normalised, so that a camera looking
/// forward and down sees the world's up as image up (optical y, `z × x`, points downwards in the
/// world). When the axis is vertical (`|z × world z| < 1e-9`, looking straight down or up),
/// optical x is world y. `eye` must differ from `target` (otherwise the rotation is NaN).
///
/// ```
/// use dlo_core::pose::look_at;
/// use nalgebra::{Point3, Vector3};
///
/// let world_from_camera = look_at(Point3::new(0.0, 0.0, 1.0), Point3::new(1.0, 0.0, 0.0));
/// let forward = world_from_camera.transform_vector(&Vector3::z());
/// assert!((forward - Vector3::new(1.0, 0.0, -1.0).normalize()).norm() < 1e-12);
/// // image x is level: it points to the world's −y (the camera's right, looking along +x)
/// let right = world_from_camera.transform_vector(&Vector3::x());
/// assert!((right - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
/// ```
pub fn look_at(eye: Point3<f64>, target: Point3<f64>) -> Pose<World, CameraOptical> {
    let z = (target - eye).normalize();
    let mut x = z.cross(&Vector3::z());
    if x.norm() < LOOK_AT_VERTICAL {
        x = Vector3::y();
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    Pose::from_parts(eye.coords, UnitQuaternion::from_rotation_matrix(&rotation))
}

/// `q0 ⊗ (q0⁻¹ ⊗ q1)^t` (thesis section 4.3), along the shorter arc: when `q0 · q1 < 0`, `q1`
/// is replaced by `−q1` (the same rotation), so the path never turns more than 180°.
///
/// The power is taken in axis–angle form: the relative rotation `(cos(θ/2), sin(θ/2)·n)`
/// becomes `(cos(tθ/2), sin(tθ/2)·n)`; near the identity the axis is never formed (the
/// small-angle series of `sin(tθ/2)/sin(θ/2)` is used), so nearly equal inputs are stable.
/// `q1 = −q0` is the same rotation and gives the constant path `q0`.
pub fn slerp(q0: &UnitQuaternion<f64>, q1: &UnitQuaternion<f64>, t: f64) -> UnitQuaternion<f64> {
    let rel = (q0.inverse() * q1).into_inner();
    // q0⁻¹ ⊗ (−q1) = −(q0⁻¹ ⊗ q1), and w(q0⁻¹ ⊗ q1) = q0 · q1: flipping on w < 0 is the flip of q1.
    let rel = if rel.w < 0.0 { -rel } else { rel };
    let v = rel.imag();
    let sin_half = v.norm();
    let half = sin_half.atan2(rel.w); // θ/2 in [0, π/2]
    let t_half = t * half;
    let scale = if sin_half < SLERP_SMALL_ANGLE {
        // sin(t·h)/sin(h) = t·(1 + (1 − t²)·h²/6 + O(h⁴))
        t * (1.0 + (1.0 - t * t) * half * half / 6.0)
    } else {
        t_half.sin() / sin_half
    };
    let power = UnitQuaternion::new_normalize(Quaternion::from_parts(t_half.cos(), v * scale));
    q0 * power
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    fn close<A: Frame, B: Frame>(a: &Pose<A, B>, b: &Pose<A, B>, tol: f64) -> bool {
        (a.translation() - b.translation()).norm() < tol
            && a.rotation().angle_to(&b.rotation()) < tol
    }

    fn unit_quaternion() -> impl Strategy<Value = UnitQuaternion<f64>> {
        prop::array::uniform4(-1.0f64..1.0)
            .prop_filter("not too short", |c| {
                c.iter().map(|x| x * x).sum::<f64>() > 0.01
            })
            .prop_map(|[x, y, z, w]| UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)))
    }

    fn pose<A: Frame, B: Frame>() -> impl Strategy<Value = Pose<A, B>> {
        (prop::array::uniform3(-5.0f64..5.0), unit_quaternion())
            .prop_map(|(t, q)| Pose::from_parts(Vector3::from(t), q))
    }

    #[test]
    fn frame_names() {
        assert_eq!(World::NAME, "map");
        assert_eq!(CameraOptical::NAME, "camera_optical");
        assert_eq!(Palm::NAME, "hand_palm_link");
    }

    #[test]
    fn xyzw_is_ros_order() {
        let theta: f64 = 0.7;
        let xyzw = [0.0, 0.0, (theta / 2.0).sin(), (theta / 2.0).cos()];
        let p = Pose::<World, Palm>::from_translation_xyzw([1.0, 2.0, 3.0], xyzw).unwrap();
        let axis = p.rotation().axis().unwrap();
        assert!(
            (axis.into_inner() - Vector3::z()).norm() < 1e-12,
            "{axis:?}"
        );
        assert!((p.rotation().angle() - theta).abs() < 1e-12);
        let q = p.transform_point(&Point3::new(1.0, 0.0, 0.0));
        let expected = Point3::new(1.0 + theta.cos(), 2.0 + theta.sin(), 3.0);
        assert!((q - expected).norm() < 1e-12, "{q}");
        // vectors are only rotated
        let v = p.transform_vector(&Vector3::new(1.0, 0.0, 0.0));
        assert!((v - Vector3::new(theta.cos(), theta.sin(), 0.0)).norm() < 1e-12);
        assert_eq!(p.translation_array(), [1.0, 2.0, 3.0]);
        for (a, b) in p.rotation_xyzw().iter().zip(xyzw) {
            assert!((a - b).abs() < 1e-15);
        }
    }

    #[test]
    fn nearly_unit_quaternion_is_normalised() {
        let s = 1.0 + 9e-4;
        let p = Pose::<World, Palm>::from_translation_xyzw([0.0; 3], [0.0, 0.0, 0.0, s]).unwrap();
        assert_eq!(p.rotation_xyzw(), [0.0, 0.0, 0.0, 1.0]);
        let h = 0.5f64.sqrt() * (1.0 - 8e-4);
        let p = Pose::<World, Palm>::from_translation_xyzw([0.0; 3], [h, 0.0, 0.0, h]).unwrap();
        assert!((p.rotation().norm() - 1.0).abs() < 1e-15);
        assert!((p.rotation().angle() - FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn construction_errors() {
        type P = Pose<World, CameraOptical>;
        let id = [0.0, 0.0, 0.0, 1.0];
        assert_eq!(
            P::from_translation_xyzw([f64::NAN, 0.0, 0.0], id),
            Err(PoseError::NonFinite {
                field: "translation"
            })
        );
        assert_eq!(
            P::from_translation_xyzw([0.0; 3], [0.0, f64::INFINITY, 0.0, 1.0]),
            Err(PoseError::NonFinite {
                field: "rotation_xyzw"
            })
        );
        assert_eq!(
            P::from_translation_xyzw([0.0; 3], [0.0, 0.0, 0.0, 2.0]),
            Err(PoseError::NotUnitQuaternion { norm: 2.0 })
        );
        assert_eq!(
            P::from_translation_xyzw([0.0; 3], [0.0; 4]),
            Err(PoseError::NotUnitQuaternion { norm: 0.0 })
        );
        assert!(P::from_translation_xyzw([0.0; 3], [0.0, 0.0, 0.0, 1.0011]).is_err());
        let msg = PoseError::NotUnitQuaternion { norm: 2.0 }.to_string();
        assert!(msg.contains("[x, y, z, w]"), "{msg}");
    }

    #[test]
    #[allow(clippy::op_ref)] // the `&Pose * &Pose` impl is what is tested
    fn composition_known_answer() {
        // palm 1 m above the map origin, rotated 90° about z; camera 0.1 m along palm x
        let world_from_palm: Pose<World, Palm> = Pose::from_parts(
            Vector3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2),
        );
        let palm_from_camera: Pose<Palm, CameraOptical> =
            Pose::from_parts(Vector3::new(0.1, 0.0, 0.0), UnitQuaternion::identity());
        let world_from_camera = world_from_palm * palm_from_camera;
        // the camera origin sits 0.1 m along world y
        let o = world_from_camera.transform_point(&Point3::origin());
        assert!((o - Point3::new(0.0, 0.1, 1.0)).norm() < 1e-12, "{o}");
        assert_eq!(&world_from_palm * &palm_from_camera, world_from_camera);
        let back = world_from_camera.inverse().transform_point(&o);
        assert!(back.coords.norm() < 1e-12);
    }

    #[test]
    fn slerp_known_answers() {
        let id = UnitQuaternion::identity();
        let z90 = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let z45 = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_4);
        assert!(slerp(&id, &z90, 0.5).angle_to(&z45) < 1e-12);
        assert!(slerp(&id, &z90, 0.0).angle_to(&id) < 1e-12);
        assert!(slerp(&id, &z90, 1.0).angle_to(&z90) < 1e-12);
        // γ = 0.25 of a 90° turn about y (towards "pointing down") is 22.5°
        let q0 = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let down = q0 * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2);
        let step = q0.inverse() * slerp(&q0, &down, 0.25);
        assert!((step.angle() - PI / 8.0).abs() < 1e-12);
        assert!((step.axis().unwrap().into_inner() - Vector3::y()).norm() < 1e-9);
        // antipodal q1 = −q0 is the same rotation: the path stays at q0
        let neg = UnitQuaternion::new_unchecked(-q0.into_inner());
        for t in [0.0, 0.3, 0.5, 1.0] {
            assert!(slerp(&q0, &neg, t).angle_to(&q0) < 1e-12, "t = {t}");
        }
        // shorter arc: −(60° about x) is still 60°, so halfway is 30°, not 150°
        let x60 = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI / 3.0);
        let x60_neg = UnitQuaternion::new_unchecked(-x60.into_inner());
        let x30 = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), PI / 6.0);
        assert!(slerp(&id, &x60_neg, 0.5).angle_to(&x30) < 1e-12);
        // a half turn is well defined
        let y180 = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI);
        let y90 = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), FRAC_PI_2);
        assert!(slerp(&id, &y180, 0.5).angle_to(&y90) < 1e-12);
    }

    #[test]
    fn slerp_near_identity_is_stable() {
        let q0 = UnitQuaternion::from_euler_angles(1.0, 0.5, -2.0);
        for angle in [0.0, 1e-15, 1e-10, 1e-7] {
            let q1 = q0 * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), angle);
            let mid = slerp(&q0, &q1, 0.5);
            assert!(mid.coords.iter().all(|c| c.is_finite()));
            let rel = q0.inverse() * mid;
            assert!(
                (rel.angle() - angle / 2.0).abs() < 1e-14,
                "{angle}: {}",
                rel.angle()
            );
        }
    }

    #[test]
    fn interpolate_is_the_control_law() {
        let start: Pose<World, Palm> = Pose::from_parts(
            Vector3::new(0.0, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.4),
        );
        let target: Pose<World, Palm> = Pose::from_parts(
            Vector3::new(1.0, -2.0, 0.2),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), PI),
        );
        let next = start.interpolate(&target, 0.25);
        assert!((next.translation() - Vector3::new(0.25, -0.5, 0.8)).norm() < 1e-12);
        let expected = slerp(&start.rotation(), &target.rotation(), 0.25);
        assert!(next.rotation().angle_to(&expected) < 1e-15);
        assert!(close(&start.interpolate(&target, 0.0), &start, 1e-12));
        assert!(close(&start.interpolate(&target, 1.0), &target, 1e-12));
        // the rotation angle covered is a quarter of the total
        let total = start.rotation().angle_to(&target.rotation());
        let covered = start.rotation().angle_to(&next.rotation());
        assert!((covered - total / 4.0).abs() < 1e-12);
    }

    #[test]
    fn look_at_points_the_optical_axis_and_keeps_x_level() {
        let eye = Point3::new(0.0, 0.0, 1.0);
        let target = Point3::new(1.0, 0.5, 0.2);
        let pose = look_at(eye, target);
        assert_eq!(pose.translation(), eye.coords);
        let axis = |v: Vector3<f64>| pose.transform_vector(&v);
        assert!((axis(Vector3::z()) - (target - eye).normalize()).norm() < 1e-12);
        assert!(axis(Vector3::x()).z.abs() < 1e-12);
        // Image y points downwards in the world, and the frame is right-handed.
        assert!(axis(Vector3::y()).z < 0.0);
        assert!(
            (axis(Vector3::x()).cross(&axis(Vector3::y())) - axis(Vector3::z())).norm() < 1e-12
        );
        // The target is on the optical axis, in front of the camera.
        let seen = pose.inverse().transform_point(&target);
        assert!(seen.x.abs() < 1e-12 && seen.y.abs() < 1e-12);
        assert!((seen.z - (target - eye).norm()).abs() < 1e-12);
        // Straight down, optical x is world y (then optical y is world x).
        let down = look_at(Point3::new(0.3, 0.1, 1.0), Point3::new(0.3, 0.1, 0.0));
        assert!((down.transform_vector(&Vector3::x()) - Vector3::y()).norm() < 1e-12);
        assert!((down.transform_vector(&Vector3::y()) - Vector3::x()).norm() < 1e-12);
        assert!((down.transform_vector(&Vector3::z()) + Vector3::z()).norm() < 1e-12);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]

        #[test]
        fn slerp_matches_nalgebra(
            q0 in unit_quaternion(), q1 in unit_quaternion(), t in 0.0f64..1.0,
        ) {
            // nalgebra's slerp also takes the shorter arc; it declines (None) when the inputs
            // are nearly equal, which our near-identity branch covers separately.
            if let Some(reference) = q0.try_slerp(&q1, t, 1e-4) {
                let ours = slerp(&q0, &q1, t);
                prop_assert!(ours.angle_to(&reference) < 1e-9, "{}", ours.angle_to(&reference));
            }
        }

        #[test]
        fn slerp_endpoints_and_uniform_speed(
            q0 in unit_quaternion(), q1 in unit_quaternion(), t in 0.0f64..1.0,
        ) {
            prop_assert!(slerp(&q0, &q1, 0.0).angle_to(&q0) < 1e-9);
            prop_assert!(slerp(&q0, &q1, 1.0).angle_to(&q1) < 1e-9);
            let total = q0.angle_to(&q1); // in [0, π]: the shorter arc
            let q = slerp(&q0, &q1, t);
            prop_assert!((q0.angle_to(&q) - t * total).abs() < 1e-9);
            prop_assert!((q.angle_to(&q1) - (1.0 - t) * total).abs() < 1e-9);
        }

        #[test]
        fn xyzw_round_trip(q in unit_quaternion(), t in prop::array::uniform3(-9.0f64..9.0)) {
            let xyzw = [q.i, q.j, q.k, q.w];
            let p = Pose::<World, Palm>::from_translation_xyzw(t, xyzw).unwrap();
            prop_assert_eq!(p.translation_array(), t);
            for (a, b) in p.rotation_xyzw().iter().zip(xyzw) {
                prop_assert!((a - b).abs() < 1e-15);
            }
        }

        #[test]
        fn composition_is_associative_and_matches_point_chaining(
            a in pose::<World, Palm>(),
            b in pose::<Palm, CameraOptical>(),
            c in pose::<CameraOptical, World>(),
            p in prop::array::uniform3(-3.0f64..3.0),
        ) {
            let left = (a * b) * c;
            let right = a * (b * c);
            prop_assert!(close(&left, &right, 1e-9));
            let p = Point3::from(p);
            let chained = a.transform_point(&b.transform_point(&c.transform_point(&p)));
            prop_assert!((left.transform_point(&p) - chained).norm() < 1e-9);
        }

        #[test]
        fn inverse_undoes(a in pose::<World, CameraOptical>(), p in prop::array::uniform3(-3.0f64..3.0)) {
            let p = Point3::from(p);
            prop_assert!(close(&(a * a.inverse()), &Pose::identity(), 1e-9));
            prop_assert!(close(&(a.inverse() * a), &Pose::identity(), 1e-9));
            prop_assert!((a.inverse().transform_point(&a.transform_point(&p)) - p).norm() < 1e-9);
            prop_assert!(close(&a.inverse().inverse(), &a, 1e-12));
        }
    }

    #[test]
    fn a_canonical_pose_reads_back_bit_for_bit() {
        // Normalisation does not always reach a fixed point (it can alternate between two
        // neighbours), so reading back must not renormalise what is unit to rounding.
        let mut renormalised = 0;
        for i in 0..2000 {
            let a = i as f64 * 0.0137;
            let q =
                UnitQuaternion::from_euler_angles(a.sin() * 3.0, a * 0.7, (a * 1.3).cos() * 2.0);
            let pose: Pose<World, CameraOptical> =
                Pose::from_parts(Vector3::new(a, -a, 0.5 * a), q).canonical();
            let xyzw = pose.rotation_xyzw();
            let back =
                Pose::<World, CameraOptical>::from_translation_xyzw(pose.translation_array(), xyzw)
                    .unwrap();
            assert_eq!(back, pose, "rotation {i}");
            let [x, y, z, w] = xyzw;
            let again = UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z));
            renormalised += usize::from(again != pose.rotation());
        }
        // The case this guards against occurs among these rotations.
        assert!(renormalised > 0);
    }
}
