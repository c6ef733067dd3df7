//! From frames to estimates to output frames.
//!
//! - Each configured input is resolved once against the DBC: message index, signal indices,
//!   the conversion to SI and the sign. A frame of a mapped message updates the inputs it
//!   carries, each held with the frame's timestamp; nothing is allocated per frame.
//! - The estimator steps at `estimator.rate_hz` on the frames' timestamps, with the latest
//!   held values, while all required inputs are fresh (younger than their timeout).
//! - The output frame is due every `output.period_ms`; it carries the last estimate with its
//!   status (ok, not excited, input stale, fault), an alive counter and a CRC.
//! - With `[output] step_on` the estimator steps instead on each frame of one input's message,
//!   at that frame's time, so the estimator's dt is the time between trigger frames; the
//!   output goes right after a step, at most one a period on average (see
//!   [`Pipeline::advance`]), and says "input stale" when the trigger stops.
//! - A frame of a mapped message that cannot be used (wrong length, failed check, implausible
//!   value) is [`FrameOutcome::Rejected`] with a `Copy` [`RejectReason`]: its text is made only
//!   when someone prints it, so a flood of bad frames costs no allocation.
//!
//! Quantities are a [`Quantity`] enum and the output message's signals named fields, so no
//! value is found by its position.

use std::fmt;
use std::ops::{Index, IndexMut};

use crate::can::dbc::{Database, IdText, MessageDef, SignalDef};
use crate::config::{Combine, Config, InputSignal, StepOn, Unit};
use crate::estimator::calibration::{Calibration, CalibrationTuning, Calibrator};
use crate::estimator::{
    self, Estimate, EstimatorParams, FrictionEstimator, Measurement, WheelSpeeds,
};

use super::e2e::frame_crc;
use super::integrity::{CheckError, Integrity, IntegrityFault};

impl From<StepOn> for Quantity {
    fn from(s: StepOn) -> Quantity {
        match s {
            StepOn::Speed => Quantity::Speed,
            StepOn::SteeringWheelAngle => Quantity::Steer,
            StepOn::YawRate => Quantity::YawRate,
            StepOn::LateralAcceleration => Quantity::LateralAcceleration,
            StepOn::LongitudinalAcceleration => Quantity::LongitudinalAcceleration,
        }
    }
}

/// A quantity the estimator takes from the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    Speed,
    /// The road-wheel angle (the steering-wheel angle over the steering ratio).
    Steer,
    YawRate,
    LateralAcceleration,
    LongitudinalAcceleration,
    /// The speed of one wheel (optional, for the longitudinal path).
    WheelSpeedFrontLeft,
    WheelSpeedFrontRight,
    WheelSpeedRearLeft,
    WheelSpeedRearRight,
    /// The mean wheel speed of an axle, where the bus gives no more (optional, instead of
    /// the four).
    WheelSpeedFront,
    WheelSpeedRear,
}

impl Quantity {
    /// The wheel speeds, per wheel (front left, front right, rear left, rear right) and per
    /// axle: optional, for the longitudinal path.
    pub const WHEEL_SPEEDS: [Quantity; 6] = [
        Quantity::WheelSpeedFrontLeft,
        Quantity::WheelSpeedFrontRight,
        Quantity::WheelSpeedRearLeft,
        Quantity::WheelSpeedRearRight,
        Quantity::WheelSpeedFront,
        Quantity::WheelSpeedRear,
    ];

    /// In the order of [`estimator::PLAUSIBLE`].
    pub const ALL: [Quantity; 5] = [
        Quantity::Speed,
        Quantity::Steer,
        Quantity::YawRate,
        Quantity::LateralAcceleration,
        Quantity::LongitudinalAcceleration,
    ];

    /// Its table under `[inputs]` in the config.
    pub fn config_name(self) -> &'static str {
        match self {
            Quantity::Speed => "speed",
            Quantity::Steer => "steering_wheel_angle",
            Quantity::YawRate => "yaw_rate",
            Quantity::LateralAcceleration => "lateral_acceleration",
            Quantity::LongitudinalAcceleration => "longitudinal_acceleration",
            Quantity::WheelSpeedFrontLeft => "wheel_speed_fl",
            Quantity::WheelSpeedFrontRight => "wheel_speed_fr",
            Quantity::WheelSpeedRearLeft => "wheel_speed_rl",
            Quantity::WheelSpeedRearRight => "wheel_speed_rr",
            Quantity::WheelSpeedFront => "wheel_speed_front",
            Quantity::WheelSpeedRear => "wheel_speed_rear",
        }
    }

    /// Its short name and the range a road vehicle can reach, SI.
    pub fn plausible(self) -> (&'static str, f64, f64) {
        match self {
            wheel if wheel.optional() => (wheel.config_name(), 0.0, estimator::PLAUSIBLE[0].2),
            _ => estimator::PLAUSIBLE[self as usize],
        }
    }

    /// Whether the estimator steps without it: a stale wheel speed only leaves out the
    /// longitudinal path.
    fn optional(self) -> bool {
        matches!(
            self,
            Quantity::WheelSpeedFrontLeft
                | Quantity::WheelSpeedFrontRight
                | Quantity::WheelSpeedRearLeft
                | Quantity::WheelSpeedRearRight
                | Quantity::WheelSpeedFront
                | Quantity::WheelSpeedRear
        )
    }
}

/// One value per quantity, indexed by [`Quantity`].
#[derive(Debug, Clone, Copy, Default)]
struct PerQuantity<T>([T; QUANTITIES]);

/// How many quantities there are: those of [`Quantity::ALL`] and [`Quantity::WHEEL_SPEEDS`],
/// every variant once, the last one last.
const QUANTITIES: usize = Quantity::ALL.len() + Quantity::WHEEL_SPEEDS.len();
const _: () = assert!(QUANTITIES == Quantity::WheelSpeedRear as usize + 1);

impl<T> Index<Quantity> for PerQuantity<T> {
    type Output = T;
    fn index(&self, q: Quantity) -> &T {
        &self.0[q as usize]
    }
}

impl<T> IndexMut<Quantity> for PerQuantity<T> {
    fn index_mut(&mut self, q: Quantity) -> &mut T {
        &mut self.0[q as usize]
    }
}

/// A configured input, resolved against the DBC.
#[derive(Debug, Clone)]
struct Resolved {
    quantity: Quantity,
    message: usize,
    signals: Vec<usize>,
    mean: bool,
    sign_signal: Option<usize>,
    /// The qualifier signal and its raw value that means valid.
    qualifier: Option<(usize, u32)>,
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrameOutcome<'a> {
    Decoded,
    Unmapped,
    Rejected(Rejected<'a>),
}

/// A frame of a mapped message that was not used: the message and why. Printing it gives
/// `VEHICLE_DYNAMICS (0x101): 3 bytes, the DBC says 8`; making it allocates nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rejected<'a> {
    pub message: &'a MessageDef,
    pub reason: RejectReason,
}

impl fmt::Display for Rejected<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.message, self.reason)
    }
}

/// Why a frame of a mapped message was not used.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum RejectReason {
    #[error("{len} bytes, the DBC says {expected}")]
    WrongLength { len: usize, expected: usize },
    /// The frame was good, but its message is still recovering from a fault.
    #[error("recovering from a fault")]
    Recovering,
    #[error(transparent)]
    Integrity(IntegrityFault),
    #[error("{} {value} is outside [{}, {}]", .quantity.plausible().0, .quantity.plausible().1, .quantity.plausible().2)]
    Implausible { quantity: Quantity, value: f64 },
    /// The input's qualifier signal says its value is not valid (a substitute value).
    #[error("{}: the qualifier is {raw}, {valid} means valid", .quantity.config_name())]
    Disqualified {
        quantity: Quantity,
        /// Saturated at `u32::MAX`, to keep the reason small (a qualifier is a bit or two).
        raw: u32,
        valid: u32,
    },
}

/// Frames rejected for one input, by why.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct InputRejections {
    /// A value outside what a road vehicle can reach.
    pub implausible: u64,
    /// The qualifier signal said "not valid".
    pub disqualified: u64,
}

/// A config that does not fit its DBC. [`PipelineError::key`] says which config key it is
/// about, so the caller can name its line.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PipelineError {
    #[error("inputs.{} is required", .0.config_name())]
    MissingInput(Quantity),
    #[error("inputs.{}: message {message} is not in the DBC", .input.config_name())]
    NoInputMessage { input: Quantity, message: String },
    #[error("inputs.{}: message {message} has no signal {signal}", .input.config_name())]
    NoInputSignal {
        input: Quantity,
        /// `signals`, `sign_signal` or `qualifier`.
        field: &'static str,
        message: String,
        signal: String,
    },
    #[error(
        "inputs.{}: signal {signal} has no unit in the DBC; give `unit` ({})",
        .input.config_name(), unit_names()
    )]
    NoDbcUnit { input: Quantity, signal: String },
    #[error(
        "inputs.{}: signal {signal} is in \"{unit}\" in the DBC, which frictiond does not \
         know; give `unit` ({})",
        .input.config_name(), unit_names()
    )]
    UnknownDbcUnit {
        input: Quantity,
        signal: String,
        unit: String,
    },
    #[error(
        "inputs.{}: signals {first} and {other} have different units in the DBC; give `unit`",
        .input.config_name()
    )]
    MixedDbcUnits {
        input: Quantity,
        first: String,
        other: String,
    },
    #[error("checks: message {message} is not in the DBC")]
    NoCheckedMessage { check: usize, message: String },
    #[error("checks: message {message} carries no configured input")]
    CheckedMessageUnused { check: usize, message: String },
    #[error("{error}")]
    Check { check: usize, error: CheckError },
    #[error("output.message {0} is not in the DBC")]
    NoOutputMessage(String),
    #[error("output message {message} has no signal {signal}")]
    NoOutputSignal {
        message: String,
        signal: &'static str,
    },
    #[error("output message {0} is longer than 8 bytes")]
    OutputTooLong(String),
    #[error("output id {} must be a standard ID", IdText(*.0, false))]
    OutputIdNotStandard(u32),
    #[error("output id {} collides with input message {input}", IdText(*.id, false))]
    OutputIdCollides { id: u32, input: String },
    #[error("bounds id {} collides with {with}", IdText(*.id, false))]
    BoundsIdCollides { id: u32, with: String },
    #[error("output.bounds_message {0} is not in the DBC (\"none\" sends no bounds)")]
    NoBoundsMessage(String),
    #[error("bounds message {message} has no signal {signal}")]
    NoBoundsSignal {
        message: String,
        signal: &'static str,
    },
    #[error("output bounds id {} must be a standard ID", IdText(*.0, false))]
    BoundsIdNotStandard(u32),
    #[error("output.step_on: inputs.{} is not configured", .0.config_name())]
    StepOnNotConfigured(Quantity),
}

impl PipelineError {
    /// The config key the error is about, as [`crate::config::line_of`] takes it.
    pub fn key(&self) -> String {
        match self {
            PipelineError::MissingInput(q) => format!("inputs.{}", q.config_name()),
            PipelineError::NoInputMessage { input, .. } => {
                format!("inputs.{}.message", input.config_name())
            }
            PipelineError::NoInputSignal { input, field, .. } => {
                format!("inputs.{}.{field}", input.config_name())
            }
            PipelineError::NoDbcUnit { input, .. }
            | PipelineError::UnknownDbcUnit { input, .. }
            | PipelineError::MixedDbcUnits { input, .. } => {
                format!("inputs.{}.signals", input.config_name())
            }
            PipelineError::NoCheckedMessage { check, .. }
            | PipelineError::CheckedMessageUnused { check, .. } => {
                format!("checks[{check}].message")
            }
            PipelineError::Check { check, error } => {
                format!("checks[{check}].{}", error.field())
            }
            PipelineError::NoOutputMessage(_)
            | PipelineError::NoOutputSignal { .. }
            | PipelineError::OutputTooLong(_) => "output.message".into(),
            PipelineError::OutputIdNotStandard(_) | PipelineError::OutputIdCollides { .. } => {
                "output.id".into()
            }
            PipelineError::NoBoundsMessage(_) | PipelineError::NoBoundsSignal { .. } => {
                "output.bounds_message".into()
            }
            PipelineError::BoundsIdNotStandard(_) | PipelineError::BoundsIdCollides { .. } => {
                "output.bounds_id".into()
            }
            PipelineError::StepOnNotConfigured(_) => "output.step_on".into(),
        }
    }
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

/// The signals of the output message, by what they carry.
struct OutputSignals {
    crc: SignalDef,
    counter: SignalDef,
    status: SignalDef,
    valid: SignalDef,
    mu: SignalDef,
    mu_front: SignalDef,
    mu_rear: SignalDef,
    confidence: SignalDef,
}

impl OutputSignals {
    fn find(m: &MessageDef) -> Result<Self, PipelineError> {
        let find = |signal: &'static str| {
            m.signal_index(signal)
                .map(|i| m.signals[i].clone())
                .ok_or_else(|| PipelineError::NoOutputSignal {
                    message: m.name.clone(),
                    signal,
                })
        };
        Ok(OutputSignals {
            crc: find("CRC")?,
            counter: find("COUNTER")?,
            status: find("STATUS")?,
            valid: find("VALID")?,
            mu: find("MU")?,
            mu_front: find("MU_FRONT")?,
            mu_rear: find("MU_REAR")?,
            confidence: find("CONFIDENCE")?,
        })
    }
}

/// The output message's layout.
struct Output {
    /// Payload length, bytes.
    len: usize,
    id: u32,
    data_id: u16,
    period: f64,
    signals: OutputSignals,
    bounds: Option<BoundsOutput>,
}

/// The bounds message's layout: its ID (also its E2E data ID), length and signals.
struct BoundsOutput {
    id: u32,
    len: usize,
    crc: SignalDef,
    counter: SignalDef,
    status: SignalDef,
    mu_lower: SignalDef,
    mu_upper: SignalDef,
}

impl BoundsOutput {
    /// The bounds message `[output] bounds_message` names, in `db`: None when it is "none", or
    /// when it was left at the default and `db` does not define it.
    fn find(
        out: &crate::config::OutputConfig,
        db: &Database,
    ) -> Result<Option<Self>, PipelineError> {
        let name = match out.bounds_message.as_deref() {
            Some("none") => return Ok(None),
            Some(name) => name,
            None => crate::config::DEFAULT_BOUNDS_MESSAGE,
        };
        let Some((_, m)) = db.message_by_name(name) else {
            return match out.bounds_message {
                None => Ok(None),
                Some(_) => Err(PipelineError::NoBoundsMessage(name.to_string())),
            };
        };
        let find = |signal: &'static str| {
            m.signal_index(signal)
                .map(|i| m.signals[i].clone())
                .ok_or_else(|| PipelineError::NoBoundsSignal {
                    message: m.name.clone(),
                    signal,
                })
        };
        let id = out.bounds_id.unwrap_or(m.id);
        if m.extended || id > 0x7FF {
            return Err(PipelineError::BoundsIdNotStandard(id));
        }
        if m.size > 8 {
            return Err(PipelineError::OutputTooLong(m.name.clone()));
        }
        Ok(Some(BoundsOutput {
            id,
            len: m.size,
            crc: find("CRC")?,
            counter: find("COUNTER")?,
            status: find("STATUS")?,
            mu_lower: find("MU_LOWER")?,
            mu_upper: find("MU_UPPER")?,
        }))
    }
}

pub struct Pipeline {
    db: Database,
    inputs: Vec<Resolved>,
    /// For each message of the DBC, which of `inputs` it carries.
    by_message: Vec<Vec<usize>>,
    /// For each message of the DBC, its counter and checksum check, if configured.
    checks: Vec<Option<Integrity>>,
    held: PerQuantity<Held>,
    rejections: PerQuantity<InputRejections>,
    estimator: Box<dyn FrictionEstimator + Send>,
    /// Learns the axles' stiffness and the steering ratio from the same measurements, when
    /// enabled (`frictiond calibrate`, and the daemon with a state directory).
    calibrator: Option<Calibrator>,
    step_period: f64,
    next_step: Option<f64>,
    /// Step times reached (a step run, or none for stale inputs), and those passed over
    /// because [`Pipeline::advance`] came more than a period late.
    steps_due: u64,
    steps_skipped: u64,
    last: Option<Estimate>,
    output: Output,
    next_output: Option<f64>,
    counter: u8,
    stale: bool,
    /// `[output] step_on`: steps come from this message's frames instead of the tick.
    trigger: Option<Trigger>,
}

/// Stepping on a trigger message (`[output] step_on`).
#[derive(Debug, Clone, Copy)]
struct Trigger {
    /// Its index in the DBC.
    message: usize,
    /// The time of a trigger frame not stepped on yet.
    pending: Option<f64>,
    /// The time of the last trigger frame stepped on.
    last: Option<f64>,
    /// Its input's timeout, s: without a trigger frame for this long that input is stale.
    timeout: f64,
    /// The output went out without a step, as no trigger frame came for `timeout`.
    late: bool,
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
    ) -> Result<Self, PipelineError> {
        let inputs_cfg = &config.inputs;
        let required = [
            (Quantity::Speed, &inputs_cfg.speed),
            (Quantity::Steer, &inputs_cfg.steering_wheel_angle),
            (Quantity::YawRate, &inputs_cfg.yaw_rate),
            (
                Quantity::LateralAcceleration,
                &inputs_cfg.lateral_acceleration,
            ),
        ];
        let mut inputs = Vec::new();
        for (quantity, input) in required {
            let input = input
                .as_ref()
                .ok_or(PipelineError::MissingInput(quantity))?;
            inputs.push(resolve(&db, config, input, quantity)?);
        }
        if let Some(ax) = &inputs_cfg.longitudinal_acceleration {
            inputs.push(resolve(
                &db,
                config,
                ax,
                Quantity::LongitudinalAcceleration,
            )?);
        }
        // Config::check made sure they come all four or as a pair, not both.
        for (input, quantity) in inputs_cfg.wheels().into_iter().zip(Quantity::WHEEL_SPEEDS) {
            if let Some(input) = input {
                inputs.push(resolve(&db, config, input, quantity)?);
            }
        }
        if let (Some(front), Some(rear)) =
            (&inputs_cfg.wheel_speed_front, &inputs_cfg.wheel_speed_rear)
        {
            inputs.push(resolve(&db, config, front, Quantity::WheelSpeedFront)?);
            inputs.push(resolve(&db, config, rear, Quantity::WheelSpeedRear)?);
        }
        let messages = db.messages().len();
        let mut by_message = vec![Vec::new(); messages];
        for (i, r) in inputs.iter().enumerate() {
            by_message[r.message].push(i);
        }
        let mut checks: Vec<Option<Integrity>> = vec![None; messages];
        for (check, c) in config.checks.iter().enumerate() {
            let (index, m) =
                db.message_by_name(&c.message)
                    .ok_or_else(|| PipelineError::NoCheckedMessage {
                        check,
                        message: c.message.clone(),
                    })?;
            if by_message[index].is_empty() {
                return Err(PipelineError::CheckedMessageUnused {
                    check,
                    message: m.to_string(),
                });
            }
            checks[index] =
                Some(Integrity::new(c, m).map_err(|error| PipelineError::Check { check, error })?);
        }
        let out = &config.output;
        let (_, message) = output_db
            .unwrap_or(&db)
            .message_by_name(&out.message)
            .ok_or_else(|| PipelineError::NoOutputMessage(out.message.clone()))?;
        let signals = OutputSignals::find(message)?;
        if message.size > 8 {
            return Err(PipelineError::OutputTooLong(message.name.clone()));
        }
        let id = out.id.unwrap_or(message.id);
        if message.extended || id > 0x7FF {
            return Err(PipelineError::OutputIdNotStandard(id));
        }
        for r in &inputs {
            let m = db.message(r.message);
            if !m.extended && m.id == id {
                return Err(PipelineError::OutputIdCollides {
                    id,
                    input: m.to_string(),
                });
            }
        }
        let bounds = BoundsOutput::find(out, output_db.unwrap_or(&db))?;
        if let Some(b) = &bounds {
            if b.id == id {
                return Err(PipelineError::BoundsIdCollides {
                    id,
                    with: "the output message's id (output.id)".into(),
                });
            }
            for r in &inputs {
                let m = db.message(r.message);
                if !m.extended && m.id == b.id {
                    return Err(PipelineError::BoundsIdCollides {
                        id: b.id,
                        with: format!("input message {m}"),
                    });
                }
            }
        }
        let output = Output {
            len: message.size,
            id,
            data_id: out.data_id.unwrap_or(id as u16),
            period: out.period_ms as f64 / 1000.0,
            signals,
            bounds,
        };
        let trigger = match out.step_on {
            None => None,
            Some(step_on) => {
                let quantity = Quantity::from(step_on);
                let input = (inputs.iter().find(|r| r.quantity == quantity))
                    .ok_or(PipelineError::StepOnNotConfigured(quantity))?;
                Some(Trigger {
                    message: input.message,
                    pending: None,
                    last: None,
                    timeout: input.timeout,
                    late: false,
                })
            }
        };
        Ok(Pipeline {
            trigger,
            estimator: estimator::build(config.estimator.method, config.estimator_params()),
            calibrator: None,
            step_period: 1.0 / config.estimator.rate_hz,
            db,
            inputs,
            by_message,
            checks,
            held: PerQuantity::default(),
            rejections: PerQuantity::default(),
            next_step: None,
            steps_due: 0,
            steps_skipped: 0,
            last: None,
            output,
            next_output: None,
            counter: 0,
            stale: true,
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
                let m = self.db.message(r.message);
                (m.id, m.extended)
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

    /// How often the caller should call [`Pipeline::advance`] without a frame: every step
    /// period, or with `[output] step_on` (steps come with frames) every half output period,
    /// so that an output without a trigger goes out at most half a period late.
    pub fn tick_period(&self) -> f64 {
        match self.trigger {
            None => self.step_period,
            Some(_) => self.output.period / 2.0,
        }
    }

    /// Step times passed over so far because [`Pipeline::advance`] was called more than a
    /// step period late (a daemon whose tick falls behind, a replay with a gap in its log),
    /// each step once. Always 0 with `[output] step_on`, whose steps come with the frames.
    pub fn steps_skipped(&self) -> u64 {
        self.steps_skipped
    }

    /// Step times reached so far with the fixed tick (a step run, or none for stale inputs):
    /// over a second, the rate at which the estimator can step.
    pub fn steps_due(&self) -> u64 {
        self.steps_due
    }

    /// The step times start again at the next [`Pipeline::advance`]: after a time without
    /// calls that was no lateness (the daemon reopening its socket), so that none is counted
    /// as passed over.
    pub fn restart_step_times(&mut self) {
        self.next_step = None;
    }

    /// Frames rejected by counter and checksum checks so far.
    pub fn integrity_failures(&self) -> u64 {
        self.checks.iter().flatten().map(|c| c.failures).sum()
    }

    /// Frames rejected for each configured input so far, by why.
    pub fn input_rejections(&self) -> impl Iterator<Item = (Quantity, InputRejections)> + '_ {
        self.inputs
            .iter()
            .map(|r| (r.quantity, self.rejections[r.quantity]))
    }

    /// A frame received at `time` (s).
    pub fn on_frame(
        &mut self,
        time: f64,
        id: u32,
        extended: bool,
        data: &[u8],
    ) -> FrameOutcome<'_> {
        let Some(index) = self.db.message_index(id, extended) else {
            return FrameOutcome::Unmapped;
        };
        if self.by_message[index].is_empty() {
            return FrameOutcome::Unmapped;
        }
        let m = self.db.message(index);
        let reject = |reason| FrameOutcome::Rejected(Rejected { message: m, reason });
        if data.len() != m.size {
            return reject(RejectReason::WrongLength {
                len: data.len(),
                expected: m.size,
            });
        }
        if let Some(check) = self.checks[index].as_mut() {
            match check.check(m.id, data) {
                Ok(true) => {}
                Ok(false) => return reject(RejectReason::Recovering),
                Err(fault) => return reject(RejectReason::Integrity(fault)),
            }
        }
        // Decode everything first, so that one implausible signal rejects the whole frame.
        let mut values = PerQuantity([f64::NAN; QUANTITIES]);
        for &i in &self.by_message[index] {
            let r = &self.inputs[i];
            if let Some((q, valid)) = r.qualifier {
                // The length was checked, so the qualifier fits.
                let raw = m.signals[q].raw(data).unwrap_or(u64::MAX);
                if raw != u64::from(valid) {
                    let raw = u32::try_from(raw).unwrap_or(u32::MAX);
                    self.rejections[r.quantity].disqualified += 1;
                    return reject(RejectReason::Disqualified {
                        quantity: r.quantity,
                        raw,
                        valid,
                    });
                }
            }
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
            let (_, lo, hi) = r.quantity.plausible();
            if !(lo..=hi).contains(&value) {
                self.rejections[r.quantity].implausible += 1;
                return reject(RejectReason::Implausible {
                    quantity: r.quantity,
                    value,
                });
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
        if let Some(t) = self.trigger.as_mut().filter(|t| t.message == index) {
            t.pending = Some(time);
        }
        FrameOutcome::Decoded
    }

    fn fresh(&self, time: f64) -> bool {
        (self.inputs.iter())
            .filter(|r| !r.quantity.optional())
            .all(|r| self.is_fresh(r, time))
    }

    fn is_fresh(&self, r: &Resolved, time: f64) -> bool {
        self.held[r.quantity]
            .time
            .is_some_and(|t| time - t <= r.timeout && time >= t)
    }

    /// The wheel speeds, each wheel's or each axle's mean, when they are configured and
    /// fresh.
    fn wheel_speeds(&self, time: f64) -> Option<WheelSpeeds> {
        use estimator::{Axles, Sides};
        let mut wheels = (self.inputs.iter()).filter(|r| r.quantity.optional());
        let first = wheels.next()?;
        let per_axle = first.quantity == Quantity::WheelSpeedFront;
        let mut wheels = std::iter::once(first).chain(wheels);
        let mut value = || {
            let r = wheels.next()?;
            self.is_fresh(r, time).then(|| self.held[r.quantity].value)
        };
        if per_axle {
            return Some(WheelSpeeds::AxleMeans(Axles::new(value()?, value()?)));
        }
        Some(WheelSpeeds::Wheels(Axles::new(
            Sides::new(value()?, value()?),
            Sides::new(value()?, value()?),
        )))
    }

    /// Advances to `time`: runs the estimator step if one is due, and appends the output
    /// frames that are due (at most a few, if time jumped) to `out`. Returns true when the
    /// estimator stepped, so that [`Pipeline::last_estimate`] is new.
    pub fn advance(&mut self, time: f64, out: &mut Vec<OutputFrame>) -> bool {
        if self.trigger.is_some() {
            return self.advance_on_trigger(time, out);
        }
        let mut stepped = false;
        let next = *self.next_step.get_or_insert(time);
        if time >= next {
            self.steps_due += 1;
            stepped = self.step(time);
            // Catch up without a burst of steps after a gap: the next step is one period on,
            // and the step times passed over are counted.
            let mut n = next + self.step_period;
            if n <= time {
                self.steps_skipped += ((time - next) / self.step_period) as u64;
                n = time + self.step_period;
            }
            self.next_step = Some(n);
        }
        let due = *self.next_output.get_or_insert(time);
        if time >= due {
            self.output_frames(time, out);
            let mut n = due + self.output.period;
            if n <= time {
                n = time + self.output.period;
            }
            self.next_output = Some(n);
        }
        stepped
    }

    /// [`Pipeline::advance`] with `[output] step_on`: a step at the time of the trigger frame
    /// that came since the last call, if one did, and the output right after it when it is
    /// due. It is due from half a trigger interval before its time (half a period at most),
    /// so a trigger at the output's own rate sends after every step in spite of jitter, and a
    /// faster one is decimated to one output a period, each after the first step that is
    /// due; a slower one sends after every step. Without a trigger frame for longer than its
    /// input's timeout (when no step could be fresh), the output goes on the period without a
    /// step, saying "input stale" ([`Pipeline::trigger_late`]), until a trigger frame comes;
    /// the step on that one sends at once, and the period starts again from it.
    fn advance_on_trigger(&mut self, time: f64, out: &mut Vec<OutputFrame>) -> bool {
        let half = self.output.period / 2.0;
        let Some(trigger) = self.trigger.as_mut() else {
            return false;
        };
        let pending = trigger.pending.take();
        let due = *self.next_output.get_or_insert(pending.unwrap_or(time));
        let Some(t) = pending else {
            if time >= due && trigger.last.is_none_or(|l| time - l > trigger.timeout) {
                trigger.late = true;
                self.stale = true;
                self.output_frames(time, out);
                self.next_output = Some(time + self.output.period);
            }
            return false;
        };
        // The first trigger frame, or the first after they stopped, sends at once.
        let resumed = std::mem::replace(&mut trigger.late, false);
        let early = match trigger.last.replace(t) {
            Some(last) if !resumed => ((t - last) / 2.0).clamp(0.0, half),
            _ => f64::INFINITY,
        };
        let (stepped, time) = (self.step(t), t);
        if time >= due - early {
            self.output_frames(time, out);
            let mut n = due + self.output.period;
            if n - early <= time {
                n = time + self.output.period;
            }
            self.next_output = Some(n);
        }
        stepped
    }

    /// With `[output] step_on`: the last output went out without a step, as no trigger frame
    /// came for its input's timeout (see [`Pipeline::advance`]); false again after the next
    /// trigger frame.
    pub fn trigger_late(&self) -> bool {
        self.trigger.is_some_and(|t| t.late)
    }

    /// The trigger message of `[output] step_on`, if set.
    pub fn trigger_message(&self) -> Option<&MessageDef> {
        self.trigger.map(|t| self.db.message(t.message))
    }

    /// One estimator step at `time` with the held values, when they are fresh; returns true
    /// when it stepped.
    fn step(&mut self, time: f64) -> bool {
        self.stale = !self.fresh(time);
        if self.stale {
            return false;
        }
        let h = &self.held;
        let m = Measurement {
            t: time,
            speed: h[Quantity::Speed].value,
            steer: h[Quantity::Steer].value,
            yaw_rate: h[Quantity::YawRate].value,
            ay: h[Quantity::LateralAcceleration].value,
            ax: h[Quantity::LongitudinalAcceleration].value,
            wheel_speeds: self.wheel_speeds(time),
        };
        self.last = Some(self.estimator.step(&m));
        if let Some(c) = &mut self.calibrator {
            c.observe(&m);
        }
        true
    }

    /// Starts learning the calibration from every step's measurement (from now on).
    pub fn enable_calibration(&mut self, params: EstimatorParams, tuning: CalibrationTuning) {
        self.calibrator = Some(Calibrator::new(params, tuning));
    }

    /// What the calibration has learnt so far (None when it is off, or before it can say).
    pub fn calibration(&self) -> Option<Calibration> {
        self.calibrator.as_ref()?.calibration()
    }

    /// How many linear-range samples the calibration has used (0 when it is off).
    pub fn calibration_samples(&self) -> u64 {
        self.calibrator.as_ref().map_or(0, Calibrator::samples)
    }

    /// The last estimate (None before the first step).
    pub fn last_estimate(&self) -> Option<&Estimate> {
        self.last.as_ref()
    }

    /// The frames of one output period: the estimate, then its bounds (same counter).
    fn output_frames(&mut self, time: f64, out: &mut Vec<OutputFrame>) {
        let counter = self.counter;
        let estimate = self.output_frame(time);
        out.push(estimate);
        if let Some(b) = &self.output.bounds {
            let (lower, upper) = self
                .last
                .map(|e| (e.mu_lower, e.mu_upper))
                .unwrap_or((0.0, b.mu_upper.max));
            let mut data = [0u8; 8];
            let payload = &mut data[..b.len];
            put(&b.counter, f64::from(counter), payload);
            put(&b.status, f64::from(estimate.status as u8), payload);
            put(&b.mu_lower, lower, payload);
            put(&b.mu_upper, upper, payload);
            let crc = frame_crc(b.id as u16, payload);
            put(&b.crc, f64::from(crc), payload);
            out.push(OutputFrame {
                time,
                id: b.id,
                data,
                len: b.len,
                status: estimate.status,
            });
        }
    }

    /// Whether a required input has not come for longer than its timeout by `time` (or has
    /// never come): an output says "input stale" then, between steps too (with `rate_hz`
    /// below the output rate, it said so only at the next step, up to a step period late).
    fn aged_out(&self, time: f64) -> bool {
        (self.inputs.iter())
            .filter(|r| !r.quantity.optional())
            .any(|r| {
                self.held[r.quantity]
                    .time
                    .is_none_or(|t| time - t > r.timeout)
            })
    }

    fn output_frame(&mut self, time: f64) -> OutputFrame {
        let stale = self.stale || self.aged_out(time);
        let o = &self.output;
        let faulted = self.checks.iter().flatten().any(Integrity::faulted);
        let (status, e) = match (&self.last, stale) {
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
        let payload = &mut data[..o.len];
        let s = &o.signals;
        put(&s.counter, f64::from(self.counter), payload);
        put(&s.status, f64::from(status as u8), payload);
        put(&s.valid, if valid { 1.0 } else { 0.0 }, payload);
        put(&s.mu, mu, payload);
        put(&s.mu_front, mu_f, payload);
        put(&s.mu_rear, mu_r, payload);
        put(
            &s.confidence,
            if valid { conf } else { conf.min(0.49) },
            payload,
        );
        let crc = frame_crc(o.data_id, payload);
        put(&s.crc, f64::from(crc), payload);
        self.counter = (self.counter + 1) % 16;
        OutputFrame {
            time,
            id: o.id,
            data,
            len: o.len,
            status,
        }
    }
}

/// Encodes `value` into `payload`, clamped to the signal's range; the output messages fit 8
/// bytes, so this cannot fail.
fn put(signal: &SignalDef, value: f64, payload: &mut [u8]) {
    let range = (signal.min.min(signal.max), signal.max.max(signal.min));
    let _ = signal.encode(value.clamp(range.0, range.1), payload);
}

fn resolve(
    db: &Database,
    config: &Config,
    input: &InputSignal,
    quantity: Quantity,
) -> Result<Resolved, PipelineError> {
    let (message, m) =
        db.message_by_name(&input.message)
            .ok_or_else(|| PipelineError::NoInputMessage {
                input: quantity,
                message: input.message.clone(),
            })?;
    let find = |field: &'static str, signal: &str| {
        m.signal_index(signal)
            .ok_or_else(|| PipelineError::NoInputSignal {
                input: quantity,
                field,
                message: m.name.clone(),
                signal: signal.to_string(),
            })
    };
    let signals = input
        .signals
        .iter()
        .map(|s| find("signals", s))
        .collect::<Result<Vec<_>, _>>()?;
    let sign_signal = input
        .sign_signal
        .as_deref()
        .map(|s| find("sign_signal", s))
        .transpose()?;
    let qualifier = match (&input.qualifier, input.qualifier_valid) {
        (Some(name), Some(valid)) => Some((find("qualifier", name)?, valid)),
        // The config insists on both or neither.
        _ => None,
    };
    let (unit, _) = input_unit(m, input, quantity)?;
    let mut factor = unit.to_si() * input.sign * input.scale;
    if quantity == Quantity::Steer {
        factor /= config.vehicle.steering_ratio;
    }
    Ok(Resolved {
        quantity,
        message,
        signals,
        mean: input.combine == Combine::Mean,
        sign_signal,
        qualifier,
        factor,
        timeout: input.timeout_ms as f64 / 1000.0,
    })
}

/// The unit of an input: the config's `unit`, or else the DBC's unit of its signals (which
/// must all be the same, and one [`Unit::from_dbc`] knows). The flag says it came from the DBC.
pub fn input_unit(
    m: &MessageDef,
    input: &InputSignal,
    quantity: Quantity,
) -> Result<(Unit, bool), PipelineError> {
    if let Some(unit) = input.unit {
        return Ok((unit, false));
    }
    let mut first: Option<&SignalDef> = None;
    for name in &input.signals {
        let Some(s) = m.signal_index(name).map(|i| &m.signals[i]) else {
            return Err(PipelineError::NoInputSignal {
                input: quantity,
                field: "signals",
                message: m.name.clone(),
                signal: name.clone(),
            });
        };
        match first {
            None => first = Some(s),
            Some(f) if f.unit.trim() != s.unit.trim() => {
                return Err(PipelineError::MixedDbcUnits {
                    input: quantity,
                    first: f.name.clone(),
                    other: s.name.clone(),
                });
            }
            Some(_) => {}
        }
    }
    // The config insists on at least one signal.
    let s = first.ok_or(PipelineError::MissingInput(quantity))?;
    if s.unit.trim().is_empty() {
        return Err(PipelineError::NoDbcUnit {
            input: quantity,
            signal: s.name.clone(),
        });
    }
    Unit::from_dbc(&s.unit)
        .map(|u| (u, true))
        .ok_or_else(|| PipelineError::UnknownDbcUnit {
            input: quantity,
            signal: s.name.clone(),
            unit: s.unit.clone(),
        })
}

/// The units the config takes, for error messages.
fn unit_names() -> String {
    Unit::ALL.map(Unit::name).join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pipeline() -> Pipeline {
        let config = Config::parse(include_str!("../../examples/frictiond.toml")).unwrap();
        Pipeline::new(&config, crate::gateway::project_database().clone(), None).unwrap()
    }

    fn rejected(outcome: FrameOutcome<'_>) -> (RejectReason, String) {
        match outcome {
            FrameOutcome::Rejected(r) => (r.reason, r.to_string()),
            other => panic!("not rejected: {other:?}"),
        }
    }

    #[test]
    fn a_rejected_frame_says_why() {
        let mut p = pipeline();
        let (reason, text) = rejected(p.on_frame(0.0, 0x101, false, &[8, 0, 0xD8]));
        assert_eq!(
            reason,
            RejectReason::WrongLength {
                len: 3,
                expected: 8
            }
        );
        assert_eq!(text, "VEHICLE_DYNAMICS (0x101): 3 bytes, the DBC says 8");
        // 300 deg/s of yaw rate: more than a road vehicle can do.
        let (reason, text) =
            rejected(p.on_frame(0.0, 0x101, false, &[0x30, 0x75, 0, 0, 0, 0, 0, 0]));
        let value = 300f64.to_radians();
        assert_eq!(
            reason,
            RejectReason::Implausible {
                quantity: Quantity::YawRate,
                value
            }
        );
        assert_eq!(
            text,
            format!("VEHICLE_DYNAMICS (0x101): yaw_rate {value} is outside [-5, 5]")
        );
        assert_eq!(p.on_frame(0.0, 0x7FF, false, &[]), FrameOutcome::Unmapped);
    }

    #[test]
    fn reject_reasons_are_small_copy_values() {
        fn copy<T: Copy>() {}
        copy::<RejectReason>();
        copy::<Rejected<'_>>();
        assert!(std::mem::size_of::<RejectReason>() <= 24);
    }

    #[test]
    fn quantities_follow_the_plausible_table() {
        let names: Vec<_> = Quantity::ALL.iter().map(|q| q.plausible().0).collect();
        assert_eq!(names, ["speed", "steer", "yaw_rate", "ay", "ax"]);
    }

    #[test]
    fn an_output_between_steps_says_stale_once_an_input_has_timed_out() {
        // Two steps a second, an output every 100 ms, VEHICLE_DYNAMICS's timeout 50 ms.
        let text =
            include_str!("../../examples/frictiond.toml").replace("rate_hz = 100", "rate_hz = 2");
        let config = Config::parse(&text).unwrap();
        let mut p =
            Pipeline::new(&config, crate::gateway::project_database().clone(), None).unwrap();
        let mut out = Vec::new();
        for k in 0..=100 {
            let t = k as f64 * 0.01;
            inputs_at(&mut p, t);
            p.advance(t, &mut out);
        }
        assert!(
            out.iter()
                .rev()
                .take(3)
                .all(|o| o.status != Status::InputStale)
        );
        out.clear();
        // The inputs stop at 1.0 s; the next step is at 1.5 s.
        for k in 1..=40 {
            p.advance(1.0 + k as f64 * 0.01, &mut out);
        }
        let estimates: Vec<_> = out.iter().filter(|o| o.id == 0x3A0).collect();
        assert!(estimates.len() >= 3, "{}", estimates.len());
        assert!(
            estimates.iter().all(|o| o.status == Status::InputStale),
            "{:?}",
            estimates
                .iter()
                .map(|o| (o.time, o.status))
                .collect::<Vec<_>>()
        );
    }

    /// WHEEL_SPEEDS with front left, front right, rear left, rear right in km/h.
    fn wheel_frame(kph: [f64; 4]) -> [u8; 8] {
        let mut data = [0; 8];
        for (i, v) in kph.iter().enumerate() {
            let raw = (v / 0.01).round() as u16;
            data[2 * i..2 * i + 2].copy_from_slice(&raw.to_le_bytes());
        }
        data
    }

    /// The example config's four wheel inputs reach the estimator wheel by wheel, each in
    /// its place; the axle-mean form gives each axle's mean; one stale wheel leaves them all
    /// out.
    #[test]
    fn wheel_speeds_reach_the_estimator_wheel_by_wheel() {
        let kph = [36.0, 39.6, 43.2, 46.8];
        let mps = kph.map(|v| v / 3.6);
        let close = |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
        let mut p = pipeline();
        assert_eq!(p.wheel_speeds(0.0), None, "none received");
        let decoded = p.on_frame(0.0, 0x103, false, &wheel_frame(kph));
        assert_eq!(decoded, FrameOutcome::Decoded);
        let Some(WheelSpeeds::Wheels(w)) = p.wheel_speeds(0.01) else {
            panic!("{:?}", p.wheel_speeds(0.01));
        };
        let got = [w.front.left, w.front.right, w.rear.left, w.rear.right];
        assert!(close(&got, &mps), "{w:?}");
        assert_eq!(p.wheel_speeds(0.2), None, "stale after its 50 ms");

        let text = include_str!("../../examples/frictiond.toml");
        let start = text.find("[inputs.wheel_speed_fl]").unwrap();
        let end = text.find("[output]").unwrap();
        let per_axle = "[inputs.wheel_speed_front]\nmessage = \"WHEEL_SPEEDS\"\n\
            signals = [\"WHEEL_SPEED_FL\", \"WHEEL_SPEED_FR\"]\ncombine = \"mean\"\n\
            unit = \"km/h\"\n\n[inputs.wheel_speed_rear]\nmessage = \"WHEEL_SPEEDS\"\n\
            signals = [\"WHEEL_SPEED_RL\", \"WHEEL_SPEED_RR\"]\ncombine = \"mean\"\n\
            unit = \"km/h\"\n\n";
        let text = format!("{}{per_axle}{}", &text[..start], &text[end..]);
        let config = Config::parse(&text).unwrap();
        let mut p =
            Pipeline::new(&config, crate::gateway::project_database().clone(), None).unwrap();
        p.on_frame(0.0, 0x103, false, &wheel_frame(kph));
        let Some(WheelSpeeds::AxleMeans(a)) = p.wheel_speeds(0.01) else {
            panic!("{:?}", p.wheel_speeds(0.01));
        };
        let want = [0.5 * (mps[0] + mps[1]), 0.5 * (mps[2] + mps[3])];
        assert!(close(&[a.front, a.rear], &want), "{a:?}");
    }

    #[test]
    fn advance_says_whether_it_stepped() {
        let mut p = pipeline();
        let mut out = Vec::new();
        assert!(!p.advance(0.0, &mut out), "no inputs yet: stale, no step");
        let ids: Vec<u32> = out.iter().map(|o| o.id).collect();
        assert_eq!(
            ids,
            [0x3A0, 0x3A1],
            "the estimate and its bounds are due at once"
        );
        assert!(
            out.iter().all(|o| o.status == Status::InputStale),
            "saying stale"
        );
        for id in [0x101, 0x102, 0x104] {
            assert_eq!(p.on_frame(0.005, id, false, &[0; 8]), FrameOutcome::Decoded);
        }
        assert!(p.advance(0.010, &mut out));
        assert_eq!(p.last_estimate().map(|e| e.t), Some(0.010));
        assert!(!p.advance(0.015, &mut out), "the next step is 10 ms on");
        assert!(p.advance(0.020, &mut out));
        assert_eq!(p.step_period(), 0.01);
        assert_eq!(p.steps_skipped(), 0, "every step on time");
    }

    #[test]
    fn step_times_passed_over_by_a_late_advance_are_counted() {
        let mut p = pipeline();
        let mut out = Vec::new();
        p.advance(0.0, &mut out);
        p.advance(0.0102, &mut out);
        assert_eq!(p.steps_skipped(), 0, "0.2 ms late passes over no step");
        // Due at 0.020, 0.030, 0.040 and 0.050: one runs at 0.0555, three are passed over.
        p.advance(0.0555, &mut out);
        assert_eq!(p.steps_skipped(), 3);
        // The next is one period on, at 0.0655.
        assert!(!p.advance(0.065, &mut out));
        p.advance(0.0655, &mut out);
        p.advance(0.0756, &mut out);
        assert_eq!(p.steps_skipped(), 3, "on time again");
        assert_eq!(p.steps_due(), 5, "at 0, 0.0102, 0.0555, 0.0655 and 0.0756");
        // After a restart of the step times, a call a second later passes over none.
        p.restart_step_times();
        p.advance(1.0756, &mut out);
        assert_eq!((p.steps_due(), p.steps_skipped()), (6, 3));
    }

    /// The example with `[output] step_on = "yaw_rate"` (VEHICLE_DYNAMICS, 0x101) and `period`.
    fn triggered(period_ms: u64) -> Pipeline {
        let text = include_str!("../../examples/frictiond.toml").replace(
            "period_ms = 100",
            &format!("period_ms = {period_ms}\nstep_on = \"yaw_rate\""),
        );
        let config = Config::parse(&text).unwrap();
        Pipeline::new(&config, crate::gateway::project_database().clone(), None).unwrap()
    }

    /// Sends the example's four inputs at `t`, VEHICLE_DYNAMICS last.
    fn inputs_at(p: &mut Pipeline, t: f64) {
        for id in [0x102, 0x103, 0x104, 0x101] {
            assert_eq!(p.on_frame(t, id, false, &[0; 8]), FrameOutcome::Decoded);
        }
    }

    #[test]
    fn with_step_on_each_trigger_frame_steps_at_its_own_time_and_sends_right_after() {
        let mut p = triggered(10);
        assert_eq!(p.tick_period(), 0.005);
        let mut out = Vec::new();
        // Triggers 10 ms apart with ±1 ms of jitter: an output after every one.
        for (k, jitter) in [0.0, 0.001, -0.001, 0.0009, -0.0009, 0.0]
            .iter()
            .enumerate()
        {
            let t = 1.0 + k as f64 * 0.010 + jitter;
            inputs_at(&mut p, t);
            out.clear();
            assert!(p.advance(t, &mut out), "trigger {k} steps");
            assert_eq!(p.last_estimate().map(|e| e.t), Some(t), "at its time");
            let sent: Vec<_> = out.iter().map(|o| (o.id, o.time)).collect();
            assert_eq!(sent, [(0x3A0, t), (0x3A1, t)], "trigger {k}");
            // A non-trigger frame, or a call without a frame, does not step.
            assert_eq!(p.on_frame(t, 0x102, false, &[0; 8]), FrameOutcome::Decoded);
            assert!(!p.advance(t + 0.002, &mut out));
            assert_eq!(out.len(), 2);
        }
    }

    #[test]
    fn with_step_on_a_slower_trigger_sends_after_each_step_and_nothing_between() {
        let mut p = triggered(10);
        let mut out = Vec::new();
        // Triggers 40 ms apart (within the 50 ms timeout), the daemon's tick every 5 ms.
        for k in 0..20 {
            let t = 1.0 + k as f64 * 0.040;
            inputs_at(&mut p, t);
            assert!(p.advance(t, &mut out));
            for tick in 1..8 {
                assert!(!p.advance(t + tick as f64 * 0.005, &mut out));
            }
        }
        let times: Vec<f64> = (out.iter().filter(|o| o.id == 0x3A0))
            .map(|o| o.time)
            .collect();
        let triggers: Vec<f64> = (0..20).map(|k| 1.0 + k as f64 * 0.040).collect();
        assert_eq!(times, triggers);
        assert!(!p.trigger_late());
    }

    #[test]
    fn with_step_on_a_faster_trigger_is_decimated_to_the_output_period() {
        let mut p = triggered(100);
        let mut out = Vec::new();
        let mut steps = 0;
        // 2 s of triggers at 100 Hz.
        for k in 0..200 {
            let t = k as f64 * 0.010;
            inputs_at(&mut p, t);
            steps += usize::from(p.advance(t, &mut out));
        }
        assert_eq!(steps, 200, "a step on every trigger");
        let times: Vec<f64> = (out.iter().filter(|o| o.id == 0x3A0))
            .map(|o| o.time)
            .collect();
        assert_eq!(times.len(), 20, "{times:?}");
        for pair in times.windows(2) {
            assert!((pair[1] - pair[0] - 0.100).abs() < 1e-9, "{times:?}");
        }
    }

    #[test]
    fn with_step_on_a_trigger_that_stops_leaves_outputs_saying_stale_on_the_period() {
        let mut p = triggered(100);
        let mut out = Vec::new();
        inputs_at(&mut p, 1.0);
        assert!(p.advance(1.0, &mut out));
        assert!(!p.trigger_late());
        out.clear();
        // The daemon's tick every 50 ms; the other inputs go on, VEHICLE_DYNAMICS does not.
        let tick = 0.050;
        for k in 1..=10 {
            let t = 1.0 + k as f64 * tick;
            assert_eq!(p.on_frame(t, 0x102, false, &[0; 8]), FrameOutcome::Decoded);
            assert!(!p.advance(t, &mut out), "no step without a trigger");
        }
        let times: Vec<f64> = (out.iter().filter(|o| o.id == 0x3A0))
            .map(|o| o.time)
            .collect();
        // At the output's time (1.1 s: VEHICLE_DYNAMICS's 50 ms timeout has passed), then once
        // a period, each on the first tick at or after its time (a boundary may fall either
        // side in floating point).
        let near = |t: f64, lo: f64| t >= lo - 1e-9 && t <= lo + tick + 1e-9;
        assert!(
            times.len() >= 4
                && near(times[0], 1.1)
                && times.windows(2).all(|w| near(w[1] - w[0], 0.100)),
            "{times:?}"
        );
        assert!(out.iter().all(|o| o.status == Status::InputStale));
        assert!(p.trigger_late());
        // The trigger comes back at 100 Hz: a step and its output at once, then one a period.
        out.clear();
        let last = times[times.len() - 1];
        for k in 0..12 {
            let t = last + 0.0205 + k as f64 * 0.010;
            inputs_at(&mut p, t);
            assert!(p.advance(t, &mut out));
            assert!(!p.trigger_late());
        }
        let times: Vec<f64> = (out.iter().filter(|o| o.id == 0x3A0))
            .map(|o| o.time)
            .collect();
        let back = last + 0.0205;
        assert!(
            times.len() == 2 && times[0] == back && (times[1] - back - 0.100).abs() < 1e-9,
            "{times:?}"
        );
        assert!(out.iter().all(|o| o.status != Status::InputStale));
    }

    #[test]
    fn step_on_an_input_that_is_not_configured_names_the_key() {
        let text = include_str!("../../examples/frictiond.toml")
            .replace("period_ms = 100", "step_on = \"longitudinal_acceleration\"")
            .replace("[inputs.longitudinal_acceleration]", "[inputs.unused]");
        let text = text.replace("[inputs.unused]\nmessage = \"VEHICLE_DYNAMICS\"\nsignals = [\"LONG_ACCEL\"]\nunit = \"m/s^2\"\ntimeout_ms = 50\n", "");
        let config = Config::parse(&text).unwrap();
        let e = Pipeline::new(&config, crate::gateway::project_database().clone(), None)
            .err()
            .unwrap();
        assert_eq!(e.key(), "output.step_on");
        assert_eq!(
            e.to_string(),
            "output.step_on: inputs.longitudinal_acceleration is not configured"
        );
        let e = Config::parse("[output]\nstep_on = \"wheel_speed_front\"\n").unwrap_err();
        assert!(
            e.to_string()
                .contains("unknown variant `wheel_speed_front`"),
            "{e}"
        );
    }

    #[test]
    fn a_unit_left_out_comes_from_the_dbc_or_is_an_error_naming_the_signal() {
        let db = Database::parse(
            "VERSION \"\"\n\nNS_ :\n\nBS_:\n\nBU_: ECU\n\nBO_ 100 M: 8 ECU\n \
             SG_ V : 0|16@1+ (0.01,0) [0|0] \"Unit_KiloMeterPerHour\" ECU\n \
             SG_ R : 16|16@1- (0.01,0) [0|0] \"\" ECU\n \
             SG_ P : 32|16@1+ (1,0) [0|0] \"Bar\" ECU\n \
             SG_ W : 48|16@1+ (1,0) [0|0] \"km/h\" ECU\n",
        )
        .unwrap();
        let m = &db.messages()[0];
        let input = |signals: &str| -> InputSignal {
            toml::from_str(&format!("message = \"M\"\nsignals = [{signals}]\n")).unwrap()
        };
        assert_eq!(
            input_unit(m, &input("\"V\""), Quantity::Speed),
            Ok((Unit::KilometresPerHour, true))
        );
        let mut given = input("\"R\"");
        given.unit = Some(Unit::DegreesPerSecond);
        assert_eq!(
            input_unit(m, &given, Quantity::YawRate),
            Ok((Unit::DegreesPerSecond, false))
        );
        let error = |signals, q| input_unit(m, &input(signals), q).unwrap_err().to_string();
        assert_eq!(
            error("\"R\"", Quantity::YawRate),
            "inputs.yaw_rate: signal R has no unit in the DBC; give `unit` (m/s, km/h, rad, deg, \
             rad/s, deg/s, m/s^2, g)"
        );
        assert!(
            error("\"P\"", Quantity::Speed)
                .starts_with("inputs.speed: signal P is in \"Bar\" in the DBC, which frictiond"),
        );
        assert_eq!(
            error("\"V\", \"W\"", Quantity::Speed),
            "inputs.speed: signals V and W have different units in the DBC; give `unit`"
        );
    }
}
