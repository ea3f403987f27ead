//! The `recorder` binary as a launcher runs it: it announces `ready recorder`, records what this
//! test publishes over iceoryx2, exits 0 with a finished file on SIGTERM, leaves a readable file
//! when SIGKILLed, and reports bad arguments as one stderr line with exit status 1.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside `#[test]` functions

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use dlo_ipc::{graph, monotonic_ns, GraphNode};
use dlo_recorder::Recording;
use shm_schema::services::{self, CAMERA_FRAMES};
use shm_schema::*;

fn spawn_recorder(prefix: &str, out: &Path) -> Child {
    let mut child = Command::new(env!("CARGO_BIN_EXE_recorder"))
        .args(["--prefix", prefix, "--out"])
        .arg(out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the recorder");
    let mut line = String::new();
    BufReader::new(child.stdout.as_mut().unwrap())
        .read_line(&mut line)
        .unwrap();
    assert_eq!(line, "ready recorder\n", "the readiness line");
    child
}

fn wait_for_messages(path: &Path, n: usize) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while Recording::open(path).map_or(0, |r| r.messages.len()) < n {
        assert!(
            Instant::now() < deadline,
            "message {n} not recorded within 60 s"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
}

type FramePublisher =
    iceoryx2::port::publisher::Publisher<iceoryx2::service::ipc::Service, [u8], FrameHeader>;

fn frame_publisher(graph: &GraphNode) -> FramePublisher {
    services::open_camera_frames(&graph.node)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
        .create()
        .unwrap()
}

/// Publishes a frame, a spline state and a motion command, each acknowledged by the file.
/// Returns the node (keep it until the check is done) and what was sent.
fn publish(prefix: &str, path: &Path) -> (GraphNode, Vec<(&'static str, Vec<u8>)>) {
    let graph = GraphNode::new(prefix, "test-publisher").unwrap();
    let frames = frame_publisher(&graph);
    let states = services::open_spline_states(&graph.node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let commands = services::open_motion_commands(&graph.node)
        .unwrap()
        .publisher_builder()
        .create()
        .unwrap();
    let mut sent = Vec::new();

    let (header, pixels) = frame(1, monotonic_ns(), 640, 480);
    let mut sample = frames.loan_slice_uninit(pixels.len()).unwrap();
    *sample.user_header_mut() = header;
    sample.write_from_fn(|i| pixel(1, i)).send().unwrap();
    sent.push((CAMERA_FRAMES.name, slice_message(&header, &pixels)));
    wait_for_messages(path, sent.len());

    let state = spline(&[1], monotonic_ns());
    states
        .loan_uninit()
        .unwrap()
        .write_payload(state)
        .send()
        .unwrap();
    sent.push((services::SPLINE_STATES.name, state.as_bytes().to_vec()));
    wait_for_messages(path, sent.len());

    let c = command(1, monotonic_ns(), 1);
    commands
        .loan_uninit()
        .unwrap()
        .write_payload(c)
        .send()
        .unwrap();
    sent.push((services::MOTION_COMMANDS.name, c.as_bytes().to_vec()));
    wait_for_messages(path, sent.len());
    (graph, sent)
}

fn assert_recorded(recording: &Recording, sent: &[(&'static str, Vec<u8>)]) {
    assert_eq!(recording.messages.len(), sent.len());
    for (read, (topic, bytes)) in recording.messages.iter().zip(sent) {
        assert_eq!(&*read.topic, *topic);
        assert!(read.data == *bytes, "{topic}: bytes differ");
    }
}

#[test]
fn sigterm_finishes_the_recording_and_exits_0() {
    let prefix = format!("dlot_{}_binterm_", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("term.mcap");
    let child = spawn_recorder(&prefix, &out);
    let (publisher, sent) = publish(&prefix, &out);

    // SAFETY: sending a signal to our own child process has no memory-safety preconditions.
    let rc = unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(rc, 0);
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(
        output.status.success(),
        "exit {:?}: {stderr}",
        output.status
    );
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        stdout.starts_with("recorded 3 messages (") && stdout.contains("term.mcap"),
        "{stdout}"
    );
    assert!(stdout.contains("dlograsp/camera/frames 1"), "{stdout}");

    let recording = Recording::open(&out).unwrap();
    assert_eq!(recording.damage, None, "a finished recording");
    assert_recorded(&recording, &sent);

    drop(publisher);
    graph::cleanup(&prefix).unwrap();
    assert_eq!(graph::leftovers(&prefix), Vec::<PathBuf>::new());
}

/// Waits until the process is stopped (state `T` in `/proc/PID/stat`): a SIGSTOP takes effect
/// when the kernel next looks at the process, not when `kill` returns.
fn wait_stopped(pid: u32) {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
        let state = stat.rsplit(") ").next().unwrap().chars().next().unwrap();
        if state == 'T' {
            return;
        }
        assert!(Instant::now() < deadline, "process {pid} did not stop");
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn frames_lost_to_a_full_buffer_are_reported_and_the_rest_recorded() {
    let prefix = format!("dlot_{}_bingap_", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gap.mcap");
    let child = spawn_recorder(&prefix, &out);
    let graph = GraphNode::new(&prefix, "test-publisher").unwrap();
    let frames = frame_publisher(&graph);
    let send = |id: u64| {
        let (header, _) = frame(id, monotonic_ns(), 64, 48);
        let mut sample = frames.loan_slice_uninit(64 * 48 * 3).unwrap();
        *sample.user_header_mut() = header;
        sample.write_from_fn(|i| pixel(id, i)).send().unwrap();
    };
    send(0);
    wait_for_messages(&out, 1);
    // The recorder cannot run: frames 1..=9 meet its buffer of 2, which keeps the last two.
    // SAFETY: signals to our own child process.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGSTOP) },
        0
    );
    wait_stopped(child.id());
    for id in 1..=9 {
        send(id);
    }
    assert_eq!(CAMERA_FRAMES.subscriber_max_buffer_size, 2);
    // SAFETY: as above.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGCONT) },
        0
    );
    wait_for_messages(&out, 3);
    send(10);
    wait_for_messages(&out, 4);
    // SAFETY: as above.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let output = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr);
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stderr}");

    let recording = Recording::open(&out).unwrap();
    let ids: Vec<u64> = recording
        .messages_on(CAMERA_FRAMES.name)
        .map(|m| m.decode_slice::<FrameHeader>().unwrap().0.frame_id)
        .collect();
    assert_eq!(ids, vec![0, 8, 9, 10]);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr
            .starts_with("recorder: warning: dlograsp/camera/frames: 7 message(s) before number 8"),
        "{stderr}"
    );
    assert!(
        stdout.contains("not received: dlograsp/camera/frames 7"),
        "{stdout}"
    );

    drop(frames);
    drop(graph);
    graph::cleanup(&prefix).unwrap();
    assert_eq!(graph::leftovers(&prefix), Vec::<PathBuf>::new());
}

#[test]
fn sigkill_leaves_a_file_with_every_message_written() {
    let prefix = format!("dlot_{}_binkill_", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("killed.mcap");
    let mut child = spawn_recorder(&prefix, &out);
    let (publisher, sent) = publish(&prefix, &out);

    child.kill().unwrap(); // SIGKILL: no handler, no footer
    let status = child.wait().unwrap();
    assert!(!status.success());

    let recording = Recording::open(&out).unwrap();
    assert_recorded(&recording, &sent);
    let damage = recording.damage.expect("no footer");
    assert_eq!(damage.offset, std::fs::metadata(&out).unwrap().len());
    assert!(
        damage.to_string().contains("killed.mcap: damaged at byte"),
        "{damage}"
    );
    assert!(
        damage.reason.contains("the recorder was killed"),
        "{damage}"
    );

    // The killed recorder's node is dead; cleaning up removes it and, once the publisher is
    // gone too, everything of the prefix.
    assert_eq!(
        graph::nodes(&prefix).unwrap().dead,
        vec!["recorder".to_string()]
    );
    assert_eq!(
        graph::cleanup(&prefix).unwrap(),
        vec!["recorder".to_string()]
    );
    drop(publisher);
    graph::cleanup(&prefix).unwrap();
    assert_eq!(graph::leftovers(&prefix), Vec::<PathBuf>::new());
}

#[test]
fn errors_are_one_stderr_line_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let run = |prefix: &str, out: &Path| {
        Command::new(env!("CARGO_BIN_EXE_recorder"))
            .args(["--prefix", prefix, "--out"])
            .arg(out)
            .output()
            .unwrap()
    };

    let output = run("bad/prefix", &dir.path().join("x.mcap"));
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("recorder: error: ") && stderr.contains("bad/prefix"),
        "{stderr}"
    );

    let prefix = format!("dlot_{}_binerr_", std::process::id());
    let missing = dir.path().join("no-such-dir").join("x.mcap");
    let output = run(&prefix, &missing);
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains("no-such-dir/x.mcap: cannot create"),
        "{stderr}"
    );
    assert!(output.stdout.is_empty(), "not ready: nothing was recorded");
    graph::cleanup(&prefix).unwrap();
    assert_eq!(graph::leftovers(&prefix), Vec::<PathBuf>::new());
}
