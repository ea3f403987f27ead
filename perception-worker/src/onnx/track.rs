//! The tracked prompt: once a spline exists, a new view is segmented by SAM 2 prompted from the
//! current 3D estimate projected into it, instead of running Grounding DINO again.
//!
//! The projection uses the frame's own capture pose and intrinsics (from its header), so the
//! prompt is made when the frame arrives and needs nothing but the latest spline state. The
//! prompt is the box around the projected curve widened by a margin (odometry and the spline's
//! own error move the DLO by a few pixels between views) and negative points beside it, where no
//! part of the curve comes near. Points *on* the projection are not sent as positive prompts:
//! the projection error is of the order of a thin DLO's width, and a positive point that misses
//! it by two pixels asks SAM 2 for the table. They serve as checkpoints instead: the mask must
//! come within half the margin of most of them, or tracking is lost.

use dlo_core::bspline::BSpline;
use dlo_core::camera::Camera;
use dlo_core::grid::Mask;
use dlo_core::pose::{CameraOptical, Pose, World};

use super::segmenter::SegmentPrompt;

/// Samples along the spline.
const SAMPLES: usize = 256;
/// Positive points along the projection.
const POSITIVES: usize = 5;
/// The share of samples that must project into the image for a prompt: below it the DLO is
/// mostly out of view and the detector is asked instead.
const MIN_VISIBLE: f64 = 0.6;

/// A prompt made from the estimate, with the checkpoints that tell whether its mask still holds
/// the DLO.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackedPrompt {
    /// What SAM 2 is given: the box and the negative points.
    pub prompt: SegmentPrompt,
    /// Points along the projected estimate (not sent to SAM 2).
    pub checkpoints: Vec<[f32; 2]>,
    /// How far from a checkpoint the mask may pass (half the margin), px.
    pub tolerance_px: f32,
}

/// The prompt for a view at `world_from_camera` of `camera`, from `spline`; `margin_px` widens
/// the box and sets how far beside the curve the negative points go. `None` when too little of
/// the spline projects into the image.
pub fn projection_prompt(
    spline: &BSpline,
    camera: &Camera,
    world_from_camera: &Pose<World, CameraOptical>,
    margin_px: f64,
) -> Option<TrackedPrompt> {
    let camera_from_world = world_from_camera.inverse();
    let (w, h) = (camera.width() as f64, camera.height() as f64);
    let (u0, u1) = spline.domain();
    let projected: Vec<[f64; 2]> = (0..SAMPLES)
        .filter_map(|i| {
            let u = u0 + (u1 - u0) * i as f64 / (SAMPLES - 1) as f64;
            let p = camera_from_world.transform_point(&spline.point(u));
            let px = camera.project(&p)?;
            (px.x >= 0.0 && px.x < w && px.y >= 0.0 && px.y < h).then_some([px.x, px.y])
        })
        .collect();
    if (projected.len() as f64) < MIN_VISIBLE * SAMPLES as f64 {
        return None;
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &projected {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let box_px = [
        (lo[0] - margin_px).max(0.0) as f32,
        (lo[1] - margin_px).max(0.0) as f32,
        (hi[0] + margin_px).min(w) as f32,
        (hi[1] + margin_px).min(h) as f32,
    ];
    let n = projected.len();
    let mut positive = Vec::with_capacity(POSITIVES);
    let mut negative = Vec::with_capacity(2 * POSITIVES);
    for k in 0..POSITIVES {
        // evenly along the visible curve, away from its ends
        let i = ((k as f64 + 0.5) / POSITIVES as f64 * n as f64) as usize;
        let p = projected[i.min(n - 1)];
        positive.push([p[0] as f32, p[1] as f32]);
        let (a, b) = (
            projected[i.saturating_sub(2)],
            projected[(i + 2).min(n - 1)],
        );
        let (tx, ty) = (b[0] - a[0], b[1] - a[1]);
        let len = tx.hypot(ty);
        if len < 1e-9 {
            continue;
        }
        let (nx, ny) = (-ty / len, tx / len);
        for side in [-1.0, 1.0] {
            let q = [
                p[0] + side * 3.0 * margin_px * nx,
                p[1] + side * 3.0 * margin_px * ny,
            ];
            let inside = q[0] >= 0.0 && q[0] < w && q[1] >= 0.0 && q[1] < h;
            let clear = projected
                .iter()
                .all(|c| (c[0] - q[0]).hypot(c[1] - q[1]) > 2.0 * margin_px);
            if inside && clear {
                negative.push([q[0] as f32, q[1] as f32]);
            }
        }
    }
    Some(TrackedPrompt {
        prompt: SegmentPrompt {
            box_px,
            positive: Vec::new(),
            negative,
        },
        checkpoints: positive,
        tolerance_px: (margin_px / 2.0) as f32,
    })
}

/// Whether `mask` still holds the tracked DLO: at least half of the checkpoints (on the
/// projected estimate) have a mask pixel within the tolerance. Otherwise tracking is lost and
/// the detector is asked.
pub fn holds(mask: &Mask, tracked: &TrackedPrompt) -> bool {
    if tracked.checkpoints.is_empty() {
        return mask.count() > 0;
    }
    let r = tracked.tolerance_px.max(0.0);
    let ri = r.ceil() as i64;
    let near = |p: &[f32; 2]| {
        let (cu, cv) = (p[0].round() as i64, p[1].round() as i64);
        (-ri..=ri).any(|dv| {
            (-ri..=ri).any(|du| {
                (du * du + dv * dv) as f32 <= r * r
                    && mask.contains(cu + du, cv + dv)
                    && *mask.at((cu + du) as usize, (cv + dv) as usize)
            })
        })
    };
    let on = tracked.checkpoints.iter().filter(|p| near(p)).count();
    2 * on >= tracked.checkpoints.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use dlo_core::camera::Distortion;
    use nalgebra::Point3;

    fn camera() -> Camera {
        Camera::new(640, 480, 500.0, 500.0, 320.0, 240.0, Distortion::default()).unwrap()
    }

    /// Looking straight down from 0.5 m above the origin: x right, y down in the image.
    fn above() -> Pose<World, CameraOptical> {
        // optical z down (-Z world), x along +X world, y along -Y world
        Pose::from_translation_xyzw([0.0, 0.0, 0.5], [1.0, 0.0, 0.0, 0.0]).unwrap()
    }

    fn line(x0: f64, x1: f64) -> BSpline {
        let pts = (0..6)
            .map(|i| Point3::new(x0 + (x1 - x0) * i as f64 / 5.0, 0.0, 0.0))
            .collect();
        BSpline::clamped_uniform(pts).unwrap()
    }

    #[test]
    fn a_line_gives_its_box_points_on_it_and_negatives_beside_it() {
        // x in [-0.1, 0.1] m at 0.5 m: u = 320 ± 100 px, v = 240.
        let t = projection_prompt(&line(-0.1, 0.1), &camera(), &above(), 10.0).unwrap();
        let p = &t.prompt;
        let b = p.box_px;
        assert!(
            (b[0] - 210.0).abs() < 0.5 && (b[2] - 430.0).abs() < 0.5,
            "{b:?}"
        );
        assert!(
            (b[1] - 230.0).abs() < 0.5 && (b[3] - 250.0).abs() < 0.5,
            "{b:?}"
        );
        assert!(p.positive.is_empty(), "no positive points are sent");
        assert_eq!(t.checkpoints.len(), POSITIVES);
        assert_eq!(t.tolerance_px, 5.0);
        for q in &t.checkpoints {
            assert!(
                (q[1] - 240.0).abs() < 0.5 && (220.0..=420.0).contains(&q[0]),
                "{q:?}"
            );
        }
        assert_eq!(p.negative.len(), 2 * POSITIVES);
        for q in &p.negative {
            assert!(((q[1] - 240.0).abs() - 30.0).abs() < 0.5, "{q:?}");
        }
    }

    #[test]
    fn a_spline_mostly_out_of_view_gives_no_prompt() {
        // x in [0.2, 0.9] m: only the first ~15 % projects into the 640-px image
        assert!(projection_prompt(&line(0.2, 0.9), &camera(), &above(), 10.0).is_none());
    }

    #[test]
    fn tracking_holds_when_the_points_are_on_the_mask() {
        let p = projection_prompt(&line(-0.1, 0.1), &camera(), &above(), 10.0).unwrap();
        // A 3-px DLO 4 px beside the projection (within the 5-px tolerance): held.
        let thin = Mask::from_fn(640, 480, |u, v| {
            (200..440).contains(&u) && (243..246).contains(&v)
        });
        assert!(holds(&thin, &p));
        // 8 px beside it: lost.
        let off = Mask::from_fn(640, 480, |u, v| {
            (200..440).contains(&u) && (248..251).contains(&v)
        });
        assert!(!holds(&off, &p));
        let elsewhere = Mask::from_fn(640, 480, |_, v| v > 400);
        assert!(!holds(&elsewhere, &p));
    }
}
