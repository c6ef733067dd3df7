//! The TOML configuration. Every table and key is optional; what is left out takes the paper's
//! value. Unknown keys, and values that make the model meaningless, are errors that name the
//! key and its line; [`Config::load`] adds the file.
//!
//! Values are checked after serde has built the structs, so a semantic error knows its key but
//! not where it was written; [`line_of`] finds the key's line in the text again (toml keeps
//! the span of every key). The gateway's own errors ([`crate::gateway::pipeline::PipelineError`])
//! name a key the same way, so the command can give their line too.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::estimator::friction::FrictionTuning;
use crate::estimator::{EstimatorParams, TireParams, VehicleParams};

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub vehicle: VehicleParams,
    /// The MF 5.2 tire: Table 4's coefficients with the keys given replaced. Without a `[tire]`
    /// table, [`TireParams::generic`] sized to the vehicle (see [`Config::tire_params`]).
    pub tire: Option<TireParams>,
    /// The bus side; needed by `run` and `replay`, not by `simulate`/`estimate`.
    pub can: Option<CanConfig>,
    #[serde(default)]
    pub estimator: EstimatorConfig,
    #[serde(default)]
    pub inputs: Inputs,
    #[serde(default)]
    pub output: OutputConfig,
    /// Alive counters and checksums of input messages, verified on every frame.
    #[serde(default)]
    pub checks: Vec<MessageCheck>,
    /// Geotagged estimates to an MQTT broker (off without the table); see docs/uplink.md.
    pub uplink: Option<UplinkConfig>,
}

/// `[uplink]`: what goes to the broker, how often, and where it waits while the broker is
/// away. Relative file paths are taken from the config file's folder.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UplinkConfig {
    pub broker_host: String,
    #[serde(default = "default_broker_port")]
    pub broker_port: u16,
    /// Names the car in every record and topic.
    pub vehicle_id: String,
    /// The MQTT client id; default `frictiond-VEHICLE_ID`.
    pub client_id: Option<String>,
    /// Records go to `TOPIC_PREFIX/VEHICLE_ID/friction`.
    #[serde(default = "default_topic_prefix")]
    pub topic_prefix: String,
    /// At most this many records a second while the estimate is valid.
    #[serde(default = "one")]
    pub max_rate_hz: f64,
    /// A record at least this often while the estimate is not valid, s.
    #[serde(default = "default_heartbeat_s")]
    pub heartbeat_s: f64,
    /// The on-disk queue; default `$STATE_DIRECTORY/uplink` (systemd's StateDirectory=), else
    /// `/var/lib/frictiond/uplink`.
    pub queue_dir: Option<PathBuf>,
    /// Records kept while the broker is away; beyond it the oldest are dropped (counted).
    #[serde(default = "default_queue_max_records")]
    pub queue_max_records: usize,
    /// The longest wait between two connection attempts, s (the backoff doubles up to it).
    #[serde(default = "default_reconnect_max_s")]
    pub reconnect_max_s: f64,
    /// MQTT keep-alive, s.
    #[serde(default = "default_keep_alive_s")]
    pub keep_alive_s: u64,
    /// gpsd to take the position from, `HOST:PORT`; without it records carry no position.
    pub gpsd: Option<String>,
    pub username: Option<String>,
    pub password: Option<String>,
    /// TLS: the CA that signed the broker's certificate. Without it the connection is plain
    /// TCP.
    pub ca_file: Option<PathBuf>,
    /// TLS client authentication: a certificate chain and its key (PEM), both or neither.
    pub client_cert_file: Option<PathBuf>,
    pub client_key_file: Option<PathBuf>,
}

fn default_broker_port() -> u16 {
    1883
}

fn default_topic_prefix() -> String {
    "frictiond".into()
}

fn default_heartbeat_s() -> f64 {
    30.0
}

fn default_queue_max_records() -> usize {
    50_000
}

fn default_reconnect_max_s() -> f64 {
    60.0
}

fn default_keep_alive_s() -> u64 {
    30
}

impl UplinkConfig {
    /// The queue directory: the configured one, else systemd's state directory, else
    /// `/var/lib/frictiond`, each with `uplink/` inside (a configured one as it is).
    pub fn queue_dir(&self, config_path: &Path) -> PathBuf {
        if let Some(dir) = &self.queue_dir {
            return relative_to(config_path, dir);
        }
        // STATE_DIRECTORY may list several, separated by colons: the first is ours.
        let state = std::env::var_os("STATE_DIRECTORY")
            .and_then(|s| {
                s.to_str()
                    .and_then(|s| s.split(':').next())
                    .map(PathBuf::from)
            })
            .unwrap_or_else(|| PathBuf::from("/var/lib/frictiond"));
        state.join("uplink")
    }

    /// A path of the config (the TLS files), taken from the config file's folder.
    pub fn path(&self, config_path: &Path, path: &Path) -> PathBuf {
        relative_to(config_path, path)
    }

    /// The first meaningless value: its key (under `uplink.`) and what is wrong with it.
    fn validate(&self) -> Result<(), (String, ValueProblem)> {
        let key = |k: &str| format!("uplink.{k}");
        // Upper ends a day or a kHz away from any use, so that each is a `Duration` or a
        // rate the uplink can hold.
        for (name, value, hi) in [
            ("max_rate_hz", self.max_rate_hz, 1000.0),
            ("heartbeat_s", self.heartbeat_s, 86_400.0),
            ("reconnect_max_s", self.reconnect_max_s, 86_400.0),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err((key(name), ValueProblem::NotPositive(value)));
            }
            if value > hi {
                let problem = ValueProblem::OutOfRange {
                    lo: 0.0,
                    hi,
                    got: value,
                };
                return Err((key(name), problem));
            }
        }
        if self.queue_max_records == 0 {
            return Err((key("queue_max_records"), ValueProblem::NotPositive(0.0)));
        }
        // The id goes into a topic level: no wildcards, no separators.
        if self.vehicle_id.is_empty() || self.vehicle_id.contains(['/', '+', '#']) {
            return Err((key("vehicle_id"), ValueProblem::TopicLevel));
        }
        if self.client_cert_file.is_some() != self.client_key_file.is_some() {
            return Err((key("client_cert_file"), ValueProblem::CertWithoutKey));
        }
        Ok(())
    }
}

/// Integrity of one input message, as openpilot's CAN parser checks it: a frame whose
/// checksum is wrong, or whose alive counter did not move on, is rejected; after `max_bad`
/// bad frames in a row the message is faulted (output status "fault") until `recover_good`
/// good frames in a row.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MessageCheck {
    pub message: String,
    /// The checksum signal, and how it is computed. A list names the parts of a checksum split
    /// over several signals, the most significant first (Hyundai's WHL_SPD11).
    pub checksum: Option<SignalParts>,
    #[serde(default)]
    pub algorithm: ChecksumAlgorithm,
    /// The alive-counter signal, or its parts (most significant first).
    pub counter: Option<SignalParts>,
    /// `volkswagen-mqb` only: the 16 data-ID bytes ("magic bytes"), one per counter value.
    /// Left out, opendbc's table for the message's CAN ID is used.
    pub data_ids: Option<Vec<u8>>,
    /// The counter may advance by 1 up to this many steps (frames lost on the way).
    #[serde(default = "one_u64")]
    pub counter_max_step: u64,
    #[serde(default = "default_max_bad")]
    pub max_bad: u32,
    #[serde(default = "default_recover_good")]
    pub recover_good: u32,
}

fn one_u64() -> u64 {
    1
}

fn default_max_bad() -> u32 {
    3
}

fn default_recover_good() -> u32 {
    5
}

/// One signal, or the parts of a value split over several signals, most significant first.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize)]
#[serde(untagged)]
pub enum SignalParts {
    One(String),
    Parts(Vec<String>),
}

impl SignalParts {
    /// The signal names, most significant part first.
    pub fn names(&self) -> &[String] {
        match self {
            SignalParts::One(name) => std::slice::from_ref(name),
            SignalParts::Parts(names) => names,
        }
    }
}

impl fmt::Display for SignalParts {
    /// `NAME`, or `HIGH:LOW` for a value in parts.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.names().join(":"))
    }
}

/// Checksum algorithms.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
pub enum ChecksumAlgorithm {
    /// Toyota's: the low and high byte of the CAN ID, the length, and every byte but the
    /// checksum's, summed modulo 256 (as opendbc computes it).
    #[default]
    #[serde(rename = "toyota")]
    Toyota,
    /// CRC-8/SAE-J1850 over the CAN ID (low, high byte) and every byte but the checksum's,
    /// as frictiond's own output frame (AUTOSAR E2E profile 1 style).
    #[serde(rename = "crc8-j1850")]
    Crc8J1850,
    /// Volkswagen MQB (AUTOSAR E2E profile 2 style): CRC-8/AUTOSAR (poly 0x2F, init and final
    /// XOR 0xFF) over every byte but the checksum's, then one data-ID byte chosen by the alive
    /// counter's value (`data_ids`), as opendbc computes it.
    #[serde(rename = "volkswagen-mqb")]
    VolkswagenMqb,
    /// Hyundai/Kia's 4-bit nibble sum: every 4-bit nibble of the payload, the checksum's bits
    /// taken as 0, summed; the checksum is (16 − sum mod 16) mod 16 (opendbc: EMS16, SCC12).
    #[serde(rename = "hyundai-nibble-sum")]
    HyundaiNibbleSum,
    /// Hyundai/Kia's wheel-speed checksum (WHL_SPD11): the number of 1 bits outside the
    /// checksum and the counter, XOR 9, low 4 bits.
    #[serde(rename = "hyundai-bit-count")]
    HyundaiBitCount,
    /// Hyundai/Kia's CRC-8 (poly 0x1D, init 0xFD, final XOR 0xDF) over every byte but the
    /// checksum's (opendbc: LKAS11 on newer cars, FCA11).
    #[serde(rename = "hyundai-crc8")]
    HyundaiCrc8,
}

impl ChecksumAlgorithm {
    /// Its name in the config.
    pub fn name(self) -> &'static str {
        match self {
            ChecksumAlgorithm::Toyota => "toyota",
            ChecksumAlgorithm::Crc8J1850 => "crc8-j1850",
            ChecksumAlgorithm::VolkswagenMqb => "volkswagen-mqb",
            ChecksumAlgorithm::HyundaiNibbleSum => "hyundai-nibble-sum",
            ChecksumAlgorithm::HyundaiBitCount => "hyundai-bit-count",
            ChecksumAlgorithm::HyundaiCrc8 => "hyundai-crc8",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CanConfig {
    /// SocketCAN interface, e.g. `can0`.
    pub interface: String,
    /// The DBC; a relative path is taken from the config file's folder.
    pub dbc: std::path::PathBuf,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    pub method: crate::estimator::Method,
    /// Estimator steps per second (driven by frame timestamps).
    pub rate_hz: f64,
    /// Metres over which the road is taken to have changed with probability 1 − 1/e since the
    /// last sample (see [`FrictionTuning::road_change_distance`]): shorter opens the bounds
    /// sooner, longer keeps them narrow for longer.
    pub road_change_distance: f64,
}

impl EstimatorConfig {
    /// The accepted `road_change_distance`, m: from a few car lengths to a long journey.
    const ROAD_CHANGE_DISTANCE: (f64, f64) = (10.0, 1.0e6);
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            method: crate::estimator::Method::Hierarchical,
            rate_hz: 100.0,
            road_change_distance: FrictionTuning::default().road_change_distance,
        }
    }
}

/// Where each quantity comes from. Speed, steering, yaw rate and lateral acceleration are
/// required by `run` and `replay`; longitudinal acceleration is optional (0 without it).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    pub speed: Option<InputSignal>,
    pub steering_wheel_angle: Option<InputSignal>,
    pub yaw_rate: Option<InputSignal>,
    pub lateral_acceleration: Option<InputSignal>,
    pub longitudinal_acceleration: Option<InputSignal>,
    /// The speed of each wheel, front left, front right, rear left, rear right (all four or
    /// none). Optional: with them the estimator also reads μ from braking and traction (the
    /// longitudinal path), each wheel at its own slip; a stale wheel speed leaves that path
    /// out for the step and does not stop the estimator.
    pub wheel_speed_fl: Option<InputSignal>,
    pub wheel_speed_fr: Option<InputSignal>,
    pub wheel_speed_rl: Option<InputSignal>,
    pub wheel_speed_rr: Option<InputSignal>,
    /// Instead of the four, the mean wheel speed of the front and of the rear axle (both or
    /// neither), for a bus that sends only those, or the axle's two signals with
    /// `combine = "mean"`: each axle's wheels then count as one, and an open differential's
    /// wheel that spins apart from the other reads μ low (the SUV's wheel spin on a 3 %
    /// bank: 0.17 on μ 0.2).
    pub wheel_speed_front: Option<InputSignal>,
    pub wheel_speed_rear: Option<InputSignal>,
}

impl Inputs {
    /// The per-wheel inputs' config names, in the order the pipeline resolves them.
    pub const WHEELS: [&'static str; 4] = [
        "wheel_speed_fl",
        "wheel_speed_fr",
        "wheel_speed_rl",
        "wheel_speed_rr",
    ];

    /// The per-wheel inputs, in [`Inputs::WHEELS`]' order.
    pub fn wheels(&self) -> [&Option<InputSignal>; 4] {
        [
            &self.wheel_speed_fl,
            &self.wheel_speed_fr,
            &self.wheel_speed_rl,
            &self.wheel_speed_rr,
        ]
    }
}

/// One quantity: a message, one or more of its signals, and how to turn them into SI with
/// ISO 8855 signs.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InputSignal {
    pub message: String,
    /// One signal, or several combined by `combine` (Toyota's angle + fraction: `sum`; four
    /// wheel speeds: `mean`).
    pub signals: Vec<String>,
    #[serde(default)]
    pub combine: Combine,
    /// The unit the DBC signal is in. Left out, the DBC's unit is taken (it must be one
    /// frictiond knows, see [`Unit::from_dbc`]).
    pub unit: Option<Unit>,
    /// +1 or −1, to turn the car's convention into ISO 8855 (left turn positive).
    #[serde(default = "one")]
    pub sign: f64,
    /// A signal of the same message whose value 1 means negative (VW's sign bits): it negates
    /// the combined value, before `sign` applies.
    pub sign_signal: Option<String>,
    /// A signal of the same message that says whether the value is valid (VW's QBit signals).
    /// A frame whose qualifier is not `qualifier_valid` is rejected and counted.
    pub qualifier: Option<String>,
    /// The qualifier's raw value that means valid; needed with `qualifier`.
    pub qualifier_valid: Option<u32>,
    /// Extra factor after the unit conversion.
    #[serde(default = "one")]
    pub scale: f64,
    /// The value is stale this long after its last frame.
    #[serde(default = "default_timeout_ms")]
    pub timeout_ms: u64,
}

fn one() -> f64 {
    1.0
}

fn default_timeout_ms() -> u64 {
    100
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Combine {
    #[default]
    Sum,
    Mean,
}

/// Units a DBC signal may carry, converted to SI.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Unit {
    #[serde(rename = "m/s")]
    MetresPerSecond,
    #[serde(rename = "km/h")]
    KilometresPerHour,
    #[serde(rename = "rad")]
    Radians,
    #[serde(rename = "deg")]
    Degrees,
    #[serde(rename = "rad/s")]
    RadiansPerSecond,
    #[serde(rename = "deg/s")]
    DegreesPerSecond,
    #[serde(rename = "m/s^2")]
    MetresPerSecondSquared,
    #[serde(rename = "g")]
    StandardGravity,
}

impl Unit {
    /// Every unit, for messages that list them.
    pub const ALL: [Unit; 8] = [
        Unit::MetresPerSecond,
        Unit::KilometresPerHour,
        Unit::Radians,
        Unit::Degrees,
        Unit::RadiansPerSecond,
        Unit::DegreesPerSecond,
        Unit::MetresPerSecondSquared,
        Unit::StandardGravity,
    ];

    /// Its name in the config.
    pub fn name(self) -> &'static str {
        match self {
            Unit::MetresPerSecond => "m/s",
            Unit::KilometresPerHour => "km/h",
            Unit::Radians => "rad",
            Unit::Degrees => "deg",
            Unit::RadiansPerSecond => "rad/s",
            Unit::DegreesPerSecond => "deg/s",
            Unit::MetresPerSecondSquared => "m/s^2",
            Unit::StandardGravity => "g",
        }
    }

    /// The unit a DBC writes, as real DBCs spell it: the config names (any case), `°`, `m/s²`,
    /// `kph`, and Vector's `Unit_…` names from VW's DBCs. None for anything else, and for a
    /// unit that is not written.
    pub fn from_dbc(text: &str) -> Option<Unit> {
        let t = text.trim();
        let unit = match t.to_ascii_lowercase().as_str() {
            "m/s" | "mps" | "unit_meterpersecon" | "unit_meterpersecond" => Unit::MetresPerSecond,
            "km/h" | "kph" | "kmh" | "unit_kilometerperhour" => Unit::KilometresPerHour,
            "rad" | "unit_radian" => Unit::Radians,
            "deg" | "°" | "degree" | "degrees" | "unit_degreofarc" => Unit::Degrees,
            "rad/s" | "unit_radianpersecon" => Unit::RadiansPerSecond,
            "deg/s" | "°/s" | "degree/s" | "unit_degreofarcpersecon" => Unit::DegreesPerSecond,
            "m/s^2" | "m/s²" | "m/s2" | "m/s/s" | "unit_meterperseconsquar" => {
                Unit::MetresPerSecondSquared
            }
            "g" | "unit_forceofgravi" => Unit::StandardGravity,
            _ => return None,
        };
        Some(unit)
    }

    pub fn to_si(self) -> f64 {
        match self {
            Unit::MetresPerSecond | Unit::Radians | Unit::RadiansPerSecond => 1.0,
            Unit::MetresPerSecondSquared => 1.0,
            Unit::KilometresPerHour => 1.0 / 3.6,
            Unit::Degrees | Unit::DegreesPerSecond => std::f64::consts::PI / 180.0,
            Unit::StandardGravity => 9.80665,
        }
    }
}

/// The friction frame for the ADAS ECU.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// The message that carries the estimate.
    pub message: String,
    /// The DBC that defines it, when it is not the input DBC (a real car's DBC has no friction
    /// message: point this at frictiond.dbc). Relative to the config file's folder.
    pub dbc: Option<std::path::PathBuf>,
    /// Override of the message's CAN ID (standard IDs only).
    pub id: Option<u32>,
    pub period_ms: u64,
    /// The E2E data ID that enters the CRC; default: the CAN ID.
    pub data_id: Option<u16>,
    /// The message that carries the bounds of μ, sent right after the estimate with the same
    /// alive counter; `"none"` sends none. The default, `FRICTION_BOUNDS`, is sent when the
    /// output DBC defines it.
    pub bounds_message: Option<String>,
    /// Override of its CAN ID; its E2E data ID is its CAN ID.
    pub bounds_id: Option<u32>,
    /// Step the estimator on each frame of this input's message, at the frame's time, and
    /// send the output right after the step (at most one per `period_ms`), instead of on the
    /// fixed `estimator.rate_hz` tick. None: the fixed tick.
    pub step_on: Option<StepOn>,
}

/// `[output] step_on` (and `run --step-on`): the input whose message triggers a step. Wheel
/// speeds are not offered: the estimator steps without them, so their message stopping would
/// stop the estimator while every input it needs is fresh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum StepOn {
    Speed,
    SteeringWheelAngle,
    YawRate,
    LateralAcceleration,
    LongitudinalAcceleration,
}

impl StepOn {
    /// Its name in the config and on the command line.
    pub fn config_name(self) -> &'static str {
        match self {
            StepOn::Speed => "speed",
            StepOn::SteeringWheelAngle => "steering_wheel_angle",
            StepOn::YawRate => "yaw_rate",
            StepOn::LateralAcceleration => "lateral_acceleration",
            StepOn::LongitudinalAcceleration => "longitudinal_acceleration",
        }
    }
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            message: "FRICTION_ESTIMATE".into(),
            dbc: None,
            id: None,
            period_ms: 100,
            data_id: None,
            bounds_message: None,
            bounds_id: None,
            step_on: None,
        }
    }
}

/// The bounds message when `[output] bounds_message` is not given.
pub const DEFAULT_BOUNDS_MESSAGE: &str = "FRICTION_BOUNDS";

/// A config file that cannot be used: the file, and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The I/O error is the source, so that `{:#}` prints `FILE: why` once.
    #[error("{}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}{}: {}", path.display(), LineSuffix(error.value_line()), error.without_line())]
    Invalid {
        path: PathBuf,
        error: ConfigParseError,
    },
}

/// `:LINE` when the line is known.
struct LineSuffix(Option<usize>);

impl fmt::Display for LineSuffix {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(line) => write!(f, ":{line}"),
            None => Ok(()),
        }
    }
}

/// Why config text cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigParseError {
    /// TOML syntax, an unknown key or a wrong type: toml's message, which shows the line and
    /// column.
    #[error("{message}")]
    Toml {
        message: String,
        line: Option<usize>,
    },
    /// A value that parses but means nothing to the model.
    #[error("{}", Located(self.line(), self.without_line()))]
    Value {
        key: String,
        line: Option<usize>,
        problem: ValueProblem,
    },
}

impl ConfigParseError {
    /// The line (from 1) the error is about, when it is known.
    pub fn line(&self) -> Option<usize> {
        match self {
            ConfigParseError::Toml { line, .. } | ConfigParseError::Value { line, .. } => *line,
        }
    }

    /// The line of a semantic error; toml's own messages show their line already.
    fn value_line(&self) -> Option<usize> {
        match self {
            ConfigParseError::Toml { .. } => None,
            ConfigParseError::Value { line, .. } => *line,
        }
    }

    /// The message without the line, for callers that print the line themselves.
    pub fn without_line(&self) -> impl fmt::Display + '_ {
        struct Bare<'a>(&'a ConfigParseError);
        impl fmt::Display for Bare<'_> {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                match self.0 {
                    ConfigParseError::Toml { message, .. } => f.write_str(message),
                    ConfigParseError::Value {
                        problem: ValueProblem::Vehicle(message),
                        ..
                    } => f.write_str(message),
                    ConfigParseError::Value { key, problem, .. } => write!(f, "{key} {problem}"),
                }
            }
        }
        Bare(self)
    }
}

/// `line N: MESSAGE`, or the message alone.
struct Located<T>(Option<usize>, T);

impl<T: fmt::Display> fmt::Display for Located<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(line) => write!(f, "line {line}: {}", self.1),
            None => write!(f, "{}", self.1),
        }
    }
}

/// A value as a user wrote it back: `1e300` in exponent form, not 301 digits.
struct Number(f64);

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let v = self.0;
        if v.is_finite() && v != 0.0 && !(1e-4..1e9).contains(&v.abs()) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

/// What is wrong with a value; the key is printed before it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ValueProblem {
    #[error("must be a finite number, got {0}")]
    NotFinite(f64),
    #[error("must not be zero: the model divides by it")]
    Zero,
    #[error("must be positive, got {}", Number(*.0))]
    NotPositive(f64),
    #[error("must be {lo} to {hi}, got {}", Number(*.got))]
    OutOfRange { lo: f64, hi: f64, got: f64 },
    #[error("must name at least one signal")]
    NoSignals,
    #[error("must be 1 or -1, got {0}")]
    Sign(f64),
    #[error("must be finite and non-zero, got {0}")]
    Scale(f64),
    #[error("must name a checksum, a counter or both (message {0})")]
    NothingChecked(String),
    #[error("must have 16 bytes, one per counter value, got {0}")]
    DataIdCount(usize),
    #[error("is only used by algorithm \"volkswagen-mqb\"")]
    DataIdsUnused,
    #[error("is needed with qualifier: the qualifier's raw value that means valid")]
    QualifierValueMissing,
    #[error("is given without a qualifier signal")]
    QualifierMissing,
    #[error("must be a non-empty MQTT topic level (no '/', '+' or '#')")]
    TopicLevel,
    #[error("and uplink.client_key_file go together: give both or neither")]
    CertWithoutKey,
    #[error("needs [inputs.{0}] too: the axles' mean wheel speeds come as a pair, front and rear")]
    WheelSpeedUnpaired(&'static str),
    #[error("needs [inputs.{0}] too: wheel speeds come for all four wheels or none")]
    WheelSpeedMissing(&'static str),
    #[error(
        "is given with the per-wheel [inputs.wheel_speed_fl] and the others: give one or the other"
    )]
    WheelSpeedTwice,
    /// The vehicle's own check, whose message names the key.
    #[error("{0}")]
    Vehicle(String),
}

/// A config with the file it came from, to name the file and line of errors found later
/// (when the pipeline is built against the DBC).
#[derive(Debug, Clone)]
pub struct ConfigFile {
    pub config: Config,
    pub path: PathBuf,
    text: String,
}

impl ConfigFile {
    /// Reads and parses a config file; errors name the file and the line.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        let config = Config::parse(&text).map_err(|error| ConfigError::Invalid {
            path: path.to_path_buf(),
            error,
        })?;
        Ok(ConfigFile {
            config,
            path: path.to_path_buf(),
            text,
        })
    }

    /// `FILE:LINE` of a key (see [`line_of`]), or `FILE` when the key is not written.
    pub fn at(&self, key: &str) -> String {
        let line = LineSuffix(line_of(&self.text, key));
        format!("{}{line}", self.path.display())
    }
}

impl Config {
    /// Reads and parses a config file; errors name the file and the line.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        ConfigFile::load(path).map(|f| f.config)
    }

    /// Parses and validates; the error names the key and its line.
    pub fn parse(text: &str) -> Result<Self, ConfigParseError> {
        let config: Config = toml::from_str(text).map_err(|e| ConfigParseError::Toml {
            line: e.span().map(|s| line_at(text, s.start)),
            message: e.to_string().trim().to_string(),
        })?;
        config
            .validate()
            .map_err(|(key, problem)| ConfigParseError::Value {
                line: line_of(text, &key),
                key,
                problem,
            })?;
        Ok(config)
    }

    /// The first meaningless value: its key and what is wrong with it.
    fn validate(&self) -> Result<(), (String, ValueProblem)> {
        if let Err(e) = self.vehicle.validate() {
            // The vehicle names its key as `vehicle.KEY must …`.
            let message = e.to_string();
            let key = message
                .split_whitespace()
                .next()
                .filter(|k| k.starts_with("vehicle."))
                .unwrap_or("vehicle")
                .to_string();
            return Err((key, ValueProblem::Vehicle(message)));
        }
        validate_tire(&self.tire_params())
            .map_err(|(key, problem)| (format!("tire.{key}"), problem))?;
        let rate = self.estimator.rate_hz;
        if !(rate.is_finite() && (1.0..=1000.0).contains(&rate)) {
            return Err((
                "estimator.rate_hz".into(),
                ValueProblem::OutOfRange {
                    lo: 1.0,
                    hi: 1000.0,
                    got: rate,
                },
            ));
        }
        let distance = self.estimator.road_change_distance;
        let (lo, hi) = EstimatorConfig::ROAD_CHANGE_DISTANCE;
        if !(distance.is_finite() && (lo..=hi).contains(&distance)) {
            return Err((
                "estimator.road_change_distance".into(),
                ValueProblem::OutOfRange {
                    lo,
                    hi,
                    got: distance,
                },
            ));
        }
        let period = self.output.period_ms;
        if !(10..=10_000).contains(&period) {
            return Err((
                "output.period_ms".into(),
                ValueProblem::OutOfRange {
                    lo: 10.0,
                    hi: 10_000.0,
                    got: period as f64,
                },
            ));
        }
        for (i, c) in self.checks.iter().enumerate() {
            if c.checksum.is_none() && c.counter.is_none() {
                return Err((
                    format!("checks[{i}]"),
                    ValueProblem::NothingChecked(c.message.clone()),
                ));
            }
            if let Some(ids) = &c.data_ids {
                if c.algorithm != ChecksumAlgorithm::VolkswagenMqb {
                    return Err((format!("checks[{i}].data_ids"), ValueProblem::DataIdsUnused));
                }
                if ids.len() != 16 {
                    return Err((
                        format!("checks[{i}].data_ids"),
                        ValueProblem::DataIdCount(ids.len()),
                    ));
                }
            }
            for (key, value) in [
                ("max_bad", u64::from(c.max_bad)),
                ("recover_good", u64::from(c.recover_good)),
                ("counter_max_step", c.counter_max_step),
            ] {
                if value == 0 {
                    return Err((format!("checks[{i}].{key}"), ValueProblem::NotPositive(0.0)));
                }
            }
        }
        if let Some(u) = &self.uplink {
            u.validate()?;
        }
        match (
            &self.inputs.wheel_speed_front,
            &self.inputs.wheel_speed_rear,
        ) {
            (Some(_), None) => {
                return Err((
                    "inputs.wheel_speed_front".into(),
                    ValueProblem::WheelSpeedUnpaired("wheel_speed_rear"),
                ));
            }
            (None, Some(_)) => {
                return Err((
                    "inputs.wheel_speed_rear".into(),
                    ValueProblem::WheelSpeedUnpaired("wheel_speed_front"),
                ));
            }
            _ => {}
        }
        let wheels = self.inputs.wheels();
        if let Some(given) = wheels.iter().position(|w| w.is_some()) {
            if let Some(missing) = wheels.iter().position(|w| w.is_none()) {
                return Err((
                    format!("inputs.{}", Inputs::WHEELS[given]),
                    ValueProblem::WheelSpeedMissing(Inputs::WHEELS[missing]),
                ));
            }
            if self.inputs.wheel_speed_front.is_some() {
                return Err((
                    "inputs.wheel_speed_front".into(),
                    ValueProblem::WheelSpeedTwice,
                ));
            }
        }
        for (name, input) in self.inputs.iter() {
            let key = |field: &str| format!("inputs.{name}.{field}");
            if input.signals.is_empty() {
                return Err((key("signals"), ValueProblem::NoSignals));
            }
            if input.sign != 1.0 && input.sign != -1.0 {
                return Err((key("sign"), ValueProblem::Sign(input.sign)));
            }
            if !(input.scale.is_finite() && input.scale != 0.0) {
                return Err((key("scale"), ValueProblem::Scale(input.scale)));
            }
            if input.timeout_ms == 0 {
                return Err((key("timeout_ms"), ValueProblem::NotPositive(0.0)));
            }
            match (&input.qualifier, input.qualifier_valid) {
                (Some(_), None) => {
                    return Err((key("qualifier"), ValueProblem::QualifierValueMissing));
                }
                (None, Some(_)) => {
                    return Err((key("qualifier_valid"), ValueProblem::QualifierMissing));
                }
                _ => {}
            }
        }
        Ok(())
    }

    /// The input DBC's path, relative to the config file's folder when relative.
    pub fn dbc_path(&self, config_path: &Path) -> Option<std::path::PathBuf> {
        Some(relative_to(config_path, &self.can.as_ref()?.dbc))
    }

    /// The output DBC's path, if it has its own.
    pub fn output_dbc_path(&self, config_path: &Path) -> Option<std::path::PathBuf> {
        Some(relative_to(config_path, self.output.dbc.as_ref()?))
    }

    pub fn estimator_params(&self) -> EstimatorParams {
        let mut params = EstimatorParams::new(self.vehicle.clone(), self.tire_params());
        params.friction.road_change_distance = self.estimator.road_change_distance;
        params
    }

    /// The tire the estimator uses: the `[tire]` table's, or without one the generic tire at
    /// the vehicle's nominal wheel load.
    pub fn tire_params(&self) -> TireParams {
        self.tire
            .clone()
            .unwrap_or_else(|| TireParams::generic(self.vehicle.nominal_wheel_load()))
    }
}

fn relative_to(config_path: &Path, path: &Path) -> std::path::PathBuf {
    if path.is_absolute() {
        path.to_path_buf()
    } else {
        config_path.parent().unwrap_or(Path::new(".")).join(path)
    }
}

impl Inputs {
    /// The configured inputs with their config names.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &InputSignal)> {
        [
            ("speed", &self.speed),
            ("steering_wheel_angle", &self.steering_wheel_angle),
            ("yaw_rate", &self.yaw_rate),
            ("lateral_acceleration", &self.lateral_acceleration),
            ("longitudinal_acceleration", &self.longitudinal_acceleration),
            ("wheel_speed_fl", &self.wheel_speed_fl),
            ("wheel_speed_fr", &self.wheel_speed_fr),
            ("wheel_speed_rl", &self.wheel_speed_rl),
            ("wheel_speed_rr", &self.wheel_speed_rr),
            ("wheel_speed_front", &self.wheel_speed_front),
            ("wheel_speed_rear", &self.wheel_speed_rear),
        ]
        .into_iter()
        .filter_map(|(n, s)| s.as_ref().map(|s| (n, s)))
    }
}

/// The line (from 1) where `key` is written in config `text`: a dotted path such as
/// `inputs.speed.message` or `checks[1].max_bad`. A key left out gives the line of the nearest
/// table above it that is written; None if not even that is (or the text does not parse).
pub fn line_of(text: &str, key: &str) -> Option<usize> {
    let document = toml::de::DeTable::parse(text).ok()?;
    let mut table = document.get_ref();
    let mut found = None;
    for part in key.split('.') {
        let (name, index) = match part.split_once('[') {
            Some((name, rest)) => (name, rest.strip_suffix(']')?.parse::<usize>().ok()),
            None => (part, None),
        };
        let Some((k, mut value)) = table.iter().find(|(k, _)| k.get_ref() == name) else {
            break;
        };
        found = Some(k.span());
        if let Some(i) = index {
            let Some(item) = value.get_ref().as_array().and_then(|a| a.get(i)) else {
                break;
            };
            found = Some(item.span());
            value = item;
        }
        match value.get_ref().as_table() {
            Some(t) => table = t,
            None => break,
        }
    }
    found.map(|span| line_at(text, span.start))
}

/// The line (from 1) of byte `offset`.
fn line_at(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

/// The tire coefficients that divide, or set a scale, must be finite and non-zero.
fn validate_tire(t: &TireParams) -> Result<(), (&'static str, ValueProblem)> {
    let all = [
        ("fz0", t.fz0),
        ("p_cy1", t.p_cy1),
        ("p_dy1", t.p_dy1),
        ("p_dy2", t.p_dy2),
        ("p_dy3", t.p_dy3),
        ("p_ey1", t.p_ey1),
        ("p_ey2", t.p_ey2),
        ("p_ey3", t.p_ey3),
        ("p_ey4", t.p_ey4),
        ("p_ky1", t.p_ky1),
        ("p_ky2", t.p_ky2),
        ("p_ky3", t.p_ky3),
        ("p_hy1", t.p_hy1),
        ("p_hy2", t.p_hy2),
        ("p_hy3", t.p_hy3),
        ("p_vy1", t.p_vy1),
        ("p_vy2", t.p_vy2),
        ("p_vy3", t.p_vy3),
        ("p_vy4", t.p_vy4),
        ("lambda_cy", t.lambda_cy),
        ("lambda_ey", t.lambda_ey),
        ("lambda_fz0", t.lambda_fz0),
        ("lambda_ky", t.lambda_ky),
        ("lambda_hy", t.lambda_hy),
        ("lambda_vy", t.lambda_vy),
        ("lambda_gamma_y", t.lambda_gamma_y),
        ("zeta_0", t.zeta_0),
        ("zeta_1", t.zeta_1),
        ("zeta_2", t.zeta_2),
        ("zeta_3", t.zeta_3),
        ("zeta_4", t.zeta_4),
        ("inclination", t.inclination),
        ("p_cx1", t.p_cx1),
        ("p_dx1", t.p_dx1),
        ("p_dx2", t.p_dx2),
        ("p_ex1", t.p_ex1),
        ("p_ex2", t.p_ex2),
        ("p_ex3", t.p_ex3),
        ("r_bx1", t.r_bx1),
        ("r_bx2", t.r_bx2),
        ("r_cx1", t.r_cx1),
        ("r_ex1", t.r_ex1),
        ("r_ex2", t.r_ex2),
        ("r_hx1", t.r_hx1),
        ("p_kx1", t.p_kx1),
        ("p_kx2", t.p_kx2),
        ("p_kx3", t.p_kx3),
        ("r_by1", t.r_by1),
        ("r_by2", t.r_by2),
        ("r_by3", t.r_by3),
        ("r_cy1", t.r_cy1),
        ("r_ey1", t.r_ey1),
        ("r_ey2", t.r_ey2),
        ("r_hy1", t.r_hy1),
        ("r_hy2", t.r_hy2),
    ];
    if let Some(&(key, value)) = all.iter().find(|(_, v)| !v.is_finite()) {
        return Err((key, ValueProblem::NotFinite(value)));
    }
    let non_zero = [
        ("fz0", t.fz0),
        ("p_cy1", t.p_cy1),
        ("p_dy1", t.p_dy1),
        ("p_ky1", t.p_ky1),
        ("p_ky2", t.p_ky2),
        ("lambda_cy", t.lambda_cy),
        ("lambda_fz0", t.lambda_fz0),
        ("lambda_ky", t.lambda_ky),
        ("zeta_2", t.zeta_2),
        ("zeta_3", t.zeta_3),
    ];
    if let Some(&(key, _)) = non_zero.iter().find(|(_, v)| *v == 0.0) {
        return Err((key, ValueProblem::Zero));
    }
    // The nominal load.
    if t.fz0 < 0.0 {
        return Err(("fz0", ValueProblem::NotPositive(t.fz0)));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_paper_car_on_the_generic_tire() {
        let c = Config::parse("").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.vehicle.mass, 1231.0);
        let tire = c.tire_params();
        assert_eq!(tire, TireParams::generic(1231.0 * 9.81 / 4.0));
        // An empty [tire] table is Table 4's tire.
        let table4 = Config::parse("[tire]\n").unwrap().tire_params();
        assert_eq!(table4, TireParams::default());
        assert_eq!(table4.lambda_cy, 2.0);
    }

    #[test]
    fn every_tire_key_must_be_finite() {
        // Every key the [tire] table takes, from the struct itself, so that a parameter added
        // later cannot be left out of the check (eleven were: p_Kx, r_By, r_Cy, r_Ey, r_Hy).
        let keys = toml::Table::try_from(TireParams::default()).unwrap();
        assert!(keys.len() > 50, "{} keys", keys.len());
        for key in keys.keys() {
            let err = Config::parse(&format!("[tire]\n{key} = nan\n"))
                .expect_err(&format!("tire.{key} = nan is accepted"));
            assert!(err.to_string().contains(key.as_str()), "{key}: {err}");
        }
    }

    #[test]
    fn keys_left_out_keep_defaults() {
        let c = Config::parse("[vehicle]\nmass = 1500\n[tire]\np_cy1 = 1.3\n").unwrap();
        assert_eq!(c.vehicle.mass, 1500.0);
        assert_eq!(c.vehicle.lf, 1.04);
        assert_eq!(c.tire_params().p_cy1, 1.3);
        assert_eq!(c.tire_params().p_dy1, -0.9);
    }

    fn error(text: &str) -> String {
        Config::parse(text).unwrap_err().to_string()
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let e = error("[vehicle]\nmass = 1500\nmas = 3\n");
        assert!(e.contains("mas") && e.contains("line 3"), "{e}");
        let e = error("[tyre]\n");
        assert!(e.contains("tyre"), "{e}");
    }

    /// Wheel speeds come all four or none, or as the two axle means, not both ways; the
    /// error names the key and its line.
    #[test]
    fn wheel_speeds_come_all_four_or_per_axle() {
        let wheel = |name: &str, signal: &str| {
            format!("[inputs.{name}]\nmessage = \"WHEEL_SPEEDS\"\nsignals = [\"{signal}\"]\n")
        };
        let three = [
            wheel("wheel_speed_fl", "WHEEL_SPEED_FL"),
            wheel("wheel_speed_fr", "WHEEL_SPEED_FR"),
            wheel("wheel_speed_rr", "WHEEL_SPEED_RR"),
        ]
        .concat();
        let e = error(&three);
        assert!(
            e.contains("inputs.wheel_speed_fl")
                && e.contains("line 1")
                && e.contains("needs [inputs.wheel_speed_rl] too"),
            "{e}"
        );
        let four = three + &wheel("wheel_speed_rl", "WHEEL_SPEED_RL");
        let c = Config::parse(&four).unwrap();
        assert!(c.inputs.wheels().iter().all(|w| w.is_some()));
        let both = four
            + &wheel("wheel_speed_front", "WHEEL_SPEED_FL")
            + &wheel("wheel_speed_rear", "WHEEL_SPEED_RL");
        let e = error(&both);
        assert!(
            e.contains("inputs.wheel_speed_front") && e.contains("give one or the other"),
            "{e}"
        );
    }

    #[test]
    fn the_uplink_is_off_by_default_and_its_table_is_checked() {
        assert_eq!(Config::parse("").unwrap().uplink, None);
        let u = Config::parse("[uplink]\nbroker_host = \"b\"\nvehicle_id = \"car-1\"\n")
            .unwrap()
            .uplink
            .unwrap();
        assert_eq!(
            (u.broker_port, u.max_rate_hz, u.heartbeat_s),
            (1883, 1.0, 30.0)
        );
        assert_eq!(
            u.queue_dir(Path::new("/etc/frictiond/frictiond.toml"))
                .file_name(),
            Some(std::ffi::OsStr::new("uplink"))
        );
        let e = error("[uplink]\nbroker_host = \"b\"\nvehicle_id = \"c\"\nbroker = 1\n");
        assert!(e.contains("broker") && e.contains("line 4"), "{e}");
        let e = error("[uplink]\nbroker_host = \"b\"\nvehicle_id = \"a/b\"\n");
        assert_eq!(
            e,
            "line 3: uplink.vehicle_id must be a non-empty MQTT topic level (no '/', '+' or '#')"
        );
        let e = error("[uplink]\nbroker_host = \"b\"\nvehicle_id = \"c\"\nmax_rate_hz = 0\n");
        assert!(e.contains("uplink.max_rate_hz must be positive"), "{e}");
        let e =
            error("[uplink]\nbroker_host = \"b\"\nvehicle_id = \"c\"\nclient_key_file = \"k\"\n");
        assert!(e.contains("client_key_file go together"), "{e}");
    }

    #[test]
    fn meaningless_values_are_named() {
        let e = error("[vehicle]\nmass = 0\n");
        assert!(e.contains("vehicle.mass"), "{e}");
        let e = error("[tire]\nfz0 = 0\n");
        assert!(e.contains("tire.fz0"), "{e}");
        let e = error("[vehicle]\nlf = nan\n");
        assert!(e.contains("vehicle.lf"), "{e}");
    }

    #[test]
    fn meaningless_values_name_their_line() {
        let e = error("# a car\n[vehicle]\nlf = 1.0\nmass = 0\n");
        assert_eq!(e, "line 4: vehicle.mass must be a positive number, got 0");
        let e = error("[estimator]\nmethod = \"mhe\"\n\nrate_hz = 0\n");
        assert_eq!(e, "line 4: estimator.rate_hz must be 1 to 1000, got 0");
        let e = error("[tire]\np_cy1 = 1.3\nlambda_ky = 0\n");
        assert_eq!(
            e,
            "line 3: tire.lambda_ky must not be zero: the model divides by it"
        );
        let input = "[inputs.speed]\nmessage = \"M\"\nsignals = [\"S\"]\nunit = \"m/s\"\n";
        let e = error(&format!("{input}sign = 2\n"));
        assert_eq!(e, "line 5: inputs.speed.sign must be 1 or -1, got 2");
        let check = "[[checks]]\nmessage = \"M\"\ncounter = \"C\"\n";
        let e = error(&format!("{check}{check}max_bad = 0\n"));
        assert_eq!(e, "line 7: checks[1].max_bad must be positive, got 0");
        let e = error(&format!("{check}[[checks]]\nmessage = \"N\"\n"));
        assert!(
            e.starts_with("line 4: checks[1] must name a checksum"),
            "{e}"
        );
    }

    #[test]
    fn the_road_change_distance_reaches_the_estimator() {
        let default = Config::parse("").unwrap();
        assert_eq!(default.estimator.road_change_distance, 500.0);
        assert_eq!(
            default.estimator_params().friction,
            FrictionTuning::default()
        );
        let c = Config::parse("[estimator]\nroad_change_distance = 2000\n").unwrap();
        let params = c.estimator_params();
        assert_eq!(params.friction.road_change_distance, 2000.0);
        // Nothing else moves with it.
        let mut expected = default.estimator_params();
        expected.friction.road_change_distance = 2000.0;
        assert_eq!(params, expected);
        let edges = "[estimator]\nroad_change_distance = 10\n";
        assert_eq!(
            Config::parse(edges).unwrap().estimator.road_change_distance,
            10.0
        );
        let edges = "[estimator]\nroad_change_distance = 1e6\n";
        assert_eq!(
            Config::parse(edges).unwrap().estimator.road_change_distance,
            1e6
        );
    }

    #[test]
    fn a_meaningless_road_change_distance_is_named_with_its_line() {
        for (value, got) in [
            ("0", "0"),
            ("9.5", "9.5"),
            ("-500", "-500"),
            ("1.5e6", "1500000"),
            ("inf", "inf"),
            ("nan", "NaN"),
        ] {
            let e = error(&format!(
                "[estimator]\nrate_hz = 50\nroad_change_distance = {value}\n"
            ));
            assert_eq!(
                e,
                format!("line 3: estimator.road_change_distance must be 10 to 1000000, got {got}")
            );
        }
        let e = error("[estimator]\nroad_change_distance = \"far\"\n");
        assert!(
            e.contains("road_change_distance") && e.contains("line 2"),
            "{e}"
        );
    }

    #[test]
    fn qualifiers_and_data_ids_are_checked() {
        let input = "[inputs.speed]\nmessage = \"M\"\nsignals = [\"S\"]\n";
        let e = error(&format!("{input}qualifier = \"Q\"\n"));
        assert_eq!(
            e,
            "line 4: inputs.speed.qualifier is needed with qualifier: the qualifier's raw value \
             that means valid"
        );
        let e = error(&format!("{input}qualifier_valid = 0\n"));
        assert_eq!(
            e,
            "line 4: inputs.speed.qualifier_valid is given without a qualifier signal"
        );
        let check = "[[checks]]\nmessage = \"M\"\nchecksum = \"C\"\ncounter = \"N\"\n";
        let e = error(&format!(
            "{check}algorithm = \"volkswagen-mqb\"\ndata_ids = [1, 2]\n"
        ));
        assert_eq!(
            e,
            "line 6: checks[0].data_ids must have 16 bytes, one per counter value, got 2"
        );
        let e = error(&format!("{check}data_ids = [{}]\n", ["0"; 16].join(", ")));
        assert_eq!(
            e,
            "line 5: checks[0].data_ids is only used by algorithm \"volkswagen-mqb\""
        );
        let c = Config::parse(&format!(
            "{check}algorithm = \"hyundai-bit-count\"\nchecksum = [\"H\", \"L\"]\n"
        ));
        assert!(c.is_err(), "checksum given twice is a TOML error");
        let parts = "[[checks]]\nmessage = \"M\"\nchecksum = [\"H\", \"L\"]\n";
        let c = Config::parse(parts).unwrap();
        assert_eq!(c.checks[0].checksum.as_ref().unwrap().to_string(), "H:L");
    }

    #[test]
    fn line_of_falls_back_to_the_table() {
        let text = "[output]\nmessage = \"X\"\n\n[inputs.yaw_rate]\nmessage = \"Y\"\n";
        assert_eq!(line_of(text, "output.message"), Some(2));
        assert_eq!(line_of(text, "output.id"), Some(1));
        assert_eq!(line_of(text, "inputs.yaw_rate.message"), Some(5));
        assert_eq!(line_of(text, "inputs.speed"), Some(4), "the [inputs] table");
        assert_eq!(line_of(text, "vehicle.mass"), None);
    }

    #[test]
    fn toml_errors_carry_their_line() {
        let e = Config::parse("[vehicle]\nmass = 1500\nmas = 3\n").unwrap_err();
        assert_eq!(e.line(), Some(3));
    }

    #[test]
    fn wrong_type_is_an_error() {
        let e = error("[vehicle]\nmass = \"heavy\"\n");
        assert!(e.contains("mass"), "{e}");
    }
}
