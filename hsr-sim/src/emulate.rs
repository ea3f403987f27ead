//! Perception emulation for running without the ONNX models: what Grounded SAM 2 and Depth
//! Anything V2 would report for a rendered view, derived from the exact ground truth with
//! realistic, configurable errors.
//!
//! # The mask (Grounded SAM 2)
//! Starting from the exact strand mask of a [`SceneView`]:
//! - **gaps** where a transparent tube vanishes into the background: intervals of arc length
//!   along each strand (the renderer knows which strand point every pixel shows) whose pixels are
//!   dropped, a Poisson number per metre of strand, each `gap_mm` long;
//! - **missed ends**: each end of each strand is lost over a random length up to `missed_end_mm`
//!   with probability `missed_end_prob` (the segmenter stops short of thin ends);
//! - **boundary noise**: the mask boundary moves in and out by a smooth random field of amplitude
//!   `boundary_px` (value noise on a 12-px lattice), as a segmenter's edges wobble — not
//!   independent pixel flips, which no segmentation network produces;
//! - **false positives**: a Poisson number of blobs (discs of `blob_px` radius) near the DLO,
//!   where the background has DLO-like patches (the patterned cloth);
//! - **attachments** (drip chamber, roller clamps) joined to the mask with probability
//!   `attachment_prob` per view;
//! - **no detection** at all with probability `miss_prob` per view (an empty mask).
//!
//! # The relative depth (Depth Anything V2)
//! The relative models predict affine-invariant inverse depth: `d = a / Z + b` for an unknown
//! `a > 0`, `b`, plus a smooth low-frequency distortion (a sum of three random plane waves over the
//! image whose amplitude is `lowfreq_rel` of the mean `a / Z`) and per-pixel noise of
//! `noise_rel` of it. [`disparity`] returns the map and the true `(a, b)`.
//!
//! On thin and transparent objects the model errs in a way of its own: the DLO's pixels get a
//! disparity pulled a fraction `thin_bias` of the way towards the background's around them (the
//! nearest non-DLO pixels along the row and the column): a 4–7 px wide strand is a fraction of
//! one 14 px ViT patch of the model (at its 518 px input), and a clear tube "takes on the
//! colour of the background" (thesis 1.2), so the network sees mostly table there; monocular
//! and stereo networks alike give transparent surfaces the depth of what lies behind them
//! (Ramirez et al. 2022, the Booster benchmark; the motivation of ClearGrasp, Sajjan et al.
//! 2020). The fractions, 0.3 for the opaque cable and 0.6 for the clear tubes, are estimates:
//! no benchmark reports this bias for DLOs.
//!
//! # Calibrated and simple models
//! [`PerceptionSpec::for_condition`] is the calibrated model (issue 12): the non-affine warp's
//! amplitude `lowfreq_rel` = 0.12, so that the mean absolute residual after the true affine is
//! about 4.5 % of the disparity — Depth Anything V2 (ViT-L)'s zero-shot AbsRel on NYU-D (Yang
//! et al. 2024, Table 2: 0.045; KITTI 0.074) — and the thin-object bias above.
//! [`PerceptionSpec::for_condition_simple`] is the model before issue 12 (`lowfreq_rel` = 0.03,
//! no thin-object bias).
//!
//! # Defaults per condition
//! [`PerceptionSpec::for_condition`] encodes what the thesis reports (5.6): the cable is found on
//! every surface (the white pattern elements of the tablecloth give false positives); the tube is
//! found on black and wood with gaps and missed ends, and hardly at all on the patterned
//! tablecloth, where the thesis could not run it (here it is run: the masks are mostly
//! gaps and blobs, and a view is missed entirely one time in four).

use dlo_core::edt::{distance_to_background, distance_to_foreground};
use dlo_core::grid::{Grid, Mask};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::layout::{DloKind, Scene, Texture};
use crate::perception::disc;
use crate::render::{SceneView, Surface};

/// How the emulated segmenter and depth model err.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionSpec {
    /// Amplitude of the smooth in-and-out motion of the mask boundary, px.
    pub boundary_px: f64,
    /// Expected gaps per metre of strand.
    pub gaps_per_m: f64,
    /// Gap length range along the strand, mm.
    pub gap_mm: (f64, f64),
    /// Probability that an end is missed.
    pub missed_end_prob: f64,
    /// Largest length of a missed end, mm.
    pub missed_end_mm: f64,
    /// Expected false-positive blobs per view.
    pub blobs: f64,
    /// Blob radius range, px.
    pub blob_px: (f64, f64),
    /// Probability that the attachments are part of the mask in a view.
    pub attachment_prob: f64,
    /// Probability that a view has no detection at all.
    pub miss_prob: f64,
    /// Low-frequency distortion of the relative depth, relative to its mean.
    pub lowfreq_rel: f64,
    /// Per-pixel noise of the relative depth, relative to its mean.
    pub noise_rel: f64,
    /// How far the DLO's disparity is pulled towards its background's (0: not, 1: all the way).
    pub thin_bias: f64,
}

impl PerceptionSpec {
    /// The exact ground truth: no error at all.
    pub fn exact() -> Self {
        Self {
            boundary_px: 0.0,
            gaps_per_m: 0.0,
            gap_mm: (0.0, 0.0),
            missed_end_prob: 0.0,
            missed_end_mm: 0.0,
            blobs: 0.0,
            blob_px: (0.0, 0.0),
            attachment_prob: 0.0,
            miss_prob: 0.0,
            lowfreq_rel: 0.0,
            noise_rel: 0.0,
            thin_bias: 0.0,
        }
    }

    /// The calibrated model for a DLO on a texture: [`PerceptionSpec::for_condition_simple`]'s
    /// masks with the calibrated depth errors (see the module docs).
    pub fn for_condition(kind: DloKind, texture: Texture) -> Self {
        Self {
            lowfreq_rel: LOWFREQ_REL,
            thin_bias: match kind {
                DloKind::Cable => THIN_BIAS_CABLE,
                _ => THIN_BIAS_TUBE,
            },
            ..Self::for_condition_simple(kind, texture)
        }
    }

    /// The model before issue 12 for a DLO on a texture (see the module docs).
    pub fn for_condition_simple(kind: DloKind, texture: Texture) -> Self {
        let base = Self {
            boundary_px: 1.0,
            gaps_per_m: 0.0,
            gap_mm: (8.0, 25.0),
            missed_end_prob: 0.2,
            missed_end_mm: 15.0,
            blobs: 0.2,
            blob_px: (3.0, 7.0),
            attachment_prob: 0.0,
            miss_prob: 0.0,
            lowfreq_rel: 0.03,
            noise_rel: 0.005,
            thin_bias: 0.0,
        };
        match (kind, texture) {
            (DloKind::Cable, Texture::Black) => Self {
                gaps_per_m: 0.3,
                ..base
            },
            (DloKind::Cable, Texture::Wood) => Self {
                gaps_per_m: 0.8,
                blobs: 0.4,
                ..base
            },
            (DloKind::Cable, Texture::Tablecloth) => Self {
                gaps_per_m: 1.5,
                blobs: 1.5,
                missed_end_prob: 0.3,
                ..base
            },
            (_, Texture::Black) => Self {
                gaps_per_m: 2.0,
                gap_mm: (10.0, 40.0),
                missed_end_prob: 0.5,
                missed_end_mm: 40.0,
                blobs: 0.3,
                attachment_prob: 0.5,
                ..base
            },
            (_, Texture::Wood) => Self {
                gaps_per_m: 2.5,
                gap_mm: (10.0, 40.0),
                missed_end_prob: 0.5,
                missed_end_mm: 40.0,
                blobs: 0.6,
                attachment_prob: 0.5,
                ..base
            },
            (_, Texture::Tablecloth) => Self {
                boundary_px: 1.5,
                gaps_per_m: 6.0,
                gap_mm: (20.0, 80.0),
                missed_end_prob: 0.8,
                missed_end_mm: 80.0,
                blobs: 3.0,
                blob_px: (3.0, 10.0),
                attachment_prob: 0.5,
                miss_prob: 0.25,
                ..base
            },
        }
    }
}

/// The calibrated amplitude of the disparity's non-affine warp (see the module docs).
pub const LOWFREQ_REL: f64 = 0.12;
/// The calibrated thin-object bias of the cable's disparity.
pub const THIN_BIAS_CABLE: f64 = 0.3;
/// The calibrated thin-object bias of the clear tubes' disparity.
pub const THIN_BIAS_TUBE: f64 = 0.6;
/// How far the background of a DLO pixel is searched for along its row and column, px.
const BACKGROUND_SEARCH_PX: usize = 40;

/// Lattice spacing of the boundary's noise field, px.
const CELL_PX: usize = 12;

fn poisson(rng: &mut ChaCha8Rng, mean: f64) -> usize {
    // Knuth's method: fine for the small means used here.
    if mean <= 0.0 {
        return 0;
    }
    let limit = (-mean).exp();
    let mut k = 0;
    let mut p: f64 = rng.random_range(0.0..1.0);
    while p > limit && k < 1000 {
        k += 1;
        p *= rng.random_range(0.0..1.0);
    }
    k
}

/// The mask the emulated segmenter reports for `view` of `scene`; `rng` makes it reproducible.
pub fn segment(
    view: &SceneView,
    scene: &Scene,
    spec: &PerceptionSpec,
    rng: &mut ChaCha8Rng,
) -> Mask {
    let (w, h) = (view.mask.width(), view.mask.height());
    // Draw every random choice up front, in a fixed order, so that one view's choices never
    // depend on what another view happens to show.
    let missed = rng.random_bool(spec.miss_prob.clamp(0.0, 1.0));
    let with_attachments = rng.random_bool(spec.attachment_prob.clamp(0.0, 1.0));
    let mut dropped: Vec<Vec<(f32, f32)>> = Vec::with_capacity(scene.strands.len());
    for strand in &scene.strands {
        let length = strand.length_m();
        let mut intervals = Vec::new();
        for _ in 0..poisson(rng, spec.gaps_per_m * length) {
            let centre = rng.random_range(0.0..length.max(1e-9));
            let len = rng.random_range(spec.gap_mm.0..=spec.gap_mm.1.max(spec.gap_mm.0)) * 1e-3;
            intervals.push(((centre - len / 2.0) as f32, (centre + len / 2.0) as f32));
        }
        for end in 0..2 {
            if rng.random_bool(spec.missed_end_prob.clamp(0.0, 1.0)) {
                let len = rng.random_range(0.0..=spec.missed_end_mm) * 1e-3;
                intervals.push(if end == 0 {
                    (f32::NEG_INFINITY, len as f32)
                } else {
                    ((length - len) as f32, f32::INFINITY)
                });
            }
        }
        dropped.push(intervals);
    }
    let n_blobs = poisson(rng, spec.blobs);
    let blobs: Vec<(f64, f64, f64, f64)> = (0..n_blobs)
        .map(|_| {
            (
                rng.random_range(0.0..1.0),
                rng.random_range(-70.0..70.0),
                rng.random_range(-70.0..70.0),
                rng.random_range(spec.blob_px.0..=spec.blob_px.1.max(spec.blob_px.0)),
            )
        })
        .collect();
    let flip_seed: u64 = rng.random();
    if missed {
        return Grid::filled(w, h, false);
    }
    let mut out = Grid::from_fn(w, h, |u, v| {
        let hit = view.hits.at(u, v);
        match hit.surface {
            Surface::Strand(k) => !dropped
                .get(k as usize)
                .is_some_and(|ivs| ivs.iter().any(|&(a, b)| hit.arc_m >= a && hit.arc_m <= b)),
            Surface::Attachment(_) => with_attachments,
            _ => false,
        }
    });
    // Wobbly boundary: keep a pixel where its signed distance to the boundary plus a smooth
    // random field is positive.
    if spec.boundary_px > 0.0 && out.count() > 0 {
        let mut field_rng = ChaCha8Rng::seed_from_u64(flip_seed);
        let inside = distance_to_background(&out);
        let outside =
            distance_to_foreground(&out).unwrap_or_else(|_| Grid::filled(w, h, f32::INFINITY));
        let (cw, ch) = (w / CELL_PX + 2, h / CELL_PX + 2);
        let lattice: Vec<f64> = (0..cw * ch)
            .map(|_| field_rng.random_range(-1.0..=1.0))
            .collect();
        let field = |u: usize, v: usize| {
            let (x, y) = (u as f64 / CELL_PX as f64, v as f64 / CELL_PX as f64);
            let (i, j) = (x.floor() as usize, y.floor() as usize);
            let smooth = |t: f64| t * t * (3.0 - 2.0 * t);
            let (fx, fy) = (smooth(x - i as f64), smooth(y - j as f64));
            let at = |a: usize, b: usize| lattice[(b.min(ch - 1)) * cw + a.min(cw - 1)];
            let top = at(i, j) * (1.0 - fx) + at(i + 1, j) * fx;
            let bottom = at(i, j + 1) * (1.0 - fx) + at(i + 1, j + 1) * fx;
            top * (1.0 - fy) + bottom * fy
        };
        let reach = spec.boundary_px.ceil() as f32 + 1.0;
        for v in 0..h {
            for u in 0..w {
                let (di, do_) = (*inside.at(u, v), *outside.at(u, v));
                if di > reach || do_ > reach {
                    continue;
                }
                let sd = if *out.at(u, v) {
                    f64::from(di) - 0.5
                } else {
                    0.5 - f64::from(do_)
                };
                out.set(u, v, sd + spec.boundary_px * field(u, v) > 0.0);
            }
        }
    }
    let fg: Vec<(usize, usize)> = view.mask.foreground().collect();
    if !fg.is_empty() {
        for (pick, du, dv, r) in blobs {
            let (u, v) = fg[((pick * fg.len() as f64) as usize).min(fg.len() - 1)];
            disc(&mut out, u as f64 + du, v as f64 + dv, r, true);
        }
    }
    out
}

/// Frame 0's relative disparity as Depth Anything V2 gives it (see the module docs), with the true
/// affine `(a, b)`. Pixels that see nothing get the smallest disparity in the image.
pub fn disparity(
    view: &SceneView,
    spec: &PerceptionSpec,
    rng: &mut ChaCha8Rng,
) -> (Grid<f32>, (f64, f64)) {
    let a: f64 = rng.random_range(0.5..3.0);
    let b: f64 = rng.random_range(0.0..0.5);
    let (w, h) = (view.depth.width(), view.depth.height());
    let waves: Vec<(f64, f64, f64)> = (0..3)
        .map(|_| {
            let angle = rng.random_range(0.0..std::f64::consts::TAU);
            let cycles = rng.random_range(0.3..1.2);
            let k = std::f64::consts::TAU * cycles / w.max(h) as f64;
            (
                k * angle.cos(),
                k * angle.sin(),
                rng.random_range(0.0..std::f64::consts::TAU),
            )
        })
        .collect();
    let noise_seed: u64 = rng.random();
    let mut noise_rng = ChaCha8Rng::seed_from_u64(noise_seed);
    let finite: Vec<f64> = view
        .depth
        .data()
        .iter()
        .filter(|z| z.is_finite() && **z > 0.0)
        .map(|&z| a / f64::from(z))
        .collect();
    let mean = if finite.is_empty() {
        1.0
    } else {
        finite.iter().sum::<f64>() / finite.len() as f64
    };
    let far = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let far = if far.is_finite() { far } else { 0.0 };
    let inverse = |u: usize, v: usize| {
        let z = f64::from(*view.depth.at(u, v));
        (z.is_finite() && z > 0.0).then(|| a / z)
    };
    let is_dlo = |u: usize, v: usize| {
        matches!(
            view.hits.at(u, v).surface,
            Surface::Strand(_) | Surface::Attachment(_)
        )
    };
    // The background's inverse depth around a DLO pixel: the mean of the nearest non-DLO pixels
    // in the four directions.
    let background = |u: usize, v: usize| -> Option<f64> {
        let (mut sum, mut n) = (0.0, 0.0);
        let steps: [(isize, isize); 4] = [(1, 0), (-1, 0), (0, 1), (0, -1)];
        for (du, dv) in steps {
            for k in 1..=BACKGROUND_SEARCH_PX as isize {
                let (x, y) = (u as isize + du * k, v as isize + dv * k);
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    break;
                }
                let (x, y) = (x as usize, y as usize);
                if !is_dlo(x, y) {
                    if let Some(d) = inverse(x, y) {
                        sum += d;
                        n += 1.0;
                    }
                    break;
                }
            }
        }
        (n > 0.0).then(|| sum / n)
    };
    let values = Grid::from_fn(w, h, |u, v| {
        let mut inv = inverse(u, v).unwrap_or(far);
        if spec.thin_bias > 0.0 && is_dlo(u, v) {
            if let Some(bg) = background(u, v) {
                inv += spec.thin_bias * (bg - inv);
            }
        }
        let lowfreq: f64 = waves
            .iter()
            .map(|(kx, ky, ph)| (kx * u as f64 + ky * v as f64 + ph).sin())
            .sum::<f64>()
            / 3.0;
        let noise = if spec.noise_rel > 0.0 {
            noise_rng.random_range(-1.0..1.0) * spec.noise_rel * mean * 3f64.sqrt()
        } else {
            0.0
        };
        (inv + b + spec.lowfreq_rel * mean * lowfreq + noise) as f32
    });
    (values, (a, b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layout::{Layout, SceneSpec};
    use crate::render::Renderer;
    use crate::rig::{hand_camera, Rig};
    use nalgebra::Point3;

    fn view(kind: DloKind, texture: Texture) -> (Scene, SceneView) {
        let scene = Scene::generate(SceneSpec {
            kind,
            texture,
            layout: Layout::SCurve,
            seed: 2,
        });
        let rig = Rig::default();
        let pose = rig.camera(&rig.second_palm(Point3::new(0.6, 0.0, 0.45)));
        let view = Renderer::new(&hand_camera()).render_scene(&pose, &scene);
        (scene, view)
    }

    #[test]
    fn exact_perception_is_the_ground_truth() {
        let (scene, view) = view(DloKind::Tube, Texture::Wood);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(
            segment(&view, &scene, &PerceptionSpec::exact(), &mut rng),
            view.mask
        );
        let (d, (a, b)) = disparity(&view, &PerceptionSpec::exact(), &mut rng);
        for (u, v) in [(100, 100), (320, 240), (600, 400)] {
            let z = f64::from(*view.depth.at(u, v));
            assert!((f64::from(*d.at(u, v)) - (a / z + b)).abs() < 1e-5);
        }
    }

    #[test]
    fn disparity_is_an_affine_of_inverse_depth_up_to_its_distortion() {
        let (_, view) = view(DloKind::Cable, Texture::Black);
        let spec = PerceptionSpec::for_condition_simple(DloKind::Cable, Texture::Black);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (d, (a, b)) = disparity(&view, &spec, &mut rng);
        // Least-squares affine of 1/Z onto d recovers (a, b) to within the distortion's size,
        // and the residual is bounded by the distortion plus noise.
        let (mut sx, mut sy, mut sxx, mut sxy, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
        let mut pairs = Vec::new();
        for v in (0..480).step_by(8) {
            for u in (0..640).step_by(8) {
                let z = f64::from(*view.depth.at(u, v));
                if z.is_finite() && z > 0.0 {
                    let (x, y) = (1.0 / z, f64::from(*d.at(u, v)));
                    pairs.push((x, y));
                    sx += x;
                    sy += y;
                    sxx += x * x;
                    sxy += x * y;
                    n += 1.0;
                }
            }
        }
        let slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
        let mean_inv = sy / n - b;
        let bound = (spec.lowfreq_rel + 2.0 * spec.noise_rel) * mean_inv;
        let max_res = pairs
            .iter()
            .map(|(x, y)| (y - (a * x + b)).abs())
            .fold(0.0, f64::max);
        assert!(max_res <= bound * 1.01, "{max_res} > {bound}");
        assert!((slope - a).abs() / a < 0.25, "slope {slope} vs {a}");
    }

    #[test]
    fn tubes_on_the_tablecloth_lose_more_than_the_cable_on_black() {
        let mut kept = Vec::new();
        for (kind, texture) in [
            (DloKind::Cable, Texture::Black),
            (DloKind::Tube, Texture::Tablecloth),
        ] {
            let (scene, view) = view(kind, texture);
            let spec = PerceptionSpec::for_condition(kind, texture);
            let mut sum = 0.0;
            for seed in 0..8 {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                let m = segment(&view, &scene, &spec, &mut rng);
                assert_eq!(
                    m,
                    segment(&view, &scene, &spec, &mut ChaCha8Rng::seed_from_u64(seed))
                );
                let true_kept = view.mask.foreground().filter(|&(u, v)| *m.at(u, v)).count();
                sum += true_kept as f64 / view.mask.count() as f64;
            }
            kept.push(sum / 8.0);
        }
        assert!(kept[0] > 0.85, "{kept:?}");
        assert!(kept[1] < kept[0] - 0.2, "{kept:?}");
    }

    #[test]
    fn gaps_follow_the_strand_and_attachments_join_when_drawn() {
        let (scene, view) = view(DloKind::Tube, Texture::Black);
        let spec = PerceptionSpec {
            gaps_per_m: 10.0,
            gap_mm: (30.0, 30.0),
            attachment_prob: 1.0,
            ..PerceptionSpec::exact()
        };
        let m = segment(&view, &scene, &spec, &mut ChaCha8Rng::seed_from_u64(3));
        // Every attachment pixel is in; some strand pixels are out, and those are whole pieces of
        // the strand: a dropped pixel's strand neighbours at the same arc length are dropped too.
        assert!(view.attachment_mask.foreground().all(|(u, v)| *m.at(u, v)));
        let lost: Vec<(usize, usize)> = view
            .mask
            .foreground()
            .filter(|&(u, v)| !*m.at(u, v))
            .collect();
        assert!(lost.len() > 50, "{}", lost.len());
        for &(u, v) in lost.iter().step_by(5) {
            let arc = view.hits.at(u, v).arc_m;
            for (x, y) in view.mask.foreground() {
                let other = view.hits.at(x, y);
                if (other.arc_m - arc).abs() < 1e-4 && other.surface == view.hits.at(u, v).surface {
                    assert!(!*m.at(x, y));
                }
            }
        }
    }

    /// The calibrated warp leaves a mean absolute residual after the true affine of about
    /// Depth Anything V2's AbsRel on NYU-D (0.045): within [0.03, 0.06] averaged over 8 draws.
    #[test]
    fn the_calibrated_warp_has_depth_anythings_relative_error() {
        let (_, view) = view(DloKind::Cable, Texture::Wood);
        let spec = PerceptionSpec::for_condition(DloKind::Cable, Texture::Wood);
        let mut total = 0.0;
        for seed in 0..8 {
            let (d, (a, b)) = disparity(&view, &spec, &mut ChaCha8Rng::seed_from_u64(seed));
            let (mut sum, mut n) = (0.0, 0.0);
            for v in (0..480).step_by(4) {
                for u in (0..640).step_by(4) {
                    let z = f64::from(*view.depth.at(u, v));
                    if z.is_finite() && z > 0.0 && !*view.mask.at(u, v) {
                        let truth = a / z + b;
                        sum += (f64::from(*d.at(u, v)) - truth).abs() / truth;
                        n += 1.0;
                    }
                }
            }
            total += sum / n;
        }
        let abs_rel = total / 8.0;
        assert!((0.03..=0.06).contains(&abs_rel), "{abs_rel}");
    }

    /// With no other depth error, a thin bias of 1 gives the DLO's pixels the background's
    /// disparity, and 0.5 half way; the background itself is untouched.
    #[test]
    fn the_thin_bias_pulls_the_dlo_towards_its_background() {
        let (_, view) = view(DloKind::Tube, Texture::Black);
        let with = |bias: f64| {
            let spec = PerceptionSpec {
                thin_bias: bias,
                ..PerceptionSpec::exact()
            };
            disparity(&view, &spec, &mut ChaCha8Rng::seed_from_u64(4))
        };
        let (exact, _) = with(0.0);
        let (full, _) = with(1.0);
        let (half, _) = with(0.5);
        let (mut moved, mut mean) = (0.0, 0.0);
        for (u, v) in view.mask.foreground() {
            let (e, f, h) = (*exact.at(u, v), *full.at(u, v), *half.at(u, v));
            assert!((h - (e + 0.5 * (f - e))).abs() < 1e-5);
            moved += f64::from(e - f);
            mean += f64::from(e);
        }
        // The strand lies on the table: on average its background is a little farther
        // (smaller disparity), by about its diameter's worth (~1 % of the disparity at 0.5 m).
        let rel = moved / mean;
        assert!(rel > 0.0 && rel < 0.02, "{rel}");
        for (u, v) in [(5, 5), (630, 470)] {
            if !*view.mask.at(u, v) {
                assert_eq!(exact.at(u, v), full.at(u, v));
            }
        }
    }
}
