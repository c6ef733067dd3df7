//! `frictiond simulate`: a drive on the truth model, written as sensor samples.

use std::path::PathBuf;

use anyhow::Context;
use frictiond::sim::can_frames::{LOG_EPOCH, LOG_INTERFACE, write_candump};
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Steering};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use frictiond::trace::write_rows;

#[derive(clap::Args)]
pub struct Args {
    /// Which of the paper's tests to drive.
    #[arg(long, value_enum)]
    scenario: ScenarioKind,
    /// Peak front-wheel (road-wheel) steering angle, degrees (negative: to the right).
    #[arg(long, allow_negative_numbers = true)]
    steer_deg: Option<f64>,
    #[arg(long, allow_negative_numbers = true)]
    speed_kph: Option<f64>,
    /// Uniform road friction (replaces the scenario's road).
    #[arg(long, allow_negative_numbers = true)]
    mu: Option<f64>,
    /// Seconds.
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// The braking (`brake`, `abs`) or the acceleration (`accelerate`) asked for, in g.
    #[arg(long, allow_negative_numbers = true)]
    accel_g: Option<f64>,
    /// The road's grade all along it, per cent (rise over run × 100, positive uphill; within
    /// ±30).
    #[arg(long, allow_negative_numbers = true)]
    grade_pct: Option<f64>,
    /// The road's bank (cross slope) all along it, per cent (positive where it falls to the
    /// left, banking a left curve into the turn; within ±30).
    #[arg(long, allow_negative_numbers = true)]
    bank_pct: Option<f64>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Ideal sensors: no noise, bias or quantization.
    #[arg(long)]
    no_noise: bool,
    /// Accelerometers fixed to the body, tilting with its roll and pitch (as a production
    /// ESC cluster is), instead of at the CG in the road's plane.
    #[arg(long)]
    imu_on_body: bool,
    /// A CSV of `t,steer_deg` points (front-wheel angle) replacing the scenario's steering.
    #[arg(long)]
    steer_profile: Option<PathBuf>,
    /// Which simulated car drives.
    #[arg(long, value_enum, default_value_t = Car::Paper)]
    vehicle: Car,
    /// TOML with [vehicle] and [tire] tables that replace the car's vehicle and (lateral)
    /// tire parameters in the truth model.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Where to write the samples.
    #[arg(long, required_unless_present = "candump")]
    csv: Option<PathBuf>,
    /// Also (or instead) write the sensor signals as CAN frames of dbc/frictiond.dbc, at each
    /// message's rate, as a candump log that canplayer can play.
    #[arg(long)]
    candump: Option<PathBuf>,
    /// Interface name written into the candump log.
    #[arg(long, default_value = LOG_INTERFACE)]
    can_interface: String,
}

#[derive(serde::Deserialize)]
struct ProfilePoint {
    t: f64,
    steer_deg: f64,
}

fn read_profile(path: &std::path::Path) -> anyhow::Result<Steering> {
    let mut reader =
        csv::Reader::from_path(path).with_context(|| format!("cannot read {}", path.display()))?;
    let headers = (reader.headers())
        .with_context(|| format!("{}:1", path.display()))?
        .clone();
    let mut points = Vec::new();
    let mut record = csv::StringRecord::new();
    // Each error names the row's own line (blank lines are skipped, so not its index + 2).
    while reader
        .read_record(&mut record)
        .with_context(|| format!("reading {}", path.display()))?
    {
        let line = record.position().map_or(0, |p| p.line());
        let p: ProfilePoint = (record.deserialize(Some(&headers)))
            .with_context(|| format!("{}:{line}", path.display()))?;
        anyhow::ensure!(
            p.t.is_finite() && p.steer_deg.is_finite(),
            "{}:{line}: values must be finite",
            path.display(),
        );
        if let Some(&(last, _)) = points.last() {
            anyhow::ensure!(p.t > last, "{}:{line}: t must increase", path.display());
        }
        points.push((p.t, p.steer_deg.to_radians()));
    }
    anyhow::ensure!(!points.is_empty(), "{}: no points", path.display());
    Ok(Steering::Scripted(points))
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    if let Some(steer) = a.steer_deg {
        anyhow::ensure!(
            steer.is_finite() && steer.abs() <= 45.0,
            "--steer-deg must be within ±45° (a front-wheel angle)"
        );
    }
    for input in [&a.steer_profile, &a.config].into_iter().flatten() {
        for (output, flag) in [(&a.csv, "--csv"), (&a.candump, "--candump")] {
            if let Some(output) = output {
                super::refuse_overwriting(input, output, flag)?;
            }
        }
    }
    let config = super::load_config(a.config.as_deref())?;
    let overrides = Overrides {
        steer_deg: a.steer_deg,
        speed_kph: a.speed_kph,
        mu: a.mu,
        duration: a.duration,
        steering: a.steer_profile.as_deref().map(read_profile).transpose()?,
        accel_g: a.accel_g,
        grade_pct: a.grade_pct,
        bank_pct: a.bank_pct,
    };
    for (slope, flag) in [(a.grade_pct, "--grade-pct"), (a.bank_pct, "--bank-pct")] {
        if let Some(pct) = slope {
            anyhow::ensure!(
                pct.is_finite() && pct.abs() <= 30.0,
                "{flag} must be within ±30 (per cent)"
            );
        }
    }
    if let Some(g) = a.accel_g {
        anyhow::ensure!(
            g.is_finite() && g > 0.0 && g <= 1.5,
            "--accel-g must be in (0, 1.5]"
        );
    }
    if let Some(d) = a.duration {
        anyhow::ensure!(
            d.is_finite() && d > 0.0 && d <= 36_000.0,
            "--duration must be in (0, 36000] s"
        );
    }
    if let Some(v) = a.speed_kph {
        anyhow::ensure!(
            v.is_finite() && v > 0.0 && v < 300.0,
            "--speed-kph must be in (0, 300)"
        );
    }
    if let Some(mu) = a.mu {
        anyhow::ensure!(
            mu.is_finite() && mu > 0.0 && mu <= 2.0,
            "--mu must be in (0, 2]"
        );
    }
    let scenario = Scenario::new(a.scenario, &overrides);
    let mut truth = a.vehicle.truth();
    if a.config.is_some() {
        truth.vehicle = config.vehicle.clone();
        for tire in truth.tires.iter_mut() {
            tire.lateral = config.tire_params();
        }
    }
    let sensors = SensorModel {
        enabled: !a.no_noise,
        seed: a.seed,
        wheel_speeds: true,
        imu_on_body: a.imu_on_body,
        ..Default::default()
    };
    anyhow::ensure!(
        (sensors.rate - 100.0).abs() < 1e-9,
        "the candump encoding assumes 100 Hz sensors"
    );
    let samples = simulate(&scenario, &truth, &sensors);
    if let Some(csv) = &a.csv {
        write_rows(csv, super::create(csv)?, &samples)?;
        eprintln!(
            "frictiond: simulated {} on the {} car ({:.1} s, {} samples) into {}",
            scenario.kind,
            a.vehicle,
            scenario.duration,
            samples.len(),
            csv.display()
        );
    }
    if let Some(path) = &a.candump {
        let db = frictiond::gateway::project_database();
        let mut out = super::create(path)?;
        let frames = write_candump(
            db,
            &samples,
            &truth.vehicle,
            LOG_EPOCH,
            &a.can_interface,
            &mut out,
        )
        .with_context(|| format!("writing {}", path.display()))?;
        std::io::Write::flush(&mut out)?;
        eprintln!("frictiond: wrote {frames} frames into {}", path.display());
    }
    Ok(())
}
