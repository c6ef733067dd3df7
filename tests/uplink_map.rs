//! `frictiond map` against a real Mosquitto: simulated cars publish a 10-minute drive each
//! (records of schema 1 at 1 Hz, as the uplink writes them) on three roads of known μ; two
//! `frictiond map` instances share one MQTT 5 shared subscription. Every record is processed
//! exactly once across the two, both take part, and every tile with enough valid records has
//! its road's μ within 0.05.
//!
//! The cars are simulated at the record level (position on the road with GNSS noise, μ with
//! the estimator's scatter, confidence, validity), not through the CAN estimator: the uplink
//! path itself is tested in tests/uplink.rs. `FRICTIOND_MAP_CARS` sets the fleet's size
//! (default the 1000: 600 000 records, about 20 s here). Throughput is printed.

mod support;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use frictiond::gateway::pipeline::Status;
use frictiond::uplink::record::{Position, Record};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, Normal};
use rumqttc::{AsyncClient, Event, MqttOptions, Outgoing, QoS};
use support::mqtt::Broker;
use support::process::Process;
use support::{frictiond, temp_dir};

/// A straight road: where it starts, its heading, its length and its friction.
struct Road {
    lat: f64,
    lon: f64,
    heading_deg: f64,
    length_m: f64,
    mu: f64,
}

const ROADS: [Road; 3] = [
    // Northbound on snow, eastbound dry, westbound wet.
    Road {
        lat: 57.60,
        lon: 11.90,
        heading_deg: 0.0,
        length_m: 11_000.0,
        mu: 0.35,
    },
    Road {
        lat: 57.65,
        lon: 11.95,
        heading_deg: 90.0,
        length_m: 8_500.0,
        mu: 0.85,
    },
    Road {
        lat: 57.68,
        lon: 12.05,
        heading_deg: 270.0,
        length_m: 7_500.0,
        mu: 0.60,
    },
];

const DRIVE_S: u64 = 600;
const SPEED: f64 = 20.0;
const T0: f64 = 1.7e9;

/// The records of car `car` (its road is `car % 3`), at 1 Hz.
fn drive(car: usize) -> Vec<Vec<u8>> {
    let road = &ROADS[car % ROADS.len()];
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(car as u64);
    let gnss = Normal::new(0.0, 3.0).unwrap();
    let scatter = Normal::new(0.0, 0.04).unwrap();
    let start = rng.random_range(0.0..road.length_m);
    let (sin, cos) = road.heading_deg.to_radians().sin_cos();
    let metres_per_deg_lat = 111_320.0;
    let metres_per_deg_lon = metres_per_deg_lat * road.lat.to_radians().cos();
    (0..DRIVE_S)
        .map(|k| {
            let along = (start + SPEED * k as f64) % road.length_m;
            let north = along * cos + gnss.sample(&mut rng);
            let east = along * sin + gnss.sample(&mut rng);
            let valid = rng.random_bool(0.7);
            let mut r = Record::new(
                &format!("car-{car}"),
                k,
                T0 + k as f64,
                if valid {
                    Status::Ok
                } else {
                    Status::NotExcited
                },
                None,
                Some(Position {
                    lat: road.lat + north / metres_per_deg_lat,
                    lon: road.lon + east / metres_per_deg_lon,
                    accuracy_m: Some(5.0),
                    heading_deg: Some(
                        (road.heading_deg + 2.0 * gnss.sample(&mut rng)).rem_euclid(360.0),
                    ),
                    speed_mps: Some(SPEED),
                    mode: 3,
                }),
            );
            r.mu = Some(road.mu + scatter.sample(&mut rng));
            r.mu_front = r.mu;
            r.mu_rear = r.mu;
            r.confidence = Some(rng.random_range(0.4..1.0));
            serde_json::to_vec(&r).unwrap()
        })
        .collect()
}

/// The road a heading bucket (of 8) belongs to.
fn road_of_bucket(from_deg: f64) -> &'static Road {
    match from_deg as u32 {
        0 | 315 => &ROADS[0],
        45 | 90 => &ROADS[1],
        225 | 270 => &ROADS[2],
        other => panic!("no road heads into the bucket from {other}°"),
    }
}

/// Publishes every car's records at QoS 1 over `connections` clients, in time order across
/// the fleet; returns how many were acknowledged.
fn publish_fleet(port: u16, cars: usize, connections: usize) -> u64 {
    let drives: Vec<Vec<Vec<u8>>> = (0..cars).map(drive).collect();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    runtime.block_on(async {
        let mut tasks = Vec::new();
        for c in 0..connections {
            let mine: Vec<(usize, Vec<Vec<u8>>)> = drives
                .iter()
                .enumerate()
                .filter(|(car, _)| car % connections == c)
                .map(|(car, d)| (car, d.clone()))
                .collect();
            tasks.push(tokio::spawn(async move {
                let mut options = MqttOptions::new(format!("fleet-{c}"), "127.0.0.1", port);
                options
                    .set_inflight(200)
                    .set_keep_alive(Duration::from_secs(30));
                let (client, mut eventloop) = AsyncClient::new(options, 1000);
                let total: u64 = mine.iter().map(|(_, d)| d.len() as u64).sum();
                let sender = tokio::spawn(async move {
                    for k in 0..DRIVE_S as usize {
                        for (car, d) in &mine {
                            let topic = format!("fleet/car-{car}/friction");
                            client
                                .publish(topic, QoS::AtLeastOnce, false, d[k].clone())
                                .await
                                .unwrap();
                        }
                    }
                    client
                });
                let mut acked = 0;
                let mut sent = 0;
                while acked < total {
                    match eventloop.poll().await.expect("publisher connection") {
                        Event::Incoming(rumqttc::Packet::PubAck(_)) => acked += 1,
                        Event::Outgoing(Outgoing::Publish(_)) => sent += 1,
                        _ => {}
                    }
                }
                let client = sender.await.unwrap();
                let _ = client.disconnect().await;
                assert_eq!(sent, total);
                acked
            }));
        }
        let mut acked = 0;
        for t in tasks {
            acked += t.await.unwrap();
        }
        acked
    })
}

fn start_map(port: u16, out: &Path, name: &str) -> Process {
    let p = Process::spawn(
        frictiond()
            .args([
                "map",
                "--port",
                &port.to_string(),
                "--topic-prefix",
                "fleet",
                "--group",
                "test-map",
            ])
            .args([
                "--client-id",
                name,
                "--exit-after-idle-s",
                "3",
                "--json",
                "--out",
            ])
            .arg(out)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    );
    p.wait_for_stderr(
        "subscribed to $share/test-map/fleet/+/friction",
        Duration::from_secs(10),
    );
    p
}

#[test]
fn two_map_instances_split_a_fleet_and_find_each_roads_friction() {
    let cars: usize = std::env::var("FRICTIOND_MAP_CARS")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(1000);
    let dir = temp_dir();
    // Unlimited queues: the maps may fall behind the fleet for a while, and must lose nothing.
    let broker = Broker::start(dir.path(), "max_queued_messages 0\nmax_inflight_messages 0");
    let outs = [dir.path().join("map-a"), dir.path().join("map-b")];
    let mut maps = [
        start_map(broker.port, &outs[0], "map-a"),
        start_map(broker.port, &outs[1], "map-b"),
    ];
    let started = Instant::now();
    let published = publish_fleet(broker.port, cars, 4);
    let publish_s = started.elapsed().as_secs_f64();
    assert_eq!(published, cars as u64 * DRIVE_S);
    let mut summaries = Vec::new();
    for m in &mut maps {
        let status = m.wait(Duration::from_secs(120));
        let stdout = m.stdout_text();
        assert!(status.success(), "{status}: {}", m.stderr_text());
        summaries.push(serde_json::from_str::<serde_json::Value>(stdout.trim()).unwrap());
    }
    let processed: Vec<u64> = summaries
        .iter()
        .map(|s| s["processed"].as_u64().unwrap())
        .collect();
    eprintln!(
        "{cars} cars, {published} records published in {publish_s:.1} s ({:.0} records/s end to end); \
         map instances processed {processed:?}, at {:.0} and {:.0} records/s",
        published as f64 / publish_s,
        summaries[0]["records_per_s"].as_f64().unwrap(),
        summaries[1]["records_per_s"].as_f64().unwrap(),
    );
    assert_eq!(
        processed.iter().sum::<u64>(),
        published,
        "each record processed exactly once"
    );
    assert!(
        processed.iter().all(|&p| p > published / 10),
        "both instances take a share: {processed:?}"
    );
    // Each instance's tiles hold its part; where enough valid records fell, the road's μ.
    let mut checked = 0;
    for out in &outs {
        let geojson: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("map.geojson")).unwrap())
                .unwrap();
        assert!(
            std::fs::read_to_string(out.join("map.svg"))
                .unwrap()
                .starts_with("<svg")
        );
        for f in geojson["features"].as_array().unwrap() {
            let p = &f["properties"];
            if p["records"].as_u64().unwrap() < 20 {
                continue;
            }
            let road = road_of_bucket(p["heading_from_deg"].as_f64().unwrap());
            let mu = p["mu"].as_f64().unwrap();
            assert!(
                (mu - road.mu).abs() < 0.05,
                "tile {p}: μ {mu} on a road of μ {}",
                road.mu
            );
            checked += 1;
        }
    }
    assert!(checked >= 50, "only {checked} tiles with enough records");
    eprintln!("{checked} tiles checked against their road's μ");
}
