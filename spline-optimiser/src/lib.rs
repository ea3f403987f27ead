//! The spline-optimiser: turns masks into spline states.
//!
//! It reads the camera frames' headers (their reported poses and intrinsics), the masks and the
//! first frame's relative depth, and pushes every view into `dlo-core`'s [`Estimator`] — the same
//! type, and so the same rules, as the offline `reconstruct` and the simulator's episode runner:
//!
//! * mask 0 (with the depth): the anchor of the initialisation; nothing is published yet;
//! * mask 1: the spline is initialised from frames 0 and 1 and the depth (thesis 4.1) and
//!   published with status `Initialised`;
//! * every further mask: the spline refined against all usable views so far (thesis 4.4),
//!   published with status `Refined`. A view the estimator cannot use (no DLO pixel, an
//!   undecodable mask or pose) is skipped: the state repeats the current spline with no
//!   iterations and a NaN cost.
//!
//! Each state carries the spline (in `map`), the frames it stems from, the final grasp of the
//! current estimate and the control law's hover target (both in the robot's current belief,
//! i.e. after the view alignment of `default`). When there is no usable spline after the first
//! two views (no DLO in frame 0 or 1, an initialisation that cannot be made), the state is
//! `Invalid`: the rt-loop then stops safely. When the quality gate ([`dlo_core::quality`])
//! refuses the estimate (the reasons on stderr), the state is `Rejected`, with the failed checks
//! in `rejected`: never grasped from, its hover target stands for the rt-loop's recovery view.
//! Every state names the frame it answers (`answers_frame`), also when that view was skipped
//! or dropped and the spline is the others'.

use std::collections::VecDeque;

use dlo_core::clock::MonotonicClock;
use dlo_core::estimator::{Estimator, ViewUse};
use dlo_core::grasp::hover_pose;
use dlo_core::grid::Grid;
use dlo_core::init::DepthKind as CoreDepthKind;
use dlo_core::pipeline::{Frame, ReconstructError, Reconstructor, RelativeDepth};
use dlo_core::pose::{CameraOptical, Pose, World};
use dlo_core::quality::Check;
use dlo_graph::GraphConfig;
use dlo_ipc::convert::{
    camera_from_wire, grasp_to_wire, mask_from_bytes, pose_from_wire, spline_to_state,
};
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, Notify, WakeOn};
use shm_schema::services::{self, MASKS, SPLINE_STATES};
use shm_schema::{DepthKind, FrameHeader, SplineState, SplineStatus, MAX_FRAMES};

/// What the optimiser did in a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct OptimiserSummary {
    /// Spline states published.
    pub states: u64,
}

/// Why a mask could not be processed at all (the episode cannot go on; an unusable view is not
/// an error but a skipped view).
#[derive(Debug, thiserror::Error)]
pub enum MaskError {
    /// More views than a spline state can name.
    #[error("frame {frame}: more than {MAX_FRAMES} views in one episode; start a new episode")]
    TooManyViews {
        /// The frame id.
        frame: u64,
    },
    /// The frame header's intrinsics are not a valid camera.
    #[error("frame {frame}: the header's camera is invalid ({reason}); check the camera source's intrinsics")]
    Camera {
        /// The frame id.
        frame: u64,
        /// Why.
        reason: String,
    },
    /// The mask or depth does not fit the camera the episode started with.
    #[error("frame {frame}: {source}")]
    Input {
        /// The frame id.
        frame: u64,
        /// What the estimator refused.
        #[source]
        source: ReconstructError,
    },
    /// The state could not be encoded (a spline larger than the payload holds).
    #[error("frame {frame}: the spline state cannot be encoded: {reason}")]
    Encode {
        /// The frame id.
        frame: u64,
        /// Why.
        reason: String,
    },
}

/// The method's state over an episode: an [`Estimator`] and the frame ids of its views.
pub struct Optimiser {
    config: dlo_core::config::Config,
    estimator: Option<Estimator>,
    frame_ids: Vec<u64>,
    depth: Option<(u64, RelativeDepth)>,
    episode: u64,
    clock: MonotonicClock,
}

/// The result of one mask.
#[derive(Debug, Clone, PartialEq)]
pub enum Step {
    /// Nothing to publish yet (the anchor of the initialisation).
    Kept,
    /// A state to publish; its `stamp_ns` is 0 until it is published (`run` stamps it as it
    /// leaves, after the quality gate).
    State(Box<SplineState>),
}

impl Optimiser {
    /// An optimiser for the method `config`.
    pub fn new(config: dlo_core::config::Config, episode: u64) -> Self {
        Optimiser {
            config,
            estimator: None,
            frame_ids: Vec::with_capacity(MAX_FRAMES),
            depth: None,
            episode,
            clock: MonotonicClock::new(),
        }
    }

    /// Takes the relative depth of frame `frame_id` (the perception-worker computes it for the
    /// frames until one shows the DLO); it goes into the estimator with that frame's mask if
    /// the estimator still waits for its anchor view.
    pub fn depth(&mut self, frame_id: u64, kind: DepthKind, values: Grid<f32>) {
        let kind = match kind {
            DepthKind::Disparity => CoreDepthKind::Disparity,
            DepthKind::Depth => CoreDepthKind::Depth,
        };
        self.depth = Some((
            frame_id,
            RelativeDepth {
                frame: 0,
                kind,
                values,
            },
        ));
    }

    /// The views so far and what became of each (skipped ones with the reason).
    pub fn estimator(&self) -> Option<&Estimator> {
        self.estimator.as_ref()
    }

    fn invalid(&self) -> SplineState {
        let mut state = SplineState::EMPTY;
        state.status = SplineStatus::Invalid.as_u32();
        state.episode = self.episode;
        state.cycle = self.frame_ids.len().saturating_sub(2) as u32;
        let mut ids = self.frame_ids.clone();
        ids.truncate(MAX_FRAMES);
        let _ = state.set_frame_ids(&ids);
        state.answers_frame = self.frame_ids.last().copied().unwrap_or_default();
        state
    }

    /// Processes the mask of the frame `header` describes.
    ///
    /// # Errors
    /// Input that no view of this episode can fit ([`MaskError`]); an unusable view is skipped.
    pub fn mask(&mut self, header: &FrameHeader, mask_bytes: &[u8]) -> Result<Step, MaskError> {
        let frame = header.frame_id;
        if self.frame_ids.len() >= MAX_FRAMES {
            return Err(MaskError::TooManyViews { frame });
        }
        if self.estimator.is_none() {
            let camera = camera_from_wire(&header.camera).map_err(|e| MaskError::Camera {
                frame,
                reason: e.to_string(),
            })?;
            self.estimator = Some(Estimator::new(Reconstructor::new(
                camera,
                self.config.clone(),
            )));
        }
        let Some(estimator) = self.estimator.as_mut() else {
            return Err(MaskError::TooManyViews { frame });
        };
        let index = estimator.len();
        let pose: Result<Pose<World, CameraOptical>, _> =
            pose_from_wire(&header.world_from_camera, "FrameHeader::world_from_camera");
        let mask = mask_from_bytes(header.width as usize, header.height as usize, mask_bytes);
        // The depth of this very frame, while no anchor view exists (a view skipped for want of
        // the DLO is taken again, and the new frame gets its own depth).
        let depth = match self.depth.take() {
            Some((id, mut d)) if id == frame && estimator.views().is_empty() => {
                d.frame = index;
                Some(d)
            }
            other => {
                self.depth = other;
                None
            }
        };
        let used = match (pose, mask) {
            (Ok(world_from_camera), Ok(mask)) => {
                let view = Frame {
                    mask,
                    world_from_camera,
                };
                estimator
                    .push(&view, depth.as_ref(), &self.clock)
                    .map_err(|source| MaskError::Input { frame, source })?
                    .used
                    .clone()
            }
            (Err(e), _) | (_, Err(e)) => estimator.skip(e.to_string()).used.clone(),
        };
        self.frame_ids.push(frame);
        let Some(estimator) = self.estimator.as_ref() else {
            return Ok(Step::State(Box::new(self.invalid())));
        };
        let (status, iterations, cost) = match &used {
            ViewUse::Anchor => return Ok(Step::Kept),
            ViewUse::Initialised => (SplineStatus::Initialised, 0, f64::NAN),
            ViewUse::Refined => {
                let report = estimator.cycles().last().map(|c| &c.refine);
                let iterations: u64 =
                    report.map_or(0, |r| r.stages.iter().map(|s| s.iterations).sum());
                let cost = report
                    .and_then(|r| r.stages.last())
                    .map_or(f64::NAN, |s| s.cost_end);
                (SplineStatus::Refined, iterations, cost)
            }
            // Dropped (it disagreed with the others): the spline of the others stands.
            ViewUse::Skipped { .. } | ViewUse::Dropped { .. } => {
                (SplineStatus::Refined, 0, f64::NAN)
            }
        };
        let Some(mut state) = self.state(status, iterations, cost)? else {
            return Ok(Step::State(Box::new(self.invalid())));
        };
        // The quality gate: a refused estimate is never handed on to be grasped. It stands,
        // `Rejected` with the failed checks, for the rt-loop to plan a recovery view from.
        if let Some(quality) = estimator.quality() {
            if !quality.accepted {
                eprintln!("spline-optimiser: frame {frame}: {}", quality.line());
                state.status = SplineStatus::Rejected.as_u32();
                state.rejected = rejected_bits(&quality.failed);
            }
        }
        Ok(Step::State(Box::new(state)))
    }

    /// The state of the current estimate; `None` when there is no spline.
    fn state(
        &self,
        status: SplineStatus,
        iterations: u64,
        cost: f64,
    ) -> Result<Option<SplineState>, MaskError> {
        let Some(estimator) = self.estimator.as_ref() else {
            return Ok(None);
        };
        let (Some(spline), Some(current), Some(grasp)) = (
            estimator.spline(),
            estimator.current_spline(),
            estimator.grasp(),
        ) else {
            return Ok(None);
        };
        let hover = hover_pose(&current, &estimator.method().config().grasp);
        let frame = self.frame_ids.last().copied().unwrap_or_default();
        let encode = |reason: String| MaskError::Encode { frame, reason };
        let mut state = spline_to_state(spline).map_err(|e| encode(e.to_string()))?;
        state.status = status.as_u32();
        state.episode = self.episode;
        state.cycle = self.frame_ids.len().saturating_sub(2) as u32;
        state
            .set_frame_ids(&self.frame_ids_used())
            .map_err(|e| encode(e.to_string()))?;
        state.iterations = iterations.min(u32::MAX as u64) as u32;
        state.cost = cost;
        state.grasp = grasp_to_wire(&grasp, &hover);
        state.dropped_views = estimator.dropped().len() as u32;
        state.answers_frame = frame;
        Ok(Some(state))
    }

    /// The frame ids of the views the estimate stems from (the skipped ones left out).
    fn frame_ids_used(&self) -> Vec<u64> {
        let Some(estimator) = self.estimator.as_ref() else {
            return Vec::new();
        };
        estimator
            .records()
            .iter()
            .zip(&self.frame_ids)
            .filter(|(r, _)| r.used.is_used())
            .map(|(_, id)| *id)
            .collect()
    }
}

/// The [`shm_schema::quality`] bits of the gate's failed `checks`.
pub fn rejected_bits(checks: &[Check]) -> u32 {
    use shm_schema::quality as bit;
    checks.iter().fold(0, |bits, check| {
        bits | match check {
            Check::Finite => bit::NON_FINITE,
            Check::Parallax => bit::PARALLAX,
            Check::Depth => bit::DEPTH,
            Check::ThinMask => bit::THIN_MASK,
            Check::ViewResidual => bit::VIEW_RESIDUAL,
            Check::Length => bit::LENGTH,
            Check::Bend => bit::BEND,
        }
    })
}

// The process loop's own imports, kept with it.
use dlo_ipc::{GraphError, PortError, WakeError};
use shm_schema::services::{CAMERA_FRAMES, DEPTH};
use shm_schema::SchemaError;

/// The spline-optimiser could not run.
#[derive(Debug, thiserror::Error)]
pub enum OptimiserError {
    /// The method configuration of `[method]` could not be had.
    #[error(transparent)]
    Method(#[from] dlo_graph::MethodError),
    /// A depth map's header names no known kind: the perception backend and this process are
    /// of different schema versions; rebuild both.
    #[error("depth of frame {frame_id}: unknown kind")]
    DepthKind {
        /// The frame.
        frame_id: u64,
        /// The value found.
        #[source]
        source: SchemaError,
    },
    /// A depth map's values do not fill its header's size: the perception backend writes a
    /// wrong header.
    #[error("depth of frame {frame_id}: {len} values, the header says {width} × {height}")]
    DepthSize {
        /// The frame.
        frame_id: u64,
        /// The header's width.
        width: u32,
        /// The header's height.
        height: u32,
        /// The values sent.
        len: usize,
    },
    /// A mask came before (or without) its camera frame: every frame must reach the optimiser
    /// before its mask (the camera publishes before the perception can mask it).
    #[error("mask of frame {frame_id} arrived without its camera frame")]
    MaskWithoutFrame {
        /// The frame.
        frame_id: u64,
    },
    /// A mask's size differs from its frame's: the perception backend must mask the raw image.
    #[error("mask of frame {frame_id} is {mask_width}x{mask_height}, the frame {width}x{height}")]
    MaskSize {
        /// The frame.
        frame_id: u64,
        /// The mask's width.
        mask_width: u32,
        /// The mask's height.
        mask_height: u32,
        /// The frame's width.
        width: u32,
        /// The frame's height.
        height: u32,
    },
    /// The method could not take the mask at all.
    #[error(transparent)]
    Mask(#[from] MaskError),
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] GraphError),
    /// A service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created or used.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up or waited on.
    #[error(transparent)]
    Wake(#[from] WakeError),
}

/// Runs the spline-optimiser until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<OptimiserSummary, OptimiserError> {
    let method = config.method_config()?;
    let node = config.graph.node("spline-optimiser")?;
    let frames = services::open_or_create_camera_frames(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&CAMERA_FRAMES, "subscriber", e))?;
    let masks = services::open_or_create_masks(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&MASKS, "subscriber", e))?;
    let depths = services::open_or_create_depth(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&DEPTH, "subscriber", e))?;
    let states = services::open_or_create_spline_states(&node.node)?
        .publisher_builder()
        .create()
        .map_err(|e| PortError::create(&SPLINE_STATES, "publisher", e))?;
    // Frames and depth come before the mask they go with: the mask is the one to wait for.
    let on_masks = WakeOn::new(&node, &MASKS)?;
    let states_sent = Notify::new(&node, &SPLINE_STATES)?;
    dlo_ipc::graph::announce_ready("spline-optimiser");

    let mut optimiser = Optimiser::new(method, config.graph.episode);
    let mut headers: VecDeque<FrameHeader> = VecDeque::with_capacity(MAX_FRAMES);
    let mut summary = OptimiserSummary::default();
    while !dlo_ipc::stop::requested() {
        while let Some(f) = frames
            .receive()
            .map_err(|e| PortError::transfer(&CAMERA_FRAMES, "receive", e))?
        {
            if headers.len() == MAX_FRAMES {
                headers.pop_front();
            }
            headers.push_back(*f.user_header());
        }
        while let Some(d) = depths
            .receive()
            .map_err(|e| PortError::transfer(&DEPTH, "receive", e))?
        {
            let h = *d.user_header();
            let kind = h.kind().map_err(|source| OptimiserError::DepthKind {
                frame_id: h.frame_id,
                source,
            })?;
            let values = Grid::from_vec(h.width as usize, h.height as usize, d.payload().to_vec())
                .ok_or(OptimiserError::DepthSize {
                    frame_id: h.frame_id,
                    width: h.width,
                    height: h.height,
                    len: d.payload().len(),
                })?;
            optimiser.depth(h.frame_id, kind, values);
        }
        let Some(m) = masks
            .receive()
            .map_err(|e| PortError::transfer(&MASKS, "receive", e))?
        else {
            // Polls shared memory, not the socket, while it spins (`WakeOn::wait_for`).
            on_masks.wait_for(TICK, || masks.has_samples().unwrap_or(true))?;
            continue;
        };
        let mask_header = *m.user_header();
        let Some(header) = headers
            .iter()
            .find(|h| h.frame_id == mask_header.frame_id)
            .copied()
        else {
            return Err(OptimiserError::MaskWithoutFrame {
                frame_id: mask_header.frame_id,
            });
        };
        if (mask_header.width, mask_header.height) != (header.width, header.height) {
            return Err(OptimiserError::MaskSize {
                frame_id: header.frame_id,
                mask_width: mask_header.width,
                mask_height: mask_header.height,
                width: header.width,
                height: header.height,
            });
        }
        let step = optimiser.mask(&header, m.payload())?;
        drop(m);
        if let Step::State(mut state) = step {
            // Stamped as it leaves, after the quality gate: the profile's mask → spline is then
            // the whole of this process' work on the mask, and spline → command the rt-loop's.
            state.stamp_ns = monotonic_ns();
            states
                .send_copy(*state)
                .map_err(|e| PortError::transfer(&SPLINE_STATES, "send", e))?;
            states_sent.notify();
            summary.states += 1;
        }
    }
    Ok(summary)
}
