//! What the integration tests share: the binary under test, temporary files, frictiond's
//! commands run as a user would, the cantools check of output frames, and child processes
//! stopped with SIGTERM ([`process`]), issue 11's coverage and validity checks
//! ([`coverage`]); with `--features vcan-tests` also the vcan bench's
//! sockets and can-utils ([`vcan`]).
//!
//! Temporary files live in a [`TempDir`] from [`temp_dir`], removed when it is dropped, so
//! also when a test fails (the panic unwinds through the test and drops it).

// Each test binary compiles this module and uses a part of it.
#![allow(dead_code)]

pub mod coverage;
pub mod mqtt;
pub mod process;
#[cfg(feature = "vcan-tests")]
pub mod vcan;

use std::path::Path;
use std::process::Command;

use tempfile::TempDir;

/// A fresh directory for one test's files, removed on drop.
pub fn temp_dir() -> TempDir {
    tempfile::Builder::new()
        .prefix("frictiond-test-")
        .tempdir()
        .expect("cannot create a temporary directory")
}

/// The frictiond binary under test. With `FRICTIOND_TEST_RUNNER` set (scripts/test's arm64
/// phase: `qemu-aarch64 -L /usr/aarch64-linux-gnu`), through that command, as cargo runs the
/// test binary itself: a cross-built frictiond cannot be exec'd directly without binfmt_misc.
pub fn frictiond() -> Command {
    let binary = env!("CARGO_BIN_EXE_frictiond");
    match std::env::var("FRICTIOND_TEST_RUNNER") {
        Ok(runner) if !runner.trim().is_empty() => {
            let mut words = runner.split_whitespace();
            let mut command = Command::new(words.next().unwrap());
            command.args(words).arg(binary);
            command
        }
        _ => Command::new(binary),
    }
}

/// `frictiond simulate --scenario SCENARIO --duration SECONDS --candump LOG` (plus `extra`).
pub fn simulate_candump(scenario: &str, seconds: u32, extra: &[&str], log: &Path) {
    let s = frictiond()
        .args([
            "simulate",
            "--scenario",
            scenario,
            "--duration",
            &seconds.to_string(),
        ])
        .args(extra)
        .arg("--candump")
        .arg(log)
        .status()
        .expect("frictiond simulate");
    assert!(s.success(), "frictiond simulate: {s}");
}

/// `frictiond replay ARGS --json`, parsed.
pub fn replay_json(args: &[&str]) -> serde_json::Value {
    let o = frictiond()
        .arg("replay")
        .args(args)
        .arg("--json")
        .output()
        .expect("frictiond replay");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("replay --json prints JSON")
}

/// The interpreter that has cantools. scripts/test passes the interpreter itself: under QEMU a
/// pyenv shim takes seconds to start.
pub fn python() -> Command {
    Command::new(std::env::var("PYTHON").unwrap_or_else(|_| "python3".into()))
}

/// Decodes the FRICTION_ESTIMATE frames of a candump log with cantools
/// (tests/tools/check_friction_frames.py), which also checks the CRC and the counter.
pub fn check_frames(log: &Path) -> serde_json::Value {
    let o = python()
        .arg("tests/tools/check_friction_frames.py")
        .arg(log)
        .output()
        .expect("python3 with cantools is needed (pip install cantools)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("the checker prints JSON")
}
