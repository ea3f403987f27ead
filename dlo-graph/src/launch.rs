//! The launcher: starts the processes of a run in dependency order, waits until each has
//! announced that its ports exist, supervises them, and stops them cleanly.
//!
//! Which processes: [`Role::for_config`] (the camera, perception and robot processes follow
//! from the graph file's `[camera]`, `[perception]` and `[robot]`). Every executable is looked
//! for before the first is started, so a missing one fails the launch with nothing started.
//!
//! Order: the recorder first (it must be subscribed before anything is published, or history-0
//! services such as motion commands would be lost), then the consumers before their producers
//! (spline-optimiser, perception, camera capture), the rt-loop, and the robot last: its first
//! state starts the episode. Each process prints `ready <name>` once its ports exist.
//!
//! The run ends when the rt-loop exits (episode done or safe stop). Then the others get SIGTERM
//! in reverse order (the recorder last, so it records everything and closes its file), are
//! given a grace period, and are killed if they do not exit. Finally the prefix's left-overs of
//! any process that died are removed, so a restart after a crash finds a clean slate.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use crate::config::GraphConfig;

pub use crate::role::Role;

/// Launching or supervising failed.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// An executable is missing: build every process (`cargo build --release --workspace`).
    #[error("{path}: not found (build every process: cargo build --release --workspace)")]
    Missing {
        /// Where it was looked for.
        path: PathBuf,
    },
    /// A process could not be started.
    #[error("cannot start {name}: {error}")]
    Spawn {
        /// Process.
        name: &'static str,
        /// OS reason.
        error: std::io::Error,
    },
    /// A process ended or stayed silent before announcing readiness.
    #[error("{name} did not become ready: {detail}")]
    NotReady {
        /// Process.
        name: &'static str,
        /// What happened.
        detail: String,
    },
}

/// How a run ended.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    /// The rt-loop's exit status (0: grasp executed, 2: safe stop), `None` if it was killed.
    pub rt_loop: Option<i32>,
    /// Every process's exit status, in start order; `None` for one that had to be killed.
    pub exits: Vec<(&'static str, Option<i32>)>,
    /// The rt-loop's output lines (progress and the final verdict).
    pub rt_loop_lines: Vec<String>,
    /// Whether the run was interrupted (SIGINT/SIGTERM to the launcher).
    pub interrupted: bool,
    /// Files of the prefix still present after clean-up (should be none).
    pub leftovers: Vec<PathBuf>,
}

/// How to launch.
#[derive(Debug, Clone)]
pub struct LaunchOptions {
    /// Folder of the process executables.
    pub bin_dir: PathBuf,
    /// How long a process may take to announce readiness.
    pub ready_timeout: Duration,
    /// How long a process may take to exit after SIGTERM before it is killed.
    pub grace: Duration,
    /// Print the rt-loop's progress lines as they come.
    pub echo: bool,
    /// Roles the caller plays itself (a test in a process's place): not started. Their nodes
    /// and ports must exist before [`Graph::start`], as the process's would.
    pub stand_ins: Vec<Role>,
}

impl LaunchOptions {
    /// Defaults for `bin_dir`: 60 s to become ready, 5 s grace, echo on, every role started.
    pub fn new(bin_dir: PathBuf) -> Self {
        LaunchOptions {
            bin_dir,
            ready_timeout: Duration::from_secs(60),
            grace: Duration::from_secs(5),
            echo: true,
            stand_ins: Vec::new(),
        }
    }
}

/// The folder of the running executable (where `cargo build` puts every process).
pub fn own_bin_dir() -> Option<PathBuf> {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
}

struct Running {
    role: Role,
    child: Child,
    lines: mpsc::Receiver<String>,
    status: Option<ExitStatus>,
}

/// Sends `signal` to a child.
fn signal(child: &Child, signal: libc::c_int) {
    if let Ok(pid) = libc::pid_t::try_from(child.id()) {
        // SAFETY: plain kill(2) on our own child's pid.
        unsafe {
            libc::kill(pid, signal);
        }
    }
}

/// Checks that the executable of every role of `config` exists.
fn check_executables(roles: &[Role], bin_dir: &Path) -> Result<(), LaunchError> {
    for &role in roles {
        let path = bin_dir.join(role.name());
        if !path.is_file() {
            return Err(LaunchError::Missing { path });
        }
    }
    Ok(())
}

fn spawn(role: Role, graph_file: &Path, options: &LaunchOptions) -> Result<Running, LaunchError> {
    let path = options.bin_dir.join(role.name());
    if !path.is_file() {
        return Err(LaunchError::Missing { path });
    }
    let mut child = Command::new(&path)
        .arg("--graph")
        .arg(graph_file)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|error| LaunchError::Spawn {
            name: role.name(),
            error,
        })?;
    let (tx, rx) = mpsc::channel();
    if let Some(out) = child.stdout.take() {
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
    }
    Ok(Running {
        role,
        child,
        lines: rx,
        status: None,
    })
}

fn wait_ready(running: &mut Running, timeout: Duration) -> Result<(), LaunchError> {
    let name = running.role.name();
    let expected = format!("ready {name}");
    let start = Instant::now();
    loop {
        match running.lines.recv_timeout(Duration::from_millis(50)) {
            Ok(line) if line == expected => return Ok(()),
            Ok(_) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => {
                let status = running.child.wait().ok();
                return Err(LaunchError::NotReady {
                    name,
                    detail: format!("it exited ({status:?}) before announcing readiness"),
                });
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
        }
        if start.elapsed() > timeout {
            return Err(LaunchError::NotReady {
                name,
                detail: format!("no `{expected}` within {} s", timeout.as_secs()),
            });
        }
    }
}

/// Stops every process still running, newest first (the recorder, started first, last).
fn stop_all(running: &mut [Running], grace: Duration) {
    for r in running.iter_mut().rev() {
        if r.status.is_some() {
            continue;
        }
        if let Ok(Some(status)) = r.child.try_wait() {
            r.status = Some(status);
            continue;
        }
        signal(&r.child, libc::SIGTERM);
        let start = Instant::now();
        loop {
            if let Ok(Some(status)) = r.child.try_wait() {
                r.status = Some(status);
                break;
            }
            if start.elapsed() > grace {
                let _ = r.child.kill();
                let _ = r.child.wait();
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// A started graph: every process running and ready.
pub struct Graph {
    prefix: String,
    running: Vec<Running>,
    options: LaunchOptions,
}

impl Graph {
    /// Starts the processes of `config` (saved at `graph_file`) in order, each after the
    /// previous one announced readiness, except the `stand_ins` of `options`. On failure
    /// everything started is stopped again.
    pub fn start(
        config: &GraphConfig,
        graph_file: &Path,
        options: &LaunchOptions,
    ) -> Result<Graph, LaunchError> {
        let mut roles = Role::for_config(config);
        roles.retain(|r| !options.stand_ins.contains(r));
        check_executables(&roles, &options.bin_dir)?;
        let prefix = config.graph.prefix.clone();
        let _ = dlo_ipc::graph::cleanup(&prefix);
        let mut running: Vec<Running> = Vec::new();
        for role in roles {
            let started = spawn(role, graph_file, options).and_then(|mut r| {
                let ready = wait_ready(&mut r, options.ready_timeout);
                running.push(r);
                ready
            });
            if let Err(e) = started {
                stop_all(&mut running, options.grace);
                let _ = dlo_ipc::graph::cleanup(&prefix);
                return Err(e);
            }
        }
        Ok(Graph {
            prefix,
            running,
            options: options.clone(),
        })
    }

    /// The process id of `role`, if it runs in this graph.
    pub fn pid(&self, role: Role) -> Option<u32> {
        self.running
            .iter()
            .find(|r| r.role == role)
            .map(|r| r.child.id())
    }

    /// Supervises the run until the rt-loop exits, then stops the rest and cleans up.
    ///
    /// `interrupted` is polled (a Ctrl-C flag): when it turns true the rt-loop is told to stop
    /// (SIGINT; it commands the safe stop) and the run winds down as after a normal end.
    pub fn supervise(mut self, interrupted: &dyn Fn() -> bool) -> RunOutcome {
        let echo = self.options.echo;
        let rt = self
            .running
            .iter()
            .position(|r| r.role == Role::RtLoop)
            .unwrap_or_default();
        let mut rt_lines = Vec::new();
        let mut was_interrupted = false;
        loop {
            while let Ok(line) = self.running[rt].lines.try_recv() {
                if echo {
                    println!("{line}");
                }
                rt_lines.push(line);
            }
            if let Ok(Some(status)) = self.running[rt].child.try_wait() {
                self.running[rt].status = Some(status);
                break;
            }
            if !was_interrupted && interrupted() {
                was_interrupted = true;
                signal(&self.running[rt].child, libc::SIGINT);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        // The rest of the rt-loop's output (the reader thread ends with the pipe).
        while let Ok(line) = self.running[rt]
            .lines
            .recv_timeout(Duration::from_millis(200))
        {
            if echo {
                println!("{line}");
            }
            rt_lines.push(line);
        }
        stop_all(&mut self.running, self.options.grace);
        let _ = dlo_ipc::graph::cleanup(&self.prefix);
        let exits = self
            .running
            .iter()
            .map(|r| (r.role.name(), r.status.and_then(|s| s.code())))
            .collect();
        RunOutcome {
            rt_loop: self.running[rt].status.and_then(|s| s.code()),
            exits,
            rt_loop_lines: rt_lines,
            interrupted: was_interrupted,
            leftovers: dlo_ipc::graph::leftovers(&self.prefix),
        }
    }
}

/// Starts the graph of `config` (saved at `graph_file`) and supervises it to the end of its
/// episode ([`Graph::start`] + [`Graph::supervise`]).
pub fn launch(
    config: &GraphConfig,
    graph_file: &Path,
    options: &LaunchOptions,
    interrupted: &dyn Fn() -> bool,
) -> Result<RunOutcome, LaunchError> {
    Ok(Graph::start(config, graph_file, options)?.supervise(interrupted))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::tests::sample;

    #[test]
    fn a_missing_executable_is_found_before_anything_starts() {
        let dir = tempfile::tempdir().unwrap();
        let config = sample();
        let graph_file = dir.path().join("graph.toml");
        let e = Graph::start(&config, &graph_file, &LaunchOptions::new(dir.path().into()))
            .err()
            .unwrap();
        assert!(
            matches!(&e, LaunchError::Missing { path } if path.ends_with("recorder")),
            "{e}"
        );
    }
}
