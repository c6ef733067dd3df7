//! The uplink: geotagged friction estimates to an MQTT broker, stored and forwarded.
//!
//! ```text
//! daemon / replay ──offer──► UplinkHandle ──bounded channel──► uplink thread
//!   (RateLimiter: on validity      (try_send: a full            Delivery: Record (+ gpsd fix)
//!    change, ≤ max_rate_hz while    channel drops and counts,    → DiskQueue (on disk first)
//!    valid, a heartbeat if not)     never waits)                 → MQTT QoS 1, PUBACK → ack
//! ```
//!
//! The CAN side never waits for the network or the disk: the uplink runs on a thread of its
//! own with its own current-thread tokio runtime, and the daemon only calls
//! [`UplinkHandle::offer`], which rate-limits, copies a [`Sample`] (no allocation) and
//! `try_send`s it. Parts, one per file: [`record`] (the JSON schema), [`rate`], [`queue`] (the
//! on-disk store and forward), [`mqtt`] (the connection task), [`delivery`] (queue ↔ broker),
//! [`gpsd`] (position), [`tls`]. The schema and topic layout are documented in docs/uplink.md.

pub mod delivery;
pub mod gpsd;
pub mod mqtt;
pub mod queue;
pub mod rate;
pub mod record;
pub mod replay_sink;
pub mod tiles;
pub mod tls;

use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{mpsc, oneshot, watch};
use tracing::{info, warn};

use crate::config::UplinkConfig;
use crate::estimator::Estimate;
use crate::gateway::pipeline::Status;

/// One output period's state, as the daemon hands it over.
#[derive(Debug, Clone, Copy)]
pub struct Sample {
    /// Seconds since the Unix epoch.
    pub time: f64,
    pub status: Status,
    pub estimate: Option<Estimate>,
}

/// What the uplink counted (the uplink thread's side).
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct UplinkCounters {
    /// Records written to the queue.
    pub records: u64,
    /// Oldest records dropped because the queue was full.
    pub dropped_queue_full: u64,
    /// Records the queue could not store (disk errors).
    pub lost_queue_error: u64,
    /// Publishes sent (a record sent again after a reconnect counts again).
    pub published: u64,
    /// PUBACKs received for them.
    pub acked: u64,
    pub connects: u64,
    pub connect_failures: u64,
    /// Records from an earlier run found in the queue at start.
    pub recovered: u64,
    /// Records waiting in the queue now.
    pub queued: u64,
}

/// The uplink's settings, resolved from the config: paths made absolute and TLS files read.
pub struct Settings {
    pub vehicle_id: String,
    pub topic: String,
    pub queue_dir: PathBuf,
    pub queue_max_records: usize,
    pub max_rate_hz: f64,
    pub heartbeat_s: f64,
    pub gpsd: Option<String>,
    pub mqtt: mqtt::Settings,
}

/// Publishes outstanding at once.
const WINDOW: u16 = 32;
/// Samples the channel from the daemon holds.
const CHANNEL: usize = 256;

/// Why the uplink cannot start.
#[derive(Debug, thiserror::Error)]
pub enum UplinkError {
    #[error("uplink TLS: {0}")]
    Tls(#[from] tls::TlsError),
    #[error("uplink queue: {0}")]
    Queue(std::io::Error),
    #[error("uplink thread: {0}")]
    Thread(std::io::Error),
}

impl Settings {
    /// The settings of `[uplink]` in the config at `config_path`.
    pub fn from_config(c: &UplinkConfig, config_path: &Path) -> Result<Settings, UplinkError> {
        let tls = match &c.ca_file {
            None => None,
            Some(ca) => {
                let client = match (&c.client_cert_file, &c.client_key_file) {
                    (Some(cert), Some(key)) => {
                        Some((c.path(config_path, cert), c.path(config_path, key)))
                    }
                    _ => None,
                };
                Some(tls::client_config(
                    &c.path(config_path, ca),
                    client.as_ref().map(|(c, k)| (c.as_path(), k.as_path())),
                )?)
            }
        };
        Ok(Settings {
            vehicle_id: c.vehicle_id.clone(),
            topic: topic(&c.topic_prefix, &c.vehicle_id),
            queue_dir: c.queue_dir(config_path),
            queue_max_records: c.queue_max_records,
            max_rate_hz: c.max_rate_hz,
            heartbeat_s: c.heartbeat_s,
            gpsd: c.gpsd.clone(),
            mqtt: mqtt::Settings {
                host: c.broker_host.clone(),
                port: c.broker_port,
                client_id: c
                    .client_id
                    .clone()
                    .unwrap_or_else(|| format!("frictiond-{}", c.vehicle_id)),
                keep_alive: Duration::from_secs(c.keep_alive_s.max(5)),
                credentials: c
                    .username
                    .clone()
                    .map(|u| (u, c.password.clone().unwrap_or_default())),
                tls,
                reconnect_max: Duration::from_secs_f64(c.reconnect_max_s),
                window: WINDOW,
            },
        })
    }
}

/// A vehicle's topic: `PREFIX/VEHICLE_ID/friction`.
pub fn topic(prefix: &str, vehicle_id: &str) -> String {
    format!("{}/{vehicle_id}/friction", prefix.trim_end_matches('/'))
}

/// The daemon's end: rate limiting and a channel that never blocks.
pub struct UplinkHandle {
    tx: mpsc::Sender<Sample>,
    limiter: rate::RateLimiter,
    /// Samples dropped because the channel was full (or the uplink gone).
    dropped: u64,
    full: bool,
}

impl UplinkHandle {
    /// A handle and the receiving end of its channel (`capacity` samples), for a consumer of
    /// one's own; [`Uplink::start`] makes one for its thread.
    pub fn channel(
        capacity: usize,
        max_rate_hz: f64,
        heartbeat_s: f64,
    ) -> (UplinkHandle, mpsc::Receiver<Sample>) {
        let (tx, rx) = mpsc::channel(capacity);
        let handle = UplinkHandle {
            tx,
            limiter: rate::RateLimiter::new(max_rate_hz, heartbeat_s),
            dropped: 0,
            full: false,
        };
        (handle, rx)
    }

    /// The state at pipeline time `t` (which paces the rate limiter) and wall time `time`
    /// (Unix seconds, written in the record). Never waits: a full channel drops the sample and
    /// counts it.
    pub fn offer(&mut self, t: f64, time: f64, status: Status, estimate: Option<&Estimate>) {
        if !self.limiter.admit(t, status == Status::Ok) {
            return;
        }
        let sample = Sample {
            time,
            status,
            estimate: estimate.copied(),
        };
        match self.tx.try_send(sample) {
            Ok(()) => self.full = false,
            Err(_) => {
                self.dropped += 1;
                if !std::mem::replace(&mut self.full, true) {
                    warn!(
                        dropped_total = self.dropped,
                        "uplink: its channel is full; dropping samples (counted; logged once per episode)"
                    );
                }
            }
        }
    }

    /// As [`UplinkHandle::offer`], but waits for room: for a replay, which has no deadline.
    /// Must not be called from inside a tokio runtime.
    pub fn offer_waiting(
        &mut self,
        t: f64,
        time: f64,
        status: Status,
        estimate: Option<&Estimate>,
    ) {
        if !self.limiter.admit(t, status == Status::Ok) {
            return;
        }
        let sample = Sample {
            time,
            status,
            estimate: estimate.copied(),
        };
        if self.tx.blocking_send(sample).is_err() {
            self.dropped += 1;
        }
    }

    /// Samples dropped at the channel.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
}

/// The uplink thread.
pub struct Uplink {
    stop: Option<oneshot::Sender<Duration>>,
    thread: Option<std::thread::JoinHandle<()>>,
    stats: Arc<Mutex<UplinkCounters>>,
}

impl Uplink {
    /// Opens the queue (errors name its directory) and starts the thread.
    pub fn start(settings: Settings) -> Result<(UplinkHandle, Uplink), UplinkError> {
        let (queue, recovered) =
            queue::DiskQueue::open(&settings.queue_dir, settings.queue_max_records)
                .map_err(UplinkError::Queue)?;
        if recovered.damaged_head || recovered.unreadable_segments > 0 {
            warn!(
                dir = %settings.queue_dir.display(),
                damaged_head = recovered.damaged_head,
                unreadable_segments = recovered.unreadable_segments,
                "uplink: the queue was damaged (its head not a number, or a segment unreadable); passed over, what is on disk is sent again"
            );
        }
        if recovered.records > 0 || recovered.unreadable_lines > 0 {
            info!(
                dir = %settings.queue_dir.display(),
                records = recovered.records,
                unreadable_lines = recovered.unreadable_lines,
                dropped = recovered.dropped,
                "uplink: records from an earlier run are queued"
            );
        }
        let stats = Arc::new(Mutex::new(UplinkCounters {
            recovered: recovered.records,
            dropped_queue_full: recovered.dropped,
            queued: queue.len() as u64,
            ..UplinkCounters::default()
        }));
        let (handle, rx) =
            UplinkHandle::channel(CHANNEL, settings.max_rate_hz, settings.heartbeat_s);
        let (stop_tx, stop_rx) = oneshot::channel();
        let thread_stats = stats.clone();
        let thread = std::thread::Builder::new()
            .name("uplink".into())
            .spawn(move || {
                let runtime = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(r) => r,
                    Err(e) => {
                        warn!(error = %e, "uplink: cannot start its runtime; no uplink");
                        return;
                    }
                };
                runtime.block_on(async move {
                    let broker = format!("{}:{}", settings.mqtt.host, settings.mqtt.port);
                    info!(%broker, topic = %settings.topic, queue = %settings.queue_dir.display(), "uplink: starting");
                    let fix = settings.gpsd.map(|address| {
                        let (fix_tx, fix_rx) = watch::channel(None);
                        tokio::spawn(gpsd::follow(address, fix_tx));
                        fix_rx
                    });
                    let window = usize::from(settings.mqtt.window);
                    let (client, links, resume) = mqtt::start(settings.mqtt);
                    let delivery = delivery::Delivery::new(
                        queue,
                        client,
                        resume,
                        settings.topic,
                        settings.vehicle_id,
                        broker,
                        window,
                        thread_stats,
                        fix,
                    );
                    delivery.run(rx, links, stop_rx).await;
                });
            })
            .map_err(UplinkError::Thread)?;
        Ok((
            handle,
            Uplink {
                stop: Some(stop_tx),
                thread: Some(thread),
                stats,
            },
        ))
    }

    /// What the uplink counted so far.
    pub fn counters(&self) -> UplinkCounters {
        *self.stats.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Stops the thread after delivering what it can within `drain` (what is left stays in
    /// the queue for the next start); returns the counters.
    pub fn stop(mut self, drain: Duration) -> UplinkCounters {
        self.shut(drain);
        self.counters()
    }

    fn shut(&mut self, drain: Duration) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(drain);
        }
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

impl Drop for Uplink {
    fn drop(&mut self) {
        self.shut(Duration::ZERO);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_channel_drops_and_counts_without_waiting() {
        let (mut handle, mut rx) = UplinkHandle::channel(2, 1000.0, 1.0);
        let e = Estimate::default();
        for i in 0..5 {
            handle.offer(f64::from(i), 0.0, Status::Ok, Some(&e));
        }
        assert_eq!(handle.dropped(), 3);
        assert_eq!(rx.try_recv().unwrap().status, Status::Ok);
        assert!(rx.try_recv().is_ok());
        assert!(rx.try_recv().is_err());
    }
}
