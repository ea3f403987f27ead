//! The robot's perception on the real models through ONNX Runtime (`ort`): Grounding DINO finds
//! the DLO from the text prompt, SAM 2 segments it from the box, Depth Anything V2 gives the
//! relative depth of the views that need it (thesis 3.1, 3.2, 4.1.1).
//!
//! [`OnnxPerception::load`] reads a [`Manifest`], loads ONNX Runtime once per process, opens each
//! model with the manifest's execution providers and thread count, checks its signature against
//! its export, tokenises the prompt and warms every model up, so that the first frame runs at
//! steady-state speed. Every failure is one line naming the model file, the tensor or the key.
//! A frame in which the prompt is not found is not an error: its mask is empty and
//! [`Perceived::detected`] is false, which the estimator records as a skipped view.

pub mod depth;
pub mod detector;
pub mod image;
pub mod manifest;
pub mod runtime;
pub mod segmenter;
pub mod track;

use std::path::Path;
use std::time::Duration;

use dlo_core::grid::Grid;

pub use depth::DepthModel;
pub use detector::{Detection, Detector, PromptError, PromptTokenizer};
pub use manifest::{Manifest, ManifestError, Provider};
pub use runtime::RuntimeError;
pub use segmenter::{SegmentPrompt, Segmenter};
pub use track::TrackedPrompt;

use crate::{FrameView, Perceived, Perception};

/// A model failed on a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// ONNX Runtime refused the inputs or failed while running.
    #[error("{model}: inference failed: {reason}")]
    Run {
        /// The model file.
        model: String,
        /// ONNX Runtime's reason.
        reason: String,
    },
    /// An output has a shape the export does not produce.
    #[error("{model}: output `{tensor}` has shape {shape:?}, expected {expected}")]
    OutputShape {
        /// The model file.
        model: String,
        /// The output.
        tensor: &'static str,
        /// Its shape.
        shape: Vec<i64>,
        /// The export's.
        expected: &'static str,
    },
    /// An output holds NaN or an infinity (a broken export or a numerical fault on the device).
    #[error("{model}: output `{tensor}` is not finite (NaN or infinity)")]
    NotFinite {
        /// The model file.
        model: String,
        /// The output.
        tensor: &'static str,
    },
    /// The frame's pixels do not fill its size.
    #[error("the frame has {len} bytes, {width} x {height} RGB8 needs {expected}")]
    ImageSize {
        /// The bytes given.
        len: usize,
        /// The width.
        width: usize,
        /// The height.
        height: usize,
        /// The bytes needed.
        expected: usize,
    },
    /// A bug: a buffer that should exist does not.
    #[error("internal: no {0} buffer")]
    Internal(&'static str),
}

impl ModelError {
    fn run(model: &str, e: impl std::fmt::Display) -> ModelError {
        ModelError::Run {
            model: model.to_owned(),
            reason: e.to_string(),
        }
    }
}

/// The ONNX perception could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum OnnxError {
    /// The manifest.
    #[error(transparent)]
    Manifest(#[from] ManifestError),
    /// ONNX Runtime or a model file.
    #[error(transparent)]
    Runtime(#[from] RuntimeError),
    /// The tokenizer or the prompt.
    #[error(transparent)]
    Prompt(#[from] PromptError),
    /// The warm-up run failed.
    #[error("warm-up: {0}")]
    WarmUp(#[source] ModelError),
}

/// The time of one model on one frame: pre-processing, inference, post-processing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StageTimes {
    /// Resize, normalisation, prompt tensors.
    pub pre: Duration,
    /// ONNX Runtime.
    pub infer: Duration,
    /// Thresholds, upsampling, masks.
    pub post: Duration,
    /// Runs counted (0: the model did not run on the frame).
    pub runs: u32,
}

impl StageTimes {
    fn add(&mut self, pre: Duration, infer: Duration, post: Duration) {
        self.pre += pre;
        self.infer += infer;
        self.post += post;
        self.runs += 1;
    }

    /// Pre- plus post-processing.
    pub fn processing(&self) -> Duration {
        self.pre + self.post
    }
}

/// Each model's time on one frame.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameTimes {
    /// Depth Anything V2.
    pub depth: StageTimes,
    /// Grounding DINO.
    pub detector: StageTimes,
    /// The SAM 2 encoder.
    pub encoder: StageTimes,
    /// The SAM 2 decoder.
    pub decoder: StageTimes,
}

impl FrameTimes {
    /// The models with their names, in pipeline order.
    pub fn by_model(&self) -> [(&'static str, StageTimes); 4] {
        [
            ("depth", self.depth),
            ("detector", self.detector),
            ("sam2_encoder", self.encoder),
            ("sam2_decoder", self.decoder),
        ]
    }
}

/// How the frames after the first are segmented.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Strategy {
    /// As the thesis: Grounding DINO on every frame, SAM 2 from its box.
    EveryFrame,
    /// Grounding DINO on the first frames and whenever tracking is lost; once a spline exists,
    /// SAM 2 prompted from its projection into the view ([`track::projection_prompt`]).
    #[default]
    Tracked,
}

/// How a frame's mask was prompted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PromptedBy {
    /// Grounding DINO's box.
    Detector,
    /// The estimate's projection.
    Estimate,
    /// The estimate's projection lost the DLO; Grounding DINO's box then.
    DetectorAfterLoss,
}

/// What the ONNX perception made of one frame, beyond the mask.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameReport {
    /// Grounding DINO's detection, when it ran and found the prompt.
    pub detection: Option<Detection>,
    /// What prompted SAM 2 (`None`: nothing was found, no mask).
    pub prompted_by: Option<PromptedBy>,
    /// The times.
    pub times: FrameTimes,
}

/// The margin of the tracked prompt's box, px at 640 × 480 (scaled with the image width).
pub const TRACK_MARGIN_PX: f64 = 15.0;

/// The three models, loaded and checked.
pub struct OnnxPerception {
    depth: DepthModel,
    detector: Detector,
    segmenter: Segmenter,
    strategy: Strategy,
    last: Option<FrameReport>,
}

impl OnnxPerception {
    /// Loads the models of `manifest` for `prompt`, then warms each one up on a grey image of
    /// `warm_up` = (width, height) (the camera's size: later frames of that size reuse its
    /// buffers).
    pub fn load(
        manifest: &Manifest,
        prompt: &str,
        warm_up: (usize, usize),
    ) -> Result<OnnxPerception, OnnxError> {
        let library = runtime::library_for(&manifest.runtime)?;
        let env = runtime::environment(&library)?;
        let rt = &manifest.runtime;
        let open = |file: &Path| runtime::session(&env, rt, file);
        let depth = DepthModel::new(open(&manifest.depth.file)?, &manifest.depth.file)?;
        let d = &manifest.detector;
        let tokenizer = PromptTokenizer::read(&d.tokenizer)?;
        let detector = Detector::new(
            open(&d.file)?,
            &d.file,
            tokenizer,
            prompt,
            (d.input_size[0], d.input_size[1]),
            (d.box_threshold, d.text_threshold),
        )?;
        let s = &manifest.segmenter;
        let segmenter =
            Segmenter::new(open(&s.encoder)?, &s.encoder, open(&s.decoder)?, &s.decoder)?;
        let mut p = OnnxPerception {
            depth,
            detector,
            segmenter,
            strategy: Strategy::default(),
            last: None,
        };
        let (w, h) = warm_up;
        let grey = vec![128u8; w * h * 3];
        let mut times = FrameTimes::default();
        p.depth
            .run(&grey, w, h, &mut times.depth)
            .map_err(OnnxError::WarmUp)?;
        p.detector
            .run(&grey, w, h, &mut times.detector)
            .map_err(OnnxError::WarmUp)?;
        let whole = SegmentPrompt::from_box([0.0, 0.0, w as f32, h as f32]);
        p.segmenter
            .run(&grey, w, h, &whole, &mut times.encoder, &mut times.decoder)
            .map_err(OnnxError::WarmUp)?;
        Ok(p)
    }

    /// Segments later frames by `strategy` (default [`Strategy::Tracked`]).
    pub fn with_strategy(mut self, strategy: Strategy) -> Self {
        self.strategy = strategy;
        self
    }

    /// The strategy.
    pub fn strategy(&self) -> Strategy {
        self.strategy
    }

    /// The detector (its prompt and input size).
    pub fn detector(&self) -> &Detector {
        &self.detector
    }

    /// The depth model.
    pub fn depth_model(&self) -> &DepthModel {
        &self.depth
    }

    /// What the last [`Perception::perceive`] found and how long each model took.
    pub fn last_report(&self) -> Option<&FrameReport> {
        self.last.as_ref()
    }

    /// Perceives one RGB8 image: SAM 2's mask prompted by `tracked` when given (and the
    /// strategy tracks), else by the detector's box; the disparity when `with_depth`. A tracked
    /// mask that lost the DLO ([`track::holds`]) is redone from the detector. No detection: an
    /// empty mask.
    pub fn perceive_rgb(
        &mut self,
        rgb: &[u8],
        w: usize,
        h: usize,
        with_depth: bool,
        tracked: Option<&TrackedPrompt>,
    ) -> Result<Perceived, ModelError> {
        if rgb.len() != w * h * 3 {
            return Err(ModelError::ImageSize {
                len: rgb.len(),
                width: w,
                height: h,
                expected: w * h * 3,
            });
        }
        let mut times = FrameTimes::default();
        let disparity = if with_depth {
            Some(self.depth.run(rgb, w, h, &mut times.depth)?)
        } else {
            None
        };
        let tracked = tracked.filter(|_| self.strategy == Strategy::Tracked);
        let mut prompted_by = None;
        let mut mask = None;
        if let Some(t) = tracked {
            let m =
                self.segmenter
                    .run(rgb, w, h, &t.prompt, &mut times.encoder, &mut times.decoder)?;
            if track::holds(&m, t) {
                mask = Some(m);
                prompted_by = Some(PromptedBy::Estimate);
            }
        }
        let mut detection = None;
        if mask.is_none() {
            detection = self.detector.run(rgb, w, h, &mut times.detector)?;
            if let Some(d) = &detection {
                let prompt = SegmentPrompt::from_box(d.box_px);
                mask = Some(self.segmenter.run(
                    rgb,
                    w,
                    h,
                    &prompt,
                    &mut times.encoder,
                    &mut times.decoder,
                )?);
                prompted_by = Some(if tracked.is_some() {
                    PromptedBy::DetectorAfterLoss
                } else {
                    PromptedBy::Detector
                });
            }
        }
        let detected = mask.is_some();
        let mask = mask.unwrap_or_else(|| Grid::filled(w, h, false));
        self.last = Some(FrameReport {
            detection,
            prompted_by,
            times,
        });
        Ok(Perceived {
            mask,
            disparity,
            detected,
        })
    }
}

impl Perception for OnnxPerception {
    type Error = ModelError;

    fn name(&self) -> &'static str {
        "onnx"
    }

    fn stage_times(&self) -> Vec<(shm_schema::CyclePhase, Duration)> {
        use shm_schema::CyclePhase as P;
        let Some(report) = &self.last else {
            return Vec::new();
        };
        let t = &report.times;
        let mut out: Vec<(P, Duration)> = [
            (P::DepthInference, t.depth),
            (P::DetectorInference, t.detector),
            (P::EncoderInference, t.encoder),
            (P::DecoderInference, t.decoder),
        ]
        .into_iter()
        .filter(|(_, s)| s.runs > 0)
        .map(|(p, s)| (p, s.infer))
        .collect();
        let processing: Duration = t.by_model().iter().map(|(_, s)| s.processing()).sum();
        out.push((P::PrePostProcessing, processing));
        out
    }

    fn perceive(
        &mut self,
        frame: &FrameView<'_>,
        with_depth: bool,
    ) -> Result<Perceived, ModelError> {
        let (w, h) = (frame.header.width as usize, frame.header.height as usize);
        let prompt = match (self.strategy, frame.estimate) {
            (Strategy::Tracked, Some(spline)) => {
                let camera = dlo_ipc::convert::camera_from_wire(&frame.header.camera);
                let pose = dlo_ipc::convert::pose_from_wire(
                    &frame.header.world_from_camera,
                    "FrameHeader::world_from_camera",
                );
                match (camera, pose) {
                    (Ok(camera), Ok(pose)) => track::projection_prompt(
                        spline,
                        &camera,
                        &pose,
                        TRACK_MARGIN_PX * w as f64 / 640.0,
                    ),
                    // A header the estimate cannot be projected with: detect instead.
                    _ => None,
                }
            }
            _ => None,
        };
        self.perceive_rgb(frame.rgb, w, h, with_depth, prompt.as_ref())
    }
}
