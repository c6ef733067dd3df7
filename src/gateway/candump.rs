//! Writing candump logs (`candump -l` format, 6 fraction digits), and the simulator's sensor
//! samples encoded per `dbc/frictiond.dbc` at each message's rate.

use std::io::{self, Write};

use crate::can::dbc::{Database, MessageDef};
use crate::trace::SensorSample;

/// Writes one frame as a candump log line.
pub fn write_frame(
    out: &mut impl Write,
    time: f64,
    iface: &str,
    id: u32,
    extended: bool,
    data: &[u8],
) -> io::Result<()> {
    let secs = time.floor();
    let micros = ((time - secs) * 1e6).round().min(999_999.0);
    if extended {
        write!(
            out,
            "({:010}.{:06}) {iface} {id:08X}#",
            secs as u64, micros as u64
        )?;
    } else {
        write!(
            out,
            "({:010}.{:06}) {iface} {id:03X}#",
            secs as u64, micros as u64
        )?;
    }
    for b in data {
        write!(out, "{b:02X}")?;
    }
    writeln!(out)
}

/// The messages of the project DBC that `simulate --candump` sends, with their periods (ms).
const PERIODS: [(&str, u32); 4] = [
    ("VEHICLE_DYNAMICS", 10),
    ("STEERING", 10),
    ("WHEEL_SPEEDS", 10),
    ("VEHICLE_SPEED", 20),
];

/// Encodes sensor samples as frames of the project DBC. Samples are taken to be 10 ms apart;
/// a message with a longer period goes out on every n-th sample. `t0` is added to the
/// sample times (candump logs carry epoch seconds).
pub fn encode_samples(
    db: &Database,
    samples: &[SensorSample],
    steering_ratio: f64,
    track_width: f64,
    t0: f64,
    iface: &str,
    out: &mut impl Write,
) -> io::Result<usize> {
    let find = |name: &str| -> io::Result<&MessageDef> {
        db.message_by_name(name)
            .map(|(_, m)| m)
            .ok_or_else(|| io::Error::other(format!("the DBC has no message {name}")))
    };
    let mut frames = 0;
    for (k, s) in samples.iter().enumerate() {
        for (name, period) in PERIODS {
            if !(k as u32 * 10).is_multiple_of(period) {
                continue;
            }
            let m = find(name)?;
            let kph = s.speed * 3.6;
            let half_track = 0.5 * track_width * s.yaw_rate * 3.6;
            let values: Vec<(&str, f64)> = match name {
                "VEHICLE_DYNAMICS" => vec![
                    ("YAW_RATE", s.yaw_rate.to_degrees()),
                    ("LAT_ACCEL", s.ay),
                    ("LONG_ACCEL", s.ax),
                ],
                "STEERING" => vec![(
                    "STEERING_WHEEL_ANGLE",
                    (s.steer * steering_ratio).to_degrees(),
                )],
                "WHEEL_SPEEDS" => vec![
                    ("WHEEL_SPEED_FL", kph - half_track),
                    ("WHEEL_SPEED_FR", kph + half_track),
                    ("WHEEL_SPEED_RL", kph - half_track),
                    ("WHEEL_SPEED_RR", kph + half_track),
                ],
                _ => vec![("VEHICLE_SPEED", kph)],
            };
            let mut data = vec![0u8; m.size];
            for (signal, value) in values {
                let sig = &m.signals[m
                    .signal_index(signal)
                    .ok_or_else(|| io::Error::other(format!("{name} has no signal {signal}")))?];
                let v = value.clamp(sig.min, sig.max);
                sig.encode(v, &mut data)
                    .map_err(|e| io::Error::other(e.to_string()))?;
            }
            write_frame(out, t0 + s.t, iface, m.id, m.extended, &data)?;
            frames += 1;
        }
    }
    Ok(frames)
}
