//! The simulated HSR standing in for the robot: the gripper goes to each commanded
//! `hand_palm_link` pose within the reach limits, and the poses it reports — and the camera it
//! carries — carry the errors of a mobile manipulator.
//!
//! # Error sources
//! Each is a number of [`RobotSpec`], switchable and scalable through [`RobotSpec::parse`]; the
//! calibrated profile [`RobotSpec::hsr`] gives each its source. Every random draw is seeded from
//! the episode (the robot's stream for drift, arm field and encoder noise; the camera's stream,
//! [`crate::episode::CAMERA_STREAM`], for the calibration errors), each source from its own
//! generator, so turning one off leaves the others' draws unchanged.
//! - **Odometry drift.** The HSR reaches with its whole body, so the base rolls while the arm
//!   moves, and its wheel odometry drifts. The drift is a planar rigid transform (x, y, yaw about
//!   the base, the `map` origin) between where the robot believes it is and where it is; each move
//!   adds a random increment whose standard deviation grows with the distance the palm travelled
//!   (`drift_translation_per_m` · distance per axis, `drift_yaw_per_m` · distance). Commands are
//!   given and poses reported in the robot's belief: the palm truly goes to `drift⁻¹ · command`.
//! - **Correlated arm error** ([`crate::arm_error`]): the arm's kinematic model is wrong by a
//!   smooth field over the palm pose, fixed per episode (joint offsets, link deflection). The
//!   arm goes where its model puts the command, so the true palm is `field⁻¹(command)` and it
//!   reports the command: nearby poses err alike.
//! - **Encoder noise**: a small independent error of each report, `arm_sigma_m` and
//!   `arm_sigma_rad` per axis.
//! - **Hand–eye and intrinsic calibration** ([`crate::rig::CameraErrorSpec`]): the true camera
//!   differs from the nominal one the method uses, fixed per episode.
//! - **Time skew** ([`crate::skew`]): a view's image is exposed while the arm still settles, and
//!   its pose is the one at the image's (later) stamp.
//!
//! # Profiles
//! - [`RobotSpec::hsr`]: the calibrated HSR (the default everywhere).
//! - [`RobotSpec::hsr_simple`]: the model before issue 12 — drift 1 %/m and 0.5°/m, an
//!   independent 1 mm / 0.1° error per report, nothing else — reproduced draw for draw.
//! - [`RobotSpec::exact`]: exact poses and an exact camera.
//!
//! # Reach
//! The palm must stay inside a box in front of the base ([`RobotSpec::reach_min`] to
//! [`RobotSpec::reach_max`], `map` frame): a command outside it is refused and the robot does not
//! move.

use dlo_core::pose::{Palm, Pose, World};

use crate::arm_error::{ArmField, ArmFieldSpec};
use crate::perception::gaussian;
use crate::rig::CameraErrorSpec;
use crate::skew::SkewSpec;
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
    /// Standard deviation of the independent error of each reported palm position per axis (m).
    pub arm_sigma_m: f64,
    /// Standard deviation of the independent error of each reported palm orientation per axis
    /// (rad).
    pub arm_sigma_rad: f64,
    /// The arm's correlated kinematic error.
    pub arm_field: ArmFieldSpec,
    /// The hand camera's calibration errors.
    pub camera: CameraErrorSpec,
    /// The skew between a view's image and its pose.
    pub skew: SkewSpec,
    /// Lower corner of the palm's reach (m, `map`).
    pub reach_min: Point3<f64>,
    /// Upper corner of the palm's reach (m, `map`).
    pub reach_max: Point3<f64>,
}

/// The keys of [`RobotSpec::parse`].
const KEYS: &str =
    "drift, arm, field, eye, intrinsics, skew (scales); drift_per_m, yaw_deg_per_m, \
arm_mm, arm_deg, field_mm, field_deg, field_length_m, eye_mm, eye_deg, focal_pct, principal_px, \
skew_residual, skew_tau_ms, skew_delay_ms, skew_latency_ms, reach_z_max";

impl RobotSpec {
    /// The calibrated HSR. Each number and its source:
    ///
    /// - **Odometry drift** 1 % of the palm's travel per axis and 0.5°/m of yaw: wheel
    ///   odometry of indoor bases errs by about 1–5 % of the distance driven, yaw being the
    ///   largest part (Borenstein & Feng 1996, UMBmark); the HSR's base carries only part of
    ///   the palm's motion (the base stands 0.3 m before the table, thesis 5.2), so per metre of
    ///   palm travel the low end. The thesis names the drift of earlier poses as a cause of its
    ///   errors (4.4, 5.7). Unchanged from `hsr-simple`.
    /// - **Correlated arm error** 2 mm per axis, 0.2° per axis, length scale 0.2 m over the palm
    ///   position and 0.5 (≈ 29°) over the approach axis: the absolute accuracy of an arm
    ///   without a per-robot kinematic calibration is a few millimetres even for stiff
    ///   industrial arms (Roth, Mooring & Ravani 1987; Nubiola & Bonev 2013: ABB IRB 1600,
    ///   1.0 mm mean and 2.2 mm maximum before calibration), and the HSR's light arm deflects
    ///   ("the robot arm is not perfectly stiff", thesis 5.7); joint offsets of ~0.1–0.2° on
    ///   its 0.345 m arm link give 0.6–1.2 mm each. The length scale is the scale over which the
    ///   HSR's configuration changes (its arm link, 0.345 m; the views of an episode span
    ///   ~0.3 m).
    /// - **Encoder noise** 0.2 mm, 0.02° per axis and report: absolute joint encoders of
    ///   ≥ 14 bit (0.02°) and servo jitter at rest.
    /// - **Hand–eye** 1 mm and 0.3° per axis: the thesis calibrates the intrinsics only (5.1)
    ///   and takes the camera's mounting from the robot's model; hand–eye calibrations reach
    ///   ~1 mm and 0.1–0.2° (Tsai & Lenz 1989; Strobl & Hirzinger 2006), a mounting taken from
    ///   CAD is worse in rotation.
    /// - **Intrinsics** 0.5 % per focal length, 2 px per principal-point coordinate: the
    ///   standard ROS `camera_calibration` (Zhang 2000) with a hand-held board; Zhang reports
    ///   focal deviations of 0.1–0.3 % under good conditions, and casual calibrations of
    ///   wide-angle cameras err by about 1 % and several pixels (Richardson, Strom & Olson
    ///   2013, AprilCal).
    /// - **Time skew** 2 % of the last move still to go at the action's result, settling with
    ///   τ = 0.15 s; exposure 17 ms after the result (half a frame at 30 Hz: the next frame),
    ///   stamp 50 ms after the exposure (a USB UVC camera stamped at dequeue: 1–2 frame periods;
    ///   camera–IMU calibrations find offsets of tens of ms, Furgale, Rehder & Siegwart 2013).
    ///   The residual and τ are engineering estimates: the whole-body controller's tolerances are
    ///   not published.
    pub fn hsr() -> Self {
        Self {
            drift_translation_per_m: 0.01,
            drift_yaw_per_m: 0.5f64.to_radians(),
            arm_sigma_m: 0.0002,
            arm_sigma_rad: 0.02f64.to_radians(),
            arm_field: ArmFieldSpec {
                sigma_m: 0.002,
                sigma_rad: 0.2f64.to_radians(),
                length_m: 0.2,
                length_dir: 0.5,
            },
            camera: CameraErrorSpec {
                extrinsic_sigma_m: 0.001,
                extrinsic_sigma_rad: 0.3f64.to_radians(),
                focal_sigma_rel: 0.005,
                principal_sigma_px: 2.0,
            },
            skew: SkewSpec {
                residual: 0.02,
                settle_tau_s: 0.15,
                capture_delay_s: 0.017,
                stamp_latency_s: 0.05,
            },
            ..Self::exact()
        }
    }

    /// The model before issue 12 (see the module docs).
    pub fn hsr_simple() -> Self {
        Self {
            drift_translation_per_m: 0.01,
            drift_yaw_per_m: 0.5f64.to_radians(),
            arm_sigma_m: 0.001,
            arm_sigma_rad: 0.1f64.to_radians(),
            ..Self::exact()
        }
    }

    /// Exact pose reports (no drift, no arm error), an exact camera, the same reach.
    pub fn exact() -> Self {
        Self {
            drift_translation_per_m: 0.0,
            drift_yaw_per_m: 0.0,
            arm_sigma_m: 0.0,
            arm_sigma_rad: 0.0,
            arm_field: ArmFieldSpec::off(),
            camera: CameraErrorSpec::exact(),
            skew: SkewSpec::off(),
            reach_min: Point3::new(0.0, -0.6, 0.3),
            reach_max: Point3::new(1.1, 0.6, 1.35),
        }
    }

    /// Parses `hsr`, `hsr-simple` or `exact`, optionally followed by overrides, e.g.
    /// `hsr,field=0` (the correlated arm error off) or `hsr,drift_per_m=0.02,eye_deg=0.5`.
    /// Scales (`drift`, `arm`, `field`, `eye`, `intrinsics`, `skew`: 0 turns a source off, 2
    /// doubles it) multiply the profile's numbers and are applied after the absolute keys
    /// (`drift_per_m`, `yaw_deg_per_m`, `arm_mm`, `arm_deg`, `field_mm`, `field_deg`,
    /// `field_length_m`, `eye_mm`, `eye_deg`, `focal_pct`, `principal_px`, `skew_residual`,
    /// `skew_tau_ms`, `skew_delay_ms`, `skew_latency_ms`, and `reach_z_max` in m, the top of
    /// the reach box).
    pub fn parse(arg: &str) -> Result<RobotSpec, String> {
        let mut parts = arg.split(',');
        let mut spec = match parts.next().unwrap_or_default() {
            "hsr" => RobotSpec::hsr(),
            "hsr-simple" => RobotSpec::hsr_simple(),
            "exact" => RobotSpec::exact(),
            other => {
                return Err(format!(
                    "{other}: expected `hsr`, `hsr-simple` or `exact`, optionally followed by ,key=value"
                ))
            }
        };
        let mut scales = Vec::new();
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
                "drift" | "arm" | "field" | "eye" | "intrinsics" | "skew" => {
                    scales.push((key, v));
                }
                "drift_per_m" => spec.drift_translation_per_m = v,
                "yaw_deg_per_m" => spec.drift_yaw_per_m = v.to_radians(),
                "arm_mm" => spec.arm_sigma_m = v * 1e-3,
                "arm_deg" => spec.arm_sigma_rad = v.to_radians(),
                "field_mm" => spec.arm_field.sigma_m = v * 1e-3,
                "field_deg" => spec.arm_field.sigma_rad = v.to_radians(),
                "field_length_m" if v > 0.0 => spec.arm_field.length_m = v,
                "eye_mm" => spec.camera.extrinsic_sigma_m = v * 1e-3,
                "eye_deg" => spec.camera.extrinsic_sigma_rad = v.to_radians(),
                "focal_pct" => spec.camera.focal_sigma_rel = v * 1e-2,
                "principal_px" => spec.camera.principal_sigma_px = v,
                "skew_residual" => spec.skew.residual = v,
                "skew_tau_ms" => spec.skew.settle_tau_s = v * 1e-3,
                "skew_delay_ms" => spec.skew.capture_delay_s = v * 1e-3,
                "skew_latency_ms" => spec.skew.stamp_latency_s = v * 1e-3,
                "reach_z_max" => spec.reach_max.z = v,
                "field_length_m" => return Err(format!("{arg}: field_length_m must be > 0")),
                other => return Err(format!("{arg}: unknown key `{other}` ({KEYS})")),
            }
        }
        for (key, k) in scales {
            match key {
                "drift" => {
                    spec.drift_translation_per_m *= k;
                    spec.drift_yaw_per_m *= k;
                }
                "arm" => {
                    spec.arm_sigma_m *= k;
                    spec.arm_sigma_rad *= k;
                }
                "field" => {
                    spec.arm_field.sigma_m *= k;
                    spec.arm_field.sigma_rad *= k;
                }
                "eye" => {
                    spec.camera.extrinsic_sigma_m *= k;
                    spec.camera.extrinsic_sigma_rad *= k;
                }
                "intrinsics" => {
                    spec.camera.focal_sigma_rel *= k;
                    spec.camera.principal_sigma_px *= k;
                }
                _ => spec.skew.residual *= k,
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

/// Salt of the arm field's generator, drawn from the robot's seed (its own generator, so the
/// drift and encoder draws stay those of `hsr-simple`).
const FIELD_SALT: u64 = 0xA5A5_0F1E_1D00_0001;

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct SimRobot {
    spec: RobotSpec,
    rng: ChaCha8Rng,
    field: ArmField,
    /// The true palm pose, settled.
    palm: Pose<World, Palm>,
    /// The true palm pose before the last move (its start).
    previous: Pose<World, Palm>,
    /// Drift: believed = (yaw, translation) applied to the truth.
    drift_yaw: f64,
    drift_xy: Vector3<f64>,
    /// Travelled palm distance, m.
    travelled_m: f64,
}

impl SimRobot {
    /// A robot whose palm is at `start` (believed exactly, up to the arm's error there),
    /// errors drawn from `seed`.
    pub fn new(spec: RobotSpec, start: Pose<World, Palm>, seed: u64) -> Self {
        Self {
            spec,
            rng: ChaCha8Rng::seed_from_u64(seed),
            field: ArmField::draw(spec.arm_field, seed ^ FIELD_SALT),
            palm: start,
            previous: start,
            drift_yaw: 0.0,
            drift_xy: Vector3::zeros(),
            travelled_m: 0.0,
        }
    }

    /// The model.
    pub fn spec(&self) -> &RobotSpec {
        &self.spec
    }

    /// This episode's arm field.
    pub fn arm_field(&self) -> &ArmField {
        &self.field
    }

    /// The true palm pose, settled (where the grasp closes).
    pub fn true_palm(&self) -> Pose<World, Palm> {
        self.palm
    }

    /// The true palm pose when the view after the last move is exposed (still settling:
    /// [`crate::skew`]); the settled pose when there is no skew.
    pub fn view_palm(&self) -> Pose<World, Palm> {
        self.spec.skew.view_palms(&self.previous, &self.palm).0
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

    /// Where the robot believes a true palm pose is: drift and the arm's kinematic error, no
    /// encoder noise.
    fn believe(&self, truth: &Pose<World, Palm>) -> Pose<World, Palm> {
        self.drift() * self.field.apply(truth)
    }

    /// Where the robot believes the settled palm is, without the per-report encoder noise.
    pub fn believed_palm(&self) -> Pose<World, Palm> {
        self.believe(&self.palm)
    }

    /// The pose the robot reports for the view after the last move: its belief of the palm at
    /// the image's stamp ([`crate::skew`]) plus a fresh encoder error.
    pub fn report_palm(&mut self) -> Pose<World, Palm> {
        let stamp = self.spec.skew.view_palms(&self.previous, &self.palm).1;
        let believed = self.believe(&stamp);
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
        // The arm goes where its (wrong) kinematics puts the command in the (drifted) base.
        let target = self.field.unapply(&(self.drift().inverse() * *command));
        let p = Point3::from(target.translation());
        if !self.spec.reachable(&p) {
            return Err(MoveError::OutOfReach {
                x: p.x,
                y: p.y,
                z: p.z,
            });
        }
        let distance = (target.translation() - self.palm.translation()).norm();
        self.previous = self.palm;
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
        let spec = RobotSpec::parse("hsr,arm=0,field=0,skew=0").unwrap();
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

    #[test]
    fn exact_reports_the_truth_bit_for_bit_through_every_path() {
        let mut r = SimRobot::new(RobotSpec::exact(), palm(0.3, 0.0, 0.9), 11);
        for cmd in [
            palm(0.5, 0.1, 0.7),
            palm(0.6, -0.05, 0.6),
            palm(0.55, 0.0, 0.55),
        ] {
            r.move_to(&cmd).unwrap();
            assert_eq!(r.true_palm(), cmd);
            assert_eq!(r.view_palm(), cmd);
            assert_eq!(r.report_palm(), cmd);
        }
        let camera = RobotSpec::exact().camera.draw(3);
        assert_eq!(camera, crate::rig::TrueCamera::nominal());
        assert_eq!(camera.camera(&crate::rig::hand_camera()), None);
    }

    /// `hsr-simple` is the model before issue 12: the same draws in the same order (the
    /// reference below is that model's code, inlined).
    #[test]
    fn hsr_simple_is_the_old_model_draw_for_draw() {
        let spec = RobotSpec::parse("hsr-simple").unwrap();
        let start = palm(0.3, 0.0, 0.9);
        let mut r = SimRobot::new(spec, start, 21);
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let (mut drift_xy, mut drift_yaw, mut truth) = (Vector3::zeros(), 0.0, start);
        let old_report =
            |rng: &mut ChaCha8Rng, drift_xy: Vector3<f64>, yaw: f64, t: &Pose<World, Palm>| {
                let d: Pose<World, World> = Pose::from_parts(
                    drift_xy,
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
                );
                let b = d * *t;
                let dt = Vector3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * 0.001;
                let dr =
                    Vector3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * 0.1f64.to_radians();
                Pose::from_parts(
                    b.translation() + dt,
                    UnitQuaternion::from_scaled_axis(dr) * b.rotation(),
                )
            };
        assert_eq!(
            r.report_palm(),
            old_report(&mut rng, drift_xy, drift_yaw, &truth)
        );
        for cmd in [palm(0.5, 0.1, 0.7), palm(0.6, -0.05, 0.6)] {
            r.move_to(&cmd).unwrap();
            let d: Pose<World, World> = Pose::from_parts(
                drift_xy,
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), drift_yaw),
            );
            let target = d.inverse() * cmd;
            let dist = (target.translation() - truth.translation()).norm();
            truth = target;
            let dx = gaussian(&mut rng) * 0.01 * dist;
            let dy = gaussian(&mut rng) * 0.01 * dist;
            drift_yaw += gaussian(&mut rng) * 0.5f64.to_radians() * dist;
            drift_xy += Vector3::new(dx, dy, 0.0);
            assert_eq!(r.true_palm(), truth);
            assert_eq!(
                r.report_palm(),
                old_report(&mut rng, drift_xy, drift_yaw, &truth)
            );
        }
    }

    /// Under the correlated field alone, the reported-minus-true error of two nearby views is
    /// nearly the same, and of two far-apart views it is not: the arm errs alike where it is
    /// configured alike.
    #[test]
    fn nearby_poses_err_alike_under_the_arm_field() {
        let spec = RobotSpec::parse("hsr,drift=0,arm=0,skew=0").unwrap();
        let (mut near, mut far, mut size) = (0.0, 0.0, 0.0);
        for seed in 0..300 {
            let mut r = SimRobot::new(spec, palm(0.4, 0.0, 0.8), seed);
            let mut err = |cmd: Pose<World, Palm>| {
                r.move_to(&cmd).unwrap();
                r.report_palm().translation() - r.true_palm().translation()
            };
            let a = err(palm(0.5, 0.0, 0.7));
            let b = err(palm(0.51, 0.0, 0.7));
            let c = err(palm(0.9, 0.0, 0.7));
            near += (a - b).norm_squared();
            far += (a - c).norm_squared();
            size += a.norm_squared();
        }
        // E|e(p) − e(p+d)|² = 2σ²(1 − corr(d)) per axis: for 1 cm, 0.25 % of 2σ²; for 40 cm, 86 %.
        let two_sigma_sq = 2.0 * size;
        assert!(near / two_sigma_sq < 0.02, "{}", near / two_sigma_sq);
        assert!(far / two_sigma_sq > 0.6, "{}", far / two_sigma_sq);
        // And the command is where the robot believes it went (it reports its kinematics).
        let mut r = SimRobot::new(spec, palm(0.4, 0.0, 0.8), 4);
        let cmd = palm(0.5, 0.05, 0.7);
        r.move_to(&cmd).unwrap();
        assert!((r.report_palm().translation() - cmd.translation()).norm() < 1e-9);
        assert!((r.true_palm().translation() - cmd.translation()).norm() > 1e-5);
    }

    #[test]
    fn the_hand_eye_error_is_fixed_in_an_episode_and_has_its_sigma_across_episodes() {
        let spec = RobotSpec::hsr().camera;
        assert_eq!(spec.draw(9), spec.draw(9));
        let nominal = crate::rig::palm_from_camera();
        let (mut t_sq, mut r_sq, mut f_sq, mut c_sq) = (0.0, 0.0, 0.0, 0.0);
        let n = 4000;
        for seed in 0..n {
            let truth = spec.draw(seed);
            let d = nominal.inverse() * truth.palm_from_camera;
            t_sq += d.translation().norm_squared();
            r_sq += d.rotation().scaled_axis().norm_squared();
            let e = truth.intrinsics.unwrap();
            f_sq += (e.fx_scale - 1.0).powi(2) + (e.fy_scale - 1.0).powi(2);
            c_sq += e.cx_px.powi(2) + e.cy_px.powi(2);
        }
        // Per-axis sigmas within 4 % (4 000 episodes: the standard error is about 0.7 %).
        let per_axis = |sum: f64, axes: f64| (sum / (n as f64 * axes)).sqrt();
        let close = |got: f64, want: f64| (got / want - 1.0).abs() < 0.04;
        assert!(close(per_axis(t_sq, 3.0), spec.extrinsic_sigma_m));
        assert!(close(per_axis(r_sq, 3.0), spec.extrinsic_sigma_rad));
        assert!(close(per_axis(f_sq, 2.0), spec.focal_sigma_rel));
        assert!(close(per_axis(c_sq, 2.0), spec.principal_sigma_px));
    }

    #[test]
    fn parse_switches_and_scales_each_source() {
        let hsr = RobotSpec::hsr();
        assert_eq!(RobotSpec::parse("hsr").unwrap(), hsr);
        let off = RobotSpec::parse("hsr,drift=0,arm=0,field=0,eye=0,intrinsics=0,skew=0").unwrap();
        assert_eq!(off.drift_translation_per_m, 0.0);
        assert!(off.arm_field.is_off() && off.camera == crate::rig::CameraErrorSpec::exact());
        assert_eq!(off.skew.residual, 0.0);
        let twice = RobotSpec::parse("hsr,field=2,eye_deg=1,eye=0.5").unwrap();
        assert_eq!(twice.arm_field.sigma_m, 2.0 * hsr.arm_field.sigma_m);
        assert!((twice.camera.extrinsic_sigma_rad - 0.5f64.to_radians()).abs() < 1e-15);
        assert!(RobotSpec::parse("hsr,nope=1").is_err());
        assert!(RobotSpec::parse("hsr,field=-1").is_err());
        assert_eq!(
            RobotSpec::parse("hsr-simple").unwrap(),
            RobotSpec::hsr_simple()
        );
    }
}
