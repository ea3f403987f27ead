//! The model manifest: which ONNX files the perception loads, how, and with which thresholds.
//!
//! ```toml
//! [depth]       # Depth Anything V2, exported as fabio-sim/Depth-Anything-ONNX does: image -> depth
//! file = "depth_anything_v2_vits.onnx"
//! [detector]    # Grounding DINO, exported as X-AnyLabeling's export_grounding_dino_onnx.py does
//! file = "groundingdino_swint_ogc.onnx"
//! tokenizer = "tokenizer.json"   # bert-base-uncased in the `tokenizers` format
//! box_threshold = 0.35
//! text_threshold = 0.25
//! [segmenter]   # SAM 2 / 2.1, exported as samexporter does: encoder + decoder
//! encoder = "sam2.1_hiera_tiny.encoder.onnx"
//! decoder = "sam2.1_hiera_tiny.decoder.onnx"
//! [runtime]
//! execution_providers = ["cpu"]  # e.g. ["tensorrt", "cuda", "cpu"]
//! intra_threads = 2
//! ```
//!
//! Paths are relative to the manifest's folder. Unknown keys are errors. The optional keys and
//! their defaults are on each field.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The manifest could not be read.
#[derive(Debug, thiserror::Error)]
pub enum ManifestError {
    /// The file could not be read.
    #[error("{path}: cannot read the model manifest: {reason}")]
    Read {
        /// The manifest.
        path: PathBuf,
        /// The OS's reason.
        reason: String,
    },
    /// It is not a manifest (TOML syntax, an unknown key, a missing key, a wrong type).
    #[error("{path}: {reason}")]
    Parse {
        /// The manifest.
        path: PathBuf,
        /// What toml says, with the line.
        reason: String,
    },
    /// A value is out of its range.
    #[error("{path}: {field} = {value}: {reason}")]
    Value {
        /// The manifest.
        path: PathBuf,
        /// The key (`detector.box_threshold`).
        field: &'static str,
        /// The value as written.
        value: String,
        /// The range.
        reason: &'static str,
    },
}

/// An execution provider of ONNX Runtime, in the manifest's spelling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Provider {
    /// The CPU (always compiled in).
    Cpu,
    /// NVIDIA CUDA (needs an ONNX Runtime built with it, e.g. the `onnxruntime-gpu` wheel).
    Cuda,
    /// NVIDIA TensorRT (likewise; falls back per node to CUDA only if `cuda` is listed too).
    Tensorrt,
}

impl Provider {
    /// The manifest's name.
    pub fn name(self) -> &'static str {
        match self {
            Provider::Cpu => "cpu",
            Provider::Cuda => "cuda",
            Provider::Tensorrt => "tensorrt",
        }
    }
}

/// `[depth]`: Depth Anything V2.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthSection {
    /// The ONNX file.
    pub file: PathBuf,
}

/// `[detector]`: Grounding DINO.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectorSection {
    /// The ONNX file.
    pub file: PathBuf,
    /// The WordPiece tokenizer (`tokenizer.json` of bert-base-uncased).
    pub tokenizer: PathBuf,
    /// A query is a detection when its best token score exceeds this.
    pub box_threshold: f32,
    /// A token belongs to a detection's phrase when its score exceeds this.
    pub text_threshold: f32,
    /// The size the image is resized to, `[width, height]`, for an export with dynamic image
    /// dimensions (default `[1200, 800]`, the export script's own); a static export's size wins.
    #[serde(default = "default_detector_size")]
    pub input_size: [usize; 2],
}

fn default_detector_size() -> [usize; 2] {
    [1200, 800]
}

/// `[segmenter]`: SAM 2 / 2.1.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmenterSection {
    /// The image encoder.
    pub encoder: PathBuf,
    /// The prompt decoder.
    pub decoder: PathBuf,
}

/// `[runtime]`.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeSection {
    /// Execution providers in priority order. Each one listed must register; none is dropped
    /// silently.
    pub execution_providers: Vec<Provider>,
    /// Threads of each model's intra-op pool (fixed, so that results are reproducible).
    pub intra_threads: usize,
    /// The ONNX Runtime library (`libonnxruntime.so`); default: `ORT_DYLIB_PATH`, else the
    /// project's `.cache/onnxruntime/libonnxruntime.so` (tools/setup-onnx.sh).
    #[serde(default)]
    pub library: Option<PathBuf>,
}

/// The whole manifest, paths resolved against its folder.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Depth Anything V2.
    pub depth: DepthSection,
    /// Grounding DINO.
    pub detector: DetectorSection,
    /// SAM 2.
    pub segmenter: SegmenterSection,
    /// ONNX Runtime.
    pub runtime: RuntimeSection,
    /// The manifest file itself (not a key).
    #[serde(skip)]
    pub path: PathBuf,
}

impl Manifest {
    /// Reads `path`, checks the values and resolves the model paths against its folder.
    pub fn read(path: &Path) -> Result<Manifest, ManifestError> {
        let text = std::fs::read_to_string(path).map_err(|e| ManifestError::Read {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        Manifest::parse(&text, path)
    }

    /// Parses `text` as the manifest at `path` (for the errors and the relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<Manifest, ManifestError> {
        let mut m: Manifest = toml::from_str(text).map_err(|e| ManifestError::Parse {
            path: path.to_owned(),
            reason: e.to_string().trim_end().replace('\n', " "),
        })?;
        let value = |field, value: String, reason| ManifestError::Value {
            path: path.to_owned(),
            field,
            value,
            reason,
        };
        for (field, t) in [
            ("detector.box_threshold", m.detector.box_threshold),
            ("detector.text_threshold", m.detector.text_threshold),
        ] {
            if !(0.0..1.0).contains(&t) {
                return Err(value(field, t.to_string(), "a score threshold in [0, 1)"));
            }
        }
        if m.detector.input_size.iter().any(|&s| s == 0 || s > 4096) {
            return Err(value(
                "detector.input_size",
                format!("{:?}", m.detector.input_size),
                "[width, height], each 1 to 4096",
            ));
        }
        if m.runtime.intra_threads == 0 {
            return Err(value("runtime.intra_threads", "0".into(), "at least 1"));
        }
        if m.runtime.execution_providers.is_empty() {
            return Err(value(
                "runtime.execution_providers",
                "[]".into(),
                "at least one provider, e.g. [\"cpu\"]",
            ));
        }
        let dir = path.parent().unwrap_or(Path::new("."));
        let resolve = |p: &mut PathBuf| {
            if p.is_relative() {
                *p = dir.join(&*p);
            }
        };
        resolve(&mut m.depth.file);
        resolve(&mut m.detector.file);
        resolve(&mut m.detector.tokenizer);
        resolve(&mut m.segmenter.encoder);
        resolve(&mut m.segmenter.decoder);
        if let Some(lib) = &mut m.runtime.library {
            resolve(lib);
        }
        m.path = path.to_owned();
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ISSUE_EXAMPLE: &str = r#"
[depth]       # Depth Anything V2
file = "depth_anything_v2_vits.onnx"
[detector]
file = "groundingdino_swint_ogc.onnx"
tokenizer = "tokenizer.json"
box_threshold = 0.35
text_threshold = 0.25
[segmenter]
encoder = "sam2.1_hiera_tiny.encoder.onnx"
decoder = "sam2.1_hiera_tiny.decoder.onnx"
[runtime]
execution_providers = ["tensorrt", "cuda", "cpu"]
intra_threads = 2
"#;

    #[test]
    fn the_documented_manifest_reads_with_paths_beside_it() {
        let m = Manifest::parse(ISSUE_EXAMPLE, Path::new("/models/models.toml")).unwrap();
        assert_eq!(
            m.depth.file,
            Path::new("/models/depth_anything_v2_vits.onnx")
        );
        assert_eq!(m.detector.tokenizer, Path::new("/models/tokenizer.json"));
        assert_eq!(
            m.segmenter.decoder,
            Path::new("/models/sam2.1_hiera_tiny.decoder.onnx")
        );
        assert_eq!(
            m.runtime.execution_providers,
            [Provider::Tensorrt, Provider::Cuda, Provider::Cpu]
        );
        assert_eq!(m.detector.input_size, [1200, 800]);
        assert_eq!(m.runtime.library, None);
    }

    #[test]
    fn an_unknown_key_names_itself_and_the_file() {
        let text = ISSUE_EXAMPLE.replace("box_threshold", "box_treshold");
        let e = Manifest::parse(&text, Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("m.toml: "), "{e}");
        assert!(e.contains("box_treshold"), "{e}");
    }

    #[test]
    fn an_unknown_provider_and_a_bad_threshold_are_errors() {
        let text = ISSUE_EXAMPLE.replace("\"cuda\"", "\"cudaa\"");
        let e = Manifest::parse(&text, Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cudaa"), "{e}");
        let text = ISSUE_EXAMPLE.replace("0.35", "1.5");
        let e = Manifest::parse(&text, Path::new("m.toml"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "m.toml: detector.box_threshold = 1.5: a score threshold in [0, 1)"
        );
    }
}
