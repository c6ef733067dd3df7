//! Sockets on the bench's vcan interfaces, and the can-utils (candump, canplayer, cansend).
//!
//! The vcan tests run where `vcan0` (classic) and `vcan1` (CAN FD MTU) exist: natively on a
//! kernel with vcan, or in the VM that `scripts/test` boots. Nothing here skips: a missing
//! interface or tool is a test failure with a message that says what is missing.

use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use socketcan::{CanFdSocket, CanFrame, CanSocket, EmbeddedFrame, Frame, Socket, SocketOptions};

use super::process::Process;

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
