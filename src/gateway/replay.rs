//! Replay of a candump log through the same pipeline as the daemon, on the log's timestamps.
//!
//! A step due at an instant takes every frame stamped up to it, as the live daemon's tick
//! takes every frame received before it: the frames of one instant are all decoded before
//! the instant is advanced to, in whatever order the log has them. A log written by a
//! program (`frictiond simulate --candump`, a resampler) stamps a whole period's frames
//! alike; stepping at its first, `VEHICLE_DYNAMICS`, took the wheel speeds and the speed from
//! the period before, 10 ms behind `a_x`, and wheel spin on μ 0.2 replayed valid on 20 of 700
//! steps where the same drive's CSV was valid on 184. With `[output] step_on` the trigger
//! frame steps as it comes, as it does live.
//!
//! Estimates and output frames are handed to a [`ReplaySink`] as they are made, so a replay
//! of any length runs in constant memory (the soak test relies on it). The library prints
//! nothing: progress goes to the sink, and what the replay saw comes back in a
//! [`ReplaySummary`] for the command to report.

use std::io::{self, BufRead};

use crate::can::log::{FrameKind, IdSet, LogCounts, LogFrame, parse_common_line, parse_line_into};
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
    /// Sum of `mu_upper − mu_lower` over the steps, and the steps whose upper bound is below
    /// the top of the range (where the road said something about saturation).
    pub bounds_width_sum: f64,
    pub bounded_steps: u64,
    pub output_frames: u64,
    /// Timestamp of the last frame used, s (with the offset applied).
    pub last_time: Option<f64>,
    pub first_time: Option<f64>,
    /// The first few interfaces whose frames the interface filter passed over (one line in 64
    /// looked at): what to say when a log was recorded on another interface than the config's.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub other_interfaces: Vec<String>,
}

/// How many other interfaces [`ReplaySummary::other_interfaces`] names.
const OTHER_INTERFACES_NAMED: usize = 4;

/// One in this many lines of another interface is looked at for its name (the first
/// included): an interface with more lines than that is named, and the lines of the others
/// cost a countdown, not a comparison of names (which cost 8 % of a replay's instructions).
const OTHER_INTERFACE_SAMPLING: u32 = 64;

/// Adds `interface` to `named` if it is new and there is room.
#[cold]
#[inline(never)]
fn note_other_interface(named: &mut Vec<String>, interface: &[u8]) {
    if named.len() < OTHER_INTERFACES_NAMED && !named.iter().any(|n| n.as_bytes() == interface) {
        named.push(String::from_utf8_lossy(interface).into_owned());
    }
}

/// Feeds every line of `log` to `pipeline`, with `time_offset` added to the log's timestamps
/// (to play a log again after itself). Only frames from `interface` are used (None: any).
/// Counts go into `summary`, which may carry on from an earlier replay.
///
/// Lines are parsed in place in the reader's buffer (no `String` per line; a line split
/// across two fills is copied once): the common line with its end found by the parse
/// ([`parse_common_line`], its data decoded only for an input ID), any other cut at its `\n`
/// first. Frames of IDs the pipeline does not map are counted and skipped before the pipeline
/// sees them, though their times still advance it, as the live daemon's ticks would. A larger
/// `BufReader` capacity means fewer reads.
pub fn replay(
    pipeline: &mut Pipeline,
    mut log: impl BufRead,
    interface: Option<&str>,
    time_offset: f64,
    sink: &mut dyn ReplaySink,
    summary: &mut ReplaySummary,
) -> io::Result<()> {
    let on_trigger = pipeline.trigger_message().is_some();
    let mut replayer = Replayer {
        // For a lookup cheaper than the DBC's.
        inputs: IdSet::new(pipeline.input_ids()),
        pipeline,
        interface,
        time_offset,
        sink,
        last_time: summary.last_time.unwrap_or(f64::NEG_INFINITY),
        lines_to_progress: PROGRESS_EVERY - summary.counts.lines % PROGRESS_EVERY,
        lines_before: summary.counts.lines,
        other_interface_countdown: 0,
        on_trigger,
        summary,
        due: Vec::new(),
        frame: LogFrame::EMPTY,
        mu_top: crate::estimator::friction::FrictionTuning::default().mu_max - 1e-9,
    };
    let mut split_line = Vec::new();
    loop {
        let buf = log.fill_buf()?;
        if buf.is_empty() {
            break;
        }
        let filled = buf.len();
        let mut start = 0;
        if !split_line.is_empty() {
            let Some(end) = memchr::memchr(b'\n', buf) else {
                split_line.extend_from_slice(buf);
                log.consume(filled);
                continue;
            };
            split_line.extend_from_slice(&buf[..end]);
            replayer.line(&split_line)?;
            split_line.clear();
            start = end + 1;
        }
        let lines = &buf[start..];
        start = 0;
        while start < lines.len() {
            let rest = &lines[start..];
            // The common line is parsed with its end found on the way; any other is cut at
            // its `\n` first. A line whose end is not in this fill waits for the next. Only
            // the data of an input message is decoded.
            if let Some((len, time, interface)) =
                parse_common_line(rest, &mut replayer.frame, &replayer.inputs)
            {
                replayer.count_line();
                replayer.frame_line(time, interface)?;
                start += len + 1;
                continue;
            }
            let Some(end) = memchr::memchr(b'\n', rest) else {
                break;
            };
            replayer.line(&rest[..end])?;
            start += end + 1;
        }
        split_line.extend_from_slice(&lines[start..]);
        log.consume(filled);
    }
    if !split_line.is_empty() {
        replayer.line(&split_line)?;
    }
    // The last instant is complete.
    replayer.advance_to_last_instant()?;
    let last_time = replayer.last_time;
    replayer.summary.last_time = last_time.is_finite().then_some(last_time);
    Ok(())
}

/// Whether a line's interface name is not `wanted`. The last byte first (the names of one
/// log differ mostly in their number: can0, can1), then a byte loop: the names are short, and
/// memcmp's call costs more than comparing.
#[inline]
fn other_interface(wanted: &str, interface: &[u8]) -> bool {
    let wanted = wanted.as_bytes();
    wanted.len() != interface.len()
        || wanted.last() != interface.last()
        || wanted.iter().zip(interface).any(|(w, i)| w != i)
}

/// The state of one replay between lines.
struct Replayer<'a, 'i> {
    pipeline: &'a mut Pipeline,
    inputs: IdSet,
    interface: Option<&'i str>,
    time_offset: f64,
    sink: &'a mut dyn ReplaySink,
    summary: &'a mut ReplaySummary,
    last_time: f64,
    due: Vec<OutputFrame>,
    /// The frame of the line at hand, parsed in place.
    frame: LogFrame,
    /// The top of μ's range: an upper bound there says nothing yet.
    mu_top: f64,
    /// Lines until the next multiple of [`PROGRESS_EVERY`] (a countdown is cheaper than a
    /// remainder a line).
    lines_to_progress: u64,
    /// The summary's lines before this log's (a loop or an earlier log): a rejected line is
    /// named by its line in this log.
    lines_before: u64,
    /// Lines of other interfaces until the next one is looked at for its name.
    other_interface_countdown: u32,
    /// Whether a trigger frame steps the pipeline (`[output] step_on`), at once, rather than
    /// the step times, once their instant is complete.
    on_trigger: bool,
}

impl Replayer<'_, '_> {
    /// Counts a line (and shows the progress now and then).
    #[inline]
    fn count_line(&mut self) {
        let counts = &mut self.summary.counts;
        counts.lines += 1;
        self.lines_to_progress -= 1;
        if self.lines_to_progress == 0 {
            self.sink.progress(counts.lines);
            self.lines_to_progress = PROGRESS_EVERY;
        }
    }

    /// One line, without its `\n`.
    fn line(&mut self, line: &[u8]) -> io::Result<()> {
        self.count_line();
        let counts = &mut self.summary.counts;
        let (time, interface) = match parse_line_into(line, &mut self.frame) {
            Ok(Some(head)) => head,
            Ok(None) => {
                counts.ignored += 1;
                return Ok(());
            }
            Err(e) => {
                counts.reject(counts.lines - self.lines_before, e);
                return Ok(());
            }
        };
        self.frame_line(time, interface)
    }

    /// The line just counted, a frame line read into `self.frame` with its time (as
    /// written) and interface.
    #[inline(always)]
    fn frame_line(&mut self, time: f64, interface: &[u8]) -> io::Result<()> {
        let summary = &mut *self.summary;
        let counts = &mut summary.counts;
        let n = counts.lines - self.lines_before;
        if let Some(wanted) = self.interface
            && other_interface(wanted, interface)
        {
            counts.ignored += 1;
            // Every 64th such line is looked at for its name, off the hot path.
            if self.other_interface_countdown == 0 {
                self.other_interface_countdown = OTHER_INTERFACE_SAMPLING - 1;
                note_other_interface(&mut summary.other_interfaces, interface);
            } else {
                self.other_interface_countdown -= 1;
            }
            return Ok(());
        }
        if !matches!(self.frame.kind, FrameKind::Data | FrameKind::Fd) {
            counts.ignored += 1;
            return Ok(());
        }
        let time = time + self.time_offset;
        if time < self.last_time {
            counts.reject(n, "timestamp goes backwards");
            return Ok(());
        }
        if time > self.last_time && !self.on_trigger {
            // Every frame of the instant before is in.
            self.advance_to_last_instant()?;
        }
        let summary = &mut *self.summary;
        let counts = &mut summary.counts;
        self.last_time = time;
        summary.first_time.get_or_insert(time);
        let f = &self.frame;
        if self.inputs.contains(f.id, f.extended) {
            match self.pipeline.on_frame(time, f.id, f.extended, f.data()) {
                FrameOutcome::Decoded => counts.decoded += 1,
                FrameOutcome::Unmapped => counts.ignored += 1,
                FrameOutcome::Rejected(why) => counts.reject(n, why),
            }
        } else {
            counts.ignored += 1;
        }
        if self.on_trigger {
            self.advance(time)?;
        }
        Ok(())
    }

    /// Advances the pipeline to the instant of the last frame, once every frame of it is in
    /// (nothing before the first frame).
    fn advance_to_last_instant(&mut self) -> io::Result<()> {
        if self.last_time.is_finite() {
            self.advance(self.last_time)?;
        }
        Ok(())
    }

    /// Advances the pipeline to `time`, handing what it made to the sink.
    fn advance(&mut self, time: f64) -> io::Result<()> {
        let summary = &mut *self.summary;
        self.due.clear();
        if self.pipeline.advance(time, &mut self.due)
            && let Some(e) = self.pipeline.last_estimate()
        {
            summary.steps += 1;
            summary.valid_steps += u64::from(e.valid);
            summary.bounds_width_sum += e.mu_upper - e.mu_lower;
            summary.bounded_steps += u64::from(e.mu_upper < self.mu_top);
            self.sink.estimate(e)?;
        }
        for o in &self.due {
            summary.output_frames += 1;
            self.sink.output(o)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use std::io::BufReader;

    use super::*;
    use crate::config::Config;
    use crate::gateway::project_database;
    use crate::sim::can_frames::{LOG_EPOCH, LOG_INTERFACE, write_candump};
    use crate::sim::scenario::Overrides;
    use crate::sim::vehicle::TruthParams;
    use crate::sim::{Scenario, ScenarioKind, SensorModel, simulate};

    fn replay_text(text: &[u8], capacity: usize) -> (Collect, ReplaySummary) {
        let config = Config::parse(include_str!("../../examples/frictiond.toml")).unwrap();
        let mut pipeline = Pipeline::new(&config, project_database().clone(), None).unwrap();
        let (mut sink, mut summary) = (Collect::default(), ReplaySummary::default());
        let log = BufReader::with_capacity(capacity, text);
        replay(&mut pipeline, log, None, 0.0, &mut sink, &mut summary).unwrap();
        (sink, summary)
    }

    /// Lines cut across buffer fills, CRLF endings, a last line without its newline, a
    /// malformed line: the same lines, the same results, whatever the buffer size.
    #[test]
    fn lines_split_across_reads_replay_as_whole_lines() {
        let o = Overrides {
            duration: Some(3.0),
            ..Overrides::default()
        };
        let text = candump_of(ScenarioKind::Ramp, &o, &SensorModel::default());
        let lines = text.lines().count() as u64;
        let mut log = text.replacen('\n', "\r\n", 100).into_bytes();
        log.extend_from_slice(b"(1.0) vcan0 12#00\n# a comment\n(1.0) vcan0 7FF#00");
        let (whole, whole_summary) = replay_text(&log, 1 << 20);
        assert_eq!(whole_summary.counts.lines, lines + 3);
        assert_eq!(
            whole_summary.counts.rejected, 2,
            "{:?}",
            whole_summary.counts
        );
        assert_eq!(whole_summary.counts.first_rejections[0].0, lines + 1);
        assert!(whole_summary.steps > 100);
        for capacity in [1, 7, 64, 4096] {
            let (parts, summary) = replay_text(&log, capacity);
            assert_eq!(summary.counts, whole_summary.counts, "capacity {capacity}");
            assert_eq!(parts.estimates, whole.estimates, "capacity {capacity}");
            assert_eq!(parts.outputs, whole.outputs, "capacity {capacity}");
        }
    }

    /// The candump log of a simulated drive, as `frictiond simulate --candump` writes it: every
    /// period's frames stamped alike, `VEHICLE_DYNAMICS` (a_x) first.
    fn candump_of(kind: ScenarioKind, o: &Overrides, sensors: &SensorModel) -> String {
        let samples = simulate(&Scenario::new(kind, o), &TruthParams::default(), sensors);
        let config = Config::parse(include_str!("../../examples/frictiond.toml")).unwrap();
        let mut log = Vec::new();
        write_candump(
            project_database(),
            &samples,
            &config.vehicle,
            LOG_EPOCH,
            LOG_INTERFACE,
            &mut log,
        )
        .unwrap();
        String::from_utf8(log).unwrap()
    }

    /// The frames of each instant in reverse order (a_x last): the same steps, the same
    /// estimates and frames, since a step takes every frame of its instant. Stepping at the
    /// first frame of an instant, with the wheel speeds of the period before, this wheel spin
    /// was valid on 20 steps; with every frame in, on 181 (184 from its CSV).
    #[test]
    fn a_step_takes_every_frame_of_its_instant_in_any_order() {
        let o = Overrides {
            mu: Some(0.2),
            ..Overrides::default()
        };
        let sensors = SensorModel::default().with_wheel_speeds();
        let log = candump_of(ScenarioKind::Accelerate, &o, &sensors);
        let mut reversed: Vec<&str> = Vec::new();
        let lines: Vec<&str> = log.lines().collect();
        for instant in lines.chunk_by(|a, b| a.split(' ').next() == b.split(' ').next()) {
            reversed.extend(instant.iter().rev().copied());
        }
        let reversed = reversed.join("\n") + "\n";
        assert_ne!(reversed, log, "the instants have several frames");
        let (forward, forward_summary) = replay_text(log.as_bytes(), 1 << 16);
        let (backward, backward_summary) = replay_text(reversed.as_bytes(), 1 << 16);
        assert_eq!(forward_summary.steps, backward_summary.steps);
        let differ = (forward.estimates.iter().zip(&backward.estimates)).position(|(a, b)| a != b);
        assert_eq!(
            differ.map(|i| forward.estimates[i].t),
            None,
            "the first step that differs"
        );
        assert_eq!(forward.outputs, backward.outputs);
        let valid = forward.estimates.iter().filter(|e| e.valid).count();
        assert!(valid > 150, "{valid} valid steps");
    }
}
