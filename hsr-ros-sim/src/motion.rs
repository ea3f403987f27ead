//! The palm over time: where it truly is and where the robot believes it is at any instant,
//! while it rests and along a move.
//!
//! The simulator's robot model ([`hsr_sim::robot::SimRobot`]) decides a move at once (the true
//! end pose, the drift, the next reported pose); this module spreads it over the time the arm
//! takes. A move follows a minimum-jerk profile (position, velocity and acceleration continuous,
//! at rest at both ends), [`Pose::interpolate`] (translation linear, rotation slerp) along the
//! profile, both the true and the believed pose with the same profile. Its duration is the
//! distance over the mean speed, at least [`MIN_MOVE_NS`] (the HSR's controller never jumps).

use dlo_core::pose::{Palm, Pose, World};

/// The shortest move (ns): even a pure rotation takes the arm this long.
pub const MIN_MOVE_NS: u64 = 300_000_000;

/// The minimum-jerk profile `s(τ) = 10τ³ − 15τ⁴ + 6τ⁵` on `[0, 1]` (clamped outside).
pub fn min_jerk(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

/// The palm: a true and a believed pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Palms {
    /// Where the palm is.
    pub truth: Pose<World, Palm>,
    /// Where the robot believes it is (what it publishes on TF).
    pub believed: Pose<World, Palm>,
}

/// A move in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    from: Palms,
    to: Palms,
    start_ns: u64,
    duration_ns: u64,
}

/// The palm over time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    rest: Palms,
    motion: Option<Move>,
    /// The mean speed of a move (m/s).
    speed_m_s: f64,
}

impl Kinematics {
    /// At rest at `palms`; moves at `speed_m_s` on average.
    pub fn new(palms: Palms, speed_m_s: f64) -> Self {
        Kinematics {
            rest: palms,
            motion: None,
            speed_m_s,
        }
    }

    /// The palm at `now_ns`.
    pub fn at(&self, now_ns: u64) -> Palms {
        let Some(m) = self.motion else {
            return self.rest;
        };
        let tau = now_ns.saturating_sub(m.start_ns) as f64 / m.duration_ns as f64;
        let s = min_jerk(tau);
        Palms {
            truth: m.from.truth.interpolate(&m.to.truth, s),
            believed: m.from.believed.interpolate(&m.to.believed, s),
        }
    }

    /// Starts a move from where the palm is at `now_ns` to `to`; returns when it ends (ns).
    /// A move still in progress is abandoned where it is.
    pub fn start(&mut self, to: Palms, now_ns: u64) -> u64 {
        let from = self.at(now_ns);
        let distance = (to.truth.translation() - from.truth.translation()).norm();
        let duration_ns = ((distance / self.speed_m_s * 1e9).round() as u64).max(MIN_MOVE_NS);
        self.motion = Some(Move {
            from,
            to,
            start_ns: now_ns,
            duration_ns,
        });
        now_ns + duration_ns
    }

    /// When the move in progress ends, if one is.
    pub fn end_ns(&self) -> Option<u64> {
        self.motion.map(|m| m.start_ns + m.duration_ns)
    }

    /// Ends the move in progress at its target (call at or after [`Kinematics::end_ns`]).
    pub fn arrive(&mut self) {
        if let Some(m) = self.motion.take() {
            self.rest = m.to;
        }
    }

    /// Stops where the palm is at `now_ns` (a run-stop): the move is abandoned.
    pub fn halt(&mut self, now_ns: u64) {
        self.rest = self.at(now_ns);
        self.motion = None;
    }

    /// Whether a move is in progress.
    pub fn moving(&self) -> bool {
        self.motion.is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    fn palm(x: f64, yaw: f64) -> Pose<World, Palm> {
        Pose::from_parts(
            Vector3::new(x, 0.0, 0.9),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    }

    fn palms(x: f64, yaw: f64, believed_dx: f64) -> Palms {
        Palms {
            truth: palm(x, yaw),
            believed: palm(x + believed_dx, yaw),
        }
    }

    #[test]
    fn the_profile_rests_at_both_ends_and_is_symmetric() {
        assert_eq!((min_jerk(0.0), min_jerk(1.0)), (0.0, 1.0));
        assert_eq!((min_jerk(-1.0), min_jerk(2.0)), (0.0, 1.0));
        assert!((min_jerk(0.5) - 0.5).abs() < 1e-15);
        for tau in [0.1, 0.25, 0.4] {
            assert!((min_jerk(tau) + min_jerk(1.0 - tau) - 1.0).abs() < 1e-12);
        }
        // Velocity zero at the ends: the first difference shrinks as h³.
        let h = 1e-3;
        assert!(min_jerk(h) < 20.0 * h * h * h);
        assert!(1.0 - min_jerk(1.0 - h) < 20.0 * h * h * h);
    }

    #[test]
    fn a_move_takes_distance_over_speed_and_passes_through_the_middle() {
        let mut k = Kinematics::new(palms(0.2, 0.0, 0.01), 0.25);
        assert!(!k.moving());
        let end = k.start(palms(0.7, 1.0, -0.01), 1_000);
        assert_eq!(end, 1_000 + 2_000_000_000, "0.5 m at 0.25 m/s");
        assert_eq!(k.end_ns(), Some(end));
        let mid = k.at(1_000 + 1_000_000_000);
        assert!((mid.truth.translation().x - 0.45).abs() < 1e-9);
        assert!((mid.truth.rotation().euler_angles().2 - 0.5).abs() < 1e-9);
        assert!((mid.believed.translation().x - 0.45).abs() < 1e-9);
        // Before the end the target is not reached; after arriving it is exactly.
        assert!(k.at(end - 10_000_000).truth.translation().x < 0.7);
        k.arrive();
        assert!(!k.moving());
        assert_eq!(k.at(end + 5), palms(0.7, 1.0, -0.01));
    }

    #[test]
    fn a_short_move_takes_the_minimum_and_a_halt_stays_where_it_is() {
        let mut k = Kinematics::new(palms(0.2, 0.0, 0.0), 0.25);
        assert_eq!(k.start(palms(0.2, 0.3, 0.0), 0), MIN_MOVE_NS);
        let mut k = Kinematics::new(palms(0.2, 0.0, 0.0), 0.25);
        k.start(palms(0.7, 0.0, 0.0), 0);
        let at = k.at(1_000_000_000);
        k.halt(1_000_000_000);
        assert!(!k.moving());
        assert_eq!(k.at(5_000_000_000), at);
        // A new move starts from where a previous one was abandoned.
        let mut k = Kinematics::new(palms(0.2, 0.0, 0.0), 0.25);
        k.start(palms(0.7, 0.0, 0.0), 0);
        let from = k.at(1_000_000_000);
        k.start(palms(0.2, 0.0, 0.0), 1_000_000_000);
        assert_eq!(k.at(1_000_000_000), from);
    }
}
