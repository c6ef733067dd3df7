//! `frictiond estimate`: an estimator over a CSV of sensor samples.

use std::fs::File;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use frictiond::estimator::{self, Method};
use frictiond::sim::cars::Car;
use frictiond::trace::{EstimateRow, SensorSample, read_samples_with_lines, write_rows};

#[derive(clap::Args)]
pub struct Args {
    /// CSV with columns t,speed,steer,yaw_rate,ay,ax (truth columns optional).
    input: PathBuf,
    #[arg(long, value_enum, default_value_t = Method::Hierarchical)]
    method: Method,
    /// Estimate with this simulated car's own vehicle and tire parameters, drag and rolling
    /// resistance included, as its config would give them (the car `frictiond simulate
    /// --vehicle` drove).
    #[arg(long, value_enum, default_value_t = Car::Paper)]
    vehicle: Car,
    /// TOML with [vehicle] and [tire] tables; replaces the car's parameters.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The accelerometer signals are a body-fixed IMU's, tilting with the body's roll and
    /// pitch (as `frictiond simulate --imu-on-body` writes them): level them with the car's
    /// roll and pitch gradients (sets `[vehicle] imu_on_body`).
    #[arg(long)]
    imu_on_body: bool,
    /// Where to write t,mu,mu_lower,mu_upper,mu_front,mu_rear,valid,confidence,fy_front,fy_rear.
    #[arg(long)]
    csv: PathBuf,
    /// Print one JSON object with the step count and per-step compute time.
    #[arg(long)]
    stats: bool,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let (input, method, csv) = (&a.input, a.method, &a.csv);
    super::refuse_overwriting(input, csv, "--csv")?;
    if let Some(config) = &a.config {
        super::refuse_overwriting(config, csv, "--csv")?;
    }
    let mut params = match &a.config {
        Some(path) => super::load_config(Some(path))?.estimator_params(),
        None => a.vehicle.truth().estimator_params_with_resistance(),
    };
    params.vehicle.imu_on_body |= a.imu_on_body;
    params
        .vehicle
        .validate()
        .map_err(|e| anyhow::anyhow!("--imu-on-body: {e}"))?;
    let file = File::open(input).with_context(|| format!("cannot open {}", input.display()))?;
    let samples = read_samples_with_lines(input, std::io::BufReader::new(file))?;
    let mut est = estimator::build(method, params);
    let mut rows = Vec::with_capacity(samples.len());
    let mut times = Vec::with_capacity(samples.len());
    let mut previous_t = None;
    for (_, s) in &samples {
        let m = s.measurement();
        let start = Instant::now();
        let e = est.step(&m);
        // A repeat of the time before is passed over, not a step: not timed.
        if previous_t != Some(m.t) {
            times.push(start.elapsed().as_nanos() as u64);
        }
        previous_t = Some(m.t);
        rows.push(EstimateRow::from(&e));
    }
    write_rows(csv, super::create(csv)?, &rows)?;
    report_out_of_order(input, &samples);
    if a.stats {
        times.sort_unstable();
        let pick = |q: f64| {
            times
                .get(((times.len() as f64 - 1.0) * q).round() as usize)
                .copied()
        };
        // The mean is what a whole drive costs a step; the median hides the excited steps.
        let mean = (!times.is_empty())
            .then(|| times.iter().sum::<u64>() as f64 / times.len() as f64)
            .map(|m| m.round() as u64);
        let out = serde_json::json!({
            "method": format!("{method:?}").to_lowercase(),
            "steps": times.len(),
            "mean_ns": mean,
            "median_ns": pick(0.5),
            "p99_ns": pick(0.99),
        });
        writeln!(std::io::stdout().lock(), "{out}")?;
    }
    Ok(())
}

/// Says on stderr how many samples came at the time of the one before (passed over: the
/// estimate at that time stands) and before it (each a restart, the gap's length unknown),
/// with the line of the first of each.
fn report_out_of_order(input: &std::path::Path, samples: &[(u64, SensorSample)]) {
    let mut repeated = (0, 0);
    let mut backwards = (0, 0);
    for pair in samples.windows(2) {
        let ((_, before), (line, s)) = (&pair[0], &pair[1]);
        let count = |(n, first): (usize, u64)| (n + 1, if n == 0 { *line } else { first });
        if s.t == before.t {
            repeated = count(repeated);
        } else if s.t < before.t {
            backwards = count(backwards);
        }
    }
    let name = input.display();
    if repeated.0 > 0 {
        eprintln!(
            "frictiond: {name}: {} at the time of the one before (the first on line {}) passed over: the estimate at that time stands",
            samples_counted(repeated.0),
            repeated.1
        );
    }
    if backwards.0 > 0 {
        eprintln!(
            "frictiond: {name}: {} earlier than the one before (the first on line {}): the estimator restarts at each",
            samples_counted(backwards.0),
            backwards.1
        );
    }
}

fn samples_counted(n: usize) -> String {
    if n == 1 {
        "1 sample".to_string()
    } else {
        format!("{n} samples")
    }
}
