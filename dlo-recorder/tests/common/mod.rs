//! Payloads with every field set to something recognisable, shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)] // not every test file uses every helper

use shm_schema::services::{
    ServiceSpec, CAMERA_FRAMES, CYCLE_EVENTS, DEPTH, MASKS, MOTION_COMMANDS, ROBOT_STATE,
    SIM_CAMERA_TRUTH, SIM_ROBOT_TRUTH, SPLINE_STATES,
};
use shm_schema::*;

/// A pose that differs per `i`, with a unit quaternion.
pub fn pose(i: u64) -> Pose7 {
    let a = i as f64 * 0.1;
    Pose7 {
        translation: [0.4 + a, -0.1 * a, 0.9 - a * a],
        rotation_xyzw: [a.sin() * 0.6, 0.0, a.sin() * 0.8, a.cos()],
    }
}

/// The hand camera.
pub fn camera(width: u32, height: u32) -> CameraIntrinsics {
    CameraIntrinsics {
        width,
        height,
        fx: 525.0,
        fy: 526.5,
        cx: 319.5,
        cy: 239.5,
        distortion: [0.1, -0.2, 0.001, 0.002, 0.03],
    }
}

/// Byte `i` of frame `frame_id`'s RGB image.
pub fn pixel(frame_id: u64, i: usize) -> u8 {
    (i.wrapping_mul(31) ^ (i >> 7) ^ (frame_id as usize * 77)) as u8
}

/// A camera frame header and its RGB pixels.
pub fn frame(frame_id: u64, stamp_ns: u64, width: u32, height: u32) -> (FrameHeader, Vec<u8>) {
    let header = FrameHeader::new(
        frame_id,
        stamp_ns,
        width,
        height,
        ImageEncoding::Rgb8,
        pose(frame_id),
        camera(width, height),
    );
    let len = header.payload_len().unwrap();
    (header, (0..len).map(|i| pixel(frame_id, i)).collect())
}

/// A mask or skeleton header and its 0/255 pixels.
pub fn mask(
    kind: MaskKind,
    frame_id: u64,
    stamp_ns: u64,
    source_stamp_ns: u64,
    width: u32,
    height: u32,
) -> (MaskHeader, Vec<u8>) {
    let header = MaskHeader::new(kind, frame_id, stamp_ns, source_stamp_ns, width, height);
    let pixels = (0..header.payload_len())
        .map(|i| {
            if (i as u64 + frame_id).is_multiple_of(5) {
                255
            } else {
                0
            }
        })
        .collect();
    (header, pixels)
}

/// A depth header and its values, including the awkward ones (−0, NaN with a payload, subnormal).
pub fn depth(frame_id: u64, stamp_ns: u64, width: u32, height: u32) -> (DepthHeader, Vec<f32>) {
    let header = DepthHeader::new(
        DepthKind::Disparity,
        frame_id,
        stamp_ns,
        stamp_ns - 1_000,
        width,
        height,
    );
    let mut values: Vec<f32> = (0..header.payload_len())
        .map(|i| i as f32 * 0.37 - 10.0)
        .collect();
    if values.len() >= 3 {
        values[0] = -0.0;
        values[1] = f32::from_bits(0x7fc0_1234);
        values[2] = f32::from_bits(1);
    }
    (header, values)
}

/// A refined spline state fitted to `frames`.
pub fn spline(frames: &[u64], stamp_ns: u64) -> SplineState {
    let control: Vec<[f64; 3]> = (0..20)
        .map(|i| [i as f64 * 0.01, (i as f64 * 0.3).sin() * 0.05, 0.02])
        .collect();
    let mut knots = vec![0.0; 4];
    knots.extend((1..=16).map(|i| i as f64 / 17.0));
    knots.extend([1.0; 4]);
    let mut state = SplineState::from_parts(&knots, &control).unwrap();
    state.status = SplineStatus::Refined.as_u32();
    state.episode = 3;
    state.cycle = frames.len().saturating_sub(2) as u32;
    state.stamp_ns = stamp_ns;
    state.set_frame_ids(frames).unwrap();
    state.answers_frame = frames.last().copied().unwrap_or_default();
    state.cost = 1.25e-3;
    state.iterations = 42;
    state.grasp = GraspState::new([0.1, 0.02, 0.02], 0.7, pose(5), pose(6));
    state
}

/// A move command stemming from `frame_id`.
pub fn command(seq: u64, stamp_ns: u64, frame_id: u64) -> MotionCommand {
    let mut c = MotionCommand::new(
        seq,
        stamp_ns,
        MotionKind::Move,
        pose(seq),
        stamp_ns + 2_000_000_000,
    );
    c.frame_id = frame_id;
    c
}

/// A cycle event with a reason.
pub fn event(phase: CyclePhase, start_ns: u64, end_ns: u64) -> CycleEvent {
    let mut e = CycleEvent::new(3, 1, phase, start_ns, end_ns, CycleOutcome::Ok);
    e.frame_id = 4;
    e.set_reason("all good, ünïcödé included").unwrap();
    e
}

/// Header bytes followed by the slice's bytes, as the recorder writes a slice message.
pub fn slice_message<H: Payload>(header: &H, slice: &[u8]) -> Vec<u8> {
    let mut bytes = header.as_bytes().to_vec();
    bytes.extend_from_slice(slice);
    bytes
}

/// `f32` values as little-endian bytes.
pub fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// One message of every service (camera images of `width` × `height`), with the publish stamp
/// the recorder would take: (service, publish time, bytes).
pub fn one_of_each(width: u32, height: u32) -> Vec<(ServiceSpec, u64, Vec<u8>)> {
    let (frame_header, pixels) = frame(7, 1_000_000, width, height);
    let (mask_header, mask_pixels) = mask(MaskKind::Mask, 7, 9_000_000, 1_000_000, width, height);
    let (skeleton_header, skeleton_pixels) =
        mask(MaskKind::Skeleton, 7, 9_500_000, 1_000_000, width, height);
    let (depth_header, values) = depth(7, 20_000_000, width, height);
    let state = spline(&[5, 6, 7], 40_000_000);
    let move_command = command(9, 41_000_000, 7);
    let robot = RobotState::new(42_000_000, 8, pose(8), true, false, 0);
    let cycle = event(CyclePhase::Cycle, 1_000_000, 60_000_000);
    let palm = SimTruth::new(TruthKind::Palm, 9, 43_000_000, pose(9), 0);
    let camera_truth = SimTruth::new(TruthKind::Camera, 7, 1_000_000, pose(7), 0);
    vec![
        (
            CAMERA_FRAMES,
            frame_header.stamp_ns,
            slice_message(&frame_header, &pixels),
        ),
        (
            MASKS,
            mask_header.stamp_ns,
            slice_message(&mask_header, &mask_pixels),
        ),
        (
            MASKS,
            skeleton_header.stamp_ns,
            slice_message(&skeleton_header, &skeleton_pixels),
        ),
        (
            DEPTH,
            depth_header.stamp_ns,
            slice_message(&depth_header, &f32_bytes(&values)),
        ),
        (SPLINE_STATES, state.stamp_ns, state.as_bytes().to_vec()),
        (
            MOTION_COMMANDS,
            move_command.stamp_ns,
            move_command.as_bytes().to_vec(),
        ),
        (ROBOT_STATE, robot.stamp_ns, robot.as_bytes().to_vec()),
        (CYCLE_EVENTS, cycle.start_ns, cycle.as_bytes().to_vec()),
        (SIM_ROBOT_TRUTH, palm.stamp_ns, palm.as_bytes().to_vec()),
        (
            SIM_CAMERA_TRUTH,
            camera_truth.stamp_ns,
            camera_truth.as_bytes().to_vec(),
        ),
    ]
}
