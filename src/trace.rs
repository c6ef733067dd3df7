//! The CSV formats: sensor samples (what `simulate` writes and `estimate` reads) and estimates
//! (what `estimate` and `replay` write). Signs ISO 8855, units SI, `steer` is the road-wheel
//! angle in rad.

use std::io::{Read, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::estimator::{Axles, Estimate, Measurement, Sides, WheelSpeeds};

/// One sensor sample, with the simulator's truth where it is known.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SensorSample {
    pub t: f64,
    pub speed: f64,
    pub steer: f64,
    pub yaw_rate: f64,
    pub ay: f64,
    pub ax: f64,
    #[serde(default)]
    pub mu_true: Option<f64>,
    #[serde(default)]
    pub fy_front_true: Option<f64>,
    #[serde(default)]
    pub fy_rear_true: Option<f64>,
    #[serde(default)]
    pub vy_true: Option<f64>,
    /// Wheel circumferential speeds `ω R` (m/s at the rolling radius), front left, front
    /// right, rear left, rear right: optional, so that CSVs without them still read. The
    /// estimator takes them only when all four are there.
    #[serde(default)]
    pub wheel_fl: Option<f64>,
    #[serde(default)]
    pub wheel_fr: Option<f64>,
    #[serde(default)]
    pub wheel_rl: Option<f64>,
    #[serde(default)]
    pub wheel_rr: Option<f64>,
}

impl SensorSample {
    pub fn measurement(&self) -> Measurement {
        Measurement {
            t: self.t,
            speed: self.speed,
            steer: self.steer,
            yaw_rate: self.yaw_rate,
            ay: self.ay,
            ax: self.ax,
            wheel_speeds: self.wheel_speeds(),
        }
    }

    /// The four wheel speeds, when the sample has all four.
    pub fn wheel_speeds(&self) -> Option<WheelSpeeds> {
        Some(WheelSpeeds::Wheels(Axles {
            front: Sides::new(self.wheel_fl?, self.wheel_fr?),
            rear: Sides::new(self.wheel_rl?, self.wheel_rr?),
        }))
    }

    /// The same sample without its wheel speeds: the estimator's lateral path alone.
    pub fn without_wheel_speeds(&self) -> SensorSample {
        SensorSample {
            wheel_fl: None,
            wheel_fr: None,
            wheel_rl: None,
            wheel_rr: None,
            ..*self
        }
    }
}

/// One row of estimator output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EstimateRow {
    pub t: f64,
    pub mu: f64,
    /// 5 % lower and upper bounds of μ.
    pub mu_lower: f64,
    pub mu_upper: f64,
    pub mu_front: f64,
    pub mu_rear: f64,
    /// 1 or 0, so that spreadsheets and cantools-style tools read it as a number.
    pub valid: u8,
    pub confidence: f64,
    pub fy_front: f64,
    pub fy_rear: f64,
}

impl From<&Estimate> for EstimateRow {
    fn from(e: &Estimate) -> Self {
        EstimateRow {
            t: e.t,
            mu: e.mu,
            mu_lower: e.mu_lower,
            mu_upper: e.mu_upper,
            mu_front: e.mu_front,
            mu_rear: e.mu_rear,
            valid: e.valid as u8,
            confidence: e.confidence,
            fy_front: e.fy_front,
            fy_rear: e.fy_rear,
        }
    }
}

/// A CSV problem, with the file and the line.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// The I/O error is the source, so that `{:#}` prints `FILE: why` once.
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {message}")]
    Parse {
        path: String,
        line: u64,
        message: String,
    },
    #[error("{path}: no samples (the file is empty or has only a header)")]
    NoSamples { path: String },
}

/// Reads sensor samples. Truth columns are optional; extra columns are ignored.
pub fn read_samples(path: &Path, input: impl Read) -> Result<Vec<SensorSample>, TraceError> {
    let lines = read_samples_with_lines(path, input)?;
    Ok(lines.into_iter().map(|(_, s)| s).collect())
}

/// [`read_samples`], each sample with the line of the file it is on (blank lines are
/// skipped, so the line is not the sample's index plus one).
pub fn read_samples_with_lines(
    path: &Path,
    input: impl Read,
) -> Result<Vec<(u64, SensorSample)>, TraceError> {
    let name = path.display().to_string();
    let parse_error = |e: csv::Error, line: u64| {
        let line = e.position().map_or(line, |p| p.line());
        let message = match e.kind() {
            csv::ErrorKind::Deserialize { err, .. } => err.to_string(),
            _ => e.to_string(),
        };
        TraceError::Parse {
            path: name.clone(),
            line,
            message,
        }
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(input);
    let headers = reader.headers().map_err(|e| parse_error(e, 1))?.clone();
    let mut record = csv::StringRecord::new();
    let mut out = Vec::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(parse_error(e, 0)),
        }
        let line = record.position().map_or(0, |p| p.line());
        let sample = record
            .deserialize::<SensorSample>(Some(&headers))
            .map_err(|e| parse_error(e, line))?;
        // The other columns may be missing (NaN: the estimator holds); a row without a time
        // cannot be placed at all.
        if !sample.t.is_finite() {
            return Err(TraceError::Parse {
                path: name,
                line,
                message: format!("t = {}: the time must be a finite number", sample.t),
            });
        }
        out.push((line, sample));
    }
    if out.is_empty() {
        return Err(TraceError::NoSamples { path: name });
    }
    Ok(out)
}

/// Writes rows of any serialisable type as CSV with a header.
pub fn write_rows<T: Serialize>(
    path: &Path,
    output: impl Write,
    rows: impl IntoIterator<Item = T>,
) -> Result<(), TraceError> {
    // An I/O error stays one (a closed pipe must be seen as one).
    let io = |e: csv::Error| {
        let message = e.to_string();
        TraceError::Io {
            path: path.display().to_string(),
            source: match e.into_kind() {
                csv::ErrorKind::Io(source) => source,
                _ => std::io::Error::other(message),
            },
        }
    };
    let mut w = csv::Writer::from_writer(output);
    for row in rows {
        w.serialize(row).map_err(io)?;
    }
    w.flush().map_err(|source| TraceError::Io {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_without_truth_and_ignores_extra_columns() {
        let text = "t,speed,steer,yaw_rate,ay,ax,extra\n0.0,10,0.01,0.1,1.0,0.0,foo\n";
        let s = read_samples(Path::new("x.csv"), text.as_bytes()).unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].mu_true, None);
        assert_eq!(s[0].ay, 1.0);
        assert_eq!(s[0].measurement().wheel_speeds, None);
    }

    #[test]
    fn wheel_speeds_are_read_wheel_by_wheel() {
        let text = "t,speed,steer,yaw_rate,ay,ax,wheel_fl,wheel_fr,wheel_rl,wheel_rr\n\
                    0.0,10,0,0,0,0,9.8,10.0,10.2,10.4\n\
                    0.01,10,0,0,0,0,,,,\n";
        let s = read_samples(Path::new("w.csv"), text.as_bytes()).unwrap();
        let w = s[0].measurement().wheel_speeds.unwrap();
        assert_eq!(
            w,
            WheelSpeeds::Wheels(Axles::new(Sides::new(9.8, 10.0), Sides::new(10.2, 10.4))),
            "in the columns' order: front left, front right, rear left, rear right"
        );
        assert_eq!(s[1].measurement().wheel_speeds, None);
        assert_eq!(s[0].without_wheel_speeds().measurement().wheel_speeds, None);
    }

    #[test]
    fn bad_value_names_file_and_line() {
        let text = "t,speed,steer,yaw_rate,ay,ax\n0.0,10,0.01,0.1,1.0,0.0\n0.01,ten,0,0,0,0\n";
        let e = read_samples(Path::new("drive.csv"), text.as_bytes()).unwrap_err();
        let msg = e.to_string();
        assert!(msg.starts_with("drive.csv:3:"), "{msg}");
    }

    #[test]
    fn missing_column_is_an_error() {
        let text = "t,speed,steer,yaw_rate,ay\n0.0,10,0.01,0.1,1.0\n";
        let e = read_samples(Path::new("d.csv"), text.as_bytes()).unwrap_err();
        assert!(e.to_string().contains("ax"), "{e}");
    }
}
