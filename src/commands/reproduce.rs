//! `frictiond reproduce`: the paper's tests, printed beside the paper's numbers.

use std::io::Write;

#[derive(clap::Args)]
pub struct Args {
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Turn sensor noise, bias and quantization off.
    #[arg(long)]
    no_noise: bool,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let report = frictiond::reproduce::run_all(a.seed, !a.no_noise);
    write!(std::io::stdout().lock(), "{report}")?;
    Ok(())
}
