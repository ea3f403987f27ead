//! `dlograsp simulate OUT --dlo .. --texture .. --layout .. --seed ..`: one closed-loop episode,
//! exported as a capture folder with its ground truth (replay it with `reconstruct` and
//! `evaluate OUT/spline.json OUT/reference.json`).

use std::path::Path;

use anyhow::Context;
use dlo_capture::SplineFile;
use dlo_core::config::Config;
use dlo_core::pipeline::Reconstructor;
use hsr_sim::{
    write_episode, DloKind, EpisodeEnd, EpisodeSettings, Layout, Perception, RobotSpec, Scene,
    SceneSpec, Simulator, Texture,
};

use dlo_core::clock::MonotonicClock;

/// The scene and how to run it.
#[derive(Debug, Clone)]
pub struct SimulateArgs {
    /// DLO name.
    pub dlo: String,
    /// Texture name.
    pub texture: String,
    /// Layout name.
    pub layout: String,
    /// Scene seed.
    pub seed: u64,
    /// Method configuration.
    pub config: Config,
    /// Perception errors.
    pub perception: Perception,
    /// Robot errors.
    pub robot: RobotSpec,
}

/// Runs the episode, writes `out` (capture folder, `reference.json`, `episode.json`, and the
/// live run's `spline.json`), returns a one-line summary.
pub fn run(out: &Path, args: &SimulateArgs) -> anyhow::Result<String> {
    let spec = SceneSpec {
        kind: DloKind::parse(&args.dlo)
            .with_context(|| format!("--dlo {}: expected cable, tube or double-tube", args.dlo))?,
        texture: Texture::parse(&args.texture).with_context(|| {
            format!(
                "--texture {}: expected black, wood or tablecloth",
                args.texture
            )
        })?,
        layout: Layout::parse(&args.layout).with_context(|| {
            format!(
                "--layout {}: expected arc, s-curve, wave, coil, spiral or crossing",
                args.layout
            )
        })?,
        seed: args.seed,
    };
    let sim = Simulator::default();
    let method = Reconstructor::new(sim.camera().clone(), args.config.clone());
    let scene = Scene::generate(spec);
    let settings = EpisodeSettings {
        perception: args.perception,
        robot: args.robot,
        keep_images: true,
        ..EpisodeSettings::default()
    };
    let episode = sim.run_episode(&scene, &method, &settings, &MonotonicClock::new());
    write_episode(out, &scene, &episode)?;
    // the views' estimate and the grasp executed on it: what `reconstruct` of the capture gives
    // (a felt surface's correction is in episode.json's `contact`)
    if let Some(spline) = episode.views_spline() {
        SplineFile::new(
            spline,
            episode.grasp.as_ref(),
            serde_json::json!({"source": "dlograsp simulate (live run), the views' estimate", "config": args.config.name}),
        )
        .write(&out.join("spline.json"))?;
    }
    let what = match &episode.end {
        EpisodeEnd::Grasped(o) => format!(
            "grasp {} (fingertips {:.1} mm above the table)",
            o.failure.map_or("succeeded", |f| f.name()),
            o.tip_height_m * 1e3
        ),
        EpisodeEnd::Stopped { stage, reason } => format!("stopped safely at {stage}: {reason}"),
    };
    let err = episode.metrics.as_ref().map_or(String::new(), |m| {
        format!(
            ", median error {:.1} mm, coverage {:.0} %",
            m.error.median * 1e3,
            m.coverage * 100.0
        )
    });
    Ok(format!(
        "{} with `{}`: {what}{err}; wrote {}",
        spec.id(),
        args.config.name,
        out.display()
    ))
}
