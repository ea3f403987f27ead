//! Real iceoryx2 round trips inside one test process, over both the inter-process
//! (`ipc::Service`) and the in-process (`local::Service`) transport. Each test uses its own
//! iceoryx2 file prefix (pid + test name), so tests run in parallel without colliding; the
//! services disappear when their nodes drop, and [`Cleanup`] removes the prefix's small global
//! management segment that iceoryx2 keeps in `/dev/shm`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside `#[test]` functions

use iceoryx2::config::Config;
use iceoryx2::node::Node;
use iceoryx2::prelude::*;
use iceoryx2::service::Service as ServiceTrait;
use shm_schema::services::{self, CAMERA_FRAMES, DEPTH, MASKS, MOTION_COMMANDS, SPLINE_STATES};
use shm_schema::*;

/// Removes what iceoryx2 leaves in `/dev/shm` for a prefix once all nodes are gone. Bind it
/// before the nodes so that it drops after them.
struct Cleanup(String);

impl Drop for Cleanup {
    fn drop(&mut self) {
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for entry in entries.flatten() {
                if entry.file_name().to_string_lossy().starts_with(&self.0) {
                    let _ = std::fs::remove_file(entry.path());
                }
            }
        }
    }
}

/// Two nodes on the same isolated prefix: one for the producer, one for the consumer, as two
/// processes would have.
fn nodes<S: ServiceTrait>(tag: &str) -> (Cleanup, Node<S>, Node<S>) {
    let prefix = format!("dlot_{}_{tag}_", std::process::id());
    let mut config = Config::default();
    config.global.prefix = FileName::new(prefix.as_bytes()).unwrap();
    let a = NodeBuilder::new().config(&config).create::<S>().unwrap();
    let b = NodeBuilder::new().config(&config).create::<S>().unwrap();
    (Cleanup(prefix), a, b)
}

fn pixel(i: usize) -> u8 {
    (i.wrapping_mul(31) ^ (i >> 7)) as u8
}

fn frame_header() -> FrameHeader {
    let camera = CameraIntrinsics {
        width: 640,
        height: 480,
        fx: 525.0,
        fy: 526.5,
        cx: 319.5,
        cy: 239.5,
        distortion: [0.1, -0.2, 0.001, 0.002, 0.03],
    };
    let pose = Pose7 {
        translation: [0.4, -0.1, 0.9],
        rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
    };
    FrameHeader::new(42, 123_456_789, 640, 480, ImageEncoding::Rgb8, pose, camera)
}

fn frame_round_trip<S: ServiceTrait>(tag: &str) {
    let (_cleanup, producer, consumer) = nodes::<S>(tag);
    let created = services::create_camera_frames(&producer).unwrap();
    let opened = services::open_camera_frames(&consumer).unwrap();
    let publisher = created
        .publisher_builder()
        .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
        .create()
        .unwrap();
    let subscriber = opened.subscriber_builder().create().unwrap();

    let header = frame_header();
    let len = header.payload_len().unwrap();
    assert_eq!(len, 640 * 480 * 3);
    let mut sample = publisher.loan_slice_uninit(len).unwrap();
    *sample.user_header_mut() = header;
    // The producer writes every byte straight into the loaned shared memory.
    let sample = sample.write_from_fn(pixel);
    sample.send().unwrap();

    let received = subscriber.receive().unwrap().expect("one frame");
    assert_eq!(*received.user_header(), header);
    assert_eq!(received.user_header().encoding(), Ok(ImageEncoding::Rgb8));
    let payload = received.payload();
    assert_eq!(payload.len(), len);
    assert!(payload.iter().enumerate().all(|(i, b)| *b == pixel(i)));
    assert!(subscriber.receive().unwrap().is_none());
}

#[test]
fn frame_round_trip_ipc() {
    frame_round_trip::<ipc::Service>("frame_ipc");
}

#[test]
fn frame_round_trip_local() {
    frame_round_trip::<local::Service>("frame_local");
}

#[test]
fn mask_depth_and_spline_round_trip() {
    let (_cleanup, producer, consumer) = nodes::<ipc::Service>("mds");

    let masks_tx = services::open_or_create_masks(&producer).unwrap();
    let masks_rx = services::open_or_create_masks(&consumer).unwrap();
    let publisher = masks_tx
        .publisher_builder()
        .initial_max_slice_len(MASKS.max_slice_len)
        .create()
        .unwrap();
    let subscriber = masks_rx.subscriber_builder().create().unwrap();
    let header = MaskHeader::new(MaskKind::Skeleton, 42, 2_000, 1_000, 8, 4);
    let mut sample = publisher.loan_slice_uninit(header.payload_len()).unwrap();
    *sample.user_header_mut() = header;
    sample
        .write_from_fn(|i| if i % 3 == 0 { 255 } else { 0 })
        .send()
        .unwrap();
    let received = subscriber.receive().unwrap().unwrap();
    assert_eq!(*received.user_header(), header);
    assert_eq!(received.user_header().kind(), Ok(MaskKind::Skeleton));
    assert_eq!(received.payload().len(), 32);
    assert_eq!(&received.payload()[..4], &[255, 0, 0, 255]);

    let depth_tx = services::create_depth(&producer).unwrap();
    let depth_rx = services::open_depth(&consumer).unwrap();
    let publisher = depth_tx
        .publisher_builder()
        .initial_max_slice_len(DEPTH.max_slice_len)
        .create()
        .unwrap();
    let subscriber = depth_rx.subscriber_builder().create().unwrap();
    let header = DepthHeader::new(DepthKind::Disparity, 0, 5, 4, 3, 2);
    let mut sample = publisher.loan_slice_uninit(header.payload_len()).unwrap();
    *sample.user_header_mut() = header;
    sample.write_from_fn(|i| i as f32 * 0.5).send().unwrap();
    let received = subscriber.receive().unwrap().unwrap();
    assert_eq!(received.user_header().kind(), Ok(DepthKind::Disparity));
    assert_eq!(received.payload(), &[0.0, 0.5, 1.0, 1.5, 2.0, 2.5]);

    let states_tx = services::create_spline_states(&producer).unwrap();
    let states_rx = services::open_spline_states(&consumer).unwrap();
    let publisher = states_tx.publisher_builder().create().unwrap();
    let subscriber = states_rx.subscriber_builder().create().unwrap();
    let control: Vec<[f64; 3]> = (0..6).map(|i| [i as f64 * 0.1, 0.2, 0.0]).collect();
    let knots = [0.0, 0.0, 0.0, 0.0, 0.3, 0.6, 1.0, 1.0, 1.0, 1.0];
    let mut state = SplineState::from_parts(&knots, &control).unwrap();
    state.episode = 3;
    state.cycle = 2;
    state.set_frame_ids(&[10, 11, 12]).unwrap();
    state.grasp = GraspState::new([0.25, 0.2, 0.0], 0.3, Pose7::IDENTITY, Pose7::IDENTITY);
    publisher
        .loan_uninit()
        .unwrap()
        .write_payload(state)
        .send()
        .unwrap();
    let received = subscriber.receive().unwrap().unwrap();
    assert_eq!(*received.payload(), state);
    assert_eq!(received.payload().control_points(), &control[..]);
    assert_eq!(received.payload().frame_ids(), &[10, 11, 12]);
}

#[test]
fn every_service_can_be_created_with_its_qos() {
    let (_cleanup, node, _) = nodes::<local::Service>("all");
    let _a = services::create_camera_frames(&node).unwrap();
    let _b = services::create_masks(&node).unwrap();
    let _c = services::create_depth(&node).unwrap();
    let _d = services::create_spline_states(&node).unwrap();
    let _e = services::create_motion_commands(&node).unwrap();
    let _f = services::create_robot_state(&node).unwrap();
    let _g = services::create_cycle_events(&node).unwrap();
    // A second creation of the same service is refused, not silently shared.
    let err = services::create_robot_state(&node).unwrap_err();
    assert!(
        matches!(
            err,
            SchemaError::Service {
                action: "create",
                service: "dlograsp/robot/state",
                ..
            }
        ),
        "{err:?}"
    );
}

#[test]
fn other_schema_version_is_refused() {
    let (_cleanup, producer, consumer) = nodes::<ipc::Service>("version");
    let _created =
        services::create_fixed::<SplineState, _>(&producer, &SPLINE_STATES, SCHEMA_VERSION)
            .unwrap();
    let err = services::open_fixed::<SplineState, _>(&consumer, &SPLINE_STATES, SCHEMA_VERSION + 1)
        .unwrap_err();
    match &err {
        SchemaError::IncompatibleSchema {
            service,
            expected_version,
            detail,
        } => {
            assert_eq!(*service, SPLINE_STATES.name);
            assert_eq!(*expected_version, SCHEMA_VERSION + 1);
            assert!(detail.contains("schema_version"), "{detail}");
        }
        other => panic!("expected IncompatibleSchema, got {other:?}"),
    }
    let message = err.to_string();
    assert!(message.contains("rebuild both processes"), "{message}");
    assert!(message.contains(SPLINE_STATES.name), "{message}");

    // The same version opens.
    services::open_spline_states(&consumer).unwrap();
}

#[test]
fn other_payload_type_is_refused() {
    let (_cleanup, producer, consumer) = nodes::<ipc::Service>("type");
    // A writer that puts cycle events on the motion-command service.
    let _created =
        services::create_fixed::<CycleEvent, _>(&producer, &MOTION_COMMANDS, SCHEMA_VERSION)
            .unwrap();
    let err = services::open_motion_commands(&consumer).unwrap_err();
    match &err {
        SchemaError::IncompatibleSchema { detail, .. } => {
            assert!(detail.contains("MotionCommand"), "{detail}")
        }
        other => panic!("expected IncompatibleSchema, got {other:?}"),
    }
}

#[test]
fn other_user_header_is_refused() {
    let (_cleanup, producer, consumer) = nodes::<ipc::Service>("header");
    let _created =
        services::create_slice::<u8, MaskHeader, _>(&producer, &CAMERA_FRAMES, SCHEMA_VERSION)
            .unwrap();
    let err = services::open_camera_frames(&consumer).unwrap_err();
    assert!(
        matches!(err, SchemaError::IncompatibleSchema { .. }),
        "{err:?}"
    );
}

#[test]
fn missing_service_is_reported_as_not_found() {
    let (_cleanup, node, _) = nodes::<ipc::Service>("missing");
    let err = services::open_robot_state(&node).unwrap_err();
    assert_eq!(
        err,
        SchemaError::NotFound {
            service: "dlograsp/robot/state"
        }
    );
}
