//! Helpers the CLI tests share: run the shipped binary as a user would.
#![allow(dead_code)] // each test file uses its own subset
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `handoff` with `args` (no backtraces, as a user sees errors).
pub fn handoff(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_handoff"))
        .args(args)
        .env("RUST_BACKTRACE", "0")
        .output()
        .expect("the handoff binary runs")
}

/// Runs `handoff`, requires success, returns its stdout.
pub fn ok(args: &[&str]) -> String {
    let out = handoff(args);
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "handoff {args:?} failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// Runs `handoff`, requires failure with `expected` in stderr.
pub fn refused(args: &[&str], expected: &str) {
    let out = handoff(args);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "handoff {args:?} should fail");
    assert!(
        stderr.contains(expected),
        "expected `{expected}` in:\n{stderr}"
    );
}

/// A path under `crates/`.
pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(path)
}

/// A path as the `&str` argument it is passed as.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}
