//! The perception-worker: for every camera frame, the DLO mask; for the first frame of the
//! episode that shows the DLO (and each one before it) also the relative depth (disparity, as
//! Depth Anything V2's relative models predict).
//!
//! The models sit behind [`Perception`], the interface the ONNX models (Grounded SAM 2 for the
//! mask, Depth Anything V2 for the depth, run through `ort`) implement: a frame in, a mask and
//! optionally a depth map out, in the raw camera image. [`serve`] runs any backend in a process
//! of the graph: it receives the frames, asks the backend, and publishes what it gives.
//! A backend that needs more than the frame (the simulator's emulation reads the true camera
//! pose from a service of its own) opens its own ports on the process's node when it is built,
//! before [`serve`] announces that the process is ready. The simulator's emulation is not here:
//! it is the `sim-perception` process, which serves it with this crate's [`serve`], so that no
//! robot process holds the simulator.
//!
//! The depth is published before the mask of the same frame, so that the spline-optimiser,
//! which initialises on the second mask, always has it.

#![warn(missing_docs)]

pub mod onnx;

use dlo_core::grid::{Grid, Mask};
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, GraphNode, Notify, PortError, WakeError, WakeOn};
use shm_schema::services::CYCLE_EVENTS;
use shm_schema::services::{self, CAMERA_FRAMES, DEPTH, MASKS, SPLINE_STATES};
use shm_schema::{
    CycleEvent, CycleOutcome, CyclePhase, DepthHeader, DepthKind, FrameHeader, MaskHeader,
    MaskKind, SchemaError, SplineStatus,
};

/// A camera frame as the perception sees it.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// The header (id, stamp, pose, intrinsics).
    pub header: &'a FrameHeader,
    /// RGB8 pixels, row-major, `width * height * 3` bytes.
    pub rgb: &'a [u8],
    /// The episode's latest spline estimate, once there is one (for a prompt from its
    /// projection).
    pub estimate: Option<&'a dlo_core::bspline::BSpline>,
}

/// What the perception produced for a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Perceived {
    /// The DLO mask in the raw image.
    pub mask: Mask,
    /// The relative depth, when asked for: disparity (affine-invariant inverse depth).
    pub disparity: Option<Grid<f32>>,
    /// Whether the DLO was found. When it was not, the mask is empty (the estimator skips the
    /// view with the reason).
    pub detected: bool,
}

/// The interface of the perception models.
pub trait Perception {
    /// Why the backend could not perceive a frame.
    type Error: std::error::Error + Send + Sync + 'static;

    /// A short name for logs and errors (`onnx`, `emulated`).
    fn name(&self) -> &'static str;

    /// The mask of `frame` and, when `with_depth`, its relative depth. Called once per frame,
    /// in the order the frames arrive.
    fn perceive(
        &mut self,
        frame: &FrameView<'_>,
        with_depth: bool,
    ) -> Result<Perceived, Self::Error>;

    /// How long the stages of the last [`Perception::perceive`] took, for the recording and
    /// the profile ([`CyclePhase::DepthInference`] … [`CyclePhase::PrePostProcessing`]); a
    /// stage that did not run is left out. None by default.
    fn stage_times(&self) -> Vec<(CyclePhase, std::time::Duration)> {
        Vec::new()
    }
}

/// Serving a backend failed.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// The backend could not perceive a frame (see the cause).
    #[error("the {backend} perception failed on frame {frame_id}")]
    Backend {
        /// [`Perception::name`].
        backend: &'static str,
        /// The frame.
        frame_id: u64,
        /// The backend's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync + 'static>,
    },
    /// A frame's header names no known encoding: the camera process is of another schema
    /// version; rebuild both.
    #[error("frame {frame_id}: unusable header")]
    FrameHeader {
        /// The frame.
        frame_id: u64,
        /// What is wrong with it.
        #[source]
        source: SchemaError,
    },
    /// A frame's pixels do not fill its header's size: the camera process writes a wrong
    /// header.
    #[error("frame {frame_id}: {len} payload bytes, the header describes {expected}")]
    FrameSize {
        /// The frame.
        frame_id: u64,
        /// The bytes received.
        len: usize,
        /// The bytes the header describes.
        expected: usize,
    },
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

/// What the worker did in a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PerceptionSummary {
    /// Masks published.
    pub masks: u64,
    /// Depth maps published.
    pub depths: u64,
    /// Masks in which the DLO was found.
    pub found: u64,
}

/// Serves `backend` on `node` until a stop is requested: opens the frame subscriber and the
/// mask and depth publishers, announces the process ready (`ready <node name>`), then for every
/// frame publishes the backend's depth (until a frame shows the DLO) and mask, and the times of its stages
/// ([`Perception::stage_times`]) as cycle events of `episode`.
pub fn serve<P: Perception>(
    node: &GraphNode,
    mut backend: P,
    episode: u64,
) -> Result<PerceptionSummary, ServeError> {
    let frames = services::open_or_create_camera_frames(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&CAMERA_FRAMES, "subscriber", e))?;
    let masks = services::open_or_create_masks(&node.node)?
        .publisher_builder()
        .initial_max_slice_len(MASKS.max_slice_len)
        .create()
        .map_err(|e| PortError::create(&MASKS, "publisher", e))?;
    let depths = services::open_or_create_depth(&node.node)?
        .publisher_builder()
        .initial_max_slice_len(DEPTH.max_slice_len)
        .create()
        .map_err(|e| PortError::create(&DEPTH, "publisher", e))?;
    let states = services::open_or_create_spline_states(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&SPLINE_STATES, "subscriber", e))?;
    let events = services::open_or_create_cycle_events(&node.node)?
        .publisher_builder()
        .create()
        .map_err(|e| PortError::create(&CYCLE_EVENTS, "publisher", e))?;
    let events_sent = Notify::new(node, &CYCLE_EVENTS)?;
    let on_frames = WakeOn::new(node, &CAMERA_FRAMES)?;
    let masks_sent = Notify::new(node, &MASKS)?;
    let depth_sent = Notify::new(node, &DEPTH)?;
    dlo_ipc::graph::announce_ready(&node.name);

    let mut summary = PerceptionSummary::default();
    let mut estimate: Option<dlo_core::bspline::BSpline> = None;
    while !dlo_ipc::stop::requested() {
        // The latest usable estimate (an invalid state or one that does not convert is not one).
        while let Some(s) = states
            .receive()
            .map_err(|e| PortError::transfer(&SPLINE_STATES, "receive", e))?
        {
            let state = s.payload();
            let usable = matches!(
                state.status(),
                Ok(SplineStatus::Initialised | SplineStatus::Refined)
            );
            if let (true, Ok(spline)) = (usable, dlo_ipc::convert::spline_from_state(state)) {
                estimate = Some(spline);
            }
        }
        let Some(sample) = frames
            .receive()
            .map_err(|e| PortError::transfer(&CAMERA_FRAMES, "receive", e))?
        else {
            // Polls shared memory, not the socket, while it spins (`WakeOn::wait_for`).
            on_frames.wait_for(TICK, || frames.has_samples().unwrap_or(true))?;
            continue;
        };
        let header = *sample.user_header();
        let frame_id = header.frame_id;
        let expected = header
            .payload_len()
            .map_err(|source| ServeError::FrameHeader { frame_id, source })?;
        if sample.payload().len() != expected {
            return Err(ServeError::FrameSize {
                frame_id,
                len: sample.payload().len(),
                expected,
            });
        }
        // A mask follows this frame: its readers learn how long after this it comes (the
        // inference) and are polling by then (`dlo_ipc::wake`, "An announced publication").
        masks_sent.announce();
        // Depth until the DLO is found: the first view that shows it is the anchor.
        let with_depth = summary.found == 0;
        let started_ns = monotonic_ns();
        let out = backend
            .perceive(
                &FrameView {
                    header: &header,
                    rgb: sample.payload(),
                    estimate: estimate.as_ref(),
                },
                with_depth,
            )
            .map_err(|e| ServeError::Backend {
                backend: backend.name(),
                frame_id,
                source: Box::new(e),
            })?;
        drop(sample);
        let (w, h) = (out.mask.width(), out.mask.height());
        if let Some(d) = &out.disparity {
            let values = d.data();
            let mut loan = depths
                .loan_slice_uninit(values.len())
                .map_err(|e| PortError::transfer(&DEPTH, "loan", e))?;
            *loan.user_header_mut() = DepthHeader::new(
                DepthKind::Disparity,
                frame_id,
                monotonic_ns(),
                header.stamp_ns,
                d.width() as u32,
                d.height() as u32,
            );
            let loan = loan.write_from_slice(values);
            loan.send()
                .map_err(|e| PortError::transfer(&DEPTH, "send", e))?;
            depth_sent.notify();
            summary.depths += 1;
        }
        let mut loan = masks
            .loan_slice_uninit(w * h)
            .map_err(|e| PortError::transfer(&MASKS, "loan", e))?;
        *loan.user_header_mut() = MaskHeader::new(
            MaskKind::Mask,
            frame_id,
            monotonic_ns(),
            header.stamp_ns,
            w as u32,
            h as u32,
        );
        let pixels = out.mask.data();
        let loan = loan.write_from_fn(|i| if pixels[i] { 255 } else { 0 });
        loan.send()
            .map_err(|e| PortError::transfer(&MASKS, "send", e))?;
        masks_sent.notify();
        if out.detected {
            summary.found += 1;
        }
        let stages = backend.stage_times();
        for &(phase, took) in &stages {
            let end = started_ns + took.as_nanos().min(u64::MAX as u128) as u64;
            let mut event = CycleEvent::new(
                episode,
                summary.masks as u32,
                phase,
                started_ns,
                end,
                CycleOutcome::Ok,
            );
            event.frame_id = frame_id;
            events
                .send_copy(event)
                .map_err(|e| PortError::transfer(&CYCLE_EVENTS, "send", e))?;
        }
        if !stages.is_empty() {
            events_sent.notify();
        }
        summary.masks += 1;
    }
    Ok(summary)
}

/// The perception-worker could not run.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    /// The graph asks for the simulator's perception emulation, which is not one of the
    /// robot's backends: it runs as the `sim-perception` process (the launcher starts that for
    /// `[perception] backend = "emulated"`).
    #[error("perception backend `emulated` is the simulator's, served by the sim-perception process, not perception-worker: run `sim-perception --graph FILE` (the launcher does)")]
    Emulated,
    /// The ONNX models could not be loaded (manifest, runtime, model, tokenizer, prompt).
    #[error("perception backend `onnx`")]
    Onnx(#[source] onnx::OnnxError),
    /// The node could not be created.
    #[error(transparent)]
    Node(#[from] dlo_ipc::GraphError),
    /// Serving failed.
    #[error(transparent)]
    Serve(#[from] ServeError),
}

/// The HSR's hand camera (640 × 480): the size the models are warmed up at, divided by the
/// simulator's `image_divisor` when the graph has one. Frames of another size work as well;
/// their first one only pays the set-up the warm-up spares.
pub const HAND_CAMERA_SIZE: (usize, usize) = (640, 480);

/// Runs the perception-worker with the backend of `config`'s `[perception]` until a stop is
/// requested: for `onnx`, the models of the manifest are loaded, checked and warmed up before
/// the process announces itself ready. The simulator's emulation is refused with
/// [`WorkerError::Emulated`].
pub fn run(config: &dlo_graph::GraphConfig) -> Result<PerceptionSummary, WorkerError> {
    match &config.perception {
        dlo_graph::config::PerceptionSection::Emulated => Err(WorkerError::Emulated),
        dlo_graph::config::PerceptionSection::Onnx {
            models,
            prompt,
            strategy,
        } => {
            let manifest = onnx::Manifest::read(models)
                .map_err(|e| WorkerError::Onnx(onnx::OnnxError::Manifest(e)))?;
            let divisor = config.sim.as_ref().map_or(1, |s| s.image_divisor.max(1)) as usize;
            let size = (HAND_CAMERA_SIZE.0 / divisor, HAND_CAMERA_SIZE.1 / divisor);
            let strategy = match strategy {
                dlo_graph::config::SegmentationStrategy::EveryFrame => onnx::Strategy::EveryFrame,
                dlo_graph::config::SegmentationStrategy::Tracked => onnx::Strategy::Tracked,
            };
            let backend = onnx::OnnxPerception::load(&manifest, prompt, size)
                .map_err(WorkerError::Onnx)?
                .with_strategy(strategy);
            let node = config.graph.node("perception-worker")?;
            Ok(serve(&node, backend, config.graph.episode)?)
        }
    }
}
