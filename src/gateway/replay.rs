//! Replay of a candump log through the same pipeline as the daemon, on the log's timestamps.
//!
//! Estimates and output frames are handed to a [`ReplaySink`] as they are made, so a replay
//! of any length runs in constant memory (the soak test relies on it). The library prints
//! nothing: progress goes to the sink, and what the replay saw comes back in a
//! [`ReplaySummary`] for the command to report.

use std::io::{self, BufRead};

use crate::can::log::{FrameKind, LogCounts, LogLine, parse_line};
use crate::estimator::Estimate;

use super::pipeline::{FrameOutcome, OutputFrame, Pipeline};

/// Where a replay's results go.
pub trait ReplaySink {
    fn estimate(&mut self, e: &Estimate) -> io::Result<()>;
    fn output(&mut self, o: &OutputFrame) -> io::Result<()>;
    /// Called every [`PROGRESS_EVERY`] lines with the lines read so far (of all replays that
    /// share the summary), for a progress display.
    fn progress(&mut self, _lines: u64) {}
}

/// How many lines apart [`ReplaySink::progress`] is called.
pub const PROGRESS_EVERY: u64 = 500_000;

/// A sink that keeps everything, for short logs.
#[derive(Default)]
pub struct Collect {
    pub estimates: Vec<Estimate>,
    pub outputs: Vec<OutputFrame>,
}

impl ReplaySink for Collect {
    fn estimate(&mut self, e: &Estimate) -> io::Result<()> {
        self.estimates.push(*e);
        Ok(())
    }

    fn output(&mut self, o: &OutputFrame) -> io::Result<()> {
        self.outputs.push(*o);
        Ok(())
    }
}

/// What a replay saw and made.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct ReplaySummary {
    pub counts: LogCounts,
    pub steps: u64,
    pub valid_steps: u64,
    pub output_frames: u64,
    /// Timestamp of the last frame used, s (with the offset applied).
    pub last_time: Option<f64>,
    pub first_time: Option<f64>,
}

/// Feeds every line of `log` to `pipeline`, with `time_offset` added to the log's timestamps
/// (to play a log again after itself). Only frames from `interface` are used (None: any).
/// Counts go into `summary`, which may carry on from an earlier replay.
pub fn replay(
    pipeline: &mut Pipeline,
    log: impl BufRead,
    interface: Option<&str>,
    time_offset: f64,
    sink: &mut dyn ReplaySink,
    summary: &mut ReplaySummary,
) -> io::Result<()> {
    let counts = &mut summary.counts;
    let mut last_time = summary.last_time.unwrap_or(f64::NEG_INFINITY);
    let mut due = Vec::new();
    for line in log.lines() {
        let line = line?;
        counts.lines += 1;
        let n = counts.lines;
        if n.is_multiple_of(PROGRESS_EVERY) {
            sink.progress(n);
        }
        let record = match parse_line(&line) {
            Ok(LogLine::Frame(r)) => r,
            Ok(LogLine::NotAFrame) => {
                counts.ignored += 1;
                continue;
            }
            Err(e) => {
                counts.reject(n, e);
                continue;
            }
        };
        if interface.is_some_and(|i| i != record.interface)
            || !matches!(record.frame.kind, FrameKind::Data | FrameKind::Fd)
        {
            counts.ignored += 1;
            continue;
        }
        let time = record.time + time_offset;
        if time < last_time {
            counts.reject(n, "timestamp goes backwards");
            continue;
        }
        last_time = time;
        summary.first_time.get_or_insert(time);
        let f = &record.frame;
        match pipeline.on_frame(time, f.id, f.extended, f.data()) {
            FrameOutcome::Decoded => counts.decoded += 1,
            FrameOutcome::Unmapped => counts.ignored += 1,
            FrameOutcome::Rejected(why) => counts.reject(n, why),
        }
        due.clear();
        if pipeline.advance(time, &mut due)
            && let Some(e) = pipeline.last_estimate()
        {
            summary.steps += 1;
            summary.valid_steps += u64::from(e.valid);
            sink.estimate(e)?;
        }
        for o in &due {
            summary.output_frames += 1;
            sink.output(o)?;
        }
    }
    summary.last_time = last_time.is_finite().then_some(last_time);
    Ok(())
}
