//! The frame hand-off benchmark: how long it takes to hand a camera frame (RGB8 pixels behind a
//! real [`FrameHeader`]) from the camera process to the perception-worker, for frame sizes from
//! 64×48 to 1920×1080, over three transports (iceoryx2 — polled, woken, spun before blocking,
//! idle between frames and announced —, crossbeam and memcpy), in one run:
//!
//! ```text
//! cargo bench -p dlo-ipc --bench handoff -- [--out DIR] [--iterations N] [--warmup N] [--spin-us N]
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
//!   `--consumer` as the consumer; the producer and consumer are [`dlo_ipc::handoff`]'s, which
//!   the ros-adapter's `transport` benchmark uses too). From the stamp taken right before `send()` (after the loan is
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
//!   the same service and consumer process, with the spin before blocking set to zero (how the
//!   graph waited before the spin).
//! * `iceoryx2_spun` — the same as the graph's processes wait now: the consumer polls the
//!   wake-up event for `--spin-us` (default `dlo_ipc::wake::DEFAULT_SPIN`, 50 µs) before it
//!   blocks. A frame that is sent within the spin is seen without the kernel's wake-up; here the
//!   next frame is sent once the producer has written it after the previous acknowledgement
//!   (the `iceoryx2_producer` time), so sizes whose write takes longer than the spin fall back
//!   to the woken figure. Measured after the `iceoryx2_woken` frames, on the same service.
//! * `iceoryx2_idle` — waited for as `iceoryx2_spun`, but the producer pauses 2 ms
//!   (`dlo_ipc::handoff::IDLE_GAP`) after each acknowledgement, so the consumer has blocked in the
//!   kernel when the frame comes: the graph's case, whose frames come tens of milliseconds apart.
//! * `iceoryx2_announced` — as `iceoryx2_idle`, the producer announcing each frame
//!   (`dlo_ipc::Notify::announce`) before its 2 ms of production, as the graph's camera does
//!   before it renders: the consumer learns the delay from an announcement to its frame and
//!   blocks until shortly before the next one is due, then polls for it (`dlo_ipc::wake`, "An
//!   announced publication"; the window is `dlo_ipc::wake::DEFAULT_ANNOUNCED_SPIN` either side).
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
use std::process::Command;
use std::time::Duration;

use anyhow::{anyhow, bail, ensure, Context as _};
use dlo_ipc::handoff::{
    self, check_frame, fill, frame_header, pattern, ConsumerPlan, FrameSize, SIZES,
};
use dlo_ipc::{graph, monotonic_ns, stop};
use hdrhistogram::Histogram;
use shm_schema::FrameHeader;

/// What one run measures.
#[derive(Debug, Clone)]
struct Plan {
    sizes: Vec<FrameSize>,
    warmup: usize,
    iterations: usize,
    /// The consumer's spin before blocking in the `iceoryx2_spun` frames.
    spin: Duration,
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
    Iceoryx2Spun,
    Iceoryx2Idle,
    Iceoryx2Announced,
    Crossbeam,
    Memcpy,
}

const TRANSPORTS: [Transport; 9] = [
    Transport::Iceoryx2,
    Transport::Iceoryx2Woken,
    Transport::Iceoryx2Spun,
    Transport::Iceoryx2Idle,
    Transport::Iceoryx2Announced,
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
            Transport::Iceoryx2Spun => "iceoryx2_spun",
            Transport::Iceoryx2Idle => "iceoryx2_idle",
            Transport::Iceoryx2Announced => "iceoryx2_announced",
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

// ---------------------------------------------------------------------------------------------
// iceoryx2, two processes
// ---------------------------------------------------------------------------------------------

/// Builds the command that starts the consumer process with the given `--consumer` arguments.
type ConsumerCommand<'a> = &'a dyn Fn(&[String]) -> Command;

/// Measures the iceoryx2 hand-off for every size of `plan` ([`handoff::measure_iceoryx2`],
/// shared with the ros-adapter's transport benchmark), with the consumer process started by
/// `command`: seven measurements per size (`iceoryx2`, `iceoryx2_producer`,
/// `iceoryx2_loan_send` from the first `plan.frames()` frames, the consumer spinning;
/// `iceoryx2_woken` from as many more, the consumer blocked on the wake-up event;
/// `iceoryx2_spun` from as many more, the consumer polling the event for `plan.spin` first;
/// `iceoryx2_idle` and `iceoryx2_announced` from as many more each, every frame after a pause,
/// the second part announced).
fn measure_iceoryx2(
    plan: &Plan,
    prefix: &str,
    command: ConsumerCommand<'_>,
) -> anyhow::Result<Vec<Measurement>> {
    let samples =
        handoff::measure_iceoryx2(&plan.sizes, plan.frames(), plan.spin, prefix, command)?;
    let mut results = Vec::with_capacity(7 * samples.len());
    for s in samples {
        for (transport, ns) in [
            (Transport::Iceoryx2, &s.handoff_ns),
            (Transport::Iceoryx2Producer, &s.producer_ns),
            (Transport::Iceoryx2LoanSend, &s.loan_send_ns),
            (Transport::Iceoryx2Woken, &s.woken_ns),
            (Transport::Iceoryx2Spun, &s.spun_ns),
            (Transport::Iceoryx2Idle, &s.idle_ns),
            (Transport::Iceoryx2Announced, &s.announced_ns),
        ] {
            let mut m = Measurement::new(transport, s.size)?;
            for (index, ns) in ns.iter().enumerate() {
                m.record(index, plan.warmup, *ns);
            }
            results.push(m);
        }
    }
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
    spin: Duration,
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
        spin: dlo_ipc::wake::DEFAULT_SPIN,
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
            "--spin-us" => {
                let us: u64 = value()?
                    .parse()
                    .context("--spin-us needs a whole number of µs")?;
                let spin = Duration::from_micros(us);
                ensure!(
                    spin <= dlo_ipc::wake::MAX_SPIN,
                    "--spin-us must be at most {} µs",
                    dlo_ipc::wake::MAX_SPIN.as_micros()
                );
                options.spin = spin;
            }
            "-h" | "--help" => {
                println!(
                    "usage: cargo bench -p dlo-ipc --bench handoff -- \
                     [--out DIR] [--iterations N] [--warmup N] [--spin-us N]\n\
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
        spin: options.spin,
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
        "frame hand-off, {} recorded frames per transport and size after {} warm-up frames; \
         iceoryx2_spun: {} µs spin before blocking\n",
        plan.iterations,
        plan.warmup,
        plan.spin.as_micros()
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
        return Ok(handoff::run_consumer(&ConsumerPlan::parse(&args[1..])?)?);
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
            spin: dlo_ipc::wake::DEFAULT_SPIN,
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
            spin: Duration::from_micros(20),
        };
        ensure!(ConsumerPlan::parse(&plan.to_args())? == plan);
        ensure!(ConsumerPlan::parse(&["--frames".to_string(), "7x7:1".to_string()]).is_err());
        Ok(())
    }
}
