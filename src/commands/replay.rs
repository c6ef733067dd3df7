//! `frictiond replay`: a candump log through the daemon's pipeline, on the log's timestamps.

use std::fs::File;
use std::io::{self, BufReader, BufWriter, IsTerminal, Write};
use std::path::PathBuf;

use anyhow::Context;
use frictiond::can::log::{micros, write_frame};
use frictiond::estimator::Estimate;
use frictiond::gateway::pipeline::OutputFrame;
use frictiond::gateway::replay::{ReplaySink, ReplaySummary, replay};
use frictiond::trace::EstimateRow;

#[derive(clap::Args)]
pub struct Args {
    /// A candump log (`candump -l` / `-L` format; anything canplayer plays).
    log: PathBuf,
    /// The TOML config: [can] dbc, [inputs], [output], [vehicle], [tire].
    #[arg(long)]
    config: PathBuf,
    /// Use frames from this interface name of the log (default: the config's can.interface;
    /// `any` for all).
    #[arg(long)]
    interface: Option<String>,
    /// Write one row per estimator step: t,mu,mu_front,mu_rear,valid,confidence,fy_front,fy_rear.
    #[arg(long)]
    csv: Option<PathBuf>,
    /// Write the FRICTION_ESTIMATE frames as a candump log.
    #[arg(long)]
    candump_out: Option<PathBuf>,
    /// Write an SVG plot of μ over time, valid periods shaded.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// A CSV with t and mu_true columns (from `simulate`) to draw in the plot.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Play the log this many times in a row, each after the last (a soak).
    #[arg(long = "loop", default_value_t = 1)]
    loops: u32,
    /// Print the summary as one JSON object on stdout, with the resident memory after each
    /// loop.
    #[arg(long)]
    json: bool,
    /// Publish the drive through the config's [uplink], as the daemon would (records carry
    /// the log's timestamps).
    #[arg(long)]
    uplink: bool,
    /// With --uplink: how long to wait at the end for the broker to acknowledge what is
    /// queued, s (what is left stays queued on disk for the next start).
    #[arg(long, default_value_t = 30.0)]
    uplink_drain_s: f64,
}

/// Streams what the replay makes to the files asked for.
struct Files {
    csv: Option<csv::Writer<BufWriter<File>>>,
    candump: Option<(BufWriter<File>, String)>,
    plot: Option<Vec<Estimate>>,
    /// Show the lines read on stderr, when it is a terminal.
    progress: bool,
    progress_shown: bool,
}

impl ReplaySink for Files {
    fn estimate(&mut self, e: &Estimate) -> io::Result<()> {
        if let Some(w) = self.csv.as_mut() {
            w.serialize(EstimateRow::from(e)).map_err(csv_io)?;
        }
        if let Some(p) = self.plot.as_mut() {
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
        if self.progress {
            eprint!("\rfrictiond: replay: {lines} lines");
            self.progress_shown = true;
        }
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

pub fn run(a: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(a.loops >= 1, "--loop must be at least 1");
    let (config, mut pipeline) = super::load_gateway(&a.config)?;
    let default_iface = config.can.as_ref().map(|c| c.interface.clone());
    let iface = match a.interface.as_deref() {
        Some("any") => None,
        Some(i) => Some(i.to_string()),
        None => default_iface,
    };
    let out_iface = config
        .can
        .as_ref()
        .map(|c| c.interface.clone())
        .unwrap_or_else(|| "can0".into());
    let mut files = Files {
        csv: a
            .csv
            .as_ref()
            .map(|p| super::create(p).map(csv::Writer::from_writer))
            .transpose()?,
        candump: a
            .candump_out
            .as_ref()
            .map(|p| super::create(p).map(|w| (w, out_iface.clone())))
            .transpose()?,
        plot: a.plot.as_ref().map(|_| Vec::new()),
        progress: io::stderr().is_terminal(),
        progress_shown: false,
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
            .init();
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
        let log = File::open(&a.log).with_context(|| format!("cannot open {}", a.log.display()))?;
        replay(
            &mut pipeline,
            BufReader::new(log),
            iface.as_deref(),
            offset,
            sink,
            &mut summary,
        )
        .with_context(|| format!("reading {}", a.log.display()))?;
        // The next loop starts one second after this one ended: the log's first timestamp,
        // moved to there.
        if let (Some(first), Some(last)) = (summary.first_time, summary.last_time) {
            offset = last - first + 1.0;
        }
        rss.extend(rss_kib());
    }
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
    if files.progress_shown {
        eprintln!();
    }
    if let Some(w) = files.csv.as_mut() {
        w.flush()?;
    }
    if let Some((w, _)) = files.candump.as_mut() {
        w.flush()?;
    }
    if let (Some(path), Some(estimates)) = (&a.plot, &files.plot) {
        let truth = a.truth.as_deref().map(super::read_truth).transpose()?;
        let svg = frictiond::plot::mu_over_time(estimates, truth.as_deref());
        std::fs::write(path, svg).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let c = &summary.counts;
    if a.json {
        let out = serde_json::json!({
            "counts": c,
            "steps": summary.steps,
            "valid_steps": summary.valid_steps,
            "output_frames": summary.output_frames,
            "rss_kib_after_each_loop": rss,
        });
        writeln!(io::stdout().lock(), "{out}")?;
    }
    eprintln!(
        "frictiond: replay of {}{}: {} lines: {} decoded, {} ignored (unmapped IDs, other \
         interfaces, remote/error frames, non-frame lines), {} rejected",
        a.log.display(),
        if a.loops > 1 {
            format!(" ×{}", a.loops)
        } else {
            String::new()
        },
        c.lines,
        c.decoded,
        c.ignored,
        c.rejected
    );
    for (line, why) in &c.first_rejections {
        eprintln!("frictiond:   {}:{line}: {why}", a.log.display());
    }
    if c.rejected as usize > c.first_rejections.len() {
        eprintln!(
            "frictiond:   … and {} more rejected lines",
            c.rejected as usize - c.first_rejections.len()
        );
    }
    eprintln!(
        "frictiond: {} estimator steps, {} valid ({:.1} %), {} output frames",
        summary.steps,
        summary.valid_steps,
        100.0 * summary.valid_steps as f64 / summary.steps.max(1) as f64,
        summary.output_frames
    );
    debug_assert!(c.add_up());
    Ok(())
}
