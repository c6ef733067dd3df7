//! Replay of a candump log through the same pipeline as the daemon, on the log's timestamps.

use std::io::{self, BufRead, IsTerminal, Write};

use crate::can::log::{FrameKind, LogCounts, LogLine, parse_line};
use crate::estimator::Estimate;

use super::candump::write_frame;
use super::pipeline::{FrameOutcome, OutputFrame, Pipeline};

/// What a replay produced.
pub struct ReplayResult {
    pub counts: LogCounts,
    /// One estimate per estimator step.
    pub estimates: Vec<Estimate>,
    pub outputs: Vec<OutputFrame>,
}

/// Feeds every line of `log` to `pipeline`. Only frames from `interface` are used (None: any).
/// Output frames go to `candump_out` as a candump log on `out_iface`.
pub fn replay(
    pipeline: &mut Pipeline,
    log: impl BufRead,
    interface: Option<&str>,
    mut candump_out: Option<(&mut dyn Write, &str)>,
) -> io::Result<ReplayResult> {
    let mut counts = LogCounts::default();
    let mut estimates = Vec::new();
    let mut outputs = Vec::new();
    let mut due = Vec::new();
    let progress = io::stderr().is_terminal();
    let mut steps = pipeline.steps;
    let mut last_time = f64::NEG_INFINITY;
    for line in log.lines() {
        let line = line?;
        counts.lines += 1;
        let n = counts.lines;
        if progress && n % 200_000 == 0 {
            eprint!("\rfrictiond: replay: {n} lines");
        }
        let record = match parse_line(&line) {
            Ok(LogLine::Frame(r)) => r,
            Ok(LogLine::NotAFrame) => {
                counts.ignored += 1;
                continue;
            }
            Err(e) => {
                counts.reject(n, e.0);
                continue;
            }
        };
        if interface.is_some_and(|i| i != record.interface) {
            counts.ignored += 1;
            continue;
        }
        if !matches!(record.frame.kind, FrameKind::Data | FrameKind::Fd) {
            counts.ignored += 1;
            continue;
        }
        if record.time < last_time {
            counts.reject(n, "timestamp goes backwards");
            continue;
        }
        last_time = record.time;
        let f = &record.frame;
        match pipeline.on_frame(record.time, f.id, f.extended, f.data()) {
            FrameOutcome::Decoded => counts.decoded += 1,
            FrameOutcome::Unmapped => counts.ignored += 1,
            FrameOutcome::Rejected(why) => counts.reject(n, why),
        }
        due.clear();
        pipeline.advance(record.time, &mut due);
        if pipeline.steps != steps {
            steps = pipeline.steps;
            if let Some(e) = pipeline.last_estimate() {
                estimates.push(*e);
            }
        }
        for o in &due {
            if let Some((out, iface)) = candump_out.as_mut() {
                write_frame(out, o.time, iface, o.id, false, &o.data[..o.len])?;
            }
        }
        outputs.extend_from_slice(&due);
    }
    if progress && counts.lines >= 200_000 {
        eprintln!();
    }
    Ok(ReplayResult {
        counts,
        estimates,
        outputs,
    })
}
