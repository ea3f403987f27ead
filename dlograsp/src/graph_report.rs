//! The report of a recorded run of the process graph (`OUT/report.md` and overlays), made from
//! the recording alone: per view the camera image with the estimate the rt-loop acted on (red,
//! projected with the pose the robot reported) and the ground truth (green, projected with the
//! true camera pose); per cycle the estimate against the truth; the grasp outcome; the latency
//! profile of every stage.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use dlo_capture::write_atomic;
use dlo_core::bspline::BSpline;
use dlo_core::camera::Camera;
use dlo_core::metrics::Metrics;
use dlo_core::pose::{CameraOptical, Pose, World};
use dlo_graph::GraphConfig;
use dlo_ipc::convert::{camera_from_wire, pose_from_wire, spline_from_state};
use dlo_recorder::Recording;
use hsr_sim::episode::{best_match, references};
use hsr_sim::gripper::GraspOutcome;
use hsr_sim::layout::{Scene, SceneSpec};
use image::{Rgb, RgbImage};
use shm_schema::services::{
    CAMERA_FRAMES, CYCLE_EVENTS, SIM_CAMERA_TRUTH, SIM_ROBOT_TRUTH, SPLINE_STATES,
};
use shm_schema::{CycleEvent, CyclePhase, FrameHeader, SimTruth, SplineState, TruthKind};

use crate::report::{disc, png_bytes};

const ESTIMATE: Rgb<u8> = Rgb([255, 50, 40]);
const TRUTH: Rgb<u8> = Rgb([40, 230, 80]);

/// What the report found.
#[derive(Debug, Clone)]
pub struct GraphReport {
    /// `report.md`.
    pub markdown: PathBuf,
    /// How the episode ended, one line.
    pub outcome: String,
    /// The final estimate against the truth.
    pub metrics: Option<Metrics>,
    /// The overlays written.
    pub overlays: Vec<PathBuf>,
}

fn draw(
    img: &mut RgbImage,
    camera: &Camera,
    camera_from_world: &Pose<CameraOptical, World>,
    spline: &BSpline,
    color: Rgb<u8>,
) {
    let r = if img.width() >= 400 { 1 } else { 0 };
    for u in spline.resample_by_arc_length(0.002) {
        let p = camera_from_world.transform_point(&spline.point(u));
        if let Some(uv) = camera.project(&p) {
            disc(img, uv.x, uv.y, r, color);
        }
    }
}

/// Writes the report of the run in `run_dir` (its graph.toml and recording) into `run_dir`.
pub fn write(run_dir: &Path) -> anyhow::Result<GraphReport> {
    let config = GraphConfig::load(&run_dir.join("graph.toml"))?;
    let recording_path = config
        .record
        .as_ref()
        .map(|r| r.path.clone())
        .context("the run was not recorded")?;
    let recording = Recording::open(&recording_path)?;
    let sim = config
        .sim("the report")
        .map_err(anyhow::Error::msg)?
        .clone();
    let scene = Scene::generate(SceneSpec::parse_id(&sim.scene).map_err(anyhow::Error::msg)?);
    let references = references(&scene);

    let states: Vec<SplineState> = recording
        .messages_on(SPLINE_STATES.name)
        .map(|m| m.decode())
        .collect::<Result<_, _>>()?;
    let camera_truths: Vec<SimTruth> = recording
        .messages_on(SIM_CAMERA_TRUTH.name)
        .map(|m| m.decode())
        .collect::<Result<_, _>>()?;
    let robot_truths: Vec<SimTruth> = recording
        .messages_on(SIM_ROBOT_TRUTH.name)
        .map(|m| m.decode())
        .collect::<Result<_, _>>()?;
    let events: Vec<CycleEvent> = recording
        .messages_on(CYCLE_EVENTS.name)
        .map(|m| m.decode())
        .collect::<Result<_, _>>()?;

    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Run of the process graph: {} with `{}`\n",
        sim.scene, config.method.config
    );
    let _ = writeln!(
        md,
        "Perception `{}`, robot `{}`, recording `{}`{}.\n",
        sim.perception,
        sim.robot,
        recording_path.display(),
        recording
            .damage
            .as_ref()
            .map_or(String::new(), |d| format!(" (read up to its damage: {d})"))
    );

    // Outcome.
    let grasp = robot_truths
        .iter()
        .find(|t| t.kind() == Ok(TruthKind::Grasp));
    let stop = events
        .iter()
        .find(|e| e.phase() == Ok(CyclePhase::SafeStop));
    let outcome = match (grasp, stop) {
        (_, Some(e)) => format!(
            "safe stop in cycle {} ({:?}): {}",
            e.cycle,
            e.outcome(),
            e.reason()
        ),
        (Some(g), None) => format!(
            "grasp executed: {}",
            GraspOutcome::code_name(g.grasp_code).unwrap_or("unknown verdict")
        ),
        (None, None) => "the episode did not end (no grasp, no safe stop recorded)".to_string(),
    };
    let _ = writeln!(md, "**Outcome:** {outcome}\n");

    // Per cycle.
    let splines: Vec<BSpline> = states
        .iter()
        .filter_map(|s| spline_from_state(s).ok())
        .collect();
    let _ = writeln!(md, "## The estimate per cycle against the truth\n");
    let _ = writeln!(md, "| cycle | frames | iterations | median error | coverage | length ratio | grasp error (x, y, z) |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    let mut last_metrics = None;
    for (state, spline) in states.iter().zip(&splines) {
        let g = state.grasp.position;
        let m = best_match(
            spline,
            &references,
            Some(nalgebra::Point3::new(g[0], g[1], g[2])),
        )
        .map(|(m, _)| m);
        if let Some(m) = &m {
            let ge = m.grasp.as_ref().map_or("—".to_string(), |e| {
                format!(
                    "{:.1}, {:.1}, {:.1} mm",
                    e.vector.x * 1e3,
                    e.vector.y * 1e3,
                    e.vector.z * 1e3
                )
            });
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.2} mm | {:.1} % | {:.3} | {ge} |",
                state.cycle,
                state.frame_ids().len(),
                state.iterations,
                m.error.median * 1e3,
                m.coverage * 100.0,
                m.length_ratio
            );
        }
        last_metrics = m;
    }

    // Overlays.
    let mut overlays = Vec::new();
    for m in recording.messages_on(CAMERA_FRAMES.name) {
        let (header, pixels) = m.decode_slice::<FrameHeader>()?;
        let camera = camera_from_wire(&header.camera)?;
        let (w, h) = (header.width, header.height);
        let Some(mut img) = RgbImage::from_raw(w, h, pixels.to_vec()) else {
            continue;
        };
        let id = header.frame_id;
        // The estimate the rt-loop had after this view (the initial spline for views 0 and 1).
        let k = states
            .iter()
            .position(|s| !s.frame_ids().is_empty() && s.answers_frame >= id)
            .unwrap_or(0);
        if let Some(t) = SimTruth::for_frame(&camera_truths, &header) {
            let true_camera: Pose<World, CameraOptical> =
                pose_from_wire(&t.pose, "SimTruth::pose")?;
            for r in &references {
                draw(&mut img, &camera, &true_camera.inverse(), r, TRUTH);
            }
        }
        if let Some(spline) = splines.get(k) {
            let reported: Pose<World, CameraOptical> =
                pose_from_wire(&header.world_from_camera, "FrameHeader::world_from_camera")?;
            draw(&mut img, &camera, &reported.inverse(), spline, ESTIMATE);
        }
        let path = run_dir.join(format!("view-{id}.png"));
        write_atomic(&path, &png_bytes(&img)?)?;
        overlays.push(path);
    }
    let _ = writeln!(md, "\n## Views\n\nGreen: the truth (true camera pose); red: the estimate after the view, as the method sees it (reported pose).\n");
    for p in &overlays {
        if let Some(name) = p.file_name() {
            let _ = writeln!(md, "![{0}]({0})", name.to_string_lossy());
        }
    }

    // Latency.
    let profile = crate::profile::run(&recording_path, Some(run_dir))?;
    let _ = writeln!(md, "\n## Latency per stage (from the recording's stamps)\n");
    md.push_str(&profile.profile.markdown_table());
    let _ = writeln!(md, "\n![latency](latency.png)");
    let markdown = run_dir.join("report.md");
    write_atomic(&markdown, md.as_bytes())?;
    Ok(GraphReport {
        markdown,
        outcome,
        metrics: last_metrics,
        overlays,
    })
}
