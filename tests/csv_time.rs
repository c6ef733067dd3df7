//! One convention for `t` in the CSVs frictiond writes: the input's own clock, unchanged
//! (`estimate`: the input row's `t`; `replay --csv`: the timestamp of the frame the step ran on).

mod support;

use support::{frictiond, simulate_candump, temp_dir};

fn first_t(csv: &std::path::Path) -> f64 {
    let text = std::fs::read_to_string(csv).unwrap();
    let row = text.lines().nth(1).expect("a row");
    row.split(',').next().unwrap().parse().unwrap()
}

#[test]
fn estimate_and_replay_keep_the_inputs_clock() {
    let dir = temp_dir();
    // A drive whose clock starts at 1.7e9 s, as an epoch-stamped candump log would.
    let drive = dir.path().join("drive.csv");
    let s = frictiond()
        .args(["simulate", "--scenario", "ramp", "--duration", "2", "--csv"])
        .arg(&drive)
        .status()
        .unwrap();
    assert!(s.success());
    let text = std::fs::read_to_string(&drive).unwrap();
    let mut lines = text.lines();
    let mut shifted = format!("{}\n", lines.next().unwrap());
    for line in lines {
        let (t, rest) = line.split_once(',').unwrap();
        let t: f64 = t.parse().unwrap();
        shifted.push_str(&format!("{},{rest}\n", t + 1.7e9));
    }
    std::fs::write(&drive, shifted).unwrap();
    let est = dir.path().join("est.csv");
    let s = frictiond()
        .arg("estimate")
        .arg(&drive)
        .arg("--csv")
        .arg(&est)
        .status()
        .unwrap();
    assert!(s.success());
    assert_eq!(first_t(&est), 1.7e9);

    // simulate's candump log is stamped from 1 700 000 000 s (an epoch time, as candump -l).
    let log = dir.path().join("drive.log");
    simulate_candump("ramp", 2, &[], &log);
    let text = std::fs::read_to_string(&log).unwrap();
    let first: f64 = text[1..text.find(')').unwrap()].parse().unwrap();
    assert_eq!(first, 1.7e9);
    let out = dir.path().join("replay.csv");
    let s = frictiond()
        .arg("replay")
        .arg(&log)
        .args(["--config", "examples/frictiond.toml", "--csv"])
        .arg(&out)
        .status()
        .unwrap();
    assert!(s.success());
    let t = first_t(&out);
    assert!(
        (first..first + 0.1).contains(&t),
        "the first step is on the log's clock, within its first 0.1 s: {t}"
    );
}
