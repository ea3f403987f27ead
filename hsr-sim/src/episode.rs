//! The closed loop: the real pipeline driving the simulated robot through one episode (thesis
//! 5.3, "Protocol").
//!
//! 1. At the initial pose in front of the table, capture frame 0 (and its relative depth); move to
//!    the predefined second pose and capture frame 1; initialise the spline from both.
//! 2. Four look-and-move cycles: the control law moves the palm the fraction γ of the way to the
//!    hover pose above the current grasp point, a new frame is captured, and the spline is refined
//!    against all frames so far.
//! 3. The final grasp is planned and executed; the gripper model decides whether the DLO is caught.
//!
//! Everything the method sees comes through the emulated perception and the robot's reported
//! poses; the truth is only used to render and to judge. The episode is deterministic for the
//! scene, the settings and the configuration. A failure anywhere — no detection, an initialisation
//! that cannot be made, a command out of reach — ends the episode with no further motion and the
//! reason recorded, as on the robot.

use dlo_core::bspline::BSpline;
use dlo_core::camera::Camera;
use dlo_core::estimator::{Estimator, SurfaceFix, ViewUse};
use dlo_core::grasp::{control_step, hover_pose, Grasp};
use dlo_core::grid::{Grid, Mask};
use dlo_core::init::DepthKind;
use dlo_core::metrics::{
    common_motion, common_offset, evaluate, CommonMotion, CommonOffset, Metrics,
};
use dlo_core::pipeline::{Clock, Frame, Reconstructor, RelativeDepth, StageTiming};
use dlo_core::pose::{CameraOptical, Palm, Pose, World};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::contact::{guarded_grasp, Descent, ForceSensor, GuardedEnd};
use crate::emulate::{disparity, segment, PerceptionSpec};
use crate::gripper::{GraspOutcome, Gripper};
use crate::layout::Scene;
use crate::render::Renderer;
use crate::rig::{hand_camera, Rig, TrueCamera};
use crate::robot::{RobotSpec, SimRobot};
use crate::synth::reference_spline;

/// Which perception errors to emulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Perception {
    /// The exact masks and an exact affine of inverse depth.
    Exact,
    /// The calibrated defaults of the scene's DLO and texture
    /// ([`PerceptionSpec::for_condition`]).
    Modelled,
    /// The calibrated defaults with the depth model's errors changed: the thin-object bias
    /// scaled by `thin`, the non-affine warp's amplitude set to `warp_rel`.
    ModelledDepth {
        /// Factor on the thin-object bias.
        thin: f64,
        /// The warp's amplitude ([`PerceptionSpec::lowfreq_rel`]).
        warp_rel: f64,
    },
    /// The model before issue 12 ([`PerceptionSpec::for_condition_simple`]).
    ModelledSimple,
    /// These errors.
    Custom(PerceptionSpec),
}

impl Perception {
    /// Parses `modelled`, `modelled-simple` or `exact`; `modelled` takes the overrides
    /// `thin=` (a factor on the thin-object bias of the depth) and `warp_rel=` (the amplitude of
    /// its non-affine warp), e.g. `modelled,thin=0,warp_rel=0.03` (= `modelled-simple`).
    pub fn parse(name: &str) -> Result<Perception, String> {
        let mut parts = name.split(',');
        let base = match parts.next().unwrap_or_default() {
            "modelled" => Perception::Modelled,
            "modelled-simple" => Perception::ModelledSimple,
            "exact" => Perception::Exact,
            other => {
                return Err(format!(
                    "{other}: expected `modelled`, `modelled-simple` or `exact` (`modelled` with ,thin=..,warp_rel=..)"
                ))
            }
        };
        let (mut thin, mut warp_rel) = (1.0, crate::emulate::LOWFREQ_REL);
        let mut any = false;
        for part in parts {
            if base != Perception::Modelled {
                return Err(format!("{name}: only `modelled` takes overrides"));
            }
            let (key, value) = part
                .split_once('=')
                .ok_or_else(|| format!("{name}: `{part}` is not key=value"))?;
            let v: f64 = value
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite() && *v >= 0.0)
                .ok_or_else(|| format!("{name}: {key}={value} is not a number >= 0"))?;
            match key {
                "thin" => thin = v,
                "warp_rel" => warp_rel = v,
                other => return Err(format!("{name}: unknown key `{other}` (thin, warp_rel)")),
            }
            any = true;
        }
        Ok(if any {
            Perception::ModelledDepth { thin, warp_rel }
        } else {
            base
        })
    }
}

/// How to run an episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSettings {
    /// Perception errors.
    pub perception: Perception,
    /// The robot's errors and reach.
    pub robot: RobotSpec,
    /// The gripper.
    pub gripper: Gripper,
    /// The wrist force sensor a contact-guarded descent reads (`[grasp.descent]` of the method).
    pub force_sensor: ForceSensor,
    /// Keep every view's RGB image and true mask (for exporting the episode).
    pub keep_images: bool,
    /// How often a view in which the perception finds no DLO is taken again from the same pose,
    /// as the graph's `[rt_loop] perception_retries` (whose default, 1, is this default).
    pub perception_retries: u32,
}

impl EpisodeSettings {
    /// The perception errors these settings emulate for `scene`.
    pub fn perception_spec(&self, scene: &Scene) -> PerceptionSpec {
        match self.perception {
            Perception::Exact => PerceptionSpec::exact(),
            Perception::Modelled => {
                PerceptionSpec::for_condition(scene.spec.kind, scene.spec.texture)
            }
            Perception::ModelledDepth { thin, warp_rel } => {
                let spec = PerceptionSpec::for_condition(scene.spec.kind, scene.spec.texture);
                PerceptionSpec {
                    thin_bias: spec.thin_bias * thin,
                    lowfreq_rel: warp_rel,
                    ..spec
                }
            }
            Perception::ModelledSimple => {
                PerceptionSpec::for_condition_simple(scene.spec.kind, scene.spec.texture)
            }
            Perception::Custom(spec) => spec,
        }
    }
}

impl Default for EpisodeSettings {
    /// Modelled perception, the HSR's drift, the default gripper, no images kept.
    fn default() -> Self {
        Self {
            perception: Perception::Modelled,
            robot: RobotSpec::hsr(),
            gripper: Gripper::default(),
            force_sensor: ForceSensor::hsr(),
            keep_images: false,
            perception_retries: 1,
        }
    }
}

/// One captured view.
#[derive(Debug, Clone)]
pub struct EpisodeView {
    /// What the method got: the emulated mask and the reported camera pose.
    pub frame: Frame,
    /// The true camera pose.
    pub true_world_from_camera: Pose<World, CameraOptical>,
    /// The rendered colour image (when kept).
    pub rgb: Option<Grid<[u8; 3]>>,
    /// The exact DLO mask (when kept).
    pub true_mask: Option<Mask>,
}

/// How an episode ended.
#[derive(Debug, Clone, PartialEq)]
pub enum EpisodeEnd {
    /// The grasp was executed; the gripper model's verdict.
    Grasped(GraspOutcome),
    /// The episode stopped before the grasp, in a safe state.
    Stopped {
        /// Where: `initialise`, `move[2]`, `grasp`, ...
        stage: String,
        /// Why.
        reason: String,
    },
}

/// A finished episode.
#[derive(Debug, Clone)]
pub struct Episode {
    /// The raw hand camera.
    pub camera: Camera,
    /// The views, in capture order.
    pub views: Vec<EpisodeView>,
    /// The relative depth of the first view in which the perception found the DLO (the
    /// estimator's anchor; `depth.frame` names it), or of the last view when none did.
    pub depth: RelativeDepth,
    /// The true affine of the relative depth, (a, b).
    pub affine: (f64, f64),
    /// The ground truth, one spline per strand (the main strand first).
    pub references: Vec<BSpline>,
    /// The spline after each stage: the initial one, then one per cycle (the estimate the loop
    /// plans from; a cycle whose view saw nothing repeats it).
    pub splines: Vec<BSpline>,
    /// The planned grasp (also when executing it stopped the episode).
    pub grasp: Option<Grasp>,
    /// The true palm pose at closure.
    pub true_grasp_palm: Option<Pose<World, Palm>>,
    /// The contact-guarded descent before the closure, when the method asked for one.
    pub descent: Option<Descent>,
    /// What the surface felt by the descent made of the estimate
    /// (`grasp.descent.surface_sigma_m`; [`dlo_core::estimator::Estimator::feel_surface`]).
    pub surface: Option<SurfaceFix>,
    /// The estimate after that, in the frame of [`Episode::splines`]: the final estimate.
    pub after_contact: Option<BSpline>,
    /// How it ended.
    pub end: EpisodeEnd,
    /// The final spline against the strand it matches best (see [`Episode::metrics`]).
    pub metrics: Option<Metrics>,
    /// Which strand `metrics` is against.
    pub matched_strand: usize,
    /// Per-stage timings of the method (`prepare[i]`, `initialise`, `refine[i]`, `grasp`) and of
    /// the simulation (`render[i]`, `perceive[i]`).
    pub timings: Vec<StageTiming>,
    /// The views the method skipped, with the reason (`frame i: ...`).
    pub skipped: Vec<String>,
}

impl Episode {
    /// Whether the DLO was grasped.
    pub fn success(&self) -> bool {
        matches!(&self.end, EpisodeEnd::Grasped(o) if o.success())
    }

    /// The final spline, if the episode got that far: after the felt surface when there is one
    /// ([`Episode::after_contact`]), else the last of [`Episode::splines`].
    pub fn spline(&self) -> Option<&BSpline> {
        self.after_contact.as_ref().or(self.splines.last())
    }

    /// The views' final estimate: the last cycle's, before any felt surface moved it. What the
    /// offline reconstruction of the exported capture gives bit for bit (the capture holds the
    /// views, not the contact).
    pub fn views_spline(&self) -> Option<&BSpline> {
        self.splines.last()
    }

    /// A one-word outcome for reports: `success`, the grasp failure, or `stopped`.
    pub fn outcome_name(&self) -> &'static str {
        match &self.end {
            EpisodeEnd::Grasped(o) => o.failure.map_or("success", |f| f.name()),
            EpisodeEnd::Stopped { .. } => "stopped",
        }
    }

    /// The median reconstruction error (m) of each spline of [`Episode::splines`] — after the
    /// initialisation, then after each cycle — against the strand the final spline matches.
    pub fn stage_errors(&self) -> Vec<f64> {
        let Some(reference) = self.references.get(self.matched_strand) else {
            return Vec::new();
        };
        self.splines
            .iter()
            .map(|s| evaluate(s, reference, None).error.median)
            .collect()
    }

    /// The executed grasp point's error against the matched strand (reference − estimate): the
    /// point planned on the last cycle's estimate, before any felt surface moved the estimate
    /// ([`Episode::metrics`]' grasp error is the final estimate's grasp point).
    pub fn planned_grasp_error(&self) -> Option<dlo_core::metrics::GraspError> {
        let reference = self.references.get(self.matched_strand)?;
        let planned = self.grasp.as_ref()?;
        evaluate(self.splines.last()?, reference, Some(planned.position)).grasp
    }

    /// The final spline's translation common to all of it against the strand it matches, and
    /// its metrics with that translation taken out ([`dlo_core::metrics::common_offset`]): the
    /// part of the error a bias shared by every view's pose makes, and the shape's error.
    pub fn common_offset(&self) -> Option<CommonOffset> {
        common_offset(self.spline()?, self.references.get(self.matched_strand)?)
    }

    /// The same with the common rigid motion ([`dlo_core::metrics::common_motion`]).
    pub fn common_motion(&self) -> Option<CommonMotion> {
        common_motion(self.spline()?, self.references.get(self.matched_strand)?)
    }

    /// Nanoseconds of the method's stages (what the robot's PC computes).
    pub fn compute_ns(&self) -> u64 {
        self.timings
            .iter()
            .filter(|t| !t.stage.starts_with("render") && !t.stage.starts_with("perceive"))
            .map(|t| t.ns)
            .sum()
    }
}

/// The parts shared by many episodes: the camera, its rays, the rig.
#[derive(Debug, Clone)]
pub struct Simulator {
    renderer: Renderer,
    rig: Rig,
}

impl Default for Simulator {
    fn default() -> Self {
        Self::new(hand_camera())
    }
}

impl Simulator {
    /// A simulator for `camera` (the raw hand camera).
    pub fn new(camera: Camera) -> Self {
        Self {
            renderer: Renderer::new(&camera),
            rig: Rig::default(),
        }
    }

    /// The raw camera.
    pub fn camera(&self) -> &Camera {
        self.renderer.camera()
    }

    /// The renderer.
    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }

    /// The rig.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Runs one episode of `scene` with `method` (set up for [`Simulator::camera`]): its views go
    /// through one [`Estimator`], as on the robot.
    pub fn run_episode(
        &self,
        scene: &Scene,
        method: &Reconstructor,
        settings: &EpisodeSettings,
        clock: &dyn Clock,
    ) -> Episode {
        Run::new(self, scene, method, settings, clock).go()
    }
}

/// The ground truth of `scene`: one reference spline per strand (the main strand first).
pub fn references(scene: &Scene) -> Vec<BSpline> {
    scene
        .strands
        .iter()
        .filter_map(|s| reference_spline(s).ok())
        .collect()
}

/// `spline` against the reference it matches best (lowest median error), with that
/// reference's index; `grasp` is the grasp point to judge, if any.
pub fn best_match(
    spline: &BSpline,
    references: &[BSpline],
    grasp: Option<Point3<f64>>,
) -> Option<(Metrics, usize)> {
    references
        .iter()
        .enumerate()
        .map(|(k, r)| (evaluate(spline, r, grasp), k))
        .min_by(|a, b| a.0.error.median.total_cmp(&b.0.error.median))
}

/// The random stream of the simulated robot's errors ([`stream_seed`]).
pub const ROBOT_STREAM: u64 = 1;
/// The random stream of the emulated perception's errors ([`stream_seed`]).
pub const PERCEPTION_STREAM: u64 = 2;
/// The random stream of the wrist force sensor's noise on ROS (`hsr-ros-sim`, [`stream_seed`]).
pub const WRENCH_STREAM: u64 = 3;
/// The random stream of the hand camera's calibration errors ([`stream_seed`],
/// [`true_camera`]).
pub const CAMERA_STREAM: u64 = 4;

/// The hand camera as it truly is in an episode of `scene` under `robot`: the calibration
/// errors drawn from the scene's camera stream. Every driver (this runner, the graph's camera
/// and emulated perception, the ROS simulator) renders with it and hands the method the nominal
/// camera.
pub fn true_camera(scene: &Scene, robot: &RobotSpec) -> TrueCamera {
    robot.camera.draw(stream_seed(scene, CAMERA_STREAM))
}

/// Seed of one of the episode's random streams, from the scene's seed and spec. The process
/// graph draws from the same streams in the same order, so it reproduces the episode exactly.
pub fn stream_seed(scene: &Scene, stream: u64) -> u64 {
    let s = scene.spec;
    s.seed
        .wrapping_mul(0x2545_F491_4F6C_DD1D)
        .wrapping_add(
            ((s.kind as u64) << 24) | ((s.texture as u64) << 16) | ((s.layout as u64) << 8),
        )
        .wrapping_add(stream.wrapping_mul(0x9E37_79B9))
}

struct Run<'a> {
    sim: &'a Simulator,
    scene: &'a Scene,
    estimator: Estimator,
    settings: &'a EpisodeSettings,
    clock: &'a dyn Clock,
    perception: PerceptionSpec,
    robot: SimRobot,
    /// Where the camera truly sits on the palm.
    true_rig: Rig,
    /// The renderer of the true intrinsics, when they differ from the nominal ones.
    true_renderer: Option<Renderer>,
    /// The palm pose the robot reported when its last move settled (once per move, as the
    /// robot's state message): the pose of the frame captured there and the control law's start.
    reported: Pose<World, Palm>,
    perception_rng: ChaCha8Rng,
    views: Vec<EpisodeView>,
    timings: Vec<StageTiming>,
    descent: Option<Descent>,
    surface: Option<SurfaceFix>,
    /// The planned grasp, once planned (kept when the grasp's execution stops the episode).
    planned: Option<Grasp>,
    /// The relative depth and its true affine of the first view with a detection; until then,
    /// of the last view (the perception computes it for every view until it finds the DLO).
    depth: Option<(RelativeDepth, (f64, f64))>,
    /// Whether the perception has found the DLO in any view yet.
    detected: bool,
}

/// What became of one look (a view and its retries).
enum Look {
    /// The estimator used the view.
    Used,
    /// The perception found the DLO, but the estimator could not use the view: the stage and
    /// the reason.
    Unusable(String, String),
    /// The perception found nothing, in the view and every retry from the same pose: the stage
    /// and the reason.
    NoDetection(String, String),
}

impl<'a> Run<'a> {
    fn new(
        sim: &'a Simulator,
        scene: &'a Scene,
        method: &'a Reconstructor,
        settings: &'a EpisodeSettings,
        clock: &'a dyn Clock,
    ) -> Self {
        let centre = Point3::new(
            scene.table.centre.x,
            scene.table.centre.y,
            scene.table.height_m,
        );
        let start = sim.rig.initial_palm(centre);
        let perception = settings.perception_spec(scene);
        let mut robot = SimRobot::new(settings.robot, start, stream_seed(scene, ROBOT_STREAM));
        let reported = robot.report_palm();
        let truth = true_camera(scene, &settings.robot);
        Self {
            sim,
            scene,
            estimator: Estimator::new(method.clone()),
            settings,
            clock,
            perception,
            robot,
            true_rig: truth.rig(),
            true_renderer: truth.camera(sim.camera()).map(|c| Renderer::new(&c)),
            reported,
            perception_rng: ChaCha8Rng::seed_from_u64(stream_seed(scene, PERCEPTION_STREAM)),
            views: Vec::new(),
            timings: Vec::new(),
            descent: None,
            surface: None,
            planned: None,
            depth: None,
            detected: false,
        }
    }

    fn timed<T>(&mut self, stage: String, f: impl FnOnce(&mut Self) -> T) -> T {
        let t = self.clock.now_ns();
        let out = f(self);
        let ns = self.clock.now_ns().saturating_sub(t);
        self.timings.push(StageTiming { stage, ns });
        out
    }

    /// Captures a view at the robot's current pose; returns its relative depth and the depth's
    /// true affine when asked.
    fn capture(&mut self, with_depth: bool) -> Option<(Grid<f32>, (f64, f64))> {
        let i = self.views.len();
        // The true camera, at the palm's pose when the image is exposed.
        let true_camera = self.true_rig.camera(&self.robot.view_palm());
        let view = self.timed(format!("render[{i}]"), |r| {
            let renderer = r.true_renderer.as_ref().unwrap_or(&r.sim.renderer);
            // Shading only when the images are kept: the method never sees them.
            if r.settings.keep_images {
                renderer.render_scene(&true_camera, r.scene)
            } else {
                renderer.trace_scene(&true_camera, r.scene)
            }
        });
        let (mask, depth) = self.timed(format!("perceive[{i}]"), |r| {
            let mask = segment(&view, r.scene, &r.perception, &mut r.perception_rng);
            let depth = with_depth.then(|| disparity(&view, &r.perception, &mut r.perception_rng));
            (mask, depth)
        });
        let reported = self.sim.rig.camera(&self.reported).canonical();
        let keep = self.settings.keep_images;
        self.views.push(EpisodeView {
            frame: Frame {
                mask,
                world_from_camera: reported,
            },
            true_world_from_camera: true_camera,
            rgb: view.rgb,
            true_mask: keep.then(|| view.mask.clone()),
        });
        depth
    }

    /// Moves the palm; once the move settles, the robot reports its pose.
    fn move_to(&mut self, command: &Pose<World, Palm>) -> Result<(), String> {
        self.robot.move_to(command).map_err(|e| e.to_string())?;
        self.reported = self.robot.report_palm();
        Ok(())
    }

    /// Captures the next view at the robot's current pose and gives it to the estimator. While the
    /// perception finds no DLO, the view is taken again from the same pose (a move to the pose
    /// the robot reported, then a new frame), at most `perception_retries` times: the rt-loop's
    /// rule, drawn in the graph's order. The relative depth is computed for every view until the
    /// first detection, as the perception-worker does, and goes to the estimator with its view.
    fn look(&mut self) -> Result<Look, EpisodeEnd> {
        let retries = self.settings.perception_retries;
        let mut left = retries;
        loop {
            let i = self.views.len();
            let depth = self.capture(!self.detected).map(|(values, affine)| {
                let depth = RelativeDepth {
                    frame: i,
                    kind: DepthKind::Disparity,
                    values,
                };
                (depth, affine)
            });
            let found = self.views[i].frame.mask.count() > 0;
            let pushed = self.push_last(depth.as_ref().map(|(d, _)| d));
            if depth.is_some() {
                self.depth = depth;
            }
            if found {
                self.detected = true;
                return Ok(match pushed {
                    Ok(()) => Look::Used,
                    Err((stage, reason)) => Look::Unusable(stage, reason),
                });
            }
            if left == 0 {
                return Ok(Look::NoDetection(
                    format!("perceive[{i}]"),
                    format!("no DLO found in frame {i} (retries from the same pose: {retries})"),
                ));
            }
            left -= 1;
            let here = self.reported;
            self.move_to(&here).map_err(|e| EpisodeEnd::Stopped {
                stage: format!("move[{}]", i + 1),
                reason: e,
            })?;
        }
    }

    /// Gives the newest view (and its depth) to the estimator; `Err` with the stage and the
    /// reason when the estimator could not use it.
    fn push_last(&mut self, depth: Option<&RelativeDepth>) -> Result<(), (String, String)> {
        let i = self.views.len() - 1;
        let record = self
            .estimator
            .push(&self.views[i].frame, depth, self.clock)
            .map_err(|e| (format!("prepare[{i}]"), e.to_string()))?;
        match &record.used {
            ViewUse::Skipped { stage, reason } => {
                let stage = match *stage {
                    "initialise" => "initialise".to_string(),
                    other => format!("{other}[{i}]"),
                };
                Err((stage, reason.to_string()))
            }
            _ => Ok(()),
        }
    }

    /// The quality gate on the current estimate after view `i`, as the rt-loop applies it to
    /// the spline-optimiser's `Rejected` state: a refused estimate uses up one of the
    /// `recoveries` (one more view: the next cycle's, or one after the last) and `Ok(true)`
    /// says so; with none left it ends the episode in the safe state.
    fn gate(&self, i: usize, recoveries: &mut usize) -> Result<bool, EpisodeEnd> {
        match self.estimator.quality() {
            Some(q) if !q.accepted && *recoveries == 0 => Err(EpisodeEnd::Stopped {
                stage: format!("quality[{i}]"),
                reason: q.line(),
            }),
            Some(q) if !q.accepted => {
                *recoveries -= 1;
                Ok(true)
            }
            _ => Ok(false),
        }
    }

    fn go(mut self) -> Episode {
        let mut splines = Vec::new();
        let references = references(self.scene);
        let end = self.episode(&mut splines);
        // The first look always computes a depth; the fallback is for the type's sake.
        let (depth, affine) = self.depth.take().unwrap_or_else(|| {
            let depth = RelativeDepth {
                frame: 0,
                kind: DepthKind::Disparity,
                values: Grid::filled(1, 1, 0.0),
            };
            (depth, (0.0, 0.0))
        });
        self.timings.extend_from_slice(self.estimator.timings());
        let skipped = self.estimator.skipped().map(ToString::to_string).collect();
        let (grasp, true_grasp_palm, end) = match end {
            Ok((grasp, palm, outcome)) => (Some(grasp), Some(palm), EpisodeEnd::Grasped(outcome)),
            // Stopped while executing the grasp (refused, or a descent that felt nothing): the
            // plan stands in the record, as the graph's last spline state carries it.
            Err(stopped) => (self.planned.take(), None, stopped),
        };
        // The final estimate: after the felt surface when there is one, with its own grasp point.
        let after_contact = self
            .surface
            .as_ref()
            .and_then(|_| self.estimator.spline().cloned());
        let final_grasp = if after_contact.is_some() {
            self.estimator.grasp().map(|g| g.position)
        } else {
            grasp.as_ref().map(|g| g.position)
        };
        let (metrics, matched_strand) = after_contact
            .as_ref()
            .or(splines.last())
            .and_then(|spline| best_match(spline, &references, final_grasp))
            .map_or((None, 0), |(m, k)| (Some(m), k));
        Episode {
            camera: self.sim.camera().clone(),
            views: self.views,
            depth,
            affine,
            references,
            splines,
            grasp,
            true_grasp_palm,
            descent: self.descent,
            surface: self.surface,
            after_contact,
            end,
            metrics,
            matched_strand,
            timings: self.timings,
            skipped,
        }
    }

    #[allow(clippy::type_complexity)]
    fn episode(
        &mut self,
        splines: &mut Vec<BSpline>,
    ) -> Result<(Grasp, Pose<World, Palm>, GraspOutcome), EpisodeEnd> {
        let stop = |stage: &str, reason: String| EpisodeEnd::Stopped {
            stage: stage.to_string(),
            reason,
        };
        let centre = Point3::new(
            self.scene.table.centre.x,
            self.scene.table.centre.y,
            self.scene.table.height_m,
        );
        // The anchor (it carries the depth) and the second view: without both, nothing can
        // initialise.
        let needed = |look: Look| match look {
            Look::Used => Ok(()),
            Look::Unusable(stage, reason) | Look::NoDetection(stage, reason) => {
                Err(stop(&stage, reason))
            }
        };
        needed(self.look()?)?;
        let i = self.views.len();
        self.move_to(&self.sim.rig.second_palm(centre))
            .map_err(|e| stop(&format!("move[{i}]"), e))?;
        needed(self.look()?)?;
        let Some(spline) = self.estimator.spline() else {
            return Err(stop(
                "initialise",
                self.estimator.why_no_spline().to_string(),
            ));
        };
        splines.push(spline.clone());
        let config = self.estimator.method().config().clone();
        let mut recoveries = config.quality.recovery_views;
        let mut rejected = self.gate(self.views.len() - 1, &mut recoveries)?;
        // The cycles, and a recovery view after the last when its estimate was refused.
        let mut cycle = 0;
        while cycle < config.control.cycles || rejected {
            cycle += 1;
            let i = self.views.len();
            let current = self
                .estimator
                .current_spline()
                .ok_or_else(|| stop("plan", "no spline".into()))?;
            let target = hover_pose(&current, &config.grasp);
            let command = control_step(&self.reported, &target, config.control.gamma);
            self.move_to(&command)
                .map_err(|e| stop(&format!("move[{i}]"), e))?;
            // A view that saw nothing in every try, or that the estimator cannot use, is
            // skipped: the spline stands (the estimator keeps the reason).
            let _ = self.look()?;
            if let Some(spline) = self.estimator.spline() {
                splines.push(spline.clone());
            }
            rejected = self.gate(self.views.len() - 1, &mut recoveries)?;
        }
        let t = self.clock.now_ns();
        let grasp = self.estimator.grasp();
        self.timings.push(StageTiming {
            stage: "grasp".into(),
            ns: self.clock.now_ns().saturating_sub(t),
        });
        let grasp = grasp.ok_or_else(|| stop("grasp", "no spline".into()))?;
        self.planned = Some(grasp.clone());
        let Some(plan) = config.grasp.descent else {
            self.robot
                .move_to(&grasp.world_from_palm)
                .map_err(|e| stop("grasp", e.to_string()))?;
            let palm = self.robot.true_palm();
            let outcome = self.settings.gripper.close(&palm, self.scene);
            return Ok((grasp, palm, outcome));
        };
        // The contact-guarded descent: x, y and yaw from the plan, the height from the contact.
        let g = guarded_grasp(
            &mut self.robot,
            &grasp.world_from_palm,
            &plan,
            &self.settings.force_sensor,
            &self.settings.gripper,
            self.scene,
            stream_seed(self.scene, WRENCH_STREAM),
        )
        .map_err(|e| stop("grasp", e.to_string()))?;
        self.descent = g.descent;
        // The surface felt, in the robot's belief: the fingertips' planned height, plus where the
        // descent started above it, less its travel, plus how far the felt force says they were in.
        if let (Some(d), GuardedEnd::Closed(_)) = (&g.descent, &g.end) {
            let planned_tip = grasp
                .world_from_palm
                .transform_point(&Point3::new(0.0, 0.0, config.grasp.fingertip_offset_m))
                .z;
            let surface = planned_tip + plan.start_above_m - d.travel_m
                + d.felt_n.max(0.0) / plan.contact_stiffness_n_per_m;
            // Off in the configuration, or no radius in any view: the estimate stands as it is
            // (the estimator times it as `surface`).
            if let Ok(fix) = self.estimator.feel_surface(surface, self.clock) {
                self.surface = Some(fix.clone());
            }
        }
        match g.end {
            GuardedEnd::Closed(outcome) => Ok((grasp, g.palm, outcome)),
            GuardedEnd::NoContact => Err(stop(
                "descent",
                format!(
                    "no contact within {:.0} mm below the planned fingertip height: the gripper \
                     stays open",
                    plan.max_below_m * 1e3
                ),
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gripper::GraspFailure;
    use crate::layout::{DloKind, Layout, SceneSpec, Texture};
    use dlo_core::config::Config;
    use dlo_core::pipeline::PreparedView;

    use dlo_core::clock::StepClock;

    /// Exact masks and poses: what the method is told is the truth.
    fn exact() -> EpisodeSettings {
        EpisodeSettings {
            perception: Perception::Exact,
            robot: RobotSpec::exact(),
            ..EpisodeSettings::default()
        }
    }

    /// The scene of `kind`, `texture`, `layout` and `seed`.
    fn scene(kind: DloKind, texture: Texture, layout: Layout, seed: u64) -> Scene {
        Scene::generate(SceneSpec {
            kind,
            texture,
            layout,
            seed,
        })
    }

    #[test]
    fn an_exact_episode_grasps_and_is_deterministic() {
        let sim = Simulator::default();
        let method = Reconstructor::new(sim.camera().clone(), Config::default_config());
        let scene = Scene::generate(SceneSpec {
            kind: DloKind::Cable,
            texture: Texture::Black,
            layout: Layout::SCurve,
            seed: 1,
        });
        let settings = EpisodeSettings {
            perception: Perception::Exact,
            robot: RobotSpec::exact(),
            ..EpisodeSettings::default()
        };
        let a = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
        assert!(a.success(), "{:?}", a.end);
        assert_eq!(a.views.len(), 6);
        assert_eq!(a.splines.len(), 5);
        let m = a.metrics.as_ref().unwrap();
        assert!(m.error.median < 0.003, "{m:?}");
        let b = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
        assert_eq!(a.spline(), b.spline());
        assert_eq!(a.end, b.end);
        // The views converge on the grasp: the last camera is higher above the table than the
        // fingertip offset and looks down.
        let last = a.views[5].true_world_from_camera;
        assert!(last.translation().z > 0.45 + 0.083);
    }

    #[test]
    fn the_contact_guarded_descent_grasps_where_the_plan_is_20_mm_too_high_or_too_low() {
        let sim = Simulator::default();
        let scene = scene(DloKind::Cable, Texture::Black, Layout::SCurve, 1);
        let settings = exact();
        let run = |tip_below_centre_m: f64, guarded: bool| {
            let mut config = Config::default_config();
            config.grasp.tip_below_centre_m = tip_below_centre_m;
            if !guarded {
                config.grasp.descent = None;
            }
            let method = Reconstructor::new(sim.camera().clone(), config);
            sim.run_episode(&scene, &method, &settings, &StepClock::new(1000))
        };
        let outcome = |e: &Episode| match &e.end {
            EpisodeEnd::Grasped(o) => *o,
            other => panic!("{other:?}"),
        };
        // Aimed 20 mm above the centreline: the fingertips close above a 7.5 mm cable.
        let high = run(-0.02, false);
        assert_eq!(outcome(&high).failure, Some(GraspFailure::TooHigh));
        assert!(high.descent.is_none());
        // Aimed 20 mm below it: they press 16 mm into the table.
        assert_eq!(
            outcome(&run(0.02, false)).failure,
            Some(GraspFailure::TableCollision)
        );
        // Guarded, both close 1 mm into the table (`press_m`), within the sensor's noise, and
        // catch the cable; the descent from 20 mm higher is 20 mm longer.
        let press = Config::default_config().grasp.descent.unwrap().press_m;
        let mut travels = Vec::new();
        for tip_below in [-0.02, 0.02] {
            let e = run(tip_below, true);
            let o = outcome(&e);
            assert!(o.success(), "{tip_below}: {o:?}");
            assert!((o.tip_height_m + press).abs() < 5e-4, "{tip_below}: {o:?}");
            let d = e.descent.expect("a descent");
            assert!(d.contact && d.true_force_n < 10.0, "{d:?}");
            travels.push(d.travel_m);
        }
        assert!(
            (travels[0] - travels[1] - 0.04).abs() < 0.002,
            "{travels:?}"
        );
    }

    #[test]
    fn a_descent_that_feels_nothing_stops_with_the_gripper_open() {
        let sim = Simulator::default();
        let scene = scene(DloKind::Cable, Texture::Wood, Layout::Arc, 2);
        let settings = exact();
        let mut config = Config::default_config();
        // Aimed 20 mm high, allowed 5 mm below the plan: the table is 16 mm further.
        config.grasp.tip_below_centre_m = -0.02;
        if let Some(d) = config.grasp.descent.as_mut() {
            d.max_below_m = 0.005;
        }
        let method = Reconstructor::new(sim.camera().clone(), config);
        let e = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
        match &e.end {
            EpisodeEnd::Stopped { stage, reason } => {
                assert_eq!(stage, "descent");
                assert!(reason.contains("no contact within 5 mm"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        let d = e.descent.expect("the descent is recorded");
        assert!(!d.contact && (d.travel_m - 0.045).abs() < 1e-9, "{d:?}");
    }

    #[test]
    fn an_empty_first_view_stops_safely() {
        let sim = Simulator::default();
        let method = Reconstructor::new(sim.camera().clone(), Config::thesis());
        let scene = Scene::generate(SceneSpec {
            kind: DloKind::Tube,
            texture: Texture::Tablecloth,
            layout: Layout::Arc,
            seed: 1,
        });
        let settings = EpisodeSettings {
            perception: Perception::Custom(PerceptionSpec {
                miss_prob: 1.0,
                ..PerceptionSpec::exact()
            }),
            ..EpisodeSettings::default()
        };
        let e = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
        assert!(!e.success());
        assert!(e.grasp.is_none() && e.true_grasp_palm.is_none());
        match &e.end {
            EpisodeEnd::Stopped { stage, reason } => {
                assert_eq!(stage, "perceive[1]");
                assert!(
                    reason.contains("no DLO found in frame 1 (retries from the same pose: 1)"),
                    "{reason}"
                );
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            e.views.len(),
            2,
            "view 0, its retry, and no further view after the stop"
        );
        // The retry was taken from where the robot reported the first view.
        let poses: Vec<_> = e.views.iter().map(|v| v.frame.world_from_camera).collect();
        assert!(
            (poses[0].translation() - poses[1].translation()).norm() < 0.01,
            "{poses:?}"
        );
        assert_eq!(e.skipped.len(), 2, "{:?}", e.skipped);
    }

    #[test]
    fn a_view_that_sees_nothing_is_taken_again_from_the_same_pose() {
        // Half the views see nothing; exact masks otherwise, the calibrated robot. Every empty
        // view is taken again once from the pose the robot reported; the depth comes with every
        // view until the first detection and the estimator anchors on that one; a cycle whose
        // view and retry both see nothing is skipped and the episode goes on.
        let sim = Simulator::default();
        let method = Reconstructor::new(sim.camera().clone(), Config::default_config());
        let settings = EpisodeSettings {
            perception: Perception::Custom(PerceptionSpec {
                miss_prob: 0.5,
                ..PerceptionSpec::exact()
            }),
            ..EpisodeSettings::default()
        };
        let (mut late_anchor, mut skipped_cycle) = (0, 0);
        for seed in 13..=24 {
            let scene = scene(DloKind::Cable, Texture::Black, Layout::Arc, seed);
            let e = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
            let empty: Vec<bool> = e.views.iter().map(|v| v.frame.mask.count() == 0).collect();
            // An empty view is followed by its retry from the same pose; a retry that sees
            // nothing either ends the tries of that view.
            let mut double_misses = Vec::new();
            let mut k = 0;
            while k + 1 < empty.len() {
                if !empty[k] {
                    k += 1;
                    continue;
                }
                let (a, b) = (&e.views[k].frame, &e.views[k + 1].frame);
                let moved =
                    (a.world_from_camera.translation() - b.world_from_camera.translation()).norm();
                assert!(
                    moved < 0.005,
                    "seed {seed}: the retry of view {k} moved {moved} m"
                );
                if empty[k + 1] {
                    double_misses.push(k);
                }
                k += 2;
            }
            match empty.iter().position(|&m| !m) {
                Some(first) => {
                    assert_eq!(e.depth.frame, first, "seed {seed}: the anchor's depth");
                    late_anchor += usize::from(first > 0);
                }
                None => assert!(
                    matches!(&e.end, EpisodeEnd::Stopped { stage, .. }
                    if stage.starts_with("perceive")),
                    "seed {seed}: {:?}",
                    e.end
                ),
            }
            match &e.end {
                EpisodeEnd::Stopped { stage, .. } => {
                    // Only the first two views (and their retries) stop it for seeing nothing.
                    if let Some(i) = stage.strip_prefix("perceive[") {
                        let i: usize = i.trim_end_matches(']').parse().unwrap();
                        assert!(i <= 3, "seed {seed}: stopped at {stage}");
                    }
                }
                EpisodeEnd::Grasped(_) => {
                    assert!(
                        e.splines.len() >= 5,
                        "seed {seed}: the initial spline, 4 cycles"
                    );
                    let first = empty.iter().position(|&m| !m).unwrap();
                    // A double miss after the initialisation's two views: a cycle skipped.
                    skipped_cycle += usize::from(double_misses.iter().any(|&k| k > first + 1));
                }
            }
        }
        assert!(late_anchor >= 1, "no episode anchored on a retried view");
        assert!(
            skipped_cycle >= 1,
            "no episode went on after a cycle that saw nothing"
        );
    }

    #[test]
    fn view_alignment_recovers_the_odometry_drift() {
        // Exact masks, a robot whose base drifts (no arm error): with `refine.align_views` each
        // new view's correction maps the spline into the robot's belief the way the drift does.
        let sim = Simulator::default();
        let mut config = Config::default_config();
        config.refine.align_views = true;
        let method = Reconstructor::new(sim.camera().clone(), config);
        let scene = Scene::generate(SceneSpec {
            kind: DloKind::Cable,
            texture: Texture::Wood,
            layout: Layout::Arc,
            seed: 2,
        });
        let robot = RobotSpec {
            drift_translation_per_m: 0.03,
            drift_yaw_per_m: 1.5f64.to_radians(),
            ..RobotSpec::exact()
        };
        let settings = EpisodeSettings {
            perception: Perception::Exact,
            robot,
            ..EpisodeSettings::default()
        };
        let e = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
        let mut views: Vec<PreparedView> = e
            .views
            .iter()
            .enumerate()
            .map(|(i, v)| method.prepare(i, &v.frame).unwrap())
            .collect();
        let init = method.initialise(&views[0], &views[1], &e.depth).unwrap();
        let mut spline = init.spline;
        for i in 2..6 {
            spline = method.refine(&spline, &mut views[..=i]).0;
        }
        assert_eq!(
            Some(&spline),
            e.views_spline(),
            "the live run and this replay agree"
        );
        // The drift of the last view: belief = D · truth.
        let last = &e.views[5];
        let drift = last.frame.world_from_camera * last.true_world_from_camera.inverse();
        let c = views[5].correction;
        let (mut before, mut after) = (0.0f64, 0.0f64);
        for p in scene.main_strand().centreline.iter().step_by(50) {
            let believed = drift.transform_point(p);
            before = before.max((believed - p).norm());
            after = after.max((believed - c.apply_point(p)).norm());
        }
        assert!(before > 0.003, "the drift is visible: {before}");
        assert!(
            after < 0.5 * before,
            "correction leaves {after} of {before} m"
        );
    }

    /// The true-vs-reported split flows through the runner: with only the hand–eye error on,
    /// every view's reported camera differs from its true one by the same mounting error,
    /// the episode's draw ([`true_camera`]); under `exact` they agree bit for bit.
    #[test]
    fn the_hand_eye_error_is_the_same_in_every_view_of_an_episode() {
        let sim = Simulator::default();
        let method = Reconstructor::new(sim.camera().clone(), Config::thesis());
        let scene = Scene::generate(SceneSpec {
            kind: DloKind::Cable,
            texture: Texture::Black,
            layout: Layout::Arc,
            seed: 3,
        });
        let robot = RobotSpec::parse("hsr,drift=0,arm=0,field=0,skew=0,intrinsics=0").unwrap();
        let settings = EpisodeSettings {
            perception: Perception::Exact,
            robot,
            ..EpisodeSettings::default()
        };
        let e = sim.run_episode(&scene, &method, &settings, &StepClock::new(1000));
        assert!(e.views.len() >= 3);
        let truth = true_camera(&scene, &robot);
        // reported = palm · nominal, true = palm · true mounting.
        let expected = crate::rig::palm_from_camera().inverse() * truth.palm_from_camera;
        assert!(expected.translation().norm() > 1e-5);
        for v in &e.views {
            let d = v.frame.world_from_camera.inverse() * v.true_world_from_camera;
            assert!((d.translation() - expected.translation()).norm() < 1e-9);
            assert!(d.rotation().angle_to(&expected.rotation()) < 1e-9);
        }
        let exact = EpisodeSettings {
            perception: Perception::Exact,
            robot: RobotSpec::exact(),
            ..EpisodeSettings::default()
        };
        let e = sim.run_episode(&scene, &method, &exact, &StepClock::new(1000));
        for v in &e.views {
            assert_eq!(
                v.frame.world_from_camera,
                v.true_world_from_camera.canonical()
            );
        }
    }

    #[test]
    fn the_depth_overrides_switch_the_calibrated_depth_model_back() {
        let simple = EpisodeSettings {
            perception: Perception::parse("modelled-simple").unwrap(),
            ..EpisodeSettings::default()
        };
        let off = EpisodeSettings {
            perception: Perception::parse("modelled,thin=0,warp_rel=0.03").unwrap(),
            ..EpisodeSettings::default()
        };
        let calibrated = EpisodeSettings::default();
        for kind in [DloKind::Cable, DloKind::Tube, DloKind::DoubleTube] {
            for texture in [Texture::Black, Texture::Wood, Texture::Tablecloth] {
                let scene = Scene::generate(SceneSpec {
                    kind,
                    texture,
                    layout: Layout::Arc,
                    seed: 1,
                });
                assert_eq!(simple.perception_spec(&scene), off.perception_spec(&scene));
                let c = calibrated.perception_spec(&scene);
                assert!(
                    c.thin_bias > 0.0 && c.lowfreq_rel > simple.perception_spec(&scene).lowfreq_rel
                );
            }
        }
        assert!(Perception::parse("modelled-simple,thin=0").is_err());
        assert!(Perception::parse("modelled,depth=1").is_err());
    }
}
