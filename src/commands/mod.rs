//! Subcommand implementations: argument handling and I/O around the library.

pub mod estimate;
pub mod reproduce;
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
