//! The frame hand-off benchmark: how long it takes to hand a camera frame (RGB8 pixels behind a
//! real [`FrameHeader`]) from the camera process to the perception-worker, for frame sizes from
//! 64×48 to 1920×1080, over three transports (iceoryx2 polled and woken), in one run:
//!
//! ```text
//! cargo bench -p dlo-ipc --bench handoff -- [--out DIR] [--iterations N] [--warmup N]
//! ```
//!
//! It prints a table (rows: sizes; columns: p50/p99 per transport, µs) and writes
//! `DIR/handoff.csv` (default `out/handoff`; a relative `DIR` is taken from the workspace root,
//! although cargo runs benchmarks in `dlo-ipc/`) with the columns
//! `transport,width,height,bytes,count,p50_us,p99_us,max_us`.
//!
//! `cargo test` runs this target too (`harness = false`, `test = true` in `Cargo.toml`): without
//! the `--bench` that `cargo bench` passes, it runs its smoke tests instead — a few frames at two
//! sizes over every transport, the consumer process included — and accepts a test-name filter.
//!
//! # What each number includes
//!
//! Every stamp is [`monotonic_ns`] (`CLOCK_MONOTONIC`, the same clock in both processes). One
//! frame is in flight at a time: the producer waits (busy-polling, no sleeps) until the consumer
//! has acknowledged a frame before it writes the next, so no number contains queueing behind an
//! earlier frame. Every frame is written with a cheap pattern that depends on the frame counter
//! (the camera's one unavoidable copy); the consumer checks the header, the first and the last
//! byte, never the whole frame.
//!
//! * `iceoryx2` — two processes over `ipc::Service` (this benchmark starts itself again with
//!   `--consumer` as the consumer). From the stamp taken right before `send()` (after the loan is
//!   filled and its header written) to the stamp taken right after `receive()` returned the
//!   sample in the consumer process: the send (publishing the sample's offset), the consumer's
//!   polling (one `receive()` per spin) and the receive. Not the write, not the consumer's checks;
//!   the header's cache lines are read after the stamp (`receive()` hands out a reference).
//! * `iceoryx2_producer` — the producer's whole cost of one frame: `loan_slice_uninit`, writing
//!   the header and every pixel into the loan, and `send()`. Grows with the frame: the write is
//!   the copy a camera pays on any transport.
//! * `iceoryx2_loan_send` — the same without the write: `loan_slice_uninit` plus `send()`.
//! * `iceoryx2_woken` — the hand-off as the graph's processes do it: the consumer does not spin
//!   but blocks on the service's wake-up event ([`dlo_ipc::WakeOn`]) between `receive()`s, and the
//!   producer notifies it after `send()`. From the stamp right before `send()` to the stamp right
//!   after `receive()`: the send, the notification (a datagram to each listener), the kernel
//!   waking the consumer and the receive. Measured after the `iceoryx2` frames of each size, on
//!   the same service and consumer process.
//! * `crossbeam` — two threads of one process and a bounded `crossbeam-channel` carrying the
//!   header and a `Box<[u8]>` frame from a pool of two, recycled through a return channel (no
//!   allocation in the loop). From the stamp right before `send()` to the stamp right after the
//!   consumer thread's `try_recv()` returned it (busy-polled): the channel's hand-over of the
//!   header and the box, not of the pixels. Unlike iceoryx2 this includes moving the 168-byte
//!   header out of the channel's slot.
//! * `memcpy` — `copy_from_slice` of a freshly written frame into a preallocated second buffer:
//!   the duration of the copy alone, the least a serialising transport pays once per frame.
//!
//! Each (transport, size) first runs `--warmup` frames (default 200) that are not recorded, then
//! `--iterations` frames (default 2000, for every size: even 1920×1080 takes seconds) into an
//! HDR histogram in nanoseconds (3 significant digits), reported as p50, p99 and max in µs.
//! The very first frame of each (transport, size), before warm-up, is printed separately (it
//! pays page faults and, for crossbeam, the consumer thread's start).
//!
//! Every number includes one `clock_gettime` (a few tens of ns); the iceoryx2 and crossbeam
//! numbers include the cross-core transfer of the cache lines the hand-off touches.
//!
//! The claim the numbers show: the iceoryx2 and crossbeam hand-off does not depend on the frame
//! size (only access changes hands), while memcpy grows linearly with it. Beyond the caches
//! (1280×960 and up) the iceoryx2 hand-off and `iceoryx2_loan_send` do rise by 1–4 µs: writing
//! megabytes into the loan evicts iceoryx2's own bookkeeping (and TLB entries) on the producer
//! side, which `send()` then fetches again. With the write left out (tried once, by hand) the
//! hand-off stayed flat up to 1920×1080, so the rise is a cost of the camera's copy, not of the
//! hand-off.
//!
//! Both sides busy-poll, so the numbers are only meaningful when each has a core: on a machine
//! where other work takes a core, the two may share one and every hop waits for a scheduler
//! time slice (milliseconds, in p99 and max or, at worst, in whole rows). Repeat runs.
//!
//! The run uses its own iceoryx2 prefix (`dlob_<pid>_`), one service per size
//! (`dlograsp-bench/frames/WxH`, `initial_max_slice_len` = the frame's bytes, otherwise the QoS of
//! [`services::CAMERA_FRAMES`]) and a small acknowledgement service; the consumer exits when it
//! has acknowledged every frame, when the producer is gone, or after an idle timeout. At the end
//! the prefix is cleaned up and checked to be empty.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{anyhow, bail, ensure, Context as _};
use dlo_ipc::{graph, monotonic_ns, stop, Deadline, GraphNode, Notify, WakeOn};
use hdrhistogram::Histogram;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schema::services::{self, ServiceSpec, CAMERA_FRAMES};
use shm_schema::{CameraIntrinsics, FrameHeader, ImageEncoding, Pose7, SCHEMA_VERSION};

/// One frame size and the iceoryx2 service its frames travel on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FrameSize {
    width: u32,
    height: u32,
    service: &'static str,
}

impl FrameSize {
    /// RGB8 bytes of one frame.
    fn bytes(&self) -> usize {
        self.width as usize * self.height as usize * ImageEncoding::Rgb8.bytes_per_pixel()
    }

    /// The frame service: the camera's QoS, sized for this frame.
    fn spec(&self) -> ServiceSpec {
        ServiceSpec {
            name: self.service,
            max_slice_len: self.bytes(),
            ..CAMERA_FRAMES
        }
    }

    fn label(&self) -> String {
        format!("{}x{}", self.width, self.height)
    }
}

/// The sizes measured; 640×480 is the HSR hand camera.
const SIZES: [FrameSize; 6] = [
    FrameSize {
        width: 64,
        height: 48,
        service: "dlograsp-bench/frames/64x48",
    },
    FrameSize {
        width: 160,
        height: 120,
        service: "dlograsp-bench/frames/160x120",
    },
    FrameSize {
        width: 320,
        height: 240,
        service: "dlograsp-bench/frames/320x240",
    },
    FrameSize {
        width: 640,
        height: 480,
        service: "dlograsp-bench/frames/640x480",
    },
    FrameSize {
        width: 1280,
        height: 960,
        service: "dlograsp-bench/frames/1280x960",
    },
    FrameSize {
        width: 1920,
        height: 1080,
        service: "dlograsp-bench/frames/1920x1080",
    },
];

/// The consumer's acknowledgements (one per frame, carrying the latency it measured).
const ACKS: ServiceSpec = ServiceSpec {
    name: "dlograsp-bench/frames/ack",
    max_publishers: 1,
    max_subscribers: 1,
    history_size: 0,
    subscriber_max_buffer_size: 2,
    max_slice_len: 0,
};

/// How long either side waits for the other before it gives up (start-up included).
const PEER_TIMEOUT: Duration = Duration::from_secs(30);
/// Empty polls between two looks at the peer process and the deadline.
const POLLS_PER_CHECK: u32 = 4096;

/// What one run measures.
#[derive(Debug, Clone)]
struct Plan {
    sizes: Vec<FrameSize>,
    warmup: usize,
    iterations: usize,
}

impl Plan {
    /// Frames sent per (transport, size): warm-up plus recorded.
    fn frames(&self) -> usize {
        self.warmup + self.iterations
    }
}

/// The transports (and the producer-side parts of iceoryx2) that get a row in the CSV.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Transport {
    Iceoryx2,
    Iceoryx2Producer,
    Iceoryx2LoanSend,
    Iceoryx2Woken,
    Crossbeam,
    Memcpy,
}

const TRANSPORTS: [Transport; 6] = [
    Transport::Iceoryx2,
    Transport::Iceoryx2Woken,
    Transport::Iceoryx2Producer,
    Transport::Iceoryx2LoanSend,
    Transport::Crossbeam,
    Transport::Memcpy,
];

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::Iceoryx2Producer => "iceoryx2_producer",
            Transport::Iceoryx2LoanSend => "iceoryx2_loan_send",
            Transport::Iceoryx2Woken => "iceoryx2_woken",
            Transport::Crossbeam => "crossbeam",
            Transport::Memcpy => "memcpy",
        }
    }
}

/// The samples of one (transport, size).
#[derive(Debug)]
struct Measurement {
    transport: Transport,
    size: FrameSize,
    /// Recorded samples (warm-up excluded), nanoseconds.
    histogram: Histogram<u64>,
    /// The very first sample, before warm-up, nanoseconds.
    first_ns: Option<u64>,
}

impl Measurement {
    fn new(transport: Transport, size: FrameSize) -> anyhow::Result<Self> {
        // 1 ns to 60 s at 3 significant digits; anything slower saturates at 60 s.
        let histogram = Histogram::new_with_bounds(1, 60_000_000_000, 3)
            .context("cannot create an HDR histogram")?;
        Ok(Measurement {
            transport,
            size,
            histogram,
            first_ns: None,
        })
    }

    /// Records sample `index` of this (transport, size): the first one is kept aside, warm-up
    /// samples are dropped, the rest go into the histogram.
    fn record(&mut self, index: usize, warmup: usize, ns: u64) {
        if index == 0 {
            self.first_ns = Some(ns);
        }
        if index >= warmup {
            self.histogram.saturating_record(ns);
        }
    }

    fn quantile_us(&self, quantile: f64) -> f64 {
        self.histogram.value_at_quantile(quantile) as f64 / 1000.0
    }
}

/// The pattern every transport writes: cheap, and different for every frame.
#[inline(always)]
fn pattern(frame_id: u64, index: usize) -> u8 {
    (index as u8).wrapping_add(frame_id as u8)
}

fn fill(pixels: &mut [u8], frame_id: u64) {
    for (i, byte) in pixels.iter_mut().enumerate() {
        *byte = pattern(frame_id, i);
    }
}

/// Checks what a consumer may check without reading the frame: the header, the length, the
/// first and the last byte.
fn check_frame(header: &FrameHeader, pixels: &[u8], size: &FrameSize, frame_id: u64) -> bool {
    let last = pixels.len().wrapping_sub(1);
    header.frame_id == frame_id
        && header.width == size.width
        && header.height == size.height
        && header.payload_len() == Ok(pixels.len())
        && pixels.len() == size.bytes()
        && pixels.first() == Some(&pattern(frame_id, 0))
        && pixels.last() == Some(&pattern(frame_id, last))
}

/// The header the camera would send (the HSR hand camera's intrinsics, scaled to the size).
fn frame_header(size: &FrameSize, frame_id: u64) -> FrameHeader {
    let scale = f64::from(size.width) / 640.0;
    let camera = CameraIntrinsics {
        width: size.width,
        height: size.height,
        fx: 537.4 * scale,
        fy: 537.4 * scale,
        cx: (f64::from(size.width) - 1.0) / 2.0,
        cy: (f64::from(size.height) - 1.0) / 2.0,
        distortion: [0.0; 5],
    };
    let world_from_camera = Pose7 {
        translation: [0.5, 0.0, 0.9],
        rotation_xyzw: [1.0, 0.0, 0.0, 0.0],
    };
    FrameHeader::new(
        frame_id,
        0,
        size.width,
        size.height,
        ImageEncoding::Rgb8,
        world_from_camera,
        camera,
    )
}

// ---------------------------------------------------------------------------------------------
// iceoryx2, two processes
// ---------------------------------------------------------------------------------------------

/// The consumer's acknowledgement of one frame.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("dlograsp-bench/HandoffAck/v1")]
struct Ack {
    /// The frame acknowledged (unused in a [`AckStatus::Ready`] ack).
    frame_id: u64,
    /// `monotonic_ns()` at `receive()` minus the frame's `stamp_ns`.
    latency_ns: u64,
    /// An [`AckStatus`] value.
    status: u32,
    reserved: u32,
}

/// What an [`Ack`] says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
enum AckStatus {
    /// The consumer's ports exist; frames may come.
    Ready = 1,
    /// The frame arrived intact.
    Received = 2,
    /// The frame's header, length, first or last byte was not what was sent.
    Corrupt = 3,
    /// The frame was stamped after the consumer received it (clocks disagree).
    StampInFuture = 4,
}

impl Ack {
    fn new(status: AckStatus, frame_id: u64, latency_ns: u64) -> Self {
        Ack {
            frame_id,
            latency_ns,
            status: status as u32,
            reserved: 0,
        }
    }
}

type FramePublisher = Publisher<ipc::Service, [u8], FrameHeader>;
type FrameSubscriber = Subscriber<ipc::Service, [u8], FrameHeader>;
type AckPublisher = Publisher<ipc::Service, Ack, ()>;
type AckSubscriber = Subscriber<ipc::Service, Ack, ()>;

/// What the consumer process is told on its command line.
#[derive(Debug, Clone, PartialEq, Eq)]
struct ConsumerPlan {
    prefix: String,
    /// Sizes in the order the producer sends them, with the number of frames of each.
    frames: Vec<(FrameSize, usize)>,
}

impl ConsumerPlan {
    /// The arguments after `--consumer`.
    fn to_args(&self) -> Vec<String> {
        let frames: Vec<String> = self
            .frames
            .iter()
            .map(|(size, count)| format!("{}:{count}", size.label()))
            .collect();
        vec![
            "--prefix".to_string(),
            self.prefix.clone(),
            "--frames".to_string(),
            frames.join(","),
        ]
    }

    fn parse(args: &[String]) -> anyhow::Result<Self> {
        let mut prefix = None;
        let mut frames = Vec::new();
        let mut it = args.iter();
        while let Some(arg) = it.next() {
            let mut value = || {
                it.next()
                    .ok_or_else(|| anyhow!("consumer: `{arg}` needs a value"))
            };
            match arg.as_str() {
                "--prefix" => prefix = Some(value()?.clone()),
                "--frames" => {
                    for item in value()?.split(',') {
                        let (label, count) = item
                            .split_once(':')
                            .ok_or_else(|| anyhow!("consumer: `{item}` is not WxH:COUNT"))?;
                        let size = SIZES
                            .iter()
                            .find(|s| s.label() == label)
                            .ok_or_else(|| anyhow!("consumer: unknown frame size `{label}`"))?;
                        let count = count
                            .parse()
                            .with_context(|| format!("consumer: bad count in `{item}`"))?;
                        frames.push((*size, count));
                    }
                }
                other => bail!("consumer: unknown argument `{other}`"),
            }
        }
        Ok(ConsumerPlan {
            prefix: prefix.ok_or_else(|| anyhow!("consumer: --prefix is missing"))?,
            frames,
        })
    }
}

/// The consumer process: opens every frame service, acknowledges readiness, then receives and
/// acknowledges every planned frame. Leaves early, with an error, when the producer process is
/// gone or nothing arrives for [`PEER_TIMEOUT`].
fn run_consumer(plan: &ConsumerPlan) -> anyhow::Result<()> {
    let parent = std::os::unix::process::parent_id();
    let node = GraphNode::new(&plan.prefix, "handoff-consumer")?;
    let acks = services::open_fixed::<Ack, _>(&node.node, &ACKS, SCHEMA_VERSION)?;
    let ack_publisher: AckPublisher = acks
        .publisher_builder()
        .create()
        .map_err(|e| anyhow!("consumer: cannot create the ack publisher: {e:?}"))?;
    let mut subscribers = Vec::with_capacity(plan.frames.len());
    for (size, _) in &plan.frames {
        let service =
            services::open_slice::<u8, FrameHeader, _>(&node.node, &size.spec(), SCHEMA_VERSION)?;
        let subscriber: FrameSubscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("consumer: cannot subscribe to {}: {e:?}", size.service))?;
        let wake = WakeOn::new(&node, &size.spec()).map_err(|e| anyhow!("consumer: {e}"))?;
        subscribers.push((service, subscriber, wake));
    }
    send_ack(&ack_publisher, Ack::new(AckStatus::Ready, 0, 0))?;

    for ((size, count), (_, subscriber, wake)) in plan.frames.iter().zip(&subscribers) {
        for frame_id in 0..*count as u64 {
            // The second half of each size's frames is waited for on the wake-up event.
            let woken = frame_id >= *count as u64 / 2;
            let deadline = Deadline::after(PEER_TIMEOUT);
            let mut polls = 0u32;
            let sample = loop {
                if let Some(sample) = subscriber
                    .receive()
                    .map_err(|e| anyhow!("consumer: receive on {}: {e:?}", size.service))?
                {
                    break sample;
                }
                if woken {
                    wake.wait(PEER_TIMEOUT)
                        .map_err(|e| anyhow!("consumer: {e}"))?;
                    polls = POLLS_PER_CHECK - 1;
                }
                polls += 1;
                if polls == POLLS_PER_CHECK {
                    polls = 0;
                    ensure!(
                        std::os::unix::process::parent_id() == parent,
                        "consumer: the producer process is gone"
                    );
                    ensure!(!stop::requested(), "consumer: stopped by a signal");
                    ensure!(
                        !deadline.passed(),
                        "consumer: no frame {frame_id} of {} within {PEER_TIMEOUT:?}",
                        size.label()
                    );
                }
                std::hint::spin_loop();
            };
            let received_ns = monotonic_ns();
            let header = *sample.user_header();
            let ack = match received_ns.checked_sub(header.stamp_ns) {
                None => Ack::new(AckStatus::StampInFuture, frame_id, 0),
                Some(_) if !check_frame(&header, sample.payload(), size, frame_id) => {
                    Ack::new(AckStatus::Corrupt, frame_id, 0)
                }
                Some(latency_ns) => Ack::new(AckStatus::Received, frame_id, latency_ns),
            };
            // Give the chunk back before the producer loans the next one.
            drop(sample);
            send_ack(&ack_publisher, ack)?;
        }
    }
    Ok(())
}

fn send_ack(publisher: &AckPublisher, ack: Ack) -> anyhow::Result<()> {
    publisher
        .loan_uninit()
        .map_err(|e| anyhow!("consumer: cannot loan an ack: {e:?}"))?
        .write_payload(ack)
        .send()
        .map_err(|e| anyhow!("consumer: cannot send an ack: {e:?}"))?;
    Ok(())
}

/// The consumer process while it runs; killed (and reaped) if dropped before it exited.
struct ConsumerProcess {
    child: Option<Child>,
}

impl ConsumerProcess {
    /// Returns an error when the consumer has already exited (successfully or not).
    fn check_alive(&mut self) -> anyhow::Result<()> {
        if let Some(child) = self.child.as_mut() {
            if let Some(status) = child.try_wait().context("cannot poll the consumer")? {
                self.child = None;
                bail!("the consumer process exited early ({status})");
            }
        }
        Ok(())
    }

    /// Waits for the consumer to exit by itself and returns an error unless it succeeded.
    fn finish(mut self) -> anyhow::Result<()> {
        let Some(mut child) = self.child.take() else {
            return Ok(());
        };
        let deadline = Deadline::after(PEER_TIMEOUT);
        loop {
            if let Some(status) = child.try_wait().context("cannot poll the consumer")? {
                ensure!(status.success(), "the consumer process failed ({status})");
                return Ok(());
            }
            if deadline.passed() {
                let _ = child.kill();
                let _ = child.wait();
                bail!("the consumer process did not exit within {PEER_TIMEOUT:?}");
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Drop for ConsumerProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Waits for the next ack, checking the consumer process and the deadline now and then.
fn wait_ack(
    subscriber: &AckSubscriber,
    consumer: &mut ConsumerProcess,
    what: &dyn Fn() -> String,
) -> anyhow::Result<Ack> {
    let deadline = Deadline::after(PEER_TIMEOUT);
    let mut polls = 0u32;
    loop {
        if let Some(sample) = subscriber
            .receive()
            .map_err(|e| anyhow!("receive of an ack: {e:?}"))?
        {
            return Ok(*sample.payload());
        }
        polls += 1;
        if polls == POLLS_PER_CHECK {
            polls = 0;
            consumer.check_alive()?;
            ensure!(!stop::requested(), "stopped by a signal");
            ensure!(
                !deadline.passed(),
                "no ack for {} within {PEER_TIMEOUT:?}",
                what()
            );
        }
        std::hint::spin_loop();
    }
}

/// Builds the command that starts the consumer process with the given `--consumer` arguments.
type ConsumerCommand<'a> = &'a dyn Fn(&[String]) -> Command;

/// Measures the iceoryx2 hand-off for every size of `plan`, with the consumer process started
/// by `command`: four measurements per size (`iceoryx2`, `iceoryx2_producer`,
/// `iceoryx2_loan_send` from the first `plan.frames()` frames, the consumer spinning;
/// `iceoryx2_woken` from as many more, the consumer blocked on the wake-up event).
fn measure_iceoryx2(
    plan: &Plan,
    prefix: &str,
    command: ConsumerCommand<'_>,
) -> anyhow::Result<Vec<Measurement>> {
    let node = GraphNode::new(prefix, "handoff-producer")?;
    let acks = services::create_fixed::<Ack, _>(&node.node, &ACKS, SCHEMA_VERSION)?;
    let ack_subscriber: AckSubscriber = acks
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow!("cannot subscribe to the acks: {e:?}"))?;
    // Every port exists before the consumer starts: it opens them all and then says ready.
    let mut frames = Vec::with_capacity(plan.sizes.len());
    for size in &plan.sizes {
        let spec = size.spec();
        let service =
            services::create_slice::<u8, FrameHeader, _>(&node.node, &spec, SCHEMA_VERSION)?;
        let publisher: FramePublisher = service
            .publisher_builder()
            .initial_max_slice_len(spec.max_slice_len)
            .create()
            .map_err(|e| anyhow!("cannot create the publisher of {}: {e:?}", size.service))?;
        let notify = Notify::new(&node, &spec).map_err(|e| anyhow!(e))?;
        frames.push((*size, service, publisher, notify));
    }

    let consumer_plan = ConsumerPlan {
        prefix: prefix.to_string(),
        frames: plan.sizes.iter().map(|s| (*s, 2 * plan.frames())).collect(),
    };
    let child = command(&consumer_plan.to_args())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .context("cannot start the consumer process")?;
    let mut consumer = ConsumerProcess { child: Some(child) };
    let ready = wait_ack(&ack_subscriber, &mut consumer, &|| {
        "the consumer's start".to_string()
    })?;
    ensure!(
        ready.status == AckStatus::Ready as u32,
        "the consumer's first ack is not `ready` but status {}",
        ready.status
    );

    let mut results = Vec::with_capacity(4 * plan.sizes.len());
    for (size, _service, publisher, notify) in &frames {
        let mut handoff = Measurement::new(Transport::Iceoryx2, *size)?;
        let mut producer = Measurement::new(Transport::Iceoryx2Producer, *size)?;
        let mut loan_send = Measurement::new(Transport::Iceoryx2LoanSend, *size)?;
        let mut woken = Measurement::new(Transport::Iceoryx2Woken, *size)?;
        let bytes = size.bytes();
        for frame in 0..2 * plan.frames() {
            let frame_id = frame as u64;
            let (woken_half, index) = (frame >= plan.frames(), frame % plan.frames());
            let loan_ns = monotonic_ns();
            let mut sample = publisher
                .loan_slice_uninit(bytes)
                .map_err(|e| anyhow!("loan of {} bytes: {e:?}", bytes))?;
            let loaned_ns = monotonic_ns();
            *sample.user_header_mut() = frame_header(size, frame_id);
            let mut sample = sample.write_from_fn(|i| pattern(frame_id, i));
            let stamp_ns = monotonic_ns();
            sample.user_header_mut().stamp_ns = stamp_ns;
            sample.send().map_err(|e| anyhow!("send: {e:?}"))?;
            if woken_half {
                notify.notify();
            }
            let sent_ns = monotonic_ns();

            let ack = wait_ack(&ack_subscriber, &mut consumer, &|| {
                format!("frame {frame_id} of {}", size.label())
            })?;
            ensure!(
                ack.frame_id == frame_id,
                "ack for frame {} of {} while waiting for frame {frame_id}",
                ack.frame_id,
                size.label()
            );
            match ack.status {
                s if s == AckStatus::Received as u32 => {}
                s if s == AckStatus::Corrupt as u32 => bail!(
                    "frame {frame_id} of {} arrived with another header, length or bytes",
                    size.label()
                ),
                s if s == AckStatus::StampInFuture as u32 => bail!(
                    "frame {frame_id} of {} was received before it was stamped",
                    size.label()
                ),
                s => bail!("unexpected ack status {s}"),
            }
            if woken_half {
                woken.record(index, plan.warmup, ack.latency_ns);
                continue;
            }
            handoff.record(index, plan.warmup, ack.latency_ns);
            producer.record(index, plan.warmup, sent_ns - loan_ns);
            loan_send.record(
                index,
                plan.warmup,
                (loaned_ns - loan_ns) + (sent_ns - stamp_ns),
            );
        }
        results.extend([handoff, producer, loan_send, woken]);
    }
    consumer.finish()?;
    Ok(results)
}

// ---------------------------------------------------------------------------------------------
// crossbeam-channel, two threads
// ---------------------------------------------------------------------------------------------

/// A frame as it travels through the channel: the header and the pixels' box (not the pixels).
struct Frame {
    header: FrameHeader,
    pixels: Box<[u8]>,
}

/// What the consumer thread gives back: the frame (for the pool) and the latency it measured,
/// or `None` when the frame was not intact or stamped in the future.
type Returned = (Frame, Option<u64>);

/// Measures the crossbeam hand-off of one size.
fn measure_crossbeam(size: FrameSize, warmup: usize, frames: usize) -> anyhow::Result<Measurement> {
    const POOL: usize = 2;
    let mut measurement = Measurement::new(Transport::Crossbeam, size)?;
    let (frame_tx, frame_rx) = crossbeam_channel::bounded::<Frame>(1);
    let (return_tx, return_rx) = crossbeam_channel::bounded::<Returned>(POOL);
    let mut pool: Vec<Frame> = (0..POOL)
        .map(|_| Frame {
            header: frame_header(&size, 0),
            pixels: vec![0u8; size.bytes()].into_boxed_slice(),
        })
        .collect();

    let consumer = std::thread::Builder::new()
        .name("handoff-consumer".to_string())
        .spawn(move || {
            let mut frame_id = 0u64;
            loop {
                match frame_rx.try_recv() {
                    Ok(frame) => {
                        let received_ns = monotonic_ns();
                        let intact = check_frame(&frame.header, &frame.pixels, &size, frame_id);
                        let latency = received_ns
                            .checked_sub(frame.header.stamp_ns)
                            .filter(|_| intact);
                        frame_id += 1;
                        if return_tx.send((frame, latency)).is_err() {
                            return;
                        }
                    }
                    Err(crossbeam_channel::TryRecvError::Empty) => std::hint::spin_loop(),
                    Err(crossbeam_channel::TryRecvError::Disconnected) => return,
                }
            }
        })
        .context("cannot start the crossbeam consumer thread")?;

    let result = (|| {
        for index in 0..frames {
            let frame_id = index as u64;
            let mut frame = pool
                .pop()
                .ok_or_else(|| anyhow!("the frame pool is empty"))?;
            frame.header = frame_header(&size, frame_id);
            fill(&mut frame.pixels, frame_id);
            frame.header.stamp_ns = monotonic_ns();
            frame_tx
                .send(frame)
                .map_err(|_| anyhow!("the crossbeam consumer thread is gone"))?;
            // One frame in flight: wait until the consumer hands the frame back.
            let (frame, latency) = loop {
                match return_rx.try_recv() {
                    Ok(returned) => break returned,
                    Err(crossbeam_channel::TryRecvError::Empty) => std::hint::spin_loop(),
                    Err(crossbeam_channel::TryRecvError::Disconnected) => {
                        bail!("the crossbeam consumer thread is gone")
                    }
                }
            };
            pool.push(frame);
            let latency = latency.ok_or_else(|| {
                anyhow!(
                    "crossbeam frame {frame_id} of {} arrived damaged or before its stamp",
                    size.label()
                )
            })?;
            measurement.record(index, warmup, latency);
        }
        Ok(())
    })();
    drop(frame_tx);
    consumer
        .join()
        .map_err(|_| anyhow!("the crossbeam consumer thread panicked"))?;
    result.map(|()| measurement)
}

// ---------------------------------------------------------------------------------------------
// memcpy
// ---------------------------------------------------------------------------------------------

/// Measures `copy_from_slice` of a freshly written frame into a preallocated buffer.
fn measure_memcpy(size: FrameSize, warmup: usize, frames: usize) -> anyhow::Result<Measurement> {
    let mut measurement = Measurement::new(Transport::Memcpy, size)?;
    let mut source = vec![0u8; size.bytes()];
    let mut target = vec![0u8; size.bytes()];
    for index in 0..frames {
        let frame_id = index as u64;
        fill(&mut source, frame_id);
        let start_ns = monotonic_ns();
        target.copy_from_slice(std::hint::black_box(&source));
        std::hint::black_box(&mut target);
        let end_ns = monotonic_ns();
        ensure!(
            target.last() == Some(&pattern(frame_id, target.len() - 1)),
            "memcpy lost bytes"
        );
        measurement.record(index, warmup, end_ns - start_ns);
    }
    Ok(measurement)
}

// ---------------------------------------------------------------------------------------------
// The run
// ---------------------------------------------------------------------------------------------

/// Every measurement of `plan`: iceoryx2 (all sizes, one consumer process), then crossbeam and
/// memcpy per size.
fn run_all(
    plan: &Plan,
    prefix: &str,
    command: ConsumerCommand<'_>,
) -> anyhow::Result<Vec<Measurement>> {
    let mut results = measure_iceoryx2(plan, prefix, command)?;
    for size in &plan.sizes {
        results.push(measure_crossbeam(*size, plan.warmup, plan.frames())?);
    }
    for size in &plan.sizes {
        results.push(measure_memcpy(*size, plan.warmup, plan.frames())?);
    }
    Ok(results)
}

/// Removes the run's prefix and returns what could not be removed.
fn clean_prefix(prefix: &str) -> Vec<PathBuf> {
    if let Err(e) = graph::cleanup(prefix) {
        eprintln!("warning: cleaning up prefix `{prefix}` failed: {e}");
    }
    graph::leftovers(prefix)
}

fn find<'a>(
    results: &'a [Measurement],
    transport: Transport,
    size: &FrameSize,
) -> Option<&'a Measurement> {
    results
        .iter()
        .find(|m| m.transport == transport && m.size == *size)
}

fn table(plan: &Plan, results: &[Measurement]) -> String {
    let mut out = String::new();
    let _ = write!(out, "{:>10} {:>8}", "size", "bytes");
    for transport in TRANSPORTS {
        let _ = write!(out, " {:>20}", transport.name());
    }
    out.push('\n');
    let _ = write!(out, "{:>10} {:>8}", "", "");
    for _ in TRANSPORTS {
        let _ = write!(out, " {:>20}", "p50 / p99 µs");
    }
    out.push('\n');
    for size in &plan.sizes {
        let _ = write!(out, "{:>10} {:>8}", size.label(), size.bytes());
        for transport in TRANSPORTS {
            match find(results, transport, size) {
                Some(m) => {
                    let _ = write!(
                        out,
                        " {:>9.2} / {:>8.2}",
                        m.quantile_us(0.5),
                        m.quantile_us(0.99)
                    );
                }
                None => {
                    let _ = write!(out, " {:>20}", "-");
                }
            }
        }
        out.push('\n');
    }
    out.push_str("\nfirst frame (before warm-up), µs:\n");
    for size in &plan.sizes {
        let _ = write!(out, "{:>10} {:>8}", size.label(), "");
        for transport in TRANSPORTS {
            match find(results, transport, size).and_then(|m| m.first_ns) {
                Some(ns) => {
                    let _ = write!(out, " {:>20.2}", ns as f64 / 1000.0);
                }
                None => {
                    let _ = write!(out, " {:>20}", "-");
                }
            }
        }
        out.push('\n');
    }
    out
}

fn csv(results: &[Measurement]) -> String {
    let mut out = String::from("transport,width,height,bytes,count,p50_us,p99_us,max_us\n");
    for m in results {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{:.3},{:.3},{:.3}",
            m.transport.name(),
            m.size.width,
            m.size.height,
            m.size.bytes(),
            m.histogram.len(),
            m.quantile_us(0.5),
            m.quantile_us(0.99),
            m.histogram.max() as f64 / 1000.0
        );
    }
    out
}

/// Command-line options of the producer.
#[derive(Debug)]
struct Options {
    out: PathBuf,
    iterations: usize,
    warmup: usize,
}

/// The workspace root: cargo runs a benchmark in its package's directory (`dlo-ipc/`), so a
/// relative `--out` is taken from here, where `cargo bench` is typed.
fn workspace_root() -> &'static Path {
    let package = Path::new(env!("CARGO_MANIFEST_DIR"));
    package.parent().unwrap_or(package)
}

fn parse_options(args: &[String]) -> anyhow::Result<Options> {
    let mut options = Options {
        out: PathBuf::from("out/handoff"),
        iterations: 2000,
        warmup: 200,
    };
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value = || it.next().ok_or_else(|| anyhow!("`{arg}` needs a value"));
        match arg.as_str() {
            "--out" => options.out = PathBuf::from(value()?),
            "--iterations" => {
                options.iterations = value()?
                    .parse()
                    .context("--iterations needs a positive whole number")?;
                ensure!(options.iterations > 0, "--iterations must be at least 1");
            }
            "--warmup" => {
                options.warmup = value()?.parse().context("--warmup needs a whole number")?;
            }
            "-h" | "--help" => {
                println!(
                    "usage: cargo bench -p dlo-ipc --bench handoff -- \
                     [--out DIR] [--iterations N] [--warmup N]\n\
                     Measures the camera-frame hand-off over iceoryx2 (two processes), \
                     crossbeam-channel (two threads) and memcpy; writes DIR/handoff.csv \
                     (a relative DIR is taken from the workspace root)."
                );
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}` (try --help)"),
        }
    }
    options.out = workspace_root().join(&options.out);
    Ok(options)
}

/// Starts this program again as the consumer process, with the given `--consumer` arguments.
fn self_as_consumer() -> anyhow::Result<impl Fn(&[String]) -> Command> {
    let exe = std::env::current_exe().context("cannot find this program to start the consumer")?;
    Ok(move |args: &[String]| {
        let mut command = Command::new(&exe);
        command.arg("--consumer").args(args);
        command
    })
}

fn run_producer(options: &Options) -> anyhow::Result<()> {
    let plan = Plan {
        sizes: SIZES.to_vec(),
        warmup: options.warmup,
        iterations: options.iterations,
    };
    let command = self_as_consumer()?;
    let prefix = format!("dlob_{}_", std::process::id());
    let results = run_all(&plan, &prefix, &command);
    let leftovers = clean_prefix(&prefix);
    if !leftovers.is_empty() {
        eprintln!(
            "warning: prefix `{prefix}` left {} file(s) behind: {leftovers:?}",
            leftovers.len()
        );
    }
    let results = results?;

    println!(
        "frame hand-off, {} recorded frames per transport and size after {} warm-up frames\n",
        plan.iterations, plan.warmup
    );
    print!("{}", table(&plan, &results));
    write_csv(&options.out, &results)
}

fn write_csv(dir: &Path, results: &[Measurement]) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join("handoff.csv");
    std::fs::write(&path, csv(results))
        .with_context(|| format!("cannot write {}", path.display()))?;
    println!("\nwrote {}", path.display());
    Ok(())
}

/// `--consumer …`: the consumer process; with `--bench` (what `cargo bench` passes): the
/// benchmark; otherwise (what `cargo test` runs): the smoke tests.
fn main() -> anyhow::Result<()> {
    stop::install().map_err(|e| anyhow!(e))?;
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.first().map(String::as_str) == Some("--consumer") {
        return run_consumer(&ConsumerPlan::parse(&args[1..])?);
    }
    if args.iter().any(|a| a == "--bench") {
        let options: Vec<String> = args.into_iter().filter(|a| a != "--bench").collect();
        return run_producer(&parse_options(&options)?);
    }
    smoke::run(&args)
}

/// The smoke tests `cargo test` runs, with a minimal test runner: this target has no libtest
/// harness (`harness = false`, so that `cargo bench` runs `main`).
mod smoke {
    use super::*;

    /// One smoke test: passes when it returns `Ok`.
    type Test = fn() -> anyhow::Result<()>;

    /// The tests, by name.
    const TESTS: [(&str, Test); 2] = [
        (
            "every_transport_delivers_every_frame",
            every_transport_delivers_every_frame,
        ),
        (
            "the_consumer_plan_survives_its_command_line",
            the_consumer_plan_survives_its_command_line,
        ),
    ];

    /// Which tests to run, from the test harness' command line: names to match (substrings, or
    /// whole names with `--exact`), `--skip NAME`, `--list`; `--ignored` selects none (no test
    /// here is ignored); other options are accepted and have no effect.
    #[derive(Debug, Default)]
    struct Selection {
        filters: Vec<String>,
        skip: Vec<String>,
        exact: bool,
        ignored: bool,
        list: bool,
    }

    impl Selection {
        fn parse(args: &[String]) -> Self {
            /// libtest options that take a value (when not given as `--option=value`).
            const WITH_VALUE: [&str; 6] = [
                "--test-threads",
                "--color",
                "--format",
                "--logfile",
                "--shuffle-seed",
                "-Z",
            ];
            let mut selection = Self::default();
            let mut it = args.iter();
            while let Some(arg) = it.next() {
                match arg.as_str() {
                    "--skip" => selection.skip.extend(it.next().cloned()),
                    "--exact" => selection.exact = true,
                    "--ignored" => selection.ignored = true,
                    "--list" => selection.list = true,
                    option if WITH_VALUE.contains(&option) => {
                        it.next();
                    }
                    option if option.starts_with('-') => {}
                    filter => selection.filters.push(filter.to_string()),
                }
            }
            selection
        }

        fn selects(&self, name: &str) -> bool {
            let matches = |pattern: &String| {
                if self.exact {
                    name == pattern
                } else {
                    name.contains(pattern.as_str())
                }
            };
            !self.ignored
                && (self.filters.is_empty() || self.filters.iter().any(matches))
                && !self.skip.iter().any(|s| name.contains(s.as_str()))
        }
    }

    /// Runs the selected tests, printing a line per test as libtest does; fails if one failed.
    pub(super) fn run(args: &[String]) -> anyhow::Result<()> {
        let selection = Selection::parse(args);
        let selected: Vec<_> = TESTS
            .iter()
            .filter(|(name, _)| selection.selects(name))
            .collect();
        if selection.list {
            for (name, _) in &selected {
                println!("{name}: test");
            }
            return Ok(());
        }
        println!("\nrunning {} tests", selected.len());
        let mut failed = Vec::new();
        for (name, test) in &selected {
            match test() {
                Ok(()) => println!("test {name} ... ok"),
                Err(e) => {
                    println!("test {name} ... FAILED\n{e:#}");
                    failed.push(*name);
                }
            }
        }
        let passed = selected.len() - failed.len();
        if failed.is_empty() {
            println!("\ntest result: ok. {passed} passed; 0 failed\n");
            Ok(())
        } else {
            println!(
                "\ntest result: FAILED. {passed} passed; {} failed\n",
                failed.len()
            );
            bail!("failed: {}", failed.join(", "))
        }
    }

    /// A few frames at two sizes over every transport, the consumer process included.
    fn every_transport_delivers_every_frame() -> anyhow::Result<()> {
        let plan = Plan {
            sizes: vec![SIZES[0], SIZES[1]],
            warmup: 2,
            iterations: 3,
        };
        let command = self_as_consumer()?;
        let prefix = format!("dlob_{}_smoke_", std::process::id());
        let results = run_all(&plan, &prefix, &command);
        let leftovers = clean_prefix(&prefix);
        let results = results?;
        ensure!(leftovers.is_empty(), "{leftovers:?}");

        ensure!(results.len() == TRANSPORTS.len() * plan.sizes.len());
        for size in &plan.sizes {
            for transport in TRANSPORTS {
                let m = find(&results, transport, size)
                    .ok_or_else(|| anyhow!("no {} for {}", transport.name(), size.label()))?;
                let what = format!("{} {}", transport.name(), size.label());
                ensure!(
                    m.histogram.len() == 3,
                    "{what}: {} samples",
                    m.histogram.len()
                );
                ensure!(m.histogram.min() > 0, "{what}: a zero sample");
                ensure!(
                    m.first_ns.is_some_and(|ns| ns > 0),
                    "{what}: no first frame"
                );
            }
        }
        let csv = csv(&results);
        ensure!(csv.lines().count() == 1 + results.len(), "{csv}");
        ensure!(csv.contains("\niceoryx2,64,48,9216,3,"), "{csv}");
        Ok(())
    }

    fn the_consumer_plan_survives_its_command_line() -> anyhow::Result<()> {
        let plan = ConsumerPlan {
            prefix: "dlob_1_".to_string(),
            frames: vec![(SIZES[3], 2200), (SIZES[5], 700)],
        };
        ensure!(ConsumerPlan::parse(&plan.to_args())? == plan);
        ensure!(ConsumerPlan::parse(&["--frames".to_string(), "7x7:1".to_string()]).is_err());
        Ok(())
    }
}
