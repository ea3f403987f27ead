//! Camera capture: publishes one camera frame each time the robot reports that a move has
//! settled (the look-and-move protocol captures at rest), as an RGB8 `[u8]` slice behind a
//! [`FrameHeader`] with the capture stamp, the frame's sequence number, the camera pose the
//! robot reported (`world_from_camera` = reported palm × the hand camera's mounting) and the
//! intrinsics. The pixels are written straight into the loaned shared memory.
//!
//! Sources: [`SimSource`] renders the simulator's scene at the *true* camera pose (from the
//! simulated robot's truth service) and publishes that true pose on the camera-truth service
//! for the emulated segmenter. [`serve_recording`] feeds a recording's frames back, one per
//! settled robot state, for replay. On the robot, frames come from the ros-adapter instead.

use std::collections::VecDeque;

use dlo_core::camera::Camera;
use dlo_core::grid::Grid;
use dlo_core::pose::{CameraOptical, Palm, Pose, World};
use dlo_graph::config::CameraSection;
use dlo_graph::GraphConfig;
use dlo_ipc::convert::{camera_to_wire, pose_from_wire, pose_to_wire};
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, port_error as err, GraphNode, Notify, WakeOn};
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::render::Renderer;
use hsr_sim::rig::{hand_camera_scaled, Rig};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::ipc;
use shm_schema::services::{self, CAMERA_FRAMES, ROBOT_STATE, SIM_CAMERA_TRUTH};
use shm_schema::{FrameHeader, ImageEncoding, RobotState, SimTruth, TruthKind};

/// A captured image and what the source knows about it.
#[derive(Debug, Clone)]
pub struct Capture {
    /// RGB pixels, row-major.
    pub rgb: Grid<[u8; 3]>,
    /// The true camera pose (simulator only).
    pub true_world_from_camera: Option<Pose<World, CameraOptical>>,
}

/// Where frames come from.
pub trait Source {
    /// The raw camera.
    fn camera(&self) -> &Camera;
    /// Captures the view of the robot settled after command `seq`; `truth` is the simulator's
    /// true palm pose for it, when there is one.
    fn capture(&mut self, seq: u64, truth: Option<&Pose<World, Palm>>) -> Result<Capture, String>;
}

/// The simulator's renderer.
pub struct SimSource {
    scene: Scene,
    renderer: Renderer,
    rig: Rig,
}

impl SimSource {
    /// The scene `scene_id` (e.g. `cable-black-s-curve-s1`) seen by the HSR's hand camera, its
    /// resolution divided by `image_divisor`.
    pub fn new(scene_id: &str, image_divisor: u32) -> Result<Self, String> {
        let spec = SceneSpec::parse_id(scene_id).map_err(|e| format!("sim.scene: {e}"))?;
        Ok(SimSource {
            scene: Scene::generate(spec),
            renderer: Renderer::new(&hand_camera_scaled(image_divisor)),
            rig: Rig::default(),
        })
    }
}

impl Source for SimSource {
    fn camera(&self) -> &Camera {
        self.renderer.camera()
    }

    fn capture(&mut self, seq: u64, truth: Option<&Pose<World, Palm>>) -> Result<Capture, String> {
        let palm = truth.ok_or_else(|| {
            format!(
                "no simulator truth for the robot state of command {seq}: is sim-robot running?"
            )
        })?;
        let true_camera = self.rig.camera(palm);
        let view = self.renderer.render_scene(&true_camera, &self.scene);
        let rgb = view
            .rgb
            .ok_or_else(|| "the renderer returned no image".to_string())?;
        Ok(Capture {
            rgb,
            true_world_from_camera: Some(true_camera),
        })
    }
}

/// Whether `state` asks for a new view: the robot settled after a motion not captured yet
/// (`captured`: the last command captured after), gripper open, no fault.
fn view_due(state: &RobotState, captured: Option<u64>) -> bool {
    let settled = !state.is_moving() && !state.is_gripper_closed() && state.fault == 0;
    settled && captured.is_none_or(|seq| state.last_done_seq > seq)
}

/// What the camera did in a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CaptureSummary {
    /// Frames published.
    pub frames: u64,
}

/// Runs camera capture with the source of `config` until a stop is requested.
pub fn run(config: &GraphConfig) -> Result<CaptureSummary, String> {
    match &config.camera {
        CameraSection::Sim => {
            let sim = config.sim("camera source `sim`")?;
            let mut source = SimSource::new(&sim.scene, sim.image_divisor)?;
            serve(config, &mut source)
        }
        CameraSection::Recording { path } => {
            let recording = dlo_recorder::Recording::open(path).map_err(|e| e.to_string())?;
            if let Some(damage) = &recording.damage {
                eprintln!("camera-capture: warning: {damage}; replaying what was read before it");
            }
            serve_recording(config, &recording)
        }
    }
}

/// A recorded frame: its header, its pixels, and the simulator's camera truth if recorded.
struct RecordedFrame {
    header: FrameHeader,
    pixels: Vec<u8>,
    truth: Option<SimTruth>,
}

/// Publishes the frames of `recording`, the next one for every settled robot state, each as it
/// was recorded but with a fresh capture stamp (and its camera truth first, for the emulated
/// segmenter), until a stop is requested.
pub fn serve_recording(
    config: &GraphConfig,
    recording: &dlo_recorder::Recording,
) -> Result<CaptureSummary, String> {
    let truths: Vec<SimTruth> = recording
        .messages_on(services::SIM_CAMERA_TRUTH.name)
        .map(|m| m.decode::<SimTruth>().map_err(|e| e.to_string()))
        .collect::<Result<_, _>>()?;
    let mut frames = Vec::new();
    for m in recording.messages_on(CAMERA_FRAMES.name) {
        let (header, pixels) = m.decode_slice::<FrameHeader>().map_err(|e| e.to_string())?;
        frames.push(RecordedFrame {
            header,
            pixels: pixels.to_vec(),
            truth: truths.iter().find(|t| t.id == header.frame_id).copied(),
        });
    }
    if frames.is_empty() {
        return Err(format!(
            "{}: no camera frame recorded",
            recording.path.display()
        ));
    }
    let node = GraphNode::new(&config.graph.prefix, "camera-capture").map_err(|e| e.to_string())?;
    let mut ports = Ports::open(&node)?;
    dlo_ipc::graph::announce_ready("camera-capture");
    let mut summary = CaptureSummary::default();
    while !dlo_ipc::stop::requested() {
        let Some(_state) = ports.view_due()? else {
            ports.on_states.wait(TICK)?;
            continue;
        };
        let Some(frame) = frames.get(summary.frames as usize) else {
            eprintln!("camera-capture: the recording has no further frame");
            continue;
        };
        let mut header = frame.header;
        header.stamp_ns = monotonic_ns();
        ports.publish(header, frame.truth, frame.pixels.len(), |i| frame.pixels[i])?;
        summary.frames += 1;
    }
    Ok(summary)
}

/// How many of the robot's truths the simulated camera keeps (it needs the latest one).
const TRUTHS_KEPT: usize = 16;

/// The ports both sources publish and listen on, and the last motion captured after.
struct Ports {
    frames: Publisher<ipc::Service, [u8], FrameHeader>,
    camera_truths: Publisher<ipc::Service, SimTruth, ()>,
    states: Subscriber<ipc::Service, RobotState, ()>,
    captured: Option<u64>,
    on_states: WakeOn,
    frames_sent: Notify,
    truths_sent: Notify,
}

impl Ports {
    fn open(node: &GraphNode) -> Result<Self, String> {
        let n = &node.node;
        Ok(Ports {
            frames: services::open_or_create_camera_frames(n)
                .map_err(|e| e.to_string())?
                .publisher_builder()
                .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
                .create()
                .map_err(|e| err("frame publisher", e))?,
            camera_truths: services::open_or_create_sim_camera_truth(n)
                .map_err(|e| e.to_string())?
                .publisher_builder()
                .create()
                .map_err(|e| err("camera truth publisher", e))?,
            states: services::open_or_create_robot_state(n)
                .map_err(|e| e.to_string())?
                .subscriber_builder()
                .create()
                .map_err(|e| err("robot state subscriber", e))?,
            captured: None,
            on_states: WakeOn::new(node, &ROBOT_STATE)?,
            frames_sent: Notify::new(node, &CAMERA_FRAMES)?,
            truths_sent: Notify::new(node, &SIM_CAMERA_TRUTH)?,
        })
    }

    /// The next robot state, if one arrived and asks for a view; marks it captured.
    fn view_due(&mut self) -> Result<Option<RobotState>, String> {
        while let Some(sample) = self.states.receive().map_err(|e| err("robot state", e))? {
            let state = *sample.payload();
            if view_due(&state, self.captured) {
                self.captured = Some(state.last_done_seq);
                return Ok(Some(state));
            }
        }
        Ok(None)
    }

    /// Publishes the camera truth (if any) and then the frame, its `len` pixel bytes written
    /// straight into the loan by `pixel`.
    fn publish(
        &self,
        header: FrameHeader,
        truth: Option<SimTruth>,
        len: usize,
        pixel: impl Fn(usize) -> u8,
    ) -> Result<(), String> {
        if let Some(mut truth) = truth {
            truth.stamp_ns = monotonic_ns();
            self.camera_truths
                .send_copy(truth)
                .map_err(|e| err("camera truth", e))?;
            self.truths_sent.notify();
        }
        let mut loan = self
            .frames
            .loan_slice_uninit(len)
            .map_err(|e| err("frame loan", e))?;
        *loan.user_header_mut() = header;
        loan.write_from_fn(pixel)
            .send()
            .map_err(|e| err("frame send", e))?;
        self.frames_sent.notify();
        Ok(())
    }
}

/// Publishes a frame of `source` for every settled robot state, until a stop is requested.
pub fn serve(config: &GraphConfig, source: &mut dyn Source) -> Result<CaptureSummary, String> {
    let node = GraphNode::new(&config.graph.prefix, "camera-capture").map_err(|e| e.to_string())?;
    let mut ports = Ports::open(&node)?;
    let robot_truths = services::open_or_create_sim_robot_truth(&node.node)
        .map_err(|e| e.to_string())?
        .subscriber_builder()
        .create()
        .map_err(|e| err("robot truth subscriber", e))?;
    dlo_ipc::graph::announce_ready("camera-capture");

    let camera = source.camera().clone();
    let intrinsics = camera_to_wire(&camera);
    let rig = Rig::default();
    let mut truths: VecDeque<SimTruth> = VecDeque::with_capacity(TRUTHS_KEPT);
    let mut summary = CaptureSummary::default();
    while !dlo_ipc::stop::requested() {
        let state = ports.view_due()?;
        // The truth is published just before its state: drain it after the state arrived.
        while let Some(t) = robot_truths.receive().map_err(|e| err("robot truth", e))? {
            if truths.len() == TRUTHS_KEPT {
                truths.pop_front();
            }
            truths.push_back(*t.payload());
        }
        let Some(state) = state else {
            ports.on_states.wait(TICK)?;
            continue;
        };
        let truth = truths
            .iter()
            .rev()
            .find(|t| t.id == state.last_done_seq && t.kind() == Ok(TruthKind::Palm))
            .map(|t| pose_from_wire::<World, Palm>(&t.pose, "SimTruth::pose"))
            .transpose()
            .map_err(|e| e.to_string())?;
        let reported: Pose<World, Palm> =
            pose_from_wire(&state.world_from_palm, "RobotState::world_from_palm")
                .map_err(|e| format!("robot state of command {}: {e}", state.last_done_seq))?;
        let capture = source.capture(state.last_done_seq, truth.as_ref())?;
        let frame_id = summary.frames;
        let world_from_camera = rig.camera(&reported).canonical();
        let header = FrameHeader::new(
            frame_id,
            monotonic_ns(),
            camera.width() as u32,
            camera.height() as u32,
            ImageEncoding::Rgb8,
            pose_to_wire(&world_from_camera),
            intrinsics,
        );
        let camera_truth = capture.true_world_from_camera.map(|true_camera| {
            SimTruth::new(
                TruthKind::Camera,
                frame_id,
                monotonic_ns(),
                pose_to_wire(&true_camera),
                0,
            )
        });
        let pixels = capture.rgb.data();
        ports.publish(header, camera_truth, pixels.len() * 3, |i| {
            pixels[i / 3][i % 3]
        })?;
        summary.frames += 1;
    }
    Ok(summary)
}
