//! Helpers shared by the CLI integration tests.
#![allow(dead_code)]

use std::process::{Command, Output};

/// Runs the `ssdf` binary under test.
pub fn ssdf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssdf")).args(args).output().expect("run ssdf")
}

/// Asserts success and returns stdout.
pub fn ok(out: &Output) -> String {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Asserts a clean failure whose stderr mentions `needle`.
pub fn fails_with(out: &Output, needle: &str) {
    assert!(!out.status.success());
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!e.contains("panicked") && e.contains(needle), "stderr: {e}");
}

/// Asserts the command ran to its end — exit 0, or 3 (no valid result: an unsolved plan, an
/// endpoint in collision) — and returns its exit code and stdout.
pub fn ran(out: &Output) -> (i32, String) {
    let code = out.status.code().unwrap_or(-1);
    assert!(code == 0 || code == 3, "exit {code}, stderr: {}", String::from_utf8_lossy(&out.stderr));
    (code, String::from_utf8_lossy(&out.stdout).into_owned())
}
