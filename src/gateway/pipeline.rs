//! From frames to estimates to output frames.
//!
//! - Each configured input is resolved once against the DBC: message index, signal indices,
//!   the conversion to SI and the sign. A frame of a mapped message updates the inputs it
//!   carries, each held with the frame's timestamp; nothing is allocated per frame.
//! - The estimator steps at `estimator.rate_hz` on the frames' timestamps, with the latest
//!   held values, while all required inputs are fresh (younger than their timeout).
//! - The output frame is due every `output.period_ms`; it carries the last estimate with its
//!   status (ok, not excited, input stale, fault), an alive counter and a CRC.

use crate::can::dbc::{Database, MessageDef, SignalDef, id_text};
use crate::config::{Combine, Config, InputSignal};
use crate::estimator::{self, Estimate, FrictionEstimator, Measurement};

use super::e2e::frame_crc;
use super::integrity::Integrity;

/// Index of each quantity in the held values.
const SPEED: usize = 0;
const STEER: usize = 1;
const YAW: usize = 2;
const AY: usize = 3;
const AX: usize = 4;
const QUANTITIES: usize = 5;

/// A configured input, resolved against the DBC.
#[derive(Debug, Clone)]
struct Resolved {
    quantity: usize,
    message: usize,
    signals: Vec<usize>,
    mean: bool,
    sign_signal: Option<usize>,
    /// unit → SI, sign, scale, and for the steering the steering ratio, in one factor.
    factor: f64,
    timeout: f64,
}

/// A value and when it was received.
#[derive(Debug, Clone, Copy, Default)]
struct Held {
    value: f64,
    time: Option<f64>,
}

/// What became of one frame.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameOutcome {
    Decoded,
    Unmapped,
    Rejected(String),
}

/// Status field of the output frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Status {
    Ok = 0,
    NotExcited = 1,
    InputStale = 2,
    Fault = 3,
}

/// The output message's layout.
struct Output {
    message: MessageDef,
    id: u32,
    data_id: u16,
    period: f64,
    signal: [usize; 8],
}

pub struct Pipeline {
    db: Database,
    inputs: Vec<Resolved>,
    /// For each message of the DBC, which of `inputs` it carries.
    by_message: Vec<Vec<usize>>,
    /// For each message of the DBC, its counter and checksum check, if configured.
    checks: Vec<Option<Integrity>>,
    held: [Held; QUANTITIES],
    estimator: Box<dyn FrictionEstimator + Send>,
    step_period: f64,
    next_step: Option<f64>,
    last: Option<Estimate>,
    output: Output,
    next_output: Option<f64>,
    counter: u8,
    stale: bool,
    pub steps: u64,
}

/// One output frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputFrame {
    pub time: f64,
    pub id: u32,
    pub data: [u8; 8],
    pub len: usize,
    pub status: Status,
}

impl Pipeline {
    /// Resolves the config against the DBC (and the output DBC, when the output message is
    /// defined elsewhere). Errors name the input and what is missing.
    pub fn new(
        config: &Config,
        db: Database,
        output_db: Option<&Database>,
    ) -> Result<Self, String> {
        let inputs_cfg = &config.inputs;
        let required = [
            ("speed", &inputs_cfg.speed, SPEED),
            (
                "steering_wheel_angle",
                &inputs_cfg.steering_wheel_angle,
                STEER,
            ),
            ("yaw_rate", &inputs_cfg.yaw_rate, YAW),
            ("lateral_acceleration", &inputs_cfg.lateral_acceleration, AY),
        ];
        let mut inputs = Vec::new();
        for (name, input, quantity) in required {
            let input = input
                .as_ref()
                .ok_or_else(|| format!("inputs.{name} is required"))?;
            inputs.push(resolve(&db, config, name, input, quantity)?);
        }
        if let Some(ax) = &inputs_cfg.longitudinal_acceleration {
            inputs.push(resolve(&db, config, "longitudinal_acceleration", ax, AX)?);
        }
        let mut by_message = vec![Vec::new(); db.messages.len()];
        for (i, r) in inputs.iter().enumerate() {
            by_message[r.message].push(i);
        }
        let mut checks: Vec<Option<Integrity>> = vec![None; db.messages.len()];
        for c in &config.checks {
            let (index, m) = db
                .message_by_name(&c.message)
                .ok_or_else(|| format!("checks: message {} is not in the DBC", c.message))?;
            if by_message[index].is_empty() {
                return Err(format!("checks: message {m} carries no configured input"));
            }
            checks[index] = Some(Integrity::new(c, m)?);
        }
        let out = &config.output;
        let (_, message) = output_db
            .unwrap_or(&db)
            .message_by_name(&out.message)
            .ok_or_else(|| format!("output.message {} is not in the DBC", out.message))?;
        let mut signal = [0usize; 8];
        for (slot, name) in [
            "CRC",
            "COUNTER",
            "STATUS",
            "VALID",
            "MU",
            "MU_FRONT",
            "MU_REAR",
            "CONFIDENCE",
        ]
        .iter()
        .enumerate()
        {
            signal[slot] = message
                .signal_index(name)
                .ok_or_else(|| format!("output message {} has no signal {name}", message.name))?;
        }
        if message.size > 8 {
            return Err(format!(
                "output message {} is longer than 8 bytes",
                message.name
            ));
        }
        let id = out.id.unwrap_or(message.id);
        if message.extended || id > 0x7FF {
            return Err(format!(
                "output id {} must be a standard ID",
                id_text(id, false)
            ));
        }
        for r in &inputs {
            let m = &db.messages[r.message];
            if !m.extended && m.id == id {
                return Err(format!(
                    "output id {} collides with input message {m}",
                    id_text(id, false)
                ));
            }
        }
        let output = Output {
            message: message.clone(),
            id,
            data_id: out.data_id.unwrap_or(id as u16),
            period: out.period_ms as f64 / 1000.0,
            signal,
        };
        Ok(Pipeline {
            estimator: estimator::build(config.estimator.method, config.estimator_params()),
            step_period: 1.0 / config.estimator.rate_hz,
            db,
            inputs,
            by_message,
            checks,
            held: [Held::default(); QUANTITIES],
            next_step: None,
            last: None,
            output,
            next_output: None,
            counter: 0,
            stale: true,
            steps: 0,
        })
    }

    pub fn database(&self) -> &Database {
        &self.db
    }

    /// The (id, extended) pairs of the input messages, for kernel filters.
    pub fn input_ids(&self) -> Vec<(u32, bool)> {
        let mut ids: Vec<_> = self
            .inputs
            .iter()
            .map(|r| {
                (
                    self.db.messages[r.message].id,
                    self.db.messages[r.message].extended,
                )
            })
            .collect();
        ids.sort_unstable();
        ids.dedup();
        ids
    }

    pub fn output_id(&self) -> u32 {
        self.output.id
    }

    /// Seconds between estimator steps (1 / `estimator.rate_hz`).
    pub fn step_period(&self) -> f64 {
        self.step_period
    }

    /// Frames rejected by counter and checksum checks so far.
    pub fn integrity_failures(&self) -> u64 {
        self.checks.iter().flatten().map(|c| c.failures).sum()
    }

    /// A frame received at `time` (s).
    pub fn on_frame(&mut self, time: f64, id: u32, extended: bool, data: &[u8]) -> FrameOutcome {
        let Some(index) = self.db.message_index(id, extended) else {
            return FrameOutcome::Unmapped;
        };
        if self.by_message[index].is_empty() {
            return FrameOutcome::Unmapped;
        }
        let m = &self.db.messages[index];
        if data.len() != m.size {
            return FrameOutcome::Rejected(format!(
                "{m}: {} bytes, the DBC says {}",
                data.len(),
                m.size
            ));
        }
        if let Some(check) = self.checks[index].as_mut() {
            match check.check(m.id, data) {
                Ok(true) => {}
                Ok(false) => {
                    return FrameOutcome::Rejected(format!("{m}: recovering from a fault"));
                }
                Err(why) => return FrameOutcome::Rejected(format!("{m}: {why}")),
            }
        }
        // Decode everything first, so that one implausible signal rejects the whole frame.
        let mut values = [f64::NAN; QUANTITIES];
        for &i in &self.by_message[index] {
            let r = &self.inputs[i];
            let mut sum = 0.0;
            for &s in &r.signals {
                // The length was checked, so every signal of the message fits.
                sum += m.signals[s].decode(data).unwrap_or(f64::NAN);
            }
            if r.mean {
                sum /= r.signals.len() as f64;
            }
            if let Some(s) = r.sign_signal
                && m.signals[s].raw(data) == Some(1)
            {
                sum = -sum;
            }
            let value = sum * r.factor;
            let (name, lo, hi) = estimator::PLAUSIBLE[r.quantity];
            if !(lo..=hi).contains(&value) {
                return FrameOutcome::Rejected(format!(
                    "{m}: {name} {value} is outside [{lo}, {hi}]"
                ));
            }
            values[r.quantity] = value;
        }
        for &i in &self.by_message[index] {
            let q = self.inputs[i].quantity;
            self.held[q] = Held {
                value: values[q],
                time: Some(time),
            };
        }
        FrameOutcome::Decoded
    }

    fn fresh(&self, time: f64) -> bool {
        self.inputs.iter().all(|r| {
            self.held[r.quantity]
                .time
                .is_some_and(|t| time - t <= r.timeout && time >= t)
        })
    }

    /// Advances to `time`: runs the estimator steps that are due, and returns the output
    /// frames that are due (at most a few, if time jumped).
    pub fn advance(&mut self, time: f64, out: &mut Vec<OutputFrame>) {
        let next = *self.next_step.get_or_insert(time);
        if time >= next {
            self.stale = !self.fresh(time);
            if !self.stale {
                let h = &self.held;
                let m = Measurement {
                    t: time,
                    speed: h[SPEED].value,
                    steer: h[STEER].value,
                    yaw_rate: h[YAW].value,
                    ay: h[AY].value,
                    ax: h[AX].value,
                };
                self.last = Some(self.estimator.step(&m));
                self.steps += 1;
            }
            // Catch up without a burst of steps after a gap: the next step is one period on.
            let mut n = next + self.step_period;
            if n <= time {
                n = time + self.step_period;
            }
            self.next_step = Some(n);
        }
        let due = *self.next_output.get_or_insert(time);
        if time >= due {
            out.push(self.output_frame(time));
            let mut n = due + self.output.period;
            if n <= time {
                n = time + self.output.period;
            }
            self.next_output = Some(n);
        }
    }

    /// The last estimate (None before the first step).
    pub fn last_estimate(&self) -> Option<&Estimate> {
        self.last.as_ref()
    }

    fn output_frame(&mut self, time: f64) -> OutputFrame {
        let o = &self.output;
        let faulted = self.checks.iter().flatten().any(Integrity::faulted);
        let (status, e) = match (&self.last, self.stale) {
            _ if faulted => (Status::Fault, self.last),
            (_, true) => (Status::InputStale, self.last),
            (Some(e), false) if e.valid => (Status::Ok, Some(*e)),
            (e, false) => (Status::NotExcited, *e),
        };
        let valid = status == Status::Ok;
        let (mu, mu_f, mu_r, conf) = e
            .map(|e| (e.mu, e.mu_front, e.mu_rear, e.confidence))
            .unwrap_or((0.0, 0.0, 0.0, 0.0));
        let mut data = [0u8; 8];
        let len = o.message.size;
        let sig = |i: usize| -> &SignalDef { &o.message.signals[o.signal[i]] };
        let clamp = |s: &SignalDef, v: f64| v.clamp(s.min.min(s.max), s.max.max(s.min));
        let put = |s: &SignalDef, v: f64, data: &mut [u8]| {
            // Values are clamped to the signal's range, so encoding cannot fail.
            let _ = s.encode(clamp(s, v), data);
        };
        put(sig(1), f64::from(self.counter), &mut data[..len]);
        put(sig(2), f64::from(status as u8), &mut data[..len]);
        put(sig(3), if valid { 1.0 } else { 0.0 }, &mut data[..len]);
        put(sig(4), mu, &mut data[..len]);
        put(sig(5), mu_f, &mut data[..len]);
        put(sig(6), mu_r, &mut data[..len]);
        put(
            sig(7),
            if valid { conf } else { conf.min(0.49) },
            &mut data[..len],
        );
        let crc = frame_crc(o.data_id, &data[..len]);
        put(sig(0), f64::from(crc), &mut data[..len]);
        self.counter = (self.counter + 1) % 16;
        OutputFrame {
            time,
            id: o.id,
            data,
            len,
            status,
        }
    }
}

fn resolve(
    db: &Database,
    config: &Config,
    name: &str,
    input: &InputSignal,
    quantity: usize,
) -> Result<Resolved, String> {
    let (message, m) = db
        .message_by_name(&input.message)
        .ok_or_else(|| format!("inputs.{name}: message {} is not in the DBC", input.message))?;
    let find = |s: &str| {
        m.signal_index(s)
            .ok_or_else(|| format!("inputs.{name}: message {} has no signal {s}", m.name))
    };
    let signals = input
        .signals
        .iter()
        .map(|s| find(s))
        .collect::<Result<Vec<_>, _>>()?;
    let sign_signal = input.sign_signal.as_deref().map(find).transpose()?;
    let mut factor = input.unit.to_si() * input.sign * input.scale;
    if quantity == STEER {
        factor /= config.vehicle.steering_ratio;
    }
    Ok(Resolved {
        quantity,
        message,
        signals,
        mean: input.combine == Combine::Mean,
        sign_signal,
        factor,
        timeout: input.timeout_ms as f64 / 1000.0,
    })
}
