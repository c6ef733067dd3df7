//! `frictiond calibrate LOG… --config FILE`: the linear-range learning of
//! [`frictiond::estimator::calibration`] over recorded drives, printed as the `[vehicle]` keys
//! that, merged into the config, give the calibrated estimator.
//!
//! The TOML goes to stdout and everything said about it to stderr; its keys go into the
//! config's `[vehicle]` table (replacing `steering_ratio`). A drive that does not excite the car enough to pin
//! every value down to [`REQUIRED_SHARE`] says what it lacks and exits 1.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use frictiond::calibration_store::LearntKeys;
use frictiond::can::log::{LogLine, parse_line};
use frictiond::estimator::Estimate;
use frictiond::estimator::calibration::{Calibration, CalibrationTuning};
use frictiond::gateway::pipeline::OutputFrame;
use frictiond::gateway::replay::{ReplaySink, ReplaySummary, replay};

/// Every learnt value must be known to this share of itself (one standard deviation).
pub const REQUIRED_SHARE: f64 = 0.03;

#[derive(clap::Args)]
pub struct Args {
    /// candump logs of ordinary driving with some bends or lane changes (below 0.2 g).
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// The car's config: [can] dbc, [inputs], [vehicle] (mass, yaw_inertia, lf, lr,
    /// steering_ratio as well as they are known).
    #[arg(long)]
    config: PathBuf,
    /// Use frames from this interface name of the logs (default: the config's
    /// can.interface; `any` for all).
    #[arg(long)]
    interface: Option<String>,
}

/// The estimates are not what this is about.
struct Discard;

impl ReplaySink for Discard {
    fn estimate(&mut self, _: &Estimate) -> io::Result<()> {
        Ok(())
    }
    fn output(&mut self, _: &OutputFrame) -> io::Result<()> {
        Ok(())
    }
}

/// The timestamp of the log's first frame, as written (None if it has none), and the lines
/// read to find it, which the replay then reads first: the log is read once, so a pipe
/// (`<(zcat drive.log.gz)`) loses nothing.
fn first_frame_time(
    log: &Path,
    reader: &mut impl BufRead,
) -> anyhow::Result<(Option<f64>, Vec<u8>)> {
    let mut read = Vec::new();
    loop {
        let start = read.len();
        let n = (reader.read_until(b'\n', &mut read))
            .with_context(|| format!("reading {}", log.display()))?;
        if n == 0 {
            return Ok((None, read));
        }
        // A line that does not parse is the replay's to report.
        if let Ok(text) = std::str::from_utf8(&read[start..])
            && let Ok(LogLine::Frame(frame)) = parse_line(text.trim_end())
        {
            return Ok((Some(frame.time), read));
        }
    }
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    let (config, mut pipeline) = super::load_gateway(&a.config)?;
    pipeline.enable_calibration(config.estimator_params(), CalibrationTuning::default());
    let iface = match a.interface.as_deref() {
        Some("any") => None,
        Some(i) => Some(i.to_string()),
        None => config.can.as_ref().map(|c| c.interface.clone()),
    };
    let mut summary = ReplaySummary::default();
    // Each log after the one before, 10 s after its end: a gap that restarts the dynamic
    // states, whenever the logs were recorded.
    let mut next_start = None;
    for log in &a.logs {
        let file = File::open(log).with_context(|| format!("cannot open {}", log.display()))?;
        let mut reader = BufReader::new(file);
        let (first, head) = first_frame_time(log, &mut reader)?;
        let offset = match (next_start, first) {
            (Some(start), Some(first)) => start - first,
            _ => 0.0,
        };
        replay(
            &mut pipeline,
            BufReader::new(io::Cursor::new(head).chain(reader)),
            iface.as_deref(),
            offset,
            &mut Discard,
            &mut summary,
        )
        .with_context(|| format!("reading {}", log.display()))?;
        if let Some(last) = summary.last_time {
            next_start = Some(last + 10.0);
        }
    }
    let logs = a
        .logs
        .iter()
        .map(|p| p.display().to_string())
        .collect::<Vec<_>>()
        .join(", ");
    let samples = pipeline.calibration_samples();
    let c = &summary.counts;
    eprintln!(
        "frictiond: calibrate: {logs}: {} lines, {} decoded, {} rejected; {} estimator steps, \
         {samples} in the linear range",
        c.lines, c.decoded, c.rejected, summary.steps
    );
    let Some(cal) = pipeline
        .calibration()
        .filter(|cal| cal.is_converged(REQUIRED_SHARE))
    else {
        anyhow::bail!(
            "{logs}: not enough excitation to learn from ({samples} linear-range samples{}): \
             drive bends or lane changes between 0.03 and 0.2 g at 30 km/h or more, \
             left and right, for a few minutes",
            pipeline
                .calibration()
                .map(|cal| format!("; {}", uncertainty(&cal)))
                .unwrap_or_default()
        );
    };
    eprintln!("frictiond: calibrate: {}", uncertainty(&cal));
    if config.tire.is_none() {
        eprintln!(
            "frictiond: calibrate: {} has no [tire] table: the generic tire takes this \
             stiffness (its peak friction ratio, which no linear-range drive shows, is taken as 0.97 at the nominal load: a tire that differs reads μ off by as much)",
            a.config.display()
        );
    }
    let keys = LearntKeys::from(&cal);
    let mut out = io::stdout().lock();
    writeln!(
        out,
        "# frictiond calibrate: learnt from {logs} ({samples} linear-range samples).\n\
         # Merge into {}: these keys replace the config's own.\n\
         [vehicle]\n\
         steering_ratio = {:.3}  # ± {:.3}\n\
         tire_stiffness_front = {:.0}  # N/rad, ± {:.0}\n\
         tire_stiffness_rear = {:.0}  # N/rad, ± {:.0}",
        a.config.display(),
        keys.steering_ratio,
        keys.steering_ratio_sigma,
        keys.tire_stiffness_front,
        keys.tire_stiffness_front_sigma,
        keys.tire_stiffness_rear,
        keys.tire_stiffness_rear_sigma,
    )?;
    Ok(())
}

fn uncertainty(c: &Calibration) -> String {
    format!(
        "steering ratio {:.2} ± {:.1} %, front stiffness {:.0} N/rad ± {:.1} %, rear {:.0} \
         N/rad ± {:.1} % (needed: {:.0} %)",
        c.steering_ratio,
        100.0 * c.steering_ratio_sigma / c.steering_ratio,
        c.stiffness.front,
        100.0 * c.stiffness_sigma.front / c.stiffness.front,
        c.stiffness.rear,
        100.0 * c.stiffness_sigma.rear / c.stiffness.rear,
        100.0 * REQUIRED_SHARE
    )
}
