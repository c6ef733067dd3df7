//! How far the car is from a steady state: what the S-MHE's forces and the `V_y` observer
//! trail by while it changes. Both methods size the errors of a transient the same way.
//!
//! - The S-MHE takes the axles' sum from `a_y` and their split from the yaw equation, whose
//!   force prior (a random walk) trails a fast change; and the `V_y` observer ties both axles'
//!   slip angles together. So while either axle's force changes fast, both axles' samples are
//!   off (at the rear's peak in a 0.5 Hz slalom, by 10 % of the force and 0.25° of slip, while
//!   the front's force falls fast): the car's **force rate** is the faster axle's.
//! - The lateral velocity changes by `a_y − ω V_x` (its noise floor is the sensors'), and the
//!   observer trails it by about its time constant: the **slip transient** is that change
//!   times the lag, over the speed. Its memory is the observer's: the error lasts a while after
//!   the change stops.

use super::axles::{Axle, Axles};
use super::friction::FrictionTuning;
use super::front_end::Prepared;

/// Time constant of the smoothed force rate, s: long against the S-MHE's step-to-step noise,
/// short against a steering transient (at 0.5 Hz it keeps 85 % of the rate).
const FORCE_RATE_SMOOTHING: f64 = 0.2;

/// Time constant of the force rate that shows a sudden change, s: a road that changes under
/// a car at the limit drops both axles' forces by 20 % in one step, which takes the 0.2 s rate
/// 2–4 steps to show; this one shows it in the step, and the S-MHE's noise still stays under
/// the gate on every simulated drive (the ramps' valid shares did not move).
const SUDDEN_FORCE_RATE_SMOOTHING: f64 = 0.05;

/// What sensor noise and offsets leave of `a_y − ω V_x` in a steady turn, m/s².
const UNSTEADY_NOISE: f64 = 0.2;

/// How far the `V_y` observer trails a changing lateral velocity, s.
const OBSERVER_LAG: f64 = 0.2;

/// One step's transient.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transient {
    /// How fast the car's axle forces change (the faster axle's, smoothed), N/s.
    pub force_rate: f64,
    /// The slip-angle error of a changing lateral velocity, rad.
    pub slip: f64,
    /// The faster axle's force rate smoothed over 0.05 s, N/s: what shows a sudden change.
    pub sudden_force_rate: f64,
}

impl Transient {
    /// How far the S-MHE's forces trail the real ones now (`τ Ḟ`), N.
    pub fn force_lag(&self, t: &FrictionTuning) -> f64 {
        t.force_lag * self.force_rate
    }

    /// Whether the car is near enough a steady state for its samples: the force lag within
    /// [`FrictionTuning::transient_share_max`] of the larger axle force.
    pub fn is_quasi_steady(&self, t: &FrictionTuning, forces: Axles<f64>) -> bool {
        self.force_lag(t) <= Self::share_limit(t, forces)
    }

    /// Whether the lateral μ can be checked against the tires now, without which no lateral
    /// evidence makes a step valid (the hierarchical method's longitudinal path still may):
    /// quasi-steady, and no sudden change of force either. In a quick transient no
    /// sample is taken (or the MHE's window trails it), so nothing checks μ, and a road that
    /// changes under a car at the limit looks just like one. (Before this gate the
    /// hierarchical method held its mean, valid, for 2–8 steps after the front wheels
    /// reached a slipperier road: 1.15 % of mu-steps' valid steps were more than 10 % off.)
    pub fn is_checkable(&self, t: &FrictionTuning, forces: Axles<f64>) -> bool {
        t.force_lag * self.force_rate.max(self.sudden_force_rate) <= Self::share_limit(t, forces)
    }

    fn share_limit(t: &FrictionTuning, forces: Axles<f64>) -> f64 {
        t.transient_share_max * forces.front.abs().max(forces.rear.abs())
    }
}

/// What [`Transients::step`] needs of the steps before: the last forces and the smoothed
/// rates.
#[derive(Debug, Clone, Default)]
pub struct Transients {
    /// The last step's S-MHE forces, and their rate of change smoothed over
    /// [`FORCE_RATE_SMOOTHING`]: the step-to-step difference is mostly the QP's noise.
    previous_forces: Option<Axles<f64>>,
    force_rate: Axles<f64>,
    sudden_force_rate: Axles<f64>,
    /// `|a_y − ω V_x|` less its noise floor, smoothed over the observer's lag, m/s².
    lateral_velocity_change: f64,
}

impl Transients {
    /// The estimator did not step (a gap, a stop): what follows starts afresh.
    pub fn reset(&mut self) {
        *self = Transients::default();
    }

    /// This step's transient, from its S-MHE forces and its measurement.
    pub fn step(&mut self, s: &Prepared) -> Transient {
        let previous = self.previous_forces.replace(s.forces).unwrap_or(s.forces);
        let k = s.dt / (FORCE_RATE_SMOOTHING + s.dt);
        let k_sudden = s.dt / (SUDDEN_FORCE_RATE_SMOOTHING + s.dt);
        for axle in Axle::BOTH {
            let rate = (s.forces[axle] - previous[axle]) / s.dt;
            self.force_rate[axle] += k * (rate - self.force_rate[axle]);
            self.sudden_force_rate[axle] += k_sudden * (rate - self.sudden_force_rate[axle]);
        }
        let m = &s.m;
        let change = ((m.ay - m.yaw_rate * m.speed).abs() - UNSTEADY_NOISE).max(0.0);
        let k = s.dt / (OBSERVER_LAG + s.dt);
        self.lateral_velocity_change += k * (change - self.lateral_velocity_change);
        Transient {
            force_rate: self.force_rate.front.abs().max(self.force_rate.rear.abs()),
            slip: self.lateral_velocity_change.max(change) * OBSERVER_LAG / m.speed,
            sudden_force_rate: (self.sudden_force_rate.front.abs())
                .max(self.sudden_force_rate.rear.abs()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::{EstimatorParams, Measurement};

    /// A steady turn at 100 Hz, left and right, whose forces carry ±1 % of step-to-step noise
    /// (more than the S-MHE's on the simulated drives), then a drop of 20 % in one step, as
    /// when the front wheels reach a slipperier road at the limit.
    #[test]
    fn a_sudden_drop_of_force_is_not_checkable_at_once_while_noise_is() {
        for turn in [1.0, -1.0] {
            let p = EstimatorParams::default();
            let m = Measurement {
                speed: 20.0,
                ay: 4.0 * turn,
                yaw_rate: 0.2 * turn,
                ..Default::default()
            };
            let step = |transients: &mut Transients, scale: f64| {
                let forces = Axles {
                    front: 3300.0 * scale * turn,
                    rear: 2200.0 * scale * turn,
                };
                let prepared = Prepared {
                    m,
                    dt: 0.01,
                    models: p.axle_models(&m, forces.front),
                    forces,
                    front_longitudinal: 0.0,
                };
                (transients.step(&prepared), forces)
            };
            let mut transients = Transients::default();
            for i in 0..300 {
                let noise = if i % 2 == 0 { 1.01 } else { 0.99 };
                let (t, forces) = step(&mut transients, noise);
                assert!(t.is_quasi_steady(&p.friction, forces), "{turn} step {i}");
                assert!(t.is_checkable(&p.friction, forces), "{turn} step {i}");
            }
            let (t, forces) = step(&mut transients, 0.8);
            assert!(
                t.is_quasi_steady(&p.friction, forces),
                "{turn}: the 0.2 s rate does not show it yet"
            );
            assert!(!t.is_checkable(&p.friction, forces), "{turn}: {t:?}");
        }
    }
}
