//! `dlograsp perceive`: runs the ONNX perception (Grounding DINO → SAM 2 on every frame, Depth
//! Anything V2 on frame 0) over a capture folder's RGB images and writes what it finds into the
//! folder, so that `reconstruct` runs on it.

use std::path::Path;
use std::time::Duration;

use anyhow::{bail, Context};
use dlo_capture::{load_capture, write_perception};
use dlo_core::grid::Mask;
use dlo_core::init::DepthKind;
use hsr_sim::layout::DloKind;
use perception_worker::onnx::{FrameTimes, Manifest, OnnxPerception};

/// Where the prompt came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PromptSource {
    /// `--prompt`.
    Flag,
    /// The capture's `prompt`.
    Capture,
    /// The thesis' prompt for `--dlo`.
    Thesis,
}

/// The prompt: `--prompt`, else the capture's `prompt`, else the thesis' prompt of `--dlo`
/// (section 5.3: "white bent string." for the cable, "transparent intravenous line . medical
/// plastic hose ." for the tubes).
pub fn choose_prompt(
    flag: Option<&str>,
    capture: Option<&str>,
    dlo: Option<&str>,
) -> anyhow::Result<(String, PromptSource)> {
    if let Some(p) = flag {
        return Ok((p.to_owned(), PromptSource::Flag));
    }
    if let Some(p) = capture {
        return Ok((p.to_owned(), PromptSource::Capture));
    }
    let names: Vec<&str> = DloKind::ALL.iter().map(|k| k.name()).collect();
    match dlo {
        Some(d) => {
            let kind = DloKind::ALL
                .into_iter()
                .find(|k| k.name().eq_ignore_ascii_case(d))
                .with_context(|| format!("--dlo {d}: expected one of {}", names.join(", ")))?;
            Ok((kind.prompt().to_owned(), PromptSource::Thesis))
        }
        None => bail!(
            "no prompt: the capture has no `prompt`; give --prompt TEXT, or --dlo ({}) for the thesis' prompt",
            names.join(", ")
        ),
    }
}

/// What `perceive` did.
#[derive(Debug, Clone)]
pub struct PerceiveSummary {
    /// The prompt used.
    pub prompt: String,
    /// Where it came from.
    pub source: PromptSource,
    /// Per frame: the detection score (None: not found) and the mask's pixels.
    pub frames: Vec<(Option<f32>, usize)>,
    /// Per frame: the models' times.
    pub times: Vec<FrameTimes>,
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

impl PerceiveSummary {
    /// One line per frame and one for the times.
    pub fn lines(&self) -> Vec<String> {
        let mut out = vec![format!("prompt {:?} ({:?})", self.prompt, self.source)];
        for (i, (score, px)) in self.frames.iter().enumerate() {
            out.push(match score {
                Some(s) => format!("frame {i}: detected (score {s:.3}), mask {px} px"),
                None => {
                    format!("frame {i}: prompt not found, empty mask (reconstruct skips the view)")
                }
            });
        }
        for (name, _) in FrameTimes::default().by_model() {
            let runs: Vec<_> = self
                .times
                .iter()
                .flat_map(|t| t.by_model())
                .filter(|(n, s)| *n == name && s.runs > 0)
                .map(|(_, s)| s)
                .collect();
            if runs.is_empty() {
                continue;
            }
            let n = runs.len() as f64;
            let mean = |f: fn(&perception_worker::onnx::StageTimes) -> Duration| {
                runs.iter().map(|s| ms(f(s))).sum::<f64>() / n
            };
            out.push(format!(
                "{name}: {} run(s), mean pre {:.2} ms, inference {:.2} ms, post {:.2} ms",
                runs.len(),
                mean(|s| s.pre),
                mean(|s| s.infer),
                mean(|s| s.post),
            ));
        }
        out
    }
}

/// Perceives every frame of `capture` with the models of `models` and writes the masks and
/// frame 0's disparity into the folder. A folder that already has masks or depth is refused
/// unless `overwrite` (nothing recorded is replaced silently).
pub fn run(
    capture: &Path,
    models: &Path,
    prompt: Option<&str>,
    dlo: Option<&str>,
    overwrite: bool,
) -> anyhow::Result<PerceiveSummary> {
    let cap = load_capture(capture)?;
    if !overwrite {
        let frames_json = capture.join("frames.json");
        if let Some(i) = cap.frames.iter().position(|f| f.mask.is_some()) {
            bail!(
                "{}: frames[{i}] already has a mask; pass --overwrite to replace the masks and depth",
                frames_json.display()
            );
        }
        if cap.depth.is_some() {
            bail!(
                "{}: the capture already has a depth; pass --overwrite to replace the masks and depth",
                frames_json.display()
            );
        }
    }
    let (prompt, source) = choose_prompt(prompt, cap.prompt.as_deref(), dlo)?;
    let manifest = Manifest::read(models)?;
    let (w, h) = (cap.camera.width(), cap.camera.height());
    let mut backend = OnnxPerception::load(&manifest, &prompt, (w, h))?;
    let mut masks: Vec<Mask> = Vec::with_capacity(cap.frames.len());
    let mut depth = None;
    let mut summary = PerceiveSummary {
        prompt,
        source,
        frames: Vec::new(),
        times: Vec::new(),
    };
    for i in 0..cap.frames.len() {
        let rgb = cap.load_rgb(i)?;
        let out = backend
            .perceive_rgb(&rgb, w, h, i == 0, None)
            .with_context(|| format!("frame {i}"))?;
        let report = backend.last_report().cloned();
        summary.frames.push((
            report
                .as_ref()
                .and_then(|r| r.detection.as_ref())
                .map(|d| d.score),
            out.mask.count(),
        ));
        summary
            .times
            .push(report.map(|r| r.times).unwrap_or_default());
        if let Some(d) = out.disparity {
            depth = Some(d);
        }
        masks.push(out.mask);
    }
    write_perception(
        capture,
        &masks,
        depth.as_ref().map(|d| (0, d, DepthKind::Disparity)),
    )?;
    Ok(summary)
}
