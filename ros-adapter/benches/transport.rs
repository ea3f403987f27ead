//! One 640 × 480 × 3 camera frame through ROS 1 next to the iceoryx2 hand-off:
//!
//! ```text
//! cargo bench -p ros-adapter --bench transport -- [--messages N] [--warmup N] [--rate HZ] [--master URI]
//! ```
//!
//! * `tcpros` — a rosrust publisher (this process) sends `sensor_msgs/Image` messages (rgb8,
//!   640 × 480, step 1920) to a rosrust subscriber in a child process (this benchmark started
//!   again with `DLOGRASP_TRANSPORT_ROLE=subscriber`: rosrust allows one node per process) over
//!   TCPROS on loopback. The publisher writes `monotonic_ns()` (`CLOCK_MONOTONIC`, shared by
//!   both processes) into the first 8 bytes of `data` right before `send()`; the subscriber
//!   takes `monotonic_ns()` first thing in its callback. The one-way latency so includes
//!   rosrust's serialisation (a copy into a new buffer), its hand-over to the connection's
//!   thread, the kernel's loopback TCP (rosrust sets no `TCP_NODELAY`), the subscriber's read
//!   and deserialisation (another copy) and the dispatch to the callback. Messages are paced
//!   at `--rate` (default 100 Hz) so that it measures latency, not throughput; after the
//!   stamp the subscriber checks every byte.
//! * `iceoryx2`, `iceoryx2_woken` — the same frame size through [`dlo_ipc::handoff`], the code
//!   of dlo-ipc's `handoff` benchmark: polled and woken by the service's event, one frame in
//!   flight, back to back (not paced).
//!
//! Each runs `--warmup` messages (default 100) that are not recorded, then `--messages`
//! (default 2000) into an HDR histogram; it prints p50, p99 and max in µs side by side.
//! Without `--master` it starts a `roscore` of its own on a free port (its ROS home in a
//! temporary folder) and stops it at the end.
//!
//! `cargo test` runs this target too (`harness = false`, `test = true`): without `--bench` it
//! sends a few frames over both transports and checks only that every one arrived intact.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, ensure, Context as _};
use dlo_ipc::handoff::{self, ConsumerPlan, HSR_HAND_CAMERA, SIZES};
use dlo_ipc::{graph, monotonic_ns, stop};
use hdrhistogram::Histogram;
use ros_adapter::msg::sensor_msgs;

/// The environment variable that makes this program the ROS subscriber.
const ROLE: &str = "DLOGRASP_TRANSPORT_ROLE";
/// The topic the frames travel on.
const TOPIC: &str = "/dlograsp_bench/image";
/// How long either side waits for the other (start-up included).
const PATIENCE: Duration = Duration::from_secs(60);

const WIDTH: u32 = 640;
const HEIGHT: u32 = 480;
const BYTES: usize = (WIDTH * HEIGHT * 3) as usize;

/// Byte `i` of message `index` (the first 8 bytes carry the stamp instead).
fn pattern(index: u64, i: usize) -> u8 {
    (i as u8).wrapping_mul(7).wrapping_add(index as u8)
}

/// What the subscriber reports per message on its stdout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Arrival {
    index: u64,
    latency_ns: u64,
    intact: bool,
}

impl Arrival {
    fn line(&self) -> String {
        format!("msg {} {} {}", self.index, self.latency_ns, self.intact)
    }

    fn parse(line: &str) -> Option<Self> {
        let mut words = line.strip_prefix("msg ")?.split(' ');
        Some(Arrival {
            index: words.next()?.parse().ok()?,
            latency_ns: words.next()?.parse().ok()?,
            intact: words.next()?.parse().ok()?,
        })
    }
}

/// The subscriber process: one line per message received, `ready` once subscribed; exits after
/// `count` messages.
fn run_subscriber(count: u64) -> anyhow::Result<()> {
    rosrust::try_init_with_options("dlograsp_transport_sub", false)
        .map_err(|e| anyhow!("subscriber: cannot join the master: {e}"))?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Arrival>(1024);
    let _subscriber = rosrust::subscribe(TOPIC, 4, move |m: sensor_msgs::Image| {
        let received_ns = monotonic_ns();
        let stamp = m
            .data
            .get(..8)
            .and_then(|b| <[u8; 8]>::try_from(b).ok())
            .map(u64::from_le_bytes);
        // seq is the index + 1 (rosrust replaces a zero seq with its own counter).
        let index = u64::from(m.header.seq).wrapping_sub(1);
        let intact = m.width == WIDTH
            && m.height == HEIGHT
            && m.encoding == "rgb8"
            && m.step == WIDTH * 3
            && m.data.len() == BYTES
            && m.data[8..]
                .iter()
                .enumerate()
                .all(|(i, b)| *b == pattern(index, i + 8));
        let latency_ns = stamp.map_or(0, |s| received_ns.saturating_sub(s));
        let _ = tx.send(Arrival {
            index,
            latency_ns,
            intact: intact && stamp.is_some_and(|s| s <= received_ns),
        });
    })
    .map_err(|e| anyhow!("subscriber: cannot subscribe to {TOPIC}: {e}"))?;
    println!("ready");
    for _ in 0..count {
        let arrival = rx
            .recv_timeout(PATIENCE)
            .map_err(|_| anyhow!("subscriber: no message within {PATIENCE:?}"))?;
        println!("{}", arrival.line());
    }
    rosrust::shutdown();
    Ok(())
}

/// A child in a process group of its own, terminated with its group on drop.
struct Group {
    name: &'static str,
    child: Child,
}

impl Group {
    fn spawn(name: &'static str, mut command: Command) -> anyhow::Result<Self> {
        let child = command
            .process_group(0)
            .spawn()
            .with_context(|| format!("cannot start {name}"))?;
        Ok(Group { name, child })
    }

    /// Waits up to `wait` for the child to exit by itself; its status.
    fn wait(&mut self, wait: Duration) -> anyhow::Result<std::process::ExitStatus> {
        let end = Instant::now() + wait;
        loop {
            if let Some(status) = self.child.try_wait()? {
                return Ok(status);
            }
            ensure!(
                Instant::now() < end,
                "{} did not exit in {wait:?}",
                self.name
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let pgid = self.child.id() as i32;
            // SAFETY: a plain kill(2) on a process group this program started.
            unsafe { libc::kill(-pgid, libc::SIGTERM) };
            let end = Instant::now() + Duration::from_secs(10);
            while Instant::now() < end {
                if let Ok(Some(_)) = self.child.try_wait() {
                    return;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            // SAFETY: as above.
            unsafe { libc::kill(-pgid, libc::SIGKILL) };
            let _ = self.child.wait();
        }
    }
}

/// The ROS environment of this run: the master's URI and a ROS home.
struct RosEnv {
    uri: String,
    home: PathBuf,
    // Stopped before its folder (the log) is removed: fields drop in order.
    _master: ros_adapter::roscore::Master,
    _dir: tempfile::TempDir,
}

impl RosEnv {
    /// `uri`'s master, or a `roscore` of its own on a free port.
    fn start(uri: Option<String>) -> anyhow::Result<Self> {
        let dir = tempfile::tempdir().context("cannot create a temporary ROS home")?;
        let home = dir.path().join("ros_home");
        let uri = match uri {
            Some(uri) => uri,
            None => {
                let port = std::net::TcpListener::bind("127.0.0.1:0")?
                    .local_addr()?
                    .port();
                format!("http://127.0.0.1:{port}")
            }
        };
        let master = ros_adapter::roscore::Master::ensure(&uri, &dir.path().join("roscore.log"))?;
        Ok(RosEnv {
            uri,
            home,
            _master: master,
            _dir: dir,
        })
    }

    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("ROS_MASTER_URI", &self.uri)
            .env("ROS_IP", "127.0.0.1")
            .env_remove("ROS_HOSTNAME")
            .env("ROS_HOME", &self.home)
            .env("ROS_LOG_DIR", self.home.join("log"));
        c
    }
}

/// Sends `warmup + messages` frames at `rate_hz` to the subscriber process; the latencies of
/// the recorded ones, in order.
fn measure_tcpros(
    env: &RosEnv,
    warmup: usize,
    messages: usize,
    rate_hz: f64,
) -> anyhow::Result<Vec<u64>> {
    let total = warmup + messages;
    let exe = std::env::current_exe().context("cannot find this program")?;
    let mut subscriber = env.command(exe);
    subscriber
        .env(ROLE, "subscriber")
        .arg(total.to_string())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mut subscriber = Group::spawn("the subscriber", subscriber)?;
    let stdout = subscriber
        .child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("no stdout of the subscriber"))?;
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::Builder::new()
        .name("subscriber-stdout".into())
        .spawn(move || {
            for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        })?;
    let next = |lines: &Receiver<String>| match lines.recv_timeout(PATIENCE) {
        Ok(line) => Ok(line),
        Err(RecvTimeoutError::Timeout) => Err(anyhow!("the subscriber is silent")),
        Err(RecvTimeoutError::Disconnected) => Err(anyhow!("the subscriber ended early")),
    };
    ensure!(next(&lines)? == "ready", "the subscriber did not start");

    // This process's one node: rosrust reads the master from the environment.
    // SAFETY: set before rosrust starts its threads; no other thread reads the environment.
    std::env::set_var("ROS_MASTER_URI", &env.uri);
    std::env::set_var("ROS_IP", "127.0.0.1");
    std::env::set_var("ROS_HOME", &env.home);
    rosrust::try_init_with_options("dlograsp_transport_pub", false)
        .map_err(|e| anyhow!("cannot join the master at {}: {e}", env.uri))?;
    let publisher = rosrust::publish::<sensor_msgs::Image>(TOPIC, 4)
        .map_err(|e| anyhow!("cannot advertise {TOPIC}: {e}"))?;
    publisher
        .wait_for_subscribers(Some(PATIENCE))
        .map_err(|e| anyhow!("no subscriber on {TOPIC}: {e}"))?;

    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut data = vec![0u8; BYTES];
    let start = Instant::now();
    let mut latencies = Vec::with_capacity(messages);
    for index in 0..total as u64 {
        let slot = start + period * index as u32;
        if let Some(wait) = slot.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        for (i, b) in data.iter_mut().enumerate().skip(8) {
            *b = pattern(index, i);
        }
        let mut msg = sensor_msgs::Image {
            width: WIDTH,
            height: HEIGHT,
            encoding: "rgb8".into(),
            step: WIDTH * 3,
            data: data.clone(),
            ..Default::default()
        };
        // rosrust keeps a non-zero seq: the subscriber learns the index from it.
        msg.header.seq = index as u32 + 1;
        msg.data[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
        publisher
            .send(msg)
            .map_err(|e| anyhow!("send of message {index}: {e}"))?;
        ensure!(!stop::requested(), "stopped by a signal");
    }
    for expected in 0..total as u64 {
        let line = next(&lines)?;
        let arrival =
            Arrival::parse(&line).ok_or_else(|| anyhow!("the subscriber said `{line}`"))?;
        ensure!(
            arrival.index == expected,
            "message {} arrived where {expected} was due (one was lost or reordered)",
            arrival.index
        );
        ensure!(arrival.intact, "message {expected} arrived damaged");
        if expected as usize >= warmup {
            latencies.push(arrival.latency_ns);
        }
    }
    let status = subscriber.wait(PATIENCE)?;
    ensure!(status.success(), "the subscriber failed ({status})");
    drop(publisher);
    rosrust::shutdown();
    Ok(latencies)
}

/// Starts this program again as the iceoryx2 consumer.
fn self_as_consumer() -> anyhow::Result<impl Fn(&[String]) -> Command> {
    let exe = std::env::current_exe().context("cannot find this program")?;
    Ok(move |args: &[String]| {
        let mut command = Command::new(&exe);
        command.arg("--consumer").args(args);
        command
    })
}

/// The iceoryx2 hand-off of `warmup + messages` 640 × 480 frames, polled and woken; the
/// recorded samples of each.
fn measure_iceoryx2(warmup: usize, messages: usize) -> anyhow::Result<(Vec<u64>, Vec<u64>)> {
    let prefix = format!("dlob_{}_transport_", std::process::id());
    let command = self_as_consumer()?;
    let result = handoff::measure_iceoryx2(
        &[SIZES[HSR_HAND_CAMERA]],
        warmup + messages,
        dlo_ipc::wake::DEFAULT_SPIN,
        &prefix,
        &command,
    );
    if let Err(e) = graph::cleanup(&prefix) {
        eprintln!("warning: cleaning up prefix `{prefix}` failed: {e}");
    }
    let mut samples = result?;
    let s = samples
        .pop()
        .ok_or_else(|| anyhow!("no iceoryx2 samples"))?;
    ensure!(
        s.handoff_ns.len() == warmup + messages && s.woken_ns.len() == warmup + messages,
        "iceoryx2: {} / {} frames of {}",
        s.handoff_ns.len(),
        s.woken_ns.len(),
        warmup + messages
    );
    Ok((
        s.handoff_ns[warmup..].to_vec(),
        s.woken_ns[warmup..].to_vec(),
    ))
}

fn histogram(samples: &[u64]) -> anyhow::Result<Histogram<u64>> {
    let mut h = Histogram::new_with_bounds(1, 60_000_000_000, 3)
        .context("cannot create an HDR histogram")?;
    for ns in samples {
        h.saturating_record(*ns);
    }
    Ok(h)
}

/// Command-line options.
#[derive(Debug)]
struct Options {
    messages: usize,
    warmup: usize,
    rate_hz: f64,
    master: Option<String>,
}

fn parse_options(args: &[String]) -> anyhow::Result<Options> {
    let mut o = Options {
        messages: 2000,
        warmup: 100,
        rate_hz: 100.0,
        master: None,
    };
    let mut it = args.iter();
    while let Some(arg) = it.next() {
        let mut value = || it.next().ok_or_else(|| anyhow!("`{arg}` needs a value"));
        match arg.as_str() {
            "--messages" => {
                o.messages = value()?.parse().context("--messages: a whole number")?;
                ensure!(o.messages > 0, "--messages must be at least 1");
            }
            "--warmup" => o.warmup = value()?.parse().context("--warmup: a whole number")?,
            "--rate" => {
                o.rate_hz = value()?.parse().context("--rate: a number of Hz")?;
                ensure!(
                    o.rate_hz > 0.0 && o.rate_hz.is_finite(),
                    "--rate must be > 0"
                );
            }
            "--master" => o.master = Some(value()?.clone()),
            "-h" | "--help" => {
                println!(
                    "usage: cargo bench -p ros-adapter --bench transport -- \
                     [--messages N] [--warmup N] [--rate HZ] [--master URI]\n\
                     One 640x480 rgb8 frame through TCPROS (rosrust to rosrust, loopback) \
                     next to the iceoryx2 hand-off; p50/p99/max one-way latency."
                );
                std::process::exit(0);
            }
            other => bail!("unknown argument `{other}` (try --help)"),
        }
    }
    Ok(o)
}

fn run_bench(o: &Options) -> anyhow::Result<()> {
    let env = RosEnv::start(o.master.clone())?;
    let tcpros = measure_tcpros(&env, o.warmup, o.messages, o.rate_hz)?;
    drop(env);
    let (polled, woken) = measure_iceoryx2(o.warmup, o.messages)?;
    println!(
        "one {WIDTH}x{HEIGHT} rgb8 frame ({BYTES} bytes), one-way, {} recorded after {} warm-up\n",
        o.messages, o.warmup
    );
    println!(
        "{:<44} {:>10} {:>10} {:>10}",
        "transport", "p50 µs", "p99 µs", "max µs"
    );
    let rows = [
        (
            format!("tcpros (rosrust → rosrust, loopback, {} Hz)", o.rate_hz),
            tcpros,
        ),
        ("iceoryx2 (polled, back to back)".to_string(), polled),
        ("iceoryx2_woken (event, back to back)".to_string(), woken),
    ];
    for (name, samples) in &rows {
        let h = histogram(samples)?;
        let us = |ns: u64| ns as f64 / 1000.0;
        println!(
            "{name:<44} {:>10.1} {:>10.1} {:>10.1}",
            us(h.value_at_quantile(0.5)),
            us(h.value_at_quantile(0.99)),
            us(h.max())
        );
    }
    Ok(())
}

/// The smoke test `cargo test` runs: a few frames over both transports, all intact.
fn smoke(args: &[String]) -> anyhow::Result<()> {
    const NAME: &str = "every_frame_arrives_intact_over_tcpros_and_iceoryx2";
    let filters: Vec<&String> = args.iter().filter(|a| !a.starts_with('-')).collect();
    if args.iter().any(|a| a == "--list") {
        println!("{NAME}: test");
        return Ok(());
    }
    let selected = !args.iter().any(|a| a == "--ignored")
        && (filters.is_empty() || filters.iter().any(|f| NAME.contains(f.as_str())));
    if !selected {
        println!("\nrunning 0 tests\n\ntest result: ok. 0 passed; 0 failed\n");
        return Ok(());
    }
    println!("\nrunning 1 test");
    let result = (|| {
        let env = RosEnv::start(None)?;
        let tcpros = measure_tcpros(&env, 1, 5, 50.0)?;
        ensure!(tcpros.len() == 5, "{} of 5 recorded", tcpros.len());
        drop(env);
        let (polled, woken) = measure_iceoryx2(1, 3)?;
        ensure!(polled.len() == 3 && woken.len() == 3);
        Ok(())
    })();
    match result {
        Ok(()) => {
            println!("test {NAME} ... ok\n\ntest result: ok. 1 passed; 0 failed\n");
            Ok(())
        }
        Err(e) => {
            println!("test {NAME} ... FAILED\n{e:#}\n\ntest result: FAILED. 0 passed; 1 failed\n");
            Err(e)
        }
    }
}

/// The subscriber (`DLOGRASP_TRANSPORT_ROLE=subscriber COUNT`), the iceoryx2 consumer
/// (`--consumer …`), the benchmark (`--bench`, what `cargo bench` passes) or the smoke test.
fn main() -> anyhow::Result<()> {
    stop::install().map_err(|e| anyhow!(e))?;
    let args: Vec<String> = std::env::args().skip(1).collect();
    if std::env::var_os(ROLE).is_some_and(|r| r == "subscriber") {
        let count = args
            .first()
            .and_then(|c| c.parse().ok())
            .ok_or_else(|| anyhow!("subscriber: the message count is missing"))?;
        return run_subscriber(count);
    }
    if args.first().map(String::as_str) == Some("--consumer") {
        return Ok(handoff::run_consumer(&ConsumerPlan::parse(&args[1..])?)?);
    }
    if args.iter().any(|a| a == "--bench") {
        let options: Vec<String> = args.into_iter().filter(|a| a != "--bench").collect();
        return run_bench(&parse_options(&options)?);
    }
    smoke(&args)
}
