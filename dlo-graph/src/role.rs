//! The processes of a graph, and which of them a configuration asks for.
//!
//! This is the one place that maps the graph file's choices to processes: `[camera] source`
//! to the capture process, `[perception] backend` to the perception process, `[robot] source`
//! to the robot's process. The launcher starts what [`Role::for_config`] lists; the rt-loop
//! asks [`GraphConfig::capture_role`], [`GraphConfig::perception_role`] and
//! [`GraphConfig::robot_role`] whom it waits for, to tell a dead peer from a slow one.
//!
//! | graph file | process |
//! |---|---|
//! | `[camera] source = "sim"` or `"recording"` | `camera-capture` |
//! | `[camera] source = "ros"` | `ros-adapter` |
//! | `[perception] backend = "emulated"` | `sim-perception` |
//! | `[perception] backend = "onnx"` | `perception-worker` |
//! | `[robot] source = "sim"` | `sim-robot` |
//! | `[robot] source = "recording"` | `robot-replay` |
//! | `[robot] source = "ros"`, or no `[robot]` | `ros-adapter` |
//! | `[robot] source = "ros-sim"` | `hsr-ros-sim` (the HSR on ROS) and `ros-adapter` |

use crate::config::{CameraSection, GraphConfig, PerceptionSection, RobotSection};

/// A process of the graph.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// Records every service.
    Recorder,
    /// Fits and refines the spline.
    SplineOptimiser,
    /// Masks and depth from the perception models (the robot's perception).
    PerceptionWorker,
    /// Masks and depth from the simulator's perception emulation.
    SimPerception,
    /// Frames from the simulator's renderer or a recording.
    CameraCapture,
    /// The scheduler.
    RtLoop,
    /// The simulated HSR.
    SimRobot,
    /// The robot of a recording.
    RobotReplay,
    /// The real HSR's camera and robot over ROS 1 (the `ros-adapter` crate).
    RosAdapter,
    /// The simulated HSR on the HSR's ROS topics (`[robot] source = "ros-sim"`).
    HsrRosSim,
}

impl Role {
    /// The executable's (and node's) name.
    pub fn name(self) -> &'static str {
        match self {
            Role::Recorder => "recorder",
            Role::SplineOptimiser => "spline-optimiser",
            Role::PerceptionWorker => "perception-worker",
            Role::SimPerception => "sim-perception",
            Role::CameraCapture => "camera-capture",
            Role::RtLoop => "rt-loop",
            Role::SimRobot => "sim-robot",
            Role::RobotReplay => "robot-replay",
            Role::RosAdapter => "ros-adapter",
            Role::HsrRosSim => "hsr-ros-sim",
        }
    }

    /// The roles of a run of `config`, in start order: the recorder (if recording), the
    /// consumers before their producers (spline-optimiser, perception, capture), the rt-loop,
    /// and the robot last. A process that is both capture and robot (the ros-adapter) is
    /// started once, as the robot; the simulated HSR on ROS comes just before it.
    pub fn for_config(config: &GraphConfig) -> Vec<Role> {
        let mut roles = Vec::new();
        if config.record.is_some() {
            roles.push(Role::Recorder);
        }
        roles.extend([Role::SplineOptimiser, config.perception_role()]);
        let (capture, robot) = (config.capture_role(), config.robot_role());
        if capture != robot {
            roles.push(capture);
        }
        roles.push(Role::RtLoop);
        if matches!(config.robot, Some(RobotSection::RosSim(_))) {
            roles.push(Role::HsrRosSim);
        }
        roles.push(robot);
        roles
    }
}

impl GraphConfig {
    /// The process that publishes the camera frames (`[camera] source`).
    pub fn capture_role(&self) -> Role {
        match self.camera {
            CameraSection::Sim | CameraSection::Recording { .. } => Role::CameraCapture,
            CameraSection::Ros => Role::RosAdapter,
        }
    }

    /// The process that publishes the masks and depth (`[perception] backend`).
    pub fn perception_role(&self) -> Role {
        match self.perception {
            PerceptionSection::Emulated => Role::SimPerception,
            PerceptionSection::Onnx { .. } => Role::PerceptionWorker,
        }
    }

    /// The robot's process (`[robot] source`; no `[robot]` is the robot itself).
    pub fn robot_role(&self) -> Role {
        match self.robot {
            Some(RobotSection::Sim) => Role::SimRobot,
            Some(RobotSection::Recording { .. }) => Role::RobotReplay,
            Some(RobotSection::Ros | RobotSection::RosSim(_)) | None => Role::RosAdapter,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::tests::sample;

    #[test]
    fn a_simulated_run_starts_the_simulators_processes_in_order() {
        let config = sample();
        assert_eq!(
            Role::for_config(&config),
            [
                Role::Recorder,
                Role::SplineOptimiser,
                Role::SimPerception,
                Role::CameraCapture,
                Role::RtLoop,
                Role::SimRobot
            ]
        );
        assert_eq!(config.capture_role().name(), "camera-capture");
        assert_eq!(config.robot_role().name(), "sim-robot");
    }

    #[test]
    fn a_replay_starts_the_recordings_camera_and_robot() {
        let mut config = sample();
        config.record = None;
        config.camera = CameraSection::Recording {
            path: "run.mcap".into(),
        };
        config.robot = Some(RobotSection::Recording {
            path: "run.mcap".into(),
        });
        assert_eq!(
            Role::for_config(&config),
            [
                Role::SplineOptimiser,
                Role::SimPerception,
                Role::CameraCapture,
                Role::RtLoop,
                Role::RobotReplay
            ]
        );
    }

    #[test]
    fn the_ros_adapter_is_started_once_as_camera_and_robot() {
        let mut config = sample();
        config.record = None;
        config.camera = CameraSection::Ros;
        for robot in [Some(RobotSection::Ros), None] {
            config.robot = robot;
            assert_eq!(config.capture_role(), Role::RosAdapter);
            assert_eq!(config.robot_role(), Role::RosAdapter);
            assert_eq!(
                Role::for_config(&config),
                [
                    Role::SplineOptimiser,
                    Role::SimPerception,
                    Role::RtLoop,
                    Role::RosAdapter
                ]
            );
        }
        // The real camera with the simulated robot: both.
        config.robot = Some(RobotSection::Sim);
        let roles = Role::for_config(&config);
        assert!(roles.contains(&Role::RosAdapter) && roles.contains(&Role::SimRobot));
        assert!(!roles.contains(&Role::CameraCapture));
    }

    #[test]
    fn the_simulated_hsr_on_ros_starts_before_the_adapter() {
        let mut config = sample();
        config.record = None;
        config.camera = CameraSection::Ros;
        config.robot = Some(RobotSection::RosSim(Default::default()));
        assert_eq!(config.robot_role(), Role::RosAdapter);
        assert_eq!(
            Role::for_config(&config),
            [
                Role::SplineOptimiser,
                Role::SimPerception,
                Role::RtLoop,
                Role::HsrRosSim,
                Role::RosAdapter
            ]
        );
    }

    #[test]
    fn the_onnx_backend_is_the_perception_worker() {
        let mut config = sample();
        config.perception = PerceptionSection::Onnx {
            models: "models.toml".into(),
            prompt: "white bent string.".into(),
            strategy: Default::default(),
        };
        assert_eq!(config.perception_role(), Role::PerceptionWorker);
        let roles = Role::for_config(&config);
        assert!(roles.contains(&Role::PerceptionWorker) && !roles.contains(&Role::SimPerception));
    }
}
