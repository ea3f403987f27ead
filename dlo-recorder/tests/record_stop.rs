//! `record` over real iceoryx2 shared memory (`ipc::Service`): a publisher thread sends frames,
//! masks, depth, spline states, motion commands and the rest while `record` runs in its own
//! thread; a stop request ends it; the file holds every message byte for byte.
//!
//! [`dlo_ipc::stop::request`] is process-wide, so this file is a test binary of its own with a
//! single test.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside `#[test]` functions

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use common::*;
use dlo_ipc::{graph, monotonic_ns, GraphNode};
use dlo_recorder::Recording;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::ZeroCopySend;
use iceoryx2::service::ipc;
use shm_schema::services::{self, ServiceSpec, ALL, CAMERA_FRAMES, DEPTH, MASKS};
use shm_schema::*;

/// What was published: the service, the publish stamp and the message's bytes as recorded.
type Sent = Vec<(ServiceSpec, u64, Vec<u8>)>;

/// Waits until the recording holds `n` messages. The recorder flushes every message, so the
/// file is the acknowledgement: the publisher never gets ahead of the camera's 2-frame buffer.
fn wait_for_messages(path: &Path, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(recording) = Recording::open(path) {
            if recording.messages.len() >= n {
                return;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the recorder did not record message {n} within 60 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

fn send_fixed<P: Payload + core::fmt::Debug + ZeroCopySend>(
    publisher: &Publisher<ipc::Service, P, ()>,
    value: P,
) {
    publisher
        .loan_uninit()
        .unwrap()
        .write_payload(value)
        .send()
        .unwrap();
}

/// Publishes on every service, each message acknowledged through the file before the next.
fn publish(prefix: &str, path: &Path) -> Sent {
    let graph = GraphNode::new(prefix, "test-publisher").unwrap();
    let node = &graph.node;
    let frames = services::open_camera_frames(node)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
        .create()
        .unwrap();
    let masks = services::open_masks(node)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(MASKS.max_slice_len)
        .create()
        .unwrap();
    let depth_out = services::open_depth(node)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(DEPTH.max_slice_len)
        .create()
        .unwrap();
    let states = services::open_spline_states(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let commands = services::open_motion_commands(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let robot = services::open_robot_state(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let events = services::open_cycle_events(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let robot_truth = services::open_sim_robot_truth(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let camera_truth = services::open_sim_camera_truth(node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();

    let mut sent: Sent = Vec::new();
    let acknowledge = |sent: &Sent| wait_for_messages(path, sent.len());
    for id in 1..=5u64 {
        // The frame is written straight into the loaned shared memory.
        let (header, expected) = frame(id, monotonic_ns(), 640, 480);
        let mut sample = frames.loan_slice_uninit(expected.len()).unwrap();
        *sample.user_header_mut() = header;
        sample.write_from_fn(|i| pixel(id, i)).send().unwrap();
        sent.push((
            CAMERA_FRAMES,
            header.stamp_ns,
            slice_message(&header, &expected),
        ));
        acknowledge(&sent);

        let (header, pixels) = mask(
            MaskKind::Mask,
            id,
            monotonic_ns(),
            header.stamp_ns,
            640,
            480,
        );
        let mut sample = masks.loan_slice_uninit(pixels.len()).unwrap();
        *sample.user_header_mut() = header;
        sample.write_from_fn(|i| pixels[i]).send().unwrap();
        sent.push((MASKS, header.stamp_ns, slice_message(&header, &pixels)));
        acknowledge(&sent);

        if id >= 3 {
            let frames_so_far: Vec<u64> = (1..=id).collect();
            let state = spline(&frames_so_far, monotonic_ns());
            send_fixed(&states, state);
            sent.push((
                services::SPLINE_STATES,
                state.stamp_ns,
                state.as_bytes().to_vec(),
            ));
            acknowledge(&sent);

            let c = command(id, monotonic_ns(), id);
            send_fixed(&commands, c);
            sent.push((services::MOTION_COMMANDS, c.stamp_ns, c.as_bytes().to_vec()));
            acknowledge(&sent);
        }
    }
    let (header, values) = depth(1, monotonic_ns(), 640, 480);
    let mut sample = depth_out.loan_slice_uninit(values.len()).unwrap();
    *sample.user_header_mut() = header;
    sample.write_from_fn(|i| values[i]).send().unwrap();
    sent.push((
        DEPTH,
        header.stamp_ns,
        slice_message(&header, &f32_bytes(&values)),
    ));
    acknowledge(&sent);

    let state = RobotState::new(monotonic_ns(), 5, pose(5), false, false, 0);
    send_fixed(&robot, state);
    sent.push((
        services::ROBOT_STATE,
        state.stamp_ns,
        state.as_bytes().to_vec(),
    ));
    let start = monotonic_ns();
    let e = event(CyclePhase::Cycle, start, start + 1_000);
    send_fixed(&events, e);
    sent.push((services::CYCLE_EVENTS, e.start_ns, e.as_bytes().to_vec()));
    let palm = SimTruth::new(TruthKind::Palm, 5, monotonic_ns(), pose(5), 0);
    send_fixed(&robot_truth, palm);
    sent.push((
        services::SIM_ROBOT_TRUTH,
        palm.stamp_ns,
        palm.as_bytes().to_vec(),
    ));
    let cam = SimTruth::new(TruthKind::Camera, 5, monotonic_ns(), pose(2), 0);
    send_fixed(&camera_truth, cam);
    sent.push((
        services::SIM_CAMERA_TRUTH,
        cam.stamp_ns,
        cam.as_bytes().to_vec(),
    ));
    // The last four go out back to back (each service has its own buffer); the stop comes
    // only once they are on disk.
    acknowledge(&sent);
    sent
}

#[test]
fn record_runs_until_stopped_and_keeps_every_message_byte_for_byte() {
    let prefix = format!("dlot_{}_recstop_", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let path: PathBuf = dir.path().join("graph.mcap");

    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let recorder = {
        let (prefix, path) = (prefix.clone(), path.clone());
        std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                dlo_recorder::record(&prefix, &path, move || {
                    let _ = ready_tx.send(());
                })
            })
            .unwrap()
    };
    ready_rx
        .recv_timeout(Duration::from_secs(60))
        .expect("the recorder subscribed");
    assert!(graph::nodes(&prefix)
        .unwrap()
        .alive
        .contains(&"recorder".to_string()));

    let publisher = {
        let (prefix, path) = (prefix.clone(), path.clone());
        std::thread::Builder::new()
            .name("publisher".into())
            .spawn(move || publish(&prefix, &path))
            .unwrap()
    };
    let sent = publisher.join().unwrap();
    dlo_ipc::stop::request();
    let summary = recorder.join().unwrap().unwrap();

    assert_eq!(summary.total_messages(), sent.len() as u64);
    assert_eq!(summary.messages.len(), ALL.len());
    assert_eq!(summary.messages[CAMERA_FRAMES.name], 5);
    assert_eq!(summary.messages[services::SPLINE_STATES.name], 3);
    assert_eq!(summary.messages[services::MOTION_COMMANDS.name], 3);
    assert_eq!(summary.bytes, std::fs::metadata(&path).unwrap().len());
    assert!(summary.to_string().starts_with(&format!(
        "recorded {} messages ({} bytes) to ",
        sent.len(),
        summary.bytes
    )));

    let recording = Recording::open(&path).unwrap();
    assert_eq!(recording.damage, None, "finished on stop");
    assert_eq!(recording.messages.len(), sent.len());
    let mut last_log = 0;
    for (read, (spec, publish_ns, bytes)) in recording.messages.iter().zip(&sent) {
        assert_eq!(&*read.topic, spec.name);
        assert_eq!(read.publish_time_ns, *publish_ns, "{}", spec.name);
        assert!(read.data == *bytes, "{}: bytes differ", spec.name);
        assert!(
            read.log_time_ns >= read.publish_time_ns,
            "received after it was sent"
        );
        assert!(read.log_time_ns >= last_log, "file order is receipt order");
        last_log = read.log_time_ns;
    }
    let frames: Vec<u64> = recording
        .messages_on(CAMERA_FRAMES.name)
        .map(|m| m.decode_slice::<FrameHeader>().unwrap().0.frame_id)
        .collect();
    assert_eq!(frames, [1, 2, 3, 4, 5]);
    let sequences: Vec<u32> = recording
        .messages_on(CAMERA_FRAMES.name)
        .map(|m| m.sequence)
        .collect();
    assert_eq!(sequences, [0, 1, 2, 3, 4]);

    graph::cleanup(&prefix).unwrap();
    assert!(graph::nodes(&prefix).unwrap().alive.is_empty());
    assert_eq!(graph::leftovers(&prefix), Vec::<PathBuf>::new());
}
