#![warn(missing_docs)]
//! A simulated HSR tabletop scene (thesis 5.2) for running and measuring the pipeline without a
//! robot: a DLO lying on an Ikea Lack table, the wide-angle hand camera on `hand_palm_link`, the
//! look-and-move views of an episode, and per view the exact mask and depth as ground truth plus
//! the relative disparity Depth Anything V2 would give for frame 0.
//!
//! Everything is reproducible from a seed (ChaCha8, whose stream is fixed across versions).

pub mod appearance;
pub mod emulate;
pub mod episode;
pub mod export;
pub mod gripper;
pub mod layout;
pub mod perception;
pub mod render;
pub mod rig;
pub mod robot;
pub mod scene;
pub mod synth;

pub use emulate::PerceptionSpec;
pub use episode::{Episode, EpisodeEnd, EpisodeSettings, EpisodeView, Perception, Simulator};
pub use export::write_episode;
pub use gripper::{GraspFailure, GraspOutcome, Gripper};
pub use layout::{Attachment, AttachmentKind, DloKind, Layout, Scene, SceneSpec, Texture};
pub use perception::{disturb_mask, disturb_pose, NoiseSpec};
pub use render::{render_view, RenderedView};
pub use rig::{hand_camera, palm_from_camera, Rig};
pub use robot::{RobotSpec, SimRobot};
pub use scene::{generate_dlo, Dlo, DloSpec, Table};
pub use synth::{synthesize, write_synthetic_capture, SynthOptions, SynthSummary, Synthetic};
