//! Which images of a recording are the look-and-move views: those taken with the camera at
//! rest, one per stop.
//!
//! The camera streams all the time, during the moves too; the method wants one view per stop,
//! taken once the arm has settled. The test is on the camera's pose in the world (TF's
//! `map → camera` over time), not on the images: an image at stamp `t` is *settled* when, over
//! the whole window `[t − window, t]`, the camera stayed within `max_speed · window` (translation)
//! and `max_rate · window` (rotation) of its pose at `t`, i.e. it moved at a mean speed below the
//! thresholds. The pose is sampled every [`SAMPLE_STEP_NS`] across the window (TF interpolated
//! between its samples, so a 50–100 Hz TF is seen at its own resolution).
//!
//! Measuring the extent over a window rather than the speed between neighbouring samples makes
//! the test blind to TF's jitter: the HSR's joint encoders quantise the arm, so a camera at rest
//! jitters by about one count (≈ 0.05 mm and 0.005° at the hand), which between two samples
//! 10 ms apart reads as ≈ 5 mm/s but over a 0.5 s window as ≈ 0.1 mm/s. The defaults
//! ([`RestThresholds::default`]: 2 mm/s, 0.2°/s over 0.5 s, i.e. the camera within 1 mm and 0.1°
//! for half a second) sit ten times above that jitter and far below a move's speeds (a
//! 10 cm move in 1.5 s averages 67 mm/s; a minimum-jerk move's last millimetre of 10 cm takes
//! ≈ 0.15 s, so the first settled image comes ≈ 0.35 s after the arm stops).
//!
//! A stop is a run of consecutive settled images; its first image is the view (the camera has
//! just settled: the earliest sharp image of the stop), the others are counted, not used. An
//! image whose window cannot be sampled (TF missing for part of it) is not settled, and like
//! an image in motion it ends a stop: a doubtful view is kept as a separate one rather than
//! lost.

use nalgebra::Isometry3;

/// How often the pose is sampled across a window.
pub const SAMPLE_STEP_NS: i64 = 10_000_000;

/// When the camera counts as at rest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RestThresholds {
    /// The highest mean translation speed over the window (m/s).
    pub max_speed_m_s: f64,
    /// The highest mean rotation rate over the window (rad/s).
    pub max_rate_rad_s: f64,
    /// The window before an image that must be at rest (ns).
    pub window_ns: i64,
}

impl Default for RestThresholds {
    /// 2 mm/s and 0.2°/s over 0.5 s (see the module documentation for why).
    fn default() -> Self {
        RestThresholds {
            max_speed_m_s: 0.002,
            max_rate_rad_s: 0.2_f64.to_radians(),
            window_ns: 500_000_000,
        }
    }
}

impl RestThresholds {
    /// The first invalid value and why.
    pub fn invalid(&self) -> Option<String> {
        if !(self.max_speed_m_s.is_finite() && self.max_speed_m_s > 0.0) {
            return Some(format!(
                "the speed threshold must be > 0 (got {} m/s)",
                self.max_speed_m_s
            ));
        }
        if !(self.max_rate_rad_s.is_finite() && self.max_rate_rad_s > 0.0) {
            return Some(format!(
                "the rotation threshold must be > 0 (got {} rad/s)",
                self.max_rate_rad_s
            ));
        }
        if self.window_ns < SAMPLE_STEP_NS {
            return Some(format!(
                "the rest window must be at least {} ms (got {} ms)",
                SAMPLE_STEP_NS / 1_000_000,
                self.window_ns as f64 / 1e6
            ));
        }
        None
    }

    fn holds(&self, e: &Extent) -> bool {
        let w = self.window_ns as f64 * 1e-9;
        e.translation_m <= self.max_speed_m_s * w && e.rotation_rad <= self.max_rate_rad_s * w
    }
}

/// How far the camera strayed within a window from its pose at the window's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    /// The largest distance (m).
    pub translation_m: f64,
    /// The largest rotation angle (rad).
    pub rotation_rad: f64,
}

/// The camera's motion over `[stamp − window, stamp]`, from `world_from_camera` sampled every
/// [`SAMPLE_STEP_NS`] back from the stamp (and at the window's start); the first failed lookup
/// is returned as it is.
pub fn extent_before<E>(
    stamp_ns: i64,
    window_ns: i64,
    world_from_camera: &impl Fn(i64) -> Result<Isometry3<f64>, E>,
) -> Result<Extent, E> {
    let at_stamp = world_from_camera(stamp_ns)?;
    let mut extent = Extent {
        translation_m: 0.0,
        rotation_rad: 0.0,
    };
    let start = stamp_ns.saturating_sub(window_ns);
    let mut t = stamp_ns;
    while t > start {
        t = (t - SAMPLE_STEP_NS).max(start);
        let pose = world_from_camera(t)?;
        let d = (pose.translation.vector - at_stamp.translation.vector).norm();
        let a = pose.rotation.angle_to(&at_stamp.rotation);
        extent.translation_m = extent.translation_m.max(d);
        extent.rotation_rad = extent.rotation_rad.max(a);
    }
    Ok(extent)
}

/// What became of one image.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict<E> {
    /// The first settled image of a stop: a view, with its pose at the stamp.
    View(Isometry3<f64>),
    /// Settled, but not the first of its stop.
    SameStop,
    /// The camera moved within the window before it.
    Moving(Extent),
    /// The pose at the image's stamp is unknown (the lookup's error): skipped.
    NoPose(E),
    /// The pose at the stamp is known, but not across the whole window before it (the lookup's
    /// error at the first sample that failed).
    WindowUnknown(E),
}

/// The verdict on each image, given the images' stamps in time order.
pub fn select<E>(
    stamps_ns: &[i64],
    thresholds: &RestThresholds,
    world_from_camera: &impl Fn(i64) -> Result<Isometry3<f64>, E>,
) -> Vec<Verdict<E>> {
    let mut in_stop = false;
    stamps_ns
        .iter()
        .map(|&stamp| {
            let pose = match world_from_camera(stamp) {
                Ok(p) => p,
                Err(e) => {
                    in_stop = false;
                    return Verdict::NoPose(e);
                }
            };
            match extent_before(stamp, thresholds.window_ns, world_from_camera) {
                Err(e) => {
                    in_stop = false;
                    Verdict::WindowUnknown(e)
                }
                Ok(extent) if !thresholds.holds(&extent) => {
                    in_stop = false;
                    Verdict::Moving(extent)
                }
                Ok(_) if in_stop => Verdict::SameStop,
                Ok(_) => {
                    in_stop = true;
                    Verdict::View(pose)
                }
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    const MS: i64 = 1_000_000;

    /// The camera along x: at rest at 0 until 1 s, moving at 0.1 m/s until 2 s, at rest at
    /// 0.1 m after; no pose before 0 or after 4 s.
    fn path(t: i64) -> Result<Isometry3<f64>, &'static str> {
        if !(0..=4000 * MS).contains(&t) {
            return Err("no TF");
        }
        let s = ((t - 1000 * MS) as f64 / 1e9).clamp(0.0, 1.0);
        Ok(Isometry3::from_parts(
            Translation3::new(0.1 * s, 0.0, 0.0),
            UnitQuaternion::identity(),
        ))
    }

    #[test]
    fn the_extent_is_the_largest_distance_from_the_pose_at_the_stamp() {
        // 1.5 s looking back 0.5 s: from 0.05 m at 1.5 s down to 0 at 1.0 s.
        let e = extent_before(1500 * MS, 500 * MS, &path).unwrap();
        assert!((e.translation_m - 0.05).abs() < 1e-12, "{e:?}");
        assert_eq!(e.rotation_rad, 0.0);
        let e = extent_before(3000 * MS, 500 * MS, &path).unwrap();
        assert_eq!(e.translation_m, 0.0);
        // A rotation about z at 1°/s, over a window of 0.5 s: 0.5°.
        let turn = |t: i64| -> Result<Isometry3<f64>, ()> {
            Ok(Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(
                    &Vector3::z_axis(),
                    (t as f64 / 1e9) * 1f64.to_radians(),
                ),
            ))
        };
        let e = extent_before(2000 * MS, 500 * MS, &turn).unwrap();
        assert!(
            (e.rotation_rad - 0.5f64.to_radians()).abs() < 1e-12,
            "{e:?}"
        );
        // A window reaching before the first pose fails with the lookup's error.
        assert_eq!(extent_before(300 * MS, 500 * MS, &path), Err("no TF"));
    }

    #[test]
    fn one_view_per_stop_the_first_settled_image() {
        // 10 Hz from -0.2 s to 4.2 s.
        let stamps: Vec<i64> = (-2..=42).map(|k| k * 100 * MS).collect();
        let v = select(&stamps, &RestThresholds::default(), &path);
        let views: Vec<i64> = stamps
            .iter()
            .zip(&v)
            .filter(|(_, v)| matches!(v, Verdict::View(_)))
            .map(|(s, _)| *s / MS)
            .collect();
        // The first stop settles once 0.5 s of TF lie behind the image; the second 0.5 s after
        // the move ends.
        assert_eq!(views, [500, 2500]);
        let at = |ms: i64| &v[stamps.iter().position(|&s| s == ms * MS).unwrap()];
        assert_eq!(at(-100), &Verdict::NoPose("no TF"));
        assert_eq!(at(200), &Verdict::WindowUnknown("no TF"));
        assert_eq!(at(900), &Verdict::SameStop);
        assert!(matches!(at(1300), Verdict::Moving(_)));
        // 2.4 s: the window reaches back into the move's last 0.1 s.
        assert!(matches!(at(2400), Verdict::Moving(_)));
        assert_eq!(at(4000), &Verdict::SameStop);
        assert_eq!(at(4100), &Verdict::NoPose("no TF"));
        match at(2500) {
            Verdict::View(p) => assert!((p.translation.x - 0.1).abs() < 1e-12),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn jitter_below_the_thresholds_is_rest_and_a_slow_creep_above_them_is_not() {
        // ±0.05 mm and ±0.005° alternating every 10 ms: the HSR's encoder jitter at rest.
        let jitter = |t: i64| -> Result<Isometry3<f64>, ()> {
            let sign = if (t / (10 * MS)) % 2 == 0 { 1.0 } else { -1.0 };
            Ok(Isometry3::from_parts(
                Translation3::new(5e-5 * sign, -5e-5 * sign, 0.0),
                UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.005f64.to_radians() * sign),
            ))
        };
        let th = RestThresholds::default();
        let stamps: Vec<i64> = (10..20).map(|k| k * 100 * MS + 3 * MS).collect();
        let v = select(&stamps, &th, &jitter);
        assert!(matches!(v[0], Verdict::View(_)), "{:?}", v[0]);
        assert!(v[1..].iter().all(|v| *v == Verdict::SameStop));
        // 3 mm/s: above 2 mm/s.
        let creep = |t: i64| -> Result<Isometry3<f64>, ()> {
            Ok(Isometry3::from_parts(
                Translation3::new(0.003 * t as f64 / 1e9, 0.0, 0.0),
                UnitQuaternion::identity(),
            ))
        };
        assert!(select(&stamps, &th, &creep)
            .iter()
            .all(|v| matches!(v, Verdict::Moving(_))));
    }

    #[test]
    fn bad_thresholds_are_named() {
        let ok = RestThresholds::default();
        assert_eq!(ok.invalid(), None);
        let bad = RestThresholds {
            max_speed_m_s: 0.0,
            ..ok
        };
        assert!(bad.invalid().unwrap().contains("speed"));
        let bad = RestThresholds { window_ns: 1, ..ok };
        assert!(bad.invalid().unwrap().contains("window"));
    }
}
