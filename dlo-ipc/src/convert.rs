//! Exact conversions between the math types of `dlo-core` and the payloads of `shm-schema`.
//!
//! "Exact" is the point: a pose, camera or spline that travels through shared memory comes out
//! bit for bit as it went in (no renormalisation of quaternions, no float formatting), so the
//! process graph computes exactly what the in-process episode runner computes. Values written
//! by another process are checked on the way in; errors name the field.

use dlo_core::bspline::BSpline;
use dlo_core::camera::{Camera, Distortion};
use dlo_core::grasp::Grasp;
use dlo_core::grid::{Grid, Mask};
use dlo_core::pose::{Frame, Pose};
use nalgebra::{Point3, Quaternion, UnitQuaternion, Vector3};
use shm_schema::{CameraIntrinsics, GraspState, Pose7, SchemaError, SplineState};

/// How far from 1 a quaternion's norm may be before it is refused.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-6;

/// A payload field that cannot be converted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// NaN or infinity.
    #[error("`{field}` is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A rotation that is not a unit quaternion.
    #[error("`{field}` is not a unit quaternion (norm {norm})")]
    NotUnit {
        /// The field.
        field: &'static str,
        /// Its norm.
        norm: f64,
    },
    /// Anything else, with the reason.
    #[error("`{field}`: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The payload does not fit the schema.
    #[error(transparent)]
    Schema(#[from] SchemaError),
}

/// The pose as a payload (translation and `[x, y, z, w]`, unchanged).
pub fn pose_to_wire<A: Frame, B: Frame>(pose: &Pose<A, B>) -> Pose7 {
    Pose7 {
        translation: pose.translation_array(),
        rotation_xyzw: pose.rotation_xyzw(),
    }
}

/// The pose of a payload, bit for bit. Refuses non-finite values and quaternions whose norm is
/// more than [`QUATERNION_NORM_TOLERANCE`] from 1 (never renormalises: that would change bits).
pub fn pose_from_wire<A: Frame, B: Frame>(
    pose: &Pose7,
    field: &'static str,
) -> Result<Pose<A, B>, ConvertError> {
    if !pose.is_finite() {
        return Err(ConvertError::NonFinite { field });
    }
    let [x, y, z, w] = pose.rotation_xyzw;
    let q = Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(ConvertError::NotUnit { field, norm });
    }
    Ok(Pose::from_parts(
        Vector3::from(pose.translation),
        UnitQuaternion::new_unchecked(q),
    ))
}

/// The camera as a payload.
pub fn camera_to_wire(camera: &Camera) -> CameraIntrinsics {
    let d = camera.distortion();
    CameraIntrinsics {
        width: camera.width() as u32,
        height: camera.height() as u32,
        fx: camera.fx(),
        fy: camera.fy(),
        cx: camera.cx(),
        cy: camera.cy(),
        distortion: [d.k1, d.k2, d.p1, d.p2, d.k3],
    }
}

/// The camera of a payload, validated.
pub fn camera_from_wire(camera: &CameraIntrinsics) -> Result<Camera, ConvertError> {
    Camera::new(
        camera.width as usize,
        camera.height as usize,
        camera.fx,
        camera.fy,
        camera.cx,
        camera.cy,
        Distortion::from_array(camera.distortion),
    )
    .map_err(|e| ConvertError::Invalid {
        field: "camera",
        reason: e.to_string(),
    })
}

/// The spline as a payload (status `Initialised`; the caller sets status, ids, cost, grasp).
pub fn spline_to_state(spline: &BSpline) -> Result<SplineState, ConvertError> {
    let control: Vec<[f64; 3]> = spline
        .control_points()
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect();
    Ok(SplineState::from_parts(spline.knots(), &control)?)
}

/// The spline of a payload, validated: finite control points and knots, a valid clamped cubic.
pub fn spline_from_state(state: &SplineState) -> Result<BSpline, ConvertError> {
    let control = state.control_points();
    if !control.iter().flatten().all(|v| v.is_finite()) {
        return Err(ConvertError::NonFinite {
            field: "SplineState::control_points",
        });
    }
    if !state.knots().iter().all(|v| v.is_finite()) {
        return Err(ConvertError::NonFinite {
            field: "SplineState::knots",
        });
    }
    BSpline::new(
        state.knots().to_vec(),
        control
            .iter()
            .map(|p| Point3::new(p[0], p[1], p[2]))
            .collect(),
    )
    .map_err(|e| ConvertError::Invalid {
        field: "SplineState",
        reason: e.to_string(),
    })
}

/// The grasp as a payload, with the control law's hover target.
pub fn grasp_to_wire<A: Frame, B: Frame>(grasp: &Grasp, hover: &Pose<A, B>) -> GraspState {
    GraspState::new(
        [grasp.position.x, grasp.position.y, grasp.position.z],
        grasp.yaw_rad,
        pose_to_wire(&grasp.world_from_palm),
        pose_to_wire(hover),
    )
}

/// The mask of a payload (non-zero = DLO).
pub fn mask_from_bytes(width: usize, height: usize, bytes: &[u8]) -> Result<Mask, ConvertError> {
    if bytes.len() != width * height {
        return Err(ConvertError::Invalid {
            field: "mask",
            reason: format!("{} bytes for {width} x {height}", bytes.len()),
        });
    }
    Grid::from_vec(width, height, bytes.iter().map(|b| *b != 0).collect()).ok_or(
        ConvertError::Invalid {
            field: "mask",
            reason: "empty".into(),
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlo_core::pose::{CameraOptical, World};

    #[test]
    fn poses_cross_bit_for_bit() {
        // A quaternion that renormalisation would change in its last bits.
        let q = UnitQuaternion::new_unchecked(Quaternion::new(0.6, 0.0, 0.8000000000000002, 1e-17));
        let pose: Pose<World, CameraOptical> = Pose::from_parts(Vector3::new(0.1, -0.2, 0.3), q);
        let back: Pose<World, CameraOptical> = pose_from_wire(&pose_to_wire(&pose), "p").unwrap();
        assert_eq!(back, pose);
    }

    #[test]
    fn bad_poses_name_the_field() {
        let mut p = Pose7::IDENTITY;
        p.translation[0] = f64::NAN;
        let e = pose_from_wire::<World, CameraOptical>(&p, "FrameHeader::world_from_camera");
        assert_eq!(
            e.unwrap_err().to_string(),
            "`FrameHeader::world_from_camera` is not finite"
        );
        let mut p = Pose7::IDENTITY;
        p.rotation_xyzw = [0.0, 0.0, 0.0, 2.0];
        let e = pose_from_wire::<World, CameraOptical>(&p, "x").unwrap_err();
        assert!(
            matches!(e, ConvertError::NotUnit { norm, .. } if norm == 2.0),
            "{e}"
        );
    }

    #[test]
    fn splines_and_cameras_round_trip() {
        let ctrl: Vec<Point3<f64>> = (0..8)
            .map(|i| Point3::new(i as f64 * 0.1, 0.3 / (1.0 + i as f64), 0.45))
            .collect();
        let s = BSpline::clamped_uniform(ctrl).unwrap();
        let back = spline_from_state(&spline_to_state(&s).unwrap()).unwrap();
        assert_eq!(back, s);
        let mut state = spline_to_state(&s).unwrap();
        state.control_points[3][1] = f64::INFINITY;
        assert!(spline_from_state(&state)
            .unwrap_err()
            .to_string()
            .contains("control_points"));
        let camera = Camera::new(
            640,
            480,
            525.0,
            526.0,
            319.5,
            239.5,
            Distortion::from_array([0.1, -0.2, 0.0, 0.001, 0.0]),
        )
        .unwrap();
        assert_eq!(camera_from_wire(&camera_to_wire(&camera)).unwrap(), camera);
    }

    #[test]
    fn masks_read_non_zero_as_dlo() {
        let mask = Grid::from_vec(3, 2, vec![true, false, false, true, true, false]).unwrap();
        let bytes = [255u8, 0, 0, 7, 1, 0];
        assert_eq!(mask_from_bytes(3, 2, &bytes).unwrap(), mask);
        assert!(mask_from_bytes(3, 3, &bytes).is_err());
    }
}
