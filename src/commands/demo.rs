//! `frictiond demo`: the main job on a working default, with nothing to set up. Simulates the
//! paper's friction-step drive, writes it as CAN traffic of dbc/frictiond.dbc, replays that
//! log through the gateway (the daemon's pipeline), and plots μ against the truth.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use frictiond::can::log::{micros, write_frame};
use frictiond::config::Config;
use frictiond::gateway::{self, pipeline::Pipeline};
use frictiond::sim::can_frames::{LOG_EPOCH, LOG_INTERFACE, write_candump};
use frictiond::sim::scenario::Overrides;
use frictiond::sim::vehicle::TruthParams;
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use frictiond::trace::{EstimateRow, write_rows};

/// The example config, built in; its DBC is the built-in project DBC.
const EXAMPLE_CONFIG: &str = include_str!("../../examples/frictiond.toml");

#[derive(clap::Args)]
pub struct Args {
    /// Folder for drive.csv, drive.log, estimate.csv, friction.log and mu.svg.
    #[arg(long, default_value = "frictiond-demo")]
    out: PathBuf,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let out: &Path = &a.out;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let path = |name: &str| -> PathBuf { out.join(name) };
    let config = Config::parse(EXAMPLE_CONFIG).context("built-in config")?;
    let db = gateway::project_database();

    let scenario = Scenario::new(ScenarioKind::MuSteps, &Overrides::default());
    let truth = TruthParams::default();
    let samples = simulate(&scenario, &truth, &SensorModel::default());
    let drive_csv = path("drive.csv");
    write_rows(&drive_csv, super::create(&drive_csv)?, &samples)?;
    let drive_log = path("drive.log");
    let mut w = super::create(&drive_log)?;
    let frames = write_candump(
        db,
        &samples,
        &config.vehicle,
        LOG_EPOCH,
        LOG_INTERFACE,
        &mut w,
    )
    .with_context(|| format!("writing {}", drive_log.display()))?;
    w.flush()?;

    let mut pipeline = Pipeline::new(&config, db.clone(), None).context("built-in config")?;
    let log = std::io::BufReader::new(std::fs::File::open(&drive_log)?);
    let mut result = gateway::replay::Collect::default();
    let mut summary = gateway::replay::ReplaySummary::default();
    gateway::replay::replay(&mut pipeline, log, None, 0.0, &mut result, &mut summary)?;
    let friction_log = path("friction.log");
    let mut fw = super::create(&friction_log)?;
    for o in &result.outputs {
        let data = &o.data[..o.len];
        write_frame(&mut fw, micros(o.time), LOG_INTERFACE, o.id, false, data)?;
    }
    fw.flush()?;
    let estimate_csv = path("estimate.csv");
    let rows: Vec<EstimateRow> = result.estimates.iter().map(EstimateRow::from).collect();
    write_rows(&estimate_csv, super::create(&estimate_csv)?, &rows)?;
    let truth_points: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.mu_true.map(|m| (s.t + LOG_EPOCH, m)))
        .collect();
    let plot = path("mu.svg");
    std::fs::write(
        &plot,
        frictiond::plot::mu_over_time(&result.estimates, Some(&truth_points)),
    )?;

    // How close the valid estimates came to the truth at the same instant.
    let mut errors = Vec::new();
    for e in result.estimates.iter().filter(|e| e.valid) {
        let t = e.t - LOG_EPOCH;
        let i = samples.partition_point(|s| s.t < t).min(samples.len() - 1);
        if let Some(m) = samples[i].mu_true {
            errors.push((e.mu - m).abs());
        }
    }
    let mae = errors.iter().sum::<f64>() / errors.len().max(1) as f64;
    let mut stdout = std::io::stdout().lock();
    writeln!(
        stdout,
        "simulated {} ({:.0} s, road 0.8 -> 0.5 -> 0.3 -> 0.6): {} CAN frames in {}",
        scenario.kind,
        scenario.duration,
        frames,
        drive_log.display()
    )?;
    writeln!(
        stdout,
        "replayed through the gateway: {} estimator steps, {:.0} % valid, mean |error| {:.4} \
         over the valid ones; {} output frames (FRICTION_ESTIMATE and FRICTION_BOUNDS) in {}",
        result.estimates.len(),
        100.0 * errors.len() as f64 / result.estimates.len().max(1) as f64,
        mae,
        result.outputs.len(),
        friction_log.display()
    )?;
    writeln!(
        stdout,
        "plot: {}; estimates: {}; sensor samples and truth: {}",
        plot.display(),
        estimate_csv.display(),
        drive_csv.display()
    )?;
    Ok(())
}
