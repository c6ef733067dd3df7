//! The `frictiond` command line, driven from outside as a user would.

mod support;

use support::{frictiond, temp_dir};

#[test]
fn simulate_then_estimate_writes_the_documented_columns() {
    let dir = temp_dir();
    let drive = dir.path().join("drive.csv");
    let out = dir.path().join("est.csv");
    let s = frictiond()
        .args(["simulate", "--scenario", "ramp", "--duration", "4", "--csv"])
        .arg(&drive)
        .status()
        .unwrap();
    assert!(s.success());
    let text = std::fs::read_to_string(&drive).unwrap();
    let header = text.lines().next().unwrap();
    assert_eq!(
        header,
        "t,speed,steer,yaw_rate,ay,ax,mu_true,fy_front_true,fy_rear_true,vy_true,\
         wheel_fl,wheel_fr,wheel_rl,wheel_rr"
    );
    assert_eq!(text.lines().count(), 1 + 401, "100 Hz for 4 s, both ends");

    let started = std::time::Instant::now();
    let o = frictiond()
        .arg("estimate")
        .arg(&drive)
        .args(["--method", "mhe", "--stats", "--csv"])
        .arg(&out)
        .output()
        .unwrap();
    let wall_ns = started.elapsed().as_nanos() as u64;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stats: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(stats["steps"], 401);
    assert!(stats["median_ns"].as_u64().unwrap() > 0);
    assert!(stats["p99_ns"].as_u64().unwrap() >= stats["median_ns"].as_u64().unwrap());
    // Every step was timed inside the process: the mean's total fits in its wall time.
    let mean = stats["mean_ns"].as_u64().unwrap();
    assert!(
        mean > 0 && mean * 401 < wall_ns,
        "mean {mean} ns, wall {wall_ns} ns"
    );
    let est = std::fs::read_to_string(&out).unwrap();
    assert_eq!(
        est.lines().next().unwrap(),
        "t,mu,mu_lower,mu_upper,mu_front,mu_rear,valid,confidence,fy_front,fy_rear"
    );
    assert_eq!(est.lines().count(), 1 + 401);
}

#[test]
fn a_bad_config_names_the_file_and_key() {
    let dir = temp_dir();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[vehicle]\nmass = 1200\nwheelbase = 2.6\n").unwrap();
    let o = frictiond()
        .args([
            "simulate",
            "--scenario",
            "straight",
            "--csv",
            "/dev/null",
            "--config",
        ])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("bad.toml") && err.contains("wheelbase"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn a_malformed_csv_names_the_line() {
    let dir = temp_dir();
    let input = dir.path().join("broken.csv");
    std::fs::write(
        &input,
        "t,speed,steer,yaw_rate,ay,ax\n0,20,0,0,0,0\n0.01,20,zero,0,0,0\n",
    )
    .unwrap();
    let o = frictiond()
        .arg("estimate")
        .arg(&input)
        .args(["--csv", "/dev/null"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("broken.csv:3"), "{err}");
}

#[test]
fn help_lists_the_subcommands() {
    let o = frictiond().arg("--help").output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    for cmd in ["simulate", "estimate", "reproduce"] {
        assert!(text.contains(cmd), "{text}");
    }
}

#[test]
fn a_config_whose_output_collides_with_an_input_is_refused() {
    let example = std::fs::read_to_string("examples/frictiond.toml").unwrap();
    // In a temporary directory, so the DBC's path is made absolute.
    let dir = temp_dir();
    let cfg = dir.path().join("collide.toml");
    let dbc = concat!(env!("CARGO_MANIFEST_DIR"), "/dbc/frictiond.dbc");
    std::fs::write(
        &cfg,
        example
            .replace("\"../dbc/frictiond.dbc\"", &format!("{dbc:?}"))
            .replace("period_ms = 100", "period_ms = 100\nid = 0x101"),
    )
    .unwrap();
    let o = frictiond()
        .args(["check", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("collides with input message VEHICLE_DYNAMICS (0x101)"),
        "{err}"
    );
}

/// What `frictiond check --config CONFIG` prints, once it has passed the config.
fn checked(config: &str) -> String {
    let o = frictiond()
        .args(["check", "--config", config])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn check_prints_the_resolved_mapping() {
    let text = checked("examples/toyota-rav4.toml");
    assert!(text.contains("input steering_wheel_angle: STEER_ANGLE_SENSOR (0x025) signals STEER_ANGLE+STEER_FRACTION"), "{text}");
    assert!(
        text.contains("output: FRICTION_ESTIMATE as 0x3A0"),
        "{text}"
    );
}

/// The optional wheel speeds are part of the mapping too, each wheel's own signal.
#[test]
fn check_prints_the_wheel_speeds_wheel_by_wheel() {
    let text = checked("examples/frictiond.toml");
    for wheel in ["fl", "fr", "rl", "rr"] {
        let line = format!(
            "input wheel_speed_{wheel}: WHEEL_SPEEDS (0x103) signal WHEEL_SPEED_{} unit km/h",
            wheel.to_uppercase()
        );
        assert!(text.contains(&line), "{line}\n{text}");
    }
}

#[test]
fn every_simulated_car_is_estimated_with_its_own_parameters_turning_either_way() {
    let dir = temp_dir();
    for car in ["paper", "hatchback", "suv"] {
        for steer in ["3", "-3"] {
            let drive = dir.path().join(format!("{car}{steer}.csv"));
            let out = dir.path().join(format!("{car}{steer}-est.csv"));
            let s = frictiond()
                .args(["simulate", "--scenario", "ramp", "--vehicle", car])
                .args(["--steer-deg", steer, "--csv"])
                .arg(&drive)
                .status()
                .unwrap();
            assert!(s.success());
            let s = frictiond()
                .args(["estimate", "--vehicle", car, "--csv"])
                .arg(&out)
                .arg(&drive)
                .status()
                .unwrap();
            assert!(s.success());
            let mut reader = csv::Reader::from_path(&out).unwrap();
            let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.unwrap()).collect();
            let last_two_s: Vec<&csv::StringRecord> = rows
                .iter()
                .filter(|r| r[0].parse::<f64>().unwrap() >= 8.0)
                .collect();
            let valid = reader_column(&out, "valid");
            for r in &last_two_s {
                assert_eq!(&r[valid], "1", "{car} {steer}: not valid at t {}", &r[0]);
                let mu: f64 = r[1].parse().unwrap();
                assert!(
                    (mu - 0.4).abs() <= 0.01,
                    "{car} {steer}: mu {mu} at t {}",
                    &r[0]
                );
            }
        }
    }
}

/// `simulate --imu-on-body` writes what a body-fixed IMU reads (the SUV's a_y 12 % more than
/// the road-plane one); `estimate --imu-on-body` levels it. Measured on the 2.5° ramp at
/// μ 0.4, the last 2 s: 0.395, valid on 615 of 1001 steps, levelled; 0.457, none valid, not (0.62 before the
/// `V_y` observer's adaptive noise took the roll's `g sin φ` out of its kinematics as it does
/// a bank's; the forces still read the 12 % more).
#[test]
fn a_body_fixed_imu_is_written_and_levelled_from_the_command_line() {
    let dir = temp_dir();
    let drive = dir.path().join("suv.csv");
    let s = frictiond()
        .args([
            "simulate",
            "--scenario",
            "ramp",
            "--vehicle",
            "suv",
            "--imu-on-body",
        ])
        .arg("--csv")
        .arg(&drive)
        .status()
        .unwrap();
    assert!(s.success());
    // Levelled: within 3 % and valid; not levelled: more than 10 % high and never valid.
    for (flag, low, high, valid) in [
        (Some("--imu-on-body"), 0.388, 0.412, true),
        (None, 0.44, 2.0, false),
    ] {
        let out = dir.path().join("est.csv");
        let s = frictiond()
            .args(["estimate", "--vehicle", "suv", "--csv"])
            .arg(&out)
            .args(flag)
            .arg(&drive)
            .status()
            .unwrap();
        assert!(s.success());
        let mut reader = csv::Reader::from_path(&out).unwrap();
        let valid_column = (reader.headers().unwrap().iter())
            .position(|h| h == "valid")
            .expect("a valid column");
        let records: Vec<_> = reader.records().map(|r| r.unwrap()).collect();
        let settled: Vec<f64> = (records.iter())
            .filter(|r| r[0].parse::<f64>().unwrap() >= 8.0)
            .map(|r| r[1].parse().unwrap())
            .collect();
        let mean = settled.iter().sum::<f64>() / settled.len() as f64;
        assert!((low..=high).contains(&mean), "{flag:?}: settled at {mean}");
        let any_valid = (records.iter()).any(|r| matches!(&r[valid_column], "1" | "true"));
        assert_eq!(any_valid, valid, "{flag:?}: valid at some step");
    }
}

#[test]
fn an_unknown_vehicle_is_refused_with_the_list() {
    let o = frictiond()
        .args([
            "simulate",
            "--scenario",
            "ramp",
            "--vehicle",
            "tractor",
            "--csv",
            "x.csv",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("paper") && err.contains("hatchback") && err.contains("suv"),
        "{err}"
    );
}

/// The index of a column of a CSV, by its header.
fn reader_column(path: &std::path::Path, name: &str) -> usize {
    let mut reader = csv::Reader::from_path(path).unwrap();
    let headers = reader.headers().unwrap().clone();
    headers
        .iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name}"))
}
