//! The offline reconstruction of one episode: prepare each view, initialise from frames 0 and 1,
//! refine once per further frame (one look-and-move cycle each), plan the grasp.
//!
//! Everything here is pure: frames come in as decoded masks and poses, and time comes from a
//! [`Clock`] the caller passes (a monotonic clock in the CLI, a logical one in replay), so that
//! the result never depends on the wall clock.

use std::sync::Arc;

use nalgebra::Point3;

use crate::align::{align_view, AlignPrior, ViewCorrection};
use crate::bspline::BSpline;
use crate::camera::Camera;
use crate::centreline::{chain_branches, majority_filter, prune_spurs, JoinLimits};
use crate::config::{AffineModel, Config, SkeletonConfig};
use crate::edt::{distance_to_background, distance_to_foreground};
use crate::estimator::{Estimator, ViewRecord};
use crate::fit::{fit_smoothing, FitError, FitParams};
use crate::grasp::{plan_grasp, Grasp};
use crate::grid::{Grid, Mask};
use crate::init::{back_project_branch, estimate_affine, AffineError, AffineEstimate, DepthKind};
use crate::pose::{CameraOptical, Pose, World};
use crate::refine::{refine_with_height, HeightPrior, RefineReport, RefineView};
use crate::skeleton::{branches, extend_ends_at, longest_branch, Branch, SkeletonParams};
use crate::thinning::zhang_suen;
use crate::undistort::UndistortMap;

pub use crate::clock::Clock;

/// One captured view: the DLO mask of the raw image and the camera pose.
#[derive(Debug, Clone)]
pub struct Frame {
    /// The DLO mask in the raw (distorted) image.
    pub mask: Mask,
    /// The camera pose.
    pub world_from_camera: Pose<World, CameraOptical>,
}

/// Relative depth of one frame, in the raw image.
#[derive(Debug, Clone)]
pub struct RelativeDepth {
    /// Index of the frame it belongs to (the thesis: 0).
    pub frame: usize,
    /// What the values are.
    pub kind: DepthKind,
    /// The relative values, raw image.
    pub values: Grid<f32>,
}

/// Frame 0's relative depth, rectified where the initialisation reads it
/// ([`Reconstructor::rectify_depth`]; NaN elsewhere when the lens distorts).
#[derive(Debug, Clone, PartialEq)]
pub struct RectifiedDepth {
    /// Index of the frame it belongs to.
    pub frame: usize,
    /// What the values are.
    pub kind: DepthKind,
    /// The relative values, rectified.
    pub values: Grid<f32>,
}

/// Why a reconstruction failed, or why a view could not be used. Each names the frame concerned.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum ReconstructError {
    /// Initialisation needs frames 0 and 1.
    #[error("need at least 2 frames (0 and 1 initialise), got {got}")]
    TooFewFrames {
        /// Frames given.
        got: usize,
    },
    /// A mask's size differs from the camera's.
    #[error("frame {frame}: mask is {got:?} (w, h) but the camera is {expected:?}")]
    MaskSize {
        /// Frame index.
        frame: usize,
        /// Camera size.
        expected: (usize, usize),
        /// Mask size.
        got: (usize, usize),
    },
    /// A mask has no DLO pixel after rectification.
    #[error("frame {frame}: the mask has no DLO pixel")]
    EmptyMask {
        /// Frame index.
        frame: usize,
    },
    /// The depth map's size differs from the camera's.
    #[error("depth: map is {got:?} (w, h) but the camera is {expected:?}")]
    DepthSize {
        /// Camera size.
        expected: (usize, usize),
        /// Depth size.
        got: (usize, usize),
    },
    /// The depth is named for a frame it did not come with (or that does not exist).
    #[error("depth: given for frame {frame}, which is not the frame it came with")]
    DepthFrame {
        /// The frame it was given for.
        frame: usize,
    },
    /// The first view's skeleton has no branch long enough.
    #[error("frame {frame}: the skeleton has no branch of at least {min_px} px")]
    NoBranch {
        /// The frame (the initialisation's first view).
        frame: usize,
        /// The configured minimum.
        min_px: usize,
    },
    /// The depth affine could not be recovered.
    #[error("depth: {0}")]
    Affine(#[from] AffineError),
    /// Too few valid 3D points to fit the initial spline.
    #[error("initial fit: {0}")]
    Fit(#[from] FitError),
    /// A view before the initialisation came without the relative depth that starts it.
    #[error("frame {frame}: no relative depth, and the initialisation needs the depth of its first view")]
    NoDepth {
        /// Frame index.
        frame: usize,
    },
    /// The caller could not decode the view.
    #[error("frame {frame}: {reason}")]
    Unusable {
        /// Frame index.
        frame: usize,
        /// What was wrong with it.
        reason: String,
    },
    /// No two usable views came, so there is no spline.
    #[error("no initial spline from {views} views (skipped: {skipped})")]
    NotInitialised {
        /// Views pushed.
        views: usize,
        /// The skipped views' reasons, `; `-separated.
        skipped: String,
    },
}

/// A frame made ready for the method: rectified mask, skeleton, distance maps.
#[derive(Debug, Clone)]
pub struct PreparedView {
    /// Frame index.
    pub frame: usize,
    /// The camera pose.
    pub world_from_camera: Pose<World, CameraOptical>,
    /// Rectified mask.
    pub mask: Mask,
    /// Its Zhang–Suen skeleton.
    pub skeleton: Mask,
    /// Distance to the skeleton (px).
    pub skeleton_distance: Grid<f32>,
    /// Skeleton pixels, evenly subsampled, for the coverage term.
    pub skeleton_pixels: Vec<(f64, f64)>,
    /// The view's pose correction (identity unless `refine.align_views`; see [`crate::align`]).
    pub correction: ViewCorrection,
}

impl PreparedView {
    /// The view's camera pose as the refinement uses it: the reported pose with the view's
    /// correction applied (the reported pose itself while the correction is the identity).
    pub fn camera_from_world(&self) -> Pose<CameraOptical, World> {
        if self.correction == ViewCorrection::identity() {
            self.world_from_camera.inverse()
        } else {
            self.correction.apply(&self.world_from_camera.inverse())
        }
    }
}

/// The initial spline and how it came about.
#[derive(Debug, Clone)]
pub struct Initialisation {
    /// The recovered depth affine.
    pub affine: AffineEstimate,
    /// The ordered frame-0 branch used.
    pub branch: Branch,
    /// Its back-projected 3D points.
    pub points: Vec<Point3<f64>>,
    /// The fitted spline.
    pub spline: BSpline,
    /// Residual of the fit (m²).
    pub fit_residual_ss: f64,
}

/// One look-and-move cycle.
#[derive(Debug, Clone)]
pub struct Cycle {
    /// The frame that was added.
    pub frame: usize,
    /// The refinement's work.
    pub refine: RefineReport,
    /// The spline after it.
    pub spline: BSpline,
}

/// Time spent per stage (ns).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StageTiming {
    /// Stage name: `prepare[i]`, `initialise`, `refine[i]`, `grasp`, `surface`.
    pub stage: String,
    /// Nanoseconds.
    pub ns: u64,
}

/// The whole result.
#[derive(Debug, Clone)]
pub struct Reconstruction {
    /// The rectified camera all views are in.
    pub camera: Camera,
    /// The final spline.
    pub spline: BSpline,
    /// The final grasp.
    pub grasp: Grasp,
    /// The initialisation.
    pub init: Initialisation,
    /// One per refined frame.
    pub cycles: Vec<Cycle>,
    /// The usable prepared views, in frame order.
    pub views: Vec<PreparedView>,
    /// Every frame and what became of it (skipped frames with the reason).
    pub records: Vec<ViewRecord>,
    /// Per-stage timings.
    pub timings: Vec<StageTiming>,
    /// The quality gate's verdict on the final spline.
    pub quality: crate::quality::Quality,
}

/// Largest change of direction (rad) across a joined gap.
const MAX_JOIN_TURN_RAD: f64 = 0.9;

/// Largest angle (rad) between a long gap's chord and either piece's direction at its end
/// (`skeleton.join_straight_gap_px`): 20°, twice what a direction taken over 6 skeleton pixels
/// of a digital line can be off by.
const MAX_STRAIGHT_JOIN_TURN_RAD: f64 = 0.35;

/// Skeleton pixels walked back from an end for its direction.
const END_LOOKBACK_PX: usize = 8;

/// Scale of the bounded loss of view alignment (px).
const ALIGN_SCALE_PX: f64 = 4.0;

/// At most this many skeleton pixels per view enter the coverage term.
const MAX_COVERAGE_PIXELS: usize = 80;

/// Background frame (px) around the mask's bounding box in which [`centreline_in_roi`] works.
/// Zero would do (see there); one keeps the window's border background wherever the image
/// does not clip it.
const ROI_MARGIN_PX: usize = 1;

/// The mask's clean-up and centreline of [`Reconstructor::prepare`]: majority filter, Zhang–Suen
/// thinning, spur pruning and end extension, as configured; `None` when the (filtered) mask has
/// no foreground. Returns the full-size filtered mask and skeleton.
///
/// All four steps are computed on the window of the mask's bounding box plus
/// [`ROI_MARGIN_PX`] and pasted back, which is bit for bit the full-image result: each step
/// treats pixels outside the image as background and looks at 3×3 neighbourhoods only or walks
/// along set pixels, and outside the box every pixel is background in the full image too — the
/// majority filter sets no pixel outside its input's bounding box (a pixel there sees at most the
/// 3 pixels of one row or column of the box), thinning and pruning only remove pixels, and the
/// end extension only adds pixels of the mask, its march rounded in full-image coordinates
/// ([`crate::skeleton`]'s `extend_ends_at`). Integer coordinates and row-major order are kept by
/// the translation, so the order in which ends are processed is the same as well. The tests
/// compare it with the full-image steps on random masks, and hsr-sim's on the simulator's.
/// The skeleton's pixels come with it, in row-major order of the full image.
#[allow(clippy::type_complexity)]
fn centreline_in_roi(mask: Mask, sk: &SkeletonConfig) -> Option<(Mask, Mask, Vec<(usize, usize)>)> {
    let (w, h) = (mask.width(), mask.height());
    let (u0, v0, u1, v1) = mask.bounding_box()?;
    let (u0, v0) = (
        u0.saturating_sub(ROI_MARGIN_PX),
        v0.saturating_sub(ROI_MARGIN_PX),
    );
    let (u1, v1) = (
        (u1 + ROI_MARGIN_PX).min(w - 1),
        (v1 + ROI_MARGIN_PX).min(h - 1),
    );
    let (cw, ch) = (u1 + 1 - u0, v1 + 1 - v0);
    let window = mask.crop(u0, v0, cw, ch);
    let window = if sk.majority_filter {
        majority_filter(&window)
    } else {
        window
    };
    if window.count() == 0 {
        return None;
    }
    let mut skeleton = zhang_suen(&window);
    if sk.prune_spurs_px > 0 {
        skeleton = prune_spurs(&skeleton, sk.prune_spurs_px);
    }
    if sk.extend_ends {
        skeleton = extend_ends_at(&skeleton, &window, END_LOOKBACK_PX, (u0, v0));
    }
    let mut full_mask = mask;
    if sk.majority_filter {
        // outside the window the filtered mask is background, as the input is
        full_mask.paste(&window, u0, v0);
    }
    let mut full_skeleton = Mask::filled(w, h, false);
    full_skeleton.paste(&skeleton, u0, v0);
    let pixels = skeleton
        .foreground()
        .map(|(u, v)| (u + u0, v + v0))
        .collect();
    Some((full_mask, full_skeleton, pixels))
}

/// The method, set up for one camera and configuration.
#[derive(Debug, Clone)]
pub struct Reconstructor {
    camera: Camera,
    rectified: Camera,
    /// Shared: a clone of the method (one per episode) does not copy the map.
    map: Arc<UndistortMap>,
    config: Config,
}

impl Reconstructor {
    /// Builds the undistortion map once for `camera` (the raw camera of the capture).
    pub fn new(camera: Camera, config: Config) -> Self {
        let map = Arc::new(UndistortMap::new(&camera));
        let rectified = camera.rectified();
        Self {
            camera,
            rectified,
            map,
            config,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The camera of the rectified images.
    pub fn rectified_camera(&self) -> &Camera {
        &self.rectified
    }

    fn size(&self) -> (usize, usize) {
        (self.camera.width(), self.camera.height())
    }

    /// Rectifies, skeletonises and distance-transforms one frame.
    pub fn prepare(&self, index: usize, frame: &Frame) -> Result<PreparedView, ReconstructError> {
        let got = (frame.mask.width(), frame.mask.height());
        if got != self.size() {
            return Err(ReconstructError::MaskSize {
                frame: index,
                expected: self.size(),
                got,
            });
        }
        let mask = if self.camera.distortion().is_zero() {
            frame.mask.clone()
        } else {
            self.map
                .remap_mask(&frame.mask)
                .map_err(|_| ReconstructError::MaskSize {
                    frame: index,
                    expected: self.size(),
                    got,
                })?
        };
        let empty = |_| ReconstructError::EmptyMask { frame: index };
        let (mask, skeleton, pixels) = centreline_in_roi(mask, &self.config.skeleton)
            .ok_or(ReconstructError::EmptyMask { frame: index })?;
        let skeleton_distance = distance_to_foreground(&skeleton).map_err(empty)?;
        let stride = pixels.len().div_ceil(MAX_COVERAGE_PIXELS).max(1);
        let skeleton_pixels = pixels
            .iter()
            .step_by(stride)
            .map(|&(u, v)| (u as f64, v as f64))
            .collect();
        Ok(PreparedView {
            frame: index,
            world_from_camera: frame.world_from_camera,
            mask,
            skeleton,
            skeleton_distance,
            skeleton_pixels,
            correction: ViewCorrection::identity(),
        })
    }

    /// Initialises the spline from views 0 and 1 and frame 0's relative depth (thesis 4.1):
    /// [`Reconstructor::rectify_depth`], then [`Reconstructor::initialise_rectified`].
    pub fn initialise(
        &self,
        view0: &PreparedView,
        view1: &PreparedView,
        depth: &RelativeDepth,
    ) -> Result<Initialisation, ReconstructError> {
        let rectified = self.rectify_depth(view0, depth)?;
        self.initialise_rectified(view0, view1, &rectified)
    }

    /// Frame 0's relative depth rectified where the initialisation reads it. The estimator
    /// rectifies the anchor's depth as the anchor arrives, instead of keeping a copy of the raw
    /// map until the next view (issue 14: a 1.2 MB copy fewer).
    ///
    /// # Errors
    /// A depth map of another frame than `view0`'s, or of another size than the camera's.
    pub fn rectify_depth(
        &self,
        view0: &PreparedView,
        depth: &RelativeDepth,
    ) -> Result<RectifiedDepth, ReconstructError> {
        if depth.frame != view0.frame {
            return Err(ReconstructError::DepthFrame { frame: depth.frame });
        }
        let got = (depth.values.width(), depth.values.height());
        if got != self.size() {
            return Err(ReconstructError::DepthSize {
                expected: self.size(),
                got,
            });
        }
        let relative = if self.camera.distortion().is_zero() {
            depth.values.clone()
        } else {
            // Read only on view 0's mask (the affine) and around its skeleton's pixels (the
            // branch's depth, its 3 × 3 neighbourhood's median where a value is missing): the
            // union of their boxes, one pixel wider, is resampled, and the rest left NaN.
            let window = [view0.mask.bounding_box(), view0.skeleton.bounding_box()]
                .into_iter()
                .flatten()
                .reduce(|a, b| (a.0.min(b.0), a.1.min(b.1), a.2.max(b.2), a.3.max(b.3)))
                .map_or((1, 1, 0, 0), |(u0, v0, u1, v1)| {
                    (u0.saturating_sub(1), v0.saturating_sub(1), u1 + 1, v1 + 1)
                });
            self.map
                .remap_f32_in(&depth.values, f32::NAN, window)
                .map_err(|_| ReconstructError::DepthSize {
                    expected: self.size(),
                    got,
                })?
        };
        Ok(RectifiedDepth {
            frame: depth.frame,
            kind: depth.kind,
            values: relative,
        })
    }

    /// [`Reconstructor::initialise`] from the anchor's depth already rectified
    /// ([`Reconstructor::rectify_depth`] of `view0`).
    ///
    /// # Errors
    /// A depth of another frame than `view0`'s, and every error of the initialisation.
    pub fn initialise_rectified(
        &self,
        view0: &PreparedView,
        view1: &PreparedView,
        depth: &RectifiedDepth,
    ) -> Result<Initialisation, ReconstructError> {
        if depth.frame != view0.frame {
            return Err(ReconstructError::DepthFrame { frame: depth.frame });
        }
        let relative = &depth.values;
        // Only frame 1's distance to its mask is needed (the affine's Chamfer target).
        let mask_distance = distance_to_foreground(&view1.mask)
            .map_err(|_| ReconstructError::EmptyMask { frame: view1.frame })?;
        let kind = match self.config.depth.affine {
            AffineModel::Depth => DepthKind::Depth,
            AffineModel::Capture => depth.kind,
        };
        let affine = estimate_affine(
            &self.rectified,
            relative,
            &view0.mask,
            &view0.world_from_camera,
            &mask_distance,
            &view1.world_from_camera,
            kind,
            self.config.depth.max_points,
            self.config.depth.order_preserving,
        )?;
        let sk = &self.config.skeleton;
        let params = SkeletonParams {
            min_branch_px: sk.min_branch_px,
            excision_scale: sk.excision_scale,
            min_excision_px: sk.min_excision_px,
        };
        let inside = distance_to_background(&view0.mask);
        let no_branch = ReconstructError::NoBranch {
            frame: view0.frame,
            min_px: sk.min_branch_px,
        };
        let branch = if sk.join_gap_px > 0.0 {
            chain_branches(
                branches(&view0.skeleton, &inside, &params),
                &JoinLimits {
                    max_gap_px: sk.join_gap_px,
                    max_turn_rad: MAX_JOIN_TURN_RAD,
                    straight_gap_px: sk.join_straight_gap_px,
                    straight_turn_rad: MAX_STRAIGHT_JOIN_TURN_RAD,
                },
            )
        } else {
            longest_branch(&view0.skeleton, &inside, &params)
        }
        .ok_or(no_branch)?;
        let points = back_project_branch(
            &self.rectified,
            relative,
            &affine.affine,
            &view0.world_from_camera,
            &branch.pixels,
            self.config.depth.centreline_offset.then_some(&inside),
        );
        let fit = fit_smoothing(
            &points,
            &FitParams {
                n_control_points: self.config.fit.control_points,
                smoothing: self.config.fit.smoothing,
            },
        )?;
        Ok(Initialisation {
            affine,
            branch,
            points,
            spline: fit.spline,
            fit_residual_ss: fit.residual_ss,
        })
    }

    /// One refinement against all `views` so far (thesis 4.4). With `refine.align_views`, the
    /// newest view is first aligned against `spline` (the spline of the views before it) and its
    /// correction stored in it; every view enters the refinement with its correction applied (see
    /// [`crate::align`]).
    pub fn refine(&self, spline: &BSpline, views: &mut [PreparedView]) -> (BSpline, RefineReport) {
        let cfg = &self.config.refine;
        let n = views.len();
        // Frames 0 and 1 made the initial spline together; later views are aligned one by one.
        if cfg.align_views && n >= 3 {
            let prior = AlignPrior {
                sigma_m: cfg.align_sigma_m,
                sigma_rad: cfg.align_sigma_deg.to_radians(),
                robust_scale_px: ALIGN_SCALE_PX,
            };
            let around = views[n - 2].correction;
            let newest = &views[n - 1];
            let correction = align_view(
                spline,
                &self.rectified,
                &newest.world_from_camera.inverse(),
                &newest.skeleton_distance,
                &prior,
                &around,
            );
            views[n - 1].correction = correction;
        }
        self.refit(spline, views)
    }

    /// One refinement against all `views` as they are (their corrections kept): the refit of an
    /// estimate after a view was dropped ([`crate::estimator`]).
    pub fn refit(&self, spline: &BSpline, views: &[PreparedView]) -> (BSpline, RefineReport) {
        self.refit_with_height(spline, views, None)
    }

    /// [`Reconstructor::refit`] with a height the cameras do not see (the surface felt under the
    /// grasp point; [`crate::estimator::Estimator::feel_surface`]).
    pub fn refit_with_height(
        &self,
        spline: &BSpline,
        views: &[PreparedView],
        height: Option<&HeightPrior>,
    ) -> (BSpline, RefineReport) {
        let cfg = &self.config.refine;
        let refine_views: Vec<RefineView<'_>> = views
            .iter()
            .map(|v| RefineView {
                camera_from_world: v.camera_from_world(),
                skeleton_distance: &v.skeleton_distance,
                skeleton_pixels: &v.skeleton_pixels,
            })
            .collect();
        refine_with_height(spline, &self.rectified, &refine_views, cfg, height)
    }

    /// `spline` in the robot's current belief: moved by the newest view's correction (the
    /// identity without `refine.align_views`). The control law and the grasp use this.
    pub fn in_current_frame(&self, spline: &BSpline, views: &[PreparedView]) -> BSpline {
        match views.last() {
            Some(v) if v.correction != ViewCorrection::identity() => {
                v.correction.apply_spline(spline)
            }
            _ => spline.clone(),
        }
    }

    /// The final grasp of `spline` (thesis 4.5).
    pub fn grasp(&self, spline: &BSpline) -> Grasp {
        plan_grasp(spline, &self.config.grasp)
    }
}

/// Runs the whole offline reconstruction over `frames` in order through one [`Estimator`], exactly
/// as the robot's spline-optimiser does live: `depth` goes with its frame, the first two usable
/// frames initialise, every further usable frame is one refinement cycle, an unusable frame is
/// skipped (see [`Reconstruction::records`]).
///
/// # Errors
/// Fewer than two frames, input of the wrong size, a depth map for a frame that does not exist,
/// or no two usable frames.
pub fn reconstruct(
    camera: Camera,
    frames: &[Frame],
    depth: &RelativeDepth,
    config: Config,
    clock: &dyn Clock,
) -> Result<Reconstruction, ReconstructError> {
    if frames.len() < 2 {
        return Err(ReconstructError::TooFewFrames { got: frames.len() });
    }
    if depth.frame >= frames.len() {
        return Err(ReconstructError::DepthFrame { frame: depth.frame });
    }
    let t = clock.now_ns();
    let mut estimator = Estimator::new(Reconstructor::new(camera, config));
    let map_ns = clock.now_ns().saturating_sub(t);
    for (i, frame) in frames.iter().enumerate() {
        estimator.push(frame, (i == depth.frame).then_some(depth), clock)?;
    }
    let mut r = estimator.finish(clock)?;
    r.timings.insert(
        0,
        StageTiming {
            stage: "undistort_map".into(),
            ns: map_ns,
        },
    );
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::extend_ends;
    use proptest::prelude::*;

    /// The steps of [`centreline_in_roi`] on the full image, as `prepare` did them before.
    fn centreline_full(mask: Mask, sk: &SkeletonConfig) -> Option<(Mask, Mask)> {
        let mask = if sk.majority_filter {
            majority_filter(&mask)
        } else {
            mask
        };
        if mask.count() == 0 {
            return None;
        }
        let mut skeleton = zhang_suen(&mask);
        if sk.prune_spurs_px > 0 {
            skeleton = prune_spurs(&skeleton, sk.prune_spurs_px);
        }
        if sk.extend_ends {
            skeleton = extend_ends(&skeleton, &mask, END_LOOKBACK_PX);
        }
        Some((mask, skeleton))
    }

    fn check(mask: &Mask, sk: &SkeletonConfig) {
        let full = centreline_full(mask.clone(), sk);
        let roi = centreline_in_roi(mask.clone(), sk);
        match (full, roi) {
            (None, None) => {}
            (Some((m, s)), Some((rm, rs, rp))) => {
                assert_eq!(m, rm, "filtered mask differs");
                assert_eq!(s, rs, "skeleton differs");
                assert_eq!(s.foreground().collect::<Vec<_>>(), rp, "pixel list differs");
            }
            (f, r) => panic!("full {:?} vs roi {:?}", f.is_some(), r.is_some()),
        }
    }

    fn configs() -> Vec<SkeletonConfig> {
        let mut out = vec![Config::thesis().skeleton, Config::default_config().skeleton];
        let mut all = Config::default_config().skeleton;
        all.majority_filter = true;
        all.extend_ends = true;
        all.prune_spurs_px = 6;
        out.push(all);
        let mut none = all;
        none.majority_filter = false;
        none.extend_ends = false;
        none.prune_spurs_px = 0;
        out.push(none);
        out
    }

    /// A mask of `bands` thick random strokes (each a chain of discs) and speckle, placed anywhere
    /// (touching the image border too).
    fn stroke_mask(
        w: usize,
        h: usize,
        strokes: &[(f64, f64, f64, f64, f64)],
        speckle: &[(usize, usize)],
    ) -> Mask {
        let mut m = Mask::filled(w, h, false);
        for &(x0, y0, x1, y1, r) in strokes {
            let n = 40;
            for k in 0..=n {
                let t = k as f64 / n as f64;
                // a bent stroke: a quadratic through a perpendicular offset
                let bend = 4.0 * t * (1.0 - t) * 0.3;
                let (x, y) = (
                    x0 + (x1 - x0) * t - (y1 - y0) * bend,
                    y0 + (y1 - y0) * t + (x1 - x0) * bend,
                );
                let ri = r.ceil() as i64;
                for dv in -ri..=ri {
                    for du in -ri..=ri {
                        let (u, v) = (x.round() as i64 + du, y.round() as i64 + dv);
                        if (du * du + dv * dv) as f64 <= r * r && m.contains(u, v) {
                            m.set(u as usize, v as usize, true);
                        }
                    }
                }
            }
        }
        for &(u, v) in speckle {
            if u < w && v < h {
                let b = *m.at(u, v);
                m.set(u, v, !b);
            }
        }
        m
    }

    #[test]
    fn roi_matches_the_full_image_on_fixed_masks() {
        let (w, h) = (90, 70);
        let cases = [
            Mask::filled(w, h, false),
            Mask::filled(w, h, true),
            stroke_mask(w, h, &[(-5.0, 10.0, 95.0, 60.0, 4.0)], &[]),
            stroke_mask(w, h, &[(10.0, 0.0, 80.0, 0.0, 3.0)], &[(45, 30)]),
            stroke_mask(
                w,
                h,
                &[(30.0, 30.0, 50.0, 40.0, 5.0), (0.0, 69.0, 89.0, 69.0, 2.0)],
                &[],
            ),
            stroke_mask(w, h, &[], &[(0, 0), (89, 69), (40, 40)]),
        ];
        for m in &cases {
            for sk in configs() {
                check(m, &sk);
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(96))]
        #[test]
        fn roi_matches_the_full_image_on_random_masks(
            w in 1usize..80,
            h in 1usize..60,
            strokes in prop::collection::vec(
                (-10.0f64..90.0, -10.0f64..70.0, -10.0f64..90.0, -10.0f64..70.0, 0.5f64..7.0),
                0..4,
            ),
            speckle in prop::collection::vec((0usize..80, 0usize..60), 0..30),
            cfg in 0usize..4,
        ) {
            let m = stroke_mask(w, h, &strokes, &speckle);
            check(&m, &configs()[cfg]);
        }

        #[test]
        fn roi_matches_the_full_image_on_noise(
            w in 1usize..40,
            h in 1usize..30,
            seed in any::<u64>(),
            density in 1u64..9,
            cfg in 0usize..4,
        ) {
            // dense random pixels: many ends, junctions and spurs, everywhere
            let mut x = seed | 1;
            let m = Mask::from_fn(w, h, |_, _| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                x % 10 < density
            });
            check(&m, &configs()[cfg]);
        }
    }
}
