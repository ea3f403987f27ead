//! `dlograsp synth OUT [--seed N] [--dlo cable|tube] [--depth-kind disparity|depth]`.

use std::path::Path;

use anyhow::bail;
use dlo_core::init::DepthKind;
use hsr_sim::{write_synthetic_capture, DloSpec, NoiseSpec, SynthOptions};

/// Parses the options and writes the capture.
pub fn run(out: &Path, seed: u64, dlo: &str, depth_kind: &str, noisy: bool) -> anyhow::Result<()> {
    let dlo = match dlo {
        "cable" => DloSpec::cable(),
        "tube" => DloSpec::tube(),
        other => bail!("--dlo {other}: expected `cable` or `tube`"),
    };
    let depth_kind = match depth_kind {
        "disparity" => DepthKind::Disparity,
        "depth" => DepthKind::Depth,
        other => bail!("--depth-kind {other}: expected `disparity` or `depth`"),
    };
    let summary = write_synthetic_capture(
        out,
        &SynthOptions {
            seed,
            dlo,
            depth_kind,
            noise: noisy.then(NoiseSpec::moderate),
            ..SynthOptions::default()
        },
    )?;
    println!(
        "wrote {} ({} frames, DLO pixels per frame {:?}, reference {:.3} m)",
        out.display(),
        summary.frames,
        summary.mask_pixels,
        summary.reference_length_m
    );
    Ok(())
}
