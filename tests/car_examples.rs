//! The VW MQB and Hyundai examples as a user runs them: `frictiond check` on each, and a replay
//! of a simulated drive that cantools encoded with the car's opendbc DBC, its checksums and
//! alive counters computed by tests/tools/encode_car_drive.py from opendbc's definitions (not
//! by frictiond). Spoiled checksums and qualifiers are rejected, and counted one for one.

mod support;

use std::path::Path;

use support::{check_frames, frictiond, python, replay_json, temp_dir};

/// (car for the encoder, example config, its steering ratio).
const CARS: [(&str, &str, &str); 2] = [
    ("vw-mqb", "examples/vw-mqb.toml", "15.6"),
    ("hyundai", "examples/hyundai.toml", "15.26"),
];

fn check(config: &str) -> String {
    let o = frictiond()
        .args(["check", "--config", config])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn check_shows_the_vw_mapping_with_units_sign_bits_qualifiers_and_checksums() {
    let text = check("examples/vw-mqb.toml");
    for line in [
        "input steering_wheel_angle: LWI_01 (0x086) signal LWI_Lenkradwinkel unit deg (from the DBC) \
         sign +1 sign_signal LWI_VZ_Lenkradwinkel (1 negates) qualifier LWI_QBit_Lenkradwinkel \
         (valid when 0) scale 1 timeout 100 ms",
        "input lateral_acceleration: ESP_02 (0x101) signal ESP_Querbeschleunigung unit g (from the DBC)",
        "input speed: ESP_21 (0x0FD) signal ESP_v_Signal unit km/h (from the DBC)",
        "check LWI_01: checksum CHECKSUM (volkswagen-mqb with opendbc's data IDs), counter COUNTER \
         (step up to 1), fault after 3 bad, recover after 5 good",
    ] {
        assert!(text.contains(line), "{line}\nnot in\n{text}");
    }
}

#[test]
fn check_shows_the_hyundai_mapping_and_a_counter_only_check_without_an_algorithm() {
    let text = check("examples/hyundai.toml");
    for line in [
        "input speed: WHL_SPD11 (0x386) signals WHL_SPD_FL+WHL_SPD_FR+WHL_SPD_RL+WHL_SPD_RR (mean) \
         unit km/h (from the DBC)",
        "input yaw_rate: ESP12 (0x220) signal YAW_RATE unit deg/s sign +1",
        "check WHL_SPD11: checksum WHL_SPD_Checksum_MSB:WHL_SPD_Checksum_LSB (hyundai-bit-count), \
         counter WHL_SPD_AliveCounter_MSB:WHL_SPD_AliveCounter_LSB",
        "check ESP12: no checksum, counter ESP12_AliveCounter (step up to 1)",
    ] {
        assert!(text.contains(line), "{line}\nnot in\n{text}");
    }
    assert!(!text.contains("(toyota)"), "{text}");
}

/// Encodes `drive` for `car` into `log`; returns the encoder's JSON.
fn encode(car: &str, ratio: &str, drive: &Path, log: &Path, extra: &[&str]) -> serde_json::Value {
    let o = python()
        .arg("tests/tools/encode_car_drive.py")
        .args(["--car", car, "--steering-ratio", ratio])
        .arg(drive)
        .arg(log)
        .args(extra)
        .output()
        .expect("python3 with cantools is needed (pip install cantools)");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("the encoder prints JSON")
}

fn simulate(drive: &Path) {
    let s = frictiond()
        .args(["simulate", "--scenario", "ramp", "--duration", "6", "--csv"])
        .arg(drive)
        .status()
        .unwrap();
    assert!(s.success());
}

/// The mean |μ − μ_true| over the valid rows of an estimate CSV, and how many there were.
fn error_against_truth(estimates: &Path, drive: &Path) -> (f64, usize) {
    let truth: Vec<(f64, f64)> = csv::Reader::from_path(drive)
        .unwrap()
        .deserialize::<std::collections::HashMap<String, f64>>()
        .map(|r| {
            let r = r.unwrap();
            (r["t"], r["mu_true"])
        })
        .collect();
    let mut errors = Vec::new();
    for row in csv::Reader::from_path(estimates)
        .unwrap()
        .deserialize::<std::collections::HashMap<String, f64>>()
    {
        let row = row.unwrap();
        if row["valid"] == 1.0 {
            let t = row["t"];
            let &(_, mu_true) = truth
                .iter()
                .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
                .unwrap();
            errors.push((row["mu"] - mu_true).abs());
        }
    }
    let n = errors.len();
    (errors.iter().sum::<f64>() / n.max(1) as f64, n)
}

#[test]
fn a_drive_encoded_by_cantools_replays_without_a_rejection_and_estimates_mu() {
    let dir = temp_dir();
    let drive = dir.path().join("drive.csv");
    simulate(&drive);
    for (car, config, ratio) in CARS {
        let log = dir.path().join(format!("{car}.log"));
        let out = dir.path().join(format!("{car}-friction.log"));
        let est = dir.path().join(format!("{car}-estimate.csv"));
        let encoded = encode(car, ratio, &drive, &log, &[]);
        let frames: u64 = encoded["frames"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(frames, 3 * 601, "{car}: three messages at 100 Hz for 6 s");
        let summary = replay_json(&[
            log.to_str().unwrap(),
            "--config",
            config,
            "--candump-out",
            out.to_str().unwrap(),
            "--csv",
            est.to_str().unwrap(),
        ]);
        let counts = &summary["counts"];
        assert_eq!(counts["rejected"], 0, "{car}: {summary}");
        assert_eq!(counts["decoded"].as_u64(), Some(frames), "{car}: {summary}");
        let (error, valid) = error_against_truth(&est, &drive);
        assert!(valid > 100, "{car}: only {valid} valid steps");
        assert!(
            error < 0.05,
            "{car}: mean |error| {error} over {valid} valid steps"
        );
        let checked = check_frames(&out);
        assert_eq!(checked["crc_bad"], 0, "{car}");
        assert_eq!(checked["counter_bad"], 0, "{car}");
    }
}

/// Replays `log` with `config`; returns (rejected, the first rejection reasons).
fn rejections(log: &Path, config: &str) -> (u64, Vec<String>) {
    let summary = replay_json(&[log.to_str().unwrap(), "--config", config]);
    let counts = &summary["counts"];
    let reasons = counts["first_rejections"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.to_string())
        .collect();
    (counts["rejected"].as_u64().unwrap(), reasons)
}

#[test]
fn spoiled_checksums_and_qualifiers_are_rejected_one_for_one() {
    let dir = temp_dir();
    let drive = dir.path().join("drive.csv");
    simulate(&drive);
    let cases = [
        (
            CARS[0],
            ["--bad-checksum", "LWI_01:50"],
            "LWI_01 (0x086): checksum 0x",
        ),
        (
            CARS[0],
            ["--disqualify", "ESP_02:ESP_QBit_Querb:40"],
            "ESP_02 (0x101): lateral_acceleration: the qualifier is 1, 0 means valid",
        ),
        (
            CARS[0],
            ["--disqualify", "LWI_01:LWI_QBit_Lenkradwinkel:40"],
            "LWI_01 (0x086): steering_wheel_angle: the qualifier is 1, 0 means valid",
        ),
        (
            CARS[1],
            ["--bad-checksum", "WHL_SPD11:50"],
            "WHL_SPD11 (0x386): checksum 0x",
        ),
    ];
    for ((car, config, ratio), spoil, reason) in cases {
        let log = dir.path().join(format!("{car}-spoiled.log"));
        let encoded = encode(car, ratio, &drive, &log, &spoil);
        let spoiled = encoded["spoiled"].as_u64().unwrap();
        assert!(spoiled >= 12, "{car} {spoil:?}: {encoded}");
        let (rejected, reasons) = rejections(&log, config);
        assert_eq!(rejected, spoiled, "{car} {spoil:?}: {reasons:?}");
        assert!(
            reasons.iter().all(|r| r.contains(reason)),
            "{car} {spoil:?}: {reasons:?}"
        );
    }
}
