//! The cars of the truth simulator. Tuning to one simulated car is how estimators come to
//! fit their simulator instead of the road, so there are three, as different as the cars
//! telematics boxes ride in:
//!
//! | name | what | drive | tire |
//! | --- | --- | --- | --- |
//! | `paper` | the paper's compact car (Table 5) | front | the paper's MF 5.2 tire (Table 4): `C_y` 2.58, a sharp peak near 3° that falls steeply |
//! | `hatchback` | a light city car, 1080 kg | front | a tire of low shape factor (`C_y` 1.4, as most passenger tires in MF data sets): a broad peak near 4.5° and little fall beyond it |
//! | `suv` | a heavy SUV, 2200 kg, high CG | all | a large tire (`F_z0` 6500 N) of `C_y` 1.45, peaking near 4.4° |
//!
//! Each has its own suspension (roll gradient, camber change per roll, static camber),
//! aerodynamic drag and rolling resistance. The paper's car stays the default.

use std::fmt;

use super::tire::{CombinedSlipParams, TruthTire};
use super::vehicle::{Suspension, TruthParams};
use crate::estimator::tire::TireParams;
use crate::estimator::vehicle::{Axles, Drive, GRAVITY, VehicleParams};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Car {
    /// The paper's compact car and tire (front drive)
    #[default]
    Paper,
    /// A light front-drive hatchback on a tire of low shape factor
    Hatchback,
    /// A heavy all-wheel-drive SUV with a high centre of gravity
    Suv,
}

impl Car {
    pub const ALL: [Car; 3] = [Car::Paper, Car::Hatchback, Car::Suv];

    /// The car's truth model.
    pub fn truth(self) -> TruthParams {
        match self {
            Car::Paper => TruthParams::default(),
            Car::Hatchback => hatchback(),
            Car::Suv => suv(),
        }
    }
}

impl fmt::Display for Car {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Car::Paper => "paper",
            Car::Hatchback => "hatchback",
            Car::Suv => "suv",
        })
    }
}

fn degrees(d: f64) -> f64 {
    d.to_radians()
}

fn hatchback() -> TruthParams {
    let lateral = TireParams {
        fz0: 3000.0,
        p_cy1: 1.4,
        p_dy1: -1.0,
        p_dy2: 0.12,
        p_dy3: -2.0,
        p_ey1: -0.6,
        p_ey2: 0.3,
        p_ey3: 0.1,
        p_ey4: -2.0,
        p_ky1: -13.0,
        p_ky2: 1.6,
        p_ky3: 0.3,
        p_hy3: 0.03,
        p_vy3: -0.25,
        p_vy4: -0.2,
        lambda_cy: 1.0,
        p_kx1: 20.0,
        ..TireParams::default()
    };
    let tire = TruthTire {
        lateral,
        combined: CombinedSlipParams {
            p_cx1: 1.6,
            p_dx1: 1.1,
            p_dx2: -0.06,
            ..CombinedSlipParams::default()
        },
        radius: 0.30,
        inertia: 1.0,
    };
    TruthParams {
        vehicle: VehicleParams {
            mass: 1080.0,
            yaw_inertia: 1550.0,
            lf: 0.92,
            lr: 1.58,
            cg_height: 0.52,
            track_width: 1.45,
            steering_ratio: 14.5,
            drive: Drive::Front,
            ..VehicleParams::default()
        },
        tires: std::array::from_fn(|_| tire.clone()),
        suspension: Suspension {
            roll_gradient: degrees(6.5) / GRAVITY,
            camber_per_roll: Axles {
                front: 0.8,
                rear: 0.9,
            },
            static_camber: Axles {
                front: degrees(-0.8),
                rear: degrees(-1.2),
            },
            pitch_gradient: degrees(1.5) / GRAVITY,
        },
        drag: 0.36,
        rolling_resistance: 0.011,
        front_roll_share: 0.6,
        ..TruthParams::default()
    }
}

fn suv() -> TruthParams {
    let lateral = TireParams {
        fz0: 6500.0,
        p_cy1: 1.45,
        p_dy1: -0.95,
        p_dy2: 0.14,
        p_dy3: -3.0,
        p_ey1: -0.8,
        p_ey2: 0.4,
        p_ey3: -0.15,
        p_ey4: -4.0,
        p_ky1: -13.0,
        p_ky2: 1.8,
        p_ky3: 0.25,
        p_hy3: 0.04,
        p_vy3: -0.2,
        p_vy4: -0.3,
        lambda_cy: 1.0,
        p_kx1: 17.0,
        ..TireParams::default()
    };
    let tire = TruthTire {
        lateral,
        combined: CombinedSlipParams {
            p_cx1: 1.65,
            p_dx1: 1.0,
            p_dx2: -0.05,
            ..CombinedSlipParams::default()
        },
        radius: 0.37,
        inertia: 2.2,
    };
    TruthParams {
        vehicle: VehicleParams {
            mass: 2200.0,
            yaw_inertia: 4300.0,
            lf: 1.35,
            lr: 1.55,
            cg_height: 0.72,
            track_width: 1.63,
            steering_ratio: 15.5,
            drive: Drive::All,
            ..VehicleParams::default()
        },
        tires: std::array::from_fn(|_| tire.clone()),
        suspension: Suspension {
            roll_gradient: degrees(7.0) / GRAVITY,
            camber_per_roll: Axles {
                front: 0.7,
                rear: 0.7,
            },
            static_camber: Axles {
                front: degrees(-0.7),
                rear: degrees(-1.0),
            },
            pitch_gradient: degrees(2.0) / GRAVITY,
        },
        drag: 0.55,
        rolling_resistance: 0.013,
        front_roll_share: 0.6,
        ..TruthParams::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Slip angle (deg) and force ratio `|F_y|/(μ F_z)` at the peak of a car's tire.
    fn peak(tire: &TireParams, mu: f64) -> (f64, f64) {
        let fz = tire.fz0;
        (1..2000)
            .map(|i| -(i as f64) * 0.01)
            .map(|deg: f64| (-deg, tire.force(deg.to_radians(), mu, fz) / (mu * fz)))
            .fold((0.0, 0.0), |best, x| if x.1 > best.1 { x } else { best })
    }

    #[test]
    fn the_tires_differ_as_the_table_says() {
        let [paper, hatch, suv] = Car::ALL.map(|c| c.truth().tires[0].lateral.clone());
        let (paper_at, paper_ratio) = peak(&paper, 0.4);
        let (hatch_at, hatch_ratio) = peak(&hatch, 0.4);
        let (suv_at, suv_ratio) = peak(&suv, 0.4);
        assert!(
            paper_at < 3.5 && hatch_at > 4.0 && suv_at > 4.0,
            "peaks at {paper_at} {hatch_at} {suv_at} deg"
        );
        for r in [paper_ratio, hatch_ratio, suv_ratio] {
            assert!((0.85..=1.05).contains(&r), "{r}");
        }
        // The low shape factor keeps most of the peak far beyond it; the paper's tire does not.
        let fall = |t: &TireParams| t.force(-12f64.to_radians(), 0.4, t.fz0) / (0.4 * t.fz0);
        assert!(fall(&hatch) > 0.8 * hatch_ratio, "{}", fall(&hatch));
        assert!(fall(&paper) < 0.5 * paper_ratio, "{}", fall(&paper));
    }

    #[test]
    fn every_car_validates() {
        for car in Car::ALL {
            car.truth().vehicle.validate().unwrap();
        }
    }
}
