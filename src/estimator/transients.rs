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
use super::front_end::Prepared;

/// Time constant of the smoothed force rate, s: long against the S-MHE's step-to-step noise,
/// short against a steering transient (at 0.5 Hz it keeps 85 % of the rate).
const FORCE_RATE_SMOOTHING: f64 = 0.2;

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
}

/// What [`Transients::step`] needs of the steps before: the last forces and the smoothed
/// rates.
#[derive(Debug, Clone, Default)]
pub struct Transients {
    /// The last step's S-MHE forces, and their rate of change smoothed over
    /// [`FORCE_RATE_SMOOTHING`]: the step-to-step difference is mostly the QP's noise.
    previous_forces: Option<Axles<f64>>,
    force_rate: Axles<f64>,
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
        for axle in Axle::BOTH {
            let rate = (s.forces[axle] - previous[axle]) / s.dt;
            self.force_rate[axle] += k * (rate - self.force_rate[axle]);
        }
        let m = &s.m;
        let change = ((m.ay - m.yaw_rate * m.speed).abs() - UNSTEADY_NOISE).max(0.0);
        let k = s.dt / (OBSERVER_LAG + s.dt);
        self.lateral_velocity_change += k * (change - self.lateral_velocity_change);
        Transient {
            force_rate: self.force_rate.front.abs().max(self.force_rate.rear.abs()),
            slip: self.lateral_velocity_change.max(change) * OBSERVER_LAG / m.speed,
        }
    }
}
