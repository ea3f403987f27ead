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

/// Publishes a frame, a spline state and a motion command, each acknowledged by the file.
/// Returns the node (keep it until the check is done) and what was sent.
fn publish(prefix: &str, path: &Path) -> (GraphNode, Vec<(&'static str, Vec<u8>)>) {
    let graph = GraphNode::new(prefix, "test-publisher").unwrap();
    let frames = services::open_camera_frames(&graph.node)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
        .create()
        .unwrap();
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
