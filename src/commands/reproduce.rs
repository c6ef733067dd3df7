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
    /// Sensor seeds of the availability and bounds table (every scenario on every car, both
    /// ways, for each); 0 leaves the table out.
    #[arg(long, default_value_t = 4)]
    availability_seeds: u64,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let report = frictiond::reproduce::run_all(a.seed, !a.no_noise);
    write!(std::io::stdout().lock(), "{report}")?;
    if a.availability_seeds > 0 {
        let cars = frictiond::sim::cars::Car::ALL;
        let availability = frictiond::availability::measure(&cars, a.availability_seeds);
        write!(std::io::stdout().lock(), "\n{availability}")?;
    }
    Ok(())
}
