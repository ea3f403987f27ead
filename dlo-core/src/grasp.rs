//! Grasp point, hover pose, wrist yaw and the look-and-move control law (thesis 4.2, 4.3, 4.5, 5.1).
//!
//! The palm (`hand_palm_link`) points down at the hover pose: its z axis is the world's −z, its x
//! axis the world's x (a rotation of π about x). The fingertips sit `fingertip_offset_m` along the
//! palm z axis, so the palm is commanded that far *above* the grasp point. The wrist yaw
//! `ϑ = atan2(y', x')` of the spline tangent is applied as `q̃ = q_ϑ ⊗ q₁` (thesis 4.5), which
//! turns the palm x axis onto the horizontal tangent; the fingers close across it (palm y).

use nalgebra::{Point3, UnitQuaternion, Vector3};

use crate::bspline::BSpline;
use crate::config::{GraspConfig, GraspPoint};
use crate::pose::{Palm, Pose, World};

/// A planned grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct Grasp {
    /// Spline parameter of the grasp point.
    pub u: f64,
    /// The grasp point on the DLO centreline (m).
    pub position: Point3<f64>,
    /// Wrist yaw ϑ (rad) from the horizontal tangent.
    pub yaw_rad: f64,
    /// The commanded palm pose.
    pub world_from_palm: Pose<World, Palm>,
}

/// The palm orientation pointing straight down, before the wrist yaw (q₁ of thesis 4.3).
pub fn downward_orientation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
}

/// Parameter of the grasp point chosen by `point`.
pub fn grasp_parameter(spline: &BSpline, point: GraspPoint) -> f64 {
    match point {
        GraspPoint::ParameterMidpoint => spline.parameter_midpoint(),
        GraspPoint::ArcLengthMidpoint => spline.arc_length_midpoint(),
    }
}

/// The hover pose above the grasp point (no wrist yaw): the control law's target (thesis 4.3).
pub fn hover_pose(spline: &BSpline, config: &GraspConfig) -> Pose<World, Palm> {
    let p = spline.point(grasp_parameter(spline, config.point));
    Pose::from_parts(
        p.coords + Vector3::new(0.0, 0.0, config.fingertip_offset_m),
        downward_orientation(),
    )
}

/// The final grasp (thesis 4.5): hover pose with the wrist yaw from the tangent.
pub fn plan_grasp(spline: &BSpline, config: &GraspConfig) -> Grasp {
    let u = grasp_parameter(spline, config.point);
    let position = spline.point(u);
    let tangent = spline.derivative1(u);
    let yaw_rad = tangent.y.atan2(tangent.x);
    let q_yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
    let world_from_palm = Pose::from_parts(
        position.coords
            + Vector3::new(
                0.0,
                0.0,
                config.fingertip_offset_m - config.tip_below_centre_m,
            ),
        q_yaw * downward_orientation(),
    );
    Grasp {
        u,
        position,
        yaw_rad,
        world_from_palm,
    }
}

/// One step of the control law (thesis 4.3): position lerp and orientation slerp by `gamma`.
pub fn control_step(
    current: &Pose<World, Palm>,
    target: &Pose<World, Palm>,
    gamma: f64,
) -> Pose<World, Palm> {
    current.interpolate(target, gamma)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn straight(dir: Vector3<f64>) -> BSpline {
        let ctrl = (0..6)
            .map(|i| Point3::from(Vector3::new(0.5, 0.1, 0.46) + dir * (i as f64 * 0.1)))
            .collect();
        BSpline::clamped_uniform(ctrl).unwrap()
    }

    #[test]
    fn palm_points_down_and_fingers_straddle_the_tangent() {
        let dir = Vector3::new(1.0, 1.0, 0.0).normalize();
        let s = straight(dir);
        let g = plan_grasp(
            &s,
            &GraspConfig {
                point: GraspPoint::ArcLengthMidpoint,
                fingertip_offset_m: 0.083,
                tip_below_centre_m: 0.0,
                descent: None,
            },
        );
        assert_relative_eq!(g.yaw_rad, std::f64::consts::FRAC_PI_4, epsilon = 1e-9);
        let r = g.world_from_palm.rotation();
        assert_relative_eq!(r * Vector3::z(), -Vector3::z(), epsilon = 1e-12);
        // Palm x along the tangent, so the fingers (closing along palm y) straddle the DLO.
        assert_relative_eq!(r * Vector3::x(), dir, epsilon = 1e-12);
        // Midpoint of a 0.5 m straight spline; the palm 83 mm above it.
        let mid = Vector3::new(0.5, 0.1, 0.46) + dir * 0.25;
        assert_relative_eq!(g.position.coords, mid, epsilon = 1e-9);
        assert_relative_eq!(
            g.world_from_palm.translation(),
            mid + Vector3::new(0.0, 0.0, 0.083),
            epsilon = 1e-9
        );
        // The fingertips, 83 mm along palm z, are at the grasp point.
        let tips = g
            .world_from_palm
            .transform_point(&Point3::new(0.0, 0.0, 0.083));
        assert_relative_eq!(tips.coords, mid, epsilon = 1e-9);
        // Aiming 2.5 mm low lowers the palm and the fingertips by that much, nothing else.
        let low = plan_grasp(
            &s,
            &GraspConfig {
                point: GraspPoint::ArcLengthMidpoint,
                fingertip_offset_m: 0.083,
                tip_below_centre_m: 0.0025,
                descent: None,
            },
        );
        let tips_low = low
            .world_from_palm
            .transform_point(&Point3::new(0.0, 0.0, 0.083));
        assert_relative_eq!(
            tips_low.coords,
            mid - Vector3::new(0.0, 0.0, 0.0025),
            epsilon = 1e-9
        );
        assert_eq!(low.position, g.position);
        assert_eq!(low.world_from_palm.rotation(), g.world_from_palm.rotation());
    }

    #[test]
    fn control_law_moves_a_quarter_of_the_way() {
        let start = Pose::<World, Palm>::from_parts(
            Vector3::new(0.2, 0.0, 1.0),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 1.0),
        );
        let target = Pose::from_parts(Vector3::new(0.6, 0.2, 0.6), downward_orientation());
        let next = control_step(&start, &target, 0.25);
        assert_relative_eq!(
            next.translation(),
            Vector3::new(0.3, 0.05, 0.9),
            epsilon = 1e-12
        );
        let full = start.rotation().angle_to(&target.rotation());
        assert_relative_eq!(
            start.rotation().angle_to(&next.rotation()),
            0.25 * full,
            epsilon = 1e-9
        );
    }
}
