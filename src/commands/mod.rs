//! Subcommand implementations: argument handling and I/O around the library.

pub mod check;
pub mod decode;
pub mod demo;
pub mod estimate;
pub mod replay;
pub mod reproduce;
pub mod run;
pub mod simulate;

use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use anyhow::Context;
use frictiond::config::Config;

/// The config file, or the paper's defaults.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<Config> {
    Ok(match path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    })
}

pub fn create(path: &Path) -> anyhow::Result<BufWriter<File>> {
    let f = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
    Ok(BufWriter::new(f))
}

/// The config, its DBC(s) and the pipeline built from them: what `run`, `replay` and `check`
/// start from. Every error names the file.
pub fn load_gateway(
    config_path: &Path,
) -> anyhow::Result<(Config, frictiond::gateway::pipeline::Pipeline)> {
    use frictiond::can::dbc::Database;
    let config = Config::load(config_path)?;
    let dbc = config.dbc_path(config_path).ok_or_else(|| {
        anyhow::anyhow!(
            "{}: a [can] table with interface and dbc is needed",
            config_path.display()
        )
    })?;
    let db = Database::load(&dbc)?;
    let output_db = config
        .output_dbc_path(config_path)
        .map(|p| Database::load(&p))
        .transpose()?;
    let pipeline = frictiond::gateway::pipeline::Pipeline::new(&config, db, output_db.as_ref())
        .map_err(|e| anyhow::anyhow!("{}: {e}", config_path.display()))?;
    Ok((config, pipeline))
}

/// `(t, mu_true)` from a `simulate` CSV.
pub fn read_truth(path: &Path) -> anyhow::Result<Vec<(f64, f64)>> {
    let file = File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let samples = frictiond::trace::read_samples(path, std::io::BufReader::new(file))?;
    let truth: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.mu_true.map(|m| (s.t, m)))
        .collect();
    anyhow::ensure!(!truth.is_empty(), "{}: no mu_true column", path.display());
    Ok(truth)
}
