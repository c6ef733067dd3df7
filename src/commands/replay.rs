//! `frictiond replay`: candump logs through the daemon's pipeline, on the logs' timestamps.
//!
//! Several logs are independent: each gets its own pipeline (built from the config again),
//! its own output files and its own summary, on a pool of `--jobs` threads that take the next
//! log when one is done. Memory is that of `--jobs` replays, each streaming its outputs (only
//! a plot keeps its estimates). A log that cannot be read fails alone: the others finish, all
//! results are reported in the order the logs were given, and the exit status is 1.

use std::collections::HashMap;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, IsTerminal, Write};
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};

use indicatif::{ProgressBar, ProgressStyle};

use anyhow::Context;
use frictiond::can::log::{micros, write_frame};
use frictiond::config::Config;
use frictiond::estimator::Estimate;
use frictiond::gateway::pipeline::{OutputFrame, Pipeline};
use frictiond::gateway::replay::{ReplaySink, ReplaySummary, replay};
use frictiond::trace::EstimateRow;

#[derive(clap::Args)]
pub struct Args {
    /// Candump logs (`candump -l` / `-L` format; anything canplayer plays). Several logs are
    /// replayed on their own pipelines, --jobs at a time.
    #[arg(required = true)]
    logs: Vec<PathBuf>,
    /// The TOML config: [can] dbc, [inputs], [output], [vehicle], [tire].
    #[arg(long)]
    config: PathBuf,
    /// Use frames from this interface name of the log (default: the config's can.interface;
    /// `any` for all).
    #[arg(long)]
    interface: Option<String>,
    /// Write one row per estimator step: t,mu,mu_lower,mu_upper,mu_front,mu_rear,valid,confidence,fy_front,fy_rear.
    /// Without a path (the only way with several logs): LOG_STEM.estimates.csv beside each
    /// log, or under --out.
    #[arg(long, value_name = "PATH")]
    csv: Option<Option<PathBuf>>,
    /// Write the output frames (FRICTION_ESTIMATE, FRICTION_BOUNDS) as a candump log. Without a path:
    /// LOG_STEM.friction.log beside each log, or under --out.
    #[arg(long, value_name = "PATH")]
    candump_out: Option<Option<PathBuf>>,
    /// Write an SVG plot of μ over time, its bounds as a band, valid periods shaded. Without a path: LOG_STEM.mu.svg
    /// beside each log, or under --out.
    #[arg(long, value_name = "PATH")]
    plot: Option<Option<PathBuf>>,
    /// A CSV with t and mu_true columns (from `simulate`, the drive the log was made from):
    /// drawn in the plot, and compared with by --stats (one log only). Its first row is taken
    /// to be at the log's first frame, as `simulate --csv --candump` writes the pair.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// With --truth: print how the estimate did against it: the share of steps valid, the
    /// false-valid rate (valid and more than 10 % off), how often the truth was below the
    /// lower and above the upper bound, the bounds' mean width, and the time to the first
    /// valid step after the first above 0.1 g.
    #[arg(long, requires = "truth")]
    stats: bool,
    /// Play each log this many times in a row, each after the last (a soak).
    #[arg(long = "loop", default_value_t = 1)]
    loops: u32,
    /// Print the summary as one JSON object on stdout, with the resident memory after each
    /// loop (with several logs: {"logs": [one such object per log, with its "log"], "total"}).
    #[arg(long)]
    json: bool,
    /// Publish the drive through the config's [uplink], as the daemon would (records carry
    /// the log's timestamps).
    #[arg(long)]
    uplink: bool,
    /// With --uplink: how long to wait at the end for the broker to acknowledge what is
    /// queued, s (what is left stays queued on disk for the next start).
    #[arg(long, default_value_t = 30.0, value_parser = super::seconds)]
    uplink_drain_s: f64,
    /// How many logs to replay at once (default: the number of cores).
    #[arg(long)]
    jobs: Option<NonZeroUsize>,
    /// Put the outputs asked for without a path into this directory, not beside each log.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
}

/// Where one log's outputs go.
#[derive(Default)]
struct Outputs {
    csv: Option<PathBuf>,
    candump: Option<PathBuf>,
    plot: Option<PathBuf>,
}

/// Streams what the replay makes to the files asked for.
struct Files<'p> {
    csv: Option<csv::Writer<BufWriter<File>>>,
    candump: Option<(BufWriter<File>, String)>,
    /// The estimates, kept for the plot or the --stats.
    kept: Option<Vec<Estimate>>,
    progress: &'p Progress,
    /// The lines of this log already added to the progress.
    lines_shown: u64,
}

impl ReplaySink for Files<'_> {
    fn estimate(&mut self, e: &Estimate) -> io::Result<()> {
        if let Some(w) = self.csv.as_mut() {
            w.serialize(EstimateRow::from(e)).map_err(csv_io)?;
        }
        if let Some(p) = self.kept.as_mut() {
            p.push(*e);
        }
        Ok(())
    }

    fn output(&mut self, o: &OutputFrame) -> io::Result<()> {
        if let Some((w, iface)) = self.candump.as_mut() {
            write_frame(w, micros(o.time), iface, o.id, false, &o.data[..o.len])?;
        }
        Ok(())
    }

    fn progress(&mut self, lines: u64) {
        self.progress.add_lines(lines - self.lines_shown);
        self.lines_shown = lines;
    }
}

/// A progress bar on stderr when it is a terminal (hidden otherwise): log passes done, and
/// the lines read by all jobs.
struct Progress {
    bar: ProgressBar,
    lines: AtomicU64,
}

impl Progress {
    fn new(passes: u64) -> Self {
        let bar = if io::stderr().is_terminal() {
            ProgressBar::new(passes)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(
                "frictiond: replay {elapsed} [{bar:30}] {pos}/{len} log passes, {msg}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        Progress {
            bar,
            lines: AtomicU64::new(0),
        }
    }

    fn add_lines(&self, lines: u64) {
        let total = self.lines.fetch_add(lines, Ordering::Relaxed) + lines;
        self.bar.set_message(format!("{total} lines"));
    }
}

/// The I/O error inside a csv error stays an I/O error (a closed pipe is seen as one).
fn csv_io(e: csv::Error) -> io::Error {
    let message = e.to_string();
    match e.into_kind() {
        csv::ErrorKind::Io(e) => e,
        _ => io::Error::other(message),
    }
}

/// Resident memory of this process, KiB (Linux).
fn rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// What one log gave.
struct LogResult {
    summary: ReplaySummary,
    rss: Vec<u64>,
    /// With --stats: how the estimate did against --truth.
    against_truth: Option<frictiond::availability::Tally>,
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(a.loops >= 1, "--loop must be at least 1");
    let several = a.logs.len() > 1;
    anyhow::ensure!(
        !(several && a.truth.is_some()),
        "--truth goes with one log only"
    );
    anyhow::ensure!(
        !(several && a.uplink),
        "--uplink goes with one log only (one vehicle, one queue)"
    );
    // The config is checked once here, before any job starts; the pipeline built for that is
    // the first job's, and each other job builds its own (parsing the DBCs costs as much as
    // replaying a hundred thousand lines).
    let (config, checked) = super::load_gateway(&a.config)?;
    let unused = Mutex::new(Some(checked));
    let outputs = a
        .logs
        .iter()
        .map(|log| outputs_for(a, log))
        .collect::<anyhow::Result<Vec<_>>>()?;
    check_distinct(a, &outputs)?;
    if let Some(dir) = &a.out {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let iface = match a.interface.as_deref() {
        Some("any") => None,
        Some(i) => Some(i.to_string()),
        None => config.can.as_ref().map(|c| c.interface.clone()),
    };
    let out_iface = config
        .can
        .as_ref()
        .map(|c| c.interface.clone())
        .unwrap_or_else(|| "can0".into());
    let progress = Progress::new(a.logs.len() as u64 * u64::from(a.loops));
    let jobs = a
        .jobs
        .or_else(|| std::thread::available_parallelism().ok())
        .map_or(1, NonZeroUsize::get)
        .min(a.logs.len());
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<anyhow::Result<LogResult>>> = Vec::new();
    results.resize_with(a.logs.len(), || None);
    std::thread::scope(|scope| {
        let workers: Vec<_> = (0..jobs)
            .map(|_| {
                scope.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(log) = a.logs.get(i) else { break };
                        let r = replay_log(
                            a,
                            log,
                            &outputs[i],
                            iface.as_deref(),
                            &out_iface,
                            &progress,
                            (&config, &unused),
                        );
                        done.push((i, r));
                    }
                    done
                })
            })
            .collect();
        for w in workers {
            for (i, r) in w.join().expect("a replay job panicked") {
                results[i] = Some(r);
            }
        }
    });
    progress.bar.finish_and_clear();
    let results: Vec<_> = results
        .into_iter()
        .map(|r| r.expect("every log replayed"))
        .collect();
    if a.json {
        let json = |log: &Path, r: &LogResult| {
            let s = &r.summary;
            let mut o = serde_json::json!({
                "counts": s.counts,
                "steps": s.steps,
                "valid_steps": s.valid_steps,
                "mean_bounds_width": s.bounds_width_sum / s.steps.max(1) as f64,
                "bounded_steps": s.bounded_steps,
                "output_frames": s.output_frames,
                "rss_kib_after_each_loop": r.rss,
            });
            if several {
                o["log"] = log.display().to_string().into();
            }
            if let Some(t) = &r.against_truth {
                o["against_truth"] = serde_json::json!({
                    "valid_share": t.availability(),
                    "false_valid_rate": t.false_valid_rate(),
                    "below_lower_share": t.below_lower_rate(),
                    "above_upper_share": t.above_upper_rate(),
                    "mean_bounds_width": t.mean_width(),
                    "time_to_valid_s": (t.time_to_valid.count() > 0).then(|| t.time_to_valid.mean()),
                });
            }
            o
        };
        let out = if several {
            let logs: Vec<_> = a
                .logs
                .iter()
                .zip(&results)
                .map(|(log, r)| match r {
                    Ok(r) => json(log, r),
                    Err(e) => serde_json::json!({"log": log.display().to_string(), "error": format!("{e:#}")}),
                })
                .collect();
            let total = total(results.iter().flatten());
            serde_json::json!({
                "logs": logs,
                "total": {
                    "counts": total.counts,
                    "steps": total.steps,
                    "valid_steps": total.valid_steps,
                    "mean_bounds_width": total.bounds_width_sum / total.steps.max(1) as f64,
                    "bounded_steps": total.bounded_steps,
                    "output_frames": total.output_frames,
                },
            })
        } else {
            match &results[0] {
                Ok(r) => json(&a.logs[0], r),
                Err(_) => serde_json::Value::Null,
            }
        };
        if !out.is_null() {
            writeln!(io::stdout().lock(), "{out}")?;
        }
    }
    let loops = if a.loops > 1 {
        format!(" ×{}", a.loops)
    } else {
        String::new()
    };
    let mut failed = 0;
    for (log, r) in a.logs.iter().zip(&results) {
        match r {
            Ok(r) => {
                report(&format!("{}{loops}", log.display()), log, &r.summary);
                if let Some(t) = &r.against_truth {
                    eprintln!("frictiond: against the truth: {}", t.summary_line());
                }
            }
            Err(e) if !several => anyhow::bail!("{e:#}"),
            Err(e) => {
                failed += 1;
                eprintln!("frictiond: replay of {}: {e:#}", log.display());
            }
        }
    }
    if several {
        let ok: Vec<_> = results.iter().flatten().collect();
        let n = ok.len();
        report(
            &format!("{n} logs{loops}, in all"),
            Path::new(""),
            &total(ok.into_iter()),
        );
        anyhow::ensure!(
            failed == 0,
            "{failed} of {} logs could not be replayed (the others' results are above)",
            a.logs.len()
        );
    }
    Ok(())
}

/// The outputs of `log`: a path given is used as it is (one log only); a flag without one
/// names the file after the log, beside it or under --out.
fn outputs_for(a: &Args, log: &Path) -> anyhow::Result<Outputs> {
    let several = a.logs.len() > 1;
    let place = |flag: &Option<Option<PathBuf>>, name: &str, suffix: &str| match flag {
        None => Ok(None),
        Some(Some(path)) => {
            anyhow::ensure!(
                !several,
                "--{name} {}: with several logs --{name} takes no path (each log's goes \
                 beside it, or under --out)",
                path.display()
            );
            Ok(Some(path.clone()))
        }
        Some(None) => {
            let stem = log
                .file_stem()
                .ok_or_else(|| anyhow::anyhow!("{}: not a file name", log.display()))?;
            let dir = match &a.out {
                Some(dir) => dir.as_path(),
                None => log.parent().unwrap_or(Path::new("")),
            };
            let mut file = stem.to_os_string();
            file.push(suffix);
            Ok(Some(dir.join(file)))
        }
    };
    Ok(Outputs {
        csv: place(&a.csv, "csv", ".estimates.csv")?,
        candump: place(&a.candump_out, "candump-out", ".friction.log")?,
        plot: place(&a.plot, "plot", ".mu.svg")?,
    })
}

/// No two logs write the same file, and none writes over a log, before any is created: an
/// output is compared with each log as a file (`super::same_file`: links and `./` alike), and
/// with the other outputs by the path it resolves to.
fn check_distinct(a: &Args, outputs: &[Outputs]) -> anyhow::Result<()> {
    let mut seen: HashMap<PathBuf, &Path> = HashMap::new();
    for (log, o) in a.logs.iter().zip(outputs) {
        for path in [&o.csv, &o.candump, &o.plot].into_iter().flatten() {
            let overwritten = (a.logs.iter()).find(|l| super::same_file(l, path) || *l == path);
            if let Some(other) = overwritten {
                anyhow::bail!(
                    "{}: the output of {} would overwrite the log {} (use --out DIR, or rename a log)",
                    path.display(),
                    log.display(),
                    other.display()
                );
            }
            if let Some(other) = seen.insert(super::file_identity(path), log) {
                anyhow::bail!(
                    "{}: the output of {} would overwrite that of {} (use --out DIR, or rename a log)",
                    path.display(),
                    log.display(),
                    other.display()
                );
            }
        }
    }
    Ok(())
}

/// One log, on its own pipeline, into its own files.
fn replay_log(
    a: &Args,
    log: &Path,
    outputs: &Outputs,
    iface: Option<&str>,
    out_iface: &str,
    progress: &Progress,
    (config, unused): (&Config, &Mutex<Option<Pipeline>>),
) -> anyhow::Result<LogResult> {
    let mut pipeline = match unused.lock().ok().and_then(|mut p| p.take()) {
        Some(pipeline) => pipeline,
        None => super::load_gateway(&a.config)?.1,
    };
    let mut files = Files {
        csv: outputs
            .csv
            .as_ref()
            .map(|p| super::create(p).map(csv::Writer::from_writer))
            .transpose()?,
        candump: outputs
            .candump
            .as_ref()
            .map(|p| super::create(p).map(|w| (w, out_iface.to_string())))
            .transpose()?,
        kept: (outputs.plot.is_some() || a.stats).then(Vec::new),
        progress,
        lines_shown: 0,
    };
    let mut uplink = if a.uplink {
        // The uplink reports (broker refused, queue full) through tracing, as in `run`.
        tracing_subscriber::fmt()
            .with_env_filter(
                tracing_subscriber::EnvFilter::try_from_default_env()
                    .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
            )
            .with_writer(io::stderr)
            .with_ansi(false)
            .try_init()
            .map_err(|e| anyhow::anyhow!("--uplink: cannot set up logging: {e}"))?;
        let u = config.uplink.as_ref().ok_or_else(|| {
            anyhow::anyhow!("{}: --uplink needs an [uplink] table", a.config.display())
        })?;
        Some(frictiond::uplink::Uplink::start(
            frictiond::uplink::Settings::from_config(u, &a.config)?,
        )?)
    } else {
        None
    };
    let mut tee;
    let sink: &mut dyn ReplaySink = match uplink.as_mut() {
        Some((handle, _)) => {
            tee = frictiond::uplink::replay_sink::UplinkSink::new(&mut files, handle);
            &mut tee
        }
        None => &mut files,
    };
    let mut summary = ReplaySummary::default();
    let mut rss = Vec::new();
    let mut offset = 0.0;
    for _ in 0..a.loops {
        let file = File::open(log).with_context(|| format!("cannot open {}", log.display()))?;
        replay(
            &mut pipeline,
            BufReader::with_capacity(1 << 16, file),
            iface,
            offset,
            sink,
            &mut summary,
        )
        .with_context(|| format!("reading {}", log.display()))?;
        // The next loop starts one second after this one ended: the log's first timestamp,
        // moved to there.
        if let (Some(first), Some(last)) = (summary.first_time, summary.last_time) {
            offset = last - first + 1.0;
        }
        rss.extend(rss_kib());
        progress.bar.inc(1);
    }
    files.progress(summary.counts.lines);
    if let Some((_, uplink)) = uplink {
        let drain = std::time::Duration::from_secs_f64(a.uplink_drain_s.max(0.0));
        let c = uplink.stop(drain);
        eprintln!(
            "frictiond: uplink: {} records, {} acknowledged by the broker, {} still queued, {} dropped (queue full)",
            c.records + c.recovered,
            c.acked,
            c.queued,
            c.dropped_queue_full
        );
    }
    if let Some(w) = files.csv.as_mut() {
        w.flush()?;
    }
    if let Some((w, _)) = files.candump.as_mut() {
        w.flush()?;
    }
    let truth = a.truth.as_deref().map(super::read_truth).transpose()?;
    let first_frame = summary.first_time.unwrap_or(0.0);
    let against_truth =
        match (a.stats, &truth, &files.kept) {
            (true, Some(truth), Some(estimates)) => Some(
                frictiond::availability::Tally::of_replay(estimates, truth, first_frame),
            ),
            _ => None,
        };
    if let (Some(path), Some(estimates)) = (&outputs.plot, &files.kept) {
        // The truth on the log's clock.
        let truth: Option<Vec<(f64, f64)>> = truth.as_ref().map(|rows| {
            let offset = first_frame - rows.first().map_or(0.0, |r| r.t);
            (rows.iter())
                .filter_map(|r| r.mu_true.map(|mu| (r.t + offset, mu)))
                .collect()
        });
        let svg = frictiond::plot::mu_over_time(estimates, truth.as_deref());
        std::fs::write(path, svg).with_context(|| format!("cannot write {}", path.display()))?;
    }
    debug_assert!(summary.counts.add_up());
    Ok(LogResult {
        summary,
        rss,
        against_truth,
    })
}

/// The sum of several logs' summaries (their first rejections dropped: each log lists its own).
fn total<'r>(results: impl Iterator<Item = &'r LogResult>) -> ReplaySummary {
    let mut t = ReplaySummary::default();
    for r in results {
        let (s, c) = (&r.summary, &r.summary.counts);
        t.counts.lines += c.lines;
        t.counts.decoded += c.decoded;
        t.counts.ignored += c.ignored;
        t.counts.rejected += c.rejected;
        t.steps += s.steps;
        t.valid_steps += s.valid_steps;
        t.bounds_width_sum += s.bounds_width_sum;
        t.bounded_steps += s.bounded_steps;
        t.output_frames += s.output_frames;
    }
    t
}

/// What a replay saw, on stderr; rejected lines as `LOG:LINE: why`.
fn report(what: &str, log: &Path, summary: &ReplaySummary) {
    let c = &summary.counts;
    eprintln!(
        "frictiond: replay of {what}: {} lines: {} decoded, {} ignored (unmapped IDs, other \
         interfaces, remote/error frames, non-frame lines), {} rejected",
        c.lines, c.decoded, c.ignored, c.rejected
    );
    if !summary.other_interfaces.is_empty() {
        eprintln!(
            "frictiond:   frames on other interfaces passed over: {} (--interface NAME picks \
             one, `any` takes all)",
            summary.other_interfaces.join(", ")
        );
    }
    for (line, why) in &c.first_rejections {
        eprintln!("frictiond:   {}:{line}: {why}", log.display());
    }
    if c.rejected as usize > c.first_rejections.len() && !c.first_rejections.is_empty() {
        eprintln!(
            "frictiond:   … and {} more rejected lines",
            c.rejected as usize - c.first_rejections.len()
        );
    }
    let steps = summary.steps.max(1) as f64;
    eprintln!(
        "frictiond: {} estimator steps, {} valid ({:.1} %), {} output frames",
        summary.steps,
        summary.valid_steps,
        100.0 * summary.valid_steps as f64 / steps,
        summary.output_frames
    );
    eprintln!(
        "frictiond: bounds: mean width {:.3}; an upper bound below the top of the range in {:.1} % of the steps",
        summary.bounds_width_sum / steps,
        100.0 * summary.bounded_steps as f64 / steps
    );
}
