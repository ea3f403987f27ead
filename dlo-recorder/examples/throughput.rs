//! Measures the recorder: writing and reading 640×480 RGB frames, the file size per frame, and
//! the frame rate the record loop keeps up with over iceoryx2.
//!
//! ```text
//! cargo run -p dlo-recorder --example throughput -- DIR [RATE_HZ]
//! ```
//!
//! `RATE_HZ` is the publish rate of the shared-memory part (0: as fast as the publisher can
//! loan and send; default 30). The camera service buffers 2 frames per subscriber, so frames the
//! recorder does not take in time are overwritten: "recorded / published" is the figure.

use std::path::Path;
use std::time::{Duration, Instant};

use dlo_ipc::{graph, monotonic_ns, GraphNode};
use dlo_recorder::{Recording, RecordingWriter};
use shm_schema::services::{self, CAMERA_FRAMES};
use shm_schema::{CameraIntrinsics, FrameHeader, ImageEncoding, Payload, Pose7};

const FRAMES: u64 = 300;
const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;

fn header(id: u64) -> FrameHeader {
    let camera = CameraIntrinsics {
        width: WIDTH,
        height: HEIGHT,
        fx: 525.0,
        fy: 525.0,
        cx: 319.5,
        cy: 239.5,
        distortion: [0.0; 5],
    };
    FrameHeader::new(
        id,
        monotonic_ns(),
        WIDTH,
        HEIGHT,
        ImageEncoding::Rgb8,
        Pose7::IDENTITY,
        camera,
    )
}

fn pixel(id: u64, i: usize) -> u8 {
    (i.wrapping_mul(2_654_435_761) >> 13) as u8 ^ id as u8
}

fn mib_per_s(bytes: u64, elapsed: Duration) -> f64 {
    bytes as f64 / (1024.0 * 1024.0) / elapsed.as_secs_f64()
}

fn file_io(dir: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let path = dir.join("throughput-write.mcap");
    let pixels_len = (WIDTH * HEIGHT * 3) as usize;
    let frames: Vec<Vec<u8>> = (0..4u64)
        .map(|id| (0..pixels_len).map(|i| pixel(id, i)).collect())
        .collect();
    let mut writer = RecordingWriter::create(&path)?;
    let empty = writer.bytes_written();
    let start = Instant::now();
    for id in 0..FRAMES {
        let h = header(id);
        let pixels = &frames[(id % 4) as usize];
        writer.write_with(&CAMERA_FRAMES, monotonic_ns(), h.stamp_ns, |out| {
            out.extend_from_slice(h.as_bytes());
            out.extend_from_slice(pixels);
        })?;
    }
    let written = writer.bytes_written() - empty;
    let write_time = start.elapsed();
    let summary = writer.finish()?;
    let message = (core::mem::size_of::<FrameHeader>() + pixels_len) as u64;
    println!(
        "write: {FRAMES} frames in {:.3} s = {:.0} frames/s, {:.0} MiB/s, {:.0} µs per frame",
        write_time.as_secs_f64(),
        FRAMES as f64 / write_time.as_secs_f64(),
        mib_per_s(written, write_time),
        write_time.as_secs_f64() * 1e6 / FRAMES as f64
    );
    println!(
        "size: {} bytes per frame = {message} bytes of message + {} bytes of records; \
         file {} bytes ({} bytes before the first frame, {} after the last)",
        written / FRAMES,
        written / FRAMES - message,
        summary.bytes,
        empty,
        summary.bytes - empty - written
    );

    let start = Instant::now();
    let recording = Recording::open(&path)?;
    let read_time = start.elapsed();
    assert_eq!(recording.messages.len() as u64, FRAMES);
    println!(
        "read: {} bytes in {:.3} s = {:.0} MiB/s",
        summary.bytes,
        read_time.as_secs_f64(),
        mib_per_s(summary.bytes, read_time)
    );
    Ok(())
}

fn shared_memory(dir: &Path, rate_hz: f64) -> Result<(), Box<dyn std::error::Error>> {
    let prefix = format!("dlob_{}_throughput_", std::process::id());
    let path = dir.join("throughput-record.mcap");
    let (ready_tx, ready_rx) = std::sync::mpsc::sync_channel(1);
    let recorder = {
        let (prefix, path) = (prefix.clone(), path.clone());
        std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                dlo_recorder::record(&prefix, &path, move || {
                    let _ = ready_tx.send(());
                })
            })?
    };
    ready_rx.recv_timeout(Duration::from_secs(60))?;
    let graph_node = GraphNode::new(&prefix, "throughput-publisher")?;
    let publisher = services::open_camera_frames(&graph_node.node)?
        .publisher_builder()
        .initial_max_slice_len(CAMERA_FRAMES.max_slice_len)
        .create()?;
    // Precomputed, so that the publisher only copies into the loan (a debug build would
    // otherwise spend more time computing pixels than the recorder spends recording them).
    let images: Vec<Vec<u8>> = (0..4u64)
        .map(|id| {
            (0..(WIDTH * HEIGHT * 3) as usize)
                .map(|i| pixel(id, i))
                .collect()
        })
        .collect();
    let period = if rate_hz > 0.0 {
        Duration::from_secs_f64(1.0 / rate_hz)
    } else {
        Duration::ZERO
    };
    let start = Instant::now();
    for id in 0..FRAMES {
        let due = start + period * id as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let mut sample = publisher.loan_slice_uninit((WIDTH * HEIGHT * 3) as usize)?;
        *sample.user_header_mut() = header(id);
        sample.write_from_slice(&images[(id % 4) as usize]).send()?;
    }
    let publish_time = start.elapsed();
    std::thread::sleep(Duration::from_millis(200));
    dlo_ipc::stop::request();
    let summary = recorder
        .join()
        .map_err(|_| "the recorder thread panicked")??;
    drop(publisher);
    drop(graph_node);
    graph::cleanup(&prefix)?;
    let recorded = summary.messages[CAMERA_FRAMES.name];
    println!(
        "shared memory: published {FRAMES} frames at {} in {:.2} s, recorded {recorded} ({:.0} %)",
        if rate_hz > 0.0 {
            format!("{rate_hz} Hz")
        } else {
            "full speed".to_string()
        },
        publish_time.as_secs_f64(),
        100.0 * recorded as f64 / FRAMES as f64
    );
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = args.next().ok_or("usage: throughput DIR [RATE_HZ]")?;
    let rate: f64 = args.next().map_or(Ok(30.0), |r| r.parse())?;
    std::fs::create_dir_all(&dir)?;
    file_io(Path::new(&dir))?;
    shared_memory(Path::new(&dir), rate)
}
