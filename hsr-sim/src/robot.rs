//! The simulated HSR standing in for the robot: the gripper goes to each commanded
//! `hand_palm_link` pose within the reach limits, and the poses it reports carry the error of a
//! mobile manipulator.
//!
//! # Pose errors
//! - **Odometry drift.** The HSR reaches with its whole body, so the base rolls while the arm
//!   moves, and its wheel odometry drifts. The drift is a planar rigid transform (x, y, yaw about
//!   the base, the `map` origin) between where the robot believes it is and where it is; each move
//!   adds a random increment whose standard deviation grows with the distance the palm travelled
//!   (`drift_translation_per_m` · distance per axis, `drift_yaw_per_m` · distance). Commands are
//!   given and poses reported in the robot's belief: the palm truly goes to `drift⁻¹ · command`.
//! - **Arm error.** Each reported pose also has a small independent error (joint encoders and
//!   kinematic calibration): `arm_sigma_m` per axis, `arm_sigma_rad` per axis.
//!
//! [`RobotSpec::hsr`] uses 1 % of the travelled distance and 0.5°/m for the drift, and 1 mm / 0.1°
//! for the arm; [`RobotSpec::exact`] reports the true poses.
//!
//! # Reach
//! The palm must stay inside a box in front of the base ([`RobotSpec::reach_min`] to
//! [`RobotSpec::reach_max`], `map` frame): a command outside it is refused and the robot does not
//! move.

use dlo_core::pose::{Palm, Pose, World};

use crate::perception::gaussian;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The robot's error and reach model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotSpec {
    /// Standard deviation of the odometry drift per axis (x, y) per metre of palm travel.
    pub drift_translation_per_m: f64,
    /// Standard deviation of the yaw drift (rad) per metre of palm travel.
    pub drift_yaw_per_m: f64,
    /// Standard deviation of the reported palm position per axis (m).
    pub arm_sigma_m: f64,
    /// Standard deviation of the reported palm orientation per axis (rad).
    pub arm_sigma_rad: f64,
    /// Lower corner of the palm's reach (m, `map`).
    pub reach_min: Point3<f64>,
    /// Upper corner of the palm's reach (m, `map`).
    pub reach_max: Point3<f64>,
}

impl RobotSpec {
    /// The HSR as modelled here (see the module docs).
    pub fn hsr() -> Self {
        Self {
            drift_translation_per_m: 0.01,
            drift_yaw_per_m: 0.5f64.to_radians(),
            arm_sigma_m: 0.001,
            arm_sigma_rad: 0.1f64.to_radians(),
            ..Self::exact()
        }
    }

    /// Exact pose reports (no drift, no arm error), the same reach.
    pub fn exact() -> Self {
        Self {
            drift_translation_per_m: 0.0,
            drift_yaw_per_m: 0.0,
            arm_sigma_m: 0.0,
            arm_sigma_rad: 0.0,
            reach_min: Point3::new(0.0, -0.6, 0.3),
            reach_max: Point3::new(1.1, 0.6, 1.35),
        }
    }

    /// Parses `hsr` or `exact`, optionally followed by overrides, e.g.
    /// `hsr,drift_per_m=0.02,yaw_deg_per_m=1,arm_mm=0,arm_deg=0` (and `reach_z_max=` in m, the
    /// top of the reach box).
    pub fn parse(arg: &str) -> Result<RobotSpec, String> {
        let mut parts = arg.split(',');
        let mut spec = match parts.next().unwrap_or_default() {
            "hsr" => RobotSpec::hsr(),
            "exact" => RobotSpec::exact(),
            other => {
                return Err(format!(
                    "{other}: expected `hsr` or `exact`, optionally followed by ,key=value"
                ))
            }
        };
        for part in parts {
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| format!("{arg}: `{part}` is not key=value"))?;
            let v: f64 = value
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("{arg}: {key}={value} is not a number >= 0"))?;
            match key {
                "drift_per_m" => spec.drift_translation_per_m = v,
                "yaw_deg_per_m" => spec.drift_yaw_per_m = v.to_radians(),
                "arm_mm" => spec.arm_sigma_m = v * 1e-3,
                "arm_deg" => spec.arm_sigma_rad = v.to_radians(),
                "reach_z_max" => spec.reach_max.z = v,
                other => {
                    return Err(format!(
                        "{arg}: unknown key `{other}` (drift_per_m, yaw_deg_per_m, arm_mm, arm_deg, reach_z_max)"
                    ))
                }
            }
        }
        Ok(spec)
    }

    /// Whether a palm position is within reach.
    pub fn reachable(&self, p: &Point3<f64>) -> bool {
        (0..3).all(|i| p[i] >= self.reach_min[i] && p[i] <= self.reach_max[i])
    }
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MoveError {
    /// The commanded palm position is outside the reach box.
    #[error("commanded palm position ({x:.3}, {y:.3}, {z:.3}) m is outside the reach of the arm")]
    OutOfReach {
        /// x, m.
        x: f64,
        /// y, m.
        y: f64,
        /// z, m.
        z: f64,
    },
    /// The command has a non-finite value.
    #[error("commanded palm pose is not finite")]
    NotFinite,
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    spec: RobotSpec,
    rng: ChaCha8Rng,
    /// The true palm pose.
    palm: Pose<World, Palm>,
    /// Drift: believed = (yaw, translation) applied to the truth.
    drift_yaw: f64,
    drift_xy: Vector3<f64>,
    /// Travelled palm distance, m.
    travelled_m: f64,
}

impl SimRobot {
    /// A robot whose palm is at `start` (believed exactly), errors drawn from `seed`.
    pub fn new(spec: RobotSpec, start: Pose<World, Palm>, seed: u64) -> Self {
        Self {
            spec,
            rng: ChaCha8Rng::seed_from_u64(seed),
            palm: start,
            drift_yaw: 0.0,
            drift_xy: Vector3::zeros(),
            travelled_m: 0.0,
        }
    }

    /// The model.
    pub fn spec(&self) -> &RobotSpec {
        &self.spec
    }

    /// The true palm pose.
    pub fn true_palm(&self) -> Pose<World, Palm> {
        self.palm
    }

    /// How far the palm has travelled, m.
    pub fn travelled_m(&self) -> f64 {
        self.travelled_m
    }

    fn drift(&self) -> Pose<World, World> {
        Pose::from_parts(
            self.drift_xy,
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), self.drift_yaw),
        )
    }

    /// Where the robot believes the palm is, without the per-report arm error.
    pub fn believed_palm(&self) -> Pose<World, Palm> {
        self.drift() * self.palm
    }

    /// The pose the robot reports now (belief plus a fresh arm error).
    pub fn report_palm(&mut self) -> Pose<World, Palm> {
        let believed = self.believed_palm();
        let s = self.spec;
        if s.arm_sigma_m == 0.0 && s.arm_sigma_rad == 0.0 {
            return believed;
        }
        let dt = Vector3::new(
            gaussian(&mut self.rng),
            gaussian(&mut self.rng),
            gaussian(&mut self.rng),
        ) * s.arm_sigma_m;
        let dr = Vector3::new(
            gaussian(&mut self.rng),
            gaussian(&mut self.rng),
            gaussian(&mut self.rng),
        ) * s.arm_sigma_rad;
        Pose::from_parts(
            believed.translation() + dt,
            UnitQuaternion::from_scaled_axis(dr) * believed.rotation(),
        )
    }

    /// Moves the palm to `command` (in the robot's belief); refuses what is out of reach.
    pub fn move_to(&mut self, command: &Pose<World, Palm>) -> Result<(), MoveError> {
        let t = command.translation();
        let q = command.rotation();
        if !(t.iter().all(|x| x.is_finite()) && q.coords.iter().all(|x| x.is_finite())) {
            return Err(MoveError::NotFinite);
        }
        let target = self.drift().inverse() * *command;
        let p = Point3::from(target.translation());
        if !self.spec.reachable(&p) {
            return Err(MoveError::OutOfReach {
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
        let distance = (target.translation() - self.palm.translation()).norm();
        self.palm = target;
        self.travelled_m += distance;
        // Drift accumulated during the move.
        let s = self.spec;
        let dx = gaussian(&mut self.rng) * s.drift_translation_per_m * distance;
        let dy = gaussian(&mut self.rng) * s.drift_translation_per_m * distance;
        let dyaw = gaussian(&mut self.rng) * s.drift_yaw_per_m * distance;
        self.drift_xy += Vector3::new(dx, dy, 0.0);
        self.drift_yaw += dyaw;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use dlo_core::grasp::downward_orientation;

    fn palm(x: f64, y: f64, z: f64) -> Pose<World, Palm> {
        Pose::from_parts(Vector3::new(x, y, z), downward_orientation())
    }

    #[test]
    fn an_exact_robot_goes_where_it_is_told_and_reports_it() {
        let mut r = SimRobot::new(RobotSpec::exact(), palm(0.3, 0.0, 0.9), 1);
        r.move_to(&palm(0.6, 0.1, 0.6)).unwrap();
        assert_relative_eq!(r.true_palm().translation(), Vector3::new(0.6, 0.1, 0.6));
        assert_eq!(r.report_palm(), r.true_palm());
        assert_relative_eq!(
            r.travelled_m(),
            (0.09f64 + 0.01 + 0.09).sqrt(),
            epsilon = 1e-12
        );
    }

    #[test]
    fn out_of_reach_and_non_finite_commands_are_refused_without_motion() {
        let mut r = SimRobot::new(RobotSpec::hsr(), palm(0.3, 0.0, 0.9), 1);
        let before = r.true_palm();
        assert!(matches!(
            r.move_to(&palm(0.6, 0.0, 0.2)),
            Err(MoveError::OutOfReach { .. })
        ));
        assert_eq!(
            r.move_to(&palm(f64::NAN, 0.0, 0.9)),
            Err(MoveError::NotFinite)
        );
        assert_eq!(r.true_palm(), before);
    }

    #[test]
    fn drift_grows_with_the_distance_travelled() {
        let spec = RobotSpec {
            arm_sigma_m: 0.0,
            arm_sigma_rad: 0.0,
            ..RobotSpec::hsr()
        };
        // Over many robots, the belief error after a long route is larger than after a short one,
        // and scales about linearly with the route's length.
        let err = |legs: usize| {
            let mut sum = 0.0;
            for seed in 0..200 {
                let mut r = SimRobot::new(spec, palm(0.3, 0.0, 0.9), seed);
                for i in 0..legs {
                    let y = if i % 2 == 0 { 0.1 } else { -0.1 };
                    let cmd = palm(0.5, y, 0.8);
                    r.move_to(&cmd).unwrap();
                }
                let e = r.believed_palm().translation() - r.true_palm().translation();
                sum += e.norm_squared();
            }
            (sum / 200.0).sqrt()
        };
        let (short, long) = (err(1), err(16));
        assert!(short > 0.0);
        assert!(long > 2.0 * short, "{short} {long}");
        // With the drift off, the belief is the truth.
        let mut r = SimRobot::new(RobotSpec::exact(), palm(0.3, 0.0, 0.9), 3);
        r.move_to(&palm(0.5, 0.1, 0.8)).unwrap();
        assert_eq!(r.believed_palm(), r.true_palm());
    }
}
