//! What the end-to-end tests of the `dlograsp` binary share.
#![allow(dead_code)] // each test target uses its own part of this

use std::path::Path;
use std::process::{Command, Output};

/// Runs the `dlograsp` binary with `args` to completion.
pub fn dlograsp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dlograsp"))
        .args(args)
        .output()
        .expect("run dlograsp")
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
