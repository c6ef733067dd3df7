//! Tests on real vcan interfaces, holding our socket code against can-utils.
//!
//! Built only with `--features vcan-tests` and run by `scripts/test`, natively or in a VM.
//! They fail, never skip, when the interfaces or tools are missing.

mod support;

use std::io::Write;
use std::time::Duration;

use socketcan::{
    CanAnyFrame, CanFdFrame, CanFilter, CanFrame, EmbeddedFrame, ExtendedId, Frame, Socket,
    SocketOptions, StandardId,
};
use support::process::Process;
use support::vcan::*;
use support::*;

const TIMEOUT: Duration = Duration::from_secs(5);

fn std_frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(StandardId::new(id).unwrap(), data).unwrap()
}

fn ext_frame(id: u32, data: &[u8]) -> CanFrame {
    CanFrame::new(ExtendedId::new(id).unwrap(), data).unwrap()
}

/// Sends `frames` through the socketcan crate and checks that candump -L shows each exactly.
fn assert_candump_shows(frames: &[CanFrame]) {
    let mut dump = candump(VCAN, frames.len(), &[]);
    let socket = open(VCAN);
    for f in frames {
        send(&socket, f);
    }
    let status = dump.wait(TIMEOUT);
    assert!(status.success(), "candump: {status}");
    let seen = candump_frames(&dump.stdout_text());
    let expected: Vec<String> = frames
        .iter()
        .map(|f| format!("{VCAN} {}", candump_text(f)))
        .collect();
    assert_eq!(seen, expected);
}

#[test]
fn standard_frames_of_every_length_appear_in_candump_exactly() {
    let frames: Vec<CanFrame> = (0..=8u8)
        .map(|dlc| {
            let data: Vec<u8> = (0..dlc).map(|i| 0x11 * (i + 1)).collect();
            std_frame(0x100 + dlc as u16, &data)
        })
        .chain([std_frame(0x7FF, &[0xFF; 8]), std_frame(0x000, &[0x00])])
        .collect();
    assert_candump_shows(&frames);
}

#[test]
fn extended_frames_appear_in_candump_exactly() {
    let frames = [
        ext_frame(0x1234_5678, &[0xDE, 0xAD, 0xBE, 0xEF]),
        ext_frame(0x1FFF_FFFF, &[]),
        // An extended ID that fits in 11 bits must still be written with 8 digits.
        ext_frame(0x123, &[1, 2, 3]),
    ];
    assert_candump_shows(&frames);
}

#[test]
fn remote_frames_appear_in_candump_exactly() {
    let frames = [
        CanFrame::new_remote(StandardId::new(0x321).unwrap(), 0).unwrap(),
        CanFrame::new_remote(StandardId::new(0x322).unwrap(), 4).unwrap(),
        CanFrame::new_remote(ExtendedId::new(0x18DA_F110).unwrap(), 8).unwrap(),
    ];
    assert_candump_shows(&frames);
}

#[test]
fn frames_from_cansend_arrive_on_our_socket() {
    let socket = open(VCAN);
    let cases = [
        ("1F334455#1122334455667788", 0x1F33_4455, true, false),
        ("5A1#11.22.33", 0x5A1, false, false),
        ("123#R", 0x123, false, true),
    ];
    for (text, id, extended, remote) in cases {
        cansend(VCAN, text);
        let got = collect(&socket, with_id(id), 1, TIMEOUT);
        assert_eq!(got.len(), 1, "{text} did not arrive");
        let f = &got[0];
        assert_eq!(f.is_extended(), extended, "{text}");
        assert_eq!(f.is_remote_frame(), remote, "{text}");
        let canonical = text.replace('.', "");
        assert_eq!(candump_text(f), canonical);
    }
}

#[test]
fn a_log_played_by_canplayer_arrives_complete_and_in_order() {
    // 300 frames, mixed IDs and lengths, 1 ms apart, recorded on "can0".
    let dir = temp_dir();
    let log_path = dir.path().join("canplayer.log");
    let mut log = std::io::BufWriter::new(std::fs::File::create(&log_path).unwrap());
    let mut expected = Vec::new();
    for i in 0..300u32 {
        let f = if i % 3 == 0 {
            ext_frame(0x1800_0000 | i, &i.to_be_bytes())
        } else {
            let len = (i % 9) as usize;
            let data: Vec<u8> = (0..len).map(|k| (i as u8).wrapping_add(k as u8)).collect();
            std_frame((0x200 + i) as u16, &data)
        };
        writeln!(
            log,
            "({}.{:06}) can0 {}",
            1_700_000_000 + i / 1000,
            (i % 1000) * 1000,
            candump_text(&f)
        )
        .unwrap();
        expected.push(candump_text(&f));
    }
    log.flush().unwrap();
    drop(log);
    // Read while canplayer plays: a socket left unread fills its receive buffer and the
    // kernel drops what does not fit (about 280 classic frames with the default buffer).
    let socket = open(VCAN);
    let count = expected.len();
    let reader = std::thread::spawn(move || collect(&socket, |_| true, count, TIMEOUT));
    std::thread::sleep(Duration::from_millis(100));
    let status = canplayer(&[&format!("{VCAN}=can0")], &log_path);
    assert!(status.success(), "canplayer: {status}");
    let got: Vec<String> = reader.join().unwrap().iter().map(candump_text).collect();
    assert_eq!(got.len(), expected.len(), "frames lost");
    assert_eq!(got, expected);
}

#[test]
fn a_kernel_filter_passes_only_the_ids_asked_for() {
    let rx = open(VCAN);
    // The EFF flag in the mask, or a standard filter would also pass extended IDs.
    let mask = libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG | libc::CAN_RTR_FLAG;
    rx.set_filters(&[CanFilter::new(0x123, mask), CanFilter::new(0x456, mask)])
        .unwrap();
    let tx = open(VCAN);
    let frames = [
        std_frame(0x124, &[1]),
        ext_frame(0x123, &[2]),
        std_frame(0x123, &[3]),
        std_frame(0x789, &[4]),
        std_frame(0x456, &[5]),
        ext_frame(0x456, &[6]),
        std_frame(0x123, &[7]),
    ];
    for f in &frames {
        send(&tx, f);
    }
    let got: Vec<String> = collect(&rx, |_| true, 10, Duration::from_millis(500))
        .iter()
        .map(candump_text)
        .collect();
    assert_eq!(got, ["123#03", "456#05", "123#07"]);
}

#[test]
fn can_fd_frames_round_trip_on_the_fd_interface() {
    let rx = open_fd(VCAN_FD);
    let tx = open_fd(VCAN_FD);
    let data: Vec<u8> = (0..64u8).collect();
    let mut fd = CanFdFrame::new(StandardId::new(0x1A0).unwrap(), &data).unwrap();
    fd.set_brs(true);
    let fd_ext = CanFdFrame::new(ExtendedId::new(0x0ABC_DEF0).unwrap(), &data[..12]).unwrap();
    let mut dump = candump(VCAN_FD, 2, &[]);
    tx.write_frame(&fd).unwrap();
    tx.write_frame(&fd_ext).unwrap();
    let got = collect(&rx, |_| true, 2, TIMEOUT);
    assert_eq!(got.len(), 2);
    match &got[0] {
        CanAnyFrame::Fd(f) => {
            assert_eq!(f.raw_id(), 0x1A0);
            assert_eq!(f.data(), &data[..]);
            assert!(f.is_brs());
        }
        other => panic!("expected an FD frame, got {other:?}"),
    }
    match &got[1] {
        CanAnyFrame::Fd(f) => {
            assert!(f.is_extended());
            assert_eq!(f.data(), &data[..12]);
        }
        other => panic!("expected an FD frame, got {other:?}"),
    }
    assert!(dump.wait(TIMEOUT).success());
    let hex: String = data.iter().map(|b| format!("{b:02X}")).collect();
    // The flags nibble: BRS = 1, ESI = 2, and this candump also sets FDF = 4 (CANFD_FDF), so
    // a BRS frame reads `##5` and a plain FD frame `##4`.
    assert_eq!(
        candump_frames(&dump.stdout_text()),
        [
            format!("{VCAN_FD} 1A0##5{hex}"),
            format!("{VCAN_FD} 0ABCDEF0##4{}", &hex[..24]),
        ]
    );
}

// ---- The gateway on vcan: frictiond run, fed by canplayer, watched by candump. ----

use std::process::{Command, Stdio};

fn mean_mu_after(frames: &[serde_json::Value], from: f64) -> f64 {
    let v: Vec<f64> = frames
        .iter()
        .filter(|f| f["t"].as_f64().unwrap() >= from)
        .map(|f| f["MU"].as_f64().unwrap())
        .collect();
    v.iter().sum::<f64>() / v.len() as f64
}

/// Input timeout of the daemon under test. The example's 50 ms is right for a car, but under
/// QEMU's software emulation on a loaded host canplayer itself can stall that long.
const TEST_TIMEOUT_MS: u64 = 200;

/// examples/frictiond.toml with the test's input timeouts, written into `dir`.
fn daemon_config(dir: &std::path::Path) -> std::path::PathBuf {
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/frictiond.dbc");
    let path = dir.join("daemon.toml");
    std::fs::write(&path, daemon_config_text(dbc)).unwrap();
    path
}

/// The text of examples/frictiond.toml with the test's input timeouts and the DBC at `dbc`.
fn daemon_config_text(dbc: &str) -> String {
    let example = std::fs::read_to_string("examples/frictiond.toml").unwrap();
    example
        .replace("\"../dbc/frictiond.dbc\"", &format!("{dbc:?}"))
        .replace(
            "timeout_ms = 50",
            &format!("timeout_ms = {TEST_TIMEOUT_MS}"),
        )
        .replace(
            "timeout_ms = 100",
            &format!("timeout_ms = {TEST_TIMEOUT_MS}"),
        )
}

/// `frictiond run` on vcan0, once it says it is running (its socket is open then, and its
/// config read: the config's directory goes when this returns).
fn start_daemon() -> Process {
    let dir = temp_dir();
    start_daemon_with(&daemon_config(dir.path()))
}

/// `frictiond run --config CONFIG` on vcan0, once it says it is running.
fn start_daemon_with(config: &std::path::Path) -> Process {
    let p = Process::spawn(
        frictiond()
            .arg("run")
            .arg("--config")
            .arg(config)
            .args(["--interface", VCAN])
            .stderr(Stdio::piped()),
    );
    let start = std::time::Instant::now();
    p.wait_for_stderr("running", DAEMON_START_TIMEOUT);
    eprintln!(
        "frictiond run: running after {:.2} s",
        start.elapsed().as_secs_f64()
    );
    p
}

/// How long `frictiond run` may take to open its socket. Under QEMU's software emulation on a
/// loaded host (load average 6 on 2 cores) two starts of seven took over 5 s between reading
/// the config and opening the socket, in each of two runs, while the same tests on their own
/// passed; 20 s is not a claim about the daemon, only room for the emulator.
const DAEMON_START_TIMEOUT: Duration = Duration::from_secs(20);

#[test]
fn a_synthetic_drive_through_the_daemon_converges_and_goes_stale_when_inputs_stop() {
    let dir = temp_dir();
    let drive = dir.path().join("drive.log");
    simulate_candump("ramp", 7, &[], &drive);

    let mut daemon = start_daemon();
    require_tool("candump");
    let mut dump = Process::spawn(
        Command::new("candump")
            .args(["-L", VCAN])
            .stdout(Stdio::piped()),
    );
    std::thread::sleep(SPAWN_SETTLE);
    assert!(canplayer(&[], &drive).success());
    // Inputs have stopped: let the daemon report it, then stop everything.
    std::thread::sleep(Duration::from_millis(800));
    let status = daemon.terminate(TIMEOUT);
    let log = daemon.stderr_text();
    assert!(
        status.success(),
        "frictiond run exited with {status}: {log}"
    );
    assert!(log.contains("SIGTERM") && log.contains("stopped"), "{log}");
    dump.terminate(TIMEOUT);
    let captured = dump.stdout_text();
    let capture = dir.path().join("capture.log");
    std::fs::write(&capture, &captured).unwrap();

    let checked = check_frames(&capture);
    assert_eq!(checked["crc_bad"], 0, "CRC errors");
    assert_eq!(checked["counter_bad"], 0, "counter jumps");
    let frames = checked["frames"].as_array().unwrap().clone();
    assert!(frames.len() >= 60, "{} output frames", frames.len());

    // The last input frame's time, from the same capture.
    let last_input = captured
        .lines()
        .filter(|l| l.contains(" 101#"))
        .filter_map(|l| l[1..l.find(')')?].parse::<f64>().ok())
        .fold(f64::NAN, f64::max);
    // Converged while driving: the 2 s before the inputs stopped.
    let driving: Vec<_> = frames
        .iter()
        .filter(|f| f["t"].as_f64().unwrap() <= last_input)
        .cloned()
        .collect();
    let mu = mean_mu_after(&driving, last_input - 2.0);
    assert!((mu - 0.4).abs() <= 0.015, "live mu {mu}");
    assert!(
        driving
            .iter()
            .rev()
            .take(10)
            .all(|f| f["VALID"] == 1.0 && f["STATUS"] == 0.0),
        "the last frames while driving are valid"
    );
    // Stale within two timeouts plus one output period, and never valid after.
    let after: Vec<_> = frames
        .iter()
        .filter(|f| f["t"].as_f64().unwrap() > last_input + 2e-3 * TEST_TIMEOUT_MS as f64 + 0.1)
        .collect();
    assert!(!after.is_empty(), "frames after the inputs stopped");
    for f in &after {
        assert_eq!(f["STATUS"], 2.0, "input stale: {f}");
        assert_eq!(f["VALID"], 0.0, "{f}");
    }

    // Offline replay of the same drive gives the same estimate.
    let offline = dir.path().join("offline.log");
    let s = frictiond()
        .arg("replay")
        .arg(&drive)
        .args(["--config", "examples/frictiond.toml", "--candump-out"])
        .arg(&offline)
        .status()
        .unwrap();
    assert!(s.success());
    let offline_frames = check_frames(&offline)["frames"].as_array().unwrap().clone();
    let t_end = offline_frames.last().unwrap()["t"].as_f64().unwrap();
    let offline_mu = mean_mu_after(&offline_frames, t_end - 2.0);
    assert!(
        (offline_mu - mu).abs() <= 0.01,
        "offline {offline_mu} vs live {mu}"
    );
}

#[test]
fn bad_frames_are_counted_and_do_not_stop_the_daemon() {
    let mut daemon = start_daemon();
    // Wrong length for a mapped ID, an unmapped ID (filtered by the kernel), and good ones.
    for frame in ["101#00", "101#0011", "555#00112233", "101#0000000000000000"] {
        cansend(VCAN, frame);
    }
    std::thread::sleep(Duration::from_millis(300));
    let status = daemon.terminate(TIMEOUT);
    let log = daemon.stderr_text();
    assert!(status.success(), "{log}");
    assert!(log.contains("frame rejected"), "{log}");
    assert!(log.contains("1 bytes, the DBC says 8"), "{log}");
    assert!(log.contains("rejected: 2"), "{log}");
    assert!(
        log.contains("decoded: 1"),
        "the good frame still decodes: {log}"
    );
}

// ---- The daemon in this process: built by the test, fed on vcan0, stopped by a oneshot. ----

use frictiond::can::dbc::Database;
use frictiond::config::Config;
use frictiond::daemon::{Counters, Daemon};
use frictiond::gateway::pipeline::Pipeline;

/// The pipeline of the test config, built as `frictiond run` builds it.
fn test_pipeline() -> Pipeline {
    let dir = temp_dir();
    let path = daemon_config(dir.path());
    let config = Config::load(&path).unwrap();
    let db = Database::load(&config.dbc_path(&path).unwrap()).unwrap();
    Pipeline::new(&config, db, None).unwrap()
}

/// A [`Daemon`] on vcan0, run on a thread of its own with a current-thread runtime (as
/// `frictiond run` runs it) until [`InProcessDaemon::stop`]. Dropped without `stop` (a test
/// that fails), the oneshot's sender goes and the daemon shuts down all the same.
struct InProcessDaemon {
    stop: tokio::sync::oneshot::Sender<()>,
    thread: std::thread::JoinHandle<Counters>,
}

impl InProcessDaemon {
    /// Returns with the daemon's socket open: every frame sent on vcan0 from now on reaches it.
    fn start() -> Self {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let mut daemon = Daemon::new(VCAN, test_pipeline());
        runtime.block_on(async {
            tokio::time::timeout(TIMEOUT, daemon.reopen())
                .await
                .expect("the daemon did not open vcan0")
        });
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let thread = std::thread::spawn(move || {
            runtime.block_on(daemon.run(async {
                let _ = stopped.await;
            }))
        });
        InProcessDaemon { stop, thread }
    }

    /// Shuts the daemon down and returns its counters; fails the test if `run` has not
    /// returned within [`TIMEOUT`].
    fn stop(self) -> Counters {
        let _ = self.stop.send(());
        let deadline = std::time::Instant::now() + TIMEOUT;
        while !self.thread.is_finished() {
            assert!(
                std::time::Instant::now() < deadline,
                "the daemon did not stop within {TIMEOUT:?} of the shutdown"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        self.thread.join().expect("the daemon's thread panicked")
    }
}

/// What a drive through the in-process daemon gave.
struct Drive {
    counters: Counters,
    /// Frames of the drive log that the daemon's kernel filter passes (its input IDs).
    input_frames: u64,
    /// Every FRICTION_ESTIMATE frame candump saw, as cantools decoded it.
    outputs: Vec<serde_json::Value>,
    /// The capture's time of the last input frame.
    last_input: f64,
}

impl Drive {
    /// The output frames of the `seconds` before the inputs stopped.
    fn settled(&self, seconds: f64) -> Vec<&serde_json::Value> {
        self.outputs
            .iter()
            .filter(|f| {
                let t = f["t"].as_f64().unwrap();
                t <= self.last_input && t >= self.last_input - seconds
            })
            .collect()
    }

    fn settled_mu(&self) -> f64 {
        let settled = self.settled(2.0);
        settled
            .iter()
            .map(|f| f["MU"].as_f64().unwrap())
            .sum::<f64>()
            / settled.len() as f64
    }
}

/// `frictiond simulate --scenario ramp` (7 s, plus `extra`) played by canplayer through an
/// in-process daemon, with candump watching from before the daemon starts until after it
/// stops, so it sees every frame the daemon sent.
fn drive_in_process(extra: &[&str]) -> Drive {
    let dir = temp_dir();
    let log = dir.path().join("drive.log");
    simulate_candump("ramp", 7, extra, &log);
    // VEHICLE_DYNAMICS, STEERING, WHEEL_SPEEDS, VEHICLE_SPEED: every message the example
    // config maps.
    let inputs = [" 101#", " 102#", " 103#", " 104#"];
    let input_frames = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter(|l| inputs.iter().any(|id| l.contains(id)))
        .count() as u64;

    require_tool("candump");
    let mut dump = Process::spawn(
        Command::new("candump")
            .args(["-L", &format!("{VCAN},3A0:7FF,101:7FF")])
            .stdout(Stdio::piped()),
    );
    std::thread::sleep(SPAWN_SETTLE);
    let daemon = InProcessDaemon::start();
    assert!(canplayer(&[], &log).success());
    std::thread::sleep(Duration::from_millis(300));
    let counters = daemon.stop();
    std::thread::sleep(Duration::from_millis(300));
    dump.terminate(TIMEOUT);
    let captured = dump.stdout_text();
    let last_input = captured
        .lines()
        .filter(|l| l.contains(" 101#"))
        .filter_map(|l| l[1..l.find(')')?].parse::<f64>().ok())
        .fold(f64::NAN, f64::max);
    let capture = dir.path().join("capture.log");
    std::fs::write(&capture, &captured).unwrap();
    let checked = check_frames(&capture);
    assert_eq!(checked["crc_bad"], 0, "CRC errors");
    assert_eq!(checked["counter_bad"], 0, "counter jumps");
    Drive {
        counters,
        input_frames,
        outputs: checked["frames"].as_array().unwrap().clone(),
        last_input,
    }
}

/// Every input frame decoded, every output frame sent and seen, nothing else counted. Each
/// FRICTION_ESTIMATE seen came with its FRICTION_BOUNDS. The estimator stepped at
/// `rate_hz` (100 Hz) while the 7 s of inputs were fresh, 5 % of the step times passed over
/// at most (a tick a whole period late: 7 and 13 of about 720 in a VM run under emulation).
fn assert_clean_counters(drive: &Drive) {
    let c = drive.counters;
    assert_eq!(
        c,
        Counters {
            received: drive.input_frames,
            decoded: drive.input_frames,
            sent: 2 * drive.outputs.len() as u64,
            steps: c.steps,
            steps_skipped: c.steps_skipped,
            ..Counters::default()
        },
        "the counters of a clean drive"
    );
    eprintln!("steps {}, skipped {}", c.steps, c.steps_skipped);
    assert!(
        (690..=760).contains(&(c.steps + c.steps_skipped)) && c.steps_skipped <= 36,
        "100 Hz for 7 s, 5 % skipped at most: {c:?}"
    );
}

/// Valid with status ok at the end of the drive, μ within the left-turn test's 0.015 of the
/// road's 0.4; returns the settled μ.
fn assert_converged(drive: &Drive, what: &str) -> f64 {
    let settled = drive.settled(2.0);
    assert!(
        settled.len() >= 15,
        "{what}: {} settled frames",
        settled.len()
    );
    assert!(
        settled
            .iter()
            .rev()
            .take(10)
            .all(|f| f["VALID"] == 1.0 && f["STATUS"] == 0.0),
        "{what}: the last frames while driving are valid: {settled:?}"
    );
    let mu = drive.settled_mu();
    assert!((mu - 0.4).abs() <= 0.015, "{what}: live mu {mu}");
    mu
}

#[test]
fn in_process_a_right_turn_converges_as_its_mirror_image_does() {
    let right = drive_in_process(&["--steer-deg=-3"]);
    let left = drive_in_process(&["--steer-deg=3"]);
    assert_clean_counters(&right);
    assert_clean_counters(&left);
    let mu_right = assert_converged(&right, "right turn");
    let mu_left = assert_converged(&left, "left turn");
    eprintln!("settled mu: right turn {mu_right:.4}, left turn {mu_left:.4}");
    assert!(
        (mu_right - mu_left).abs() <= 0.005,
        "right {mu_right} vs left {mu_left}"
    );
}

#[test]
fn in_process_bad_frames_are_counted_and_the_shutdown_returns_the_counters() {
    let daemon = InProcessDaemon::start();
    // Wrong lengths for a mapped ID, an ID the kernel filter drops, and a good frame.
    for frame in ["101#00", "101#0011", "555#00112233", "101#0000000000000000"] {
        cansend(VCAN, frame);
    }
    let socket = open(VCAN);
    let outputs = collect(&socket, with_id(0x3A0), 2, TIMEOUT);
    assert_eq!(outputs.len(), 2, "output frames while the inputs are bad");
    let c = daemon.stop();
    assert_eq!(
        (
            c.received,
            c.rejected,
            c.decoded,
            c.unmapped,
            c.error_frames
        ),
        (3, 2, 1, 0, 0),
        "{c:?}"
    );
    assert!(
        c.sent >= 2 && c.send_dropped == 0 && c.output_unbuildable == 0,
        "{c:?}"
    );
}

/// Runs an administration command (`ip`, `tc`) to completion; fails the test if it fails.
fn run_ok(program: &str, args: &[&str]) {
    let s = Command::new(program)
        .args(args)
        .status()
        .unwrap_or_else(|e| panic!("cannot run {program}: {e}"));
    assert!(s.success(), "{program} {args:?}: {s}");
}

fn ip_link(args: &[&str]) {
    run_ok("ip", &[&["link"], args].concat());
}

/// Waits for a FRICTION_ESTIMATE frame on a fresh socket; returns how long it took.
fn first_output_within(timeout: Duration) -> Option<Duration> {
    let start = std::time::Instant::now();
    let socket = open(VCAN);
    let got = collect(&socket, with_id(0x3A0), 1, timeout);
    (!got.is_empty()).then(|| start.elapsed())
}

#[test]
fn the_daemon_survives_the_interface_going_down_and_up_and_error_frames() {
    let mut daemon = start_daemon();
    assert!(
        first_output_within(TIMEOUT).is_some(),
        "no output before the test"
    );

    ip_link(&["set", VCAN, "down"]);
    std::thread::sleep(Duration::from_millis(1000));
    ip_link(&["set", VCAN, "up"]);
    let resumed = first_output_within(Duration::from_secs(3));
    let resumed = resumed.expect("output frames did not come back after the link came up");
    assert!(
        resumed <= Duration::from_secs(1),
        "frames resumed after {resumed:?}"
    );

    // An error frame on the bus: counted, logged, not fatal.
    let tx = open(VCAN);
    let err = socketcan::CanErrorFrame::new_error(0x004, &[0, 0x08, 0, 0, 0, 0, 0, 0]).unwrap();
    tx.write_frame(&CanFrame::Error(err)).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        first_output_within(TIMEOUT).is_some(),
        "output stopped after an error frame"
    );

    let status = daemon.terminate(TIMEOUT);
    let log = daemon.stderr_text();
    assert!(status.success(), "{log}");
    assert!(
        log.contains("reopening with backoff") || log.contains("cannot transmit"),
        "{log}"
    );
    assert!(log.contains("error_frames: 1"), "{log}");
    // Logged once per episode, not once per failed write or read.
    assert!(log.matches("cannot transmit").count() <= 2, "{log}");
}

/// User plus system CPU time of a process so far, from /proc/PID/stat.
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    // After the command name in parentheses: state is field 3, utime and stime 14 and 15.
    let fields: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    // SAFETY: sysconf has no preconditions.
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

/// The first word of a field of /proc/PID/status (`VmRSS`, `Uid`, `CapEff`).
fn proc_status(pid: impl std::fmt::Display, field: &str) -> String {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix(field)?.strip_prefix(':'))
        .and_then(|v| v.split_whitespace().next())
        .unwrap_or_else(|| panic!("no {field} in /proc/{pid}/status"))
        .to_string()
}

/// Resident memory of a process.
fn resident_kib(pid: u32) -> u64 {
    proc_status(pid, "VmRSS").parse().expect("VmRSS in KiB")
}

/// An output frame as cantools decoded it: (time, STATUS, VALID, COUNTER).
type Output = (f64, f64, f64, f64);

/// Output frames captured while `during` runs, and the time of the first input frame (0x101)
/// seen on the bus. candump's kernel filter takes only those IDs: under a flood an unfiltered
/// candump overflows its receive buffer and drops frames, ours among them.
fn outputs_while(inputs_too: bool, during: impl FnOnce()) -> (Vec<Output>, Option<f64>) {
    require_tool("candump");
    let filter = if inputs_too {
        format!("{VCAN},3A0:7FF,101:7FF")
    } else {
        format!("{VCAN},3A0:7FF")
    };
    let mut dump = Process::spawn(
        Command::new("candump")
            .args(["-L", &filter])
            .stdout(Stdio::piped()),
    );
    std::thread::sleep(SPAWN_SETTLE);
    during();
    dump.terminate(TIMEOUT);
    let text = dump.stdout_text();
    let first_input = text
        .lines()
        .find(|l| l.contains(" 101#"))
        .and_then(|l| l[1..l.find(')')?].parse::<f64>().ok());
    let dir = temp_dir();
    let capture = dir.path().join("outputs.log");
    std::fs::write(&capture, &text).unwrap();
    let frames = check_frames(&capture)["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let g = |k: &str| f[k].as_f64().unwrap();
            (g("t"), g("STATUS"), g("VALID"), g("COUNTER"))
        })
        .collect();
    (frames, first_input)
}

#[test]
fn a_flood_of_mapped_and_unmapped_ids_leaves_the_output_period_intact() {
    require_tool("cangen");
    let mut daemon = start_daemon();
    let pid = daemon.child.id();
    let rss_before = resident_kib(pid);
    // (CPU seconds, wall seconds) of each flood.
    let mut cpu_used = Vec::new();
    let (frames, _) = outputs_while(false, || {
        // As fast as the bus takes them: an unmapped ID, then a mapped one with random data.
        for args in [["-I", "555"], ["-I", "101"]] {
            let mut flood = Process::spawn(
                Command::new("cangen")
                    .arg(VCAN)
                    .args(["-g", "0", "-L", "8", "-D", "r"])
                    .args(args),
            );
            let (cpu0, t0) = (cpu_seconds(pid), std::time::Instant::now());
            std::thread::sleep(Duration::from_secs(3));
            cpu_used.push((cpu_seconds(pid) - cpu0, t0.elapsed().as_secs_f64()));
            flood.terminate(TIMEOUT);
        }
    });
    let rss_after = resident_kib(pid);
    let status = daemon.terminate(TIMEOUT);
    let log = daemon.stderr_text();
    assert!(status.success(), "{log}");
    let received = counter(&log, "received");
    assert!(
        received >= 1000,
        "the mapped flood reached the daemon: {received}"
    );
    // cangen on vcan outruns any real bus, so the CPU of the mapped flood is put per frame, and
    // then at a real bus's ceiling: 1 Mbit/s carries about 8000 8-byte frames a second.
    let cpu_share: Vec<f64> = cpu_used.iter().map(|(cpu, wall)| cpu / wall).collect();
    let per_frame = cpu_used[1].0 / received as f64;
    let at_bus_ceiling = per_frame * 8000.0;
    eprintln!(
        "flood: daemon CPU {:.1} % of a core under unmapped IDs (kernel-filtered), {:.1} % under \
         {received} mapped frames in 3 s ({:.1} µs a frame, {:.1} % at 8000 frames/s); \
         RSS {rss_before} -> {rss_after} KiB",
        100.0 * cpu_share[0],
        100.0 * cpu_share[1],
        1e6 * per_frame,
        100.0 * at_bus_ceiling
    );
    assert!(
        cpu_share[0] < 0.2,
        "CPU under the unmapped flood: {cpu_share:?}"
    );
    assert!(
        at_bus_ceiling < 0.5,
        "{:.1} µs a mapped frame: {:.0} % of a core at a real bus's ceiling",
        1e6 * per_frame,
        100.0 * at_bus_ceiling
    );
    // Nothing accumulates per frame.
    assert!(
        rss_after <= rss_before + 1024,
        "RSS grew from {rss_before} to {rss_after} KiB"
    );
    let gaps: Vec<f64> = frames.windows(2).map(|w| w[1].0 - w[0].0).collect();
    assert!(
        gaps.len() >= 40,
        "{} output frames in 6 s of flood",
        frames.len()
    );
    let mut sorted = gaps.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    assert!(
        (0.09..=0.11).contains(&median),
        "median output period {median} s"
    );
    let mean = gaps.iter().sum::<f64>() / gaps.len() as f64;
    assert!((0.09..=0.11).contains(&mean), "mean output period {mean} s");
    // Random payloads on a mapped ID are decoded or rejected, never fatal, never valid.
    assert!(
        frames.iter().all(|f| f.2 == 0.0),
        "no valid estimate from random data"
    );
    assert!(log.contains("stopped"), "{log}");
}

#[test]
fn inputs_that_stop_and_return_go_stale_then_valid_again() {
    let dir = temp_dir();
    let drive = dir.path().join("gap.log");
    simulate_candump("ramp", 9, &[], &drive);
    // Cut the frames of 5.0 s ≤ t < 6.0 s: the inputs stop for a second.
    let text = std::fs::read_to_string(&drive).unwrap();
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            let t: f64 = l[1..l.find(')').unwrap()].parse().unwrap();
            !(1_700_000_005.0..1_700_000_006.0).contains(&t)
        })
        .collect();
    std::fs::write(&drive, kept.join("\n") + "\n").unwrap();

    let mut daemon = start_daemon();
    let (frames, first_input) = outputs_while(true, || assert!(canplayer(&[], &drive).success()));
    assert!(daemon.terminate(TIMEOUT).success());
    // The drive's own clock: its first frame is at 0 s.
    let t0 = first_input.expect("the drive was captured");
    let phase = |from: f64, to: f64| -> Vec<(f64, f64)> {
        frames
            .iter()
            .filter(|f| (from..to).contains(&(f.0 - t0)))
            .map(|f| (f.1, f.2))
            .collect()
    };
    // Valid before the gap, "input stale" (2) in it, valid again within 2 s after.
    assert!(
        phase(4.0, 4.9).iter().all(|&(s, v)| s == 0.0 && v == 1.0),
        "{:?}",
        phase(4.0, 4.9)
    );
    let gap = phase(5.4, 5.9);
    assert!(
        !gap.is_empty() && gap.iter().all(|&(s, v)| s == 2.0 && v == 0.0),
        "{gap:?}"
    );
    let after = phase(8.0, 8.9);
    assert!(
        !after.is_empty() && after.iter().all(|&(s, v)| s == 0.0 && v == 1.0),
        "{after:?}"
    );
}

// ---- The shipped unit under a real systemd manager (scripts/under-systemd in the VM). ----

/// Where the bench installs the daemon for systemd: a runtime directory, which the unit's
/// dynamic user can read wherever the repository is checked out (ProtectHome= hides /root).
const BENCH_DIR: &str = "/run/frictiond-bench";
const BENCH_UNIT: &str = "frictiond-bench.service";
/// systemd's runtime unit directory: gone at reboot, so nothing is installed for good.
const RUNTIME_UNITS: &str = "/run/systemd/system";

fn systemctl(args: &[&str]) -> String {
    let out = Command::new("systemctl")
        .args(args)
        .output()
        .expect("systemctl");
    assert!(
        out.status.success(),
        "systemctl {args:?}: {} {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).trim().to_string()
}

fn unit_property(name: &str) -> String {
    systemctl(&["show", "--property", name, "--value", BENCH_UNIT])
}

/// systemd/frictiond.service, installed as the runtime unit `frictiond-bench.service`: bound
/// to the bench interface instead of can0, and with a drop-in for where the binary and config
/// are (as an install under another prefix would have). Everything else, the sandbox
/// included, is the shipped file. Stopped and removed on drop.
struct BenchUnit;

impl BenchUnit {
    fn install() -> Self {
        require_tool("systemctl");
        let state = Command::new("systemctl")
            .arg("is-system-running")
            .output()
            .expect("systemctl");
        let state = String::from_utf8_lossy(&state.stdout).trim().to_string();
        assert!(
            matches!(state.as_str(), "running" | "degraded"),
            "no systemd manager is reachable (systemctl is-system-running: {state:?}): \
             scripts/test runs these tests under one in the VM (scripts/under-systemd); \
             natively, systemd must be PID 1 and the tests run as root"
        );
        let dir = std::path::Path::new(BENCH_DIR);
        std::fs::create_dir_all(dir).unwrap();
        std::fs::copy(env!("CARGO_BIN_EXE_frictiond"), dir.join("frictiond")).unwrap();
        std::fs::copy(
            concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/frictiond.dbc"),
            dir.join("frictiond.dbc"),
        )
        .unwrap();
        std::fs::write(
            dir.join("frictiond.toml"),
            daemon_config_text("frictiond.dbc"),
        )
        .unwrap();

        let shipped = std::fs::read_to_string("systemd/frictiond.service").unwrap();
        let device = "sys-subsystem-net-devices-can0.device";
        assert_eq!(shipped.matches(device).count(), 2, "{shipped}");
        let unit = shipped.replace(device, &format!("sys-subsystem-net-devices-{VCAN}.device"));
        let units = std::path::Path::new(RUNTIME_UNITS);
        std::fs::write(units.join(BENCH_UNIT), unit).unwrap();
        let dropins = units.join(format!("{BENCH_UNIT}.d"));
        std::fs::create_dir_all(&dropins).unwrap();
        std::fs::write(
            dropins.join("bench.conf"),
            format!(
                "[Service]\nExecStart=\n\
                 ExecStart={BENCH_DIR}/frictiond run --config {BENCH_DIR}/frictiond.toml --interface {VCAN}\n\
                 ReadOnlyPaths=\nReadOnlyPaths={BENCH_DIR}\n\
                 # The bench keeps no state (the VM sees the host's /var read-only).\n\
                 StateDirectory=\n"
            ),
        )
        .unwrap();
        systemctl(&["daemon-reload"]);
        BenchUnit
    }
}

impl Drop for BenchUnit {
    fn drop(&mut self) {
        let units = std::path::Path::new(RUNTIME_UNITS);
        let _ = Command::new("systemctl")
            .args(["stop", BENCH_UNIT])
            .status();
        let _ = Command::new("systemctl")
            .args(["reset-failed", BENCH_UNIT])
            .stderr(Stdio::null())
            .status();
        let _ = std::fs::remove_file(units.join(BENCH_UNIT));
        let _ = std::fs::remove_dir_all(units.join(format!("{BENCH_UNIT}.d")));
        let _ = Command::new("systemctl").arg("daemon-reload").status();
        let _ = std::fs::remove_dir_all(BENCH_DIR);
    }
}

fn wall_clock() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

#[test]
fn under_systemd_a_sigkilled_daemon_is_restarted_with_a_fresh_counter_and_no_stale_valid_mu() {
    let dir = temp_dir();
    let drive = dir.path().join("systemd-drive.log");
    // 18 s: valid from about 4 s into the drive, killed at 8 s of wall time (canplayer
    // starts late under a loaded emulation: at 6 s the drive was once not valid yet), and
    // time left after the restart to become valid again.
    simulate_candump("ramp", 18, &[], &drive);
    let _unit = BenchUnit::install();
    // Type=notify: this returns once the daemon has told systemd it is ready.
    systemctl(&["start", BENCH_UNIT]);
    let first_pid = unit_property("MainPID");
    assert_ne!(
        proc_status(&first_pid, "Uid"),
        "0",
        "the unit runs as a dynamic user, not root"
    );
    assert_eq!(
        proc_status(&first_pid, "CapEff"),
        "0000000000000000",
        "no effective capabilities"
    );

    let mut killed_at = 0.0;
    let (frames, _) = outputs_while(true, || {
        let player = std::thread::spawn(move || canplayer(&[], &drive));
        // Converged and valid by then (see the stale-inputs test); then a crash.
        std::thread::sleep(Duration::from_secs(8));
        systemctl(&["kill", "--signal=KILL", "--kill-who=main", BENCH_UNIT]);
        // systemd has sent the signal when systemctl returns (under emulation that takes a
        // while, and the old process goes on sending until then).
        killed_at = wall_clock();
        assert!(player.join().unwrap().success());
    });

    assert_eq!(
        unit_property("NRestarts"),
        "1",
        "Restart=on-failure restarted it"
    );
    let second_pid = unit_property("MainPID");
    assert_ne!(second_pid, first_pid);
    assert_ne!(proc_status(&second_pid, "Uid"), "0");
    assert_eq!(unit_property("ActiveState"), "active");

    let (before, after): (Vec<Output>, Vec<Output>) = frames.iter().partition(|f| f.0 < killed_at);
    // There was a valid μ to go stale: the last frames before the kill were valid.
    assert!(
        before.len() >= 10 && before.iter().rev().take(5).all(|f| f.2 == 1.0),
        "before the kill: {before:?}"
    );
    let restarted = after.first().expect("no output after the restart");
    // RestartSec=1s: a gap of at least that, so this is a new process, not the old one.
    let gap = restarted.0 - before.last().unwrap().0;
    assert!(gap >= 1.0, "output gap {gap} s");
    assert_eq!(restarted.3, 0.0, "first frame after restart: counter 0");
    assert_eq!(
        restarted.2, 0.0,
        "first frame after restart is not valid: nothing stale carried over"
    );
    for (i, f) in after.iter().enumerate() {
        assert_eq!(
            f.3,
            (i % 16) as f64,
            "counter sequence after restart: {after:?}"
        );
    }
    // Valid again from its own inputs before the drive ended.
    let valid_again = after
        .iter()
        .find(|f| f.2 == 1.0)
        .unwrap_or_else(|| panic!("never valid after the restart: {after:?}"));
    eprintln!(
        "restart: no output for {gap:.2} s; valid again {:.2} s after the first frame",
        valid_again.0 - restarted.0
    );
}

/// A root qdisc on vcan0 that drops every frame, removed again on drop (even when the test
/// fails, so the next test has a working bus). A qdisc that drops is what a full transmit queue
/// is on a real CAN interface: sendmsg returns ENOBUFS.
struct FullTransmitQueue;

impl FullTransmitQueue {
    fn on() -> Self {
        require_tool("tc");
        run_ok(
            "tc",
            &["qdisc", "add", "dev", VCAN, "root", "pfifo", "limit", "0"],
        );
        FullTransmitQueue
    }
}

impl Drop for FullTransmitQueue {
    fn drop(&mut self) {
        let _ = Command::new("tc")
            .args(["qdisc", "del", "dev", VCAN, "root"])
            .status();
    }
}

/// The number after `name: ` in the daemon's final counters line.
fn counter(log: &str, name: &str) -> u64 {
    let key = format!("{name}: ");
    let at = log
        .rfind(&key)
        .unwrap_or_else(|| panic!("no {name} in {log}"));
    log[at + key.len()..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{name} is not a number in {log}"))
}

#[test]
fn a_full_transmit_queue_is_counted_logged_once_and_not_fatal() {
    // The same ENOBUFS a CAN tool sees, so the qdisc does what this test claims.
    {
        let _full = FullTransmitQueue::on();
        let out = Command::new("cansend")
            .args([VCAN, "123#11"])
            .output()
            .expect("cansend");
        let said = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && said.contains("No buffer space available"),
            "cansend under the dropping qdisc: {} {said}",
            out.status
        );
    }

    let mut daemon = start_daemon();
    assert!(
        first_output_within(TIMEOUT).is_some(),
        "no output before the test"
    );
    let full_for = Duration::from_millis(1500);
    {
        let _full = FullTransmitQueue::on();
        std::thread::sleep(full_for);
    }
    let resumed = first_output_within(Duration::from_secs(3))
        .expect("output frames did not come back after the queue drained");
    assert!(
        resumed <= Duration::from_secs(1),
        "frames resumed after {resumed:?}"
    );
    assert!(
        daemon.child.try_wait().unwrap().is_none(),
        "the daemon exited"
    );

    let status = daemon.terminate(TIMEOUT);
    let log = daemon.stderr_text();
    assert!(status.success(), "{log}");
    // FRICTION_ESTIMATE and FRICTION_BOUNDS at 10 Hz for 1.5 s: about 30 frames dropped
    // (a loaded machine keeps the queue full up to 2.1 s: 42); fewer than 20 means it was not
    // counted.
    let dropped = counter(&log, "send_dropped");
    assert!(
        (20..=44).contains(&dropped),
        "send_dropped {dropped}: {log}"
    );
    assert!(counter(&log, "sent") > 0, "{log}");
    assert_eq!(
        log.matches("cannot transmit").count(),
        1,
        "logged once per episode: {log}"
    );
    assert!(
        log.contains(&format!("dropped={dropped}")) && log.contains("transmitting again"),
        "the end of the episode is logged with its count: {log}"
    );
}

#[test]
fn under_systemd_a_daemon_that_stops_ticking_is_restarted_by_the_watchdog() {
    let _unit = BenchUnit::install();
    systemctl(&["start", BENCH_UNIT]);
    let first_pid = unit_property("MainPID");
    let mut stopped_at = 0.0;
    let (frames, _) = outputs_while(false, || {
        // A frame of the wrong length: a warning in the journal.
        cansend(VCAN, "101#00");
        std::thread::sleep(Duration::from_secs(1));
        // A hung loop: no ticks, so no watchdog pings (WatchdogSec=2s).
        systemctl(&["kill", "--signal=STOP", "--kill-who=main", BENCH_UNIT]);
        stopped_at = wall_clock();
        // systemd follows the watchdog's SIGABRT with a SIGCONT, so even a stopped process
        // dies; Restart=on-failure starts it again after RestartSec=1s.
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while unit_property("NRestarts") == "0" && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(200));
        }
        std::thread::sleep(Duration::from_secs(2));
    });
    assert_eq!(unit_property("NRestarts"), "1", "the watchdog restarted it");
    assert_ne!(unit_property("MainPID"), first_pid);
    let journal = |priority: &str| {
        let out = Command::new("journalctl")
            .args(["--unit", BENCH_UNIT, "--no-pager", "--output", "cat"])
            .args(["--priority", priority])
            .output()
            .expect("journalctl");
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let all = journal("debug");
    assert!(all.contains("Watchdog timeout"), "systemd says why: {all}");
    // The daemon's lines carry no second timestamp (the journal stamps them) and their level
    // as the journal priority: the start-up line is info, the rejected frame a warning.
    let running = "INFO frictiond::daemon: running";
    assert!(
        all.lines().any(|l| l.trim_start().starts_with(running)),
        "{all}"
    );
    let warnings = journal("warning");
    assert!(
        warnings.contains("frame rejected") && !warnings.contains(running),
        "journalctl --priority warning: {warnings}"
    );
    let after: Vec<_> = frames.iter().filter(|f| f.0 > stopped_at).collect();
    let first = after.first().expect("no output after the restart");
    let silent = first.0 - stopped_at;
    assert!(silent >= 2.0, "{after:?}");
    eprintln!("watchdog: no output for {silent:.2} s after the daemon stopped ticking");
    assert_eq!(first.3, 0.0, "a fresh counter after the restart");
}

// ---- A real car's example on vcan0: VW MQB frames that cantools encoded. ----

#[test]
fn the_vw_example_on_vcan_rejects_and_counts_spoiled_checksums_and_qualifiers() {
    let dir = temp_dir();
    let drive = dir.path().join("drive.csv");
    let s = frictiond()
        .args(["simulate", "--scenario", "ramp", "--duration", "4", "--csv"])
        .arg(&drive)
        .status()
        .unwrap();
    assert!(s.success());
    // Every 50th LWI_01 with a wrong checksum, every 40th ESP_02 with ESP_QBit_Querb set.
    let log = dir.path().join("vw.log");
    let o = python()
        .arg("tests/tools/encode_car_drive.py")
        .args(["--car", "vw-mqb", "--steering-ratio", "15.6"])
        .arg(&drive)
        .arg(&log)
        .args(["--bad-checksum", "LWI_01:50"])
        .args(["--disqualify", "ESP_02:ESP_QBit_Querb:40"])
        .output()
        .expect("python3 with cantools");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let encoded: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let spoiled = encoded["spoiled"].as_u64().unwrap();
    assert_eq!(spoiled, 8 + 10, "{encoded}");

    let example = std::fs::read_to_string("examples/vw-mqb.toml").unwrap();
    let config = dir.path().join("vw.toml");
    let dbc_dir = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/");
    std::fs::write(
        &config,
        example
            .replace("\"../dbc/", &format!("\"{dbc_dir}"))
            .replace(
                "timeout_ms = 100",
                &format!("timeout_ms = {TEST_TIMEOUT_MS}"),
            ),
    )
    .unwrap();
    let mut daemon = start_daemon_with(&config);
    require_tool("candump");
    let mut dump = Process::spawn(
        Command::new("candump")
            .args(["-L", &format!("{VCAN},3A0:7FF")])
            .stdout(Stdio::piped()),
    );
    std::thread::sleep(SPAWN_SETTLE);
    assert!(canplayer(&["vcan0=can0"], &log).success());
    std::thread::sleep(Duration::from_millis(500));
    let status = daemon.terminate(TIMEOUT);
    let text = daemon.stderr_text();
    assert!(status.success(), "{text}");
    assert!(text.contains(&format!("rejected: {spoiled},")), "{text}");
    assert!(text.contains("LWI_01 (0x086): checksum 0x"), "{text}");
    assert!(
        text.contains("ESP_02 (0x101): lateral_acceleration: the qualifier is 1, 0 means valid"),
        "{text}"
    );
    dump.terminate(TIMEOUT);
    let capture = dir.path().join("capture.log");
    std::fs::write(&capture, dump.stdout_text()).unwrap();
    let checked = check_frames(&capture);
    assert_eq!(checked["crc_bad"], 0, "CRC errors");
    assert_eq!(checked["counter_bad"], 0, "counter jumps");
    assert!(
        checked["frames"].as_array().unwrap().len() >= 30,
        "{checked}"
    );
}

// ---- The Debian package: dpkg -i, the unit under systemd on the bus, dpkg --purge. ----

/// The amd64 package scripts/test builds before the VM (`cargo deb`), or `FRICTIOND_DEB`.
fn package_path() -> std::path::PathBuf {
    let path = std::env::var_os("FRICTIOND_DEB")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(format!(
                "target/debian/frictiond_{}-1_amd64.deb",
                env!("CARGO_PKG_VERSION")
            ))
        });
    assert!(
        path.is_file(),
        "{} is missing: build it with `cargo deb` (scripts/test does)",
        path.display()
    );
    path
}

/// What a mount point is mounted as, from the last line of /proc/self/mountinfo for it.
fn filesystem_type_at(mount_point: &str) -> Option<String> {
    let mountinfo = std::fs::read_to_string("/proc/self/mountinfo").unwrap();
    mountinfo.lines().rev().find_map(|l| {
        let (before, after) = l.split_once(" - ")?;
        let point = before.split_whitespace().nth(4)?;
        let fstype = after.split_whitespace().next()?;
        (point == mount_point).then(|| fstype.to_string())
    })
}

/// dpkg writes to /etc, /usr and /var. The VM (virtme-ng) sees the host's root read-only with
/// a copy-on-write overlay in its own memory on each of them, so a dpkg -i there leaves the
/// host's disk alone: checked here, before anything is installed. Anywhere else this refuses,
/// unless told that installing on this machine is meant (a throw-away box).
fn require_throwaway_root() {
    if std::env::var_os("FRICTIOND_PACKAGE_TEST_ON_THIS_MACHINE").is_some() {
        return;
    }
    for dir in ["/etc", "/usr", "/var"] {
        let fstype = filesystem_type_at(dir);
        assert!(
            matches!(fstype.as_deref(), Some("overlay" | "tmpfs")),
            "{dir} is {fstype:?}, not a copy-on-write overlay: this test would install the \
             package on this machine for good. scripts/test runs it in the VM, where it is \
             (scripts/test --vm); on a box meant for it, set FRICTIOND_PACKAGE_TEST_ON_THIS_MACHINE=1"
        );
    }
}

/// Runs a command with root's full PATH (dpkg needs ldconfig and start-stop-daemon); returns
/// its status, stdout and stderr.
fn run_admin(program: &str, args: &[&str]) -> (bool, String, String) {
    let out = Command::new(program)
        .args(args)
        .env(
            "PATH",
            "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
        )
        .env("DEBIAN_FRONTEND", "noninteractive")
        .output()
        .unwrap_or_else(|e| panic!("cannot run {program}: {e}"));
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
        String::from_utf8_lossy(&out.stderr).trim().to_string(),
    )
}

/// Every path under `root`, symlinks not followed.
fn tree(root: &std::path::Path, into: &mut std::collections::BTreeSet<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(root) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        let is_dir = entry.file_type().map(|t| t.is_dir()).unwrap_or(false);
        into.insert(path.clone());
        if is_dir {
            tree(&path, into);
        }
    }
}

/// What a package could leave behind outside its own files: every path under /etc and
/// /var/lib, and the user and group databases. dpkg's own database (/var/lib/dpkg) and systemd's
/// state (/var/lib/systemd) change as they run whatever is installed, so only their entries
/// that name frictiond count (deb-systemd-helper's records, dpkg's info/frictiond.*), and
/// /var/lib/private itself is systemd's.
#[derive(Debug, PartialEq)]
struct SystemSnapshot {
    paths: std::collections::BTreeSet<std::path::PathBuf>,
    users: String,
    groups: String,
}

impl SystemSnapshot {
    fn take() -> Self {
        let mut all = std::collections::BTreeSet::new();
        tree(std::path::Path::new("/etc"), &mut all);
        tree(std::path::Path::new("/var/lib"), &mut all);
        let paths = all
            .into_iter()
            .filter(|p| {
                let churning = p.starts_with("/var/lib/dpkg") || p.starts_with("/var/lib/systemd");
                // systemd's parent of every DynamicUser= state directory, made at the first
                // one's start and kept (its frictiond/ inside counts).
                let systemds = p == std::path::Path::new("/var/lib/private");
                !systemds && (!churning || p.to_string_lossy().contains("frictiond"))
            })
            .collect();
        SystemSnapshot {
            paths,
            users: std::fs::read_to_string("/etc/passwd").unwrap(),
            groups: std::fs::read_to_string("/etc/group").unwrap(),
        }
    }
}

/// A vcan interface named can0, the bus the shipped unit and config are bound to, so the
/// package runs exactly as installed. Removed on drop, with the package if a test left it.
struct PackageBench;

impl PackageBench {
    fn up() -> Self {
        ip_link(&["add", "dev", "can0", "type", "vcan"]);
        ip_link(&["set", "up", "can0"]);
        PackageBench
    }
}

impl Drop for PackageBench {
    fn drop(&mut self) {
        if std::thread::panicking() {
            let _ = run_admin("dpkg", &["--purge", "frictiond"]);
        }
        let _ = Command::new("ip").args(["link", "del", "can0"]).status();
    }
}

#[test]
fn the_debian_package_installs_runs_under_systemd_on_the_bus_and_purges_clean() {
    require_tool("systemctl");
    require_tool("dpkg");
    let package = package_path();
    require_throwaway_root();
    let (installed, ..) = run_admin("dpkg-query", &["-W", "frictiond"]);
    assert!(
        !installed,
        "frictiond is installed already: nothing to test a clean install on"
    );

    let dir = temp_dir();
    let drive = dir.path().join("drive.log");
    simulate_candump("ramp", 8, &[], &drive);
    let (ok, listing, err) = run_admin("dpkg-deb", &["-c", package.to_str().unwrap()]);
    assert!(ok, "dpkg-deb -c: {err}");
    // `drwxr-xr-x 0/0 0 2026-12-14 00:00 ./usr/bin/`: the path is the last word.
    let shipped: Vec<std::path::PathBuf> = listing
        .lines()
        .filter_map(|l| l.split_whitespace().last())
        .map(|p| std::path::PathBuf::from(p.trim_start_matches('.').trim_end_matches('/')))
        .filter(|p| p.as_os_str().len() > 1)
        .collect();
    assert!(
        shipped
            .iter()
            .any(|p| p == std::path::Path::new("/usr/bin/frictiond"))
    );
    let new_paths: Vec<_> = shipped.iter().filter(|p| !p.exists()).cloned().collect();
    let before = SystemSnapshot::take();
    let _bench = PackageBench::up();

    let clock = std::time::Instant::now();
    let (ok, out, err) = run_admin("dpkg", &["-i", package.to_str().unwrap()]);
    assert!(ok, "dpkg -i: {out}\n{err}");
    let install_took = clock.elapsed();
    let (_, conffiles, _) = run_admin("dpkg-query", &["-W", "-f=${Conffiles}", "frictiond"]);
    for conffile in [
        "/etc/frictiond/frictiond.toml",
        "/etc/frictiond/frictiond.dbc",
    ] {
        assert!(conffiles.contains(conffile), "conffiles: {conffiles}");
    }
    // Installed, not enabled, not started: the box's config comes first.
    let (_, enabled, _) = run_admin("systemctl", &["is-enabled", "frictiond"]);
    assert_eq!(enabled, "disabled");
    let (_, active, _) = run_admin("systemctl", &["is-active", "frictiond"]);
    assert_eq!(active, "inactive");
    // The shipped config works with the installed DBC, as the installed binary reads it.
    let (ok, out, err) = run_admin(
        "/usr/bin/frictiond",
        &["check", "--config", "/etc/frictiond/frictiond.toml"],
    );
    assert!(ok, "frictiond check: {out}\n{err}");

    // BindsTo= can0's device unit: wait until udev has told systemd about the interface.
    let device = "sys-subsystem-net-devices-can0.device";
    let started = std::time::Instant::now();
    while run_admin("systemctl", &["is-active", device]).1 != "active" {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "{device} never became active"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // As the README says: enable --now (Type=notify: back once the daemon is ready).
    let (ok, out, err) = run_admin("systemctl", &["enable", "--now", "frictiond"]);
    assert!(ok, "systemctl enable --now frictiond: {out}\n{err}");
    let show = |property: &str| {
        run_admin(
            "systemctl",
            &["show", "--property", property, "--value", "frictiond"],
        )
        .1
    };
    assert_eq!(show("ActiveState"), "active");
    let pid = show("MainPID");
    assert_ne!(proc_status(&pid, "Uid"), "0", "a dynamic user, not root");

    require_tool("candump");
    let mut dump = Process::spawn(
        Command::new("candump")
            .args(["-L", "can0,3A0:7FF"])
            .stdout(Stdio::piped()),
    );
    std::thread::sleep(SPAWN_SETTLE);
    assert!(canplayer(&["can0=vcan0"], &drive).success());
    std::thread::sleep(Duration::from_millis(500));
    dump.terminate(TIMEOUT);
    let capture = dir.path().join("capture.log");
    std::fs::write(&capture, dump.stdout_text()).unwrap();
    let checked = check_frames(&capture);
    let frames = checked["frames"].as_array().unwrap();
    assert!(frames.len() >= 40, "8 s at 10 Hz: {checked}");
    assert_eq!(checked["crc_bad"], 0, "CRC errors");
    assert_eq!(checked["counter_bad"], 0, "counter jumps");
    // The inputs arrived: the status line counts them (sd_notify STATUS=, once a second).
    let status = show("StatusText");
    let frames_in: u64 = status
        .split("frames in ")
        .nth(1)
        .and_then(|s| s.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no input count in the status line {status:?}"));
    assert!(frames_in > 1000, "{status}");
    let valid = frames.iter().filter(|f| f["VALID"] == 1.0).count();
    eprintln!(
        "package: {} output frames ({valid} valid); status {status:?}",
        frames.len()
    );

    let clock = std::time::Instant::now();
    let (ok, out, err) = run_admin("dpkg", &["--purge", "frictiond"]);
    assert!(ok, "dpkg --purge: {out}\n{err}");
    eprintln!(
        "package: dpkg -i took {:.1} s, dpkg --purge {:.1} s",
        install_took.as_secs_f64(),
        clock.elapsed().as_secs_f64()
    );
    assert_eq!(show("LoadState"), "not-found", "the unit is gone");
    assert!(
        !std::path::Path::new(&format!("/proc/{pid}")).exists(),
        "the daemon (PID {pid}) still runs"
    );
    let left: Vec<_> = new_paths.iter().filter(|p| p.exists()).collect();
    assert!(left.is_empty(), "left behind: {left:?}");
    let after = SystemSnapshot::take();
    let added: Vec<_> = after.paths.difference(&before.paths).collect();
    let removed: Vec<_> = before.paths.difference(&after.paths).collect();
    assert!(
        added.is_empty(),
        "left behind in /etc or /var/lib: {added:?}"
    );
    assert!(
        removed.is_empty(),
        "removed what was there before: {removed:?}"
    );
    assert_eq!(after.users, before.users, "/etc/passwd changed");
    assert_eq!(after.groups, before.groups, "/etc/group changed");
}

// ---- `[output] step_on` (`run --step-on`): the estimator steps on a trigger message ----

/// What one run of the daemon over input cycles gave: the trigger frames (VEHICLE_DYNAMICS)
/// and the FRICTION_ESTIMATE frames candump saw, by their capture time, and the daemon's log.
struct Cycles {
    triggers: Vec<f64>,
    /// (time, STATUS), as cantools decoded them.
    outputs: Vec<(f64, f64)>,
    log: String,
}

/// The test config with `[output] period_ms = 20`, and the daemon on vcan0 with `args`, fed
/// `n` cycles of its four input messages 50 ms apart (VEHICLE_DYNAMICS last: the step then
/// has every input of its cycle), then nothing for 0.5 s.
fn cycles_through_the_daemon(args: &[&str], n: usize) -> Cycles {
    let dir = temp_dir();
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/frictiond.dbc");
    let config = dir.path().join("step-on.toml");
    let text = daemon_config_text(dbc).replace("period_ms = 100", "period_ms = 20");
    std::fs::write(&config, text).unwrap();
    require_tool("candump");
    let mut dump = Process::spawn(
        Command::new("candump")
            .args(["-L", &format!("{VCAN},3A0:7FF,101:7FF")])
            .stdout(Stdio::piped()),
    );
    let mut daemon = Process::spawn(
        frictiond()
            .arg("run")
            .arg("--config")
            .arg(&config)
            .args(["--interface", VCAN])
            .args(args)
            .stderr(Stdio::piped()),
    );
    daemon.wait_for_stderr("running", DAEMON_START_TIMEOUT);
    std::thread::sleep(SPAWN_SETTLE);
    let socket = open(VCAN);
    let start = std::time::Instant::now();
    for k in 0..n {
        let due = start + Duration::from_millis(50 * k as u64);
        if let Some(wait) = due.checked_duration_since(std::time::Instant::now()) {
            std::thread::sleep(wait);
        }
        for id in [0x102, 0x103, 0x104, 0x101] {
            send(&socket, &std_frame(id, &[0; 8]));
        }
    }
    std::thread::sleep(Duration::from_millis(500));
    let status = daemon.terminate(TIMEOUT);
    let log = daemon.stderr_text();
    assert!(status.success(), "{log}");
    std::thread::sleep(Duration::from_millis(100));
    dump.terminate(TIMEOUT);
    let captured = dump.stdout_text();
    let triggers: Vec<f64> = captured
        .lines()
        .filter(|l| l.contains(" 101#"))
        .filter_map(|l| l[1..l.find(')')?].parse().ok())
        .collect();
    assert_eq!(triggers.len(), n, "candump saw every trigger frame");
    let capture = dir.path().join("capture.log");
    std::fs::write(&capture, &captured).unwrap();
    let checked = check_frames(&capture);
    assert_eq!(checked["crc_bad"], 0, "CRC errors");
    assert_eq!(checked["counter_bad"], 0, "counter jumps");
    let outputs = (checked["frames"].as_array().unwrap().iter())
        .map(|f| (f["t"].as_f64().unwrap(), f["STATUS"].as_f64().unwrap()))
        .collect();
    Cycles {
        triggers,
        outputs,
        log,
    }
}

const STALE: f64 = 2.0;

#[test]
fn stepping_on_the_yaw_rate_message_sends_an_output_after_each_trigger_and_the_tick_still_works() {
    let n = 40;
    let run = cycles_through_the_daemon(&["--step-on", "yaw_rate"], n);
    let (first, last) = (run.triggers[0], run.triggers[n - 1]);
    let during = |t: f64| t >= first && t < last + 0.1;
    // From a step: each output that is not stale. Each trigger frame has exactly one, after
    // it and before the next trigger frame, even though the output period (20 ms) would allow
    // two in a 50 ms cycle.
    let stepped: Vec<f64> = (run.outputs.iter())
        .filter(|&&(t, status)| during(t) && status != STALE)
        .map(|&(t, _)| t)
        .collect();
    assert_eq!(
        stepped.len(),
        n,
        "one output a trigger: {stepped:?}\ntrigger frames: {:?}\nevery output (time, STATUS): {:?}",
        run.triggers,
        run.outputs
    );
    let mut latency = Vec::new();
    for (k, &t) in stepped.iter().enumerate() {
        let next = run.triggers.get(k + 1).copied().unwrap_or(last + 0.1);
        assert!(
            t >= run.triggers[k] && t < next,
            "output {k} at {t} is not in its trigger's cycle [{}, {next})",
            run.triggers[k]
        );
        latency.push(t - run.triggers[k]);
    }
    latency.sort_by(f64::total_cmp);
    eprintln!(
        "step_on: trigger frame -> FRICTION_ESTIMATE median {:.0} us, max {:.0} us over {n}",
        latency[n / 2] * 1e6,
        latency[n - 1] * 1e6
    );
    // After the first step's output, a stale output only where the test's own sending stalled
    // past the inputs' timeout (so the daemon was right to say so). Before it one may follow
    // the first trigger frame: the tick that found no trigger yet can run before the daemon
    // reads the frame.
    let after_first_step = |t: f64| t > stepped[0] && t < last + 0.1;
    for &(t, _) in (run.outputs.iter()).filter(|&&(t, s)| after_first_step(t) && s == STALE) {
        let before = run.triggers.iter().rev().find(|&&x| x <= t).unwrap();
        assert!(
            t - before > TEST_TIMEOUT_MS as f64 / 1000.0,
            "a stale output at {t}, {:.0} ms after a trigger frame",
            (t - before) * 1e3
        );
    }
    // The trigger stops: the output goes on saying "input stale", and the log says why.
    let after: Vec<f64> = (run.outputs.iter())
        .filter(|&&(t, s)| t > last && s == STALE)
        .map(|&(t, _)| t)
        .collect();
    assert!(
        after.len() >= 5,
        "stale outputs after the trigger stopped: {after:?}"
    );
    assert!(
        run.log.contains("no trigger frame (output.step_on)"),
        "{}",
        run.log
    );

    // The fixed tick (no --step-on): the output keeps its 20 ms period, two or three a cycle,
    // and the estimator steps on the tick.
    let run = cycles_through_the_daemon(&[], n);
    let (first, last) = (run.triggers[0], run.triggers[n - 1]);
    let during: Vec<&(f64, f64)> = (run.outputs.iter())
        .filter(|&&(t, _)| t >= first && t <= last)
        .collect();
    assert!(
        during.len() >= 2 * n,
        "{} outputs over {n} cycles",
        during.len()
    );
    let mut spacing: Vec<f64> = during.windows(2).map(|w| w[1].0 - w[0].0).collect();
    spacing.sort_by(f64::total_cmp);
    let median = spacing[spacing.len() / 2];
    assert!((median - 0.020).abs() <= 0.002, "median spacing {median}");
    assert!(
        during.iter().filter(|&&&(_, s)| s != STALE).count() >= n,
        "outputs from steps: {during:?}"
    );
    assert!(!run.log.contains("no trigger frame"), "{}", run.log);
}
