//! The seed corpus (`fuzz/corpus/<target>/seed-*`), made with the project's own writers so that
//! the seeds are what the programs write: `cargo test --no-default-features --test replay --
//! --ignored write_seeds` in `fuzz/` writes them again.

use dlo_capture::{write_npy_f32, SplineFile};
use dlo_core::bspline::BSpline;
use dlo_core::grid::Grid;
use dlo_core::pose::Pose;
use dlo_recorder::RecordingWriter;
use nalgebra::{Point3, UnitQuaternion, Vector3};
use shm_schema::services::{
    CAMERA_FRAMES, CYCLE_EVENTS, DEPTH, MASKS, MOTION_COMMANDS, ROBOT_STATE, SIM_CAMERA_TRUTH,
    SPLINE_STATES,
};
use shm_schema::{
    CameraIntrinsics, CycleEvent, CycleOutcome, CyclePhase, DepthHeader, DepthKind, FrameHeader,
    ImageEncoding, MaskHeader, MaskKind, MotionCommand, MotionKind, Payload, Pose7, RobotState,
    SimTruth, TruthKind,
};

use crate::capture_images::{write_folder, HEIGHT, WIDTH};

/// The manifest of docs/models.md.
const MANIFEST: &str = r#"[depth]
file = "depth_anything_v2_vits.onnx"
[detector]
file = "groundingdino_swint_ogc.onnx"
tokenizer = "tokenizer.json"
box_threshold = 0.35
text_threshold = 0.25
input_size = [1200, 800]
[segmenter]
encoder = "sam2.1_hiera_tiny.encoder.onnx"
decoder = "sam2.1_hiera_tiny.decoder.onnx"
[runtime]
execution_providers = ["tensorrt", "cuda", "cpu"]
intra_threads = 2
library = "lib/libonnxruntime.so"
"#;

/// The golden run's graph file.
const GRAPH: &str = include_str!("../../tests/golden/run/graph.toml");

fn spline() -> BSpline {
    BSpline::clamped_uniform(
        (0..7)
            .map(|i| Point3::new(0.3 + i as f64 * 0.05, (i as f64).sin() * 0.04, 0.46))
            .collect(),
    )
    .expect("a valid spline")
}

fn pose7() -> Pose7 {
    let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
    let pose: Pose<dlo_core::pose::World, dlo_core::pose::Palm> =
        Pose::from_parts(Vector3::new(0.5, 0.05, 0.8), q);
    dlo_ipc::convert::pose_to_wire(&pose)
}

fn camera() -> CameraIntrinsics {
    CameraIntrinsics {
        width: 4,
        height: 3,
        fx: 5.0,
        fy: 5.0,
        cx: 1.5,
        cy: 1.0,
        distortion: [0.01, 0.0, 0.0, 0.0, 0.0],
    }
}

fn with(selector: u8, bytes: &[u8]) -> Vec<u8> {
    let mut v = vec![selector];
    v.extend_from_slice(bytes);
    v
}

fn spline_state() -> shm_schema::SplineState {
    let mut s = dlo_ipc::convert::spline_to_state(&spline()).expect("fits");
    s.grasp = shm_schema::GraspState::new([0.4, 0.0, 0.46], 0.3, pose7(), pose7());
    s.set_frame_ids(&[0, 1]).expect("fits");
    s
}

/// Every target's seeds: (target, file name, bytes).
pub fn all() -> Vec<(&'static str, String, Vec<u8>)> {
    let mut seeds = Vec::new();
    let dir = crate::scratch("seeds");
    write_folder(&dir);
    let read = |rel: &str| std::fs::read(dir.join(rel)).expect("the seed folder's file");

    let mut capture = read("camera.json");
    capture.push(0);
    capture.extend(read("frames.json"));
    seeds.push(("capture_json", "seed-folder".into(), capture));

    seeds.push((
        "capture_images",
        "seed-mask".into(),
        with(0, &read("mask/000.png")),
    ));
    seeds.push((
        "capture_images",
        "seed-rgb".into(),
        with(1, &read("rgb/000.png")),
    ));
    seeds.push((
        "capture_images",
        "seed-depth".into(),
        with(2, &read("depth/000.npy")),
    ));
    let small = dir.join("small.npy");
    write_npy_f32(&small, &Grid::filled(WIDTH / 2, HEIGHT, 0.5)).expect("npy");
    seeds.push((
        "capture_images",
        "seed-depth-shape".into(),
        with(2, &std::fs::read(&small).expect("npy")),
    ));

    let path = dir.join("spline.json");
    let grasp = dlo_core::grasp::Grasp {
        u: 0.5,
        position: Point3::new(0.4, 0.0, 0.46),
        yaw_rad: 0.3,
        world_from_palm: Pose::from_parts(
            Vector3::new(0.4, 0.0, 0.55),
            UnitQuaternion::from_euler_angles(3.1, 0.0, 0.3),
        ),
    };
    let diagnostics = serde_json::json!({"cycles": 4, "cost": 1.25e-3});
    SplineFile::new(&spline(), Some(&grasp), diagnostics)
        .write(&path)
        .expect("spline");
    seeds.push(("spline_json", "seed-grasp".into(), read("spline.json")));
    SplineFile::new(&spline(), None, serde_json::Value::Null)
        .write(&path)
        .expect("spline");
    seeds.push(("spline_json", "seed-plain".into(), read("spline.json")));

    seeds.push((
        "graph_toml",
        "seed-golden".into(),
        GRAPH.as_bytes().to_vec(),
    ));
    let ros = GRAPH
        .replace("[camera]\nsource = \"sim\"", "[camera]\nsource = \"ros\"")
        .replace(
            "[robot]\nsource = \"sim\"",
            "[robot]\nsource = \"ros-sim\"\ncamera_hz = 10.0",
        )
        + "\n[ros]\nmax_tf_age_ms = 200\ntf_wait_ms = 500\nmax_step_m = 0.3\n";
    seeds.push(("graph_toml", "seed-ros".into(), ros.into_bytes()));
    let onnx = GRAPH.replace(
        "[perception]\nbackend = \"emulated\"",
        "[perception]\nbackend = \"onnx\"\nmodels = \"models/models.toml\"\nprompt = \"black cable\"\nstrategy = \"every_frame\"",
    );
    seeds.push(("graph_toml", "seed-onnx".into(), onnx.into_bytes()));

    seeds.push((
        "model_manifest",
        "seed-docs".into(),
        MANIFEST.as_bytes().to_vec(),
    ));

    // shm payloads, as the processes publish them.
    let frame = FrameHeader::new(3, 100, 4, 3, ImageEncoding::Mono8, pose7(), camera());
    let pixels = [0u8, 255, 0, 1, 0, 0, 9, 0, 0, 0, 0, 255];
    seeds.push((
        "shm_payload",
        "seed-frame".into(),
        with(0, &[frame.as_bytes(), &pixels].concat()),
    ));
    let mask = MaskHeader::new(MaskKind::Mask, 3, 110, 100, 4, 3);
    seeds.push((
        "shm_payload",
        "seed-mask".into(),
        with(1, &[mask.as_bytes(), &pixels].concat()),
    ));
    let depth = DepthHeader::new(DepthKind::Disparity, 0, 120, 100, 2, 1);
    let values: Vec<u8> = [0.5f32, 2.0].iter().flat_map(|v| v.to_le_bytes()).collect();
    seeds.push((
        "shm_payload",
        "seed-depth".into(),
        with(2, &[depth.as_bytes(), &values].concat()),
    ));
    let state = spline_state();
    seeds.push((
        "shm_payload",
        "seed-spline".into(),
        with(3, state.as_bytes()),
    ));
    let command = MotionCommand::new(2, 200, MotionKind::Grasp, pose7(), 9_000);
    seeds.push((
        "shm_payload",
        "seed-command".into(),
        with(4, command.as_bytes()),
    ));
    let robot = RobotState::new(210, 2, pose7(), false, true, 0);
    seeds.push((
        "shm_payload",
        "seed-robot".into(),
        with(5, robot.as_bytes()),
    ));
    let mut event = CycleEvent::new(
        1,
        2,
        CyclePhase::SafeStop,
        300,
        400,
        CycleOutcome::StalePose,
    );
    event.set_reason_truncated("the robot's pose is 31 ms old (limit 20 ms) — stopped");
    seeds.push((
        "shm_payload",
        "seed-cycle".into(),
        with(6, event.as_bytes()),
    ));
    let truth = SimTruth::new(TruthKind::Camera, 3, 100, pose7(), 0);
    seeds.push((
        "shm_payload",
        "seed-truth".into(),
        with(7, truth.as_bytes()),
    ));
    let words: Vec<u8> = (0..24u32).flat_map(|v| v.to_le_bytes()).collect();
    seeds.push(("shm_payload", "seed-enums".into(), with(8, &words)));

    // A short recording of every kind of message, as the recorder writes it.
    let path = dir.join("run.mcap");
    let mut w = RecordingWriter::create(&path).expect("recording");
    let frame_rgb = FrameHeader::new(0, 100, 2, 1, ImageEncoding::Rgb8, pose7(), camera());
    let rgb = [10u8, 20, 30, 40, 50, 60];
    w.write(
        &CAMERA_FRAMES,
        101,
        100,
        &[frame_rgb.as_bytes(), &rgb].concat(),
    )
    .expect("w");
    let mask = MaskHeader::new(MaskKind::Mask, 0, 150, 100, 2, 1);
    w.write(
        &MASKS,
        151,
        150,
        &[mask.as_bytes(), &[255u8, 0][..]].concat(),
    )
    .expect("w");
    let depth = DepthHeader::new(DepthKind::Disparity, 0, 160, 100, 2, 1);
    w.write(&DEPTH, 161, 160, &[depth.as_bytes(), &values].concat())
        .expect("w");
    let mut state = spline_state();
    state.stamp_ns = 200;
    w.write(&SPLINE_STATES, 201, 200, state.as_bytes())
        .expect("w");
    let event = CycleEvent::new(1, 0, CyclePhase::Optimise, 160, 200, CycleOutcome::Ok);
    w.write(&CYCLE_EVENTS, 202, 160, event.as_bytes())
        .expect("w");
    w.write(&MOTION_COMMANDS, 203, 200, command.as_bytes())
        .expect("w");
    w.write(&ROBOT_STATE, 211, 210, robot.as_bytes())
        .expect("w");
    w.write(&SIM_CAMERA_TRUTH, 212, 100, truth.as_bytes())
        .expect("w");
    w.finish().expect("recording");
    let bytes = read("run.mcap");
    seeds.push((
        "recording",
        "seed-cut".into(),
        bytes[..bytes.len() * 2 / 3].to_vec(),
    ));
    seeds.push(("recording", "seed-run".into(), bytes));
    let _ = std::fs::remove_dir_all(&dir);
    seeds
}
