//! `frictiond replay LOG… --jobs N` as a user runs it: several logs at once give each log
//! exactly what replaying it alone gives, and one bad log neither hides the others' results
//! nor passes unnoticed.

mod support;

use std::path::{Path, PathBuf};
use std::process::Output;

use support::{frictiond, simulate_candump, temp_dir};

const CONFIG: &str = "examples/frictiond.toml";

fn replay(args: &[&Path], extra: &[&str]) -> Output {
    frictiond()
        .arg("replay")
        .args(args)
        .args(["--config", CONFIG])
        .args(extra)
        .output()
        .expect("frictiond replay")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Three different drives, simulated.
fn drives(dir: &Path) -> Vec<PathBuf> {
    [("ramp", 6, "2.5"), ("sine", 5, "2"), ("ramp", 4, "-3")]
        .iter()
        .enumerate()
        .map(|(i, (scenario, seconds, steer))| {
            let log = dir.join(format!("drive{i}.log"));
            simulate_candump(scenario, *seconds, &["--steer-deg", steer], &log);
            log
        })
        .collect()
}

/// Each log alone, its outputs at given paths: (CSV, candump, JSON summary).
fn alone(log: &Path, dir: &Path) -> (Vec<u8>, Vec<u8>, serde_json::Value) {
    let name = log.file_stem().unwrap().to_str().unwrap();
    let (csv, out) = (
        dir.join(format!("{name}.csv")),
        dir.join(format!("{name}.out")),
    );
    let o = frictiond()
        .arg("replay")
        .arg(log)
        .args(["--config", CONFIG, "--json", "--csv"])
        .arg(&csv)
        .arg("--candump-out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let json = serde_json::from_slice(&o.stdout).unwrap();
    (
        std::fs::read(csv).unwrap(),
        std::fs::read(out).unwrap(),
        json,
    )
}

#[test]
fn several_logs_give_each_what_it_gives_alone() {
    let dir = temp_dir();
    let logs = drives(dir.path());
    let singles_dir = dir.path().join("singles");
    std::fs::create_dir(&singles_dir).unwrap();
    let singles: Vec<_> = logs.iter().map(|l| alone(l, &singles_dir)).collect();
    assert_ne!(singles[0].0, singles[1].0, "the drives differ");

    // Beside each log, two jobs for three logs (one job takes two), and under --out.
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let paths: Vec<&Path> = logs.iter().map(PathBuf::as_path).collect();
    let beside = replay(&paths, &["--jobs", "2", "--json", "--csv", "--candump-out"]);
    assert!(beside.status.success(), "{}", stderr(&beside));
    let under = replay(
        &paths,
        &[
            "--jobs",
            "3",
            "--csv",
            "--candump-out",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    assert!(under.status.success(), "{}", stderr(&under));
    let json: serde_json::Value = serde_json::from_slice(&beside.stdout).unwrap();
    let mut lines = 0;
    for (i, (log, (csv, candump, summary))) in logs.iter().zip(&singles).enumerate() {
        let stem = log.file_stem().unwrap().to_str().unwrap();
        for d in [dir.path(), out.as_path()] {
            let csv_path = d.join(format!("{stem}.estimates.csv"));
            assert!(
                std::fs::read(&csv_path).unwrap() == *csv,
                "{}",
                csv_path.display()
            );
            let out_path = d.join(format!("{stem}.friction.log"));
            assert!(
                std::fs::read(&out_path).unwrap() == *candump,
                "{}",
                out_path.display()
            );
        }
        let many = &json["logs"][i];
        assert_eq!(many["log"], log.to_str().unwrap());
        for key in ["counts", "steps", "valid_steps", "output_frames"] {
            assert_eq!(many[key], summary[key], "{stem}: {key}");
        }
        assert!(summary["steps"].as_u64().unwrap() > 300, "{summary}");
        lines += summary["counts"]["lines"].as_u64().unwrap();
    }
    assert_eq!(json["total"]["counts"]["lines"], lines);
    // Each log's summary, then the total; no progress bar when stderr is not a terminal.
    let err = stderr(&beside);
    for log in &logs {
        assert!(
            err.contains(&format!("replay of {}: ", log.display())),
            "{err}"
        );
    }
    assert!(
        err.contains(&format!("replay of 3 logs, in all: {lines} lines")),
        "{err}"
    );
    assert!(!err.contains('\r') && !err.contains("passes"), "{err}");
}

#[test]
fn a_bad_log_is_named_with_its_line_and_the_others_still_report() {
    let dir = temp_dir();
    let logs = drives(dir.path());
    let expected: Vec<_> = logs.iter().map(|l| alone(l, dir.path())).collect();
    // The second log with its 3rd line broken; a log that does not exist.
    let text = std::fs::read_to_string(&logs[1]).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[2] = "(1.0) vcan0 12#00";
    std::fs::write(&logs[1], lines.join("\n") + "\n").unwrap();
    let missing = dir.path().join("missing.log");
    let all = [&logs[0], &logs[1], &missing, &logs[2]].map(PathBuf::as_path);

    let o = replay(&all, &["--jobs", "2", "--csv"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let bad = format!(
        "{}:3: CAN ID must have 3 (standard) or 8 (extended) hex digits",
        logs[1].display()
    );
    assert!(err.contains(&bad), "{err}");
    assert!(
        err.contains(&format!("cannot open {}", missing.display())),
        "{err}"
    );
    assert!(err.contains("1 of 4 logs could not be replayed"), "{err}");
    // The readable logs: reported and written, the good ones exactly as alone.
    for i in [0, 2] {
        let stem = logs[i].file_stem().unwrap().to_str().unwrap();
        let csv = std::fs::read(dir.path().join(format!("{stem}.estimates.csv"))).unwrap();
        assert!(csv == expected[i].0, "{stem}");
        assert!(
            err.contains(&format!("replay of {}: ", logs[i].display())),
            "{err}"
        );
    }

    // Rejected lines alone are reported, as for one log, and do not fail the run.
    let o = replay(&[&logs[0], &logs[1]], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains(&bad), "{}", stderr(&o));
}

#[test]
fn outputs_that_would_collide_are_refused_before_anything_runs() {
    let dir = temp_dir();
    let logs = drives(dir.path());
    let other = dir.path().join("other");
    std::fs::create_dir(&other).unwrap();
    let twin = other.join("drive0.log");
    std::fs::copy(&logs[0], &twin).unwrap();
    let out = dir.path().join("out");
    let o = replay(
        &[&logs[0], &twin],
        &["--csv", "--out", out.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("would overwrite that of"),
        "{}",
        stderr(&o)
    );
    assert!(!out.join("drive0.estimates.csv").exists());

    let o = replay(&[&logs[0], &logs[1]], &["--csv", "x.csv"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("takes no path"), "{}", stderr(&o));
}

#[test]
fn bytes_that_are_not_utf8_reject_their_line_not_the_log() {
    let dir = temp_dir();
    let log = dir.path().join("drive.log");
    simulate_candump("ramp", 4, &[], &log);
    let mut bytes = std::fs::read(&log).unwrap();
    bytes.extend_from_slice(b"(1999999999.000000) vcan\xFF0 123#00\n# caf\xE9\n");
    std::fs::write(&log, &bytes).unwrap();
    let o = replay(&[&log], &["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let lines = bytes.iter().filter(|&&b| b == b'\n').count();
    let bad = format!(
        "{}:{}: interface name is not UTF-8",
        log.display(),
        lines - 1
    );
    assert!(stderr(&o).contains(&bad), "{}", stderr(&o));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["counts"]["rejected"], 1);
    assert_eq!(json["counts"]["lines"], lines);
}
