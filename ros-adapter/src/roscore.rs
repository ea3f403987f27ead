//! The ROS master of a run (`dlograsp run --ros`, the transport benchmark): the one at a URI if
//! it answers, else a `roscore` started for the run (and stopped with it) when the URI names
//! this machine.

use std::net::{TcpStream, ToSocketAddrs};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context};

/// rosrust's and rospy's default master.
pub const DEFAULT_URI: &str = "http://localhost:11311";

/// How long a started `roscore` may take to answer.
const START_PATIENCE: Duration = Duration::from_secs(30);

/// The master of a run.
#[derive(Debug)]
pub struct Master {
    /// Its URI.
    pub uri: String,
    /// The `roscore` started for the run, if one was.
    core: Option<Child>,
}

/// `host` and `port` of a master URI `http://HOST:PORT[/]`.
pub fn host_port(uri: &str) -> anyhow::Result<(String, u16)> {
    let rest = uri
        .strip_prefix("http://")
        .with_context(|| format!("ROS_MASTER_URI `{uri}` is not http://HOST:PORT"))?;
    let rest = rest.trim_end_matches('/');
    let (host, port) = rest
        .rsplit_once(':')
        .with_context(|| format!("ROS_MASTER_URI `{uri}` has no port"))?;
    let port = port
        .parse()
        .with_context(|| format!("ROS_MASTER_URI `{uri}`: port `{port}`"))?;
    if host.is_empty() {
        bail!("ROS_MASTER_URI `{uri}` has no host");
    }
    Ok((host.to_string(), port))
}

/// Whether something accepts connections at `host:port`.
fn answers(host: &str, port: u16) -> bool {
    let Ok(addrs) = (host, port).to_socket_addrs() else {
        return false;
    };
    addrs
        .into_iter()
        .any(|a| TcpStream::connect_timeout(&a, Duration::from_millis(300)).is_ok())
}

/// Whether `host` names this machine.
pub fn is_local(host: &str) -> bool {
    matches!(host, "localhost" | "127.0.0.1" | "::1")
        || std::fs::read_to_string("/etc/hostname").is_ok_and(|h| h.trim() == host)
}

impl Master {
    /// The master at `uri` if it answers; else, when `uri` is on this machine, a `roscore`
    /// started on its port (its output in `log`). Says which on stderr.
    pub fn ensure(uri: &str, log: &Path) -> anyhow::Result<Master> {
        let (host, port) = host_port(uri)?;
        if answers(&host, port) {
            eprintln!("using the ROS master at {uri}");
            return Ok(Master {
                uri: uri.to_string(),
                core: None,
            });
        }
        if !is_local(&host) {
            bail!("no ROS master answers at {uri} (ROS_MASTER_URI), and it is not on this machine: start roscore there");
        }
        if let Some(dir) = log.parent() {
            std::fs::create_dir_all(dir).with_context(|| format!("{}", dir.display()))?;
        }
        let out = std::fs::File::create(log).with_context(|| format!("{}", log.display()))?;
        let mut command = Command::new("roscore");
        command
            .args(["-p", &port.to_string()])
            .env("ROS_MASTER_URI", uri)
            .stdin(Stdio::null())
            .stdout(out.try_clone()?)
            .stderr(out)
            .process_group(0);
        let core = command.spawn().map_err(|e| {
            anyhow::anyhow!("no ROS master answers at {uri}, and `roscore` cannot be started ({e}): install ROS 1 (tools/setup-ros.sh) or start a master")
        })?;
        let mut master = Master {
            uri: uri.to_string(),
            core: Some(core),
        };
        let end = Instant::now() + START_PATIENCE;
        while !answers(&host, port) {
            if let Some(Ok(Some(status))) = master.core.as_mut().map(|c| c.try_wait()) {
                bail!(
                    "roscore exited ({status}) before answering; see {}",
                    log.display()
                );
            }
            if Instant::now() > end {
                bail!(
                    "roscore did not answer at {uri} within {START_PATIENCE:?}; see {}",
                    log.display()
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        eprintln!(
            "no ROS master answered at {uri}: started roscore (log {}); it stops with the run",
            log.display()
        );
        Ok(master)
    }

    /// Whether this run started the master.
    pub fn started_here(&self) -> bool {
        self.core.is_some()
    }
}

impl Drop for Master {
    /// Stops a `roscore` started here, with the master and rosout it started: SIGINT to its
    /// process group as Ctrl-C would, then after 5 s SIGKILL to the group and to the children
    /// it started (roslaunch puts the master and rosout in sessions of their own, outside the
    /// group, and a roslaunch killed before it stopped them would leave them running); returns
    /// once the master's port no longer answers (at most 5 s more).
    fn drop(&mut self) {
        let Some(mut core) = self.core.take() else {
            return;
        };
        let group = core.id() as i32;
        let started = children(core.id());
        // SAFETY: signalling our own child's process group; no memory is involved.
        unsafe { libc::kill(-group, libc::SIGINT) };
        let end = Instant::now() + Duration::from_secs(5);
        while Instant::now() < end {
            if let Ok(Some(_)) = core.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // SAFETY: as above; the group may be gone already.
        unsafe { libc::kill(-group, libc::SIGKILL) };
        let _ = core.wait();
        for child in started {
            // Only the very process seen above (its start time), not a later one given its pid.
            if process_start(child.pid) == Some(child.start) {
                // SAFETY: a plain kill(2) of a process roscore started; no memory is involved.
                unsafe { libc::kill(child.pid, libc::SIGKILL) };
            }
        }
        // `roscore` is reaped, but the master it started dies on its own time (on a loaded
        // machine, milliseconds later): wait until its port is free, so that a run started
        // next finds no master, not a dying one.
        if let Ok((host, port)) = host_port(&self.uri) {
            let end = Instant::now() + Duration::from_secs(5);
            while answers(&host, port) && Instant::now() < end {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    }
}

/// A process, named by its pid and its start time (clock ticks after boot), which together
/// name one process even when the pid is reused later.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Process {
    pid: i32,
    start: u64,
}

/// The parent pid and start time of `pid`, from `/proc/PID/stat`; `None` when it is gone.
fn parent_and_start(pid: i32) -> Option<(u32, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // "pid (comm) state ppid pgrp ... starttime ...": comm may hold spaces and parentheses, so
    // the fields are counted after its closing one; starttime is the 22nd field of the line.
    let fields: Vec<&str> = stat
        .get(stat.rfind(')')? + 1..)?
        .split_whitespace()
        .collect();
    let ppid = fields.get(1)?.parse().ok()?;
    let start = fields.get(19)?.parse().ok()?;
    Some((ppid, start))
}

/// The start time of `pid`; `None` when it is gone.
fn process_start(pid: i32) -> Option<u64> {
    parent_and_start(pid).map(|(_, start)| start)
}

/// The living children of `parent`, from `/proc` (empty where `/proc` cannot be read).
fn children(parent: u32) -> Vec<Process> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .filter_map(|entry| {
            let pid: i32 = entry.ok()?.file_name().to_str()?.parse().ok()?;
            let (ppid, start) = parent_and_start(pid)?;
            (ppid == parent).then_some(Process { pid, start })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_children_of_a_process_are_found_and_named_by_their_start() {
        // A shell whose child sleeps in a session of its own, as roslaunch starts the master.
        let mut shell = Command::new("sh")
            .args(["-c", "setsid sleep 30 & echo started; wait"])
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let mut line = String::new();
        std::io::BufRead::read_line(
            &mut std::io::BufReader::new(shell.stdout.as_mut().unwrap()),
            &mut line,
        )
        .unwrap();
        // The child is the shell's fork until `setsid` has exec'd `sleep` in it (no second
        // fork: a background job of a shell without job control leads no group).
        let comm = |pid: i32| std::fs::read_to_string(format!("/proc/{pid}/comm")).ok();
        let end = Instant::now() + Duration::from_secs(5);
        let found = loop {
            let found = children(shell.id());
            let slept = found.len() == 1 && comm(found[0].pid).as_deref() == Some("sleep\n");
            if slept || Instant::now() > end {
                break found;
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        assert_eq!(found.len(), 1, "{found:?}");
        let child = found[0];
        assert_eq!(comm(child.pid).as_deref(), Some("sleep\n"));
        assert_eq!(process_start(child.pid), Some(child.start));
        // SAFETY: the sleep this test started.
        unsafe { libc::kill(child.pid, libc::SIGKILL) };
        shell.wait().unwrap();
        // Gone, and its shell reaped it: nothing of it is left under the pid.
        assert_eq!(process_start(child.pid), None);
        assert!(children(std::process::id())
            .iter()
            .all(|c| c.pid != shell.id() as i32));
    }

    #[test]
    fn a_master_uri_gives_host_and_port_or_names_what_is_wrong() {
        assert_eq!(
            host_port("http://localhost:11311").unwrap(),
            ("localhost".into(), 11311)
        );
        assert_eq!(
            host_port("http://10.0.0.2:11312/").unwrap(),
            ("10.0.0.2".into(), 11312)
        );
        for bad in [
            "localhost:11311",
            "http://localhost",
            "http://:11311",
            "http://h:port",
        ] {
            let e = host_port(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{e}");
        }
    }
}
