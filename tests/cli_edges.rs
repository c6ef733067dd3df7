//! The command line at its edges: negative option values, a reader that goes away, and errors
//! that name the file and line.

mod support;

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

fn bin() -> Command {
    support::frictiond()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The command failed, and its stderr says `text`.
fn assert_fails_saying(o: &Output, text: &str) {
    assert!(!o.status.success(), "{}", stderr(o));
    assert!(stderr(o).contains(text), "{}", stderr(o));
}

fn simulate(dir: &Path, name: &str, args: &[&str]) -> (Output, PathBuf) {
    let csv = dir.join(name);
    let o = bin()
        .args(["simulate", "--scenario", "sine", "--duration", "2"])
        .args(args)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    (o, csv)
}

#[test]
fn negative_numbers_are_option_values() {
    let dir = tempfile::tempdir().unwrap();
    let (spaced, spaced_csv) = simulate(dir.path(), "spaced.csv", &["--steer-deg", "-3"]);
    assert!(spaced.status.success(), "{}", stderr(&spaced));
    let (joined, joined_csv) = simulate(dir.path(), "joined.csv", &["--steer-deg=-3"]);
    assert!(joined.status.success(), "{}", stderr(&joined));
    let read = |p: &Path| std::fs::read_to_string(p).unwrap();
    assert_eq!(read(&spaced_csv), read(&joined_csv));
    // A right turn: the steering column is negative where the sine peaks.
    let steers: Vec<f64> = read(&spaced_csv)
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    assert!(steers.iter().any(|&s| s < -0.04), "{steers:?}");

    // A negative value reaches frictiond's own check, not clap's "unexpected argument".
    let (o, _) = simulate(dir.path(), "slow.csv", &["--speed-kph", "-5"]);
    assert_fails_saying(&o, "--speed-kph must be in (0, 300)");
}

#[test]
fn decode_into_a_closed_pipe_exits_quietly() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("drive.log");
    let s = bin()
        .args([
            "simulate",
            "--scenario",
            "sine",
            "--duration",
            "10",
            "--candump",
        ])
        .arg(&log)
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", stderr(&s));
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/frictiond.dbc");
    // Like `frictiond decode … | head -c 100`: read a little, then close the pipe. The
    // decoded text (some 300 kB) is far more than a pipe holds.
    let mut child = bin()
        .args(["decode", "--dbc", dbc])
        .arg(&log)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdout = child.stdout.take().unwrap();
    let mut head = [0u8; 100];
    stdout.read_exact(&mut head).unwrap();
    drop(stdout);
    let o = child.wait_with_output().unwrap();
    assert!(o.status.success(), "{:?}: {}", o.status, stderr(&o));
    assert_eq!(stderr(&o), "", "nothing said about the pipe");
}

/// A copy of examples/frictiond.toml with its DBC path made absolute and `edit` applied.
fn config(dir: &Path, edit: impl Fn(String) -> String) -> PathBuf {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = std::fs::read_to_string(format!("{root}/examples/frictiond.toml")).unwrap();
    let text = text.replace("\"../dbc/", &format!("\"{root}/dbc/"));
    assert!(text.contains(root));
    let path = dir.join("frictiond.toml");
    std::fs::write(&path, edit(text)).unwrap();
    path
}

fn line_of(path: &Path, needle: &str) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    1 + text.lines().position(|l| l.contains(needle)).unwrap()
}

fn check(config: &Path) -> String {
    let o = bin()
        .arg("check")
        .arg("--config")
        .arg(config)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn a_meaningless_value_is_named_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| t.replace("rate_hz = 100", "rate_hz = 0"));
    let line = line_of(&cfg, "rate_hz");
    let err = check(&cfg);
    let expected = format!(
        "frictiond: {}:{line}: estimator.rate_hz must be 1 to 1000, got 0",
        cfg.display()
    );
    assert_eq!(err.trim_end(), expected);
}

/// `imu_on_body` levels by the roll gradient, so without one it would do nothing: refused,
/// as a pitch gradient out of range is; with them, the example config passes `check`.
#[test]
fn a_body_fixed_imu_needs_its_gradients() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| {
        t.replace("roll_gradient_deg_per_g = 5.0", "imu_on_body = true")
    });
    let err = check(&cfg);
    assert!(
        err.contains("vehicle.imu_on_body levels the accelerometers by the body's roll"),
        "{err}"
    );
    let cfg = config(dir.path(), |t| {
        t.replace(
            "pitch_gradient_deg_per_g = 1.2",
            "pitch_gradient_deg_per_g = 25",
        )
    });
    let line = line_of(&cfg, "pitch_gradient_deg_per_g");
    let err = check(&cfg);
    assert!(
        err.contains(&format!(
            "{}:{line}: vehicle.pitch_gradient_deg_per_g must be a number within ±20, got 25",
            cfg.display()
        )),
        "{err}"
    );
    let cfg = config(dir.path(), |t| {
        t.replace(
            "pitch_gradient_deg_per_g = 1.2",
            "pitch_gradient_deg_per_g = 1.2\nimu_on_body = true",
        )
    });
    let o = bin()
        .arg("check")
        .arg("--config")
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn a_config_that_does_not_fit_its_dbc_is_named_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| {
        t.replace("signals = [\"YAW_RATE\"]", "signals = [\"YAW\"]")
    });
    let line = line_of(&cfg, "\"YAW\"");
    let err = check(&cfg);
    let expected = format!(
        "frictiond: {}:{line}: inputs.yaw_rate: message VEHICLE_DYNAMICS has no signal YAW",
        cfg.display()
    );
    assert_eq!(err.trim_end(), expected);

    let cfg = config(dir.path(), |t| {
        t.replace("period_ms = 100", "period_ms = 100\nid = 0x101")
    });
    let line = line_of(&cfg, "id = 0x101");
    let err = check(&cfg);
    assert!(
        err.contains(&format!(
            "{}:{line}: output id 0x101 collides with input message VEHICLE_DYNAMICS (0x101)",
            cfg.display()
        )),
        "{err}"
    );
}

#[test]
fn estimate_passes_over_a_repeated_time_and_names_the_lines_of_repeats_and_reversals() {
    let dir = tempfile::tempdir().unwrap();
    let (o, csv) = simulate(dir.path(), "drive.csv", &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let estimate = |name: &str, lines: &[&str]| {
        let input = dir.path().join(name);
        std::fs::write(&input, lines.join("\n") + "\n").unwrap();
        let output = dir.path().join(format!("{name}.estimates.csv"));
        let o = bin()
            .arg("estimate")
            .arg(&input)
            .arg("--csv")
            .arg(&output)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", stderr(&o));
        let rows = std::fs::read_to_string(&output).unwrap();
        (
            stderr(&o),
            rows.lines().map(String::from).collect::<Vec<_>>(),
        )
    };
    let (quiet, original) = estimate("original.csv", &lines);
    assert!(quiet.is_empty(), "{quiet}");

    // Line 151 (t = 1.49 s, in the sine's first peak) twice: its estimate is the one at that
    // time, and every other is the original's, as if the repeat were not there.
    let mut repeated = lines.clone();
    repeated.insert(151, lines[150]);
    let (said, rows) = estimate("repeated.csv", &repeated);
    assert!(
        said.contains("repeated.csv: 1 sample at the time of the one before (the first on line 152) passed over"),
        "{said}"
    );
    assert_eq!(rows.len(), repeated.len(), "a row a sample");
    assert_eq!(rows[..=150], original[..=150]);
    assert_eq!(rows[151], original[150]);
    assert_eq!(rows[152..], original[151..]);

    // A blank line (skipped) before lines 101 and 102 swapped: line 103 of that file goes
    // back in time.
    let mut reversed = lines.clone();
    reversed.swap(100, 101);
    reversed.insert(60, "");
    let (said, _) = estimate("reversed.csv", &reversed);
    assert!(
        said.contains("reversed.csv: 1 sample earlier than the one before (the first on line 103)"),
        "{said}"
    );
}

/// `frictiond replay LOG --config CFG ARGS…`.
fn replay(log: &Path, cfg: &Path, args: &[&str]) -> Output {
    bin()
        .arg("replay")
        .arg(log)
        .arg("--config")
        .arg(cfg)
        .args(args)
        .output()
        .unwrap()
}

/// `simulate --candump` of a 2 s sine into `dir/name`.
fn candump(dir: &Path, name: &str) -> PathBuf {
    let log = dir.join(name);
    let o = bin()
        .args([
            "simulate",
            "--scenario",
            "sine",
            "--duration",
            "2",
            "--candump",
        ])
        .arg(&log)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    log
}

#[test]
fn no_output_overwrites_an_input_however_its_path_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| t);
    let log = candump(dir.path(), "drive.log");
    let before = std::fs::read(&log).unwrap();
    // The log as `./drive.log` (from its folder) and as an absolute path: one file.
    let o = bin()
        .current_dir(dir.path())
        .args(["replay", "drive.log", "--config"])
        .arg(&cfg)
        .args(["--csv", "./drive.log"])
        .output()
        .unwrap();
    assert_fails_saying(&o, "would overwrite the log drive.log");
    let dotted = dir.path().join(".").join("drive.log");
    let o = replay(&log, &cfg, &["--candump-out", dotted.to_str().unwrap()]);
    assert_fails_saying(&o, "would overwrite the log");
    // A hard link is the same file under another name.
    let link = dir.path().join("link.log");
    std::fs::hard_link(&log, &link).unwrap();
    let o = replay(&log, &cfg, &["--csv", link.to_str().unwrap()]);
    assert_fails_saying(&o, "would overwrite the log");
    // decode and estimate too.
    let o = bin()
        .current_dir(dir.path())
        .args(["decode", "drive.log", "--dbc"])
        .arg(format!("{}/dbc/frictiond.dbc", env!("CARGO_MANIFEST_DIR")))
        .args(["--csv", "./drive.log"])
        .output()
        .unwrap();
    assert_fails_saying(&o, "--csv would overwrite the input");
    assert_eq!(std::fs::read(&log).unwrap(), before, "the log is untouched");
    let (_, drive) = simulate(dir.path(), "drive.csv", &[]);
    let drive_before = std::fs::read(&drive).unwrap();
    let cfg_before = std::fs::read(&cfg).unwrap();
    for output in ["./drive.csv", "frictiond.toml"] {
        let o = bin()
            .current_dir(dir.path())
            .args([
                "estimate",
                "drive.csv",
                "--config",
                "frictiond.toml",
                "--csv",
                output,
            ])
            .output()
            .unwrap();
        assert_fails_saying(&o, &format!("{output}: --csv would overwrite the input"));
    }
    assert_eq!(std::fs::read(&drive).unwrap(), drive_before);
    assert_eq!(std::fs::read(&cfg).unwrap(), cfg_before);
    // Devices are not files an output could empty: /dev/null in and out is fine.
    let o = bin()
        .args(["estimate", "/dev/null", "--csv", "/dev/null"])
        .output()
        .unwrap();
    assert!(!stderr(&o).contains("would overwrite"), "{}", stderr(&o));
}

#[test]
fn calibrate_takes_every_log_after_the_one_before() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| t);
    let log = candump(dir.path(), "drive.log");
    let steps = |n: usize| {
        let o = bin()
            .arg("calibrate")
            .args(std::iter::repeat_n(&log, n))
            .arg("--config")
            .arg(&cfg)
            .args(["--interface", "any"])
            .output()
            .unwrap();
        let err = stderr(&o);
        let at = err.find(" estimator steps").expect(&err);
        let number = err[..at].rsplit(' ').next().unwrap();
        number.parse::<u64>().unwrap()
    };
    let one = steps(1);
    assert!(one > 100, "{one}");
    // The third log was played on the second's times (going backwards) and lost.
    assert_eq!(steps(3), 3 * one);
    // A log from a pipe is read once: nothing of its start is lost to finding its first time.
    let o = bin()
        .arg("calibrate")
        .arg("/dev/stdin")
        .arg("--config")
        .arg(&cfg)
        .args(["--interface", "any"])
        .stdin(std::fs::File::open(&log).unwrap())
        .output()
        .unwrap();
    let lines = std::fs::read_to_string(&log).unwrap().lines().count();
    assert!(
        stderr(&o).contains(&format!(": {lines} lines, {lines} decoded")),
        "{}",
        stderr(&o)
    );
}

#[test]
fn bad_input_is_an_error_naming_it_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let no_panic = |o: &Output| {
        let err = stderr(o);
        assert!(!o.status.success(), "{err}");
        assert!(!err.contains("panicked"), "{err}");
        err
    };
    // Durations no `Duration` holds.
    for args in [
        &["map", "--exit-after-idle-s=-1"][..],
        &["map", "--write-every-s", "inf"],
        &["map", "--exit-after-idle-s", "nan"],
        &[
            "simulate",
            "--scenario",
            "ramp",
            "--steer-deg",
            "nan",
            "--csv",
            "x.csv",
        ],
        &[
            "simulate",
            "--scenario",
            "ramp",
            "--bank-pct",
            "40",
            "--csv",
            "x.csv",
        ],
        &[
            "simulate",
            "--scenario",
            "ramp",
            "--grade-pct=-inf",
            "--csv",
            "x.csv",
        ],
    ] {
        let err = no_panic(&bin().args(args).output().unwrap());
        assert!(err.contains("must be"), "{args:?}: {err}");
    }
    let queue = dir.path().join("queue");
    let cfg = config(dir.path(), |t| {
        t + &format!(
            "\n[uplink]\nbroker_host = \"127.0.0.1\"\nvehicle_id = \"car1\"\n\
             queue_dir = \"{}\"\nreconnect_max_s = 1e300\n",
            queue.display()
        )
    });
    let err = check(&cfg);
    assert!(
        err.contains("uplink.reconnect_max_s must be 0 to 86400, got 1e300"),
        "{err}"
    );
    // A DBC signal whose start bit is far past any frame, and a tab after `BO_` before an ID
    // that lacks the extended bit: errors with their lines.
    let dbc = dir.path().join("bad.dbc");
    let head = "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: A\n\n";
    for (body, expected) in [
        (
            "BO_ 256 M: 8 A\n SG_ X : 18446744073709551615|1@1+ (1,0) [0|1] \"\" A\n",
            "line 9: message M (0x100), signal X",
        ),
        ("BO_\t65793 M: 8 A\n", "line 9: message ID 65793"),
        (
            "BO_ 257 M: 8 A\n SG_ X : 0|8@1+ (1,0) [0|1] \"\" A\n\nBO_ 257 N: 8 A\n",
            "line 12: message N (0x101): the same ID as message M",
        ),
    ] {
        std::fs::write(&dbc, format!("{head}{body}")).unwrap();
        let log = dir.path().join("one.log");
        std::fs::write(&log, "(0.000000) can0 100#0011223344556677\n").unwrap();
        let o = bin()
            .arg("decode")
            .arg(&log)
            .arg("--dbc")
            .arg(&dbc)
            .output()
            .unwrap();
        let err = no_panic(&o);
        assert!(err.contains(expected), "{body}: {err}");
    }
}

#[test]
fn a_line_that_is_not_text_is_rejected_with_its_line_and_the_rest_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let log = candump(dir.path(), "drive.log");
    let mut bytes = std::fs::read(&log).unwrap();
    let third = 1 + bytes
        .iter()
        .enumerate()
        .filter(|(_, b)| **b == b'\n')
        .nth(1)
        .unwrap()
        .0;
    bytes.splice(third..third, b"# \xff\xfe not text\n".iter().copied());
    std::fs::write(&log, &bytes).unwrap();
    let o = bin()
        .arg("decode")
        .arg(&log)
        .arg("--dbc")
        .arg(format!("{}/dbc/frictiond.dbc", env!("CARGO_MANIFEST_DIR")))
        .output()
        .unwrap();
    let err = stderr(&o);
    assert!(err.contains("drive.log:3: not UTF-8 text"), "{err}");
    let lines = String::from_utf8_lossy(&o.stdout).lines().count();
    let frames = bytes.iter().filter(|b| **b == b'\n').count() - 1;
    assert_eq!(lines, frames, "every other line decoded");
}

#[test]
fn a_looped_replay_names_a_bad_line_by_its_line_in_the_log() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| t);
    let log = candump(dir.path(), "drive.log");
    let mut text = std::fs::read_to_string(&log).unwrap();
    // A VEHICLE_DYNAMICS frame one byte long, on the log's own interface.
    let interface = text.split_whitespace().nth(1).unwrap().to_string();
    text.insert_str(0, &format!("(0.000000) {interface} 101#00\n"));
    std::fs::write(&log, &text).unwrap();
    let o = replay(&log, &cfg, &["--loop", "2"]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    let named: Vec<_> = err.lines().filter(|l| l.contains("drive.log:")).collect();
    assert_eq!(named.len(), 2, "{err}");
    assert!(named.iter().all(|l| l.contains("drive.log:1: ")), "{err}");
}

#[test]
fn a_replay_whose_interface_passes_nothing_names_the_interfaces_it_passed_over() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = config(dir.path(), |t| t);
    let log = candump(dir.path(), "drive.log");
    let interface = std::fs::read_to_string(&log)
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .to_string();
    let o = replay(&log, &cfg, &["--interface", "can9"]);
    let err = stderr(&o);
    assert!(err.contains(" 0 decoded"), "{err}");
    assert!(
        err.contains(&format!(
            "frames on other interfaces passed over: {interface} ("
        )),
        "{err}"
    );
}
