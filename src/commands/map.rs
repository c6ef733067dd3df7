//! `frictiond map`: the fleet's friction map. Subscribes to every car's records with an MQTT 5
//! shared subscription (`$share/GROUP/PREFIX/+/friction`), so several instances split the
//! stream without a coordinator of ours (the broker gives each record to one of the group);
//! aggregates valid records into road tiles ([`frictiond::uplink::tiles`]); and writes
//! `map.geojson` and `map.svg` into `--out` every `--write-every-s` and at the end.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use frictiond::uplink::record::{Record, SCHEMA};
use frictiond::uplink::tiles::{TileSpec, Tiles};
use rumqttc::v5::mqttbytes::QoS;
use rumqttc::v5::mqttbytes::v5::Packet;
use rumqttc::v5::{AsyncClient, Event, MqttOptions};
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::mpsc;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "127.0.0.1")]
    broker: String,
    #[arg(long, default_value_t = 1883)]
    port: u16,
    /// The cars' `uplink.topic_prefix`.
    #[arg(long, default_value = "frictiond")]
    topic_prefix: String,
    /// The shared subscription's group: instances of one group split the records.
    #[arg(long, default_value = "frictiond-map")]
    group: String,
    /// Default: frictiond-map-PID.
    #[arg(long)]
    client_id: Option<String>,
    #[arg(long)]
    username: Option<String>,
    #[arg(long)]
    password: Option<String>,
    /// Folder for map.geojson and map.svg.
    #[arg(long)]
    out: PathBuf,
    /// Geohash characters of a tile (7: about 150 m).
    #[arg(long, default_value_t = 7)]
    precision: usize,
    /// Heading buckets around the compass.
    #[arg(long, default_value_t = 8)]
    heading_buckets: u16,
    /// A record's weight halves with each half-life of age, s.
    #[arg(long, default_value_t = 3600.0, value_parser = super::seconds)]
    half_life_s: f64,
    #[arg(long, default_value_t = 10.0, value_parser = super::seconds)]
    write_every_s: f64,
    /// Stop once no record has come for this long after the first (for batch runs and tests).
    #[arg(long, value_parser = super::seconds)]
    exit_after_idle_s: Option<f64>,
    /// Print a JSON summary on stdout at the end.
    #[arg(long)]
    json: bool,
}

/// What the subscription task hands on.
enum Incoming {
    Record(Vec<u8>),
    Connected,
    Failed(String),
}

pub fn run(a: &Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (1..=12).contains(&a.precision),
        "--precision must be 1 to 12"
    );
    anyhow::ensure!(
        a.heading_buckets >= 1,
        "--heading-buckets must be at least 1"
    );
    anyhow::ensure!(a.half_life_s > 0.0, "--half-life-s must be positive");
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    runtime.block_on(serve(a))
}

async fn serve(a: &Args) -> anyhow::Result<()> {
    let client_id = a
        .client_id
        .clone()
        .unwrap_or_else(|| format!("frictiond-map-{}", std::process::id()));
    let mut options = MqttOptions::new(client_id, a.broker.clone(), a.port);
    options
        .set_keep_alive(Duration::from_secs(30))
        .set_clean_start(true);
    if let Some(user) = &a.username {
        options.set_credentials(user.clone(), a.password.clone().unwrap_or_default());
    }
    let (client, mut eventloop) = AsyncClient::new(options, 64);
    let topic = format!(
        "$share/{}/{}/+/friction",
        a.group,
        a.topic_prefix.trim_end_matches('/')
    );
    let (tx, mut rx) = mpsc::channel(4096);
    // The event loop in a task of its own (its poll must not be cancelled).
    tokio::spawn(async move {
        loop {
            let item = match eventloop.poll().await {
                Ok(Event::Incoming(Packet::Publish(p))) => Incoming::Record(p.payload.to_vec()),
                Ok(Event::Incoming(Packet::ConnAck(_))) => Incoming::Connected,
                Ok(_) => continue,
                Err(e) => {
                    let failed = Incoming::Failed(e.to_string());
                    if tx.send(failed).await.is_err() {
                        return;
                    }
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            };
            if tx.send(item).await.is_err() {
                return;
            }
        }
    });
    let mut tiles = Tiles::new(TileSpec {
        precision: a.precision,
        heading_buckets: a.heading_buckets,
        half_life_s: a.half_life_s,
    });
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sigint = signal(SignalKind::interrupt())?;
    // The first write one period in: an interval's first tick is at once, which replaced the
    // map of an earlier run with an empty one at every start.
    let period = Duration::from_secs_f64(a.write_every_s.max(0.1));
    let mut write = tokio::time::interval_at(tokio::time::Instant::now() + period, period);
    // After an idle hour, one write, not one for every period missed.
    write.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let mut processed = 0u64;
    let mut unreadable = 0u64;
    let mut first: Option<Instant> = None;
    let mut last = Instant::now();
    let idle = a.exit_after_idle_s.map(Duration::from_secs_f64);
    loop {
        let idle_check = tokio::time::sleep(Duration::from_millis(100));
        tokio::select! {
            item = rx.recv() => match item {
                Some(Incoming::Record(payload)) => {
                    first.get_or_insert_with(Instant::now);
                    last = Instant::now();
                    processed += 1;
                    match serde_json::from_slice::<Record>(&payload) {
                        Ok(r) if r.schema == SCHEMA => tiles.add(&r),
                        Ok(r) => {
                            unreadable += 1;
                            if unreadable <= 5 {
                                eprintln!("frictiond: map: schema {} is not {SCHEMA}; skipped", r.schema);
                            }
                        }
                        Err(e) => {
                            unreadable += 1;
                            if unreadable <= 5 {
                                eprintln!("frictiond: map: not a record ({e}); skipped");
                            }
                        }
                    }
                }
                Some(Incoming::Connected) => {
                    // A clean start forgets the subscription: subscribe on every connection.
                    client.subscribe(topic.clone(), QoS::AtLeastOnce).await?;
                    eprintln!("frictiond: map: connected to {}:{}, subscribed to {topic}", a.broker, a.port);
                }
                Some(Incoming::Failed(why)) => {
                    eprintln!("frictiond: map: broker {}:{}: {why}; retrying in 1 s", a.broker, a.port);
                }
                None => break,
            },
            _ = write.tick(), if tiles.used > 0 => write_maps(&a.out, &tiles)?,
            _ = sigterm.recv() => break,
            _ = sigint.recv() => break,
            _ = idle_check => {
                if let (Some(idle), Some(_)) = (idle, first)
                    && last.elapsed() >= idle
                {
                    break;
                }
            }
        }
    }
    // Tiles live in memory only: a run that used no record leaves an earlier run's map alone.
    if tiles.used > 0 {
        write_maps(&a.out, &tiles)?;
    } else {
        eprintln!(
            "frictiond: map: no record used; {} left as it was",
            a.out.display()
        );
    }
    let _ = client.try_disconnect();
    // Throughput over the time records were coming (first to last), not the idle tail.
    let busy = first.map_or(0.0, |f| last.duration_since(f).as_secs_f64());
    let rate = if busy > 0.0 {
        processed as f64 / busy
    } else {
        0.0
    };
    eprintln!(
        "frictiond: map: {processed} records ({} used, {} not valid, {} without position, {unreadable} unreadable), {} tiles, {rate:.0} records/s",
        tiles.used,
        tiles.skipped.not_valid,
        tiles.skipped.no_position,
        tiles.tiles.len()
    );
    if a.json {
        let out = serde_json::json!({
            "processed": processed,
            "used": tiles.used,
            "skipped": tiles.skipped,
            "unreadable": unreadable,
            "tiles": tiles.tiles.len(),
            "records_per_s": rate,
            "busy_s": busy,
        });
        writeln!(std::io::stdout().lock(), "{out}")?;
    }
    Ok(())
}

/// map.geojson and map.svg, each replaced whole (written beside, then renamed).
fn write_maps(out: &Path, tiles: &Tiles) -> anyhow::Result<()> {
    let geojson = serde_json::to_vec(&tiles.geojson())?;
    for (name, bytes) in [
        ("map.geojson", geojson),
        ("map.svg", tiles.svg().into_bytes()),
    ] {
        let path = out.join(name);
        let tmp = out.join(format!(".{name}.tmp"));
        std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(())
}
