//! Payloads from another process through shared memory: `Payload::from_bytes`, the wire
//! enums' `TryFrom<u32>`, `dlo_ipc::convert`'s pose, camera, spline and mask conversions, and
//! the checks the rt-loop (`rt_loop::checks`) and the ros-adapter (`GoalLimits::check`, the
//! RViz conversion) apply to what they receive.
//!
//! Input: a selector byte (which payload, modulo 9), then the payload's bytes (zero-padded or
//! cut to its size; for frames, masks and depth the rest is the slice). Whatever the bytes,
//! nothing panics, every refusal names the field, and a spline that converts converts back to
//! the same knots and control points. The `check_*` functions are also what
//! [`crate::recording`] applies to the payloads of a recording.

use core::mem::size_of;

use dlo_core::pose::{CameraOptical, Palm, World};
use dlo_ipc::convert::{
    camera_from_wire, mask_from_bytes, pose_from_wire, spline_from_state, spline_to_state,
};
use ros_adapter::safety::GoalLimits;
use rt_loop::checks;
use shm_schema::{
    CycleEvent, CycleOutcome, CyclePhase, DepthHeader, DepthKind, FrameHeader, ImageEncoding,
    MaskHeader, MaskKind, MotionCommand, MotionKind, Payload, Pose7, RobotFault, RobotState,
    SimTruth, SplineState, SplineStatus, TruthKind,
};

use crate::assert_names;

/// A pose field: converts, or the error names the field.
fn pose<A: dlo_core::pose::Frame, B: dlo_core::pose::Frame>(p: &Pose7, field: &'static str) {
    if let Err(e) = pose_from_wire::<A, B>(p, field) {
        assert_names(&e, &[field]);
    }
}

/// A camera frame's header and pixels, as camera-capture or the ros-adapter publish them.
pub fn check_frame(h: &FrameHeader, pixels: &[u8]) {
    let _ = checks::check_frame(h);
    pose::<World, CameraOptical>(&h.world_from_camera, "FrameHeader::world_from_camera");
    if let Err(e) = camera_from_wire(&h.camera) {
        assert_names(&e, &["camera"]);
    }
    match (h.encoding(), h.payload_len()) {
        (Ok(encoding), Ok(len)) => {
            let exact = (h.width as usize)
                .checked_mul(h.height as usize)
                .and_then(|n| n.checked_mul(encoding.bytes_per_pixel()));
            assert_eq!(len, exact.unwrap_or(usize::MAX));
            if encoding == ImageEncoding::Mono8 && len == pixels.len() && len > 0 {
                mask_from_bytes(h.width as usize, h.height as usize, pixels)
                    .expect("a mono frame of the right length is a mask");
            }
        }
        (Err(e), _) | (_, Err(e)) => assert_names(&e, &["ImageEncoding"]),
    }
}

/// A mask's header and pixels, as the perception publishes them (the spline-optimiser's input).
pub fn check_mask(h: &MaskHeader, pixels: &[u8]) {
    if let Err(e) = h.kind() {
        assert_names(&e, &["MaskKind"]);
    }
    match mask_from_bytes(h.width as usize, h.height as usize, pixels) {
        Ok(mask) => {
            assert_eq!(h.payload_len(), pixels.len());
            assert_eq!(
                (mask.width(), mask.height()),
                (h.width as usize, h.height as usize)
            );
        }
        Err(e) => assert_names(&e, &["mask"]),
    }
}

/// The relative depth's header and values.
pub fn check_depth(h: &DepthHeader, values: &[f32]) {
    if let Err(e) = h.kind() {
        assert_names(&e, &["DepthKind"]);
    }
    let _ = h.payload_len() == values.len();
}

/// A spline state, as the spline-optimiser publishes it (the rt-loop's and the ros-adapter's
/// input).
pub fn check_spline(s: &SplineState) {
    if let Err(e) = s.status() {
        assert_names(&e, &["SplineStatus"]);
    }
    match spline_from_state(s) {
        Ok(spline) => {
            let back = spline_to_state(&spline).expect("a converted spline fits the payload");
            assert_eq!(back.knots(), s.knots(), "the knots changed on the way back");
            assert_eq!(back.control_points(), s.control_points());
        }
        Err(e) => assert_names(&e, &["SplineState"]),
    }
    if checks::check_spline_state(s, 1).is_ok() {
        let hover = &s.grasp.hover_world_from_palm;
        for gamma in [0.0, 0.35, 1.0] {
            if let Ok(step) = checks::plan_step(&s.grasp.world_from_palm, hover, gamma) {
                assert!(step.is_finite(), "a planned step is finite");
                let _ = checks::check_workspace(&step, &[-1.0; 3], &[1.0; 3]);
            }
        }
    }
    let stamp = rosrust::Time::default();
    let _ = ros_adapter::convert::spline_markers(s, "map", stamp);
    let _ = ros_adapter::convert::grasp_pose(s, "map", stamp);
    pose::<World, Palm>(&s.grasp.world_from_palm, "GraspState::world_from_palm");
}

/// A motion command, as the rt-loop sends it (the robot's input), through the ros-adapter's
/// own goal checks.
pub fn check_command(c: &MotionCommand) {
    if let Err(e) = c.kind() {
        assert_names(&e, &["MotionKind"]);
    }
    let limits = GoalLimits {
        workspace_min: [-0.05, -0.65, 0.25],
        workspace_max: [1.15, 0.65, 1.4],
        max_step_m: 0.5,
    };
    for palm in [[0.5, 0.0, 0.8], [f64::NAN; 3]] {
        if let Err(refusal) = limits.check(c, palm) {
            assert!(!refusal.to_string().is_empty());
            let _ = refusal.fault();
        }
    }
}

/// A robot state (the rt-loop's input).
pub fn check_robot(r: &RobotState) {
    let _ = checks::check_robot_schema(r);
    for kind in MotionKind::ALL {
        if let Err(rejection) = checks::check_robot_answer(r, r.last_done_seq, *kind) {
            assert!(!rejection.reason.is_empty());
        }
    }
    if let Err(e) = r.fault() {
        assert_names(&e, &["RobotFault"]);
    }
    pose::<World, Palm>(&r.world_from_palm, "RobotState::world_from_palm");
    let _ = checks::plan_step(&r.world_from_palm, &Pose7::IDENTITY, 0.5);
}

/// A cycle event (the profile's input).
pub fn check_cycle(e: &CycleEvent) {
    let reason = e.reason();
    assert!(reason.len() <= shm_schema::REASON_CAPACITY);
    assert!(e.reason.starts_with(reason.as_bytes()));
    if let Ok(phase) = e.phase() {
        assert!(!dlo_recorder::profile::phase_stage(phase).is_empty());
    }
    let _ = (e.outcome(), e.duration_ns());
}

/// The simulator's truth.
pub fn check_truth(t: &SimTruth) {
    if let Err(e) = t.kind() {
        assert_names(&e, &["TruthKind"]);
    }
}

/// Every wire enum's value `v`: known values convert back to `v`, unknown ones name the enum.
fn check_enums(v: u32) {
    macro_rules! wire {
        ($($t:ty),+) => {$(
            match <$t>::try_from(v) {
                Ok(k) => assert_eq!(u32::from(k), v),
                Err(e) => assert_names(&e, &[stringify!($t)]),
            }
        )+};
    }
    wire!(
        ImageEncoding,
        MaskKind,
        DepthKind,
        TruthKind,
        SplineStatus,
        MotionKind,
        CyclePhase,
        CycleOutcome,
        RobotFault
    );
}

/// `T` from the first `size_of::<T>()` bytes of `bytes` (zero-padded), and the rest.
fn payload<T: Payload>(bytes: &[u8]) -> (T, &[u8]) {
    let n = size_of::<T>();
    let mut buf = vec![0u8; n];
    let head = bytes.len().min(n);
    buf[..head].copy_from_slice(&bytes[..head]);
    assert!(T::from_bytes(&buf[..n.saturating_sub(1)]).is_err() || n == 0);
    let value = T::from_bytes(&buf).expect("the payload's size");
    assert_eq!(
        value.as_bytes(),
        &buf[..],
        "from_bytes and as_bytes disagree"
    );
    (value, &bytes[head..])
}

/// One input.
pub fn run(data: &[u8]) {
    let Some((&selector, bytes)) = data.split_first() else {
        return;
    };
    match selector % 9 {
        0 => {
            let (h, rest) = payload::<FrameHeader>(bytes);
            check_frame(&h, rest);
        }
        1 => {
            let (h, rest) = payload::<MaskHeader>(bytes);
            check_mask(&h, rest);
        }
        2 => {
            let (h, rest) = payload::<DepthHeader>(bytes);
            let values: Vec<f32> = rest
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect();
            check_depth(&h, &values);
        }
        3 => check_spline(&payload::<SplineState>(bytes).0),
        4 => check_command(&payload::<MotionCommand>(bytes).0),
        5 => check_robot(&payload::<RobotState>(bytes).0),
        6 => check_cycle(&payload::<CycleEvent>(bytes).0),
        7 => check_truth(&payload::<SimTruth>(bytes).0),
        _ => {
            for word in bytes.chunks(4) {
                let mut b = [0u8; 4];
                b[..word.len()].copy_from_slice(word);
                check_enums(u32::from_le_bytes(b));
            }
        }
    }
}
