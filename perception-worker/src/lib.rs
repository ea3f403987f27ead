//! The perception-worker: for every camera frame, the DLO mask; for the first frame of the
//! episode also the relative depth (disparity, as Depth Anything V2's relative models predict).
//!
//! The models sit behind [`Perception`], the interface the ONNX models (Grounded SAM 2 for the
//! mask, Depth Anything V2 for the depth, run through `ort`) implement: a frame in, a mask and
//! optionally a depth map out, in the raw camera image. In simulation [`Emulated`] implements
//! it with the simulator's perception emulation: it traces the true view (from the camera's
//! truth service) and applies the modelled segmentation and depth errors, drawing from the same
//! random stream in the same order as the in-process episode runner.
//!
//! The depth is published before the mask of the same frame, so that the spline-optimiser,
//! which initialises on the second mask, always has it.

use std::collections::VecDeque;

use dlo_core::grid::{Grid, Mask};
use dlo_core::pose::{CameraOptical, Pose, World};
use dlo_graph::config::PerceptionSection;
use dlo_graph::GraphConfig;
use dlo_ipc::convert::pose_from_wire;
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, port_error as err, GraphNode, Notify, WakeOn};
use hsr_sim::emulate::{disparity, segment, PerceptionSpec};
use hsr_sim::episode::{stream_seed, Perception as SimPerception, PERCEPTION_STREAM};
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::render::Renderer;
use hsr_sim::rig::hand_camera_scaled;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shm_schema::services::{self, CAMERA_FRAMES, DEPTH, MASKS};
use shm_schema::{DepthHeader, DepthKind, FrameHeader, MaskHeader, MaskKind, SimTruth, TruthKind};

/// A camera frame as the perception sees it.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// The header (id, stamp, pose, intrinsics).
    pub header: &'a FrameHeader,
    /// RGB8 pixels, row-major, `width * height * 3` bytes.
    pub rgb: &'a [u8],
}

/// What the perception produced for a frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Perceived {
    /// The DLO mask in the raw image.
    pub mask: Mask,
    /// The relative depth, when asked for: disparity (affine-invariant inverse depth).
    pub disparity: Option<Grid<f32>>,
}

/// The interface of the perception models.
pub trait Perception {
    /// A short name for logs (`emulated`, `onnx`).
    fn name(&self) -> &'static str;
    /// The mask of `frame` and, when `with_depth`, its relative depth.
    fn perceive(&mut self, frame: &FrameView<'_>, with_depth: bool) -> Result<Perceived, String>;
}

/// The simulator's perception emulation behind [`Perception`].
pub struct Emulated {
    scene: Scene,
    renderer: Renderer,
    spec: PerceptionSpec,
    rng: ChaCha8Rng,
    truths: VecDeque<SimTruth>,
}

impl Emulated {
    /// The emulation of `[sim]` (`scene`, `perception` = `modelled`/`exact`, the camera's
    /// `image_divisor`).
    pub fn new(scene_id: &str, perception: &str, image_divisor: u32) -> Result<Self, String> {
        let spec = SceneSpec::parse_id(scene_id).map_err(|e| format!("sim.scene: {e}"))?;
        let scene = Scene::generate(spec);
        let mode = SimPerception::parse(perception).map_err(|e| format!("sim.perception: {e}"))?;
        let settings = hsr_sim::episode::EpisodeSettings {
            perception: mode,
            ..Default::default()
        };
        Ok(Emulated {
            spec: settings.perception_spec(&scene),
            rng: ChaCha8Rng::seed_from_u64(stream_seed(&scene, PERCEPTION_STREAM)),
            scene,
            renderer: Renderer::new(&hand_camera_scaled(image_divisor)),
            truths: VecDeque::with_capacity(16),
        })
    }

    /// Takes in the true camera pose of a frame (from the camera-truth service).
    pub fn observe(&mut self, truth: SimTruth) {
        if truth.kind() == Ok(TruthKind::Camera) {
            if self.truths.len() == 16 {
                self.truths.pop_front();
            }
            self.truths.push_back(truth);
        }
    }
}

impl Perception for Emulated {
    fn name(&self) -> &'static str {
        "emulated"
    }

    fn perceive(&mut self, frame: &FrameView<'_>, with_depth: bool) -> Result<Perceived, String> {
        let id = frame.header.frame_id;
        let truth = self
            .truths
            .iter()
            .rev()
            .find(|t| t.id == id)
            .ok_or_else(|| {
                format!("no camera truth for frame {id}: is the camera source `sim`?")
            })?;
        let true_camera: Pose<World, CameraOptical> =
            pose_from_wire(&truth.pose, "SimTruth::pose").map_err(|e| e.to_string())?;
        let view = self.renderer.trace_scene(&true_camera, &self.scene);
        let mask = segment(&view, &self.scene, &self.spec, &mut self.rng);
        let disparity = with_depth.then(|| disparity(&view, &self.spec, &mut self.rng).0);
        Ok(Perceived { mask, disparity })
    }
}

/// What the worker did in a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PerceptionSummary {
    /// Masks published.
    pub masks: u64,
    /// Depth maps published.
    pub depths: u64,
}

/// Runs the perception-worker with the backend of `config` until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<PerceptionSummary, String> {
    match config.perception {
        PerceptionSection::Emulated => {
            let sim = config.sim("perception backend `emulated`")?;
            let backend = Emulated::new(&sim.scene, &sim.perception, sim.image_divisor)?;
            serve(config, backend)
        }
    }
}

fn serve(config: &GraphConfig, mut backend: Emulated) -> Result<PerceptionSummary, String> {
    let node =
        GraphNode::new(&config.graph.prefix, "perception-worker").map_err(|e| e.to_string())?;
    let frames_service =
        services::open_or_create_camera_frames(&node.node).map_err(|e| e.to_string())?;
    let masks_service = services::open_or_create_masks(&node.node).map_err(|e| e.to_string())?;
    let depth_service = services::open_or_create_depth(&node.node).map_err(|e| e.to_string())?;
    let truth_service =
        services::open_or_create_sim_camera_truth(&node.node).map_err(|e| e.to_string())?;
    let frames = frames_service
        .subscriber_builder()
        .create()
        .map_err(|e| err("frame subscriber", e))?;
    let truths = truth_service
        .subscriber_builder()
        .create()
        .map_err(|e| err("camera truth subscriber", e))?;
    let masks = masks_service
        .publisher_builder()
        .initial_max_slice_len(MASKS.max_slice_len)
        .create()
        .map_err(|e| err("mask publisher", e))?;
    let depths = depth_service
        .publisher_builder()
        .initial_max_slice_len(DEPTH.max_slice_len)
        .create()
        .map_err(|e| err("depth publisher", e))?;
    let on_frames = WakeOn::new(&node, &CAMERA_FRAMES)?;
    let masks_sent = Notify::new(&node, &MASKS)?;
    let depth_sent = Notify::new(&node, &DEPTH)?;
    dlo_ipc::graph::announce_ready("perception-worker");

    let mut summary = PerceptionSummary::default();
    while !dlo_ipc::stop::requested() {
        let Some(sample) = frames.receive().map_err(|e| err("camera frames", e))? else {
            on_frames.wait(TICK)?;
            continue;
        };
        while let Some(t) = truths.receive().map_err(|e| err("camera truth", e))? {
            backend.observe(*t.payload());
        }
        let header = *sample.user_header();
        let expected = header
            .payload_len()
            .map_err(|e| format!("frame {}: {e}", header.frame_id))?;
        if sample.payload().len() != expected {
            return Err(format!(
                "frame {}: {} payload bytes, the header describes {expected}",
                header.frame_id,
                sample.payload().len()
            ));
        }
        let with_depth = summary.masks == 0;
        let out = backend.perceive(
            &FrameView {
                header: &header,
                rgb: sample.payload(),
            },
            with_depth,
        )?;
        drop(sample);
        let (w, h) = (out.mask.width(), out.mask.height());
        if let Some(d) = &out.disparity {
            let values = d.data();
            let mut loan = depths
                .loan_slice_uninit(values.len())
                .map_err(|e| err("depth loan", e))?;
            *loan.user_header_mut() = DepthHeader::new(
                DepthKind::Disparity,
                header.frame_id,
                monotonic_ns(),
                header.stamp_ns,
                d.width() as u32,
                d.height() as u32,
            );
            let loan = loan.write_from_fn(|i| values[i]);
            loan.send().map_err(|e| err("depth send", e))?;
            depth_sent.notify();
            summary.depths += 1;
        }
        let mut loan = masks
            .loan_slice_uninit(w * h)
            .map_err(|e| err("mask loan", e))?;
        *loan.user_header_mut() = MaskHeader::new(
            MaskKind::Mask,
            header.frame_id,
            monotonic_ns(),
            header.stamp_ns,
            w as u32,
            h as u32,
        );
        let pixels = out.mask.data();
        let loan = loan.write_from_fn(|i| if pixels[i] { 255 } else { 0 });
        loan.send().map_err(|e| err("mask send", e))?;
        masks_sent.notify();
        summary.masks += 1;
    }
    Ok(summary)
}
