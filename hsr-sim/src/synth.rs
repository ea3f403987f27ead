//! Synthetic capture folders with ground truth: a DLO on the table seen along a look-and-move
//! approach (frames 0 and 1 as in thesis 4.1.1, then one control-law step per cycle towards the
//! hover pose above the DLO's true midpoint), exact masks, and frame 0's relative disparity
//! `d = a/Z + b` with an unknown affine (a, b) drawn from the seed, as Depth Anything V2's relative
//! models give it.
//!
//! This is an open-loop approach (the views move towards the true midpoint); the closed loop, in
//! which each view follows the current estimate, is the episode runner's job.

use std::path::Path;

use dlo_capture::{CaptureError, CaptureWriter, FrameRecord, SplineFile};
use dlo_core::bspline::BSpline;
use dlo_core::camera::Camera;
use dlo_core::fit::{fit_smoothing, FitParams};
use dlo_core::init::DepthKind;
use dlo_core::pipeline::{Frame, RelativeDepth};
use nalgebra::Point3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::perception::{disturb_mask, disturb_pose, NoiseSpec};
use crate::render::Renderer;
use crate::rig::{approach, hand_camera, hover_palm, Rig};
use crate::scene::{generate_dlo, Dlo, DloSpec, Table};

/// What to synthesise.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SynthOptions {
    /// Scene seed (layout and depth affine).
    pub seed: u64,
    /// The DLO.
    pub dlo: DloSpec,
    /// Look-and-move cycles after the two initialisation views.
    pub cycles: usize,
    /// Control-law step γ.
    pub gamma: f64,
    /// What frame 0's relative map holds.
    pub depth_kind: DepthKind,
    /// Perception and pose errors (None: exact masks and poses).
    pub noise: Option<NoiseSpec>,
}

impl Default for SynthOptions {
    fn default() -> Self {
        Self {
            seed: 1,
            dlo: DloSpec::cable(),
            cycles: 4,
            gamma: 0.25,
            depth_kind: DepthKind::Disparity,
            noise: None,
        }
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthSummary {
    /// Number of frames.
    pub frames: usize,
    /// DLO pixels per frame.
    pub mask_pixels: Vec<usize>,
    /// Reference length (m).
    pub reference_length_m: f64,
    /// The ground-truth spline.
    pub reference: BSpline,
}

/// Control points of the ground-truth spline (1.3 cm apart on 0.8 m: exact to well under 0.1 mm).
const REFERENCE_CONTROL_POINTS: usize = 60;

/// The ground truth of a DLO as a spline.
pub fn reference_spline(dlo: &Dlo) -> Result<BSpline, dlo_core::fit::FitError> {
    fit_smoothing(
        &dlo.centreline,
        &FitParams {
            n_control_points: REFERENCE_CONTROL_POINTS,
            smoothing: 0.0,
        },
    )
    .map(|f| f.spline)
}

/// Why a synthetic capture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SynthError {
    /// Writing failed.
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// The ground truth could not be fitted (a simulator defect).
    #[error("ground truth fit: {0}")]
    Fit(#[from] dlo_core::fit::FitError),
}

/// A synthetic episode in memory: what the robot reports (masks, poses, frame 0's relative map)
/// and the ground truth.
#[derive(Debug, Clone)]
pub struct Synthetic {
    /// The raw hand camera.
    pub camera: Camera,
    /// The reported frames (disturbed when the options ask for noise).
    pub frames: Vec<Frame>,
    /// Frame 0's relative map.
    pub depth: RelativeDepth,
    /// The ground-truth spline.
    pub reference: BSpline,
    /// The DLO.
    pub dlo: Dlo,
    /// The true affine of the relative map, (a, b).
    pub affine: (f64, f64),
}

/// Synthesises an episode in memory (see the module docs).
pub fn synthesize(options: &SynthOptions) -> Result<Synthetic, dlo_core::fit::FitError> {
    let table = Table::default();
    let dlo = generate_dlo(&options.dlo, &table, options.seed);
    let reference = reference_spline(&dlo)?;
    let camera = hand_camera();
    let rig = Rig::default();
    let centre = Point3::new(table.centre.x, table.centre.y, table.height_m);
    let palm0 = rig.initial_palm(centre);
    let palm1 = rig.second_palm(centre);
    let target = hover_palm(&reference.point(reference.arc_length_midpoint()), 0.083);
    let mut palms = vec![palm0, palm1];
    palms.extend(approach(&palm1, &target, options.gamma, options.cycles));

    let renderer = Renderer::new(&camera);
    let views: Vec<_> = palms
        .iter()
        .map(|palm| {
            let pose = rig.camera(palm);
            (pose, renderer.render(&pose, &dlo, &table))
        })
        .collect();

    // Frame 0's relative map: an unknown affine of inverse depth (or of depth).
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0x5EED_DEF7);
    let a: f64 = rng.random_range(0.5..3.0);
    let b: f64 = rng.random_range(0.0..0.5);
    let values = views[0].1.depth.map(|&z| {
        let z = f64::from(z);
        let value = match options.depth_kind {
            DepthKind::Disparity if z.is_finite() && z > 0.0 => a / z + b,
            DepthKind::Disparity => b,
            DepthKind::Depth if z.is_finite() => (z - b) / a,
            DepthKind::Depth => 100.0,
        };
        value as f32
    });

    // What perception and odometry report: the exact masks and poses, or disturbed ones (the
    // first pose is the reference of the odometry and stays exact).
    let mut pose_rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0x0D0_3E7A);
    let frames = views
        .into_iter()
        .enumerate()
        .map(|(i, (pose, view))| match &options.noise {
            None => Frame {
                mask: view.mask,
                world_from_camera: pose,
            },
            Some(spec) => Frame {
                mask: disturb_mask(&view.mask, spec, options.seed.wrapping_mul(1000) + i as u64),
                world_from_camera: if i == 0 {
                    pose
                } else {
                    disturb_pose(&pose, spec, &mut pose_rng)
                },
            },
        })
        .collect();
    Ok(Synthetic {
        camera,
        frames,
        depth: RelativeDepth {
            frame: 0,
            kind: options.depth_kind,
            values,
        },
        reference,
        dlo,
        affine: (a, b),
    })
}

/// Writes a synthetic capture folder to `dir` (docs/formats.md) and `dir/reference.json`.
pub fn write_synthetic_capture(
    dir: &Path,
    options: &SynthOptions,
) -> Result<SynthSummary, SynthError> {
    let syn = synthesize(options)?;
    let records: Vec<FrameRecord<'_>> = syn
        .frames
        .iter()
        .map(|f| FrameRecord {
            mask: &f.mask,
            rgb: None,
            world_from_camera: f.world_from_camera,
        })
        .collect();
    std::fs::create_dir_all(dir).map_err(|e| CaptureError::Io {
        path: dir.to_path_buf(),
        error: e,
    })?;
    CaptureWriter::new(dir).write(
        &syn.camera,
        &records,
        Some((0, &syn.depth.values, options.depth_kind)),
        Some("white bent string."),
    )?;
    let (a, b) = syn.affine;
    SplineFile::new(
        &syn.reference,
        None,
        serde_json::json!({
            "source": "hsr-sim ground truth",
            "seed": options.seed,
            "depth_affine": {"a": a, "b": b, "kind": format!("{:?}", options.depth_kind)},
            "length_m": syn.dlo.length_m(),
            "diameter_m": syn.dlo.diameter_m,
            "noise": options.noise.map(|n| format!("{n:?}")),
        }),
    )
    .write(&dir.join("reference.json"))?;
    Ok(SynthSummary {
        frames: syn.frames.len(),
        mask_pixels: syn.frames.iter().map(|f| f.mask.count()).collect(),
        reference_length_m: syn.reference.arc_length(),
        reference: syn.reference,
    })
}
