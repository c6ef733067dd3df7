//! The simulator's sensor samples as the CAN traffic of the project's own DBC
//! (`dbc/frictiond.dbc`): each message at its rate, written as a candump log that `replay` and
//! `canplayer` play.
//!
//! The messages are an enum and every match on it is exhaustive, so a message added to the
//! list cannot be sent without saying which signals it carries.

use std::io::{self, Write};

use crate::can::dbc::{Database, EncodeError, MessageDef};
use crate::can::log::{micros, write_frame};
use crate::estimator::VehicleParams;
use crate::trace::SensorSample;

/// Where a simulated drive is placed in time: candump logs carry epoch seconds, so sample
/// time 0 becomes this instant (2023-11-14).
pub const LOG_EPOCH: f64 = 1_700_000_000.0;

/// The interface name written into simulated logs.
pub const LOG_INTERFACE: &str = "vcan0";

/// The sample period the message periods are counted in, ms.
const SAMPLE_PERIOD_MS: u32 = 10;

/// The messages of frictiond.dbc that carry the estimator's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Message {
    VehicleDynamics,
    Steering,
    WheelSpeeds,
    VehicleSpeed,
}

impl Message {
    const ALL: [Message; 4] = [
        Message::VehicleDynamics,
        Message::Steering,
        Message::WheelSpeeds,
        Message::VehicleSpeed,
    ];

    fn name(self) -> &'static str {
        match self {
            Message::VehicleDynamics => "VEHICLE_DYNAMICS",
            Message::Steering => "STEERING",
            Message::WheelSpeeds => "WHEEL_SPEEDS",
            Message::VehicleSpeed => "VEHICLE_SPEED",
        }
    }

    fn period_ms(self) -> u32 {
        match self {
            Message::VehicleDynamics | Message::Steering | Message::WheelSpeeds => 10,
            Message::VehicleSpeed => 20,
        }
    }

    /// Each signal of the message with its value for sample `s`, in the DBC's units.
    fn encode(
        self,
        s: &SensorSample,
        vehicle: &VehicleParams,
        mut put: impl FnMut(&'static str, f64) -> Result<(), SimLogError>,
    ) -> Result<(), SimLogError> {
        let kph = s.speed * 3.6;
        // The sample's own wheel speeds when it has them (their slip is what the longitudinal
        // path reads); otherwise free-rolling wheels, the outer ones faster by half the track
        // times the yaw rate.
        let half_track = 0.5 * vehicle.track_width * s.yaw_rate * 3.6;
        let free = [
            kph - half_track,
            kph + half_track,
            kph - half_track,
            kph + half_track,
        ];
        let wheel = |i: usize, measured: Option<f64>| measured.map_or(free[i], |v| v * 3.6);
        let wheels = [
            wheel(0, s.wheel_fl),
            wheel(1, s.wheel_fr),
            wheel(2, s.wheel_rl),
            wheel(3, s.wheel_rr),
        ];
        let values: &[(&'static str, f64)] = match self {
            Message::VehicleDynamics => &[
                ("YAW_RATE", s.yaw_rate.to_degrees()),
                ("LAT_ACCEL", s.ay),
                ("LONG_ACCEL", s.ax),
            ],
            Message::Steering => &[(
                "STEERING_WHEEL_ANGLE",
                (s.steer * vehicle.steering_ratio).to_degrees(),
            )],
            Message::WheelSpeeds => &[
                ("WHEEL_SPEED_FL", wheels[0]),
                ("WHEEL_SPEED_FR", wheels[1]),
                ("WHEEL_SPEED_RL", wheels[2]),
                ("WHEEL_SPEED_RR", wheels[3]),
            ],
            Message::VehicleSpeed => &[("VEHICLE_SPEED", kph)],
        };
        values
            .iter()
            .try_for_each(|&(signal, value)| put(signal, value))
    }
}

/// Why simulated samples could not be written as CAN frames.
#[derive(Debug, thiserror::Error)]
pub enum SimLogError {
    #[error("the DBC has no message {0}")]
    NoMessage(&'static str),
    #[error("message {message} has no signal {signal}")]
    NoSignal {
        message: &'static str,
        signal: &'static str,
    },
    #[error(transparent)]
    Encode(#[from] EncodeError),
    #[error(transparent)]
    Io(#[from] io::Error),
}

/// Writes sensor samples as frames of `db` (frictiond.dbc or one with the same messages).
/// Samples are taken to be 10 ms apart; a message with a longer period goes out on every n-th
/// sample. `t0` is added to the sample times. Returns the number of frames written.
pub fn write_candump(
    db: &Database,
    samples: &[SensorSample],
    vehicle: &VehicleParams,
    t0: f64,
    iface: &str,
    out: &mut impl Write,
) -> Result<usize, SimLogError> {
    let mut messages = Vec::with_capacity(Message::ALL.len());
    for kind in Message::ALL {
        let (_, m) = db
            .message_by_name(kind.name())
            .ok_or(SimLogError::NoMessage(kind.name()))?;
        messages.push((kind, m));
    }
    let mut frames = 0;
    for (k, s) in samples.iter().enumerate() {
        for &(kind, m) in &messages {
            if !(k as u32 * SAMPLE_PERIOD_MS).is_multiple_of(kind.period_ms()) {
                continue;
            }
            let data = payload(kind, m, s, vehicle)?;
            write_frame(out, micros(t0 + s.t), iface, m.id, m.extended, &data)?;
            frames += 1;
        }
    }
    Ok(frames)
}

/// One frame's payload, each value clamped to its signal's range.
fn payload(
    kind: Message,
    m: &MessageDef,
    s: &SensorSample,
    vehicle: &VehicleParams,
) -> Result<Vec<u8>, SimLogError> {
    let mut data = vec![0u8; m.size];
    kind.encode(s, vehicle, |signal, value| {
        let index = m.signal_index(signal).ok_or(SimLogError::NoSignal {
            message: kind.name(),
            signal,
        })?;
        let def = &m.signals[index];
        def.encode(value.clamp(def.min, def.max), &mut data)?;
        Ok(())
    })?;
    Ok(data)
}
