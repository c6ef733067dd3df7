//! The `frictiond` command line. Each subcommand lives in its own file under `commands/`, with
//! its arguments as an `Args` struct.
//!
//! Errors are printed once, here, as `frictiond: FILE:LINE: what`; the library's errors are
//! typed, and the commands add the file. A closed stdout (`frictiond decode … | head`) is not
//! an error: the command stops quietly and exits 0, as `cat` and ripgrep do.

mod commands;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Road friction estimation on the CAN bus: the hierarchical S-MHE + inverse tire model method.
#[derive(Parser)]
#[command(version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job on its default: simulate a drive on a road whose friction steps, replay it
    /// as CAN traffic through the gateway, and plot μ against the truth.
    Demo(commands::demo::Args),
    /// Simulate a drive on the truth model and write its sensor samples (and truth) as CSV.
    Simulate(commands::simulate::Args),
    /// Run an estimator over a CSV of sensor samples.
    Estimate(commands::estimate::Args),
    /// Run the gateway on the configured SocketCAN interface until SIGTERM.
    Run(commands::RunArgs),
    /// Replay a candump log through the gateway pipeline, on the log's timestamps.
    Replay(commands::replay::Args),
    /// Print each frame's signals, decoded with frictiond's codec.
    Decode(commands::decode::Args),
    /// Learn the axles' cornering stiffness and the steering ratio from candump logs of
    /// ordinary driving, and print them as TOML keys to merge into the config.
    Calibrate(commands::calibrate::Args),
    /// Validate a config against its DBC and print the resolved mapping.
    Check(commands::check::Args),
    /// Run the paper's tests with both methods and print the results beside the paper's.
    Reproduce(commands::reproduce::Args),
    /// Build the fleet's friction map from the cars' uplink records (an MQTT 5 shared
    /// subscription), as GeoJSON and SVG.
    Map(commands::map::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Demo(a) => commands::demo::run(a),
        Command::Simulate(a) => commands::simulate::run(a),
        Command::Estimate(a) => commands::estimate::run(a),
        Command::Reproduce(a) => commands::reproduce::run(a),
        Command::Run(a) => commands::run::run(a),
        Command::Replay(a) => commands::replay::run(a),
        Command::Decode(a) => commands::decode::run(a),
        Command::Check(a) => commands::check::run(a),
        Command::Calibrate(a) => commands::calibrate::run(a),
        Command::Map(a) => commands::map::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("frictiond: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// True when the error comes from writing to a pipe whose reader has gone.
fn is_broken_pipe(e: &anyhow::Error) -> bool {
    let broken = |io: &std::io::Error| io.kind() == std::io::ErrorKind::BrokenPipe;
    e.chain().any(|cause| {
        // The csv crate keeps the I/O error inside its own, not as a source.
        cause.downcast_ref::<std::io::Error>().is_some_and(broken)
            || cause
                .downcast_ref::<csv::Error>()
                .is_some_and(|c| matches!(c.kind(), csv::ErrorKind::Io(io) if broken(io)))
    })
}
