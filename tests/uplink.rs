//! The uplink against a real Mosquitto (and gpsd under gpsfake), started by the tests:
//! records arrive with the schema; an outage of the broker mid-stream loses nothing; a full
//! queue drops the oldest and says so; records queued by a process that was SIGKILLed are
//! delivered after a restart; a wrong password or CA is refused with a clear log line and
//! retried with backoff. The subscriber is Mosquitto's own `mosquitto_sub`.
//!
//! The outage is [`OUTAGE`], 30 s as the issue has it: records made while the broker is away
//! wait in the queue and all arrive, in order, after it is back.

mod support;

use std::path::{Path, PathBuf};
use std::thread;
use std::time::{Duration, Instant};

use frictiond::config::Config;
use frictiond::estimator::Estimate;
use frictiond::gateway::pipeline::Status;
use frictiond::uplink::{Settings, Uplink};
use support::mqtt::{Broker, Subscriber, assert_all_in_order, gpsfake, seqs};
use support::process::Process;
use support::{frictiond, simulate_candump, temp_dir};

const OUTAGE: Duration = Duration::from_secs(30);
const TOPIC: &str = "fleet/+/friction";

/// examples/frictiond.toml with its DBC found from `dir`, and `[uplink]` with `uplink` lines.
fn write_config(dir: &Path, uplink: &str) -> PathBuf {
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/frictiond.dbc");
    let example = include_str!("../examples/frictiond.toml")
        .replace("../dbc/frictiond.dbc", &dbc.display().to_string());
    let path = dir.join("frictiond.toml");
    std::fs::write(
        &path,
        format!(
            "{example}\n[uplink]\nbroker_host = \"127.0.0.1\"\ntopic_prefix = \"fleet\"\n{uplink}\n"
        ),
    )
    .unwrap();
    path
}

/// The uplink of a config, started in this process.
fn start_uplink(config: &Path) -> (frictiond::uplink::UplinkHandle, Uplink) {
    let c = Config::load(config).unwrap();
    let settings = Settings::from_config(c.uplink.as_ref().unwrap(), config).unwrap();
    Uplink::start(settings).unwrap()
}

fn estimate(t: f64) -> Estimate {
    Estimate {
        t,
        mu: 0.6,
        mu_front: 0.58,
        mu_rear: 0.62,
        valid: true,
        confidence: 0.9,
        ..Estimate::default()
    }
}

/// Offers a valid estimate every 10 ms for `seconds` of real time, from pipeline time `t0`;
/// returns the time reached.
fn feed(handle: &mut frictiond::uplink::UplinkHandle, t0: f64, seconds: f64) -> f64 {
    let start = Instant::now();
    let mut t = t0;
    while start.elapsed().as_secs_f64() < seconds {
        handle.offer(t, 1.7e9 + t, Status::Ok, Some(&estimate(t)));
        t += 0.01;
        thread::sleep(Duration::from_millis(10));
    }
    t
}

fn replay_uplink(config: &Path, log: &Path, extra: &[&str]) -> std::process::Output {
    frictiond()
        .arg("replay")
        .arg(log)
        .arg("--config")
        .arg(config)
        .arg("--uplink")
        .args(extra)
        .output()
        .expect("frictiond replay")
}

#[test]
fn a_replayed_drive_arrives_as_records_of_the_schema() {
    let dir = temp_dir();
    let broker = Broker::start(dir.path(), "");
    let sub = Subscriber::start(broker.port, "schema-check", TOPIC);
    thread::sleep(Duration::from_millis(300));
    let log = dir.path().join("drive.log");
    simulate_candump("mu-steps", 20, &[], &log);
    let csv = dir.path().join("estimates.csv");
    let config = write_config(
        dir.path(),
        &format!(
            "broker_port = {}\nvehicle_id = \"car-1\"\nqueue_dir = \"q\"\nmax_rate_hz = 2\nheartbeat_s = 5",
            broker.port
        ),
    );
    let o = replay_uplink(&config, &log, &["--csv", csv.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let summary = stderr
        .lines()
        .find(|l| l.contains("frictiond: uplink:"))
        .unwrap_or_else(|| panic!("no uplink summary: {stderr}"));
    let n: u64 = summary.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!(
        summary.contains(&format!("{n} records, {n} acknowledged")),
        "{summary}"
    );
    let payloads = sub.wait_for(Duration::from_secs(10), |p| p.len() as u64 >= n);
    assert_eq!(
        assert_all_in_order(&seqs(&payloads), n),
        0,
        "no duplicates without an outage"
    );
    // Every valid record's μ is one the estimator made (replay's CSV, the same run).
    let estimates = std::fs::read_to_string(&csv).unwrap();
    let mus: Vec<f64> = estimates
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect();
    let mut valid = 0;
    for p in &payloads {
        let r: serde_json::Value = serde_json::from_str(p).unwrap();
        assert_eq!(r["vehicle_id"], "car-1");
        assert_eq!(r["valid"], r["status"] == "ok", "{p}");
        assert!(r["position"].is_null(), "no gpsd configured: {p}");
        assert!(
            r.get("mu_lower").is_none(),
            "bounds are not estimated yet: {p}"
        );
        if r["valid"] == true {
            valid += 1;
            let mu = r["mu"].as_f64().unwrap();
            assert!(mus.contains(&mu), "μ {mu} is not one of the estimates: {p}");
            assert!(
                (0.0..=1.0).contains(&r["confidence"].as_f64().unwrap()),
                "{p}"
            );
        } else {
            assert!(
                ["not_excited", "input_stale", "fault"].contains(&r["status"].as_str().unwrap()),
                "{p}"
            );
        }
    }
    // mu-steps is valid most of the time: at 2 Hz over 20 s, well over ten valid records.
    assert!(valid >= 10, "{valid} valid records of {n}");
}

#[test]
fn a_broker_outage_mid_stream_loses_nothing() {
    let dir = temp_dir();
    let mut broker = Broker::start(dir.path(), "");
    let sub = Subscriber::start(broker.port, "outage-check", TOPIC);
    thread::sleep(Duration::from_millis(300));
    let config = write_config(
        dir.path(),
        &format!(
            "broker_port = {}\nvehicle_id = \"car-2\"\nqueue_dir = \"q\"\nmax_rate_hz = 20\nreconnect_max_s = 0.5",
            broker.port
        ),
    );
    let (mut handle, uplink) = start_uplink(&config);
    let t = feed(&mut handle, 0.0, 1.0);
    broker.stop();
    let t = feed(&mut handle, t, OUTAGE.as_secs_f64());
    let during = uplink.counters();
    assert!(during.connect_failures >= 1, "{during:?}");
    assert!(
        during.queued >= 20,
        "records wait in the queue during the outage: {during:?}"
    );
    broker.start_again();
    feed(&mut handle, t, 1.0);
    let c = uplink.stop(Duration::from_secs(15));
    assert_eq!(c.queued, 0, "all delivered: {c:?}");
    assert_eq!(c.dropped_queue_full, 0);
    assert_eq!(handle.dropped(), 0);
    // 20 Hz for 32 s is 640; fewer on a loaded machine (the feed's sleeps stretch).
    assert!(c.records >= 40, "{c:?}");
    let payloads = sub.wait_for(Duration::from_secs(15), |p| {
        seqs(p)
            .into_iter()
            .collect::<std::collections::HashSet<_>>()
            .len() as u64
            >= c.records
    });
    let twice = assert_all_in_order(&seqs(&payloads), c.records);
    eprintln!(
        "{} records across a {OUTAGE:?} outage, {twice} delivered twice; {c:?}",
        c.records
    );
}

#[test]
fn a_full_queue_drops_the_oldest_says_so_and_delivers_the_rest_after_a_restart() {
    let dir = temp_dir();
    let log = dir.path().join("drive.log");
    simulate_candump("mu-steps", 20, &[], &log);
    let empty = dir.path().join("empty.log");
    std::fs::write(&empty, "").unwrap();
    // No broker yet: its port is free.
    let port = support::mqtt::free_port();
    let config = write_config(
        dir.path(),
        &format!(
            "broker_port = {port}\nvehicle_id = \"car-3\"\nqueue_dir = \"q\"\nmax_rate_hz = 5\nqueue_max_records = 10"
        ),
    );
    let o = replay_uplink(&config, &log, &["--uplink-drain-s", "1"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    assert!(
        stderr.contains("queue full: dropping the oldest records"),
        "{stderr}"
    );
    assert!(stderr.contains("cannot deliver to the broker"), "{stderr}");
    let summary = stderr
        .lines()
        .find(|l| l.contains("frictiond: uplink:"))
        .unwrap();
    let made: u64 = summary.split_whitespace().nth(2).unwrap().parse().unwrap();
    assert!(
        summary.contains(&format!(
            "0 acknowledged by the broker, 10 still queued, {} dropped",
            made - 10
        )),
        "{summary}"
    );
    // The broker comes up; a replay of nothing delivers what waited: the newest ten.
    drop_in_port(dir.path(), port, |broker_port| {
        let sub = Subscriber::start(broker_port, "full-check", TOPIC);
        thread::sleep(Duration::from_millis(300));
        let o = replay_uplink(&config, &empty, &["--uplink-drain-s", "10"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let payloads = sub.wait_for(Duration::from_secs(10), |p| p.len() >= 10);
        assert_eq!(seqs(&payloads), (made - 10..made).collect::<Vec<_>>());
    });
}

/// Runs `f` with a broker listening on `port` (which the config already names).
fn drop_in_port(dir: &Path, port: u16, f: impl FnOnce(u16)) {
    let broker_dir = dir.join("broker-home");
    std::fs::create_dir_all(&broker_dir).unwrap();
    let mut broker = Broker::start_on(&broker_dir, port, "");
    f(port);
    broker.stop();
}

#[test]
fn records_queued_when_the_process_is_killed_are_delivered_after_a_restart() {
    let dir = temp_dir();
    let log = dir.path().join("drive.log");
    simulate_candump("mu-steps", 20, &[], &log);
    let empty = dir.path().join("empty.log");
    std::fs::write(&empty, "").unwrap();
    let port = support::mqtt::free_port();
    let config = write_config(
        dir.path(),
        &format!(
            "broker_port = {port}\nvehicle_id = \"car-4\"\nqueue_dir = \"q\"\nmax_rate_hz = 5"
        ),
    );
    // The replay ends, then waits for a broker that is not there; it is killed waiting.
    let mut p = Process::spawn(
        frictiond()
            .arg("replay")
            .arg(&log)
            .arg("--config")
            .arg(&config)
            .args(["--uplink", "--uplink-drain-s", "60"])
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped()),
    );
    p.wait_for_stderr("cannot deliver to the broker", Duration::from_secs(20));
    thread::sleep(Duration::from_millis(300));
    p.child.kill().unwrap();
    p.wait(Duration::from_secs(5));
    // What is on disk, counted independently of frictiond: the records in the segments.
    let mut on_disk = 0u64;
    for entry in std::fs::read_dir(dir.path().join("q")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "seg") {
            on_disk += std::fs::read_to_string(&path).unwrap().lines().count() as u64;
        }
    }
    assert!(on_disk >= 20, "{on_disk} records queued");
    drop_in_port(dir.path(), port, |broker_port| {
        let sub = Subscriber::start(broker_port, "kill-check", TOPIC);
        thread::sleep(Duration::from_millis(300));
        let o = replay_uplink(&config, &empty, &["--uplink-drain-s", "10"]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{stderr}");
        assert!(
            stderr.contains("records from an earlier run are queued"),
            "{stderr}"
        );
        let payloads = sub.wait_for(Duration::from_secs(10), |p| p.len() as u64 >= on_disk);
        assert_all_in_order(&seqs(&payloads), on_disk);
    });
}

#[test]
fn a_wrong_password_is_refused_with_a_clear_line_and_retried_with_backoff() {
    let dir = temp_dir();
    let passwords = dir.path().join("passwords");
    let s = std::process::Command::new("mosquitto_passwd")
        .args(["-b", "-c"])
        .arg(&passwords)
        .args(["car", "right"])
        .status()
        .expect("mosquitto_passwd");
    assert!(s.success());
    support::mqtt::open_up(&passwords);
    let broker = Broker::start(
        dir.path(),
        &format!(
            "allow_anonymous false\npassword_file {}",
            passwords.display()
        ),
    );
    let log = dir.path().join("drive.log");
    simulate_candump("mu-steps", 5, &[], &log);
    let uplink = |password: &str| {
        format!(
            "broker_port = {}\nvehicle_id = \"car-5\"\nqueue_dir = \"q\"\nusername = \"car\"\npassword = \"{password}\"\nreconnect_max_s = 1",
            broker.port
        )
    };
    let config = write_config(dir.path(), &uplink("wrong"));
    let started = Instant::now();
    let o = replay_uplink(&config, &log, &["--uplink-drain-s", "4"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let refusals = stderr
        .lines()
        .filter(|l| {
            l.contains(
                "the broker refused the connection: not authorised (a wrong user name or password",
            )
        })
        .count();
    // Backoff 0.25, 0.5, 1, 1, … s within about 4 s: a few tries, not hundreds.
    assert!(
        (3..=8).contains(&refusals),
        "{refusals} refusals in {:?}:\n{stderr}",
        started.elapsed()
    );
    // The right password delivers what waited.
    let config = write_config(dir.path(), &uplink("right"));
    let empty = dir.path().join("empty.log");
    std::fs::write(&empty, "").unwrap();
    let o = replay_uplink(&config, &empty, &["--uplink-drain-s", "10"]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains(" still queued") && stderr.contains(", 0 still queued"),
        "{stderr}"
    );
}

/// A CA, a server certificate for 127.0.0.1 signed by it, and a second, unrelated CA, made
/// with openssl in `dir`.
fn make_certificates(dir: &Path) {
    let run = |args: &[&str]| {
        let o = std::process::Command::new("openssl")
            .args(args)
            .current_dir(dir)
            .output()
            .expect("openssl");
        assert!(
            o.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    for ca in ["ca", "other-ca"] {
        run(&[
            "req",
            "-x509",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-days",
            "2",
            "-subj",
            &format!("/CN=frictiond test {ca}"),
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.crt"),
        ]);
    }
    run(&[
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        "/CN=127.0.0.1",
        "-keyout",
        "server.key",
        "-out",
        "server.csr",
    ]);
    std::fs::write(dir.join("san.ext"), "subjectAltName=IP:127.0.0.1\n").unwrap();
    run(&[
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.crt",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        "san.ext",
        "-out",
        "server.crt",
    ]);
    for f in ["ca.crt", "other-ca.crt", "server.crt", "server.key"] {
        support::mqtt::open_up(&dir.join(f));
    }
}

#[test]
fn a_wrong_ca_is_refused_with_a_clear_line_and_the_right_one_connects_over_tls() {
    let dir = temp_dir();
    make_certificates(dir.path());
    let d = dir.path().display();
    let broker = Broker::start(
        dir.path(),
        &format!("cafile {d}/ca.crt\ncertfile {d}/server.crt\nkeyfile {d}/server.key"),
    );
    let sub_check = |ca: &str, queue: &str| {
        write_config(
            dir.path(),
            &format!(
                "broker_port = {}\nvehicle_id = \"car-6\"\nqueue_dir = \"{queue}\"\nca_file = \"{ca}\"\nreconnect_max_s = 1",
                broker.port
            ),
        )
    };
    let log = dir.path().join("drive.log");
    simulate_candump("mu-steps", 5, &[], &log);
    let o = replay_uplink(
        &sub_check("other-ca.crt", "q1"),
        &log,
        &["--uplink-drain-s", "3"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stderr}");
    let refusals = stderr
        .lines()
        .filter(|l| l.contains("cannot deliver to the broker") && l.contains("UnknownIssuer"))
        .count();
    assert!(
        (2..=8).contains(&refusals),
        "{refusals} TLS refusals:\n{stderr}"
    );
    // The broker's own CA: delivered over TLS.
    let o = replay_uplink(
        &sub_check("ca.crt", "q2"),
        &log,
        &["--uplink-drain-s", "10"],
    );
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains(", 0 still queued"), "{stderr}");
    assert!(!stderr.contains("cannot deliver"), "{stderr}");
}

#[test]
fn records_carry_the_position_gpsd_reports() {
    let dir = temp_dir();
    let broker = Broker::start(dir.path(), "");
    let sub = Subscriber::start(broker.port, "gpsd-check", TOPIC);
    let (_gpsfake, gpsd_port) = gpsfake(dir.path(), 57.70887, 11.97456, 26.0, 90.0);
    let config = write_config(
        dir.path(),
        &format!(
            "broker_port = {}\nvehicle_id = \"car-7\"\nqueue_dir = \"q\"\nmax_rate_hz = 10\ngpsd = \"127.0.0.1:{gpsd_port}\"",
            broker.port
        ),
    );
    let (mut handle, uplink) = start_uplink(&config);
    feed(&mut handle, 0.0, 3.0);
    let c = uplink.stop(Duration::from_secs(5));
    let payloads = sub.wait_for(Duration::from_secs(5), |p| p.len() as u64 >= c.records);
    let positions: Vec<serde_json::Value> = payloads
        .iter()
        .map(|p| serde_json::from_str::<serde_json::Value>(p).unwrap()["position"].clone())
        .filter(|p| !p.is_null())
        .collect();
    assert!(
        positions.len() >= 5,
        "{} of {} records with a position",
        positions.len(),
        payloads.len()
    );
    // gpsd sends a TPV per sentence: one from GGA alone has no speed or course (null), one
    // after the RMC has them.
    let mut with_motion = 0;
    for p in &positions {
        assert!((p["lat"].as_f64().unwrap() - 57.70887).abs() < 1e-6, "{p}");
        assert!((p["lon"].as_f64().unwrap() - 11.97456).abs() < 1e-6, "{p}");
        assert!(p["mode"].as_u64().unwrap() >= 2, "{p}");
        if let (Some(speed), Some(heading)) = (p["speed_mps"].as_f64(), p["heading_deg"].as_f64()) {
            // 26 knots, due east.
            assert!((speed - 26.0 * 1852.0 / 3600.0).abs() < 0.01, "{p}");
            assert!((heading - 90.0).abs() < 1e-6, "{p}");
            with_motion += 1;
        } else {
            assert!(
                p["speed_mps"].is_null() && p["heading_deg"].is_null(),
                "{p}"
            );
        }
    }
    assert!(
        with_motion >= 1,
        "no record with gpsd's speed and course: {positions:?}"
    );
}
