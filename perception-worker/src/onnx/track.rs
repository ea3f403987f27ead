//! The tracked prompt: once a spline exists, a new view is segmented by SAM 2 prompted from the
//! current 3D estimate projected into it, instead of running Grounding DINO again.
//!
//! The projection uses the frame's own capture pose and intrinsics (from its header), so the
//! prompt is made when the frame arrives and needs nothing but the latest spline state. The
//! prompt is the box around the projected curve widened by a margin (odometry and the spline's
//! own error move the DLO by a few pixels between views), positive points spread along the
//! projection and negative points beside it, where no part of the curve comes near.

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

/// The prompt for a view at `world_from_camera` of `camera`, from `spline`; `margin_px` widens
/// the box and sets how far beside the curve the negative points go. `None` when too little of
/// the spline projects into the image.
pub fn projection_prompt(
    spline: &BSpline,
    camera: &Camera,
    world_from_camera: &Pose<World, CameraOptical>,
    margin_px: f64,
) -> Option<SegmentPrompt> {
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
    Some(SegmentPrompt {
        box_px,
        positive,
        negative,
    })
}

/// Whether `mask` still holds the tracked DLO: at least half of the prompt's positive points
/// (which lie on the projected estimate) fall on the mask. Otherwise tracking is lost and the
/// detector is asked.
pub fn holds(mask: &Mask, prompt: &SegmentPrompt) -> bool {
    if prompt.positive.is_empty() {
        return mask.count() > 0;
    }
    let on = prompt
        .positive
        .iter()
        .filter(|p| {
            let (u, v) = (p[0] as usize, p[1] as usize);
            mask.get(u, v).copied().unwrap_or(false)
        })
        .count();
    2 * on >= prompt.positive.len()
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
        let p = projection_prompt(&line(-0.1, 0.1), &camera(), &above(), 10.0).unwrap();
        let b = p.box_px;
        assert!(
            (b[0] - 210.0).abs() < 0.5 && (b[2] - 430.0).abs() < 0.5,
            "{b:?}"
        );
        assert!(
            (b[1] - 230.0).abs() < 0.5 && (b[3] - 250.0).abs() < 0.5,
            "{b:?}"
        );
        assert_eq!(p.positive.len(), POSITIVES);
        for q in &p.positive {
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
        let mut mask = Mask::filled(640, 480, false);
        for u in 200..440 {
            for v in 236..244 {
                mask.set(u, v, true);
            }
        }
        assert!(holds(&mask, &p));
        let elsewhere = Mask::from_fn(640, 480, |_, v| v > 400);
        assert!(!holds(&elsewhere, &p));
    }
}
