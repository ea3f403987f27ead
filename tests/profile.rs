//! End-to-end tests of `dlograsp profile`: a recording written with known stamps gives the known
//! table, `latency.csv` and `latency.png`; a damaged recording is profiled up to the damage with
//! one warning line; what is not a recording is one error line naming the file, exit status 1.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers panic on failure by design

mod common;

use std::path::{Path, PathBuf};

use common::{dlograsp, s};

use dlo_recorder::RecordingWriter;
use shm_schema::services::{ServiceSpec, CYCLE_EVENTS, MASKS, MOTION_COMMANDS, SPLINE_STATES};
use shm_schema::{
    CycleEvent, CycleOutcome, CyclePhase, MaskHeader, MaskKind, MotionCommand, MotionKind, Payload,
    Pose7, SplineState,
};

const MS: u64 = 1_000_000;

/// Frames 1..=3: mask after f ms, spline 10·f ms after the mask, command 2 ms after the spline;
/// cycles of 100, 200, 300 ms. Returns the file and the size after each message.
fn write_recording(path: &Path) -> Vec<u64> {
    let mut messages: Vec<(ServiceSpec, u64, Vec<u8>)> = Vec::new();
    for f in 1..=3u64 {
        let capture = f * 1_000 * MS;
        let mask_ns = capture + f * MS;
        let header = MaskHeader::new(MaskKind::Mask, f, mask_ns, capture, 4, 3);
        let mut bytes = header.as_bytes().to_vec();
        bytes.extend_from_slice(&[255; 12]);
        messages.push((MASKS, mask_ns, bytes));

        let mut state = SplineState::EMPTY;
        state.set_frame_ids(&(1..=f).collect::<Vec<_>>()).unwrap();
        state.answers_frame = f;
        state.stamp_ns = mask_ns + 10 * f * MS;
        messages.push((SPLINE_STATES, state.stamp_ns, state.as_bytes().to_vec()));

        let mut command = MotionCommand::new(
            f,
            state.stamp_ns + 2 * MS,
            MotionKind::Move,
            Pose7::IDENTITY,
            0,
        );
        command.frame_id = f;
        messages.push((
            MOTION_COMMANDS,
            command.stamp_ns,
            command.as_bytes().to_vec(),
        ));

        let start = capture;
        let cycle = CycleEvent::new(
            1,
            f as u32,
            CyclePhase::Cycle,
            start,
            start + f * 100 * MS,
            CycleOutcome::Ok,
        );
        messages.push((CYCLE_EVENTS, cycle.start_ns, cycle.as_bytes().to_vec()));
    }
    let mut writer = RecordingWriter::create(path).unwrap();
    let mut ends = Vec::new();
    for (spec, publish, data) in &messages {
        writer.write(spec, *publish + 1, *publish, data).unwrap();
        ends.push(writer.bytes_written());
    }
    writer.finish().unwrap();
    ends
}

/// The CSV's rows as (stage, count, [p50, p90, p99, max] ms).
fn read_csv(path: &Path) -> Vec<(String, u64, Vec<f64>)> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("stage,count,p50_ms,p90_ms,p99_ms,max_ms")
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 6, "{l}");
            (
                f[0].to_string(),
                f[1].parse().unwrap(),
                f[2..].iter().map(|v| v.parse().unwrap()).collect(),
            )
        })
        .collect()
}

/// `got` is `expected` ms to the histograms' 3 significant digits.
fn close(got: f64, expected: f64) -> bool {
    got >= expected - 5e-4 && got - expected <= expected / 1000.0 + 5e-4
}

fn assert_png(path: &Path) {
    let img = image::open(path).unwrap();
    assert!(
        img.width() >= 1200 && img.height() == 700,
        "{}: {} x {}",
        path.display(),
        img.width(),
        img.height()
    );
}

#[test]
fn profile_prints_the_table_and_writes_csv_and_png_beside_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("run.mcap");
    write_recording(&recording);
    let out = dlograsp(&["profile", s(&recording)]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.is_empty(),
        "no warning for an intact recording: {stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with("| stage | count | p50 [ms] | p90 [ms] | p99 [ms] | max [ms] |\n"),
        "{stdout}"
    );
    let table_row = |stage: &str| -> Vec<f64> {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(&format!("| {stage} | 3 |")))
            .unwrap_or_else(|| panic!("no row {stage}: {stdout}"));
        line.split('|')
            .skip(3)
            .filter(|f| !f.trim().is_empty())
            .map(|f| f.trim().parse().unwrap())
            .collect()
    };
    for (got, want) in table_row("capture→mask").iter().zip([2.0, 3.0, 3.0, 3.0]) {
        assert!(close(*got, want), "{stdout}");
    }
    for (got, want) in table_row("spline→command").iter().zip([2.0; 4]) {
        assert!(close(*got, want), "{stdout}");
    }

    let csv = dir.path().join("latency.csv");
    let rows = read_csv(&csv);
    let stages: Vec<&str> = rows.iter().map(|r| r.0.as_str()).collect();
    assert_eq!(
        stages,
        ["capture→mask", "mask→spline", "spline→command", "cycle"]
    );
    let expected = [
        [2.0, 3.0, 3.0, 3.0],
        [20.0, 30.0, 30.0, 30.0],
        [2.0, 2.0, 2.0, 2.0],
        [200.0, 300.0, 300.0, 300.0],
    ];
    for ((stage, count, values), want) in rows.iter().zip(expected) {
        assert_eq!(*count, 3, "{stage}");
        for (got, want) in values.iter().zip(want) {
            assert!(close(*got, want), "{stage}: {got} vs {want}");
        }
    }
    assert_png(&dir.path().join("latency.png"));
    assert!(
        stdout.contains(&format!("wrote {}", csv.display())),
        "{stdout}"
    );
}

#[test]
fn out_puts_the_files_into_a_new_folder() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("run.mcap");
    write_recording(&recording);
    let target: PathBuf = dir.path().join("report").join("latency");
    let out = dlograsp(&["profile", s(&recording), "--out", s(&target)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(read_csv(&target.join("latency.csv")).len(), 4);
    assert_png(&target.join("latency.png"));
    assert!(!dir.path().join("latency.csv").exists());
}

#[test]
fn a_damaged_recording_is_profiled_up_to_the_damage_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let recording = dir.path().join("run.mcap");
    let ends = write_recording(&recording);
    // Cut in the middle of the 7th message (frame 2's spline→command): the first six remain.
    let bytes = std::fs::read(&recording).unwrap();
    let cut = (ends[5] + ends[6]) / 2;
    std::fs::write(&recording, &bytes[..cut as usize]).unwrap();

    let out = dlograsp(&["profile", s(&recording)]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with(&format!(
            "warning: {}: damaged at byte {}: the file ends at byte {cut}",
            recording.display(),
            ends[5]
        )),
        "{stderr}"
    );
    assert!(
        stderr.contains("profiling the 6 messages read before it"),
        "{stderr}"
    );
    let rows = read_csv(&dir.path().join("latency.csv"));
    let counts: Vec<(&str, u64)> = rows.iter().map(|r| (r.0.as_str(), r.1)).collect();
    assert_eq!(
        counts,
        [
            ("capture→mask", 2),
            ("mask→spline", 2),
            ("spline→command", 1),
            ("cycle", 1)
        ]
    );
}

#[test]
fn what_is_not_a_recording_is_one_error_line_and_exit_1() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "three views of the cable\n").unwrap();
    let out = dlograsp(&["profile", s(&text)]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr,
        format!(
            "error: {}: not an MCAP recording: it does not start with the MCAP magic bytes `\\x89MCAP0\\r\\n`\n",
            text.display()
        )
    );
    assert!(!dir.path().join("latency.csv").exists());
    assert!(!dir.path().join("latency.png").exists());

    let missing = dir.path().join("missing.mcap");
    let out = dlograsp(&["profile", s(&missing)]);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(stderr.contains("missing.mcap: cannot open"), "{stderr}");
    // The OS's reason once: it is in the message, not again as the error's source.
    assert_eq!(stderr.matches("os error 2").count(), 1, "{stderr}");
}
