//! What calibration learnt, kept across restarts: `calibration.toml` in the daemon's state
//! directory (systemd's `StateDirectory=`, given as `$STATE_DIRECTORY`).
//!
//! The file is versioned and says which car it was learnt for (the `[vehicle]` keys the
//! learning depends on), so a file from another car, from an older frictiond or from before
//! the config changed is not applied: it is ignored with a warning, and learning starts again
//! from the config. It is written atomically (a temporary file in the same directory, synced,
//! then renamed over the old one, and the directory synced), so a crash or power cut leaves
//! the old file or the new one, never half of one.

use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::estimator::VehicleParams;
use crate::estimator::calibration::Calibration;

/// The file's name in the state directory.
pub const FILE_NAME: &str = "calibration.toml";

/// The format's version; a file of another version is not read.
pub const VERSION: u32 = 1;

/// The `[vehicle]` keys the learning depends on: what makes a file belong to this car.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearntFor {
    pub mass: f64,
    pub yaw_inertia: f64,
    pub lf: f64,
    pub lr: f64,
    pub steering_ratio: f64,
}

impl LearntFor {
    pub fn of(v: &VehicleParams) -> Self {
        LearntFor {
            mass: v.mass,
            yaw_inertia: v.yaw_inertia,
            lf: v.lf,
            lr: v.lr,
            steering_ratio: v.steering_ratio,
        }
    }
}

/// The learnt values with their standard deviations, as keys of `[vehicle]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LearntKeys {
    pub steering_ratio: f64,
    pub tire_stiffness_front: f64,
    pub tire_stiffness_rear: f64,
    pub steering_ratio_sigma: f64,
    pub tire_stiffness_front_sigma: f64,
    pub tire_stiffness_rear_sigma: f64,
    pub samples: u64,
}

impl From<&Calibration> for LearntKeys {
    fn from(c: &Calibration) -> Self {
        LearntKeys {
            steering_ratio: c.steering_ratio,
            tire_stiffness_front: c.stiffness.front,
            tire_stiffness_rear: c.stiffness.rear,
            steering_ratio_sigma: c.steering_ratio_sigma,
            tire_stiffness_front_sigma: c.stiffness_sigma.front,
            tire_stiffness_rear_sigma: c.stiffness_sigma.rear,
            samples: c.samples,
        }
    }
}

impl LearntKeys {
    /// The vehicle with the learnt values in place of the configured ones.
    pub fn apply(&self, v: &mut VehicleParams) {
        v.steering_ratio = self.steering_ratio;
        v.tire_stiffness_front = Some(self.tire_stiffness_front);
        v.tire_stiffness_rear = Some(self.tire_stiffness_rear);
    }
}

/// The whole file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoredCalibration {
    pub version: u32,
    pub learnt_for: LearntFor,
    pub vehicle: LearntKeys,
}

/// Why a stored file is not used.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("{path}: cannot read: {source}")]
    Read { path: PathBuf, source: io::Error },
    #[error("{path}: not a calibration file, ignored: {message}")]
    Corrupt { path: PathBuf, message: String },
    #[error("{path}: version {found}, this frictiond reads version {VERSION}: ignored")]
    Version { path: PathBuf, found: u32 },
    #[error(
        "{path}: learnt for another [vehicle] (mass, yaw_inertia, lf, lr or steering_ratio \
         differ from the config): ignored"
    )]
    Foreign { path: PathBuf },
}

/// Reads the calibration for `vehicle` from `dir`: `Ok(None)` when there is none yet.
pub fn load(dir: &Path, vehicle: &VehicleParams) -> Result<Option<StoredCalibration>, StoreError> {
    let path = dir.join(FILE_NAME);
    let text = match fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
        Err(source) => return Err(StoreError::Read { path, source }),
    };
    // The version first, so that a newer layout says so rather than failing to parse.
    #[derive(Deserialize)]
    struct Versioned {
        version: u32,
    }
    let version = toml::from_str::<toml::Table>(&text)
        .ok()
        .and_then(|t| t.try_into::<Versioned>().ok());
    match version {
        Some(Versioned { version }) if version != VERSION => {
            return Err(StoreError::Version {
                path,
                found: version,
            });
        }
        _ => {}
    }
    let stored: StoredCalibration = toml::from_str(&text).map_err(|e| StoreError::Corrupt {
        path: path.clone(),
        message: e.message().to_string(),
    })?;
    if stored.learnt_for != LearntFor::of(vehicle) {
        return Err(StoreError::Foreign { path });
    }
    let k = &stored.vehicle;
    let sane = [
        k.steering_ratio,
        k.tire_stiffness_front,
        k.tire_stiffness_rear,
    ]
    .iter()
    .all(|v| v.is_finite() && *v > 0.0);
    if !sane {
        return Err(StoreError::Corrupt {
            path,
            message: "a learnt value is not a positive number".into(),
        });
    }
    Ok(Some(stored))
}

/// Writes `stored` into `dir` atomically (see the module doc).
pub fn save(dir: &Path, stored: &StoredCalibration) -> io::Result<()> {
    let text = toml::to_string(stored).map_err(io::Error::other)?;
    let path = dir.join(FILE_NAME);
    let temporary = dir.join(format!(".{FILE_NAME}.tmp"));
    {
        let mut f = File::create(&temporary)?;
        f.write_all(b"# Written by frictiond: what calibration learnt. Delete to start again.\n")?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
    }
    fs::rename(&temporary, &path)?;
    File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::Axles;

    fn stored(vehicle: &VehicleParams) -> StoredCalibration {
        let c = Calibration {
            stiffness: Axles {
                front: 80_000.0,
                rear: 60_000.0,
            },
            stiffness_sigma: Axles::both(500.0),
            steering_ratio: 15.2,
            steering_ratio_sigma: 0.05,
            samples: 9000,
        };
        StoredCalibration {
            version: VERSION,
            learnt_for: LearntFor::of(vehicle),
            vehicle: LearntKeys::from(&c),
        }
    }

    #[test]
    fn saved_is_loaded_and_nothing_is_none() {
        let dir = tempfile::tempdir().unwrap();
        let v = VehicleParams::default();
        assert!(load(dir.path(), &v).unwrap().is_none());
        let s = stored(&v);
        save(dir.path(), &s).unwrap();
        assert_eq!(load(dir.path(), &v).unwrap(), Some(s));
        // Saved again over itself; no temporary file left behind.
        save(dir.path(), &s).unwrap();
        let names: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, [FILE_NAME]);
    }

    #[test]
    fn foreign_corrupt_and_newer_files_are_refused_with_the_reason() {
        let dir = tempfile::tempdir().unwrap();
        let v = VehicleParams::default();
        save(dir.path(), &stored(&v)).unwrap();
        let other = VehicleParams {
            mass: 1500.0,
            ..VehicleParams::default()
        };
        let e = load(dir.path(), &other).unwrap_err();
        assert!(matches!(e, StoreError::Foreign { .. }), "{e}");

        let path = dir.path().join(FILE_NAME);
        fs::write(&path, "version = 1\n[vehicle\n").unwrap();
        let e = load(dir.path(), &v).unwrap_err();
        assert!(matches!(e, StoreError::Corrupt { .. }), "{e}");
        assert!(e.to_string().contains(FILE_NAME), "{e}");

        let newer = toml::to_string(&stored(&v))
            .unwrap()
            .replace("version = 1", "version = 2");
        fs::write(&path, newer).unwrap();
        let e = load(dir.path(), &v).unwrap_err();
        assert!(matches!(e, StoreError::Version { found: 2, .. }), "{e}");

        let negative = toml::to_string(&stored(&v)).unwrap().replace(
            "tire_stiffness_rear = 60000.0",
            "tire_stiffness_rear = -1.0",
        );
        fs::write(&path, negative).unwrap();
        assert!(matches!(
            load(dir.path(), &v),
            Err(StoreError::Corrupt { .. })
        ));
    }
}
