//! `frictiond replay`: a candump log through the daemon's pipeline, on the log's timestamps.

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::PathBuf;

use anyhow::Context;
use frictiond::trace::{EstimateRow, write_rows};

#[derive(clap::Args)]
pub struct Args {
    /// A candump log (`candump -l` / `-L` format; anything canplayer plays).
    log: PathBuf,
    /// The TOML config: [can] dbc, [inputs], [output], [vehicle], [tire].
    #[arg(long)]
    config: PathBuf,
    /// Use frames from this interface name of the log (default: the config's can.interface;
    /// `any` for all).
    #[arg(long)]
    interface: Option<String>,
    /// Write one row per estimator step: t,mu,mu_front,mu_rear,valid,confidence,fy_front,fy_rear.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the FRICTION_ESTIMATE frames as a candump log.
    #[arg(long)]
    candump_out: Option<PathBuf>,
    /// Write an SVG plot of μ over time, valid periods shaded.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// A CSV with t and mu_true columns (from `simulate`) to draw in the plot.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Print the summary as one JSON object on stdout.
    #[arg(long)]
    json: bool,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let (config, mut pipeline) = super::load_gateway(&a.config)?;
    let default_iface = config.can.as_ref().map(|c| c.interface.clone());
    let iface = match a.interface.as_deref() {
        Some("any") => None,
        Some(i) => Some(i.to_string()),
        None => default_iface,
    };
    let log = File::open(&a.log).with_context(|| format!("cannot open {}", a.log.display()))?;
    let mut candump = a
        .candump_out
        .as_ref()
        .map(|p| super::create(p))
        .transpose()?;
    let out_iface = config
        .can
        .as_ref()
        .map(|c| c.interface.clone())
        .unwrap_or_else(|| "can0".into());
    let result = frictiond::gateway::replay::replay(
        &mut pipeline,
        BufReader::new(log),
        iface.as_deref(),
        candump
            .as_mut()
            .map(|w| (w as &mut dyn Write, out_iface.as_str())),
    )
    .with_context(|| format!("reading {}", a.log.display()))?;
    if let Some(mut w) = candump {
        w.flush()?;
    }
    if let Some(path) = &a.csv {
        let rows: Vec<EstimateRow> = result.estimates.iter().map(EstimateRow::from).collect();
        write_rows(path, super::create(path)?, &rows)?;
    }
    if let Some(path) = &a.plot {
        let truth = a.truth.as_deref().map(super::read_truth).transpose()?;
        let svg = frictiond::plot::mu_over_time(&result.estimates, truth.as_deref());
        std::fs::write(path, svg).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let c = &result.counts;
    let valid = result.estimates.iter().filter(|e| e.valid).count();
    let share = valid as f64 / result.estimates.len().max(1) as f64;
    if a.json {
        let out = serde_json::json!({
            "counts": c,
            "steps": result.estimates.len(),
            "valid_steps": valid,
            "output_frames": result.outputs.len(),
        });
        println!("{out}");
    }
    eprintln!(
        "frictiond: replay of {}: {} lines: {} decoded, {} ignored (unmapped IDs, other \
         interfaces, remote/error frames, non-frame lines), {} rejected",
        a.log.display(),
        c.lines,
        c.decoded,
        c.ignored,
        c.rejected
    );
    for (line, why) in &c.first_rejections {
        eprintln!("frictiond:   {}:{line}: {why}", a.log.display());
    }
    if c.rejected as usize > c.first_rejections.len() {
        eprintln!(
            "frictiond:   … and {} more rejected lines",
            c.rejected as usize - c.first_rejections.len()
        );
    }
    eprintln!(
        "frictiond: {} estimator steps, {} valid ({:.1} %), {} output frames",
        result.estimates.len(),
        valid,
        100.0 * share,
        result.outputs.len()
    );
    debug_assert!(c.add_up());
    Ok(())
}
