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
        Ok(config)
    }

    pub fn estimator_params(&self) -> EstimatorParams {
        EstimatorParams::new(self.vehicle.clone(), self.tire.clone())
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
