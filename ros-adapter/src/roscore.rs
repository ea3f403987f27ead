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
    /// Stops a `roscore` started here, with the master and rosout it started (its process
    /// group): SIGINT as Ctrl-C would, then SIGKILL after 5 s; returns once the master's port
    /// no longer answers (at most 5 s more).
    fn drop(&mut self) {
        let Some(mut core) = self.core.take() else {
            return;
        };
        let group = core.id() as i32;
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

#[cfg(test)]
mod tests {
    use super::*;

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
