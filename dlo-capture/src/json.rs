//! The JSON shapes of docs/formats.md, as serde types.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct CameraJson {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub distortion: [f64; 5],
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct PoseJson {
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct FrameJson {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub image: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
    pub world_from_camera: PoseJson,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct DepthJson {
    pub frame: usize,
    pub file: String,
    pub kind: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct FramesJson {
    pub version: u64,
    pub frames: Vec<FrameJson>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthJson>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prompt: Option<String>,
}
