//! `frictiond run`: the daemon, with the process around it: logging, the config, a
//! current-thread runtime and the signals (SIGTERM, SIGINT) that stop it. The loop itself is
//! [`frictiond::daemon::Daemon`].

use std::fmt;
use std::path::PathBuf;

use frictiond::calibration_store::{self, LearntFor};
use frictiond::config::ConfigFile;
use frictiond::daemon::Daemon;
use frictiond::estimator::calibration::CalibrationTuning;
use tokio::signal::unix::{SignalKind, signal};
use tracing::{Event, Level, Subscriber, info, warn};
use tracing_subscriber::fmt::format::{Format, Writer};
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

pub fn run(a: &super::RunArgs) -> anyhow::Result<()> {
    let (config_path, interface) = (a.config.as_path(), a.interface.as_deref());
    // Logs go to stderr, which systemd puts in the journal; RUST_LOG overrides the level.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(false);
    // systemd sets JOURNAL_STREAM when stderr goes to the journal, which stamps every line
    // itself: no second timestamp, and the level as the line's journal priority.
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        logs.event_format(JournalPriority(Format::default().without_time()))
            .init();
    } else {
        logs.init();
    }
    let file = ConfigFile::load(config_path)?;
    let mut config = file.config.clone();
    if let Some(step_on) = a.step_on {
        config.output.step_on = Some(step_on);
    }
    // The state directory: systemd may give several, colon-separated; the first is ours.
    let state_dir = a.state_dir.clone().or_else(|| {
        let dirs = std::env::var_os("STATE_DIRECTORY")?;
        let first = dirs.to_str()?.split(':').next()?.to_string();
        Some(PathBuf::from(first))
    });
    let learnt_for = LearntFor::of(&file.config.vehicle);
    // What the stored calibration learnt from: a session replaces it only with more.
    let mut held_samples = 0;
    if let Some(dir) = &state_dir {
        match calibration_store::load(dir, &file.config.vehicle) {
            Ok(Some(stored)) => {
                let k = &stored.vehicle;
                info!(
                    steering_ratio = k.steering_ratio,
                    tire_stiffness_front = k.tire_stiffness_front,
                    tire_stiffness_rear = k.tire_stiffness_rear,
                    samples = k.samples,
                    "calibration loaded from {}",
                    dir.join(calibration_store::FILE_NAME).display()
                );
                k.apply(&mut config.vehicle);
                held_samples = k.samples;
            }
            Ok(None) => info!(dir = %dir.display(), "no calibration yet: learning from the drive"),
            Err(e) => warn!("{e}; learning again from the config"),
        }
    }
    let mut pipeline = super::build_gateway(&file, &config, config_path)?;
    let iface = interface
        .map(str::to_string)
        .or_else(|| config.can.as_ref().map(|c| c.interface.clone()))
        .ok_or_else(|| anyhow::anyhow!("{}: no can.interface", config_path.display()))?;
    if state_dir.is_some() {
        pipeline.enable_calibration(config.estimator_params(), CalibrationTuning::default());
    }
    info!(config = %config_path.display(), %iface, "starting");
    // One thread: the loop is one task, so nothing is shared and nothing is locked.
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    // The uplink runs on its own thread, started before the loop so its errors (a TLS file,
    // the queue directory) stop the start with a message.
    let uplink = config
        .uplink
        .as_ref()
        .map(|u| frictiond::uplink::Settings::from_config(u, config_path))
        .transpose()?
        .map(frictiond::uplink::Uplink::start)
        .transpose()?;
    let mut daemon = Daemon::new(&iface, pipeline);
    if let Some(dir) = state_dir {
        daemon = daemon.keeping_calibration(dir, learnt_for, held_samples);
    }
    let uplink = uplink.map(|(handle, uplink)| {
        daemon.set_uplink(handle);
        uplink
    });
    runtime.block_on(async {
        let shutdown = shutdown_signal()?;
        daemon.run(shutdown).await;
        anyhow::Ok(())
    })?;
    if let Some(uplink) = uplink {
        // A moment to deliver what is queued; the rest waits on disk for the next start.
        uplink.stop(UPLINK_DRAIN_AT_STOP);
    }
    Ok(())
}

/// How long `run` goes on delivering queued records after SIGTERM.
const UPLINK_DRAIN_AT_STOP: std::time::Duration = std::time::Duration::from_secs(2);

/// Completes at the first SIGTERM (systemd's stop) or SIGINT (Ctrl-C). The handlers are
/// installed here, before the daemon starts, so a signal that comes early is not lost.
fn shutdown_signal() -> anyhow::Result<impl Future<Output = ()>> {
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sigint = signal(SignalKind::interrupt())?;
    Ok(async move {
        tokio::select! {
            _ = sigterm.recv() => info!("SIGTERM: shutting down"),
            _ = sigint.recv() => info!("SIGINT: shutting down"),
        }
    })
}

/// Starts each line with its syslog priority (`<4>` for a warning): the journal takes that
/// prefix as the line's priority and strips it (`SyslogLevelPrefix=`, on by default), so
/// `journalctl -p warning` finds frictiond's warnings.
struct JournalPriority<F>(F);

impl<S, N, F> FormatEvent<S, N> for JournalPriority<F>
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
    F: FormatEvent<S, N>,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        let priority = match *event.metadata().level() {
            Level::ERROR => 3,
            Level::WARN => 4,
            Level::INFO => 6,
            Level::DEBUG | Level::TRACE => 7,
        };
        write!(writer, "<{priority}>")?;
        self.0.format_event(ctx, writer, event)
    }
}
