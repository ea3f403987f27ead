//! Poses and camera intrinsics as plain arrays, in the conventions of docs/formats.md: SI units,
//! poses named `a_from_b` (`p_a = a_from_b * p_b`), quaternions `[x, y, z, w]`, intrinsics as in
//! ROS `camera_info` (plumb_bob distortion `[k1, k2, p1, p2, k3]`).

use iceoryx2::prelude::ZeroCopySend;

/// A rigid transform: translation in metres and a unit quaternion `[x, y, z, w]`.
///
/// The frames are in the field name that holds it (`world_from_camera`, `world_from_palm`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/Pose7/v2")]
pub struct Pose7 {
    /// Translation in metres.
    pub translation: [f64; 3],
    /// Rotation as a unit quaternion, `[x, y, z, w]` (ROS order).
    pub rotation_xyzw: [f64; 4],
}

impl Pose7 {
    /// The identity transform.
    pub const IDENTITY: Pose7 = Pose7 {
        translation: [0.0; 3],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
    };

    /// Whether all seven numbers are finite (no NaN, no infinity). A consumer must check this
    /// before using a pose from another process.
    pub fn is_finite(&self) -> bool {
        self.translation
            .iter()
            .chain(self.rotation_xyzw.iter())
            .all(|v| v.is_finite())
    }
}

impl Default for Pose7 {
    fn default() -> Self {
        Pose7::IDENTITY
    }
}

/// Pinhole intrinsics with plumb_bob distortion, as in ROS `camera_info`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp/CameraIntrinsics/v2")]
pub struct CameraIntrinsics {
    /// Image width in pixels the intrinsics refer to.
    pub width: u32,
    /// Image height in pixels the intrinsics refer to.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// `[k1, k2, p1, p2, k3]`; all zeros means rectified.
    pub distortion: [f64; 5],
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_is_finite() {
        assert!(Pose7::IDENTITY.is_finite());
        let mut p = Pose7::IDENTITY;
        p.translation[1] = f64::NAN;
        assert!(!p.is_finite());
        let mut p = Pose7::IDENTITY;
        p.rotation_xyzw[3] = f64::INFINITY;
        assert!(!p.is_finite());
        assert_eq!(Pose7::default(), Pose7::IDENTITY);
    }
}
