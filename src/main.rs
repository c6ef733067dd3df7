//! The `frictiond` command line. Each subcommand lives in its own file under `commands/`.

mod commands;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use frictiond::estimator::Method;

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
    Demo {
        /// Folder for drive.csv, drive.log, estimate.csv, friction.log and mu.svg.
        #[arg(long, default_value = "frictiond-demo")]
        out: PathBuf,
    },
    /// Simulate a drive on the truth model and write its sensor samples (and truth) as CSV.
    Simulate(commands::simulate::Args),
    /// Run an estimator over a CSV of sensor samples.
    Estimate {
        /// CSV with columns t,speed,steer,yaw_rate,ay,ax (truth columns optional).
        input: PathBuf,
        #[arg(long, value_enum, default_value_t = Method::Hierarchical)]
        method: Method,
        /// TOML with [vehicle] and [tire] tables.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where to write t,mu,mu_front,mu_rear,valid,confidence,fy_front,fy_rear.
        #[arg(long)]
        csv: PathBuf,
        /// Print one JSON object with the step count and per-step compute time.
        #[arg(long)]
        stats: bool,
    },
    /// Run the gateway on the configured SocketCAN interface until SIGTERM.
    Run {
        #[arg(long)]
        config: PathBuf,
        /// Override the config's can.interface.
        #[arg(long)]
        interface: Option<String>,
    },
    /// Replay a candump log through the gateway pipeline, on the log's timestamps.
    Replay(commands::replay::Args),
    /// Print each frame's signals, decoded with frictiond's codec.
    Decode(commands::decode::Args),
    /// Validate a config against its DBC and print the resolved mapping.
    Check {
        #[arg(long)]
        config: PathBuf,
    },
    /// Run the paper's tests with both methods and print the results beside the paper's.
    Reproduce {
        /// Seed of the sensor noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Turn sensor noise, bias and quantization off.
        #[arg(long)]
        no_noise: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo { out } => commands::demo::run(&out),
        Command::Simulate(args) => commands::simulate::run(&args),
        Command::Estimate {
            input,
            method,
            config,
            csv,
            stats,
        } => commands::estimate::run(&input, method, config.as_deref(), &csv, stats),
        Command::Reproduce { seed, no_noise } => commands::reproduce::run(seed, !no_noise),
        Command::Run { config, interface } => commands::run::run(&config, interface.as_deref()),
        Command::Replay(args) => commands::replay::run(&args),
        Command::Decode(args) => commands::decode::run(&args),
        Command::Check { config } => commands::check::run(&config),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("frictiond: {e:#}");
            ExitCode::FAILURE
        }
    }
}
