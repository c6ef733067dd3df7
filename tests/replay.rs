//! The gateway pipeline offline: synthetic drives and the real RAV4 log through `replay`,
//! with the output frames checked by cantools (tests/tools/check_friction_frames.py).

mod support;

use support::{check_frames, frictiond, replay_json, simulate_candump, temp_dir};

#[test]
fn a_simulated_drive_replayed_converges_and_its_frames_check_out_turning_either_way() {
    let dir = temp_dir();
    // The default ramp (2.5°, a left turn) and its mirror image.
    let settled = ["2.5", "-2.5"].map(|steer| {
        let log = dir.path().join(format!("ramp{steer}.log"));
        let out = dir.path().join(format!("ramp{steer}-out.log"));
        simulate_candump("ramp", 10, &["--steer-deg", steer], &log);
        let summary = replay_json(&[
            log.to_str().unwrap(),
            "--config",
            "examples/frictiond.toml",
            "--candump-out",
            out.to_str().unwrap(),
        ]);
        let c = &summary["counts"];
        let total = c["decoded"].as_u64().unwrap()
            + c["ignored"].as_u64().unwrap()
            + c["rejected"].as_u64().unwrap();
        assert_eq!(total, c["lines"].as_u64().unwrap());
        assert_eq!(c["rejected"], 0);

        let checked = check_frames(&out);
        assert_eq!(checked["crc_bad"], 0);
        assert_eq!(checked["counter_bad"], 0);
        let frames = checked["frames"].as_array().unwrap();
        assert!(frames.len() >= 100, "{} frames", frames.len());
        // The last 2 s: valid, status ok, μ within 0.01 of the truth 0.4.
        let t_end = frames.last().unwrap()["t"].as_f64().unwrap();
        let last: Vec<_> = frames
            .iter()
            .filter(|f| f["t"].as_f64().unwrap() >= t_end - 2.0)
            .collect();
        for f in &last {
            assert_eq!(f["VALID"], 1.0, "steer {steer}: {f}");
            assert_eq!(f["STATUS"], 0.0, "steer {steer}: {f}");
            assert!(
                (f["MU"].as_f64().unwrap() - 0.4).abs() <= 0.01,
                "steer {steer}: {f}"
            );
        }
        // Before any steering: not excited or stale, never valid.
        for f in frames
            .iter()
            .filter(|f| f["t"].as_f64().unwrap() < frames[0]["t"].as_f64().unwrap() + 1.0)
        {
            assert_eq!(f["VALID"], 0.0, "steer {steer}: {f}");
        }
        last.iter().map(|f| f["MU"].as_f64().unwrap()).sum::<f64>() / last.len() as f64
    });
    assert!(
        (settled[0] - settled[1]).abs() <= 0.005,
        "left {} right {}",
        settled[0],
        settled[1]
    );
}

#[test]
fn the_real_rav4_drive_replays_without_inventing_friction() {
    let summary = replay_json(&[
        "../shared/data/logs/comma2k19_rav4_seg40.log",
        "--config",
        "examples/toyota-rav4.toml",
    ]);
    let c = &summary["counts"];
    assert_eq!(c["lines"], 98_800);
    assert_eq!(c["rejected"], 0);
    // KINEMATICS, STEER_ANGLE_SENSOR (4974 each) and SPEED (2487) on can0.
    assert_eq!(c["decoded"], 4974 * 2 + 2487);
    let steps = summary["steps"].as_u64().unwrap();
    let valid = summary["valid_steps"].as_u64().unwrap();
    assert!(steps > 5000, "{steps}");
    assert!(
        valid * 20 <= steps,
        "{valid} of {steps} valid: gentle dry driving"
    );
}

#[test]
fn malformed_lines_are_counted_with_their_line_numbers() {
    let dir = temp_dir();
    let log = dir.path().join("bad.log");
    std::fs::write(
        &log,
        "(1700000000.000000) vcan0 101#0800D8FF00000000\n\
         # a comment\n\
         (1700000000.010000) vcan0 101#0800D8\n\
         (1700000000.020000) vcan0 1G1#00\n\
         (1700000000.030000) vcan0 7FF#00\n",
    )
    .unwrap();
    let o = frictiond()
        .arg("replay")
        .arg(&log)
        .args(["--config", "examples/frictiond.toml"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("5 lines: 1 decoded, 2 ignored") && err.contains("2 rejected"),
        "{err}"
    );
    assert!(
        err.contains("bad.log:3: VEHICLE_DYNAMICS (0x101): 3 bytes, the DBC says 8"),
        "{err}"
    );
    assert!(
        err.contains("bad.log:4: CAN ID is not hexadecimal"),
        "{err}"
    );
}

#[test]
fn corrupted_checksums_on_the_real_drive_fault_the_output_and_it_recovers() {
    let dir = temp_dir();
    // The RAV4 drive with the checksum of 20 SPEED frames in a row flipped (ID 0x3A0 is free
    // on that bus).
    let text = std::fs::read_to_string("../shared/data/logs/comma2k19_rav4_seg40.log").unwrap();
    let mut k = 0;
    let corrupted: Vec<String> = text
        .lines()
        .map(|l| {
            if !l.contains(" can0 0B4#") {
                return l.to_string();
            }
            k += 1;
            if !(1000..1020).contains(&(k - 1)) {
                return l.to_string();
            }
            let (head, data) = l.split_once('#').unwrap();
            let last = u8::from_str_radix(&data[14..16], 16).unwrap() ^ 0xFF;
            format!("{head}#{}{last:02X}", &data[..14])
        })
        .collect();
    let log = dir.path().join("rav4-corrupt.log");
    let out = dir.path().join("rav4-corrupt-out.log");
    std::fs::write(&log, corrupted.join("\n") + "\n").unwrap();
    let summary = replay_json(&[
        log.to_str().unwrap(),
        "--config",
        "examples/toyota-rav4.toml",
        "--candump-out",
        out.to_str().unwrap(),
    ]);
    // 20 bad checksums, and the 4 good frames that are still recovering (recover_good = 5).
    assert_eq!(summary["counts"]["rejected"], 24);
    let frames = check_frames(&out);
    let status: Vec<f64> = frames["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["STATUS"].as_f64().unwrap())
        .collect();
    let first_fault = status
        .iter()
        .position(|&s| s == 3.0)
        .expect("a fault was reported");
    let last_fault = status.iter().rposition(|&s| s == 3.0).unwrap();
    assert!(last_fault < status.len() - 10, "the fault cleared");
    assert!(first_fault > 0 && status[..first_fault].iter().all(|&s| s != 3.0));
    assert!(status[last_fault + 1..].iter().all(|&s| s != 3.0));
}

/// `replay --truth --stats`: the replayed drive scored against the simulation's truth, the
/// same figures the test computes itself from the replay's CSV and the truth on the
/// `simulate` clock (its candump log starts at 1 700 000 000 s).
#[test]
fn replay_stats_score_the_drive_against_its_truth() {
    let dir = temp_dir();
    let (log, truth, estimates) = (
        dir.path().join("right.log"),
        dir.path().join("right.csv"),
        dir.path().join("right.estimates.csv"),
    );
    simulate_candump(
        "ramp",
        10,
        &[
            "--steer-deg",
            "-3",
            "--mu",
            "0.4",
            "--csv",
            truth.to_str().unwrap(),
        ],
        &log,
    );
    let summary = replay_json(&[
        log.to_str().unwrap(),
        "--config",
        "examples/frictiond.toml",
        "--truth",
        truth.to_str().unwrap(),
        "--stats",
        "--csv",
        estimates.to_str().unwrap(),
    ]);
    let scored = &summary["against_truth"];
    let rows = |path: &std::path::Path| -> Vec<Vec<String>> {
        let text = std::fs::read_to_string(path).unwrap();
        text.lines()
            .skip(1)
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect()
    };
    let column = |path: &std::path::Path, name: &str| -> usize {
        let text = std::fs::read_to_string(path).unwrap();
        let header = text.lines().next().unwrap();
        header.split(',').position(|c| c == name).unwrap()
    };
    let (t_true, mu_true) = (column(&truth, "t"), column(&truth, "mu_true"));
    let truth_rows: Vec<(f64, f64)> = rows(&truth)
        .iter()
        .map(|r| (r[t_true].parse().unwrap(), r[mu_true].parse().unwrap()))
        .collect();
    let [t, lower, upper, valid, mu] =
        ["t", "mu_lower", "mu_upper", "valid", "mu"].map(|c| column(&estimates, c));
    let (mut steps, mut valid_steps, mut below, mut above, mut off) = (0, 0, 0, 0, 0);
    for r in rows(&estimates) {
        let time: f64 = r[t].parse::<f64>().unwrap() - 1_700_000_000.0;
        let truth = truth_rows
            .iter()
            .rev()
            .find(|(tt, _)| *tt <= time + 1e-6)
            .map_or(truth_rows[0].1, |p| p.1);
        let f = |i: usize| r[i].parse::<f64>().unwrap();
        steps += 1;
        if r[valid] == "1" || r[valid] == "true" {
            valid_steps += 1;
            off += usize::from((f(mu) - truth).abs() > 0.1 * truth);
        }
        below += usize::from(truth < f(lower));
        above += usize::from(truth > f(upper));
    }
    let share = |n: usize| n as f64 / steps as f64;
    let close = |key: &str, want: f64| {
        let got = scored[key].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1.5 / steps as f64,
            "{key}: replay says {got}, the test counts {want}"
        );
    };
    close("valid_share", share(valid_steps));
    close("below_lower_share", share(below));
    close("above_upper_share", share(above));
    assert_eq!(
        scored["false_valid_rate"].as_f64().unwrap(),
        off as f64 / valid_steps.max(1) as f64
    );
    // A right turn at μ 0.4 on the paper's car: valid most of the second half, and right.
    assert!(share(valid_steps) > 0.5, "{} valid", share(valid_steps));
    assert_eq!(off, 0);
    assert!(
        scored["time_to_valid_s"].as_f64().unwrap() < 3.0,
        "{scored}"
    );
}

/// One estimator step of `replay --csv`.
struct Step {
    /// From the log's first step, s.
    t: f64,
    mu: f64,
    lower: f64,
    upper: f64,
    valid: bool,
}

fn replayed_steps(log: &std::path::Path, csv: &std::path::Path) -> Vec<Step> {
    let s = frictiond()
        .arg("replay")
        .arg(log)
        .args([
            "--config",
            "examples/frictiond.toml",
            "--interface",
            "any",
            "--csv",
        ])
        .arg(csv)
        .output()
        .expect("frictiond replay");
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    steps_of(csv)
}

/// The steps of an estimates CSV (`replay --csv`, `estimate --csv`).
fn steps_of(csv: &std::path::Path) -> Vec<Step> {
    let text = std::fs::read_to_string(csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let [t, mu, lower, upper, valid] = ["t", "mu", "mu_lower", "mu_upper", "valid"]
        .map(|c| header.iter().position(|&h| h == c).expect(c));
    let rows: Vec<Vec<f64>> = (text.lines().skip(1))
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    let t0 = rows[0][t];
    (rows.iter())
        .map(|r| Step {
            t: r[t] - t0,
            mu: r[mu],
            lower: r[lower],
            upper: r[upper],
            valid: r[valid] == 1.0,
        })
        .collect()
}

/// After the inputs return at 6.0 s on a road of μ 0.4: valid to the end from `by` s on,
/// valid only within 5 %, and the truth within the bounds from 7.0 s.
fn assert_recovers_from_the_gap(case: &str, steps: &[Step], by: f64) {
    let after: Vec<&Step> = steps.iter().filter(|s| s.t >= 6.0).collect();
    let last_invalid = after.iter().rev().find(|s| !s.valid).map_or(6.0, |s| s.t);
    let recovered = after.iter().find(|s| s.t > last_invalid).map(|s| s.t);
    eprintln!("{case}: valid again from {recovered:?} s to the end");
    assert!(recovered.is_some_and(|t| t <= by), "{case}: {recovered:?}");
    for s in &after {
        assert!(
            !s.valid || (s.mu - 0.4).abs() <= 0.02,
            "{case}: valid at {} at {} s",
            s.mu,
            s.t
        );
        assert!(
            s.t < 7.0 || (s.lower..=s.upper).contains(&0.4),
            "{case}: the truth outside [{}, {}] at {} s",
            s.lower,
            s.upper,
            s.t
        );
    }
}

/// `log` with the frames of 5.0 s ≤ t < 6.0 s cut, and each 10 ms group of frames (one
/// sample) arriving as a loaded box reads them: with `stalls`, 5 % of the groups block the
/// reader for 10–50 ms, and what queued meanwhile comes at once (a small LCG from `seed`: the
/// same stalls every run).
fn with_a_gap(log: &str, stalls: bool, seed: u64) -> String {
    let start: f64 = log[1..log.find(')').unwrap()].parse().unwrap();
    let (mut state, mut arrival, mut blocked) = (seed, 0.0f64, 0.0f64);
    let mut group = f64::NAN;
    let mut out = String::new();
    for line in log.lines() {
        let close = line.find(')').unwrap();
        let t: f64 = line[1..close].parse().unwrap();
        if (5.0..6.0).contains(&(t - start)) {
            continue;
        }
        if t != group {
            group = t;
            state = (state.wrapping_mul(6364136223846793005)).wrapping_add(1442695040888963407);
            let u = (state >> 33) as f64 / (1u64 << 31) as f64;
            if stalls && u < 0.05 {
                blocked = t + 0.01 + 0.04 * u / 0.05;
            }
        }
        arrival = arrival.max(t).max(blocked);
        out += &format!("({arrival:.6}){}\n", &line[close + 1..]);
    }
    out
}

/// After a second without inputs in a turn at the limit (μ 0.4) the estimator restarts its
/// lateral velocity and its S-MHE mid-turn. It must not settle on a wrong μ, nor claim one:
/// valid again to the end from 7.3 s (1.3 s after the inputs return), valid only within 5 %,
/// the truth within the bounds from 7.0 s; turning either way, with the frames on time or
/// stalling, and on a capture of the bus in the test VM (`tests/data/vm-burst-gap.log`: the
/// daemon's own frames left out, as its socket does not read them).
#[test]
fn a_gap_in_a_turn_at_the_limit_is_recovered_from_on_time_or_in_bursts_turning_either_way() {
    let dir = temp_dir();
    let mut cases = vec![("the VM capture".to_string(), dir.path().join("capture.log"))];
    std::fs::copy("tests/data/vm-burst-gap.log", &cases[0].1).unwrap();
    for steer in ["2.5", "-2.5"] {
        let log = dir.path().join(format!("ramp{steer}.log"));
        simulate_candump("ramp", 9, &["--steer-deg", steer], &log);
        let text = std::fs::read_to_string(&log).unwrap();
        for (stalls, seed) in [(false, 1), (true, 1), (true, 2), (true, 3)] {
            let played = dir.path().join(format!("gap{steer}-{stalls}-{seed}.log"));
            std::fs::write(&played, with_a_gap(&text, stalls, seed)).unwrap();
            cases.push((
                format!("steer {steer}°, stalls {stalls} (seed {seed})"),
                played,
            ));
        }
    }
    for (case, log) in &cases {
        let steps = replayed_steps(log, &dir.path().join("steps.csv"));
        // Measured: 6.37–6.99 s, and 6.62 s on the capture (6.40–7.00 before each tire had its
        // own slip angle), since a step takes every frame of
        // its instant (6.01–7.06 and 6.68 before, when it took the steering and speed of the
        // period before; 6.01–6.98 and 6.62 before a restart's V_y was as unknown as a
        // turn's); before the observer kept its μ
        // and the S-MHE restarted at the turn's forces, 7.40–8.26 s on the simulated drives,
        // which fail here, and 7.27 s on the capture, which guards against regressions only.
        assert_recovers_from_the_gap(case, &steps, 7.3);
    }
}

/// The same gap on each simulated car with its own parameters (`estimate --vehicle`), turning
/// either way on the 3° ramp at μ 0.4 (the hatchback is not valid at 2.5°): valid again to the
/// end within 0.6 s of the inputs' return, only within 5 %, the truth within the bounds from
/// 1 s after. Measured 0.01–0.43 s (0.41 before a restart's V_y was as unknown as a turn's);
/// before the restart kept μ and the turn's forces,
/// 0.66–1.18 s.
#[test]
fn a_gap_in_a_turn_at_the_limit_is_recovered_from_on_every_car_turning_either_way() {
    let dir = temp_dir();
    for car in ["paper", "hatchback", "suv"] {
        for steer in ["3", "-3"] {
            let case = format!("{car}, steer {steer}°");
            let drive = dir.path().join("drive.csv");
            let s = frictiond()
                .args([
                    "simulate",
                    "--scenario",
                    "ramp",
                    "--vehicle",
                    car,
                    "--steer-deg",
                    steer,
                ])
                .args(["--duration", "9", "--csv"])
                .arg(&drive)
                .output()
                .expect("frictiond simulate");
            assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
            // The samples of 5.0 s ≤ t < 6.0 s cut.
            let text = std::fs::read_to_string(&drive).unwrap();
            let kept: Vec<&str> = (text.lines().enumerate())
                .filter(|&(i, l)| {
                    i == 0
                        || !(5.0..6.0)
                            .contains(&l.split(',').next().unwrap().parse::<f64>().unwrap())
                })
                .map(|(_, l)| l)
                .collect();
            let gap = dir.path().join("gap.csv");
            std::fs::write(&gap, kept.join("\n") + "\n").unwrap();
            let estimates = dir.path().join("estimates.csv");
            let s = frictiond()
                .arg("estimate")
                .arg(&gap)
                .args(["--vehicle", car, "--csv"])
                .arg(&estimates)
                .output()
                .expect("frictiond estimate");
            assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
            let steps = steps_of(&estimates);
            assert_recovers_from_the_gap(&case, &steps, 6.6);
        }
    }
}
