//! The ONNX models' manifest (`models.toml`, docs/models.md), parsed by
//! `perception_worker::onnx::Manifest::parse`.
//!
//! Input: the file's bytes. A manifest that parses names every model by an absolute path (the
//! relative ones resolved beside it); a refused one starts with the file's path.

use std::path::Path;

use perception_worker::onnx::Manifest;

/// Where the harness says the manifest is.
const PATH: &str = "/models/models.toml";

/// One input.
pub fn run(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match Manifest::parse(text, Path::new(PATH)) {
        Ok(m) => {
            for p in [
                &m.depth.file,
                &m.detector.file,
                &m.detector.tokenizer,
                &m.segmenter.encoder,
                &m.segmenter.decoder,
            ] {
                assert!(p.is_absolute(), "{} is not resolved", p.display());
            }
            assert!(!m.runtime.execution_providers.is_empty());
            assert!(m.runtime.intra_threads >= 1);
        }
        Err(e) => {
            let message = e.to_string();
            assert!(
                message.starts_with(PATH),
                "`{message}` does not name {PATH}"
            );
        }
    }
}
