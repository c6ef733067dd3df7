//! `frictiond estimate`: an estimator over a CSV of sensor samples.

use std::fs::File;
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use frictiond::estimator::{self, Method};
use frictiond::trace::{EstimateRow, read_samples, write_rows};

pub fn run(
    input: &Path,
    method: Method,
    config: Option<&Path>,
    csv: &Path,
    stats: bool,
) -> anyhow::Result<()> {
    let config = super::load_config(config)?;
    let file = File::open(input).with_context(|| format!("cannot open {}", input.display()))?;
    let samples = read_samples(input, std::io::BufReader::new(file))?;
    let mut est = estimator::build(method, config.estimator_params());
    let mut rows = Vec::with_capacity(samples.len());
    let mut times = Vec::with_capacity(samples.len());
    for s in &samples {
        let m = s.measurement();
        let start = Instant::now();
        let e = est.step(&m);
        times.push(start.elapsed().as_nanos() as u64);
        rows.push(EstimateRow::from(&e));
    }
    write_rows(csv, super::create(csv)?, &rows)?;
    if stats {
        times.sort_unstable();
        let pick = |q: f64| {
            times
                .get(((times.len() as f64 - 1.0) * q).round() as usize)
                .copied()
        };
        let out = serde_json::json!({
            "method": format!("{method:?}").to_lowercase(),
            "steps": times.len(),
            "median_ns": pick(0.5),
            "p99_ns": pick(0.99),
        });
        println!("{out}");
    }
    Ok(())
}
