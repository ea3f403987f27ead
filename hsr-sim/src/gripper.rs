//! The grasp success model (docs/method.md, "The simulator"): does the HSR's parallel gripper, closing at
//! the true palm pose, catch the DLO?
//!
//! # Gripper numbers
//! - fingertips 83 mm below `hand_palm_link` along the palm z axis (thesis 5.3);
//! - opening between the fingertips before closing: 100 mm (the HSR hand opens to about 135 mm;
//!   the thesis does not say how far it was opened, 100 mm leaves room beside the table edge);
//! - finger pad width along the palm x axis: 20 mm, 12 mm thick along palm y;
//! - the arm's give: fingertips pressed `d` into the table push with `k·d`, k = 2000 N/m (the arm's
//!   and the fingers' springs with the table, [`crate::contact::CONTACT_STIFFNESS_N_PER_M`]);
//!   light contact is allowed (thesis 5.5), a force beyond 20 N is excessive and the closure is
//!   aborted — 10 mm of give. 20 N is the ros-adapter's own contact limit
//!   (`[ros] max_contact_force_n`), above the arm's rated payload (1.2 kg, 11.8 N);
//! - the fingers straddle the DLO when its tangent is within 50° of the palm x axis (the fingers
//!   close along palm y).
//!
//! # The rule
//! At closure the fingertip centre `T` is `[0, 0, 83 mm]` in the palm frame. The grasp succeeds when
//! 1. `T` is no more than [`Gripper::compliance_m`] (10 mm) below the table top,
//! 2. some centreline point `P` of a strand lies between the fingers: `|x| ≤ 10 mm + r` and
//!    `|y| ≤ 50 mm − r` in the palm frame (r the strand radius), with its height such that the
//!    fingertips reach below its top (`T.z ≤ P.z + r`, world),
//! 3. the strand's tangent at `P` is within 50° of the palm x axis (in the table plane).
//!
//! The first point satisfying 2 and 3 closest to the finger centre is reported.

use dlo_core::pose::{Palm, Pose, World};
use nalgebra::Vector3;

use crate::layout::Scene;

/// The gripper's numbers (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gripper {
    /// Fingertip centre below `hand_palm_link`, m.
    pub fingertip_offset_m: f64,
    /// Opening between the fingertips, m.
    pub opening_m: f64,
    /// Pad width along palm x, m.
    pub pad_width_m: f64,
    /// Pad thickness along palm y (outwards from the opening), m: what the open fingertips land
    /// on in a contact-guarded descent.
    pub pad_thickness_m: f64,
    /// The stiffness with which the table pushes back on pressed fingertips, N/m.
    pub press_stiffness_n_per_m: f64,
    /// The largest press force before the closure is aborted, N.
    pub max_press_force_n: f64,
    /// Largest angle between the DLO tangent and the palm x axis, rad.
    pub max_yaw_error_rad: f64,
}

impl Default for Gripper {
    fn default() -> Self {
        Self {
            fingertip_offset_m: 0.083,
            opening_m: 0.100,
            pad_width_m: 0.020,
            pad_thickness_m: 0.012,
            press_stiffness_n_per_m: crate::contact::CONTACT_STIFFNESS_N_PER_M,
            max_press_force_n: 20.0,
            max_yaw_error_rad: 50f64.to_radians(),
        }
    }
}

/// Why a grasp failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum GraspFailure {
    /// The fingertips would press into the table: the closure is aborted.
    TableCollision,
    /// No part of the DLO lies between the fingers.
    Missed,
    /// The DLO is between the fingers but the fingertips stay above it.
    TooHigh,
    /// The DLO runs along the closing direction: the fingers do not straddle it.
    YawError,
}

impl GraspFailure {
    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            GraspFailure::TableCollision => "table collision",
            GraspFailure::Missed => "missed",
            GraspFailure::TooHigh => "too high",
            GraspFailure::YawError => "yaw error",
        }
    }
}

/// What happened at closure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspOutcome {
    /// `None` when the DLO was caught.
    pub failure: Option<GraspFailure>,
    /// Fingertip centre height above the table top, m (negative: pressed into it).
    pub tip_height_m: f64,
    /// Distance across the fingers (palm y) to the nearest centreline point between the pads, m
    /// (infinite when none).
    pub lateral_m: f64,
    /// Angle between the DLO tangent there and the palm x axis, rad (NaN when none).
    pub yaw_error_rad: f64,
}

impl GraspOutcome {
    /// Whether the grasp succeeded.
    pub fn success(&self) -> bool {
        self.failure.is_none()
    }

    /// The verdict as a code for shared memory (`SimTruth::grasp_code`): 1 success, 2 table
    /// collision, 3 missed, 4 too high, 5 yaw error.
    pub fn code(&self) -> u32 {
        match self.failure {
            None => 1,
            Some(GraspFailure::TableCollision) => 2,
            Some(GraspFailure::Missed) => 3,
            Some(GraspFailure::TooHigh) => 4,
            Some(GraspFailure::YawError) => 5,
        }
    }

    /// The name of a [`GraspOutcome::code`]: `success` or the failure; `None` for other values.
    pub fn code_name(code: u32) -> Option<&'static str> {
        match code {
            1 => Some("success"),
            2 => Some(GraspFailure::TableCollision.name()),
            3 => Some(GraspFailure::Missed.name()),
            4 => Some(GraspFailure::TooHigh.name()),
            5 => Some(GraspFailure::YawError.name()),
            _ => None,
        }
    }
}

impl Gripper {
    /// How far the fingertips may press into the table before the force is excessive, m.
    pub fn compliance_m(&self) -> f64 {
        self.max_press_force_n / self.press_stiffness_n_per_m
    }

    /// The height (world z, m) of the first thing the open fingertips at `world_from_palm` meet
    /// when the palm descends straight down: the table top, or a strand's top under a finger pad
    /// (a DLO crossing under a fingertip stops a contact-guarded descent early).
    pub fn surface_under_fingertips(
        &self,
        world_from_palm: &Pose<World, Palm>,
        scene: &Scene,
    ) -> f64 {
        let palm_from_world = world_from_palm.inverse();
        let inner = self.opening_m / 2.0;
        let mut top = scene.table.height_m;
        for strand in &scene.strands {
            let r = strand.radius_m();
            for c in &strand.centreline {
                let p = palm_from_world.transform_point(c);
                let under_pad = p.x.abs() <= self.pad_width_m / 2.0 + r
                    && p.y.abs() >= inner - r
                    && p.y.abs() <= inner + self.pad_thickness_m + r;
                if under_pad {
                    top = top.max(c.z + r);
                }
            }
        }
        top
    }

    /// Closes the gripper at the true palm pose `world_from_palm` over `scene`.
    pub fn close(&self, world_from_palm: &Pose<World, Palm>, scene: &Scene) -> GraspOutcome {
        let tip = world_from_palm.transform_point(&nalgebra::Point3::new(
            0.0,
            0.0,
            self.fingertip_offset_m,
        ));
        let tip_height_m = tip.z - scene.table.height_m;
        let palm_from_world = world_from_palm.inverse();
        let x_axis = world_from_palm.rotation() * Vector3::x();
        let x_plane = Vector3::new(x_axis.x, x_axis.y, 0.0);
        let mut best: Option<(f64, f64, bool)> = None; // (|y|, yaw error, reaches below top)
        let mut any_between = false;
        for strand in &scene.strands {
            let r = strand.radius_m();
            let c = &strand.centreline;
            for i in 0..c.len() {
                let p = palm_from_world.transform_point(&c[i]);
                if p.x.abs() > self.pad_width_m / 2.0 + r || p.y.abs() > self.opening_m / 2.0 - r {
                    continue;
                }
                any_between = true;
                let t = c[(i + 1).min(c.len() - 1)] - c[i.saturating_sub(1)];
                let t = Vector3::new(t.x, t.y, 0.0);
                let cos = (t.dot(&x_plane) / (t.norm() * x_plane.norm()).max(1e-12)).abs();
                let yaw_error = cos.clamp(0.0, 1.0).acos();
                let reaches = tip.z <= c[i].z + r;
                let key = p.y.abs();
                let better = best.is_none_or(|(y, e, reach)| {
                    // Prefer a catchable point, then the nearest to the finger centre.
                    let ok = yaw_error <= self.max_yaw_error_rad && reaches;
                    let best_ok = e <= self.max_yaw_error_rad && reach;
                    (ok && !best_ok) || (ok == best_ok && key < y)
                });
                if better {
                    best = Some((key, yaw_error, reaches));
                }
            }
        }
        let (lateral_m, yaw_error_rad, reaches) = best.unwrap_or((f64::INFINITY, f64::NAN, false));
        let failure = if tip_height_m < -self.compliance_m() {
            Some(GraspFailure::TableCollision)
        } else if !any_between {
            Some(GraspFailure::Missed)
        } else if yaw_error_rad > self.max_yaw_error_rad {
            Some(GraspFailure::YawError)
        } else if !reaches {
            Some(GraspFailure::TooHigh)
        } else {
            None
        };
        GraspOutcome {
            failure,
            tip_height_m,
            lateral_m,
            yaw_error_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{DloKind, Layout, SceneSpec, Texture};
    use crate::scene::Dlo;
    use dlo_core::grasp::downward_orientation;
    use nalgebra::{Point3, UnitQuaternion};

    /// A straight cable along world x at y = 0 on the table.
    fn straight_scene() -> Scene {
        let mut scene = Scene::generate(SceneSpec {
            kind: DloKind::Cable,
            texture: Texture::Black,
            layout: Layout::Arc,
            seed: 1,
        });
        let z = scene.table.height_m + 0.00375;
        scene.strands = vec![Dlo {
            centreline: (0..=400)
                .map(|i| Point3::new(0.4 + i as f64 * 0.001, 0.0, z))
                .collect(),
            diameter_m: 0.0075,
        }];
        scene
    }

    fn palm_at(x: f64, y: f64, tip_z: f64, yaw: f64) -> Pose<World, Palm> {
        let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw) * downward_orientation();
        Pose::from_parts(Vector3::new(x, y, tip_z + 0.083), q)
    }

    #[test]
    fn the_rule_of_the_module_docs() {
        let scene = straight_scene();
        let g = Gripper::default();
        let top = scene.table.height_m;
        let ok = g.close(&palm_at(0.6, 0.0, top + 0.002, 0.0), &scene);
        assert!(ok.success(), "{ok:?}");
        assert!(ok.lateral_m < 1e-9);
        // Heights: −10 mm (20 N at 2000 N/m) is allowed, −10.1 mm collides; above the top of the
        // cable (7.5 mm) misses.
        assert!((g.compliance_m() - 0.010).abs() < 1e-15);
        assert!(g
            .close(&palm_at(0.6, 0.0, top - 0.0099, 0.0), &scene)
            .success());
        assert_eq!(
            g.close(&palm_at(0.6, 0.0, top - 0.0101, 0.0), &scene)
                .failure,
            Some(GraspFailure::TableCollision)
        );
        assert!(g
            .close(&palm_at(0.6, 0.0, top + 0.0074, 0.0), &scene)
            .success());
        assert_eq!(
            g.close(&palm_at(0.6, 0.0, top + 0.0080, 0.0), &scene)
                .failure,
            Some(GraspFailure::TooHigh)
        );
        // Across the fingers: 46 mm off still caught (50 − r), 47 mm not.
        assert!(g.close(&palm_at(0.6, 0.046, top, 0.0), &scene).success());
        assert_eq!(
            g.close(&palm_at(0.6, 0.047, top, 0.0), &scene).failure,
            Some(GraspFailure::Missed)
        );
        // Yaw: 45° fine, 60° not; the sign and a half turn do not matter.
        for yaw in [45f64, -45.0, 180.0] {
            assert!(g
                .close(&palm_at(0.6, 0.0, top, yaw.to_radians()), &scene)
                .success());
        }
        assert_eq!(
            g.close(&palm_at(0.6, 0.0, top, 60f64.to_radians()), &scene)
                .failure,
            Some(GraspFailure::YawError)
        );
        // Beyond the cable's end: missed.
        assert_eq!(
            g.close(&palm_at(0.85, 0.0, top, 0.0), &scene).failure,
            Some(GraspFailure::Missed)
        );
    }
}
