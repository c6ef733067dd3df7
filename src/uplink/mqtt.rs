//! The MQTT connection: rumqttc's event loop in a task of its own, its events turned into
//! [`Link`] messages for the delivery loop, and reconnection with backoff.
//!
//! rumqttc's `EventLoop::poll` must be polled without being cancelled, so it gets its own
//! task rather than a branch of the delivery loop's `select!`. After a connection error the
//! task waits until the delivery loop has seen the [`Link::Down`] (and so stopped publishing)
//! before it reconnects: anything still in rumqttc's request channel is then cleared
//! (`EventLoop::clean`, and the clean session's CONNACK empties its pending list), so after
//! each CONNACK rumqttc holds nothing of ours and the delivery loop republishes from its own
//! queue. That keeps one source of truth for what the broker has: the on-disk queue.

use std::sync::Arc;
use std::time::Duration;

use rumqttc::{
    AsyncClient, ConnectReturnCode, ConnectionError, Event, EventLoop, Incoming, MqttOptions,
    Outgoing, Transport,
};
use tokio::sync::{Notify, mpsc};

/// What happened to the connection, in order.
#[derive(Debug)]
pub enum Link {
    /// Connected (CONNACK accepted); nothing is in flight.
    Up,
    /// The next publish asked for went out with this packet id.
    Sent(u16),
    /// The broker acknowledged (PUBACK) this packet id.
    Acked(u16),
    /// The connection failed or was refused; the next attempt comes after `retry_in`.
    Down { why: String, retry_in: Duration },
}

/// Where and how to connect.
pub struct Settings {
    pub host: String,
    pub port: u16,
    pub client_id: String,
    pub keep_alive: Duration,
    pub credentials: Option<(String, String)>,
    pub tls: Option<Arc<rustls::ClientConfig>>,
    pub reconnect_max: Duration,
    /// Publishes the delivery loop may have outstanding; rumqttc gets room for twice as many
    /// packet ids, so an id is never reused while its publish is unacknowledged.
    pub window: u16,
}

const FIRST_DELAY: Duration = Duration::from_millis(250);

/// Starts the connection task. `resume` is to be notified after each [`Link::Down`] is handled.
pub fn start(s: Settings) -> (AsyncClient, mpsc::Receiver<Link>, Arc<Notify>) {
    let mut options = MqttOptions::new(s.client_id, s.host, s.port);
    options
        .set_keep_alive(s.keep_alive)
        // A clean session: the broker keeps nothing of ours; the queue does.
        .set_clean_session(true)
        .set_inflight(s.window.saturating_mul(2).max(2));
    if let Some((user, password)) = s.credentials {
        options.set_credentials(user, password);
    }
    if let Some(tls) = s.tls {
        options.set_transport(Transport::tls_with_config(
            rumqttc::TlsConfiguration::Rustls(tls),
        ));
    }
    let (client, eventloop) = AsyncClient::new(options, usize::from(s.window) + 16);
    let (tx, rx) = mpsc::channel(4 * usize::from(s.window) + 64);
    let resume = Arc::new(Notify::new());
    tokio::spawn(drive(eventloop, tx, resume.clone(), s.reconnect_max));
    (client, rx, resume)
}

async fn drive(
    mut eventloop: EventLoop,
    tx: mpsc::Sender<Link>,
    resume: Arc<Notify>,
    reconnect_max: Duration,
) {
    let mut delay = FIRST_DELAY;
    loop {
        let link = match eventloop.poll().await {
            Ok(Event::Incoming(Incoming::ConnAck(_))) => {
                delay = FIRST_DELAY;
                Link::Up
            }
            Ok(Event::Outgoing(Outgoing::Publish(pkid))) => Link::Sent(pkid),
            Ok(Event::Incoming(Incoming::PubAck(ack))) => Link::Acked(ack.pkid),
            Ok(_) => continue,
            Err(e) => {
                let link = Link::Down {
                    why: describe(&e),
                    retry_in: delay,
                };
                if tx.send(link).await.is_err() {
                    return;
                }
                resume.notified().await;
                eventloop.clean();
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(reconnect_max);
                continue;
            }
        };
        if tx.send(link).await.is_err() {
            return;
        }
    }
}

/// A connection error in words an operator can act on.
fn describe(e: &ConnectionError) -> String {
    match e {
        ConnectionError::ConnectionRefused(code) => {
            let why = match code {
                ConnectReturnCode::BadUserNamePassword => "bad user name or password",
                // What Mosquitto answers a wrong password with, over MQTT 3.1.1.
                ConnectReturnCode::NotAuthorized => {
                    "not authorised (a wrong user name or password, or no access)"
                }
                ConnectReturnCode::BadClientId => "client id rejected",
                ConnectReturnCode::ServiceUnavailable => "service unavailable",
                ConnectReturnCode::RefusedProtocolVersion => "protocol version refused",
                ConnectReturnCode::Success => "success (?)",
            };
            format!("the broker refused the connection: {why}")
        }
        // rustls's reason (an unknown issuer, a name mismatch) is in the source chain.
        other => {
            let mut text = other.to_string();
            let mut source = std::error::Error::source(other);
            while let Some(s) = source {
                let s_text = s.to_string();
                if !text.contains(&s_text) {
                    text.push_str(": ");
                    text.push_str(&s_text);
                }
                source = s.source();
            }
            text
        }
    }
}
