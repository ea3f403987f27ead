//! The recording file through real files: every payload type round-trips byte for byte; a file
//! cut anywhere or with any byte flipped keeps exactly the messages completely written before the
//! damage and names the damage's offset; what is not a recording is an error naming the file.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers outside `#[test]` functions

mod common;

use std::path::{Path, PathBuf};

use common::*;
use dlo_recorder::{RecordError, RecordedMessage, Recording, RecordingWriter};
use shm_schema::services::{ServiceSpec, ALL, CAMERA_FRAMES, DEPTH, MASKS, MOTION_COMMANDS};
use shm_schema::*;

/// A written message and where its chunk ends in the file.
struct Written {
    spec: ServiceSpec,
    log_time_ns: u64,
    publish_time_ns: u64,
    sequence: u32,
    data: Vec<u8>,
    end: u64,
}

/// A recording on disk and what went into it.
struct Fixture {
    _dir: tempfile::TempDir,
    path: PathBuf,
    /// Bytes after the header, schemas and channels.
    created: u64,
    written: Vec<Written>,
    /// The finished file.
    bytes: Vec<u8>,
}

/// Writes `messages` twice over (so sequences count), logging at 1 ms steps.
fn write_fixture(messages: &[(ServiceSpec, u64, Vec<u8>)]) -> Fixture {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let mut writer = RecordingWriter::create(&path).unwrap();
    let created = writer.bytes_written();
    assert_eq!(std::fs::metadata(&path).unwrap().len(), created, "flushed");
    let mut written = Vec::new();
    for round in 0..2u64 {
        for (i, (spec, publish, data)) in messages.iter().enumerate() {
            let log = 5_000_000_000 + (round * 100 + i as u64) * 1_000_000;
            writer.write(spec, log, *publish, data).unwrap();
            let end = writer.bytes_written();
            assert_eq!(std::fs::metadata(&path).unwrap().len(), end, "flushed");
            written.push(Written {
                spec: *spec,
                log_time_ns: log,
                publish_time_ns: *publish,
                sequence: writer.messages_on(spec.name) as u32 - 1,
                data: data.clone(),
                end,
            });
        }
    }
    let summary = writer.finish().unwrap();
    assert_eq!(summary.total_messages(), written.len() as u64);
    let bytes = std::fs::read(&path).unwrap();
    assert_eq!(summary.bytes, bytes.len() as u64);
    Fixture {
        _dir: dir,
        path,
        created,
        written,
        bytes,
    }
}

fn assert_same(read: &RecordedMessage, w: &Written) {
    assert_eq!(&*read.topic, w.spec.name);
    assert_eq!(read.log_time_ns, w.log_time_ns, "{}", w.spec.name);
    assert_eq!(read.publish_time_ns, w.publish_time_ns, "{}", w.spec.name);
    assert_eq!(read.sequence, w.sequence, "{}", w.spec.name);
    assert!(read.data == w.data, "{}: bytes differ", w.spec.name);
}

/// `read` holds exactly the messages of `written` whose chunks end at or before `limit`.
fn assert_prefix(read: &[RecordedMessage], written: &[Written], limit: u64, what: &str) {
    let expected = written.iter().filter(|w| w.end <= limit).count();
    assert_eq!(read.len(), expected, "{what}: messages kept");
    for (r, w) in read.iter().zip(written) {
        assert_same(r, w);
    }
}

#[test]
fn every_payload_type_round_trips_byte_identical() {
    let messages = one_of_each(640, 480);
    let f = write_fixture(&messages);
    let recording = Recording::open(&f.path).unwrap();
    assert_eq!(recording.damage, None);
    assert!(recording.is_complete());
    assert_eq!(recording.messages.len(), f.written.len());
    for (r, w) in recording.messages.iter().zip(&f.written) {
        assert_same(r, w);
    }
    // Second round: sequence 1 on single-message services, 2 and 3 on the masks.
    let masks: Vec<u32> = recording
        .messages_on(MASKS.name)
        .map(|m| m.sequence)
        .collect();
    assert_eq!(masks, [0, 1, 2, 3]);

    // Typed decoding gives the very values back.
    let frame_msg = recording.messages_on(CAMERA_FRAMES.name).next().unwrap();
    let (header, pixels) = frame_msg.decode_slice::<FrameHeader>().unwrap();
    let (expected_header, expected_pixels) = frame(7, 1_000_000, 640, 480);
    assert_eq!(header, expected_header);
    assert_eq!(pixels.len(), 640 * 480 * 3);
    assert!(pixels == expected_pixels.as_slice());
    assert_eq!(&*frame_msg.type_name, "dlograsp/FrameHeader/v2");
    assert_eq!(frame_msg.slice_element.as_deref(), Some("u8"));

    let depth_msg = recording.messages_on(DEPTH.name).next().unwrap();
    let (header, values) = depth_msg.decode_f32_slice::<DepthHeader>().unwrap();
    let (expected_header, expected_values) = depth(7, 20_000_000, 640, 480);
    assert_eq!(header, expected_header);
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(
        bits(&values),
        bits(&expected_values),
        "NaN payloads and -0 kept"
    );

    let spline_msg = &recording.messages[4];
    assert_eq!(
        spline_msg.decode::<SplineState>().unwrap(),
        spline(&[5, 6, 7], 40_000_000)
    );
    assert_eq!(
        recording.messages[5].decode::<MotionCommand>().unwrap(),
        command(9, 41_000_000, 7)
    );
    let robot = recording.messages[6].decode::<RobotState>().unwrap();
    assert!(robot.is_moving() && robot.last_done_seq == 8);
    let cycle = recording.messages[7].decode::<CycleEvent>().unwrap();
    assert_eq!(cycle.reason(), "all good, ünïcödé included");
    assert_eq!(recording.messages[7].publish_time_ns, cycle.start_ns);
    let palm = recording.messages[8].decode::<SimTruth>().unwrap();
    assert_eq!(palm.kind(), Ok(TruthKind::Palm));
    let camera = recording.messages[9].decode::<SimTruth>().unwrap();
    assert_eq!(camera.kind(), Ok(TruthKind::Camera));

    // Decoding as the wrong type names topic and sequence.
    let err = recording.messages[5].decode::<SplineState>().unwrap_err();
    assert!(
        err.to_string()
            .starts_with("topic `dlograsp/rt_loop/motion_commands`, message 0:"),
        "{err}"
    );
}

#[test]
fn the_mcap_crate_reads_the_file_with_schemas_channels_and_metadata() {
    let messages = one_of_each(32, 24);
    let f = write_fixture(&messages);
    let summary = mcap::Summary::read(&f.bytes).unwrap().expect("a summary");
    assert_eq!(summary.channels.len(), ALL.len());
    assert_eq!(
        summary.schemas.len(),
        8,
        "one per payload type (SimTruth shared)"
    );
    let stats = summary.stats.as_ref().unwrap();
    assert_eq!(stats.message_count, f.written.len() as u64);
    for channel in summary.channels.values() {
        let schema = channel.schema.as_ref().unwrap();
        assert_eq!(channel.message_encoding, "dlograsp-repr-c");
        assert_eq!(schema.encoding, "dlograsp-repr-c");
        let text = std::str::from_utf8(&schema.data).unwrap();
        assert!(text.starts_with(&schema.name), "{text}");
        assert!(
            text.contains("schema version 2") && text.contains("shm-schema"),
            "{text}"
        );
        assert_eq!(channel.metadata["schema_version"], "2");
        let spec = ALL.iter().find(|s| s.name == channel.topic).unwrap();
        if spec.max_slice_len > 0 {
            assert_eq!(channel.metadata["user_header"], schema.name);
            let element = &channel.metadata["slice_element"];
            assert_eq!(channel.metadata["payload"], format!("[{element}]"));
            assert_eq!(element, if spec.name == DEPTH.name { "f32" } else { "u8" });
        } else {
            assert_eq!(channel.metadata["payload"], schema.name);
            assert!(!channel.metadata.contains_key("user_header"));
        }
    }
    let mut n = 0;
    for (message, w) in mcap::MessageStream::new(&f.bytes).unwrap().zip(&f.written) {
        let message = message.unwrap();
        assert_eq!(message.channel.topic, w.spec.name);
        assert_eq!(message.sequence, w.sequence);
        assert_eq!(
            (message.log_time, message.publish_time),
            (w.log_time_ns, w.publish_time_ns)
        );
        assert!(*message.data == *w.data);
        n += 1;
    }
    assert_eq!(n, f.written.len());
}

fn name_of(path: &Path) -> String {
    path.file_name().unwrap().to_string_lossy().into_owned()
}

#[test]
fn a_cut_recording_keeps_exactly_the_complete_messages_and_names_the_offset() {
    let f = write_fixture(&one_of_each(16, 12));
    let len = f.bytes.len() as u64;
    let data_end = f.written.last().unwrap().end;
    // Every 97th byte, and each side of every chunk boundary.
    let mut cuts: Vec<u64> = (1..len).step_by(97).collect();
    for w in &f.written {
        cuts.extend([w.end - 1, w.end, w.end + 1]);
    }
    cuts.extend([f.created - 1, f.created, f.created + 1, len - 1]);
    for cut in cuts {
        let what = format!("cut at {cut} of {len}");
        let recording = Recording::read(&f.bytes[..cut as usize], &f.path).unwrap();
        assert_prefix(&recording.messages, &f.written, cut, &what);
        let damage = recording.damage.expect(&what);
        assert!(damage.offset <= cut, "{what}: {damage}");
        if (f.created..=data_end).contains(&cut) {
            // The incomplete record starts at the last chunk boundary at or before the cut.
            let boundary = f
                .written
                .iter()
                .map(|w| w.end)
                .chain([f.created])
                .filter(|e| *e <= cut)
                .max()
                .unwrap();
            assert_eq!(damage.offset, boundary, "{what}: {damage}");
        }
        let text = damage.to_string();
        assert!(
            text.contains(&name_of(&f.path)) && text.contains(&format!("byte {}", damage.offset)),
            "{what}: {text}"
        );
        assert!(
            damage.reason.contains("ends") || damage.reason.contains("cut"),
            "{what}: {text}"
        );
    }
    let whole = Recording::read(&f.bytes[..], &f.path).unwrap();
    assert_eq!(whole.damage, None);
}

#[test]
fn a_killed_recorder_leaves_every_message_readable() {
    let f = write_fixture(&one_of_each(64, 48));
    // What a SIGKILL after the last flush leaves: no data end, no summary, no footer.
    let killed = f.written.last().unwrap().end as usize;
    std::fs::write(&f.path, &f.bytes[..killed]).unwrap();
    let recording = Recording::open(&f.path).unwrap();
    assert_prefix(&recording.messages, &f.written, u64::MAX, "killed");
    let damage = recording.damage.unwrap();
    assert_eq!(damage.offset, killed as u64);
    assert!(
        damage
            .to_string()
            .contains("without the data-end record, summary and footer"),
        "{damage}"
    );
    // Killed in the middle of writing a frame's chunk.
    let mid = f.written[9].end as usize + 300;
    std::fs::write(&f.path, &f.bytes[..mid]).unwrap();
    let recording = Recording::open(&f.path).unwrap();
    assert_prefix(&recording.messages, &f.written, mid as u64, "mid-frame");
    let damage = recording.damage.unwrap();
    assert_eq!(damage.offset, f.written[9].end);
    assert!(damage.reason.contains("inside a chunk record"), "{damage}");
}

/// After a flip at `at`: the messages read are the first ones written, at least all those that
/// ended before the flip, and if any is missing, exactly those, with the damage at or before the
/// flip. (A flip outside every chunk that only the data-section CRC witnesses costs no message.)
fn assert_flip_outcome(
    read: &[RecordedMessage],
    damage_offset: u64,
    written: &[Written],
    at: u64,
    what: &str,
) {
    for (r, w) in read.iter().zip(written) {
        assert_same(r, w);
    }
    let before = written.iter().filter(|w| w.end <= at).count();
    assert!(
        read.len() >= before,
        "{what}: lost messages before the flip"
    );
    if read.len() < written.len() {
        assert_eq!(read.len(), before, "{what}: kept a message after the flip");
        assert!(damage_offset <= at, "{what}: damage at {damage_offset}");
    }
}

/// Flips byte `at` of `bytes` (one bit or the whole byte, alternating).
fn flipped(bytes: &[u8], at: usize) -> Vec<u8> {
    let mut copy = bytes.to_vec();
    copy[at] ^= if at.is_multiple_of(2) {
        0xFF
    } else {
        1 << (at % 8)
    };
    copy
}

#[test]
fn a_flipped_byte_in_the_middle_is_reported_and_the_messages_before_it_are_kept() {
    let f = write_fixture(&one_of_each(640, 480));
    // The middle of the second round's camera frame, the biggest chunk.
    let frame = &f.written[10];
    let start = f.written[9].end;
    let middle = ((start + frame.end) / 2) as usize;
    std::fs::write(&f.path, flipped(&f.bytes, middle)).unwrap();
    let recording = Recording::open(&f.path).unwrap();
    assert_prefix(&recording.messages, &f.written, start, "flip");
    assert_eq!(recording.messages.len(), 10);
    let damage = recording.damage.unwrap();
    assert_eq!(damage.offset, start);
    let text = damage.to_string();
    assert!(text.contains("run.mcap: damaged at byte"), "{text}");
    assert!(text.contains("fails its CRC check"), "{text}");
}

#[test]
fn every_flipped_byte_of_a_finished_recording_is_detected() {
    let f = write_fixture(&one_of_each(8, 6));
    let mut offsets: Vec<usize> = (0..f.bytes.len()).step_by(5).collect();
    // Every byte of the record prefixes and chunk headers.
    for start in f.written.iter().map(|w| w.end).chain([8, f.created]) {
        offsets.extend(start as usize..(start as usize + 50).min(f.bytes.len()));
    }
    offsets.extend(f.bytes.len() - 60..f.bytes.len());
    for at in offsets {
        let what = format!("byte {at} flipped");
        match Recording::read(&flipped(&f.bytes, at)[..], &f.path) {
            Err(RecordError::NotMcap { .. }) => assert!(at < 8, "{what}"),
            Err(other) => panic!("{what}: {other}"),
            Ok(recording) => {
                let damage = recording.damage.expect(&what);
                assert_flip_outcome(
                    &recording.messages,
                    damage.offset,
                    &f.written,
                    at as u64,
                    &what,
                );
                assert!(damage.to_string().contains("run.mcap"), "{what}");
            }
        }
    }
}

#[test]
fn a_flipped_byte_of_an_unfinished_recording_is_detected_outside_the_header() {
    let f = write_fixture(&one_of_each(8, 6));
    let unfinished = &f.bytes[..f.written.last().unwrap().end as usize];
    let header_len = u64::from_le_bytes(unfinished[9..17].try_into().unwrap());
    let header_end = (8 + 9 + header_len) as usize;
    let mut undetected = 0;
    for at in (8..unfinished.len()).step_by(3) {
        let what = format!("byte {at} flipped");
        let recording = Recording::read(&flipped(unfinished, at)[..], &f.path).unwrap();
        // Always damaged: the footer is missing. The question is where.
        let damage = recording.damage.expect(&what);
        if damage.offset == unfinished.len() as u64 {
            // The flip went unnoticed: only the header's profile and library text can hide it,
            // and then every message is intact.
            assert!((17..header_end).contains(&at), "{what}: {damage}");
            assert_prefix(&recording.messages, &f.written, u64::MAX, &what);
            undetected += 1;
        } else {
            assert_flip_outcome(
                &recording.messages,
                damage.offset,
                &f.written,
                at as u64,
                &what,
            );
        }
    }
    assert!(undetected <= header_end / 3 + 1);
}

#[test]
fn what_is_not_a_recording_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("notes.txt");
    std::fs::write(&text, "cable, 3 views\n").unwrap();
    let err = Recording::open(&text).unwrap_err();
    assert!(matches!(err, RecordError::NotMcap { .. }), "{err:?}");
    assert_eq!(
        err.to_string(),
        format!(
            "{}: not an MCAP recording: it does not start with the MCAP magic bytes `\\x89MCAP0\\r\\n`",
            text.display()
        )
    );

    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let err = Recording::open(&empty).unwrap_err();
    assert!(err
        .to_string()
        .contains("empty.mcap: not an MCAP recording: the file is empty"));

    let missing = dir.path().join("missing.mcap");
    let err = Recording::open(&missing).unwrap_err();
    assert!(matches!(err, RecordError::Io { .. }), "{err:?}");
    assert!(
        err.to_string().contains("missing.mcap: cannot open"),
        "{err}"
    );

    // The start of the magic alone is a recording cut right at its start.
    let stub = dir.path().join("stub.mcap");
    std::fs::write(&stub, &mcap::MAGIC[..5]).unwrap();
    let recording = Recording::open(&stub).unwrap();
    assert!(recording.messages.is_empty());
    let damage = recording.damage.unwrap();
    assert_eq!(damage.offset, 0);
    assert!(damage.reason.contains("inside the MCAP magic"), "{damage}");
}

#[test]
fn a_length_prefix_beyond_its_record_is_damage_not_an_allocation() {
    // The fuzzer's input (fuzz/corpus/recording/regression-header-length): the magic, then a
    // header record whose profile string claims 0xdcdcdc27 bytes. mcap's parser allocated the
    // 3.7 GB before it found the body short; the reader checks the length prefixes first.
    let bytes: [u8; 48] = [
        0x89, 0x4d, 0x43, 0x41, 0x50, 0x30, 0x0d, 0x0a, 0x01, 0x04, 0x00, 0x00, 0x00, 0x00, 0x00,
        0x00, 0x00, 0x27, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc,
        0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0xdc, 0x00, 0x00, 0x00, 0x00, 0xac,
        0x41, 0x50, 0x30,
    ];
    let recording = Recording::read(&bytes[..], Path::new("fuzzed.mcap")).unwrap();
    assert!(recording.messages.is_empty());
    let damage = recording.damage.unwrap();
    assert_eq!(damage.offset, 8, "{damage}");
    let text = damage.to_string();
    assert!(
        text.contains("fuzzed.mcap") && text.contains("claims 3705461799 bytes"),
        "{text}"
    );
}

#[test]
fn the_writer_refuses_what_does_not_fit_its_channels() {
    let dir = tempfile::tempdir().unwrap();
    let err = RecordingWriter::create(&dir.path().join("no/such/dir/run.mcap")).unwrap_err();
    assert!(matches!(err, RecordError::Io { .. }), "{err:?}");
    assert!(
        err.to_string()
            .contains("no/such/dir/run.mcap: cannot create"),
        "{err}"
    );

    let path = dir.path().join("run.mcap");
    let mut writer = RecordingWriter::create(&path).unwrap();
    let err = writer
        .write(&MOTION_COMMANDS, 1, 1, &[0u8; 95])
        .unwrap_err();
    assert_eq!(
        err.to_string(),
        "message for `dlograsp/rt_loop/motion_commands` has the wrong size: dlograsp/MotionCommand/v2 is 96 bytes, got 95"
    );
    let unknown = ServiceSpec {
        name: "dlograsp/elsewhere",
        ..MOTION_COMMANDS
    };
    let err = writer.write(&unknown, 1, 1, &[0u8; 96]).unwrap_err();
    assert!(err.to_string().contains("`dlograsp/elsewhere`"), "{err}");
    let oversized = vec![0u8; 40 + 640 * 480 + 1];
    assert!(writer.write(&MASKS, 1, 1, &oversized).is_err());
    // Nothing of the refused messages reached the file.
    let summary = writer.finish().unwrap();
    assert_eq!(summary.total_messages(), 0);
    let recording = Recording::open(&path).unwrap();
    assert!(recording.messages.is_empty() && recording.damage.is_none());
}
