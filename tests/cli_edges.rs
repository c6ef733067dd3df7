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
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("--speed-kph must be in (0, 300)"),
        "{}",
        stderr(&o)
    );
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
