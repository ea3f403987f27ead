//! The `robot-replay` executable refuses bad invocations with one line naming what is wrong.

#![allow(clippy::unwrap_used, clippy::expect_used)] // test helper outside `#[test]`
use std::process::Command;

fn run(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_robot-replay"))
        .args(args)
        .output()
        .expect("the executable runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn usage_and_bad_graph_files_are_named() {
    let (code, err) = run(&[]);
    assert_eq!(code, 1);
    assert!(
        err.starts_with("robot-replay: usage: robot-replay --graph FILE"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.toml");
    let (code, err) = run(&["--graph", missing.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("missing.toml"), "{err}");
    let bad = dir.path().join("graph.toml");
    std::fs::write(&bad, "[graph]\nprefix = \"p\"\nspeed = 3\n").unwrap();
    let (code, err) = run(&["--graph", bad.to_str().unwrap()]);
    assert_eq!(code, 1);
    assert!(err.contains("graph.toml") && err.contains("speed"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
