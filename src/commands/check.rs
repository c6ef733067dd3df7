//! `frictiond check`: validates a config against its DBC and prints the resolved mapping, with
//! every value that is not written in the config but taken from a default or the DBC said so.

use std::io::Write;
use std::path::PathBuf;

use frictiond::config::{ChecksumAlgorithm, Combine, InputSignal, MessageCheck};
use frictiond::gateway::integrity::mqb_data_ids;
use frictiond::gateway::pipeline::{Quantity, input_unit};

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
    let quantities = Quantity::ALL.iter().chain(&Quantity::WHEEL_SPEEDS);
    for (quantity, input) in quantities.filter_map(|&q| {
        let name = q.config_name();
        let (_, input) = config.inputs.iter().find(|(n, _)| *n == name)?;
        Some((q, input))
    }) {
        let (_, m) = db
            .message_by_name(&input.message)
            .expect("resolved by the pipeline");
        let (unit, from_dbc) = input_unit(m, input, quantity)?;
        writeln!(
            out,
            "input {}: {m} {} unit {}{} sign {:+}{}{} scale {} timeout {} ms",
            quantity.config_name(),
            signals(input),
            unit.name(),
            if from_dbc { " (from the DBC)" } else { "" },
            input.sign,
            match &input.sign_signal {
                Some(s) => format!(" sign_signal {s} (1 negates)"),
                None => String::new(),
            },
            match (&input.qualifier, input.qualifier_valid) {
                (Some(q), Some(v)) => format!(" qualifier {q} (valid when {v})"),
                _ => String::new(),
            },
            input.scale,
            input.timeout_ms
        )?;
    }
    for c in &config.checks {
        writeln!(out, "{}", describe_check(c, db))?;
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

/// `signals A+B (sum)`, or `signal A` for one.
fn signals(input: &InputSignal) -> String {
    match input.signals.as_slice() {
        [one] => format!("signal {one}"),
        many => format!(
            "signals {} ({})",
            many.join("+"),
            match input.combine {
                Combine::Sum => "sum",
                Combine::Mean => "mean",
            }
        ),
    }
}

/// One line per check: what is verified, how, and when it faults.
fn describe_check(c: &MessageCheck, db: &frictiond::can::dbc::Database) -> String {
    let checksum = match &c.checksum {
        None => "no checksum".to_string(),
        Some(s) => {
            let ids = match c.algorithm {
                ChecksumAlgorithm::VolkswagenMqb if c.data_ids.is_some() => {
                    " with the config's data IDs"
                }
                ChecksumAlgorithm::VolkswagenMqb
                    if db
                        .message_by_name(&c.message)
                        .and_then(|(_, m)| mqb_data_ids(m.id))
                        .is_some() =>
                {
                    " with opendbc's data IDs"
                }
                _ => "",
            };
            format!("checksum {s} ({}{ids})", c.algorithm.name())
        }
    };
    let counter = match &c.counter {
        None => "no counter".to_string(),
        Some(s) => format!("counter {s} (step up to {})", c.counter_max_step),
    };
    format!(
        "check {}: {checksum}, {counter}, fault after {} bad, recover after {} good",
        c.message, c.max_bad, c.recover_good
    )
}
