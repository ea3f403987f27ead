//! What every test against real ROS shares: a `roscore` on a port of its own, processes in
//! process groups of their own (killed with everything they started), rospy's and rostopic's
//! view of a topic. The ros-adapter's tests use it through `support/mod.rs`; the graph tests
//! through ROS (`tests/ros_graph.rs`) include this file alone.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

/// How long a test waits for anything before it gives up (a hang guard, not a speed limit).
pub const PATIENCE: Duration = Duration::from_secs(120);

/// The system Python with the Debian ROS packages (not a pyenv one).
pub const PYTHON: &str = "/usr/bin/python3";

/// A script of `tests/ros/`.
pub fn script(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/ros")
        .join(name)
}

/// A child in a process group of its own, its stdout lines on a channel; the group is
/// terminated on drop.
pub struct Proc {
    pub name: String,
    child: Child,
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
}

impl Proc {
    pub fn spawn(name: &str, mut command: Command, log: &Path) -> Proc {
        let stderr = std::fs::File::create(log).unwrap();
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(stderr)
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::Builder::new()
            .name(format!("{name}-stdout"))
            .spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            })
            .unwrap();
        Proc {
            name: name.into(),
            stdin: child.stdin.take(),
            child,
            lines,
        }
    }

    /// The next stdout line that `pick` accepts (others are dropped), within [`PATIENCE`].
    pub fn line(&self, mut pick: impl FnMut(&str) -> bool) -> String {
        let end = Instant::now() + PATIENCE;
        loop {
            match self
                .lines
                .recv_timeout(end.saturating_duration_since(Instant::now()))
            {
                Ok(line) if pick(&line) => return line,
                Ok(_) => {}
                Err(RecvTimeoutError::Timeout) => panic!("{}: no such line", self.name),
                Err(RecvTimeoutError::Disconnected) => panic!("{}: ended", self.name),
            }
        }
    }

    /// Every stdout line that arrives within `wait`.
    pub fn lines_within(&self, wait: Duration) -> Vec<String> {
        let end = Instant::now() + wait;
        let mut lines = Vec::new();
        while let Ok(line) = self
            .lines
            .recv_timeout(end.saturating_duration_since(Instant::now()))
        {
            lines.push(line);
        }
        lines
    }

    pub fn say(&mut self, line: &str) {
        let stdin = self.stdin.as_mut().unwrap();
        writeln!(stdin, "{line}").unwrap();
        stdin.flush().unwrap();
    }

    /// Waits for the process to exit by itself (within [`PATIENCE`]) and gives its code.
    pub fn wait(mut self) -> Option<i32> {
        let end = Instant::now() + PATIENCE;
        while Instant::now() < end {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("{} did not exit within {PATIENCE:?}", self.name);
    }

    /// Every stdout line so far, without waiting.
    pub fn lines_now(&self) -> Vec<String> {
        self.lines.try_iter().collect()
    }

    /// SIGTERM to the group; the exit status and every stdout line not read before.
    pub fn stop_with_lines(mut self) -> (Option<i32>, Vec<String>) {
        let status = self.terminate();
        let mut lines = Vec::new();
        while let Ok(line) = self.lines.recv_timeout(PATIENCE) {
            lines.push(line);
        }
        (status, lines)
    }

    /// SIGTERM to the group, and the exit status.
    pub fn stop(mut self) -> Option<i32> {
        self.terminate()
    }

    fn terminate(&mut self) -> Option<i32> {
        let pgid = self.child.id() as i32;
        // SAFETY: a plain kill(2) on a process group this test started.
        unsafe { libc::kill(-pgid, libc::SIGTERM) };
        let end = Instant::now() + Duration::from_secs(20);
        while Instant::now() < end {
            if let Ok(Some(status)) = self.child.try_wait() {
                return status.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        // SAFETY: as above.
        unsafe { libc::kill(-pgid, libc::SIGKILL) };
        self.child.wait().ok().and_then(|s| s.code())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            self.terminate();
        }
    }
}

/// A `roscore` of the test's own, on a free port, with its own ROS home.
pub struct Master {
    pub dir: tempfile::TempDir,
    pub uri: String,
    core: Option<Proc>,
}

impl Master {
    pub fn start() -> Master {
        let dir = tempfile::tempdir().unwrap();
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut master = Master {
            uri: format!("http://127.0.0.1:{port}"),
            dir,
            core: None,
        };
        let mut roscore = master.command("roscore");
        roscore.args(["-p", &port.to_string()]);
        let log = master.dir.path().join("roscore.log");
        master.core = Some(Proc::spawn("roscore", roscore, &log));
        let end = Instant::now() + PATIENCE;
        loop {
            let up = master
                .command("rostopic")
                .arg("list")
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .status()
                .is_ok_and(|s| s.success());
            if up {
                return master;
            }
            assert!(
                Instant::now() < end,
                "roscore did not come up: {}",
                log.display()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Stops `roscore` (the master and rosout).
    pub fn stop_core(&mut self) {
        if let Some(core) = self.core.take() {
            core.stop();
        }
    }

    /// A command with this master's environment.
    pub fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        let home = self.dir.path().join("ros_home");
        c.env("ROS_MASTER_URI", &self.uri)
            .env("ROS_IP", "127.0.0.1")
            .env_remove("ROS_HOSTNAME")
            .env("ROS_HOME", &home)
            .env("ROS_LOG_DIR", home.join("log"));
        c
    }

    /// A process in this master's environment (stderr to `<dir>/<name>.log`).
    pub fn spawn(&self, name: &str, program: impl AsRef<std::ffi::OsStr>, args: &[&str]) -> Proc {
        let mut c = self.command(program);
        c.args(args);
        Proc::spawn(name, c, &self.dir.path().join(format!("{name}.log")))
    }

    /// One message of `topic` as JSON, received by rospy.
    pub fn echo_json(&self, topic: &str, kind: &str) -> serde_json::Value {
        let out = self
            .command(PYTHON)
            .arg(script("echo_json.py"))
            .args([topic, kind])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    }

    /// `rostopic echo -n 1 topic`, as text.
    pub fn rostopic_echo(&self, topic: &str) -> String {
        let out = self
            .command("rostopic")
            .args(["echo", "-n", "1", topic])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    }

    /// The log of a process started by [`Master::spawn`].
    pub fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.path().join(format!("{name}.log"))).unwrap_or_default()
    }
}

impl Drop for Master {
    fn drop(&mut self) {
        if let Some(core) = self.core.take() {
            core.stop();
        }
        // A failed test shows what every process said.
        if std::thread::panicking() {
            if let Ok(entries) = std::fs::read_dir(self.dir.path()) {
                for entry in entries.flatten() {
                    let path = entry.path();
                    if path.extension().is_some_and(|e| e == "log") {
                        let text = std::fs::read_to_string(&path).unwrap_or_default();
                        let tail: Vec<&str> = text.lines().rev().take(40).collect();
                        eprintln!("==== {}", path.display());
                        for line in tail.iter().rev() {
                            eprintln!("{line}");
                        }
                    }
                }
            }
        }
    }
}
