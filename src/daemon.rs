//! `frictiond run`: the gateway on a SocketCAN interface.
//!
//! One task on a current-thread tokio runtime, so there is nothing to lock:
//!
//! - the socket has kernel receive filters for exactly the input IDs (and error frames), and
//!   every frame goes to the [`Pipeline`] with its arrival time on the monotonic clock;
//! - a tick at the estimator's rate advances the pipeline even when no frame comes, so the
//!   output goes out on time with status "input stale" when the inputs stop;
//! - SIGTERM or SIGINT ends the loop cleanly, with a summary of the counters;
//! - systemd gets READY once the socket is open, and watchdog pings from the tick, so a loop
//!   that stops ticking is restarted by systemd;
//! - a failing socket (interface down, removed) is closed and reopened with backoff; a full
//!   transmit queue (ENOBUFS) drops that frame. Neither is fatal: each is counted and logged
//!   once per episode, not per frame.

use std::path::Path;
use std::time::{Duration, Instant};

use socketcan::tokio::CanSocket;
use socketcan::{CanFilter, CanFrame, EmbeddedFrame, Frame, SocketOptions, StandardId};
use tokio::signal::unix::{SignalKind, signal};
use tracing::{info, warn};

use crate::gateway::pipeline::{FrameOutcome, OutputFrame, Pipeline};

/// Everything the daemon counts.
#[derive(Debug, Default, Clone, Copy, serde::Serialize)]
pub struct Counters {
    pub received: u64,
    pub decoded: u64,
    pub unmapped: u64,
    pub rejected: u64,
    pub error_frames: u64,
    pub sent: u64,
    pub send_dropped: u64,
    pub reopened: u64,
}

/// Something that happens repeatedly and is logged once per episode.
#[derive(Default)]
struct Episode {
    active: bool,
    count: u64,
}

impl Episode {
    /// Returns true when this occurrence starts a new episode (log it).
    fn hit(&mut self) -> bool {
        self.count += 1;
        !std::mem::replace(&mut self.active, true)
    }

    /// Returns the count of the episode that just ended, if one was active.
    fn clear(&mut self) -> Option<u64> {
        if std::mem::replace(&mut self.active, false) {
            Some(std::mem::take(&mut self.count))
        } else {
            None
        }
    }
}

fn open(iface: &str, pipeline: &Pipeline) -> std::io::Result<CanSocket> {
    let socket = CanSocket::open(iface)?;
    let mut filters: Vec<CanFilter> = pipeline
        .input_ids()
        .iter()
        .map(|&(id, extended)| {
            if extended {
                CanFilter::new(
                    id | libc::CAN_EFF_FLAG,
                    libc::CAN_EFF_MASK | libc::CAN_EFF_FLAG,
                )
            } else {
                // The EFF flag in the mask, so a standard filter does not pass extended IDs.
                CanFilter::new(id, libc::CAN_SFF_MASK | libc::CAN_EFF_FLAG)
            }
        })
        .collect();
    if filters.is_empty() {
        filters.push(CanFilter::new(0, 0));
    }
    socket.set_filters(&filters)?;
    socket.set_error_filter_accept_all()?;
    Ok(socket)
}

/// Opens the socket, retrying with backoff until it works or a signal arrives.
async fn open_with_backoff(
    iface: &str,
    pipeline: &Pipeline,
    stop: &mut tokio::sync::watch::Receiver<bool>,
) -> Option<CanSocket> {
    let mut delay = Duration::from_millis(100);
    let mut logged = false;
    loop {
        match open(iface, pipeline) {
            Ok(s) => return Some(s),
            Err(e) => {
                if !logged {
                    warn!(%iface, error = %e, "cannot open the CAN interface; retrying with backoff");
                    logged = true;
                }
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(delay) => {}
            _ = stop.changed() => return None,
        }
        delay = (delay * 2).min(Duration::from_secs(2));
    }
}

fn to_frame(o: &OutputFrame) -> Option<CanFrame> {
    CanFrame::new(StandardId::new(o.id as u16)?, &o.data[..o.len])
}

/// Runs until SIGTERM/SIGINT.
pub fn run(
    config_path: &Path,
    iface: &str,
    mut pipeline: Pipeline,
    rate_hz: f64,
) -> anyhow::Result<Counters> {
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(async move {
        let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
        let mut sigterm = signal(SignalKind::terminate())?;
        let mut sigint = signal(SignalKind::interrupt())?;
        tokio::spawn(async move {
            tokio::select! {
                _ = sigterm.recv() => info!("SIGTERM: shutting down"),
                _ = sigint.recv() => info!("SIGINT: shutting down"),
            }
            let _ = stop_tx.send(true);
        });

        let start = Instant::now();
        let now = move || start.elapsed().as_secs_f64();
        let mut counters = Counters::default();
        let mut down = Episode::default();
        let mut enobufs = Episode::default();
        let mut errors = Episode::default();
        let mut rejected_logged = 0u64;
        let watchdog = sd_notify::watchdog_enabled();
        let mut last_ping = Instant::now();

        let Some(mut socket) = open_with_backoff(iface, &pipeline, &mut stop_rx).await else {
            return Ok(counters);
        };
        info!(
            config = %config_path.display(),
            %iface,
            inputs = ?pipeline.input_ids().iter().map(|(id, _)| format!("0x{id:X}")).collect::<Vec<_>>(),
            output = format!("0x{:03X}", pipeline.output_id()),
            "running"
        );
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / rate_hz));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut due = Vec::new();
        loop {
            tokio::select! {
                _ = stop_rx.changed() => break,
                read = socket.read_frame() => match read {
                    Ok(frame) => {
                        counters.received += 1;
                        if let Some(n) = down.clear() {
                            info!(%iface, failures = n, "the interface works again");
                        }
                        match frame {
                            CanFrame::Error(e) => {
                                counters.error_frames += 1;
                                if errors.hit() {
                                    warn!(%iface, error = ?e.into_error(), "error frames on the bus (counted; logged once per episode)");
                                }
                            }
                            CanFrame::Remote(_) => counters.unmapped += 1,
                            CanFrame::Data(f) => {
                                if errors.clear().is_some() {
                                    info!(%iface, "no more error frames");
                                }
                                let t = now();
                                match pipeline.on_frame(t, f.raw_id(), f.is_extended(), f.data()) {
                                    FrameOutcome::Decoded => counters.decoded += 1,
                                    FrameOutcome::Unmapped => counters.unmapped += 1,
                                    FrameOutcome::Rejected(why) => {
                                        counters.rejected += 1;
                                        // The first few with their reason, then a count now and then.
                                        if rejected_logged < 5 || counters.rejected.is_power_of_two() {
                                            warn!(reason = %why, total = counters.rejected, "frame rejected");
                                            rejected_logged += 1;
                                        }
                                    }
                                }
                            }
                        }
                    }
                    Err(e) => {
                        if down.hit() {
                            warn!(%iface, error = %e, "reading the interface failed; reopening with backoff");
                        }
                        counters.reopened += 1;
                        drop(socket);
                        tokio::time::sleep(Duration::from_millis(100)).await;
                        match open_with_backoff(iface, &pipeline, &mut stop_rx).await {
                            Some(s) => socket = s,
                            None => break,
                        }
                    }
                },
                _ = tick.tick() => {
                    due.clear();
                    pipeline.advance(now(), &mut due);
                    for o in &due {
                        let Some(frame) = to_frame(o) else { continue };
                        match socket.try_write_frame(frame) {
                            Ok(()) => {
                                counters.sent += 1;
                                if let Some(n) = enobufs.clear() {
                                    info!(%iface, dropped = n, "transmitting again");
                                }
                            }
                            Err(e) => {
                                counters.send_dropped += 1;
                                if enobufs.hit() {
                                    warn!(%iface, error = %e, "cannot transmit (queue full or interface down); dropping output frames");
                                }
                            }
                        }
                    }
                    if let Some(interval) = watchdog
                        && last_ping.elapsed() >= interval / 2
                    {
                        let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
                        last_ping = Instant::now();
                    }
                }
            }
        }
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
        info!(?counters, "stopped");
        Ok(counters)
    })
}
