//! `frictiond run`: the gateway on a SocketCAN interface.
//!
//! A [`Daemon`] owns everything the loop touches: the [`Pipeline`], the socket, the
//! [`Counters`] and the episodes it logs once. [`Daemon::run`] is one task that waits for the
//! next event and hands it to a method, so a test can build a daemon, drive it with frames and
//! stop it, all in its own process (the shape of mini-redis's `server::run`):
//!
//! - frames (`socket.rs`: kernel filters for exactly the input IDs and error frames, the
//!   kernel's receive timestamps, batches into a kept buffer): [`Daemon::on_frame`] gives each
//!   to the pipeline at the time the kernel received it, on the daemon's monotonic clock;
//! - a tick at the pipeline's step period: [`Daemon::on_tick`] advances the pipeline even when
//!   no frame comes, so the output goes out on time with status "input stale" when the inputs
//!   stop, and pings the systemd watchdog, so a loop that stops ticking is restarted;
//! - with `[output] step_on` (`run --step-on`) the estimator steps on each frame of the
//!   trigger message instead, at its kernel time, and the output that is due goes out right
//!   after that step, before the next frame is read. The loop wakes on the trigger frames
//!   only (their own socket); the other inputs are read then, and at the tick. The tick then comes every half output
//!   period, for the watchdog and for the trigger stopping (none for longer than its input's
//!   timeout): the output then goes on once a period saying "input stale", the status line
//!   says "no trigger frame", and it is logged once per episode;
//! - a failing socket (interface down, removed): [`Daemon::reopen`] closes it and opens it
//!   again with backoff. A full transmit queue (ENOBUFS) drops that frame. Neither is fatal:
//!   each is counted and logged once per episode, not per frame;
//! - the `shutdown` future completes: the loop ends with a summary of the counters. The caller
//!   decides what shutdown is: `frictiond run` passes SIGTERM or SIGINT, a test a oneshot
//!   channel. The library installs no signal handlers.
//!
//! With a state directory ([`Daemon::keeping_calibration`]) the pipeline's calibration (see
//! [`crate::estimator::calibration`]) is saved there every [`CALIBRATION_SAVE_PERIOD`] and at
//! shutdown, once it has converged and has learnt more than the file holds; `frictiond run`
//! applies it at the next start.
//!
//! The daemon runs on whatever runtime its caller gives it; `frictiond run` uses a
//! current-thread one, so there is nothing to lock. systemd gets READY once the socket is open.
//!
//! Status at a glance: once a second a tick sends systemd a `STATUS=` line
//! ([`Daemon::status_line`]: μ, valid or why not, frames in and out, rejections), which
//! `systemctl status` shows, and once a minute the counters are logged at info level. Both
//! allocate a little, once a second at most, never per frame.
//!
//! A box too slow or too loaded for `estimator.rate_hz` shows as ticks that come late: the
//! pipeline steps once at a late tick and passes over the step times it missed, which are
//! counted (`steps_skipped`, beside `steps`). Once a second the tick checks the rate the
//! estimator stepped at: more than 10 % under `rate_hz` it warns once (a slower estimator is
//! valid less often), and it says so again when the rate is back within 2 % (apart, so that
//! a loaded box does not toggle it); meanwhile the status line says "behind rate_hz". A
//! reopened socket starts the step times again: the time it took was no lateness.

use std::future::Future;
use std::time::{Duration, Instant};

use socketcan::{CanFrame, EmbeddedFrame, Frame, StandardId};
use tracing::{info, warn};

mod socket;
use socket::{BusSocket, Received, Stamps};

use crate::calibration_store::{self, LearntFor, LearntKeys, StoredCalibration};
use crate::gateway::pipeline::{FrameOutcome, OutputFrame, Pipeline, Status};

/// Everything the daemon counts.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Counters {
    /// Frames read from the socket, of every kind.
    pub received: u64,
    pub decoded: u64,
    /// Remote frames, and data frames of IDs the pipeline does not map.
    pub unmapped: u64,
    pub rejected: u64,
    pub error_frames: u64,
    pub sent: u64,
    /// Output frames the socket would not take (a full queue, the interface down).
    pub send_dropped: u64,
    /// Output frames that are not a valid CAN frame (an ID or length out of range), not sent.
    pub output_unbuildable: u64,
    pub reopened: u64,
    /// Estimator steps run (those on fresh inputs; a step with stale inputs is no step).
    pub steps: u64,
    /// Step times passed over because the tick came more than a step period late: the box
    /// too slow or too loaded for `estimator.rate_hz` (see [`Pipeline::steps_skipped`]).
    pub steps_skipped: u64,
}

/// Something that happens repeatedly and is logged once per episode.
#[derive(Debug, Default)]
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

/// How many rejected frames are logged with their reason before only powers of two are.
const REJECTED_LOGGED_IN_FULL: u64 = 5;
/// The wait after a failed read before reopening, and the first backoff step.
const REOPEN_FIRST_DELAY: Duration = Duration::from_millis(100);
const REOPEN_MAX_DELAY: Duration = Duration::from_secs(2);
/// How often systemd's status line is refreshed.
const STATUS_EVERY: Duration = Duration::from_secs(1);
/// How often the counters are logged.
const COUNTERS_LOGGED_EVERY: Duration = Duration::from_secs(60);
/// How often the tick reads the wall clock beside the monotonic one, for the kernel's
/// stamps: the two drift apart by NTP's slew, at most 0.5 ms a second.
const STAMPS_RENEWED_EVERY: Duration = Duration::from_millis(100);

/// The share of a second's step times missed that starts a "falling behind" episode, and
/// the share under which it ends: apart, so that a loaded box does not toggle it.
const BEHIND_FROM: f64 = 0.10;
const BEHIND_UNTIL: f64 = 0.02;

/// How often a converged calibration is saved while the daemon runs.
pub const CALIBRATION_SAVE_PERIOD: Duration = Duration::from_secs(300);
/// A calibration is saved only once each value is known to this share of itself.
pub const CALIBRATION_SAVE_SHARE: f64 = 0.03;

/// Where the calibration is kept, and what was last written there.
struct CalibrationKeeping {
    dir: std::path::PathBuf,
    learnt_for: LearntFor,
    saved_samples: u64,
    last_save: Instant,
}

/// The gateway on one SocketCAN interface: the pipeline, the socket and what is counted.
pub struct Daemon {
    iface: String,
    pipeline: Pipeline,
    /// None until the first [`Daemon::reopen`], and while a failed socket is reopened.
    socket: Option<BusSocket>,
    /// The frames of one read; kept so a read allocates nothing.
    batch: Vec<Received>,
    /// The wall clock against the monotonic one, for the kernel's stamps; renewed by the tick.
    stamps: Option<Stamps>,
    /// Time zero of the pipeline's clock.
    started: Instant,
    counters: Counters,
    /// The interface failing (reads fail).
    down: Episode,
    /// Output frames the socket does not take.
    send_failing: Episode,
    /// Error frames on the bus.
    bus_errors: Episode,
    /// Output frames that cannot be built.
    unbuildable: Episode,
    /// No trigger frame (`[output] step_on`): outputs go out without a step.
    trigger_silent: Episode,
    /// The tick falling behind `estimator.rate_hz` (a second at a time), and since when.
    behind: Episode,
    behind_since: Option<Instant>,
    /// When the step rate was last checked, and the pipeline's step times reached then.
    rate_checked: Option<(Instant, u64)>,
    rejected_logged: u64,
    /// The systemd watchdog's interval, when it is on.
    watchdog: Option<Duration>,
    last_ping: Instant,
    /// The output frames due at a tick; kept so a tick allocates nothing.
    due: Vec<OutputFrame>,
    calibration: Option<CalibrationKeeping>,
    /// The status of the last output frame.
    status: Option<Status>,
    /// When the status line was last sent (None: not yet).
    status_sent: Option<Instant>,
    counters_logged: Instant,
    /// Estimates to the MQTT uplink (`[uplink]`), which runs apart and never makes this wait.
    uplink: Option<crate::uplink::UplinkHandle>,
}

/// What the loop waits for.
enum Event {
    Read(std::io::Result<()>),
    Tick,
    Shutdown,
}

impl Daemon {
    /// A daemon for `iface`. Nothing is opened yet: [`Daemon::run`] opens the socket (or
    /// [`Daemon::reopen`], to have it open before the loop starts).
    pub fn new(iface: &str, pipeline: Pipeline) -> Daemon {
        let now = Instant::now();
        Daemon {
            iface: iface.to_string(),
            pipeline,
            socket: None,
            batch: Vec::with_capacity(2 * socket::BATCH),
            stamps: None,
            started: now,
            counters: Counters::default(),
            down: Episode::default(),
            send_failing: Episode::default(),
            bus_errors: Episode::default(),
            unbuildable: Episode::default(),
            trigger_silent: Episode::default(),
            behind: Episode::default(),
            behind_since: None,
            rate_checked: None,
            rejected_logged: 0,
            watchdog: sd_notify::watchdog_enabled(),
            last_ping: now,
            due: Vec::new(),
            calibration: None,
            status: None,
            status_sent: None,
            counters_logged: now,
            uplink: None,
        }
    }

    /// Saves the pipeline's calibration into `dir` (see the module doc), as learnt for the
    /// configured vehicle `learnt_for`, once it has learnt from more than the `held_samples`
    /// of the file there (0 without one). The pipeline must have its calibration enabled.
    pub fn keeping_calibration(
        mut self,
        dir: std::path::PathBuf,
        learnt_for: LearntFor,
        held_samples: u64,
    ) -> Self {
        self.calibration = Some(CalibrationKeeping {
            dir,
            learnt_for,
            saved_samples: held_samples,
            last_save: Instant::now(),
        });
        self
    }

    /// Writes the calibration if it has converged and learnt more since the last write.
    fn save_calibration(&mut self) {
        let Some(keep) = &mut self.calibration else {
            return;
        };
        keep.last_save = Instant::now();
        let Some(c) = self
            .pipeline
            .calibration()
            .filter(|c| c.is_converged(CALIBRATION_SAVE_SHARE) && c.samples > keep.saved_samples)
        else {
            return;
        };
        let stored = StoredCalibration {
            version: calibration_store::VERSION,
            learnt_for: keep.learnt_for,
            vehicle: LearntKeys::from(&c),
        };
        match calibration_store::save(&keep.dir, &stored) {
            Ok(()) => {
                keep.saved_samples = c.samples;
                info!(
                    steering_ratio = c.steering_ratio,
                    tire_stiffness_front = c.stiffness.front,
                    tire_stiffness_rear = c.stiffness.rear,
                    samples = c.samples,
                    dir = %keep.dir.display(),
                    "calibration saved"
                );
            }
            Err(e) => warn!(dir = %keep.dir.display(), error = %e, "cannot save the calibration"),
        }
    }

    /// Hands each output period's state to the uplink as well.
    pub fn set_uplink(&mut self, uplink: crate::uplink::UplinkHandle) {
        self.uplink = Some(uplink);
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Seconds on the pipeline's clock: monotonic, from the daemon's creation.
    fn now(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// `instant` on the pipeline's clock.
    fn clock(&self, instant: Instant) -> f64 {
        instant
            .saturating_duration_since(self.started)
            .as_secs_f64()
    }

    /// Runs until `shutdown` completes; returns the counters, also logged as "stopped".
    pub async fn run(mut self, shutdown: impl Future) -> Counters {
        tokio::pin!(shutdown);
        let opened = self.socket.is_some()
            || tokio::select! {
                _ = self.reopen() => true,
                _ = &mut shutdown => false,
            };
        if opened {
            info!(
                iface = %self.iface,
                inputs = ?self.pipeline.input_ids().iter().map(|(id, _)| format!("0x{id:X}")).collect::<Vec<_>>(),
                output = format!("0x{:03X}", self.pipeline.output_id()),
                step_on = self.pipeline.trigger_message().map_or("the tick".to_string(), |m| m.to_string()),
                "running"
            );
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Ready]);
            self.serve(shutdown.as_mut()).await;
        }
        let _ = sd_notify::notify(&[sd_notify::NotifyState::Stopping]);
        self.save_calibration();
        info!(counters = ?self.counters, "stopped");
        self.counters
    }

    /// After a failed read: reopens the socket with backoff (no ticks meanwhile: no frame
    /// could go out). False when `shutdown` completed first.
    async fn recover_from(
        &mut self,
        e: std::io::Error,
        shutdown: std::pin::Pin<&mut impl Future>,
    ) -> bool {
        if self.down.hit() {
            warn!(iface = %self.iface, error = %e, "reading the interface failed; reopening with backoff");
        }
        self.counters.reopened += 1;
        tokio::select! {
            _ = shutdown => false,
            _ = self.reopen() => true,
        }
    }

    /// The loop, from an open socket until `shutdown` completes.
    async fn serve(&mut self, mut shutdown: std::pin::Pin<&mut impl Future>) {
        let period = Duration::from_secs_f64(self.pipeline.tick_period());
        let mut tick = tokio::time::interval(period);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            let event = match &self.socket {
                Some(socket) => tokio::select! {
                    _ = &mut shutdown => Event::Shutdown,
                    read = socket.read_batch(&mut self.batch) => Event::Read(read),
                    _ = tick.tick() => Event::Tick,
                },
                // Not reached from `run`, which opens the socket first; without one, open it.
                None => tokio::select! {
                    _ = &mut shutdown => Event::Shutdown,
                    _ = self.reopen() => continue,
                },
            };
            match event {
                Event::Shutdown => return,
                Event::Read(Ok(())) => self.on_batch(Instant::now()),
                Event::Read(Err(e)) => {
                    if !self.recover_from(e, shutdown.as_mut()).await {
                        return;
                    }
                }
                Event::Tick => {
                    // One clock reading for the frames queued since the last tick and the tick.
                    let now = Instant::now();
                    // With step_on, the other inputs' socket is read only with a trigger frame
                    // or here; on the fixed tick the loop reads every frame as it comes.
                    let socket = self
                        .socket
                        .as_ref()
                        .filter(|_| self.pipeline.trigger_message().is_some());
                    match socket.map(|s| s.drain(&mut self.batch)) {
                        Some(Err(e)) => {
                            if !self.recover_from(e, shutdown.as_mut()).await {
                                return;
                            }
                            continue;
                        }
                        Some(Ok(())) => self.on_batch(now),
                        None => {}
                    }
                    self.tick_at(now);
                }
            }
        }
    }

    /// The frames of one read, each at its kernel receive time, `now` being when they were
    /// read: one clock reading a batch (under emulation a reading costs more than decoding a
    /// frame).
    fn on_batch(&mut self, now: Instant) {
        let mut stamps = self.stamps.take().unwrap_or_else(Stamps::now);
        let batch = std::mem::take(&mut self.batch);
        for r in &batch {
            let t = self.clock(stamps.arrival(now, r.stamp));
            self.on_frame_at(r.frame, t);
        }
        self.batch = batch;
        self.stamps = Some(stamps);
    }

    /// One frame read from the socket, at the current time.
    pub fn on_frame(&mut self, frame: CanFrame) {
        self.on_frame_at(frame, self.now());
    }

    /// One frame that arrived at `t` on the pipeline's clock. With `[output] step_on`, a
    /// trigger frame steps the estimator and its output goes out at once.
    fn on_frame_at(&mut self, frame: CanFrame, t: f64) {
        self.counters.received += 1;
        if let Some(failures) = self.down.clear() {
            info!(iface = %self.iface, failures, "the interface works again");
        }
        let f = match frame {
            CanFrame::Error(e) => {
                self.counters.error_frames += 1;
                if self.bus_errors.hit() {
                    warn!(iface = %self.iface, error = ?e.into_error(), "error frames on the bus (counted; logged once per episode)");
                }
                return;
            }
            CanFrame::Remote(_) => {
                self.counters.unmapped += 1;
                return;
            }
            CanFrame::Data(f) => f,
        };
        if self.bus_errors.clear().is_some() {
            info!(iface = %self.iface, "no more error frames");
        }
        match self
            .pipeline
            .on_frame(t, f.raw_id(), f.is_extended(), f.data())
        {
            FrameOutcome::Decoded => {
                self.counters.decoded += 1;
                if self.pipeline.trigger_message().is_some() {
                    self.advance(t);
                }
            }
            FrameOutcome::Unmapped => self.counters.unmapped += 1,
            FrameOutcome::Rejected(why) => {
                self.counters.rejected += 1;
                // The first few with their reason, then a count now and then.
                if self.rejected_logged < REJECTED_LOGGED_IN_FULL
                    || self.counters.rejected.is_power_of_two()
                {
                    warn!(reason = %why, total = self.counters.rejected, "frame rejected");
                    self.rejected_logged += 1;
                }
            }
        }
    }

    /// Advances the pipeline to the current time, sends the output frames that are due and
    /// pings the systemd watchdog.
    pub fn on_tick(&mut self) {
        self.tick_at(Instant::now());
    }

    /// [`Daemon::on_tick`] at `now`: one clock reading for the whole tick.
    fn tick_at(&mut self, now: Instant) {
        self.advance(self.clock(now));
        match self.stamps.as_mut() {
            Some(s) if s.is_older_than(now, STAMPS_RENEWED_EVERY) => s.renew(),
            Some(_) => {}
            None => self.stamps = Some(Stamps::now()),
        }
        if (self.calibration.as_ref())
            .is_some_and(|k| now.saturating_duration_since(k.last_save) >= CALIBRATION_SAVE_PERIOD)
        {
            self.save_calibration();
        }
        self.report(now);
        if let Some(interval) = self.watchdog
            && now.saturating_duration_since(self.last_ping) >= interval / 2
        {
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Watchdog]);
            self.last_ping = now;
        }
    }

    /// Advances the pipeline to `t` and sends the output frames that are due.
    fn advance(&mut self, t: f64) {
        let mut due = std::mem::take(&mut self.due);
        due.clear();
        if self.pipeline.advance(t, &mut due) {
            self.counters.steps += 1;
        }
        self.counters.steps_skipped = self.pipeline.steps_skipped();
        if !due.is_empty() {
            self.note_trigger();
        }
        for o in &due {
            self.send(o);
        }
        if let Some(o) = due.last() {
            self.status = Some(o.status);
        }
        if let (Some(uplink), Some(last)) = (self.uplink.as_mut(), due.last()) {
            let wall = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64());
            let estimate = self.pipeline.last_estimate();
            uplink.offer(last.time, wall, last.status, estimate);
        }
        self.due = due;
    }

    /// After an output: logs the trigger message stopping (once, at the first output without
    /// a step) and coming back, with the count of outputs without a step.
    fn note_trigger(&mut self) {
        let Some(message) = self.pipeline.trigger_message() else {
            return;
        };
        if self.pipeline.trigger_late() {
            if self.trigger_silent.hit() {
                warn!(
                    trigger = %message,
                    "no trigger frame (output.step_on) for half an output period: the estimator does not step, the output says input stale"
                );
            }
        } else if let Some(outputs) = self.trigger_silent.clear() {
            info!(trigger = %message, outputs, "trigger frames again: stepping on them");
        }
    }

    /// The status line systemd shows: `μ 0.52, valid | frames in 1234, out 56 | rejected 0`,
    /// with the reason when μ is not valid and the rejections by input and by check.
    pub fn status_line(&self) -> String {
        let mu = match self.pipeline.last_estimate() {
            Some(e) => format!("μ {:.2}", e.mu),
            None => "μ none".to_string(),
        };
        let state = match self.status {
            None => "starting",
            Some(Status::Ok) => "valid",
            Some(Status::NotExcited) => "not valid: not excited",
            Some(Status::InputStale) if self.pipeline.trigger_late() => {
                "not valid: input stale (no trigger frame)"
            }
            Some(Status::InputStale) => "not valid: input stale",
            Some(Status::Fault) => "not valid: input fault",
        };
        let c = &self.counters;
        let mut line = format!(
            "{mu}, {state} | frames in {}, out {} | rejected {}",
            c.received, c.sent, c.rejected
        );
        let mut reasons = Vec::new();
        let checks = self.pipeline.integrity_failures();
        if checks > 0 {
            reasons.push(format!("checks {checks}"));
        }
        for (q, r) in self.pipeline.input_rejections() {
            let name = q.config_name();
            if r.disqualified > 0 {
                reasons.push(format!("{name} disqualified {}", r.disqualified));
            }
            if r.implausible > 0 {
                reasons.push(format!("{name} implausible {}", r.implausible));
            }
        }
        if !reasons.is_empty() {
            line.push_str(&format!(" ({})", reasons.join(", ")));
        }
        if c.send_dropped > 0 {
            line.push_str(&format!(" | send dropped {}", c.send_dropped));
        }
        if self.behind.active {
            line.push_str(&format!(
                " | behind rate_hz, steps skipped {}",
                c.steps_skipped
            ));
        }
        line
    }

    /// Once a second, on the tick: the rate at which the estimator stepped since the last
    /// check (its step times reached, with or without fresh inputs) against `rate_hz`. A
    /// share missed above [`BEHIND_FROM`] starts a "falling behind" episode, one under
    /// [`BEHIND_UNTIL`] ends it, each logged once. Not with `[output] step_on`, where the
    /// trigger frames set the steps.
    fn check_step_rate(&mut self, now: Instant) {
        let due = self.pipeline.steps_due();
        let Some((checked, due_then)) = self.rate_checked else {
            self.rate_checked = Some((now, due));
            return;
        };
        let elapsed = now.saturating_duration_since(checked).as_secs_f64();
        if elapsed < STATUS_EVERY.as_secs_f64() || self.pipeline.trigger_message().is_some() {
            return;
        }
        self.rate_checked = Some((now, due));
        let configured = 1.0 / self.pipeline.step_period();
        let rate = (due - due_then) as f64 / elapsed;
        let missed = 1.0 - rate / configured;
        if missed > BEHIND_FROM {
            if self.behind.hit() {
                self.behind_since = Some(now);
                warn!(
                    rate_hz = format!("{rate:.0}"),
                    configured_hz = configured,
                    "the estimator falls behind estimator.rate_hz (a slow or loaded box): it steps less often, and is valid less often; step times passed over are counted (steps_skipped)"
                );
            }
        } else if missed < BEHIND_UNTIL && self.behind.clear().is_some() {
            let since = self.behind_since.take().unwrap_or(now);
            info!(
                rate_hz = format!("{rate:.0}"),
                behind_s = format!("{:.0}", now.saturating_duration_since(since).as_secs_f64()),
                steps_skipped = self.counters.steps_skipped,
                "the estimator keeps estimator.rate_hz again"
            );
        }
    }

    /// Sends the status line once a second and logs the counters once a minute.
    fn report(&mut self, now: Instant) {
        self.check_step_rate(now);
        if self
            .status_sent
            .is_none_or(|sent| now.saturating_duration_since(sent) >= STATUS_EVERY)
        {
            let line = self.status_line();
            let _ = sd_notify::notify(&[sd_notify::NotifyState::Status(&line)]);
            self.status_sent = Some(now);
        }
        if now.saturating_duration_since(self.counters_logged) >= COUNTERS_LOGGED_EVERY {
            let rejections: Vec<_> = self
                .pipeline
                .input_rejections()
                .map(|(q, r)| (q.config_name(), r))
                .collect();
            info!(
                counters = ?self.counters,
                integrity_failures = self.pipeline.integrity_failures(),
                input_rejections = ?rejections,
                status = self.status_line(),
                "counters"
            );
            self.counters_logged = now;
        }
    }

    fn send(&mut self, o: &OutputFrame) {
        let Some(frame) = to_frame(o) else {
            self.counters.output_unbuildable += 1;
            if self.unbuildable.hit() {
                warn!(
                    id = format!("0x{:X}", o.id),
                    len = o.len,
                    "the output frame is not a valid CAN frame; not sent (counted; logged once)"
                );
            }
            return;
        };
        let written = match &self.socket {
            Some(socket) => socket.try_write(&frame),
            None => Err(std::io::ErrorKind::NotConnected.into()),
        };
        match written {
            Ok(()) => {
                self.counters.sent += 1;
                if let Some(dropped) = self.send_failing.clear() {
                    info!(iface = %self.iface, dropped, "transmitting again");
                }
            }
            Err(e) => {
                self.counters.send_dropped += 1;
                if self.send_failing.hit() {
                    warn!(iface = %self.iface, error = %e, "cannot transmit (queue full or interface down); dropping output frames");
                }
            }
        }
    }

    /// Closes the socket (if one is open) and opens it again, retrying with backoff until it
    /// works. Dropped midway (at shutdown), it leaves the daemon without a socket.
    pub async fn reopen(&mut self) {
        if self.socket.take().is_some() {
            // A moment for the interface before the first try.
            tokio::time::sleep(REOPEN_FIRST_DELAY).await;
        }
        let mut delay = REOPEN_FIRST_DELAY;
        let mut logged = false;
        loop {
            let trigger = (self.pipeline.trigger_message()).map(|m| (m.id, m.extended));
            match BusSocket::open(&self.iface, &self.pipeline.input_ids(), trigger) {
                Ok(s) => {
                    self.socket = Some(s);
                    // No tick came while the socket was reopened: that was no lateness.
                    self.pipeline.restart_step_times();
                    self.rate_checked = None;
                    return;
                }
                Err(e) => {
                    if !logged {
                        warn!(iface = %self.iface, error = %e, "cannot open the CAN interface; retrying with backoff");
                        logged = true;
                    }
                }
            }
            tokio::time::sleep(delay).await;
            delay = (delay * 2).min(REOPEN_MAX_DELAY);
        }
    }
}

/// The CAN frame of an output frame; None if its ID is not a standard ID or its length is
/// over 8 (the pipeline checks both when it is built, so this is a guard, not a path).
fn to_frame(o: &OutputFrame) -> Option<CanFrame> {
    let id = StandardId::new(u16::try_from(o.id).ok()?)?;
    CanFrame::new(id, o.data.get(..o.len)?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::can::dbc::Database;
    use crate::config::Config;
    use crate::gateway::PROJECT_DBC;
    use socketcan::{CanErrorFrame, CanRemoteFrame};

    /// A daemon of examples/frictiond.toml that has no socket (none is needed to count frames).
    fn unopened_daemon() -> Daemon {
        let config = Config::parse(include_str!("../examples/frictiond.toml")).unwrap();
        let db = Database::parse(PROJECT_DBC).unwrap();
        Daemon::new("vcan-unopened", Pipeline::new(&config, db, None).unwrap())
    }

    fn data_frame(id: u16, data: &[u8]) -> CanFrame {
        CanFrame::new(StandardId::new(id).unwrap(), data).unwrap()
    }

    #[test]
    fn frames_are_counted_by_what_became_of_them() {
        let mut daemon = unopened_daemon();
        // VEHICLE_DYNAMICS (0x101) of the wrong length, then a good one; an ID the example
        // does not map; a remote frame; an error frame.
        daemon.on_frame(data_frame(0x101, &[0]));
        daemon.on_frame(data_frame(0x101, &[0; 8]));
        daemon.on_frame(data_frame(0x555, &[0; 8]));
        let remote = CanRemoteFrame::new_remote(StandardId::new(0x101).unwrap(), 8).unwrap();
        daemon.on_frame(CanFrame::Remote(remote));
        let error = CanErrorFrame::new_error(0x004, &[0, 0x08, 0, 0, 0, 0, 0, 0]).unwrap();
        daemon.on_frame(CanFrame::Error(error));
        assert_eq!(
            daemon.counters(),
            Counters {
                received: 5,
                decoded: 1,
                unmapped: 2,
                rejected: 1,
                error_frames: 1,
                ..Counters::default()
            }
        );
    }

    #[test]
    fn an_output_frame_due_without_a_socket_is_counted_as_dropped() {
        let mut daemon = unopened_daemon();
        // The first tick is the first output period: the estimate and its bounds are due.
        daemon.on_tick();
        let c = daemon.counters();
        assert_eq!((c.sent, c.send_dropped, c.output_unbuildable), (0, 2, 0));
    }

    fn output(id: u32, len: usize) -> OutputFrame {
        OutputFrame {
            time: 0.0,
            id,
            data: [0; 8],
            len,
            status: crate::gateway::pipeline::Status::Ok,
        }
    }

    #[test]
    fn only_standard_ids_and_classic_lengths_make_output_frames() {
        assert!(to_frame(&output(0x3A0, 8)).is_some());
        assert!(to_frame(&output(0x7FF, 0)).is_some());
        assert!(to_frame(&output(0x800, 8)).is_none());
        // Not truncated to 16 bits (0x107FF would become 0x7FF).
        assert!(to_frame(&output(0x1_07FF, 8)).is_none());
        assert!(to_frame(&output(0x3A0, 9)).is_none());
    }

    #[test]
    fn each_output_period_is_offered_to_the_uplink() {
        let mut daemon = unopened_daemon();
        let (handle, mut rx) = crate::uplink::UplinkHandle::channel(8, 100.0, 30.0);
        daemon.set_uplink(handle);
        // No input yet: the first period's output says "input stale", and so does the sample.
        daemon.on_tick();
        let sample = rx.try_recv().expect("one sample a period");
        assert_eq!(sample.status, crate::gateway::pipeline::Status::InputStale);
        assert!(sample.time > 1.7e9, "wall-clock time: {}", sample.time);
        assert!(rx.try_recv().is_err());
    }

    /// Ticks from `from` every `every` for `seconds`, each after a fresh set of inputs;
    /// returns when the next would be. Each is late as a timer is, by 0.5 ms and 1 µs more
    /// each tick: not on the pipeline's step times exactly, which would be a tie that the
    /// sum of periods breaks either way.
    fn tick_with_inputs(
        daemon: &mut Daemon,
        from: Instant,
        every: Duration,
        seconds: f64,
    ) -> Instant {
        for k in 0.. {
            let due = from + every * k;
            if due.saturating_duration_since(from).as_secs_f64() >= seconds {
                return due;
            }
            let now = due + Duration::from_micros(500 + u64::from(k));
            let t = daemon.clock(now);
            for id in [0x101, 0x102, 0x104] {
                daemon.on_frame_at(data_frame(id, &[0; 8]), t);
            }
            daemon.tick_at(now);
        }
        unreachable!()
    }

    #[test]
    fn a_tick_that_falls_behind_the_step_rate_is_counted_and_is_an_episode() {
        let mut daemon = unopened_daemon();
        let on_time = Duration::from_millis(10);
        let started = daemon.started;
        // The first step sets the step times: every 10 ms from 0.
        daemon.tick_at(started);
        let now = tick_with_inputs(&mut daemon, started + on_time, on_time, 1.5);
        let c = daemon.counters();
        assert_eq!((c.steps, c.steps_skipped), (150, 0), "a step a tick: {c:?}");
        assert!(!daemon.behind.active);

        // A tick every 35 ms: 2 step times of 3.5 passed over at each but the first.
        let now = tick_with_inputs(&mut daemon, now, Duration::from_millis(35), 2.0);
        let c = daemon.counters();
        assert!(daemon.behind.active, "falling behind: {c:?}");
        assert_eq!((c.steps, c.steps_skipped), (150 + 58, 2 * 57), "{c:?}");
        assert!(
            daemon
                .status_line()
                .ends_with(&format!("| behind rate_hz, steps skipped {}", 2 * 57)),
            "{}",
            daemon.status_line()
        );

        // Back on time: the episode ends at the second check after the return (the first
        // still covers 35 ms ticks), within 2 s.
        tick_with_inputs(&mut daemon, now, on_time, 2.5);
        assert!(!daemon.behind.active);
        let skipped_at_return = 2 * 57 + 2;
        assert_eq!(daemon.counters().steps_skipped, skipped_at_return);
        assert!(!daemon.status_line().contains("behind"));
    }

    #[test]
    fn an_episode_is_logged_at_its_start_and_reports_its_count_at_its_end() {
        let mut e = Episode::default();
        assert_eq!(e.clear(), None);
        assert!(e.hit());
        assert!(!e.hit());
        assert!(!e.hit());
        assert_eq!(e.clear(), Some(3));
        assert_eq!(e.clear(), None);
        assert!(e.hit());
    }
}
