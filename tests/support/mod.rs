//! Test support for driving frictiond and the can-utils from outside, on real vcan interfaces.
//!
//! The vcan tests run where `vcan0` (classic) and `vcan1` (CAN FD MTU) exist: natively on a
//! kernel with vcan, or in the VM that `scripts/test` boots. Nothing here skips: a missing
//! interface or tool is a test failure with a message that says what is missing.

#![allow(dead_code)]

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use socketcan::{CanFdSocket, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};

/// The classic-CAN interface of the bench.
pub const VCAN: &str = "vcan0";
/// The interface with the CAN FD MTU (72).
pub const VCAN_FD: &str = "vcan1";

/// Time for a freshly spawned can-utils process to bind its socket. Generous, because under
/// QEMU's software emulation a process start takes tens of milliseconds.
pub const SPAWN_SETTLE: Duration = Duration::from_millis(700);

pub fn open(iface: &str) -> CanSocket {
    CanSocket::open(iface).unwrap_or_else(|e| {
        panic!("cannot open {iface}: {e} (the vcan bench provides it: run scripts/test)")
    })
}

pub fn open_fd(iface: &str) -> CanFdSocket {
    CanFdSocket::open(iface).unwrap_or_else(|e| {
        panic!("cannot open {iface} for CAN FD: {e} (the vcan bench provides it: run scripts/test)")
    })
}

pub fn send(socket: &CanSocket, frame: &CanFrame) {
    socket
        .write_frame(frame)
        .unwrap_or_else(|e| panic!("write of {frame:?} failed: {e}"));
}

/// Sends `frames` at `rate` frames per second, paced against the clock (not by sleeping a
/// fixed period per frame, which would drift).
pub fn send_at_rate(socket: &CanSocket, frames: &[CanFrame], rate: f64) {
    let start = Instant::now();
    for (i, f) in frames.iter().enumerate() {
        let due = start + Duration::from_secs_f64(i as f64 / rate);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            thread::sleep(wait);
        }
        send(socket, f);
    }
}

/// Reads frames until `count` of them satisfy `accept`, or `timeout` passes. Returns those
/// that did, in arrival order. Works for classic and FD sockets alike.
pub fn collect<S: Socket>(
    socket: &S,
    accept: impl Fn(&S::FrameType) -> bool,
    count: usize,
    timeout: Duration,
) -> Vec<S::FrameType> {
    let deadline = Instant::now() + timeout;
    let mut out = Vec::new();
    while out.len() < count {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break;
        }
        match socket.read_frame_timeout(left) {
            Ok(f) if accept(&f) => out.push(f),
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => break,
            Err(e) => panic!("read failed: {e}"),
        }
    }
    out
}

/// Frames with this raw ID (standard or extended, as given).
pub fn with_id(id: u32) -> impl Fn(&CanFrame) -> bool {
    move |f| f.raw_id() == id
}

/// The frictiond binary under test.
pub fn frictiond() -> Command {
    Command::new(env!("CARGO_BIN_EXE_frictiond"))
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

/// A child process that is stopped with SIGTERM (and killed if it does not stop). Its piped
/// stdout and stderr are read on threads as they come, so a chatty child never blocks on a
/// full pipe (candump would then not even see its SIGTERM).
pub struct Process {
    pub child: Child,
    name: String,
    stdout: Option<Captured>,
    stderr: Option<Captured>,
}

/// Lines of one stream, collected on a thread.
struct Captured {
    lines: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    done: Option<thread::JoinHandle<()>>,
}

impl Captured {
    fn start(stream: impl Read + Send + 'static) -> Captured {
        let lines = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = lines.clone();
        let done = thread::spawn(move || {
            for line in BufReader::new(stream).lines().map_while(Result::ok) {
                sink.lock().unwrap().push(line);
            }
        });
        Captured {
            lines,
            done: Some(done),
        }
    }

    fn text(&mut self) -> String {
        if let Some(d) = self.done.take() {
            let _ = d.join();
        }
        self.lines.lock().unwrap().join("\n")
    }

    fn contains(&self, pattern: &str) -> bool {
        self.lines
            .lock()
            .unwrap()
            .iter()
            .any(|l| l.contains(pattern))
    }
}

impl Process {
    pub fn spawn(command: &mut Command) -> Process {
        let name = format!("{command:?}");
        let mut child = command
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        let stdout = child.stdout.take().map(Captured::start);
        let stderr = child.stderr.take().map(Captured::start);
        Process {
            child,
            name,
            stdout,
            stderr,
        }
    }

    /// Waits until a line of stderr contains `pattern` (the child is up), or fails the test.
    pub fn wait_for_stderr(&self, pattern: &str, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        let err = self.stderr.as_ref().expect("stderr piped");
        while !err.contains(pattern) {
            assert!(
                Instant::now() < deadline,
                "{} did not print {pattern:?} within {timeout:?}",
                self.name
            );
            thread::sleep(Duration::from_millis(20));
        }
    }

    /// Sends SIGTERM and waits up to `grace` for the exit.
    pub fn terminate(&mut self, grace: Duration) -> ExitStatus {
        // SAFETY: kill(2) on our own child's pid has no memory-safety preconditions.
        unsafe {
            libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM);
        }
        self.wait(grace)
    }

    /// Waits up to `timeout` for the exit; kills the process and fails the test after that.
    pub fn wait(&mut self, timeout: Duration) -> ExitStatus {
        let deadline = Instant::now() + timeout;
        loop {
            match self.child.try_wait() {
                Ok(Some(status)) => return status,
                Ok(None) if Instant::now() < deadline => thread::sleep(Duration::from_millis(10)),
                Ok(None) => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    panic!("{} did not exit within {timeout:?}", self.name);
                }
                Err(e) => panic!("waiting for {}: {e}", self.name),
            }
        }
    }

    /// All of stdout (after the exit: it waits for the stream to close).
    pub fn stdout_text(&mut self) -> String {
        self.stdout.as_mut().map(Captured::text).unwrap_or_default()
    }

    /// All of stderr (after the exit).
    pub fn stderr_text(&mut self) -> String {
        self.stderr.as_mut().map(Captured::text).unwrap_or_default()
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Checks that a can-utils tool is on PATH, with a message that says what to install.
pub fn require_tool(tool: &str) {
    let found = std::env::var_os("PATH")
        .map(|paths| std::env::split_paths(&paths).any(|p| p.join(tool).is_file()))
        .unwrap_or(false);
    assert!(
        found,
        "{tool} not found: install can-utils (apt-get install can-utils)"
    );
}

/// `candump -L` on `iface` that exits after `count` frames. Returns once it is listening.
pub fn candump(iface: &str, count: usize, extra: &[&str]) -> Process {
    require_tool("candump");
    let p = Process::spawn(
        Command::new("candump")
            .arg("-L")
            .arg("-n")
            .arg(count.to_string())
            .args(extra)
            .arg(iface)
            .stdout(Stdio::piped()),
    );
    thread::sleep(SPAWN_SETTLE);
    p
}

/// The frame part of `candump -L` lines (`IFACE ID#DATA`), timestamps dropped.
pub fn candump_frames(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| l.split_once(") ").map(|(_, rest)| rest.trim().to_string()))
        .collect()
}

/// Runs `canplayer` to completion with `args`.
pub fn canplayer(args: &[&str], log: &Path) -> ExitStatus {
    require_tool("canplayer");
    Command::new("canplayer")
        .args(args)
        .arg("-I")
        .arg(log)
        .status()
        .unwrap_or_else(|e| panic!("cannot run canplayer: {e}"))
}

/// Runs `cansend IFACE FRAME`.
pub fn cansend(iface: &str, frame: &str) {
    require_tool("cansend");
    let status = Command::new("cansend")
        .arg(iface)
        .arg(frame)
        .status()
        .unwrap_or_else(|e| panic!("cannot run cansend: {e}"));
    assert!(status.success(), "cansend {iface} {frame}: {status}");
}

/// The candump text of a classic frame: `123#DEADBEEF`, `12345678#…`, `123#R4`.
pub fn candump_text(f: &CanFrame) -> String {
    let id = if f.is_extended() {
        format!("{:08X}", f.raw_id())
    } else {
        format!("{:03X}", f.raw_id())
    };
    if f.is_remote_frame() {
        let dlc = f.dlc();
        return if dlc == 0 {
            format!("{id}#R")
        } else {
            format!("{id}#R{dlc}")
        };
    }
    let data: String = f.data().iter().map(|b| format!("{b:02X}")).collect();
    format!("{id}#{data}")
}

/// Disables receiving this socket's own frames (the default); a helper for clarity in tests.
pub fn quiet(socket: &CanSocket) {
    socket.set_recv_own_msgs(false).expect("recv_own_msgs");
}
