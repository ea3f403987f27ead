//! The simulator's perception emulation behind [`Perception`]: it traces the true view (the
//! true camera pose of each frame comes from the camera-truth service, which the simulated
//! camera publishes just before the frame) and applies the modelled segmentation and depth
//! errors, drawing from the same random stream in the same order as the in-process episode
//! runner.

use std::collections::VecDeque;

use dlo_core::pose::{CameraOptical, Pose, World};
use dlo_ipc::convert::{pose_from_wire, ConvertError};
use dlo_ipc::{GraphNode, PortError};
use hsr_sim::emulate::{disparity, segment, PerceptionSpec};
use hsr_sim::episode::{stream_seed, true_camera, Perception as SimPerception, PERCEPTION_STREAM};
use hsr_sim::layout::{Scene, SceneSpec};
use hsr_sim::render::Renderer;
use hsr_sim::rig::hand_camera_scaled;
use hsr_sim::robot::RobotSpec;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::service::ipc;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shm_schema::services::{self, SIM_CAMERA_TRUTH};
use shm_schema::{SchemaError, SimTruth, TruthKind};

use perception_worker::{FrameView, Perceived, Perception};

/// How many camera truths are kept (the frame being perceived needs the latest).
const TRUTHS_KEPT: usize = 16;

/// The emulation could not be set up or could not perceive a frame.
#[derive(Debug, thiserror::Error)]
pub enum EmulatedError {
    /// `[sim] scene` is not a scene id (e.g. `cable-black-s-curve-s1`).
    #[error("sim.scene `{scene}`: {reason}")]
    Scene {
        /// The value.
        scene: String,
        /// Why it is not a scene.
        reason: String,
    },
    /// `[sim] robot` is not a robot model (`hsr`, `hsr-simple` or `exact`, with overrides).
    #[error("sim.robot `{robot}`: {reason}")]
    Robot {
        /// The value.
        robot: String,
        /// Why it is not a robot.
        reason: String,
    },
    /// `[sim] perception` is neither `modelled` nor `exact`.
    #[error("sim.perception `{perception}`: {reason}")]
    Mode {
        /// The value.
        perception: String,
        /// Why it is not a mode.
        reason: String,
    },
    /// No true camera pose arrived for the frame: the emulation needs the simulated camera
    /// (camera source `sim`) or a recording that holds the camera truths.
    #[error("no camera truth for frame {frame_id}: is the camera source `sim` (or a recording of a simulated run)?")]
    NoTruth {
        /// The frame.
        frame_id: u64,
    },
    /// The true camera pose of the frame is not a finite unit pose: the camera process
    /// publishes garbage.
    #[error("the camera truth of frame {frame_id} is unusable")]
    TruthPose {
        /// The frame.
        frame_id: u64,
        /// What is wrong with it.
        #[source]
        source: ConvertError,
    },
    /// The camera-truth service could not be opened.
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// Its subscriber could not be created or could not receive.
    #[error(transparent)]
    Port(#[from] PortError),
}

/// The simulator's perception emulation.
pub struct Emulated {
    scene: Scene,
    renderer: Renderer,
    spec: PerceptionSpec,
    rng: ChaCha8Rng,
    truths_in: Subscriber<ipc::Service, SimTruth, ()>,
    truths: VecDeque<SimTruth>,
}

impl Emulated {
    /// The emulation of `[sim]` (`scene`, `perception` = `modelled`/`exact`, the camera's
    /// `image_divisor`; the robot model `robot` for the camera's true intrinsics, with which
    /// it traces the views as the camera rendered them), reading the camera truths on `node`.
    pub fn new(
        node: &GraphNode,
        scene_id: &str,
        perception: &str,
        robot: &str,
        image_divisor: u32,
    ) -> Result<Self, EmulatedError> {
        let spec = SceneSpec::parse_id(scene_id).map_err(|reason| EmulatedError::Scene {
            scene: scene_id.to_string(),
            reason,
        })?;
        let scene = Scene::generate(spec);
        let mode = SimPerception::parse(perception).map_err(|reason| EmulatedError::Mode {
            perception: perception.to_string(),
            reason,
        })?;
        let robot_spec = RobotSpec::parse(robot).map_err(|reason| EmulatedError::Robot {
            robot: robot.to_string(),
            reason,
        })?;
        let camera =
            true_camera(&scene, &robot_spec).render_camera(&hand_camera_scaled(image_divisor));
        let settings = hsr_sim::episode::EpisodeSettings {
            perception: mode,
            ..Default::default()
        };
        let truths_in = services::open_or_create_sim_camera_truth(&node.node)?
            .subscriber_builder()
            .create()
            .map_err(|e| PortError::create(&SIM_CAMERA_TRUTH, "subscriber", e))?;
        Ok(Emulated {
            spec: settings.perception_spec(&scene),
            rng: ChaCha8Rng::seed_from_u64(stream_seed(&scene, PERCEPTION_STREAM)),
            scene,
            renderer: Renderer::new(&camera),
            truths_in,
            truths: VecDeque::with_capacity(TRUTHS_KEPT),
        })
    }

    /// Takes in the camera truths that arrived (each is published before its frame).
    fn receive_truths(&mut self) -> Result<(), PortError> {
        while let Some(t) = self
            .truths_in
            .receive()
            .map_err(|e| PortError::transfer(&SIM_CAMERA_TRUTH, "receive", e))?
        {
            let truth = *t.payload();
            if matches!(truth.kind(), Ok(TruthKind::Camera | TruthKind::CameraImage)) {
                if self.truths.len() == TRUTHS_KEPT {
                    self.truths.pop_front();
                }
                self.truths.push_back(truth);
            }
        }
        Ok(())
    }
}

impl Perception for Emulated {
    type Error = EmulatedError;

    fn name(&self) -> &'static str {
        "emulated"
    }

    fn perceive(
        &mut self,
        frame: &FrameView<'_>,
        with_depth: bool,
    ) -> Result<Perceived, EmulatedError> {
        self.receive_truths()?;
        let frame_id = frame.header.frame_id;
        let truth = SimTruth::for_frame(&self.truths, frame.header)
            .ok_or(EmulatedError::NoTruth { frame_id })?;
        let true_camera: Pose<World, CameraOptical> = pose_from_wire(&truth.pose, "SimTruth::pose")
            .map_err(|source| EmulatedError::TruthPose { frame_id, source })?;
        let view = self.renderer.trace_scene(&true_camera, &self.scene);
        let mask = segment(&view, &self.scene, &self.spec, &mut self.rng);
        let disparity = with_depth.then(|| disparity(&view, &self.spec, &mut self.rng).0);
        let detected = mask.count() > 0;
        Ok(Perceived {
            mask,
            disparity,
            detected,
        })
    }
}
