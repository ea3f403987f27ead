//! The one estimator of an episode: views go in one at a time, the estimate comes out after each.
//!
//! Every driver of the method — the offline `reconstruct` of a capture folder, the simulator's
//! closed-loop episode runner and the spline-optimiser process of the graph — pushes its views into
//! an [`Estimator`] and nothing else, so that an episode recorded live replays offline to the
//! bit-identical spline. The estimator owns every rule of the episode:
//!
//! * **Initialisation** (thesis 4.1) from the first two usable views: the first usable view that
//!   carries a relative depth map is the *anchor*; the next usable view initialises the spline with
//!   it. A view before the anchor without depth cannot start the episode and is skipped.
//! * **Refinement** (thesis 4.4): every further usable view is one look-and-move cycle, a
//!   refinement against all usable views so far.
//! * **An unusable view is skipped**, never fatal: a mask with no DLO pixel, an initialisation
//!   that fails with that view, or a view the caller could not decode ([`Estimator::skip`]). The
//!   reason is kept in [`Estimator::records`] and the spline stands.
//! * **A view that disagrees with all the others** after a refinement (the quality gate's
//!   residual limit near the grasp point, while every other view agrees closely) is dropped and
//!   the spline refitted without it (`quality.drop_disagreeing`; at most
//!   `quality.max_dropped_views`, never one of the initialisation's two views). Its record
//!   becomes [`ViewUse::Dropped`]; the gate's verdict names it.
//! * **The view corrections** of `refine.align_views` stay inside the estimator: the spline is in
//!   the frame of the first views ([`Estimator::spline`]); the control law and the grasp use it in
//!   the robot's current belief ([`Estimator::current_spline`], [`Estimator::grasp`]).
//!
//! Input the estimator cannot take at all — a mask or depth map of another size than the camera,
//! a depth map named for another view — is an error of the caller and changes nothing.
//!
//! ```
//! use dlo_core::camera::{Camera, Distortion};
//! use dlo_core::clock::StepClock;
//! use dlo_core::config::Config;
//! use dlo_core::estimator::{Estimator, ViewUse};
//! use dlo_core::grid::Grid;
//! use dlo_core::pipeline::{Frame, Reconstructor};
//! use dlo_core::pose::Pose;
//!
//! let camera = Camera::new(64, 48, 50.0, 50.0, 32.0, 24.0, Distortion::default()).unwrap();
//! let mut estimator = Estimator::new(Reconstructor::new(camera, Config::default_config()));
//! // The segmenter found nothing in this view: it is skipped, with the reason.
//! let frame = Frame { mask: Grid::filled(64, 48, false), world_from_camera: Pose::identity() };
//! let record = estimator.push(&frame, None, &StepClock::new(0)).unwrap();
//! assert!(matches!(&record.used, ViewUse::Skipped { stage: "prepare", .. }));
//! assert!(estimator.spline().is_none());
//! ```

use crate::bspline::BSpline;
use crate::clock::Clock;
use crate::edt::distance_to_background;
use crate::grasp::Grasp;
use crate::pipeline::{
    Cycle, Frame, Initialisation, PreparedView, ReconstructError, Reconstruction, Reconstructor,
    RectifiedDepth, RelativeDepth, StageTiming,
};
use crate::quality::{view_residual_px, MIN_RESIDUAL_LIMIT_PX};
use crate::refine::{HeightAt, HeightPrior, RefineReport};

/// Samples along the whole estimate for the consensus of the views.
const CONSENSUS_SAMPLES: usize = 200;

/// What became of one pushed view.
#[derive(Debug, Clone, PartialEq)]
pub enum ViewUse {
    /// The anchor of the initialisation (it carries the depth); no spline yet.
    Anchor,
    /// With the anchor, it made the initial spline.
    Initialised,
    /// It refined the spline (one look-and-move cycle).
    Refined,
    /// Used, then dropped: its residual near the grasp point disagreed with the consensus of
    /// the others when frame `at_frame` came, and the spline was refitted without it
    /// ([`crate::quality::QualityConfig::drop_disagreeing`]).
    Dropped {
        /// Its residual then (px).
        residual_px: f64,
        /// The frame whose refinement dropped it.
        at_frame: usize,
    },
    /// Not used; the estimate stands as it was.
    Skipped {
        /// Where it failed: `input` (the caller could not decode it), `prepare`, `initialise`.
        stage: &'static str,
        /// Why.
        reason: ReconstructError,
    },
}

impl ViewUse {
    /// A one-word name for diagnostics: `anchor`, `initialised`, `refined`, `skipped`.
    pub fn name(&self) -> &'static str {
        match self {
            ViewUse::Anchor => "anchor",
            ViewUse::Initialised => "initialised",
            ViewUse::Refined => "refined",
            ViewUse::Dropped { .. } => "dropped",
            ViewUse::Skipped { .. } => "skipped",
        }
    }

    /// Whether the view is in the estimate now (not skipped, not dropped).
    pub fn is_used(&self) -> bool {
        !matches!(self, ViewUse::Skipped { .. } | ViewUse::Dropped { .. })
    }
}

/// One pushed view and what became of it.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewRecord {
    /// The view's index in push order (the frame number).
    pub frame: usize,
    /// What it did.
    pub used: ViewUse,
}

/// The method's state over one episode. See the [module documentation](self) for its rules.
#[derive(Debug, Clone)]
pub struct Estimator {
    method: Reconstructor,
    /// The usable views, in push order (the anchor first).
    views: Vec<PreparedView>,
    /// The views dropped for disagreeing, as the gate saw them then.
    dropped: Vec<crate::quality::ViewQuality>,
    /// The anchor's depth, until the initialisation.
    anchor_depth: Option<RectifiedDepth>,
    /// The anchor's skeleton pixels with a finite depth, and all of them (for the gate).
    anchor_depth_finite: Option<(usize, usize)>,
    init: Option<Initialisation>,
    spline: Option<BSpline>,
    cycles: Vec<Cycle>,
    records: Vec<ViewRecord>,
    timings: Vec<StageTiming>,
    surface: Option<SurfaceFix>,
}

/// What the surface felt under the grasp point made of the estimate ([`Estimator::feel_surface`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceFix {
    /// The surface felt (m, world z in the robot's belief).
    pub surface_z_m: f64,
    /// The DLO's radius from the views' mask widths (m): the median over the views of each
    /// one's median half-width at its skeleton pixels, at the grasp point's depth.
    pub radius_m: f64,
    /// The estimate's height at the grasp point before (m).
    pub before_z_m: f64,
    /// The same after the refinement with the height prior (m).
    pub after_z_m: f64,
    /// That refinement's work.
    pub refine: RefineReport,
}

/// Why [`Estimator::feel_surface`] left the estimate as it was.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurfaceError {
    /// There is no estimate yet.
    #[error("surface: no estimate to hold to it")]
    NoEstimate,
    /// The configuration has no descent, or its `surface_sigma_m` is 0.
    #[error("surface: off (grasp.descent.surface_sigma_m is 0 or there is no descent)")]
    Off,
    /// The height given is not a finite number.
    #[error("surface: the felt height {0} is not finite")]
    NotFinite(f64),
    /// No view shows the DLO's width near the grasp point.
    #[error("surface: no view gives the DLO's radius (no skeleton pixel in the mask)")]
    NoRadius,
}

/// The DLO's radius (m) in `view`: its mask's median half-width at its skeleton pixels,
/// `R = Z·(d − ½)/f` as [`crate::init::back_project_branch`] reads it, at the depth `Z` of
/// `point` (world) in the view.
fn radius_in_view(
    camera: &crate::camera::Camera,
    view: &PreparedView,
    point: &nalgebra::Point3<f64>,
) -> Option<f64> {
    let z = view.camera_from_world().transform_point(point).z;
    if z.is_nan() || z <= 0.0 {
        return None;
    }
    let inside = distance_to_background(&view.mask);
    let mut d: Vec<f64> = view
        .skeleton_pixels
        .iter()
        .filter_map(|&(u, v)| {
            let (u, v) = (u.round(), v.round());
            if u < 0.0 || v < 0.0 {
                return None;
            }
            let (u, v) = (u as usize, v as usize);
            (u < inside.width() && v < inside.height())
                .then(|| f64::from(*inside.at(u, v)))
                .filter(|d| d.is_finite() && *d > 0.0)
        })
        .collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some(z * (d[d.len() / 2] - 0.5).max(0.0) / camera.fx())
}

impl Estimator {
    /// A new episode for `method` (cloning a [`Reconstructor`] is cheap: the undistortion map is
    /// shared).
    pub fn new(method: Reconstructor) -> Self {
        Estimator {
            method,
            views: Vec::new(),
            dropped: Vec::new(),
            anchor_depth: None,
            anchor_depth_finite: None,
            init: None,
            spline: None,
            cycles: Vec::new(),
            records: Vec::new(),
            timings: Vec::new(),
            surface: None,
        }
    }

    /// A surface felt under the grasp point at height `surface_z_m` (world z in the robot's
    /// current belief: the contact-guarded descent's fingertips where the force rose, less how far
    /// the force says they were in). The DLO rests on it, so its centreline lies one radius
    /// above; the table is level, so it lies there wherever it rests on the table. The estimate
    /// is moved to that height at the grasp point and refined once more against every view with
    /// the mean height of its samples (the support plane's `z̄`) held there by
    /// `grasp.descent.surface_sigma_m` ([`HeightPrior`], [`HeightAt::Mean`]; timed as
    /// `surface`). The views then place it in x and y along their rays at the height they could
    /// not measure themselves (their baselines are short). Holding the whole plane rather than
    /// the one point felt keeps the estimate level: seeds 1–3, median error 6.2 mm with the point
    /// held, 4.6 mm with the plane (docs/results.md, "The felt surface").
    ///
    /// # Errors
    /// No estimate, the prior off in the configuration, a height that is not finite, or no view
    /// that shows the DLO's width: the estimate is unchanged.
    pub fn feel_surface(
        &mut self,
        surface_z_m: f64,
        clock: &dyn Clock,
    ) -> Result<&SurfaceFix, SurfaceError> {
        let config = self.method.config();
        let sigma = config.grasp.descent.map_or(0.0, |d| d.surface_sigma_m);
        if sigma <= 0.0 {
            return Err(SurfaceError::Off);
        }
        if !surface_z_m.is_finite() {
            return Err(SurfaceError::NotFinite(surface_z_m));
        }
        let Some(spline) = self.spline.as_ref() else {
            return Err(SurfaceError::NoEstimate);
        };
        let t = clock.now_ns();
        let u = crate::grasp::grasp_parameter(spline, config.grasp.point);
        let at = spline.point(u);
        let camera = self.method.rectified_camera();
        let mut radii: Vec<f64> = self
            .views
            .iter()
            .filter_map(|v| radius_in_view(camera, v, &at))
            .collect();
        if radii.is_empty() {
            return Err(SurfaceError::NoRadius);
        }
        radii.sort_by(f64::total_cmp);
        let radius = radii[radii.len() / 2];
        let z0 = surface_z_m + radius;
        let mut start = spline.clone();
        let lift = z0 - at.z;
        for c in start.control_points_mut() {
            c.z += lift;
        }
        let prior = HeightPrior {
            at: HeightAt::Mean,
            z_m: z0,
            sigma_m: sigma,
        };
        let (refined, report) = self
            .method
            .refit_with_height(&start, &self.views, Some(&prior));
        let after = refined.point(u).z;
        self.spline = Some(refined);
        self.timed("surface".into(), t, clock);
        Ok(self.surface.insert(SurfaceFix {
            surface_z_m,
            radius_m: radius,
            before_z_m: at.z,
            after_z_m: after,
            refine: report,
        }))
    }

    /// What the felt surface made of the estimate, once [`Estimator::feel_surface`] held it.
    pub fn surface(&self) -> Option<&SurfaceFix> {
        self.surface.as_ref()
    }

    /// The method.
    pub fn method(&self) -> &Reconstructor {
        &self.method
    }

    /// Adds the next view: its mask and reported pose, and the relative depth if the perception
    /// computed one for it (only the anchor's depth is used). Returns what became of the view.
    ///
    /// # Errors
    /// A mask or depth map whose size differs from the camera's, or a depth map named for another
    /// view: the estimator is unchanged.
    pub fn push(
        &mut self,
        frame: &Frame,
        depth: Option<&RelativeDepth>,
        clock: &dyn Clock,
    ) -> Result<&ViewRecord, ReconstructError> {
        let index = self.records.len();
        if let Some(d) = depth {
            if d.frame != index {
                return Err(ReconstructError::DepthFrame { frame: d.frame });
            }
            let expected = (
                self.method.rectified_camera().width(),
                self.method.rectified_camera().height(),
            );
            let got = (d.values.width(), d.values.height());
            if got != expected {
                return Err(ReconstructError::DepthSize { expected, got });
            }
        }
        let t = clock.now_ns();
        let prepared = self.method.prepare(index, frame);
        self.timed(format!("prepare[{index}]"), t, clock);
        let view = match prepared {
            Ok(view) => view,
            Err(e @ ReconstructError::MaskSize { .. }) => return Err(e),
            Err(reason) => {
                return Ok(self.record(
                    index,
                    ViewUse::Skipped {
                        stage: "prepare",
                        reason,
                    },
                ))
            }
        };
        let used = match (&self.spline, self.views.is_empty()) {
            (None, true) => match depth {
                Some(d) => {
                    let on_dlo = view
                        .skeleton
                        .data()
                        .iter()
                        .zip(d.values.data())
                        .filter(|(on, _)| **on);
                    let (finite, total) = on_dlo.fold((0, 0), |(f, t), (_, v)| {
                        (f + usize::from(v.is_finite()), t + 1)
                    });
                    // rectified now, for the initialisation with the next view, rather than a
                    // copy of the raw map kept until then; timed as the initialisation's part
                    let t = clock.now_ns();
                    let rectified = self.method.rectify_depth(&view, d)?;
                    self.timed(format!("initialise[{index}]"), t, clock);
                    self.anchor_depth_finite = Some((finite, total));
                    self.views.push(view);
                    self.anchor_depth = Some(rectified);
                    ViewUse::Anchor
                }
                None => ViewUse::Skipped {
                    stage: "initialise",
                    reason: ReconstructError::NoDepth { frame: index },
                },
            },
            (None, false) => {
                let t = clock.now_ns();
                let init = match &self.anchor_depth {
                    Some(d) => self.method.initialise_rectified(&self.views[0], &view, d),
                    None => Err(ReconstructError::NoDepth {
                        frame: self.views[0].frame,
                    }),
                };
                self.timed("initialise".into(), t, clock);
                match init {
                    Ok(init) => {
                        self.views.push(view);
                        self.spline = Some(init.spline.clone());
                        self.init = Some(init);
                        self.anchor_depth = None;
                        ViewUse::Initialised
                    }
                    Err(reason) => ViewUse::Skipped {
                        stage: "initialise",
                        reason,
                    },
                }
            }
            (Some(spline), _) => {
                let before = spline.clone();
                self.views.push(view);
                let t = clock.now_ns();
                let (mut refined, mut report) = self.method.refine(&before, &mut self.views);
                self.timed(format!("refine[{index}]"), t, clock);
                let t = clock.now_ns();
                let mut dropped_any = false;
                while let Some((worst, residual_px)) = self.disagreeing_view(&refined) {
                    let gone = self.views.remove(worst);
                    dropped_any = true;
                    let mut seen = crate::quality::view_quality(
                        &gone,
                        &self.grasp_points(&refined),
                        &[],
                        self.method.rectified_camera(),
                    );
                    seen.dropped_at = Some(index);
                    self.dropped.push(seen);
                    let dropped = ViewUse::Dropped {
                        residual_px,
                        at_frame: index,
                    };
                    if gone.frame == index {
                        // The newest view itself: the spline of the views before it stands.
                        self.records.push(ViewRecord {
                            frame: index,
                            used: dropped,
                        });
                        (refined, report) = (before.clone(), RefineReport::default());
                    } else {
                        self.records[gone.frame].used = dropped;
                        (refined, report) = self.method.refit(&before, &self.views);
                    }
                }
                if dropped_any {
                    self.timed(format!("refit[{index}]"), t, clock);
                }
                self.cycles.push(Cycle {
                    frame: index,
                    refine: report,
                    spline: refined.clone(),
                });
                self.spline = Some(refined);
                if self.records.len() > index {
                    // The newest view was dropped: its record is written.
                    return Ok(&self.records[index]);
                }
                ViewUse::Refined
            }
        };
        Ok(self.record(index, used))
    }

    /// The points of `spline` near its grasp point, where the gate judges the views.
    fn grasp_points(&self, spline: &BSpline) -> Vec<nalgebra::Point3<f64>> {
        let config = self.method.config();
        let u = crate::grasp::grasp_parameter(spline, config.grasp.point);
        crate::quality::window(spline, u, config.quality.grasp_window_m)
            .into_iter()
            .map(|u| spline.point(u))
            .collect()
    }

    /// The view (index into the views, residual px) that disagrees with the consensus of the
    /// others on `spline`: the one farthest from it near the grasp point, over the gate's limit,
    /// while every other view agrees closely — within a quarter of the limit (at least
    /// [`MIN_RESIDUAL_LIMIT_PX`]) near the grasp point and over the whole estimate.
    ///
    /// `None` when the gate or its dropping is off, when `quality.max_dropped_views` are dropped
    /// already, when fewer than four views are in (three must stay: two could not out-vote one
    /// another), or when the farthest is one of the two views of the initialisation: the
    /// estimate rests on them, so it is refused then, not made to agree with them by dropping
    /// the others. The close agreement asked of the others is what keeps a wrong estimate from
    /// being confirmed: with a wrong mask in the anchor view (masks of frames 0 and 5 swapped),
    /// views 1–4, close to one another, agree with the wrong estimate, frame 5 disagrees by
    /// 178 px, and only the anchor's own 22 px over the whole estimate says that it, not frame 5,
    /// is the odd one.
    fn disagreeing_view(&self, spline: &BSpline) -> Option<(usize, f64)> {
        let quality = &self.method.config().quality;
        if !(quality.enabled && quality.drop_disagreeing)
            || self.dropped.len() >= quality.max_dropped_views
            || self.views.len() <= 3
        {
            return None;
        }
        let camera = self.method.rectified_camera();
        let limit = quality.residual_limit_px(camera);
        let close = (limit / 4.0).max(MIN_RESIDUAL_LIMIT_PX);
        let near = self.grasp_points(spline);
        let (u0, u1) = spline.domain();
        let whole: Vec<_> = (0..CONSENSUS_SAMPLES)
            .map(|i| spline.point(u0 + (u1 - u0) * i as f64 / (CONSENSUS_SAMPLES - 1) as f64))
            .collect();
        let residuals: Vec<f64> = self
            .views
            .iter()
            .map(|v| view_residual_px(&near, v, camera))
            .collect();
        let (worst, residual) = residuals
            .iter()
            .copied()
            .enumerate()
            .filter(|(_, r)| r.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        if worst < 2 || residual <= limit {
            return None;
        }
        // NaN: the view does not see that part (or none of the estimate); it says nothing.
        let agree = |i: usize| {
            let (n, w) = (
                residuals[i],
                view_residual_px(&whole, &self.views[i], camera),
            );
            !(n > close || w > close)
        };
        (0..self.views.len())
            .filter(|&i| i != worst)
            .all(agree)
            .then_some((worst, residual))
    }

    /// Counts the next view as unusable without looking at it — the caller could not decode it
    /// (a mask of the wrong length, a non-finite pose) — with `reason` in its record.
    pub fn skip(&mut self, reason: impl Into<String>) -> &ViewRecord {
        let frame = self.records.len();
        let reason = ReconstructError::Unusable {
            frame,
            reason: reason.into(),
        };
        self.record(
            frame,
            ViewUse::Skipped {
                stage: "input",
                reason,
            },
        )
    }

    fn record(&mut self, frame: usize, used: ViewUse) -> &ViewRecord {
        self.records.push(ViewRecord { frame, used });
        let last = self.records.len() - 1;
        &self.records[last]
    }

    fn timed(&mut self, stage: String, start: u64, clock: &dyn Clock) {
        self.timings.push(StageTiming {
            stage,
            ns: clock.now_ns().saturating_sub(start),
        });
    }

    /// The current spline, in the frame of the first views; `None` before the initialisation.
    pub fn spline(&self) -> Option<&BSpline> {
        self.spline.as_ref()
    }

    /// The current spline in the robot's current belief (moved by the newest view's correction;
    /// the same as [`Estimator::spline`] without `refine.align_views`): what the control law and
    /// the grasp use.
    pub fn current_spline(&self) -> Option<BSpline> {
        self.spline
            .as_ref()
            .map(|s| self.method.in_current_frame(s, &self.views))
    }

    /// The grasp of the current estimate, in the robot's current belief (thesis 4.5).
    pub fn grasp(&self) -> Option<Grasp> {
        self.current_spline().map(|s| self.method.grasp(&s))
    }

    /// The initialisation, once made.
    pub fn initialisation(&self) -> Option<&Initialisation> {
        self.init.as_ref()
    }

    /// One per refinement, in order.
    pub fn cycles(&self) -> &[Cycle] {
        &self.cycles
    }

    /// Every pushed view and what became of it, in push order.
    pub fn records(&self) -> &[ViewRecord] {
        &self.records
    }

    /// The record of the newest view.
    pub fn last_record(&self) -> Option<&ViewRecord> {
        self.records.last()
    }

    /// The views dropped for disagreeing with the others, as the gate saw them then.
    pub fn dropped(&self) -> &[crate::quality::ViewQuality] {
        &self.dropped
    }

    /// The usable views (rectified masks, skeletons, corrections), in push order.
    pub fn views(&self) -> &[PreparedView] {
        &self.views
    }

    /// Per-stage timings so far: `prepare[i]`, `initialise`, `refine[i]`.
    pub fn timings(&self) -> &[StageTiming] {
        &self.timings
    }

    /// Views pushed so far.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// Whether no view was pushed yet.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }

    /// The skipped views' reasons, in push order (`frame i: ...`).
    pub fn skipped(&self) -> impl Iterator<Item = &ReconstructError> {
        self.records.iter().filter_map(|r| match &r.used {
            ViewUse::Skipped { reason, .. } => Some(reason),
            _ => None,
        })
    }

    /// Why there is no spline: the skipped views' reasons, or that too few views came.
    pub fn why_no_spline(&self) -> ReconstructError {
        let skipped: Vec<String> = self.skipped().map(ToString::to_string).collect();
        ReconstructError::NotInitialised {
            views: self.records.len(),
            skipped: if skipped.is_empty() {
                "none".into()
            } else {
                skipped.join("; ")
            },
        }
    }

    /// The quality gate's verdict on the current estimate ([`crate::quality`]); `None` before
    /// there is one. The estimate is final (its views' residuals are judged too) once the
    /// episode's views are in: the two of the initialisation and one per `control.cycles`.
    pub fn quality(&self) -> Option<crate::quality::Quality> {
        let spline = self.spline.as_ref()?;
        let config = self.method.config();
        Some(crate::quality::assess(
            &config.quality,
            spline,
            &self.views,
            self.method.rectified_camera(),
            self.anchor_depth_finite,
            crate::grasp::grasp_parameter(spline, config.grasp.point),
            self.records.len() >= 2 + config.control.cycles,
            &self.dropped,
        ))
    }

    /// The whole result, with the grasp of the final estimate (timed as `grasp`).
    ///
    /// # Errors
    /// [`ReconstructError::NotInitialised`] when no two usable views came.
    pub fn finish(mut self, clock: &dyn Clock) -> Result<Reconstruction, ReconstructError> {
        let t = clock.now_ns();
        let grasp = self.grasp();
        self.timed("grasp".into(), t, clock);
        let (Some(grasp), Some(spline), Some(init)) = (grasp, self.spline.take(), self.init.take())
        else {
            return Err(self.why_no_spline());
        };
        let quality = crate::quality::assess(
            &self.method.config().quality,
            &spline,
            &self.views,
            self.method.rectified_camera(),
            self.anchor_depth_finite,
            crate::grasp::grasp_parameter(&spline, self.method.config().grasp.point),
            true,
            &self.dropped,
        );
        Ok(Reconstruction {
            camera: self.method.rectified_camera().clone(),
            quality,
            spline,
            grasp,
            init,
            cycles: self.cycles,
            views: self.views,
            records: self.records,
            timings: self.timings,
        })
    }
}
