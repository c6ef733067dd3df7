//! A real Mosquitto broker and a `mosquitto_sub` subscriber for the uplink tests, and gpsfake
//! (gpsd playing an NMEA log).
//!
//! The broker listens on a free port of 127.0.0.1 with persistence in the test's directory,
//! so a subscriber's persistent session (and the QoS 1 messages queued for it) survives a
//! restart of the broker; [`Broker::stop`] and [`Broker::start_again`] make an outage.
//! Mosquitto started as root drops to the `mosquitto` user, so its files are made readable
//! (and its directory writable) for it.

use std::net::{TcpListener, TcpStream};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::thread;
use std::time::{Duration, Instant};

use super::process::Process;

/// A free TCP port on 127.0.0.1 (free when this returns; the OS does not reuse it at once).
pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// Makes `path` readable (a directory: also writable) by every user: for Mosquitto's user.
pub fn open_up(path: &Path) {
    let mode = if path.is_dir() { 0o777 } else { 0o644 };
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

/// Waits until something accepts connections on `port`.
pub fn wait_for_port(port: u16, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "nothing listens on port {port} after {timeout:?}"
        );
        thread::sleep(Duration::from_millis(20));
    }
}

pub struct Broker {
    pub port: u16,
    conf: PathBuf,
    process: Option<Process>,
}

impl Broker {
    /// A broker in `dir` (made accessible to Mosquitto) with `extra` lines of config after
    /// the listener (`allow_anonymous true` unless `extra` says otherwise).
    pub fn start(dir: &Path, extra: &str) -> Broker {
        Broker::start_on(dir, free_port(), extra)
    }

    /// As [`Broker::start`], on a given port.
    pub fn start_on(dir: &Path, port: u16, extra: &str) -> Broker {
        open_up(dir);
        let state = dir.join("broker");
        std::fs::create_dir_all(&state).unwrap();
        open_up(&state);
        let conf = dir.join("mosquitto.conf");
        let anonymous = if extra.contains("allow_anonymous") {
            ""
        } else {
            "allow_anonymous true\n"
        };
        std::fs::write(
            &conf,
            format!(
                "listener {port} 127.0.0.1\n{anonymous}{extra}\npersistence true\n\
                 persistence_location {}/\nlog_dest stderr\nlog_type all\n",
                state.display()
            ),
        )
        .unwrap();
        open_up(&conf);
        let mut broker = Broker {
            port,
            conf,
            process: None,
        };
        broker.start_again();
        broker
    }

    /// Starts the broker (again) on its port.
    pub fn start_again(&mut self) {
        assert!(self.process.is_none(), "the broker runs already");
        let p = Process::spawn(
            Command::new("mosquitto")
                .arg("-c")
                .arg(&self.conf)
                .stdout(Stdio::null())
                .stderr(Stdio::piped()),
        );
        wait_for_port(self.port, Duration::from_secs(10));
        self.process = Some(p);
    }

    /// Stops the broker gracefully (SIGTERM: it saves its persistent sessions); its log.
    pub fn stop(&mut self) -> String {
        let mut p = self.process.take().expect("the broker runs");
        let status = p.terminate(Duration::from_secs(10));
        assert!(status.success(), "mosquitto: {status}");
        p.stderr_text()
    }
}

/// `mosquitto_sub` with a persistent session (`-c -i ID`) at QoS 1, one payload a line.
pub struct Subscriber {
    process: Process,
}

impl Subscriber {
    pub fn start(port: u16, id: &str, topic: &str) -> Subscriber {
        let process = Process::spawn(
            Command::new("mosquitto_sub")
                .args([
                    "-h",
                    "127.0.0.1",
                    "-p",
                    &port.to_string(),
                    "-q",
                    "1",
                    "-c",
                    "-i",
                    id,
                ])
                .args(["-t", topic])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped()),
        );
        Subscriber { process }
    }

    /// The payloads received so far.
    pub fn payloads(&self) -> Vec<String> {
        self.process.stdout_lines()
    }

    /// Waits until `done` holds for the payloads received, or `timeout` has passed; returns them.
    pub fn wait_for(&self, timeout: Duration, done: impl Fn(&[String]) -> bool) -> Vec<String> {
        let deadline = Instant::now() + timeout;
        loop {
            let p = self.payloads();
            if done(&p) || Instant::now() >= deadline {
                return p;
            }
            thread::sleep(Duration::from_millis(50));
        }
    }
}

/// The `seq` of each record received, in arrival order (a payload that is not a record of
/// schema 1 fails the test).
pub fn seqs(payloads: &[String]) -> Vec<u64> {
    payloads
        .iter()
        .map(|p| {
            let v: serde_json::Value =
                serde_json::from_str(p).unwrap_or_else(|e| panic!("not JSON ({e}): {p}"));
            assert_eq!(v["schema"], 1, "{p}");
            v["seq"].as_u64().unwrap_or_else(|| panic!("no seq: {p}"))
        })
        .collect()
}

/// Checks at-least-once, in-order delivery of records `0..n`: every number arrived, and
/// each first arrival came after the first arrival of every lower number. Returns how many
/// arrived twice or more.
pub fn assert_all_in_order(seqs: &[u64], n: u64) -> usize {
    let mut first_seen = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for &s in seqs {
        if seen.insert(s) {
            first_seen.push(s);
        }
    }
    let missing: Vec<u64> = (0..n).filter(|s| !seen.contains(s)).collect();
    assert!(
        missing.is_empty(),
        "{} of {n} records never arrived: {missing:?}",
        missing.len()
    );
    assert!(
        first_seen.windows(2).all(|w| w[0] < w[1]),
        "records arrived out of order: {first_seen:?}"
    );
    assert_eq!(
        first_seen.len() as u64,
        n,
        "records beyond 0..{n}: {first_seen:?}"
    );
    seqs.len() - first_seen.len()
}

/// A line of NMEA 0183 with its checksum: `$BODY*CS`.
pub fn nmea(body: &str) -> String {
    let cs = body.bytes().fold(0u8, |a, b| a ^ b);
    format!("${body}*{cs:02X}\r\n")
}

/// gpsfake and the gpsd it starts, in a process group of their own: killed together on drop
/// (killing gpsfake alone would leave its gpsd running).
pub struct GpsFake {
    process: Process,
}

impl Drop for GpsFake {
    fn drop(&mut self) {
        // SAFETY: kill(2) on the process group our child leads; no memory is involved.
        unsafe {
            libc::kill(-(self.process.child.id() as libc::pid_t), libc::SIGKILL);
        }
    }
}

/// gpsfake playing RMC and GGA sentences of a fix at `lat`, `lon` (degrees, north and east)
/// moving at `knots` on `course` degrees, again and again, on a free port. Returns it and its
/// port.
pub fn gpsfake(dir: &Path, lat: f64, lon: f64, knots: f64, course: f64) -> (GpsFake, u16) {
    let dm = |deg: f64, width: usize| {
        let d = deg.trunc();
        let m = (deg - d) * 60.0;
        format!("{:0width$}{:07.4}", d as u32, m, width = width)
    };
    let (la, lo) = (dm(lat, 2), dm(lon, 3));
    let mut log = String::new();
    for s in 0..10 {
        let t = format!("0100{s:02}.00");
        log += &nmea(&format!(
            "GPRMC,{t},A,{la},N,{lo},E,{knots:.1},{course:.1},141226,,,A"
        ));
        log += &nmea(&format!("GPGGA,{t},{la},N,{lo},E,1,08,0.9,12.0,M,40.0,M,,"));
    }
    let path = dir.join("drive.nmea");
    std::fs::write(&path, log).unwrap();
    open_up(&path);
    let port = free_port();
    let p = Process::spawn(
        Command::new("gpsfake")
            .args(["-q", "-c", "0.05", "-P", &port.to_string()])
            .arg(&path)
            .process_group(0)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );
    let fake = GpsFake { process: p };
    wait_for_port(port, Duration::from_secs(10));
    wait_for_fix(port, Duration::from_secs(20));
    (fake, port)
}

/// Waits until gpsd on `port` reports a fix (a TPV of mode 2 or 3): it takes a moment to
/// identify gpsfake's device, longer on a loaded machine, and a client that came before
/// that saw no position for seconds.
fn wait_for_fix(port: u16, timeout: Duration) {
    use std::io::{BufRead, BufReader, Write};
    let deadline = Instant::now() + timeout;
    let mut stream = TcpStream::connect(("127.0.0.1", port)).unwrap();
    stream
        .write_all(b"?WATCH={\"enable\":true,\"json\":true}\n")
        .unwrap();
    stream
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let mut lines = BufReader::new(stream);
    let mut line = String::new();
    loop {
        assert!(
            Instant::now() < deadline,
            "gpsd on port {port} reported no fix after {timeout:?}"
        );
        line.clear();
        if lines.read_line(&mut line).is_ok()
            && line.contains("\"class\":\"TPV\"")
            && (line.contains("\"mode\":2") || line.contains("\"mode\":3"))
        {
            return;
        }
    }
}
