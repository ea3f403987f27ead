//! The arm's kinematic error as a smooth random field over the palm's pose: nearby poses err
//! alike, as joint offsets and link deflection make them.
//!
//! # Model
//! The error of the palm pose the arm's forward kinematics reports is a 6-vector
//! `e(x) = (δp, δθ)` (position in m, a rotation vector in rad, both in `map`) that depends on the
//! palm's configuration `x = (p / ℓ, a / ℓ_dir)`: its position `p` scaled by the length scale
//! `ℓ` and its approach axis `a` (palm z, a unit vector) scaled by `ℓ_dir`. Each of the six
//! components is an independent zero-mean Gaussian-process draw with the squared-exponential
//! covariance
//!
//! `cov(e_k(x), e_k(x')) = σ_k² · exp(−|x − x'|² / 2)`,
//!
//! i.e. `corr(e(p), e(p + d)) = exp(−|d|² / 2ℓ²)` at a fixed approach axis. It is realised with
//! random Fourier features (Rahimi & Recht 2007, "Random features for large-scale kernel
//! machines"): `e_k(x) = σ_k √(2/M) Σ_m w_km cos(ω_m · x + b_m)` with `ω_m ~ N(0, I)`,
//! `b_m ~ U(0, 2π)`, `w_km ~ N(0, 1)`, `M` = [`FEATURES`]; over the draws of the features this
//! has exactly the covariance above. The field is drawn once per episode (the robot's joint
//! offsets and its deflection pattern do not change during a trial).
//!
//! # Why a field and not joint offsets
//! The HSR reaches with its whole body (base x, y, yaw, arm_lift, arm_flex, arm_roll,
//! wrist_flex, wrist_roll) through Toyota's proprietary whole-body IK, whose redundancy
//! resolution we do not have; a joint-offset model would need it. A fixed offset of each joint
//! maps through the forward kinematics to a smooth function of the configuration whose length
//! scale is set by the links (the HSR's arm link, arm_flex → wrist_flex, is 0.345 m): the field
//! keeps exactly that property — smooth, fixed per episode, varying over a stated length — with
//! a covariance that can be tested.
//!
//! The numbers are in [`crate::robot::RobotSpec::hsr`] with their sources.

use dlo_core::pose::{Palm, Pose, World};
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::perception::gaussian;

/// Random Fourier features per field (enough that one draw is close to Gaussian).
pub const FEATURES: usize = 64;

/// The size and smoothness of the arm's correlated error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFieldSpec {
    /// Standard deviation of each position component, m.
    pub sigma_m: f64,
    /// Standard deviation of each rotation component, rad.
    pub sigma_rad: f64,
    /// Length scale over the palm position, m.
    pub length_m: f64,
    /// Length scale over the approach axis (a chord of the unit sphere: 0.5 ≈ 29°).
    pub length_dir: f64,
}

impl ArmFieldSpec {
    /// No correlated error.
    pub fn off() -> Self {
        Self {
            sigma_m: 0.0,
            sigma_rad: 0.0,
            length_m: 0.2,
            length_dir: 0.5,
        }
    }

    /// Whether the field is zero everywhere.
    pub fn is_off(&self) -> bool {
        self.sigma_m == 0.0 && self.sigma_rad == 0.0
    }

    /// The theoretical correlation of one error component between two palm positions `d`
    /// apart at the same approach axis.
    pub fn correlation(&self, d_m: f64) -> f64 {
        (-d_m * d_m / (2.0 * self.length_m * self.length_m)).exp()
    }
}

/// One episode's draw of the field.
#[derive(Debug, Clone)]
pub struct ArmField {
    spec: ArmFieldSpec,
    omega: Vec<Vector6<f64>>,
    phase: Vec<f64>,
    /// Per feature, the weights of the six components.
    weight: Vec<Vector6<f64>>,
}

impl ArmField {
    /// Draws the field from `seed`.
    pub fn draw(spec: ArmFieldSpec, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut omega = Vec::with_capacity(FEATURES);
        let mut phase = Vec::with_capacity(FEATURES);
        let mut weight = Vec::with_capacity(FEATURES);
        for _ in 0..FEATURES {
            omega.push(Vector6::from_fn(|_, _| gaussian(&mut rng)));
            phase.push(rng.random_range(0.0..std::f64::consts::TAU));
            weight.push(Vector6::from_fn(|_, _| gaussian(&mut rng)));
        }
        Self {
            spec,
            omega,
            phase,
            weight,
        }
    }

    /// The model.
    pub fn spec(&self) -> &ArmFieldSpec {
        &self.spec
    }

    /// The error 6-vector `(δp m, δθ rad)` at a palm pose.
    pub fn error(&self, palm: &Pose<World, Palm>) -> Vector6<f64> {
        let s = self.spec;
        if s.is_off() {
            return Vector6::zeros();
        }
        let p = palm.translation() / s.length_m;
        let a = palm.rotation() * Vector3::z() / s.length_dir;
        let x = Vector6::new(p.x, p.y, p.z, a.x, a.y, a.z);
        let mut sum = Vector6::zeros();
        for ((w, b), k) in self.omega.iter().zip(&self.phase).zip(&self.weight) {
            sum += k * (w.dot(&x) + b).cos();
        }
        let norm = (2.0 / FEATURES as f64).sqrt();
        let scale = Vector6::new(
            s.sigma_m,
            s.sigma_m,
            s.sigma_m,
            s.sigma_rad,
            s.sigma_rad,
            s.sigma_rad,
        );
        sum.component_mul(&scale) * norm
    }

    /// `palm` as the arm's kinematics would report it: the error applied (rotation about the
    /// palm origin).
    pub fn apply(&self, palm: &Pose<World, Palm>) -> Pose<World, Palm> {
        if self.spec.is_off() {
            return *palm;
        }
        let e = self.error(palm);
        Pose::from_parts(
            palm.translation() + e.fixed_rows::<3>(0),
            UnitQuaternion::from_scaled_axis(e.fixed_rows::<3>(3).into_owned()) * palm.rotation(),
        )
    }

    /// The true palm whose report is `reported`, by fixed-point iteration (the field varies over
    /// tens of cm and the error is mm: each step shrinks the residual about a hundredfold).
    pub fn unapply(&self, reported: &Pose<World, Palm>) -> Pose<World, Palm> {
        if self.spec.is_off() {
            return *reported;
        }
        let mut truth = *reported;
        for _ in 0..5 {
            let e = self.error(&truth);
            truth = Pose::from_parts(
                reported.translation() - e.fixed_rows::<3>(0),
                UnitQuaternion::from_scaled_axis(-e.fixed_rows::<3>(3).into_owned())
                    * reported.rotation(),
            );
        }
        truth
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlo_core::grasp::downward_orientation;

    fn palm(x: f64, y: f64, z: f64) -> Pose<World, Palm> {
        Pose::from_parts(Vector3::new(x, y, z), downward_orientation())
    }

    /// Over many episodes' fields, the sample correlation of each error component between
    /// poses `d` apart matches `exp(−d²/2ℓ²)` within 0.05 (2 000 fields × 6 components × 4
    /// base poses: the standard error is about 0.01), and the standard deviation is σ within 5 %.
    #[test]
    fn the_field_has_the_stated_correlation_and_size() {
        let spec = ArmFieldSpec {
            sigma_m: 0.002,
            sigma_rad: 0.003,
            length_m: 0.2,
            length_dir: 0.5,
        };
        let bases = [
            palm(0.5, 0.0, 0.6),
            palm(0.6, 0.1, 0.7),
            palm(0.4, -0.1, 0.55),
            palm(0.55, 0.05, 0.8),
        ];
        let dirs = [
            Vector3::x(),
            Vector3::y(),
            Vector3::z(),
            Vector3::new(1.0, 1.0, 0.0).normalize(),
        ];
        for d in [0.05, 0.2, 0.4] {
            let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
            let (mut pos_sq, mut rot_sq, mut n) = (0.0, 0.0, 0.0);
            for seed in 0..2000u64 {
                let field = ArmField::draw(spec, seed);
                let base = bases[seed as usize % 4];
                let dir = dirs[(seed as usize / 4) % 4];
                let moved = Pose::from_parts(base.translation() + dir * d, base.rotation());
                let (a, b) = (field.error(&base), field.error(&moved));
                let scale = Vector6::new(2e-3, 2e-3, 2e-3, 3e-3, 3e-3, 3e-3);
                let (a, b) = (a.component_div(&scale), b.component_div(&scale));
                sab += a.dot(&b);
                saa += a.norm_squared();
                sbb += b.norm_squared();
                pos_sq += (a.fixed_rows::<3>(0).norm_squared()) * 4e-6;
                rot_sq += (a.fixed_rows::<3>(3).norm_squared()) * 9e-6;
                n += 3.0;
            }
            let corr = sab / (saa * sbb).sqrt();
            let expected = spec.correlation(d);
            assert!(
                (corr - expected).abs() < 0.05,
                "d = {d}: correlation {corr}, expected {expected}"
            );
            let (pos_sigma, rot_sigma) = ((pos_sq / n).sqrt(), (rot_sq / n).sqrt());
            assert!((pos_sigma / 0.002 - 1.0).abs() < 0.05, "{pos_sigma}");
            assert!((rot_sigma / 0.003 - 1.0).abs() < 0.05, "{rot_sigma}");
        }
    }

    #[test]
    fn the_field_is_fixed_within_an_episode_and_unapply_inverts_it() {
        let spec = ArmFieldSpec {
            sigma_m: 0.002,
            sigma_rad: 0.003,
            ..ArmFieldSpec::off()
        };
        let (a, b) = (ArmField::draw(spec, 5), ArmField::draw(spec, 5));
        let p = palm(0.5, 0.05, 0.62);
        assert_eq!(a.error(&p), b.error(&p));
        assert_eq!(a.error(&p), a.error(&p));
        let back = a.unapply(&a.apply(&p));
        assert!((back.translation() - p.translation()).norm() < 1e-8);
        assert!(back.rotation().angle_to(&p.rotation()) < 1e-8);
        // Off: the identity, bit for bit.
        let off = ArmField::draw(ArmFieldSpec::off(), 5);
        assert_eq!(off.apply(&p), p);
        assert_eq!(off.unapply(&p), p);
    }
}
