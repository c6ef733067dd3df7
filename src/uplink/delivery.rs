//! The delivery loop: samples become records in the queue, queued records go to the broker in
//! order, and each leaves the queue at its PUBACK.
//!
//! At most `window` publishes are outstanding. rumqttc numbers them (packet ids) as they go
//! out; since it holds nothing of ours after a CONNACK ([`super::mqtt`]), the n-th
//! [`Link::Sent`] after a [`Link::Up`] is the n-th publish asked for since, which maps each
//! packet id to its record. A [`Link::Down`] forgets what was in flight, and the next
//! [`Link::Up`] publishes again from the queue's head: records the broker had but whose PUBACK
//! was lost are sent twice (at-least-once, the same `seq`), none is skipped.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use rumqttc::{AsyncClient, QoS};
use tokio::sync::{Notify, mpsc, oneshot, watch};
use tracing::{info, warn};

use super::mqtt::Link;
use super::queue::DiskQueue;
use super::record::{Position, Record};
use super::{Sample, UplinkCounters};

/// How often the queue is fsynced and its head written.
const SYNC_PERIOD: Duration = Duration::from_secs(1);

pub struct Delivery {
    pub queue: DiskQueue,
    pub client: AsyncClient,
    pub resume: Arc<Notify>,
    pub topic: String,
    pub vehicle_id: String,
    pub broker: String,
    pub window: usize,
    pub stats: Arc<Mutex<UplinkCounters>>,
    pub fix: Option<watch::Receiver<Option<Position>>>,
    connected: bool,
    /// The next record to publish.
    next: u64,
    /// Records asked to be published whose packet id is not known yet, in order.
    unnumbered: VecDeque<u64>,
    /// Packet id → record, of publishes awaiting their PUBACK.
    in_flight: HashMap<u16, u64>,
    counters: UplinkCounters,
    queue_error_logged: bool,
    /// The same for fsync, which fails apart from the writes (and holds the publishing up).
    sync_error_logged: bool,
}

impl Delivery {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        queue: DiskQueue,
        client: AsyncClient,
        resume: Arc<Notify>,
        topic: String,
        vehicle_id: String,
        broker: String,
        window: usize,
        stats: Arc<Mutex<UplinkCounters>>,
        fix: Option<watch::Receiver<Option<Position>>>,
    ) -> Delivery {
        let counters = *stats.lock().unwrap_or_else(|p| p.into_inner());
        Delivery {
            next: queue.head(),
            queue,
            client,
            resume,
            topic,
            vehicle_id,
            broker,
            window,
            stats,
            fix,
            connected: false,
            unnumbered: VecDeque::new(),
            in_flight: HashMap::new(),
            counters,
            queue_error_logged: false,
            sync_error_logged: false,
        }
    }

    /// Runs until `stop` says how long to go on delivering (then until the queue is empty or
    /// that time has passed), or until every sender of `samples` and `stop` is gone.
    pub async fn run(
        mut self,
        mut samples: mpsc::Receiver<Sample>,
        mut links: mpsc::Receiver<Link>,
        mut stop: oneshot::Receiver<Duration>,
    ) {
        let mut sync = tokio::time::interval(SYNC_PERIOD);
        sync.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        let mut deadline: Option<tokio::time::Instant> = None;
        let mut samples_open = true;
        loop {
            if let Some(d) = deadline
                && (self.queue.is_empty() || tokio::time::Instant::now() >= d)
            {
                break;
            }
            tokio::select! {
                s = samples.recv(), if samples_open => match s {
                    Some(s) => self.on_sample(&s),
                    None => samples_open = false,
                },
                link = links.recv() => match link {
                    Some(link) => self.on_link(link),
                    None => break,
                },
                drain = &mut stop, if deadline.is_none() => {
                    // What the daemon sent before stopping is queued first.
                    while let Ok(s) = samples.try_recv() {
                        self.on_sample(&s);
                    }
                    samples_open = false;
                    // On disk now, so that it can go out within the drain.
                    self.sync();
                    self.pump();
                    let drain = drain.unwrap_or(Duration::ZERO);
                    deadline = Some(tokio::time::Instant::now() + drain);
                }
                _ = sync.tick() => {
                    self.sync();
                    self.pump();
                }
                _ = tokio::time::sleep_until(deadline.unwrap_or_else(tokio::time::Instant::now)), if deadline.is_some() => {}
            }
            self.publish_stats();
        }
        self.sync();
        let _ = self.client.try_disconnect();
        self.publish_stats();
        info!(counters = ?self.counters, "uplink: stopped");
    }

    fn on_sample(&mut self, s: &Sample) {
        let position = self.fix.as_ref().and_then(|f| *f.borrow());
        let record = Record::new(
            &self.vehicle_id,
            self.queue.next_seq(),
            s.time,
            s.status,
            s.estimate.as_ref(),
            position,
        );
        let json = serde_json::to_vec(&record).expect("a record serialises");
        match self.queue.push(json) {
            Ok(dropped) => {
                self.counters.records += 1;
                if dropped > 0 {
                    let before = self.counters.dropped_queue_full;
                    self.counters.dropped_queue_full += dropped;
                    // The first, then at powers of two: the log says so without flooding.
                    if before == 0 || self.counters.dropped_queue_full.is_power_of_two() {
                        warn!(
                            dropped_total = self.counters.dropped_queue_full,
                            queued = self.queue.len(),
                            "uplink: queue full: dropping the oldest records (counted)"
                        );
                    }
                }
                self.queue_error_logged = false;
            }
            Err(e) => {
                self.counters.lost_queue_error += 1;
                if !std::mem::replace(&mut self.queue_error_logged, true) {
                    warn!(error = %e, "uplink: cannot write the queue; records are lost until it works (counted)");
                }
            }
        }
        self.pump();
    }

    fn on_link(&mut self, link: Link) {
        match link {
            Link::Up => {
                self.connected = true;
                self.counters.connects += 1;
                self.forget_in_flight();
                info!(broker = %self.broker, queued = self.queue.len(), "uplink: connected to the broker");
                self.pump();
            }
            Link::Sent(pkid) => {
                if let Some(seq) = self.unnumbered.pop_front() {
                    self.in_flight.insert(pkid, seq);
                    self.counters.published += 1;
                }
            }
            Link::Acked(pkid) => {
                if let Some(seq) = self.in_flight.remove(&pkid) {
                    self.queue.ack(seq);
                    self.counters.acked += 1;
                }
                self.pump();
            }
            Link::Down { why, retry_in } => {
                self.counters.connect_failures += 1;
                // Every attempt: the backoff keeps these few.
                {
                    warn!(
                        broker = %self.broker,
                        error = %why,
                        retry_in_s = retry_in.as_secs_f64(),
                        queued = self.queue.len(),
                        "uplink: cannot deliver to the broker; records wait in the queue (retrying with backoff)"
                    );
                }
                self.connected = false;
                self.forget_in_flight();
                self.resume.notify_one();
            }
        }
    }

    /// After a connection change nothing is in flight: publishing starts again at the head.
    fn forget_in_flight(&mut self) {
        self.unnumbered.clear();
        self.in_flight.clear();
        self.next = self.queue.head();
    }

    /// Publishes queued records while the window has room.
    fn pump(&mut self) {
        if !self.connected {
            return;
        }
        while self.unnumbered.len() + self.in_flight.len() < self.window {
            // Only what is on disk durably (see `queue`): a record the broker has must not be
            // lost with the page cache, or its number would be another record's after a restart.
            let Some((seq, record)) =
                (self.queue.pending(self.next)).filter(|&(seq, _)| seq < self.queue.durable_end())
            else {
                break;
            };
            // Never blocks: at most `window` requests are outstanding, and the request
            // channel holds more.
            if self
                .client
                .try_publish(
                    self.topic.as_str(),
                    QoS::AtLeastOnce,
                    false,
                    record.to_vec(),
                )
                .is_err()
            {
                break;
            }
            self.unnumbered.push_back(seq);
            self.next = seq + 1;
        }
    }

    fn sync(&mut self) {
        match self.queue.sync() {
            Ok(()) => self.sync_error_logged = false,
            Err(e) => {
                if !std::mem::replace(&mut self.sync_error_logged, true) {
                    warn!(error = %e, "uplink: cannot sync the queue (nothing new is published until it can)");
                }
            }
        }
    }

    fn publish_stats(&mut self) {
        self.counters.queued = self.queue.len() as u64;
        *self.stats.lock().unwrap_or_else(|p| p.into_inner()) = self.counters;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gateway::pipeline::Status;
    use rumqttc::{EventLoop, MqttOptions, Request};

    /// A delivery over a client whose event loop is never polled: what it asks to publish is
    /// read back from the loop's request channel.
    fn delivery(dir: &std::path::Path) -> (Delivery, EventLoop) {
        let (queue, _) = DiskQueue::open(dir, 100).unwrap();
        let (client, eventloop) = AsyncClient::new(MqttOptions::new("test", "127.0.0.1", 1), 100);
        let d = Delivery::new(
            queue,
            client,
            Arc::new(Notify::new()),
            "t".into(),
            "car".into(),
            "broker".into(),
            3,
            Arc::new(Mutex::new(UplinkCounters::default())),
            None,
        );
        (d, eventloop)
    }

    /// The `seq`s of the publishes asked for since the last call.
    fn asked(eventloop: &mut EventLoop) -> Vec<u64> {
        eventloop.clean();
        eventloop
            .pending
            .drain(..)
            .filter_map(|r| match r {
                Request::Publish(p) => {
                    let r: Record = serde_json::from_slice(&p.payload).unwrap();
                    Some(r.seq)
                }
                _ => None,
            })
            .collect()
    }

    fn sample(d: &mut Delivery) {
        d.on_sample(&Sample {
            time: 0.0,
            status: Status::Ok,
            estimate: None,
        });
    }

    #[test]
    fn after_a_reconnect_publishing_starts_again_at_the_oldest_unacknowledged_record() {
        let dir = tempfile::tempdir().unwrap();
        let (mut d, mut eventloop) = delivery(dir.path());
        for _ in 0..5 {
            sample(&mut d);
        }
        assert_eq!(
            asked(&mut eventloop),
            Vec::<u64>::new(),
            "not connected yet"
        );
        d.on_link(Link::Up);
        assert_eq!(
            asked(&mut eventloop),
            Vec::<u64>::new(),
            "not fsynced yet: a power loss could give their numbers to other records"
        );
        // The loop's sync (once a second), then a window of three.
        d.sync();
        d.pump();
        assert_eq!(asked(&mut eventloop), vec![0, 1, 2]);
        d.on_link(Link::Sent(1));
        d.on_link(Link::Sent(2));
        d.on_link(Link::Acked(1));
        // Record 0 acknowledged: one more goes out.
        assert_eq!(asked(&mut eventloop), vec![3]);
        d.on_link(Link::Down {
            why: "gone".into(),
            retry_in: Duration::from_millis(1),
        });
        sample(&mut d);
        assert_eq!(
            asked(&mut eventloop),
            Vec::<u64>::new(),
            "nothing while down"
        );
        d.on_link(Link::Up);
        // Record 1 went out but its PUBACK never came: sent again, then the rest in order.
        assert_eq!(asked(&mut eventloop), vec![1, 2, 3]);
        assert_eq!(d.queue.head(), 1);
        assert_eq!(d.queue.len(), 5);
    }
}
