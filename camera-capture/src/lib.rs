//! Camera capture: publishes one camera frame each time the robot reports that a move has
//! settled (the look-and-move protocol captures at rest), as an RGB8 `[u8]` slice behind a
//! [`FrameHeader`] with the capture stamp, the frame's sequence number, the camera pose the
//! robot reported (`world_from_camera` = reported palm × the hand camera's mounting) and the
//! intrinsics. The pixels are written straight into the loaned shared memory.
//!
//! Sources: [`SimSource`] renders the simulator's scene at the *true* camera pose (from the
//! simulated robot's truth service and the episode's true hand–eye mounting) with the true
//! intrinsics (`hsr_sim::episode::true_camera`), publishes the nominal intrinsics and the
//! reported pose × the nominal mounting with the frame, as the robot would, and that true pose
//! on the camera-truth service for the emulated segmenter. [`serve_recording`] feeds a recording's frames back, one per
//! settled robot state, for replay. On the robot, frames come from the ros-adapter instead.

use std::collections::VecDeque;

use dlo_core::camera::Camera;
use dlo_core::grid::Grid;
use dlo_core::pose::{CameraOptical, Palm, Pose, World};
use dlo_graph::config::CameraSection;
use dlo_graph::{GraphConfig, MissingSim};
use dlo_ipc::convert::{camera_to_wire, pose_from_wire, pose_to_wire, ConvertError};
use dlo_ipc::wake::TICK;
use dlo_ipc::{monotonic_ns, GraphError, GraphNode, Notify, PortError, WakeError, WakeOn};
use dlo_recorder::{DecodeError, RecordError};
use hsr_sim::episode::true_camera;
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::render::Renderer;
use hsr_sim::rig::{hand_camera_scaled, Rig};
use hsr_sim::robot::RobotSpec;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::ipc;
use shm_schema::services::{self, CAMERA_FRAMES, ROBOT_STATE, SIM_CAMERA_TRUTH, SIM_ROBOT_TRUTH};
use shm_schema::{FrameHeader, ImageEncoding, RobotState, SchemaError, SimTruth, TruthKind};

/// Camera capture failed.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// Camera source `sim` without a `[sim]` section.
    #[error(transparent)]
    MissingSim(#[from] MissingSim),
    /// `[sim] scene` is not a scene id: use one of `dlograsp bench`'s scene ids, e.g.
    /// `cable-black-s-curve-s1`.
    #[error("sim.scene `{scene}`: {reason}")]
    Scene {
        /// The value.
        scene: String,
        /// Why it is not a scene.
        reason: String,
    },
    /// Camera source `ros` is the ros-adapter's, not this process's (the launcher starts the
    /// ros-adapter for it).
    #[error("camera source `ros` is served by the ros-adapter, not camera-capture")]
    Ros,
    /// The recording of camera source `recording` cannot be opened: check `[camera] path`.
    #[error("cannot read the camera's recording")]
    Recording(#[source] RecordError),
    /// A recorded camera frame or truth does not decode (a recording of another schema
    /// version: record it again with this build).
    #[error("a message of the camera's recording does not decode")]
    Decode(#[source] DecodeError),
    /// The recording holds no camera frame: replay a run that was recorded with its camera.
    #[error("{}: no camera frame recorded", path.display())]
    NoFrames {
        /// The recording.
        path: std::path::PathBuf,
    },
    /// `[sim] robot` is not a robot model (`hsr`, `hsr-simple` or `exact`, with overrides).
    #[error("sim.robot `{robot}`: {reason}")]
    Robot {
        /// The value.
        robot: String,
        /// Why it is not a robot.
        reason: String,
    },
    /// The source could not capture a view.
    #[error(transparent)]
    Source(#[from] SourceError),
    /// A robot state's (or the simulator's) pose is not a finite unit pose: the robot process
    /// publishes garbage; check it.
    #[error("robot state of command {seq}: unusable pose")]
    Pose {
        /// The command the state answers.
        seq: u64,
        /// What is wrong with it.
        #[source]
        source: ConvertError,
    },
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

/// A [`Source`] could not capture a view.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum SourceError {
    /// The simulated camera renders at the simulator's true pose, which only `sim-robot`
    /// publishes: camera source `sim` needs robot source `sim`.
    #[error("no simulator truth for the robot state of command {seq}: is sim-robot running? (camera source `sim` needs robot source `sim`)")]
    NoTruth {
        /// The command the robot state answers.
        seq: u64,
    },
    /// The renderer produced no RGB image (a renderer set up for masks only).
    #[error("the renderer returned no RGB image")]
    NoImage,
}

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
    fn capture(
        &mut self,
        seq: u64,
        truth: Option<&Pose<World, Palm>>,
    ) -> Result<Capture, SourceError>;
}

/// The simulator's renderer.
pub struct SimSource {
    scene: Scene,
    /// The nominal camera (what frames say).
    camera: Camera,
    /// Renders with the true intrinsics.
    renderer: Renderer,
    /// The true mounting.
    rig: Rig,
}

impl SimSource {
    /// The scene `scene_id` (e.g. `cable-black-s-curve-s1`) seen by the HSR's hand camera, its
    /// resolution divided by `image_divisor`, with the calibration errors of the robot model
    /// `robot` (`hsr`, `exact`, ... as `[sim] robot`).
    pub fn new(scene_id: &str, robot: &str, image_divisor: u32) -> Result<Self, CaptureError> {
        let spec = SceneSpec::parse_id(scene_id).map_err(|reason| CaptureError::Scene {
            scene: scene_id.to_string(),
            reason,
        })?;
        let robot_spec = RobotSpec::parse(robot).map_err(|reason| CaptureError::Robot {
            robot: robot.to_string(),
            reason,
        })?;
        let scene = Scene::generate(spec);
        let truth = true_camera(&scene, &robot_spec);
        let camera = hand_camera_scaled(image_divisor);
        Ok(SimSource {
            renderer: Renderer::new(&truth.render_camera(&camera)),
            camera,
            rig: truth.rig(),
            scene,
        })
    }
}

impl Source for SimSource {
    fn camera(&self) -> &Camera {
        &self.camera
    }

    fn capture(
        &mut self,
        seq: u64,
        truth: Option<&Pose<World, Palm>>,
    ) -> Result<Capture, SourceError> {
        let palm = truth.ok_or(SourceError::NoTruth { seq })?;
        let true_camera = self.rig.camera(palm);
        let view = self.renderer.render_scene(&true_camera, &self.scene);
        let rgb = view.rgb.ok_or(SourceError::NoImage)?;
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
pub fn run(config: &GraphConfig) -> Result<CaptureSummary, CaptureError> {
    match &config.camera {
        CameraSection::Sim => {
            let sim = config.sim("camera source `sim`")?;
            let mut source = SimSource::new(&sim.scene, &sim.robot, sim.image_divisor)?;
            serve(config, &mut source)
        }
        CameraSection::Recording { path } => {
            let recording = dlo_recorder::Recording::open(path).map_err(CaptureError::Recording)?;
            if let Some(damage) = &recording.damage {
                eprintln!("camera-capture: warning: {damage}; replaying what was read before it");
            }
            serve_recording(config, &recording)
        }
        CameraSection::Ros => Err(CaptureError::Ros),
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
) -> Result<CaptureSummary, CaptureError> {
    let truths: Vec<SimTruth> = recording
        .messages_on(services::SIM_CAMERA_TRUTH.name)
        .map(|m| m.decode::<SimTruth>().map_err(CaptureError::Decode))
        .collect::<Result<_, _>>()?;
    let mut frames = Vec::new();
    for m in recording.messages_on(CAMERA_FRAMES.name) {
        let (header, pixels) = m
            .decode_slice::<FrameHeader>()
            .map_err(CaptureError::Decode)?;
        frames.push(RecordedFrame {
            header,
            pixels: pixels.to_vec(),
            truth: truths.iter().find(|t| t.id == header.frame_id).copied(),
        });
    }
    if frames.is_empty() {
        return Err(CaptureError::NoFrames {
            path: recording.path.clone(),
        });
    }
    let node = config.graph.node("camera-capture")?;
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
        ports.publish(header, frame.truth, &frame.pixels)?;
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
    fn open(node: &GraphNode) -> Result<Self, CaptureError> {
        let n = &node.node;
        Ok(Ports {
            frames: services::open_or_create_camera_frames(n)?
                .publisher_builder()
                .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
                .create()
                .map_err(|e| PortError::create(&CAMERA_FRAMES, "publisher", e))?,
            camera_truths: services::open_or_create_sim_camera_truth(n)?
                .publisher_builder()
                .create()
                .map_err(|e| PortError::create(&SIM_CAMERA_TRUTH, "publisher", e))?,
            states: services::open_or_create_robot_state(n)?
                .subscriber_builder()
                .create()
                .map_err(|e| PortError::create(&ROBOT_STATE, "subscriber", e))?,
            captured: None,
            on_states: WakeOn::new(node, &ROBOT_STATE)?,
            frames_sent: Notify::new(node, &CAMERA_FRAMES)?,
            truths_sent: Notify::new(node, &SIM_CAMERA_TRUTH)?,
        })
    }

    /// The next robot state, if one arrived and asks for a view; marks it captured.
    fn view_due(&mut self) -> Result<Option<RobotState>, PortError> {
        while let Some(sample) = self
            .states
            .receive()
            .map_err(|e| PortError::transfer(&ROBOT_STATE, "receive", e))?
        {
            let state = *sample.payload();
            if view_due(&state, self.captured) {
                self.captured = Some(state.last_done_seq);
                // A frame follows (rendered, or copied from a recording): its readers learn
                // how long after this it comes and are polling by then (`dlo_ipc::wake`).
                self.frames_sent.announce();
                return Ok(Some(state));
            }
        }
        Ok(None)
    }

    /// Publishes the camera truth (if any) and then the frame, its `pixels` copied into the
    /// loan in one `memcpy` (rather than by a closure per byte).
    fn publish(
        &self,
        header: FrameHeader,
        truth: Option<SimTruth>,
        pixels: &[u8],
    ) -> Result<(), PortError> {
        if let Some(mut truth) = truth {
            truth.stamp_ns = monotonic_ns();
            self.camera_truths
                .send_copy(truth)
                .map_err(|e| PortError::transfer(&SIM_CAMERA_TRUTH, "send", e))?;
            self.truths_sent.notify();
        }
        let mut loan = self
            .frames
            .loan_slice_uninit(pixels.len())
            .map_err(|e| PortError::transfer(&CAMERA_FRAMES, "loan", e))?;
        *loan.user_header_mut() = header;
        loan.write_from_slice(pixels)
            .send()
            .map_err(|e| PortError::transfer(&CAMERA_FRAMES, "send", e))?;
        self.frames_sent.notify();
        Ok(())
    }
}

/// Publishes a frame of `source` for every settled robot state, until a stop is requested.
pub fn serve(
    config: &GraphConfig,
    source: &mut dyn Source,
) -> Result<CaptureSummary, CaptureError> {
    let node = config.graph.node("camera-capture")?;
    let mut ports = Ports::open(&node)?;
    let robot_truths = services::open_or_create_sim_robot_truth(&node.node)?
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&SIM_ROBOT_TRUTH, "subscriber", e))?;
    dlo_ipc::graph::announce_ready("camera-capture");

    let camera = source.camera().clone();
    let intrinsics = camera_to_wire(&camera);
    let rig = Rig::default();
    let mut truths: VecDeque<SimTruth> = VecDeque::with_capacity(TRUTHS_KEPT);
    let mut summary = CaptureSummary::default();
    while !dlo_ipc::stop::requested() {
        let state = ports.view_due()?;
        // The truth is published just before its state: drain it after the state arrived.
        while let Some(t) = robot_truths
            .receive()
            .map_err(|e| PortError::transfer(&SIM_ROBOT_TRUTH, "receive", e))?
        {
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
            .map_err(|source| CaptureError::Pose {
                seq: state.last_done_seq,
                source,
            })?;
        let reported: Pose<World, Palm> =
            pose_from_wire(&state.world_from_palm, "RobotState::world_from_palm").map_err(
                |source| CaptureError::Pose {
                    seq: state.last_done_seq,
                    source,
                },
            )?;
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
        ports.publish(
            header,
            camera_truth,
            bytemuck::cast_slice(capture.rgb.data()),
        )?;
        summary.frames += 1;
    }
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_schema::{Pose7, RobotFault};

    fn state(last_done_seq: u64, moving: bool, closed: bool, fault: u32) -> RobotState {
        RobotState::new(0, last_done_seq, Pose7::IDENTITY, moving, closed, fault)
    }

    #[test]
    fn the_first_settled_state_asks_for_a_view() {
        assert!(view_due(&state(0, false, false, 0), None));
    }

    #[test]
    fn a_view_is_due_once_per_completed_motion() {
        // Captured after command 3: its state again (a repeat, or the answer to a `Stop`
        // naming the last executed motion) is no new view; command 4's is.
        assert!(!view_due(&state(3, false, false, 0), Some(3)));
        assert!(!view_due(&state(2, false, false, 0), Some(3)));
        assert!(view_due(&state(4, false, false, 0), Some(3)));
    }

    #[test]
    fn no_view_while_moving_after_the_grasp_or_on_a_fault() {
        assert!(!view_due(&state(4, true, false, 0), Some(3)));
        assert!(!view_due(&state(4, false, true, 0), Some(3)));
        assert!(!view_due(
            &state(4, false, false, RobotFault::OutOfReach.as_u32()),
            Some(3)
        ));
    }
}
