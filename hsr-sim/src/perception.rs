//! Perception errors on top of the exact ground truth, for running without the ONNX models:
//! ragged mask boundaries, gaps (where a transparent tube vanishes into the background),
//! false-positive blobs, and odometry-like errors of the reported camera poses.
//!
//! All deterministic for a seed. This is the first cut that the robustness checks of the
//! reconstruction use; the full per-texture perception model comes with the scenario matrix.

use dlo_core::grid::Mask;
use dlo_core::pose::{CameraOptical, Pose, World};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How much to disturb masks and poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseSpec {
    /// Probability that a boundary pixel flips (ragged edge).
    pub boundary_flip: f64,
    /// Gaps cut across the DLO per view.
    pub gaps: usize,
    /// Gap length along the DLO (px).
    pub gap_px: f64,
    /// False-positive blobs per view.
    pub blobs: usize,
    /// Standard deviation of the reported positions (m); the first frame is exact.
    pub position_sigma_m: f64,
    /// Standard deviation of the reported orientations (rad); the first frame is exact.
    pub rotation_sigma_rad: f64,
}

impl NoiseSpec {
    /// Moderate errors: ragged edges, one gap, one blob per view, 1 mm / 0.1° pose noise.
    pub fn moderate() -> Self {
        Self {
            boundary_flip: 0.3,
            gaps: 1,
            gap_px: 10.0,
            blobs: 1,
            position_sigma_m: 0.001,
            rotation_sigma_rad: 0.1f64.to_radians(),
        }
    }
}

/// A standard normal draw (Box–Muller on the reproducible ChaCha stream).
pub fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; the ChaCha stream keeps it reproducible.
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Sets the pixels within `r` of `(cu, cv)` to `value`.
pub(crate) fn disc(mask: &mut Mask, cu: f64, cv: f64, r: f64, value: bool) {
    let (w, h) = (mask.width() as i64, mask.height() as i64);
    let ri = r.ceil() as i64;
    for dv in -ri..=ri {
        for du in -ri..=ri {
            let (u, v) = (cu.round() as i64 + du, cv.round() as i64 + dv);
            if (du * du + dv * dv) as f64 <= r * r && u >= 0 && v >= 0 && u < w && v < h {
                mask.set(u as usize, v as usize, value);
            }
        }
    }
}

/// Disturbs `mask` as `spec` says; `seed` makes it reproducible per view.
pub fn disturb_mask(mask: &Mask, spec: &NoiseSpec, seed: u64) -> Mask {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = mask.clone();
    let fg: Vec<(usize, usize)> = mask.foreground().collect();
    if fg.is_empty() {
        return out;
    }
    // Ragged boundary.
    let (w, h) = (mask.width(), mask.height());
    for v in 0..h {
        for u in 0..w {
            let here = *mask.at(u, v);
            let boundary = [(0i64, -1i64), (1, 0), (0, 1), (-1, 0)]
                .iter()
                .any(|(du, dv)| {
                    let (x, y) = (u as i64 + du, v as i64 + dv);
                    mask.contains(x, y) && *mask.at(x as usize, y as usize) != here
                });
            if boundary && rng.random_bool(spec.boundary_flip.clamp(0.0, 1.0)) {
                out.set(u, v, !here);
            }
        }
    }
    // Gaps: erase a disc around a random DLO pixel.
    for _ in 0..spec.gaps {
        let (u, v) = fg[rng.random_range(0..fg.len())];
        disc(&mut out, u as f64, v as f64, spec.gap_px / 2.0, false);
    }
    // Blobs near the DLO.
    for _ in 0..spec.blobs {
        let (u, v) = fg[rng.random_range(0..fg.len())];
        let (du, dv) = (rng.random_range(-60.0..60.0), rng.random_range(-60.0..60.0));
        let r = rng.random_range(3.0..7.0);
        disc(&mut out, u as f64 + du, v as f64 + dv, r, true);
    }
    out
}

/// The pose the robot reports for a true camera pose: Gaussian position and orientation errors.
pub fn disturb_pose(
    pose: &Pose<World, CameraOptical>,
    spec: &NoiseSpec,
    rng: &mut ChaCha8Rng,
) -> Pose<World, CameraOptical> {
    let dt = Vector3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * spec.position_sigma_m;
    let dr = Vector3::new(gaussian(rng), gaussian(rng), gaussian(rng)) * spec.rotation_sigma_rad;
    Pose::from_parts(
        pose.translation() + dt,
        UnitQuaternion::from_scaled_axis(dr) * pose.rotation(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlo_core::grid::Grid;

    #[test]
    fn disturbance_is_reproducible_and_local() {
        let mask = Grid::from_fn(200, 100, |u, v| {
            (20..180).contains(&u) && (45..55).contains(&v)
        });
        let spec = NoiseSpec::moderate();
        let a = disturb_mask(&mask, &spec, 7);
        assert_eq!(a, disturb_mask(&mask, &spec, 7));
        assert_ne!(a, disturb_mask(&mask, &spec, 8));
        // Most of the mask survives; the changes are bounded.
        let kept = mask.foreground().filter(|&(u, v)| *a.at(u, v)).count();
        assert!(kept as f64 > 0.6 * mask.count() as f64);
        let added = a.foreground().filter(|&(u, v)| !*mask.at(u, v)).count();
        assert!(added < mask.count() / 2);
    }
}
