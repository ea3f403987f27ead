//! The thin `main` shared by every process: `<process> --graph FILE`.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::config::GraphConfig;

/// An error and its chain of sources on one line: `error: source: source's source`. A source
/// whose message its error already ends with (the `#[error("…: {0}")]` style) is not repeated.
pub fn error_line(error: &dyn std::error::Error) -> String {
    let mut line = error.to_string();
    let mut last = line.clone();
    let mut source = error.source();
    while let Some(e) = source {
        let text = e.to_string();
        if !last.ends_with(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        last = text;
        source = e.source();
    }
    line.replace('\n', " ")
}

/// Keeps freed memory for reuse ([`dlo_ipc::memory::keep_freed_memory`]: no page faults for a
/// cycle's image buffers), parses `--graph FILE`, installs the SIGINT/SIGTERM handler, loads the
/// configuration and runs `run`; its `Ok(code)` is the exit status. Every error is one stderr
/// line `<name>: …` (the error and its sources, [`error_line`]), status 1.
pub fn main<E: std::error::Error>(
    name: &str,
    run: impl FnOnce(&GraphConfig) -> Result<u8, E>,
) -> ExitCode {
    // A tuning, not a requirement: without glibc the process runs as before.
    dlo_ipc::memory::keep_freed_memory();
    let mut args = std::env::args().skip(1);
    let graph = match (args.next().as_deref(), args.next(), args.next()) {
        (Some("--graph"), Some(file), None) => PathBuf::from(file),
        _ => {
            eprintln!("{name}: usage: {name} --graph FILE (the run's graph.toml, written by `dlograsp run`)");
            return ExitCode::FAILURE;
        }
    };
    if let Err(e) = dlo_ipc::stop::install() {
        eprintln!("{name}: {}", error_line(&e));
        return ExitCode::FAILURE;
    }
    let config = match GraphConfig::load(&graph) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("{name}: {}", error_line(&e));
            return ExitCode::FAILURE;
        }
    };
    match run(&config) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("{name}: {}", error_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// Checks, for the tests of every process, that the executable `exe` (node name `name`)
/// refuses a missing `--graph`, a missing file and an unknown key, each with one stderr line
/// naming what is wrong and exit status 1. Panics otherwise.
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
pub fn assert_refuses_bad_invocations(exe: &std::path::Path, name: &str) {
    let run = |args: &[&std::ffi::OsStr]| {
        let out = std::process::Command::new(exe)
            .args(args)
            .output()
            .expect("the executable runs");
        (
            out.status.code().unwrap_or(-1),
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    };
    let (code, err) = run(&[]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.starts_with(&format!("{name}: usage: {name} --graph FILE")),
        "{err}"
    );
    let dir = std::env::temp_dir().join(format!("dlograsp-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("missing.toml");
    let (code, err) = run(&["--graph".as_ref(), missing.as_os_str()]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("missing.toml"), "{err}");
    let bad = dir.join("graph.toml");
    std::fs::write(&bad, "[graph]\nprefix = \"p\"\nspeed = 3\n").unwrap();
    let (code, err) = run(&["--graph".as_ref(), bad.as_os_str()]);
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("graph.toml") && err.contains("speed"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot open the frames")]
    struct Outer(#[source] Inner);

    #[derive(Debug, thiserror::Error)]
    #[error("SubscriberCreateError::ExceedsMaxSupportedSubscribers\non two lines")]
    struct Inner;

    #[derive(Debug, thiserror::Error)]
    #[error("method: {0}")]
    struct Repeats(#[source] Inner);

    #[test]
    fn an_error_chain_is_one_line() {
        assert_eq!(
            error_line(&Repeats(Inner)),
            "method: SubscriberCreateError::ExceedsMaxSupportedSubscribers on two lines"
        );
        assert_eq!(
            error_line(&Outer(Inner)),
            "cannot open the frames: SubscriberCreateError::ExceedsMaxSupportedSubscribers on two lines"
        );
    }
}
