#![warn(missing_docs)]
//! The simulated HSR tabletop (thesis 5.2) for running and measuring the whole pipeline without a
//! robot, a GPU or the ONNX models.
//!
//! - [`layout`]: the scenario matrix — Cable, Tube (with drip chamber and roller clamps) and
//!   Double-Tube × black cloth, wood, patterned tablecloth × six starting configurations (arc,
//!   S-curve, wave, coil, spiral, crossing), each scene generated from a seed; a DLO keeps its
//!   length, respects its bend radius and rests on the table or on itself where it crosses.
//! - [`render`] and [`appearance`]: the wide-angle, distorted hand camera on `hand_palm_link`;
//!   per view the exact masks and depth (ray casting) and a shaded RGB image (textures, shadows,
//!   the clear tube taking its background's colour with rims and highlights).
//! - [`emulate`]: what Grounded SAM 2 and Depth Anything V2 would report, with errors per DLO and
//!   texture (gaps, missed ends, wobbly edges, false positives, attachments; an unknown affine of
//!   inverse depth with low-frequency distortion).
//! - [`robot`]: the gripper goes where it is told within reach; reported poses carry odometry
//!   drift that grows with motion, the arm's correlated kinematic error ([`arm_error`]), encoder
//!   noise and the skew between an image and its pose ([`skew`]); the camera's true calibration
//!   differs from the nominal one ([`rig::CameraErrorSpec`]). [`gripper`]: the grasp success model.
//! - [`episode`]: the closed loop driving the real pipeline; [`export`]: an episode as a capture
//!   folder with its ground truth, which `reconstruct` replays to the identical spline.
//! - [`synth`] and [`perception`]: the earlier open-loop captures (views approach the true
//!   midpoint) with simple mask and pose noise, kept for quick tests of the reconstruction.
//!
//! Everything is reproducible from a seed (ChaCha8, whose stream is fixed across versions).

pub mod appearance;
pub mod arm_error;
pub mod contact;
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
pub mod skew;
pub mod synth;

pub use emulate::PerceptionSpec;
pub use episode::{Episode, EpisodeEnd, EpisodeSettings, EpisodeView, Perception, Simulator};
pub use export::write_episode;
pub use gripper::{GraspFailure, GraspOutcome, Gripper};
pub use layout::{Attachment, AttachmentKind, DloKind, Layout, Scene, SceneSpec, Texture};
pub use perception::{disturb_mask, disturb_pose, NoiseSpec};
pub use render::{render_view, RenderedView};
pub use rig::{hand_camera, palm_from_camera, CameraErrorSpec, Rig, TrueCamera};
pub use robot::{RobotSpec, SimRobot};
pub use scene::{generate_dlo, Dlo, DloSpec, Table};
pub use synth::{synthesize, write_synthetic_capture, SynthOptions, SynthSummary, Synthetic};
