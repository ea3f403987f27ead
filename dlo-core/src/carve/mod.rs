//! Ground truth by voxel carving (thesis section 5.4): the visual hull of the DLO from the
//! masks and poses of an episode plus extra carve-only views, and a reference B-spline fitted to
//! the carved volume.
//!
//! Two steps, one module each:
//! - [`hull`]: [`carve`] cuts the bounds into voxels and keeps those inside every mask that sees
//!   them — the visual hull, evaluated coarse to fine;
//! - [`reference`](mod@reference): [`fit_reference`] orders the carved volume along its axis
//!   (or along guide points) and fits the reference spline to it.
//!
//! Both report their failures as one [`CarveError`].
//!
//! # Limits
//! - **The visual hull is not the object.** It contains the object (up to the half-pixel
//!   rounding at the silhouette border) and is larger wherever the views do not constrain it:
//!   with views all from above, the cross-section is a diamond elongated along the mean viewing
//!   direction. Its slice centroids lie on the DLO's axis only when the hull is symmetric about
//!   it; clipping by the bounds (the table top 5 mm below, the upper bound) breaks that symmetry
//!   and biases the axis. Views from the sides (the thesis' two extra views) make the hull tight.
//! - **Pose and mask errors carve the object away.** A voxel needs *every* view; a pose off by
//!   more than the DLO's radius, or a mask that misses part of the DLO, removes that part. The
//!   error [`CarveError::Empty`] and [`CarveStats::removed_by_view`] say which view removed most.
//!   This is why the thesis corrected its masks by hand. With hsr-sim's moderate perception
//!   errors (one 10 px gap per mask) the carved DLO falls apart into pieces and, without guide
//!   points, only the largest (55–96 % of the volume) is fitted; guide points bridge the gaps
//!   (measured coverage 1.0, median 0.3–0.5 mm). 1 mm / 0.1° pose errors alone are harmless
//!   (median 0.3–0.7 mm).
//! - **Ends.** The hull extends past a DLO's end along the viewing rays, so the slice centroids
//!   near the ends are biased outwards or inwards by a few millimetres; the geodesic path ends at
//!   the extreme cell of each end cap.
//! - **Loops and coils.** Where the DLO crosses or touches itself, the carved volume has a
//!   cycle. The geodesic diameter from end to end then takes the shortest way through the
//!   crossing and skips the loop (the loop is always longer than the shortcut); the loop's cells
//!   are attached to the path nodes around the crossing, so their slices are averaged into a
//!   blob there and the reference spline misses the loop (and bends towards it). The fraction of
//!   the volume the path does not explain is reported as [`ReferenceFit::off_path_fraction`];
//!   when it is more than a few per cent, give guide points along the loop. With guide points,
//!   cells near a crossing are still ambiguous between the two passes (they are assigned to the
//!   nearer guide segment), which leaves a local error of the order of the hull's width there.
//! - **Phantom branches.** The hull of a curved DLO can have spurs where two silhouette cones
//!   intersect away from the object; if a spur is connected and long, the geodesic diameter may
//!   end in it. More (side) views remove such spurs.
//! - **Cost.** Carving is single-threaded: roughly proportional to `pixels × views` (one
//!   distance transform per view, most of the time) `+ blocks × views + refined voxels × views`.
//!   The thesis' table at 2 mm with 8 views of 640 × 480: about 45 ms in release, 3 % of the
//!   blocks refined.
//!
//! # Measured on the simulated episode
//! hsr-sim's default episode (0.8 m cable, six look-and-move views, exact masks and poses) plus
//! two carve-only views from the sides of the table, seeds 1–10: reference median error
//! 0.13–0.21 mm, max 1–5.5 mm, coverage 0.986–1.0, length within 0.7 %. Without the side views
//! (all views from the robot's side) the hull is three times larger and its axis is off:
//! median 3–5 mm, coverage 0.5–0.8.

pub mod hull;
pub mod reference;

#[cfg(test)]
mod fixtures;

pub use hull::{carve, Aabb, CarveParams, CarveStats, CarveView, Carved, MAX_VOXELS};
pub use reference::{fit_reference, ReferenceFit, ReferenceParams, POINTS_PER_CONTROL_POINT};

use crate::fit::FitError;

/// Why [`carve`] or [`fit_reference`] failed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CarveError {
    /// No view was given; carving needs at least `min_views` views.
    #[error("no views to carve with: give the frames (masks and poses) of the episode")]
    NoViews,
    /// Fewer views than `min_views`: no voxel can survive. Add views or lower `min_views`.
    #[error("{views} views but min_views is {min_views}: no voxel could be seen often enough; add views or lower min_views")]
    NotEnoughViews {
        /// Number of views given.
        views: usize,
        /// The required number of views per voxel.
        min_views: usize,
    },
    /// A mask's size differs from its camera's image size; give the raw (unrectified) mask.
    #[error("view {view}: mask is {}x{} but the camera image is {}x{}; give the raw mask of the camera's image", got.0, got.1, expected.0, expected.1)]
    MaskSize {
        /// Index of the view.
        view: usize,
        /// The camera's (width, height).
        expected: (usize, usize),
        /// The mask's (width, height).
        got: (usize, usize),
    },
    /// A parameter is out of range.
    #[error("parameter `{field}`: {reason}")]
    BadParams {
        /// The parameter, e.g. `"voxel_m"`, `"bounds"`, `"guide"`.
        field: &'static str,
        /// What is wrong and what to do.
        reason: String,
    },
    /// No voxel survived. Usually one view's mask or pose does not agree with the others.
    #[error(
        "nothing survived carving ({total} voxels): {}; {too_few_views} voxels were seen by fewer \
         than min_views views. Check that view's mask and pose, enlarge the bounds (the object \
         must lie inside them, with a margin for pose errors) or lower min_views",
        match worst_view {
            Some(v) => format!("view {v} removed most ({removed_by_worst} voxels)"),
            None => "no view removed any voxel".to_string(),
        }
    )]
    Empty {
        /// Voxels in the grid.
        total: usize,
        /// The view that removed most voxels, if any view removed one.
        worst_view: Option<usize>,
        /// How many it removed.
        removed_by_worst: usize,
        /// Voxels removed for being seen by fewer than `min_views` views.
        too_few_views: usize,
    },
    /// Too few points to fit the reference (fewer than [`POINTS_PER_CONTROL_POINT`] per control
    /// point): use a smaller `sample_m` or fewer control points (a short DLO needs fewer).
    #[error("{got} ordered points for the reference fit, need at least {need} (2 per control point): use a smaller sample_m or fewer control points")]
    TooFewPoints {
        /// Distinct points available.
        got: usize,
        /// Points needed (2 per control point; 2 cells for the ordering path).
        need: usize,
    },
    /// The spline fit failed.
    #[error("reference fit: {0}")]
    Fit(#[from] FitError),
}

#[cfg(test)]
mod tests {
    use super::fixtures::{assert_contains, brute_force, densify, render_balls, wide_small};
    use super::*;
    use crate::fit::FitParams;
    use crate::grid::Mask;
    use crate::pose::look_at;
    use nalgebra::Point3;

    #[test]
    fn straight_rod_reference_is_its_axis() {
        // Four views of a straight rod (Ø 8 mm, 0.2 m) from above.
        let cam = wide_small();
        let axis = densify(
            &[Point3::new(-0.1, 0.0, 0.004), Point3::new(0.1, 0.0, 0.004)],
            0.001,
        );
        let r = 0.004;
        let target = Point3::new(0.0, 0.0, 0.0);
        let poses = [
            look_at(Point3::new(-0.2, 0.0, 0.25), target),
            look_at(Point3::new(0.05, -0.22, 0.22), target),
            look_at(Point3::new(0.05, 0.22, 0.22), target),
            look_at(Point3::new(0.15, 0.0, 0.3), target),
        ];
        let masks: Vec<Mask> = poses
            .iter()
            .map(|p| render_balls(&cam, p, &axis, r))
            .collect();
        let views: Vec<CarveView<'_>> = poses
            .iter()
            .zip(&masks)
            .map(|(p, m)| CarveView {
                camera: &cam,
                mask: m,
                world_from_camera: *p,
            })
            .collect();
        let params = CarveParams {
            bounds: Aabb {
                min: Point3::new(-0.13, -0.03, -0.005),
                max: Point3::new(0.13, 0.03, 0.04),
            },
            voxel_m: 0.002,
            min_views: 3,
        };
        let carved = carve(&views, &params).unwrap();
        assert_eq!(carved.voxels, brute_force(&views, &params));
        // The rod's core is carved: 1 px ≈ 2.6 mm at 0.3 m, so the rounding may cut up to
        // ≈ 1.9 mm off the 4 mm radius.
        let near = |p: &Point3<f64>| (p.y.powi(2) + (p.z - 0.004).powi(2)).sqrt();
        assert_contains(
            &carved,
            &params,
            |p| near(p) <= 0.0021 && p.x.abs() <= 0.098,
            190,
        );
        let rp = ReferenceParams {
            sample_m: 0.005,
            fit: FitParams {
                n_control_points: 8,
                smoothing: 0.0,
            },
            guide_weight: 10.0,
        };
        let fit = fit_reference(&carved, None, &rp).unwrap();
        let s = &fit.spline;
        let worst = s
            .resample_n(200)
            .into_iter()
            .map(|u| {
                let p = s.point(u);
                let off_axis = near(&p);
                let beyond = (p.x.abs() - 0.1).max(0.0);
                (off_axis * off_axis + beyond * beyond).sqrt()
            })
            .fold(0.0, f64::max);
        // measured: 0.62 mm, 0.198 m, path 0.203 m
        assert!(worst < 0.0015, "{worst}");
        assert!((s.arc_length() - 0.2).abs() < 0.008, "{}", s.arc_length());
        assert!(
            fit.used_fraction > 0.99 && fit.off_path_fraction < 0.01,
            "{fit:?}"
        );
        assert!(
            (fit.path_length_m - 0.2).abs() < 0.01,
            "{}",
            fit.path_length_m
        );
    }
}
