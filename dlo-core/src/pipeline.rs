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
use crate::centreline::{chain_branches, majority_filter, prune_spurs};
use crate::config::{AffineModel, Config};
use crate::edt::{distance_to_background, distance_to_foreground};
use crate::estimator::{Estimator, ViewRecord};
use crate::fit::{fit_smoothing, FitError, FitParams};
use crate::grasp::{plan_grasp, Grasp};
use crate::grid::{Grid, Mask};
use crate::init::{back_project_branch, estimate_affine, AffineError, AffineEstimate, DepthKind};
use crate::pose::{CameraOptical, Pose, World};
use crate::refine::{refine, RefineReport, RefineView};
use crate::skeleton::{branches, extend_ends, longest_branch, Branch, SkeletonParams};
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
    /// Stage name: `prepare[i]`, `initialise`, `refine[i]`, `grasp`.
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

/// Skeleton pixels walked back from an end for its direction.
const END_LOOKBACK_PX: usize = 8;

/// Scale of the bounded loss of view alignment (px).
const ALIGN_SCALE_PX: f64 = 4.0;

/// At most this many skeleton pixels per view enter the coverage term.
const MAX_COVERAGE_PIXELS: usize = 80;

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
        let sk = &self.config.skeleton;
        let mask = if sk.majority_filter {
            majority_filter(&mask)
        } else {
            mask
        };
        if mask.count() == 0 {
            return Err(ReconstructError::EmptyMask { frame: index });
        }
        let mut skeleton = zhang_suen(&mask);
        if sk.prune_spurs_px > 0 {
            skeleton = prune_spurs(&skeleton, sk.prune_spurs_px);
        }
        if sk.extend_ends {
            skeleton = extend_ends(&skeleton, &mask, END_LOOKBACK_PX);
        }
        let skeleton_distance = distance_to_foreground(&skeleton).map_err(empty)?;
        let pixels: Vec<(usize, usize)> = skeleton.foreground().collect();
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

    /// Initialises the spline from views 0 and 1 and frame 0's relative depth (thesis 4.1).
    pub fn initialise(
        &self,
        view0: &PreparedView,
        view1: &PreparedView,
        depth: &RelativeDepth,
    ) -> Result<Initialisation, ReconstructError> {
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
            self.map.remap_f32(&depth.values, f32::NAN).map_err(|_| {
                ReconstructError::DepthSize {
                    expected: self.size(),
                    got,
                }
            })?
        };
        // Only frame 1's distance to its mask is needed (the affine's Chamfer target).
        let mask_distance = distance_to_foreground(&view1.mask)
            .map_err(|_| ReconstructError::EmptyMask { frame: view1.frame })?;
        let kind = match self.config.depth.affine {
            AffineModel::Depth => DepthKind::Depth,
            AffineModel::Capture => depth.kind,
        };
        let affine = estimate_affine(
            &self.rectified,
            &relative,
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
                sk.join_gap_px,
                MAX_JOIN_TURN_RAD,
            )
        } else {
            longest_branch(&view0.skeleton, &inside, &params)
        }
        .ok_or(no_branch)?;
        let points = back_project_branch(
            &self.rectified,
            &relative,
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
        let cfg = &self.config.refine;
        let refine_views: Vec<RefineView<'_>> = views
            .iter()
            .map(|v| RefineView {
                camera_from_world: if v.correction == ViewCorrection::identity() {
                    v.world_from_camera.inverse()
                } else {
                    v.correction.apply(&v.world_from_camera.inverse())
                },
                skeleton_distance: &v.skeleton_distance,
                skeleton_pixels: &v.skeleton_pixels,
            })
            .collect();
        refine(spline, &self.rectified, &refine_views, cfg)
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
