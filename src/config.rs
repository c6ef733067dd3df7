//! The TOML configuration. Every table and key is optional; what is left out takes the paper's
//! value. Unknown keys, and values that make the model meaningless, are errors that name the
//! file and the key.

use std::path::Path;

use serde::Deserialize;

use crate::estimator::{EstimatorParams, TireParams, VehicleParams};

/// The whole file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub tire: TireParams,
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
}

/// Integrity of one input message, as openpilot's CAN parser checks it: a frame whose
/// checksum is wrong, or whose alive counter did not move on, is rejected; after `max_bad`
/// bad frames in a row the message is faulted (output status "fault") until `recover_good`
/// good frames in a row.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MessageCheck {
    pub message: String,
    /// The checksum signal, and how it is computed.
    pub checksum: Option<String>,
    #[serde(default)]
    pub algorithm: ChecksumAlgorithm,
    /// The alive-counter signal.
    pub counter: Option<String>,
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
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            method: crate::estimator::Method::Hierarchical,
            rate_hz: 100.0,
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
    /// The unit the DBC signal is in.
    pub unit: Unit,
    /// +1 or −1, to turn the car's convention into ISO 8855 (left turn positive).
    #[serde(default = "one")]
    pub sign: f64,
    /// A signal of the same message whose value 1 means negative (VW's sign bits).
    pub sign_signal: Option<String>,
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
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            message: "FRICTION_ESTIMATE".into(),
            dbc: None,
            id: None,
            period_ms: 100,
            data_id: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Invalid { path: String, message: String },
}

impl Config {
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse(&text).map_err(|message| ConfigError::Invalid {
            path: path.display().to_string(),
            message,
        })
    }

    /// Parses and validates; the error text carries the line and the key.
    pub fn parse(text: &str) -> Result<Self, String> {
        let config: Config = toml::from_str(text).map_err(|e| e.to_string().trim().to_string())?;
        config.vehicle.validate()?;
        validate_tire(&config.tire)?;
        let rate = config.estimator.rate_hz;
        if !(rate.is_finite() && (1.0..=1000.0).contains(&rate)) {
            return Err(format!("estimator.rate_hz must be 1 to 1000, got {rate}"));
        }
        if !(10..=10_000).contains(&config.output.period_ms) {
            return Err(format!(
                "output.period_ms must be 10 to 10000, got {}",
                config.output.period_ms
            ));
        }
        for c in &config.checks {
            if c.checksum.is_none() && c.counter.is_none() {
                return Err(format!(
                    "checks for {}: name a checksum, a counter or both",
                    c.message
                ));
            }
            if c.max_bad == 0 || c.recover_good == 0 || c.counter_max_step == 0 {
                return Err(format!(
                    "checks for {}: max_bad, recover_good and counter_max_step must be positive",
                    c.message
                ));
            }
        }
        for (name, input) in config.inputs.iter() {
            if input.signals.is_empty() {
                return Err(format!(
                    "inputs.{name}.signals must name at least one signal"
                ));
            }
            if input.sign != 1.0 && input.sign != -1.0 {
                return Err(format!(
                    "inputs.{name}.sign must be 1 or -1, got {}",
                    input.sign
                ));
            }
            if !(input.scale.is_finite() && input.scale != 0.0) {
                return Err(format!("inputs.{name}.scale must be finite and non-zero"));
            }
            if input.timeout_ms == 0 {
                return Err(format!("inputs.{name}.timeout_ms must be positive"));
            }
        }
        Ok(config)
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
        EstimatorParams::new(self.vehicle.clone(), self.tire.clone())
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
        ]
        .into_iter()
        .filter_map(|(n, s)| s.as_ref().map(|s| (n, s)))
    }
}

/// The tire coefficients that divide, or set a scale, must be finite and non-zero.
fn validate_tire(t: &TireParams) -> Result<(), String> {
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
    ];
    if let Some((key, value)) = all.iter().find(|(_, v)| !v.is_finite()) {
        return Err(format!("tire.{key} must be a finite number, got {value}"));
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
    if let Some((key, _)) = non_zero.iter().find(|(_, v)| *v == 0.0) {
        return Err(format!(
            "tire.{key} must not be zero: the model divides by it"
        ));
    }
    if t.fz0 < 0.0 {
        return Err(format!(
            "tire.fz0 is the nominal load and must be positive, got {}",
            t.fz0
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_is_the_paper() {
        let c = Config::parse("").unwrap();
        assert_eq!(c, Config::default());
        assert_eq!(c.vehicle.mass, 1231.0);
        assert_eq!(c.tire.lambda_cy, 2.0);
    }

    #[test]
    fn keys_left_out_keep_defaults() {
        let c = Config::parse("[vehicle]\nmass = 1500\n[tire]\np_cy1 = 1.3\n").unwrap();
        assert_eq!(c.vehicle.mass, 1500.0);
        assert_eq!(c.vehicle.lf, 1.04);
        assert_eq!(c.tire.p_cy1, 1.3);
        assert_eq!(c.tire.p_dy1, -0.9);
    }

    #[test]
    fn unknown_key_is_named_with_its_line() {
        let e = Config::parse("[vehicle]\nmass = 1500\nmas = 3\n").unwrap_err();
        assert!(e.contains("mas") && e.contains("line 3"), "{e}");
        let e = Config::parse("[tyre]\n").unwrap_err();
        assert!(e.contains("tyre"), "{e}");
    }

    #[test]
    fn meaningless_values_are_named() {
        let e = Config::parse("[vehicle]\nmass = 0\n").unwrap_err();
        assert!(e.contains("vehicle.mass"), "{e}");
        let e = Config::parse("[tire]\nfz0 = 0\n").unwrap_err();
        assert!(e.contains("tire.fz0"), "{e}");
        let e = Config::parse("[vehicle]\nlf = nan\n").unwrap_err();
        assert!(e.contains("vehicle.lf"), "{e}");
    }

    #[test]
    fn wrong_type_is_an_error() {
        let e = Config::parse("[vehicle]\nmass = \"heavy\"\n").unwrap_err();
        assert!(e.contains("mass"), "{e}");
    }
}
