//! The time skew between an image and its pose: the arm still settles when the image is taken,
//! and the pose is looked up at the image's stamp, which is later than its exposure.
//!
//! # Model
//! The whole-body controller's action reports success when the trajectory has run out, with the
//! palm still a fraction `residual` of the last move short of the goal (tracking lag); from then
//! on the remainder decays exponentially with the time constant `settle_tau_s`:
//!
//! `r(t) = residual · e^(−t/τ)` of the move (start → goal), `t` from the action's result.
//!
//! The image is exposed `capture_delay_s` after the result; its stamp (`ros::Time::now()` when
//! the driver dequeues the frame) is `stamp_latency_s` later, and the TF lookup at that stamp
//! gives the joints' pose then. So the image shows the palm at `r(t_c)` and the pose it is
//! paired with is the one at `r(t_c + δ)`: both lie on the last move's path, the reported one
//! closer to its end. The error is `r(t_c) − r(t_c + δ) = residual · e^(−t_c/τ) (1 − e^(−δ/τ))`
//! of the move, zero for a robot at rest long enough (`t_c ≫ τ`) or a camera stamped at
//! exposure (`δ = 0`). The grasp is closed after the arm has settled (`r = 0`).
//!
//! The numbers are in [`crate::robot::RobotSpec::hsr`] with their sources.

use dlo_core::pose::{Palm, Pose, World};

/// The settling and stamping of a view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SkewSpec {
    /// Fraction of the last move still to go when the action reports success.
    pub residual: f64,
    /// Time constant of the settling, s.
    pub settle_tau_s: f64,
    /// Time from the action's result to the image's exposure, s.
    pub capture_delay_s: f64,
    /// Time from the exposure to the image's stamp (the pose's lookup time), s.
    pub stamp_latency_s: f64,
}

impl SkewSpec {
    /// No skew: the image and its pose are at the settled palm.
    pub fn off() -> Self {
        Self {
            residual: 0.0,
            settle_tau_s: 0.15,
            capture_delay_s: 0.0,
            stamp_latency_s: 0.0,
        }
    }

    /// The fraction of the move still to go `t_s` after the action's result.
    pub fn remaining(&self, t_s: f64) -> f64 {
        if self.residual == 0.0 {
            return 0.0;
        }
        if self.settle_tau_s <= 0.0 {
            return if t_s <= 0.0 { self.residual } else { 0.0 };
        }
        self.residual * (-t_s.max(0.0) / self.settle_tau_s).exp()
    }

    /// Where the palm is at the image's exposure and at its stamp, for a move from `from` to the
    /// settled `to`: `(exposure, stamp)`.
    pub fn view_palms(
        &self,
        from: &Pose<World, Palm>,
        to: &Pose<World, Palm>,
    ) -> (Pose<World, Palm>, Pose<World, Palm>) {
        let at = |t: f64| {
            let r = self.remaining(t);
            if r == 0.0 {
                *to
            } else {
                to.interpolate(from, r)
            }
        };
        (
            at(self.capture_delay_s),
            at(self.capture_delay_s + self.stamp_latency_s),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlo_core::grasp::downward_orientation;
    use nalgebra::Vector3;

    fn palm(x: f64, y: f64, z: f64) -> Pose<World, Palm> {
        Pose::from_parts(Vector3::new(x, y, z), downward_orientation())
    }

    fn spec() -> SkewSpec {
        SkewSpec {
            residual: 0.02,
            settle_tau_s: 0.15,
            capture_delay_s: 0.017,
            stamp_latency_s: 0.05,
        }
    }

    #[test]
    fn the_skew_is_the_settling_between_exposure_and_stamp() {
        let (from, to) = (palm(0.4, 0.0, 0.8), palm(0.5, 0.0, 0.8));
        let s = spec();
        let (exposure, stamp) = s.view_palms(&from, &to);
        let along = |p: &Pose<World, Palm>| 0.5 - p.translation().x;
        // Known answer: r(t_c) and r(t_c + δ) of the 0.1 m move.
        let r = |t: f64| 0.02 * (-t / 0.15f64).exp() * 0.1;
        assert!((along(&exposure) - r(0.017)).abs() < 1e-12);
        assert!((along(&stamp) - r(0.067)).abs() < 1e-12);
        // The stamped pose is closer to the goal than the exposed one, on the same path.
        assert!(along(&stamp) < along(&exposure));
        assert!(stamp.translation().y.abs() < 1e-15 && exposure.translation().y.abs() < 1e-15);
    }

    #[test]
    fn a_robot_at_rest_long_enough_has_no_skew() {
        let (from, to) = (palm(0.4, 0.1, 0.8), palm(0.5, 0.0, 0.7));
        let rested = SkewSpec {
            capture_delay_s: 5.0,
            ..spec()
        };
        let (exposure, stamp) = rested.view_palms(&from, &to);
        assert!((exposure.translation() - to.translation()).norm() < 1e-15);
        assert!((stamp.translation() - exposure.translation()).norm() < 1e-15);
        // A camera stamped at exposure pairs the image with its own pose.
        let (exposure, stamp) = SkewSpec {
            stamp_latency_s: 0.0,
            ..spec()
        }
        .view_palms(&from, &to);
        assert_eq!(exposure, stamp);
        // Off: the settled pose, bit for bit.
        assert_eq!(SkewSpec::off().view_palms(&from, &to), (to, to));
    }
}
