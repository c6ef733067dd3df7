//! `frictiond check`: validates a config against its DBC and prints the resolved mapping.

use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    config: PathBuf,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let config_path = &a.config;
    let (config, pipeline) = super::load_gateway(config_path)?;
    let db = pipeline.database();
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}: ok", config_path.display())?;
    if let Some(can) = &config.can {
        writeln!(out, "interface: {}", can.interface)?;
    }
    writeln!(
        out,
        "estimator: {:?} at {} Hz",
        config.estimator.method, config.estimator.rate_hz
    )?;
    for (name, input) in config.inputs.iter() {
        let (_, m) = db
            .message_by_name(&input.message)
            .expect("resolved by the pipeline");
        writeln!(
            out,
            "input {name}: {m} signals {} ({:?}) unit {:?} sign {:+} scale {} timeout {} ms",
            input.signals.join("+"),
            input.combine,
            input.unit,
            input.sign,
            input.scale,
            input.timeout_ms
        )?;
    }
    for c in &config.checks {
        writeln!(
            out,
            "check {}: checksum {} ({:?}), counter {} (step up to {}), fault after {} bad, recover after {} good",
            c.message,
            c.checksum.as_deref().unwrap_or("none"),
            c.algorithm,
            c.counter.as_deref().unwrap_or("none"),
            c.counter_max_step,
            c.max_bad,
            c.recover_good
        )?;
    }
    writeln!(
        out,
        "output: {} as 0x{:03X} every {} ms",
        config.output.message,
        pipeline.output_id(),
        config.output.period_ms
    )?;
    Ok(())
}
