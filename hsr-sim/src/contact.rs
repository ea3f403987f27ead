//! The wrist force/torque sensor and the contact-guarded descent (issue 12; docs/method.md, "The
//! contact-guarded grasp").
//!
//! The HSR has a 6-axis force/torque sensor in the wrist (thesis 5.1), published as
//! `/hsrb/wrist_wrench/raw` (`geometry_msgs/WrenchStamped`). The descent reads its force along the
//! palm z axis: the palm points down, so the table pushing on the fingertips is a rise of that
//! force. The fingertips press on a surface through a spring: the arm's give (thesis 5.7: "the
//! compliance of the arm allows it to give way slightly when in contact with the table") and the
//! table's, together `stiffness_n_per_m`.
//!
//! # The sensor's numbers ([`ForceSensor::hsr`])
//! None of them is published for the HSR; each is chosen on the pessimistic side of what such a
//! sensor and its ROS path give, and the tests and the bench's ablation show what each costs:
//! - 100 samples a second (a wrench topic at the rate of the HSR's other controller topics);
//! - 40 ms from a force at the fingertips to the arm stopping on the sample that shows it: the
//!   sensor's filter, the ROS transport and the arm controller's reaction together;
//! - 0.5 N of noise per sample (standard deviation) after the gravity compensation;
//! - an offset of the compensated force of 2 N (standard deviation, drawn per episode): the hand's
//!   weight is not compensated exactly. The descent takes its tare at rest before it moves, which
//!   removes it;
//! - 2000 N/m between fingertips and table ([`CONTACT_STIFFNESS_N_PER_M`]): 3 N, the default
//!   contact threshold, is 1.5 mm of give; the gripper model's limit of 20 N is 10 mm.
//!
//! # The descent
//! The palm starts at rest with the fingertips above the surface, takes `tare_samples` samples,
//! then moves straight down at `speed_m_s`. A sample is a contact when it exceeds the tare by the
//! threshold; the arm stops where it is when that sample arrives. It gives up after `max_travel_m`
//! with no contact. [`Descent::settle_lift_m`] is how far the palm then moves up so that the
//! fingertips are `press_m` below the surface felt: the felt force over the assumed stiffness is
//! how far they are in.

use dlo_core::config::DescentConfig;
use dlo_core::pose::{Palm, Pose, World};
use nalgebra::{Point3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::gripper::{GraspOutcome, Gripper};
use crate::layout::Scene;
use crate::perception::gaussian;
use crate::robot::{MoveError, SimRobot};

/// Stiffness between the fingertips and the table, N/m: the arm's give and the table's together
/// (see the module docs). `hsr-ros-sim`'s wrench topic uses it too.
pub const CONTACT_STIFFNESS_N_PER_M: f64 = 2_000.0;
/// Noise of the wrist sensor's compensated force per sample and axis, N (1 σ).
pub const WRIST_NOISE_N: f64 = 0.5;

/// The wrist force sensor and the contact it feels (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceSensor {
    /// Samples per second.
    pub rate_hz: f64,
    /// From a force at the fingertips to the arm stopping on the sample that shows it, s.
    pub latency_s: f64,
    /// Noise per sample, N (standard deviation).
    pub noise_n: f64,
    /// Offset of the compensated force, N (standard deviation, drawn per episode).
    pub bias_n: f64,
    /// Stiffness between the fingertips and the surface, N/m.
    pub stiffness_n_per_m: f64,
    /// Samples averaged for the tare before the descent.
    pub tare_samples: usize,
}

impl ForceSensor {
    /// The HSR's wrist sensor as modelled here (see the module docs).
    pub fn hsr() -> Self {
        Self {
            rate_hz: 100.0,
            latency_s: 0.040,
            noise_n: WRIST_NOISE_N,
            bias_n: 2.0,
            stiffness_n_per_m: CONTACT_STIFFNESS_N_PER_M,
            tare_samples: 10,
        }
    }
}

/// How the descent is commanded (from the method's `[grasp.descent]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DescentPlan {
    /// Descent speed, m/s.
    pub speed_m_s: f64,
    /// Force rise over the tare that is a contact, N.
    pub threshold_n: f64,
    /// The longest descent, m.
    pub max_travel_m: f64,
}

/// What the descent did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Descent {
    /// How far the fingertips went down, m (the arm's own measure of its motion).
    pub travel_m: f64,
    /// Whether a contact stopped it (else it went `max_travel_m` and gave up).
    pub contact: bool,
    /// The force over the tare where it stopped, averaged at rest over `tare_samples`, N.
    pub felt_n: f64,
    /// The true force on the fingertips where it stopped, N.
    pub true_force_n: f64,
    /// When the arm stopped, from the start of the motion, s.
    pub stop_s: f64,
    /// How long the descent took, the reading at rest after the stop included, s.
    pub duration_s: f64,
}

impl Descent {
    /// How far the palm moves up after the contact so that the fingertips end `press_m` below the
    /// surface, given the stiffness the method assumes (m; negative: further down).
    pub fn settle_lift_m(&self, assumed_stiffness_n_per_m: f64, press_m: f64) -> f64 {
        self.felt_n.max(0.0) / assumed_stiffness_n_per_m - press_m
    }
}

/// Descends from fingertips `gap_m` above the first surface under them (negative: already in
/// it) as `plan` says; the sensor's noise and offset come from `seed`.
pub fn descend(sensor: &ForceSensor, plan: &DescentPlan, gap_m: f64, seed: u64) -> Descent {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let bias = gaussian(&mut rng) * sensor.bias_n;
    let force_at = |depth_m: f64| sensor.stiffness_n_per_m * depth_m.max(0.0);
    // The tare: at rest, the force on the fingertips is that of where they start.
    let at_rest = force_at(-gap_m);
    let n = sensor.tare_samples.max(1);
    // The mean of `n` samples at rest under the true force `f`.
    let read_at_rest = |f: f64, rng: &mut ChaCha8Rng| {
        (0..n)
            .map(|_| bias + f + gaussian(rng) * sensor.noise_n)
            .sum::<f64>()
            / n as f64
    };
    let tare = read_at_rest(at_rest, &mut rng);
    let dt = 1.0 / sensor.rate_hz;
    let v = plan.speed_m_s;
    let max_t = plan.max_travel_m / v;
    let mut k = 1u64;
    loop {
        let t = k as f64 * dt;
        // The sample arriving at t shows the force of `latency_s` earlier.
        let seen_t = (t - sensor.latency_s).max(0.0).min(max_t);
        let sample = bias + force_at(v * seen_t - gap_m) + gaussian(&mut rng) * sensor.noise_n;
        let contact = sample - tare > plan.threshold_n;
        // `k` is bounded by the plan's travel; the cap only keeps a degenerate plan finite.
        if contact || t >= max_t || k >= 10_000_000 {
            let travel = (v * t).min(plan.max_travel_m);
            // At rest where it stopped, the force of that depth, averaged as the tare was.
            let rest = force_at(travel - gap_m);
            let felt = read_at_rest(rest, &mut rng) - tare;
            return Descent {
                travel_m: travel,
                contact,
                felt_n: felt,
                true_force_n: rest,
                stop_s: t.min(max_t),
                duration_s: t.min(max_t) + n as f64 * dt,
            };
        }
        k += 1;
    }
}

/// How a contact-guarded grasp ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GuardedEnd {
    /// The fingers closed: the gripper model's verdict.
    Closed(GraspOutcome),
    /// No contact within the plan's travel: the gripper stays open, nothing more moves.
    NoContact,
}

/// A contact-guarded grasp ([`guarded_grasp`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Guarded {
    /// The true palm pose at the end: at closure, or where the descent gave up.
    pub palm: Pose<World, Palm>,
    /// The descent (none when the unguarded approach to its start already pressed into the
    /// table beyond the arm's give: that closure is judged where the approach ended).
    pub descent: Option<Descent>,
    /// How it ended.
    pub end: GuardedEnd,
}

/// The contact-guarded grasp of `plan` at the planned palm pose `grasp` (the robot's belief):
/// the robot moves to `plan.start_above_m` above it, descends until `sensor` feels the first
/// surface under the open fingertips, moves up by [`Descent::settle_lift_m`] and closes. The
/// same for the offline episodes and the graph's simulated robot. `seed` draws the sensor's
/// noise. A refused move is returned as is (the robot has not made it).
pub fn guarded_grasp(
    robot: &mut SimRobot,
    grasp: &Pose<World, Palm>,
    plan: &DescentConfig,
    sensor: &ForceSensor,
    gripper: &Gripper,
    scene: &Scene,
    seed: u64,
) -> Result<Guarded, MoveError> {
    let command = Pose::from_parts(
        grasp.translation() + Vector3::new(0.0, 0.0, plan.start_above_m),
        grasp.rotation(),
    );
    robot.move_to(&command)?;
    let start = robot.true_palm();
    let tip_z = start
        .transform_point(&Point3::new(0.0, 0.0, gripper.fingertip_offset_m))
        .z;
    let gap = tip_z - gripper.surface_under_fingertips(&start, scene);
    if gap < -gripper.compliance_m() {
        // The estimate lay further below the surface than the descent starts above it: the
        // unguarded approach to the start pressed the fingertips in.
        return Ok(Guarded {
            palm: start,
            descent: None,
            end: GuardedEnd::Closed(gripper.close(&start, scene)),
        });
    }
    let d = descend(
        sensor,
        &DescentPlan {
            speed_m_s: plan.speed_m_s,
            threshold_n: plan.contact_force_n,
            max_travel_m: plan.start_above_m + plan.max_below_m,
        },
        gap,
        seed,
    );
    let down = if d.contact {
        d.travel_m - d.settle_lift_m(plan.contact_stiffness_n_per_m, plan.press_m)
    } else {
        d.travel_m
    };
    // Where the descent (and the lift) left the palm. The robot's belief moves by the same: the
    // odometry drift is a planar transform, so straight down in the belief is straight down in
    // the world.
    robot.move_to(&Pose::from_parts(
        command.translation() - Vector3::new(0.0, 0.0, down),
        command.rotation(),
    ))?;
    let palm = robot.true_palm();
    let end = if d.contact {
        GuardedEnd::Closed(gripper.close(&palm, scene))
    } else {
        GuardedEnd::NoContact
    };
    Ok(Guarded {
        palm,
        descent: Some(d),
        end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan() -> DescentPlan {
        DescentPlan {
            speed_m_s: 0.02,
            threshold_n: 3.0,
            max_travel_m: 0.08,
        }
    }

    #[test]
    fn a_contact_at_a_known_height_is_felt_within_the_stated_latency() {
        let sensor = ForceSensor::hsr();
        let p = plan();
        // The surface 30 mm below the fingertips: touched after 1.5 s.
        let gap = 0.030;
        let touch_s = gap / p.speed_m_s;
        // The force reaches the threshold 1.5 mm (3 N / 2000 N/m) in, 75 ms later; the sample
        // that shows it arrives `latency_s` after that, within one sample period.
        let reach_s = touch_s + p.threshold_n / sensor.stiffness_n_per_m / p.speed_m_s;
        let dt = 1.0 / sensor.rate_hz;
        for seed in 0..200 {
            let d = descend(&sensor, &p, gap, seed);
            assert!(d.contact, "seed {seed}: {d:?}");
            // Noise (0.5 N a sample, 0.16 N in the tare) moves the crossing by at most ~2 N over
            // the force's rise of 40 N/s, 50 ms, either way.
            let early = reach_s + sensor.latency_s - 0.05;
            let late = reach_s + sensor.latency_s + dt + 0.05;
            assert!(
                d.stop_s >= early && d.stop_s <= late,
                "seed {seed}: felt at {:.3} s, expected {early:.3}..{late:.3}",
                d.stop_s
            );
            // The fingertips stop where the arm was when the sample came: in the surface by the
            // threshold's depth plus the latency's travel, a few mm, never through it.
            let depth = d.travel_m - gap;
            assert!(depth > 0.0 && depth < 0.0045, "seed {seed}: {depth}");
            assert!((d.true_force_n - sensor.stiffness_n_per_m * depth).abs() < 1e-9);
        }
    }

    #[test]
    fn the_tare_removes_the_sensor_offset_and_noise_alone_is_never_a_contact() {
        // An offset of 50 N (25 sigma of the model's) and the noise: over 80 mm of descent with
        // nothing below (400 samples at 6 sigma each, 200 seeds), no contact is felt.
        let sensor = ForceSensor {
            bias_n: 50.0,
            ..ForceSensor::hsr()
        };
        for seed in 0..200 {
            let d = descend(&sensor, &plan(), 1.0, seed);
            assert!(!d.contact, "seed {seed}: {d:?}");
            assert!((d.travel_m - plan().max_travel_m).abs() < 1e-12);
            assert_eq!(d.true_force_n, 0.0);
        }
    }

    #[test]
    fn a_start_inside_the_surface_is_felt_at_once() {
        // Fingertips 5 mm in at the start: the tare holds that force, the descent adds to it and
        // stops within the threshold's depth plus the latency's travel.
        let d = descend(&ForceSensor::hsr(), &plan(), -0.005, 3);
        assert!(d.contact);
        assert!(d.travel_m < 0.003, "{d:?}");
    }

    #[test]
    fn the_settle_lift_leaves_the_fingertips_press_m_in_the_surface() {
        let sensor = ForceSensor::hsr();
        let gap = 0.02;
        for seed in 0..100 {
            let d = descend(&sensor, &plan(), gap, seed);
            let lift = d.settle_lift_m(sensor.stiffness_n_per_m, 0.001);
            let final_depth = d.travel_m - lift - gap;
            // The rest force's noise and the tare's, 0.5 N / sqrt(10) each over 2000 N/m, are
            // 0.11 mm together: 0.4 mm is nearly four of it.
            assert!(
                (final_depth - 0.001).abs() < 4e-4,
                "seed {seed}: {final_depth}"
            );
        }
        // A stiffness assumed twice the true one halves the depth read: the fingertips end
        // deeper, by half the stop's depth.
        let d = descend(&sensor, &plan(), gap, 1);
        let depth_at_stop = d.travel_m - gap;
        let lift = d.settle_lift_m(2.0 * sensor.stiffness_n_per_m, 0.0);
        let final_depth = d.travel_m - lift - gap;
        assert!(
            (final_depth - depth_at_stop / 2.0).abs() < 4e-4,
            "{final_depth}"
        );
    }
}
