//! Calibration from a user's point of view: a car known only by its `[vehicle]` table (no
//! `[tire]`, a steering ratio 8 % off), a gentle drive recorded as candump, `frictiond
//! calibrate` on it, its keys merged into the config, and then the ramps to the limit: μ within
//! 5 % of the truth at μ 0.4 and 0.8, turning left and right, on every simulated car.

mod support;

use std::fs;
use std::path::Path;

use frictiond::estimator::vehicle::GRAVITY;
use frictiond::gateway::project_database;
use frictiond::sim::can_frames::{LOG_EPOCH, write_candump};
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Scenario, ScenarioKind, Steering, Turn};
use frictiond::sim::{SensorModel, simulate};
use support::{frictiond, temp_dir};

/// What the config's steering ratio is off by: the calibration must find the car's own.
const RATIO_ERROR: f64 = 1.08;

/// A gentle drive: at each of three speeds, straights and then three S-curve periods that
/// peak near 0.2 g (the neutral-steer amplitude; understeer keeps it below), on a dry road.
fn gentle_drive(car: Car, sensors: &SensorModel) -> Vec<frictiond::trace::SensorSample> {
    let truth = car.truth();
    let mut samples: Vec<frictiond::trace::SensorSample> = Vec::new();
    for (speed_kph, frequency) in [(50.0, 0.3), (70.0, 0.5), (90.0, 0.4)] {
        let v: f64 = speed_kph / 3.6;
        let amplitude = 0.2 * GRAVITY * truth.vehicle.wheelbase() / (v * v);
        let mut points = vec![(0.0, 0.0)];
        let mut t = 4.0;
        for _ in 0..4 {
            points.push((t, 0.0));
            for k in 1..=60 {
                let tk = t + 3.0 / frequency * f64::from(k) / 60.0;
                let phase = 2.0 * std::f64::consts::PI * frequency * (tk - t);
                points.push((tk, amplitude * phase.sin()));
            }
            t += 3.0 / frequency + 4.0;
        }
        let scenario = Scenario::new(
            ScenarioKind::Sine,
            &Overrides {
                speed_kph: Some(speed_kph),
                mu: Some(0.9),
                duration: Some(t + 1.0),
                steering: Some(Steering::Scripted(points)),
                ..Default::default()
            },
        );
        // One log: each part after the last, 10 s later.
        let start = samples.last().map_or(0.0, |s| s.t + 10.0);
        let part = simulate(&scenario, &truth, sensors);
        assert!(
            part.iter().all(|s| s.ay.abs() < 0.28 * GRAVITY),
            "not gentle"
        );
        samples.extend(part.into_iter().map(|mut s| {
            s.t += start;
            s
        }));
    }
    samples
}

fn write_log(car: Car, samples: &[frictiond::trace::SensorSample], path: &Path) {
    let mut out = fs::File::create(path).unwrap();
    write_candump(
        project_database(),
        samples,
        &car.truth().vehicle,
        LOG_EPOCH,
        "vcan0",
        &mut out,
    )
    .unwrap();
}

/// The config a user writes for `car`: the project DBC's inputs, and `[vehicle]` with what a
/// car database gives (and the suspension), but the steering ratio off and no tire at all.
fn vehicle_only_config(car: Car) -> String {
    let example = fs::read_to_string("examples/frictiond.toml").unwrap();
    let mut table: toml::Table = toml::from_str(&example).unwrap();
    table.remove("tire");
    let dbc = Path::new(env!("CARGO_MANIFEST_DIR")).join("dbc/frictiond.dbc");
    table["can"]["dbc"] = toml::Value::from(dbc.display().to_string());
    let v = car.truth().estimator_params().vehicle;
    let mut vehicle = toml::Table::new();
    for (key, value) in [
        ("mass", v.mass),
        ("yaw_inertia", v.yaw_inertia),
        ("lf", v.lf),
        ("lr", v.lr),
        ("cg_height", v.cg_height),
        ("track_width", v.track_width),
        ("steering_ratio", v.steering_ratio * RATIO_ERROR),
        ("roll_gradient_deg_per_g", v.roll_gradient_deg_per_g),
        ("camber_per_roll_front", v.camber_per_roll_front),
        ("camber_per_roll_rear", v.camber_per_roll_rear),
        ("static_camber_front_deg", v.static_camber_front_deg),
        ("static_camber_rear_deg", v.static_camber_rear_deg),
        ("drag_area", v.drag_area),
        ("rolling_resistance", v.rolling_resistance),
    ] {
        vehicle.insert(key.into(), toml::Value::from(value));
    }
    let drive = format!("{:?}", v.drive).to_lowercase();
    vehicle.insert("drive".into(), toml::Value::from(drive));
    table.insert("vehicle".into(), toml::Value::Table(vehicle));
    toml::to_string(&table).unwrap()
}

/// `frictiond calibrate LOG --config CONFIG`: its exit status, stdout and stderr.
fn calibrate(log: &Path, config: &Path) -> (bool, String, String) {
    let o = frictiond()
        .arg("calibrate")
        .arg(log)
        .arg("--config")
        .arg(config)
        .output()
        .unwrap();
    (
        o.status.success(),
        String::from_utf8(o.stdout).unwrap(),
        String::from_utf8(o.stderr).unwrap(),
    )
}

/// The config with the calibrated keys merged into its `[vehicle]`.
fn merged(config: &str, calibrated: &str) -> String {
    let mut table: toml::Table = toml::from_str(config).unwrap();
    let learnt: toml::Table = toml::from_str(calibrated).expect("calibrate prints TOML");
    let vehicle = table["vehicle"].as_table_mut().unwrap();
    for (key, value) in learnt["vehicle"].as_table().unwrap() {
        vehicle.insert(key.clone(), value.clone());
    }
    toml::to_string(&table).unwrap()
}

/// The mean μ over the last 2 s of a ramp, read by `sensors`, replayed through `config`.
fn settled_mu(
    car: Car,
    sensors: &SensorModel,
    dir: &Path,
    config: &Path,
    (steer_deg, mu, turn): (f64, f64, Turn),
) -> f64 {
    let scenario = Scenario::new(
        ScenarioKind::Ramp,
        &Overrides {
            steer_deg: Some(steer_deg),
            mu: Some(mu),
            ..Default::default()
        },
    )
    .turning(turn);
    let samples = simulate(&scenario, &car.truth(), sensors);
    let log = dir.join(format!("ramp-{steer_deg}-{turn}.log"));
    write_log(car, &samples, &log);
    let csv = dir.join("estimates.csv");
    let s = frictiond()
        .arg("replay")
        .arg(&log)
        .arg("--config")
        .arg(config)
        .arg("--csv")
        .arg(&csv)
        .output()
        .unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let mut reader = csv::Reader::from_path(&csv).unwrap();
    let rows: Vec<frictiond::trace::EstimateRow> =
        reader.deserialize().map(Result::unwrap).collect();
    let end = rows.last().unwrap().t;
    let last: Vec<f64> = rows
        .iter()
        .filter(|r| r.t >= end - 2.0)
        .map(|r| r.mu)
        .collect();
    last.iter().sum::<f64>() / last.len() as f64
}

/// Every car: `calibrate` on its gentle drive read by `sensors`, with the config `config_of`
/// gives it; the steering ratio within 2 % and the ramps' settled μ within 5 % after. The
/// cases beyond 5 %.
fn calibrated_from_a_gentle_drive(
    sensors: &SensorModel,
    config_of: impl Fn(Car) -> String,
) -> Vec<String> {
    let mut failures = Vec::new();
    for car in Car::ALL {
        let dir = temp_dir();
        let log = dir.path().join("gentle.log");
        write_log(car, &gentle_drive(car, sensors), &log);
        let config_text = config_of(car);
        let config = dir.path().join("car.toml");
        fs::write(&config, &config_text).unwrap();

        let (ok, stdout, stderr) = calibrate(&log, &config);
        assert!(ok, "{car}: calibrate failed: {stderr}");
        eprint!("{car}: {stderr}{stdout}");
        let learnt: toml::Table = toml::from_str(&stdout).unwrap();
        let ratio = learnt["vehicle"]["steering_ratio"].as_float().unwrap();
        let true_ratio = car.truth().vehicle.steering_ratio;
        assert!(
            (ratio / true_ratio - 1.0).abs() < 0.02,
            "{car}: steering ratio {ratio:.3}, truth {true_ratio}"
        );
        let calibrated = dir.path().join("calibrated.toml");
        fs::write(&calibrated, merged(&config_text, &stdout)).unwrap();

        for case @ (steer_deg, mu, turn) in [
            (3.0, 0.4, Turn::Left),
            (3.0, 0.4, Turn::Right),
            (6.0, 0.8, Turn::Left),
            (6.0, 0.8, Turn::Right),
        ] {
            let before = settled_mu(car, sensors, dir.path(), &config, case);
            let after = settled_mu(car, sensors, dir.path(), &calibrated, case);
            let error = after / mu - 1.0;
            eprintln!(
                "{car} {steer_deg}° μ {mu} {turn}: uncalibrated {before:.4}, calibrated \
                 {after:.4} ({:+.1} %)",
                100.0 * error
            );
            if error.abs() > 0.05 {
                failures.push(format!("{car} {steer_deg}° μ {mu} {turn}: {after:.4}"));
            }
        }
    }
    failures
}

#[test]
fn every_car_calibrated_from_a_gentle_drive_reads_mu_within_5_percent() {
    let failures = calibrated_from_a_gentle_drive(&SensorModel::default(), vehicle_only_config);
    assert!(failures.is_empty(), "beyond 5 %: {failures:?}");
}

/// The same with the accelerometers fixed to the body (`SensorModel::imu_on_body`) and the
/// config saying so, with the car's pitch gradient. The calibrator levels them as the
/// estimator does, but its fit hardly depends on it: without the levelling it learnt the
/// paper car's front stiffness as 89,713 N/rad against 89,679 (the steady forces come from
/// the yaw rate and the speed as much as from a_y). What this holds is the user's path: a
/// body-fixed IMU calibrated, then its ramps within 5 % (the drive's a_y reads up to 12 %
/// more than the road-plane one, hence `gentle_drive`'s 0.28 g).
#[test]
fn a_car_with_a_body_fixed_imu_is_calibrated_too() {
    let sensors = SensorModel::default().with_imu_on_body();
    let failures = calibrated_from_a_gentle_drive(&sensors, |car| {
        let mut table: toml::Table = toml::from_str(&vehicle_only_config(car)).unwrap();
        let pitch = car
            .truth()
            .estimator_params()
            .vehicle
            .pitch_gradient_deg_per_g;
        let vehicle = table["vehicle"].as_table_mut().unwrap();
        vehicle.insert("imu_on_body".into(), toml::Value::from(true));
        vehicle.insert("pitch_gradient_deg_per_g".into(), toml::Value::from(pitch));
        toml::to_string(&table).unwrap()
    });
    assert!(failures.is_empty(), "beyond 5 %: {failures:?}");
}

#[test]
fn a_straight_drive_is_not_enough_and_says_so() {
    let dir = temp_dir();
    let log = dir.path().join("straight.log");
    support::simulate_candump("straight", 20, &[], &log);
    let config = dir.path().join("car.toml");
    fs::write(&config, vehicle_only_config(Car::Paper)).unwrap();
    let (ok, stdout, stderr) = calibrate(&log, &config);
    assert!(!ok, "a straight drive calibrated: {stdout}");
    assert!(stdout.is_empty(), "{stdout}");
    assert!(
        stderr.contains("straight.log") && stderr.contains("not enough excitation"),
        "{stderr}"
    );
}

/// `frictiond run --state-dir DIR` with a calibration of this car in DIR: it says it applies
/// it; with one of another car, or a corrupt one, it says why not and carries on. No bus is
/// needed for that: the daemon keeps retrying the missing interface until SIGTERM.
#[test]
fn the_daemon_applies_a_stored_calibration_and_ignores_a_foreign_one() {
    use frictiond::calibration_store::{self, LearntFor, LearntKeys, StoredCalibration};
    use std::time::Duration;
    use support::process::Process;

    let dir = temp_dir();
    let config = dir.path().join("car.toml");
    let text = vehicle_only_config(Car::Hatchback);
    fs::write(&config, &text).unwrap();
    let vehicle = frictiond::config::Config::parse(&text).unwrap().vehicle;
    let state = dir.path().join("state");
    fs::create_dir(&state).unwrap();
    let keys = LearntKeys {
        steering_ratio: 14.45,
        tire_stiffness_front: 75_000.0,
        tire_stiffness_rear: 56_000.0,
        steering_ratio_sigma: 0.05,
        tire_stiffness_front_sigma: 800.0,
        tire_stiffness_rear_sigma: 450.0,
        samples: 8000,
    };
    let run = |expect: &str| {
        let mut daemon = Process::spawn(
            frictiond()
                .args(["run", "--interface", "frictiond-none0", "--config"])
                .arg(&config)
                .arg("--state-dir")
                .arg(&state)
                .stderr(std::process::Stdio::piped()),
        );
        daemon.wait_for_stderr(expect, Duration::from_secs(20));
        daemon.terminate(Duration::from_secs(5));
        daemon.stderr_text()
    };

    let mine = StoredCalibration {
        version: calibration_store::VERSION,
        learnt_for: LearntFor::of(&vehicle),
        vehicle: keys,
    };
    calibration_store::save(&state, &mine).unwrap();
    let log = run("calibration loaded");
    assert!(log.contains("tire_stiffness_front=75000"), "{log}");

    let other = StoredCalibration {
        learnt_for: LearntFor::of(&Car::Suv.truth().vehicle),
        ..mine
    };
    calibration_store::save(&state, &other).unwrap();
    let log = run("learnt for another [vehicle]");
    assert!(!log.contains("calibration loaded"), "{log}");

    fs::write(
        state.join(calibration_store::FILE_NAME),
        "version = 1\nvehicle = 3\n",
    )
    .unwrap();
    run("not a calibration file");
}
