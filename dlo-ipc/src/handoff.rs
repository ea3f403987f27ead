//! The iceoryx2 frame hand-off between two processes, as the benchmarks measure it: a camera
//! frame (RGB8 pixels behind a real [`FrameHeader`]) from a producer to a consumer process.
//! `dlo-ipc`'s `handoff` benchmark and the ros-adapter's `transport` benchmark (TCPROS next to
//! iceoryx2) both call it, so both measure the same thing.
//!
//! The producer ([`measure_iceoryx2`]) creates one service per frame size, starts the consumer
//! process (a benchmark starts itself again: its `main` hands `--consumer ARGS` to
//! [`ConsumerPlan::parse`] and [`run_consumer`]), and sends one frame at a time: it waits until
//! the consumer has acknowledged a frame before it writes the next, so no number contains
//! queueing. Every stamp is [`monotonic_ns`] (`CLOCK_MONOTONIC`, the same clock in both
//! processes). Per frame it records:
//!
//! * `handoff_ns` — from the stamp right before `send()` (the loan filled, its header written)
//!   to the stamp right after `receive()` returned the sample in the consumer, which polls
//!   (one `receive()` per spin);
//! * `producer_ns` — the producer's whole cost: `loan_slice_uninit`, writing header and pixels,
//!   `send()`;
//! * `loan_send_ns` — the same without the write;
//! * `woken_ns` — the hand-off as the graph's processes did it before the spin: as many
//!   frames again, the consumer blocked on the service's wake-up event ([`crate::WakeOn`],
//!   spin zero) and the producer notifying it after `send()`;
//! * `spun_ns` — as many frames again, the consumer waiting as the graph's processes do now:
//!   polling the wake-up event for the plan's spin ([`ConsumerPlan::spin`], by default
//!   [`crate::wake::DEFAULT_SPIN`]) before it blocks. The producer writes each frame after the
//!   consumer's acknowledgement of the previous one, so whether a frame comes within the spin
//!   depends on how long its write takes (tens of µs at 640 × 480, more at larger sizes).
//! * `idle_ns` — as many frames again, waited for as `spun_ns`, but the producer pauses
//!   [`IDLE_GAP`] (the frame's production) after each acknowledgement before it loans the
//!   next frame, so the consumer has blocked in the kernel when the frame comes: the graph's
//!   frames, which come tens of milliseconds apart.
//! * `announced_ns` — as `idle_ns`, with the producer announcing each frame
//!   ([`crate::Notify::announce`]) before its production, as the graph's camera does: the
//!   consumer learns the delay from announcement to frame and polls for the frame from shortly
//!   before it is due (`crate::wake`, "An announced publication").
//!
//! The consumer checks each frame's header, length, first and last byte (never the whole
//! frame) and exits when it has acknowledged every frame, when the producer is gone, or after
//! [`PEER_TIMEOUT`].

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_schema::services::{self, ServiceSpec, CAMERA_FRAMES};
use shm_schema::{
    CameraIntrinsics, FrameHeader, ImageEncoding, Pose7, SchemaError, SCHEMA_VERSION,
};

use crate::{
    monotonic_ns, stop, Deadline, GraphError, GraphNode, Notify, PortError, WakeError, WakeOn,
};

/// One frame size and the iceoryx2 service its frames travel on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameSize {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// The service its frames travel on.
    pub service: &'static str,
}

impl FrameSize {
    /// RGB8 bytes of one frame.
    pub fn bytes(&self) -> usize {
        self.width as usize * self.height as usize * ImageEncoding::Rgb8.bytes_per_pixel()
    }

    /// The frame service: the camera's QoS, sized for this frame.
    pub fn spec(&self) -> ServiceSpec {
        ServiceSpec {
            name: self.service,
            max_slice_len: self.bytes(),
            ..CAMERA_FRAMES
        }
    }

    /// `WxH`.
    pub fn label(&self) -> String {
        format!("{}x{}", self.width, self.height)
    }
}

/// The sizes the benchmarks know; 640×480 (index [`HSR_HAND_CAMERA`]) is the HSR hand camera.
pub const SIZES: [FrameSize; 6] = [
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

/// The index of the HSR hand camera's 640×480 in [`SIZES`].
pub const HSR_HAND_CAMERA: usize = 3;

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
pub const PEER_TIMEOUT: Duration = Duration::from_secs(30);
/// Empty polls between two looks at the peer process and the deadline.
const POLLS_PER_CHECK: u32 = 4096;

/// The producer's pause before each frame of the `idle` and `announced` parts (the frame's
/// production): longer than any spin ([`crate::wake::MAX_SPIN`]), so the consumer has blocked
/// when the frame comes, unless it expects the frame.
pub const IDLE_GAP: Duration = Duration::from_millis(2);

/// The parts of a size's frames, in the order they are sent; each part is one count of frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    /// The consumer polls its subscriber.
    Polled,
    /// The consumer blocks on the wake-up event at once.
    Woken,
    /// The consumer spins first, the producer sends the next frame when it has written it.
    Spun,
    /// The consumer spins first, the producer pauses [`IDLE_GAP`] before each frame.
    Idle,
    /// As [`Part::Idle`], the producer announcing each frame before its pause.
    Announced,
}

const PARTS: [Part; 5] = [
    Part::Polled,
    Part::Woken,
    Part::Spun,
    Part::Idle,
    Part::Announced,
];

impl Part {
    /// The part frame `index` of `per_part` frames per part belongs to.
    fn of(index: usize, per_part: usize) -> Part {
        PARTS[(index / per_part.max(1)).min(PARTS.len() - 1)]
    }
}

/// The hand-off failed.
#[derive(Debug, thiserror::Error)]
pub enum HandoffError {
    /// The benchmark's node could not be created (see [`GraphError`]).
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// A service could not be created or opened: another benchmark runs on the same prefix?
    #[error(transparent)]
    Schema(#[from] SchemaError),
    /// A port could not be created or used.
    #[error(transparent)]
    Port(#[from] PortError),
    /// A wake-up event could not be set up or waited on.
    #[error(transparent)]
    Wake(#[from] WakeError),
    /// The consumer process could not be started, exited early or failed; its stderr says why.
    #[error("the consumer process: {0}")]
    Consumer(String),
    /// The peer did not answer within [`PEER_TIMEOUT`] (the machine is overloaded, or the peer
    /// hangs), or the run was stopped by a signal.
    #[error("{0}")]
    Peer(String),
    /// A frame arrived damaged, out of order or before its stamp: a bug in the transport or
    /// clocks that disagree.
    #[error("{0}")]
    Frame(String),
    /// The consumer's command line is not one [`ConsumerPlan::to_args`] writes.
    #[error("consumer: {0}")]
    Plan(String),
}

/// The pattern every frame is written with: cheap, and different for every frame.
#[inline(always)]
pub fn pattern(frame_id: u64, index: usize) -> u8 {
    (index as u8).wrapping_add(frame_id as u8)
}

/// Writes the pattern of `frame_id` into `pixels`.
pub fn fill(pixels: &mut [u8], frame_id: u64) {
    for (i, byte) in pixels.iter_mut().enumerate() {
        *byte = pattern(frame_id, i);
    }
}

/// Checks what a consumer may check without reading the frame: the header, the length, the
/// first and the last byte.
pub fn check_frame(header: &FrameHeader, pixels: &[u8], size: &FrameSize, frame_id: u64) -> bool {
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
pub fn frame_header(size: &FrameSize, frame_id: u64) -> FrameHeader {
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
pub struct ConsumerPlan {
    /// The run's iceoryx2 prefix.
    pub prefix: String,
    /// Sizes in the order the producer sends them, with the number of frames of each (a fifth
    /// of them for each part: polled, woken, spun, idle, announced).
    pub frames: Vec<(FrameSize, usize)>,
    /// The spin before blocking of the spun, idle and announced parts.
    pub spin: Duration,
}

impl ConsumerPlan {
    /// The arguments after `--consumer`.
    pub fn to_args(&self) -> Vec<String> {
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
            "--spin-ns".to_string(),
            self.spin.as_nanos().to_string(),
        ]
    }

    /// The plan from the arguments after `--consumer`.
    pub fn parse(args: &[String]) -> Result<Self, HandoffError> {
        let plan = |m: String| HandoffError::Plan(m);
        let mut prefix = None;
        let mut frames = Vec::new();
        let mut spin = crate::wake::DEFAULT_SPIN;
        let mut it = args.iter();
        while let Some(arg) = it.next() {
            let mut value = || {
                it.next()
                    .ok_or_else(|| plan(format!("`{arg}` needs a value")))
            };
            match arg.as_str() {
                "--prefix" => prefix = Some(value()?.clone()),
                "--frames" => {
                    for item in value()?.split(',') {
                        let (label, count) = item
                            .split_once(':')
                            .ok_or_else(|| plan(format!("`{item}` is not WxH:COUNT")))?;
                        let size = SIZES
                            .iter()
                            .find(|s| s.label() == label)
                            .ok_or_else(|| plan(format!("unknown frame size `{label}`")))?;
                        let count = count
                            .parse()
                            .map_err(|_| plan(format!("bad count in `{item}`")))?;
                        frames.push((*size, count));
                    }
                }
                "--spin-ns" => {
                    let ns = value()?;
                    spin = Duration::from_nanos(
                        ns.parse()
                            .map_err(|_| plan(format!("bad --spin-ns `{ns}`")))?,
                    );
                }
                other => return Err(plan(format!("unknown argument `{other}`"))),
            }
        }
        Ok(ConsumerPlan {
            prefix: prefix.ok_or_else(|| plan("--prefix is missing".into()))?,
            frames,
            spin,
        })
    }
}

/// The consumer process: opens every frame service, acknowledges readiness, then receives and
/// acknowledges every planned frame (the first fifth of each size's frames polled, the second
/// waited for on the wake-up event without a spin, the rest with the plan's spin: the spun,
/// idle and announced parts). Leaves early, with an error, when the producer process is gone
/// or nothing arrives for [`PEER_TIMEOUT`].
pub fn run_consumer(plan: &ConsumerPlan) -> Result<(), HandoffError> {
    let parent = std::os::unix::process::parent_id();
    let node = GraphNode::new(&plan.prefix, "handoff-consumer")?;
    let acks = services::open_fixed::<Ack, _>(&node.node, &ACKS, SCHEMA_VERSION)?;
    let ack_publisher: AckPublisher = acks
        .publisher_builder()
        .create()
        .map_err(|e| PortError::create(&ACKS, "publisher", e))?;
    let mut subscribers = Vec::with_capacity(plan.frames.len());
    for (size, _) in &plan.frames {
        let spec = size.spec();
        let service =
            services::open_slice::<u8, FrameHeader, _>(&node.node, &spec, SCHEMA_VERSION)?;
        let subscriber: FrameSubscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| PortError::create(&spec, "subscriber", e))?;
        let wake = WakeOn::new(&node, &spec)?.with_spin(plan.spin);
        subscribers.push((service, subscriber, wake));
    }
    send_ack(&ack_publisher, Ack::new(AckStatus::Ready, 0, 0))?;

    for ((size, count), (_, subscriber, wake)) in plan.frames.iter().zip(&subscribers) {
        let spec = size.spec();
        let per_part = *count / PARTS.len();
        for frame_id in 0..*count as u64 {
            let part = Part::of(frame_id as usize, per_part);
            let woken = part != Part::Polled;
            let deadline = Deadline::after(PEER_TIMEOUT);
            let mut polls = 0u32;
            let sample = loop {
                if let Some(sample) = subscriber
                    .receive()
                    .map_err(|e| PortError::transfer(&spec, "receive", e))?
                {
                    break sample;
                }
                if part == Part::Woken {
                    wake.wait_spinning(PEER_TIMEOUT, Duration::ZERO)?;
                    polls = POLLS_PER_CHECK - 1;
                } else if woken {
                    // As the graph's readers wait: polling shared memory, not the socket.
                    wake.wait_for(PEER_TIMEOUT, || subscriber.has_samples().unwrap_or(true))?;
                    polls = POLLS_PER_CHECK - 1;
                }
                polls += 1;
                if polls == POLLS_PER_CHECK {
                    polls = 0;
                    if std::os::unix::process::parent_id() != parent {
                        return Err(HandoffError::Peer(
                            "consumer: the producer process is gone".into(),
                        ));
                    }
                    if stop::requested() {
                        return Err(HandoffError::Peer("consumer: stopped by a signal".into()));
                    }
                    if deadline.passed() {
                        return Err(HandoffError::Peer(format!(
                            "consumer: no frame {frame_id} of {} within {PEER_TIMEOUT:?}",
                            size.label()
                        )));
                    }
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

fn send_ack(publisher: &AckPublisher, ack: Ack) -> Result<(), HandoffError> {
    publisher
        .loan_uninit()
        .map_err(|e| PortError::transfer(&ACKS, "loan", e))?
        .write_payload(ack)
        .send()
        .map_err(|e| PortError::transfer(&ACKS, "send", e))?;
    Ok(())
}

/// The consumer process while it runs; killed (and reaped) if dropped before it exited.
struct ConsumerProcess {
    child: Option<Child>,
}

impl ConsumerProcess {
    /// Returns an error when the consumer has already exited (successfully or not).
    fn check_alive(&mut self) -> Result<(), HandoffError> {
        if let Some(child) = self.child.as_mut() {
            let exited = child
                .try_wait()
                .map_err(|e| HandoffError::Consumer(format!("cannot poll it: {e}")))?;
            if let Some(status) = exited {
                self.child = None;
                return Err(HandoffError::Consumer(format!("exited early ({status})")));
            }
        }
        Ok(())
    }

    /// Waits for the consumer to exit by itself and returns an error unless it succeeded.
    fn finish(mut self) -> Result<(), HandoffError> {
        let Some(mut child) = self.child.take() else {
            return Ok(());
        };
        let deadline = Deadline::after(PEER_TIMEOUT);
        loop {
            let exited = child
                .try_wait()
                .map_err(|e| HandoffError::Consumer(format!("cannot poll it: {e}")))?;
            if let Some(status) = exited {
                if !status.success() {
                    return Err(HandoffError::Consumer(format!("failed ({status})")));
                }
                return Ok(());
            }
            if deadline.passed() {
                let _ = child.kill();
                let _ = child.wait();
                return Err(HandoffError::Consumer(format!(
                    "did not exit within {PEER_TIMEOUT:?}"
                )));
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
) -> Result<Ack, HandoffError> {
    let deadline = Deadline::after(PEER_TIMEOUT);
    let mut polls = 0u32;
    loop {
        if let Some(sample) = subscriber
            .receive()
            .map_err(|e| PortError::transfer(&ACKS, "receive", e))?
        {
            return Ok(*sample.payload());
        }
        polls += 1;
        if polls == POLLS_PER_CHECK {
            polls = 0;
            consumer.check_alive()?;
            if stop::requested() {
                return Err(HandoffError::Peer("stopped by a signal".into()));
            }
            if deadline.passed() {
                return Err(HandoffError::Peer(format!(
                    "no ack for {} within {PEER_TIMEOUT:?}",
                    what()
                )));
            }
        }
        std::hint::spin_loop();
    }
}

/// The samples of one size, one per frame in the order sent (warm-up included: the caller
/// decides what to keep), nanoseconds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Iceoryx2Samples {
    /// The size.
    pub size: FrameSize,
    /// `send()` to `receive()`, the consumer polling.
    pub handoff_ns: Vec<u64>,
    /// The producer's loan, write and send.
    pub producer_ns: Vec<u64>,
    /// The producer's loan and send.
    pub loan_send_ns: Vec<u64>,
    /// `send()` to `receive()`, the consumer woken by the event.
    pub woken_ns: Vec<u64>,
    /// `send()` to `receive()`, the consumer polling the event for the spin, then blocking.
    pub spun_ns: Vec<u64>,
    /// `send()` to `receive()`, waited for as `spun_ns`, each frame [`IDLE_GAP`] after the
    /// previous acknowledgement.
    pub idle_ns: Vec<u64>,
    /// As `idle_ns`, each frame announced before the producer's pause.
    pub announced_ns: Vec<u64>,
}

/// Measures the iceoryx2 hand-off of `frames` frames per size (and as many more for each of the
/// woken, spun, idle and announced parts, the consumer spinning for `spin` in the last three;
/// see the module docs), the consumer process started by `command` with the `--consumer`
/// arguments it is given, on `prefix` (the caller cleans it up).
pub fn measure_iceoryx2(
    sizes: &[FrameSize],
    frames: usize,
    spin: Duration,
    prefix: &str,
    command: &dyn Fn(&[String]) -> Command,
) -> Result<Vec<Iceoryx2Samples>, HandoffError> {
    let node = GraphNode::new(prefix, "handoff-producer")?;
    let acks = services::create_fixed::<Ack, _>(&node.node, &ACKS, SCHEMA_VERSION)?;
    let ack_subscriber: AckSubscriber = acks
        .subscriber_builder()
        .create()
        .map_err(|e| PortError::create(&ACKS, "subscriber", e))?;
    // Every port exists before the consumer starts: it opens them all and then says ready.
    let mut ports = Vec::with_capacity(sizes.len());
    for size in sizes {
        let spec = size.spec();
        let service =
            services::create_slice::<u8, FrameHeader, _>(&node.node, &spec, SCHEMA_VERSION)?;
        let publisher: FramePublisher = service
            .publisher_builder()
            .initial_max_slice_len(spec.max_slice_len)
            .create()
            .map_err(|e| PortError::create(&spec, "publisher", e))?;
        let notify = Notify::new(&node, &spec)?;
        ports.push((*size, service, publisher, notify));
    }

    let consumer_plan = ConsumerPlan {
        prefix: prefix.to_string(),
        frames: sizes.iter().map(|s| (*s, PARTS.len() * frames)).collect(),
        spin,
    };
    let child = command(&consumer_plan.to_args())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| HandoffError::Consumer(format!("cannot start it: {e}")))?;
    let mut consumer = ConsumerProcess { child: Some(child) };
    let ready = wait_ack(&ack_subscriber, &mut consumer, &|| {
        "the consumer's start".to_string()
    })?;
    if ready.status != AckStatus::Ready as u32 {
        return Err(HandoffError::Consumer(format!(
            "its first ack is not `ready` but status {}",
            ready.status
        )));
    }

    let mut results = Vec::with_capacity(sizes.len());
    for (size, _service, publisher, notify) in &ports {
        let spec = size.spec();
        let mut samples = Iceoryx2Samples {
            size: *size,
            handoff_ns: Vec::with_capacity(frames),
            producer_ns: Vec::with_capacity(frames),
            loan_send_ns: Vec::with_capacity(frames),
            woken_ns: Vec::with_capacity(frames),
            spun_ns: Vec::with_capacity(frames),
            idle_ns: Vec::with_capacity(frames),
            announced_ns: Vec::with_capacity(frames),
        };
        let bytes = size.bytes();
        for frame in 0..PARTS.len() * frames {
            let frame_id = frame as u64;
            let part = Part::of(frame, frames);
            // The frame's production (a camera's exposure and read-out, a renderer's shading),
            // announced before it starts in the announced part.
            if part == Part::Announced {
                notify.announce();
            }
            if matches!(part, Part::Idle | Part::Announced) {
                std::thread::sleep(IDLE_GAP);
            }
            let loan_ns = monotonic_ns();
            let mut sample = publisher
                .loan_slice_uninit(bytes)
                .map_err(|e| PortError::transfer(&spec, "loan", e))?;
            let loaned_ns = monotonic_ns();
            *sample.user_header_mut() = frame_header(size, frame_id);
            let mut sample = sample.write_from_fn(|i| pattern(frame_id, i));
            let stamp_ns = monotonic_ns();
            sample.user_header_mut().stamp_ns = stamp_ns;
            sample
                .send()
                .map_err(|e| PortError::transfer(&spec, "send", e))?;
            if part != Part::Polled {
                notify.notify();
            }
            let sent_ns = monotonic_ns();

            let ack = wait_ack(&ack_subscriber, &mut consumer, &|| {
                format!("frame {frame_id} of {}", size.label())
            })?;
            let what = || format!("frame {frame_id} of {}", size.label());
            if ack.frame_id != frame_id {
                return Err(HandoffError::Frame(format!(
                    "ack for frame {} while waiting for {}",
                    ack.frame_id,
                    what()
                )));
            }
            match ack.status {
                s if s == AckStatus::Received as u32 => {}
                s if s == AckStatus::Corrupt as u32 => {
                    return Err(HandoffError::Frame(format!(
                        "{} arrived with another header, length or bytes",
                        what()
                    )))
                }
                s if s == AckStatus::StampInFuture as u32 => {
                    return Err(HandoffError::Frame(format!(
                        "{} was received before it was stamped",
                        what()
                    )))
                }
                s => return Err(HandoffError::Frame(format!("unexpected ack status {s}"))),
            }
            let waited = match part {
                Part::Polled => None,
                Part::Woken => Some(&mut samples.woken_ns),
                Part::Spun => Some(&mut samples.spun_ns),
                Part::Idle => Some(&mut samples.idle_ns),
                Part::Announced => Some(&mut samples.announced_ns),
            };
            if let Some(latencies) = waited {
                latencies.push(ack.latency_ns);
                continue;
            }
            samples.handoff_ns.push(ack.latency_ns);
            samples.producer_ns.push(sent_ns - loan_ns);
            samples
                .loan_send_ns
                .push((loaned_ns - loan_ns) + (sent_ns - stamp_ns));
        }
        results.push(samples);
    }
    consumer.finish()?;
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_consumer_plan_survives_its_command_line() {
        let plan = ConsumerPlan {
            prefix: "dlob_1_".to_string(),
            frames: vec![(SIZES[3], 2200), (SIZES[5], 700)],
            spin: Duration::from_micros(73),
        };
        assert_eq!(ConsumerPlan::parse(&plan.to_args()).unwrap(), plan);
        assert!(ConsumerPlan::parse(&["--frames".to_string(), "7x7:1".to_string()]).is_err());
        assert_eq!(SIZES[HSR_HAND_CAMERA].bytes(), 640 * 480 * 3);
    }
}
