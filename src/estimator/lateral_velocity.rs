//! Lateral velocity `V_y`, which the slip angles of Eq. 18 need and no CAN bus carries.
//!
//! A one-state extended Kalman filter:
//! - **predict** with the kinematics `V̇_y = a_y − ω V_x`. On its own this drifts without bound
//!   with any bias of `a_y` or `ω`.
//! - **correct** with each axle's tire model: the S-MHE force of the axle is compared with the
//!   force the tire model predicts at the current `V_y` and friction estimate. The Jacobian is
//!   `∂F/∂α · ∂α/∂V_y = (∂F/∂α)/V_x`. The measurement noise is the force noise plus the force
//!   error a wrong friction would cause, `(∂F/∂μ · σ_μ)²`.
//!
//! In the linear range `∂F/∂μ ≈ 0` and the cornering stiffness alone ties `V_y` to the force, so
//! the correction is strong exactly where it does not depend on friction. Near the peak
//! `∂F/∂α → 0` and the friction uncertainty dominates, so the filter coasts on the kinematics,
//! for the short time such manoeuvres last. A constant `a_y` bias `b` then leaves a bounded
//! error instead of a drift.

use super::tire::{TireParams, axle_force};
use super::vehicle::{Axles, VehicleParams};

/// Noise settings of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LateralVelocityTuning {
    /// Random-walk density of the kinematic prediction (m/s per √s): covers `a_y` noise and bias.
    pub process_noise: f64,
    /// Force noise of the S-MHE estimate, per axle, N.
    pub force_noise: f64,
    /// Friction uncertainty assumed when no valid estimate is known.
    pub mu_uncertainty_unknown: f64,
    /// Floor on the friction uncertainty, so a confident but wrong μ cannot lock `V_y` onto it.
    pub mu_uncertainty_floor: f64,
}

impl Default for LateralVelocityTuning {
    fn default() -> Self {
        LateralVelocityTuning {
            process_noise: 0.05,
            force_noise: 250.0,
            mu_uncertainty_unknown: 0.3,
            mu_uncertainty_floor: 0.05,
        }
    }
}

#[derive(Debug, Clone)]
pub struct LateralVelocityObserver {
    tuning: LateralVelocityTuning,
    vy: f64,
    variance: f64,
}

/// What the correction needs about one step.
#[derive(Debug, Clone, Copy)]
pub struct CorrectionInput {
    pub speed: f64,
    pub yaw_rate: f64,
    pub steer: f64,
    pub forces: Axles,
    pub loads: Axles,
    pub mu: Axles,
    pub mu_uncertainty: Axles,
}

impl LateralVelocityObserver {
    pub fn new(tuning: LateralVelocityTuning) -> Self {
        LateralVelocityObserver {
            tuning,
            vy: 0.0,
            variance: 0.01,
        }
    }

    pub fn vy(&self) -> f64 {
        self.vy
    }

    pub fn predict(&mut self, ay: f64, yaw_rate: f64, speed: f64, dt: f64) {
        self.vy += dt * (ay - yaw_rate * speed);
        self.variance += self.tuning.process_noise.powi(2) * dt;
    }

    pub fn correct(&mut self, vehicle: &VehicleParams, tire: &TireParams, m: &CorrectionInput) {
        let speed = m.speed.max(1.0);
        let axles = [
            (
                m.forces.front,
                m.loads.front,
                m.mu.front,
                m.mu_uncertainty.front,
            ),
            (
                m.forces.rear,
                m.loads.rear,
                m.mu.rear,
                m.mu_uncertainty.rear,
            ),
        ];
        for (index, (force, load, mu, mu_sigma)) in axles.into_iter().enumerate() {
            let alpha = vehicle.slip_angles(speed, self.vy, m.yaw_rate, m.steer);
            let alpha = if index == 0 { alpha.front } else { alpha.rear };
            let model = axle_force(tire, alpha, mu, load);
            let h = model.dfy_dalpha / speed;
            let mu_sigma = mu_sigma.max(self.tuning.mu_uncertainty_floor);
            let r = self.tuning.force_noise.powi(2) + (model.dfy_dmu * mu_sigma).powi(2);
            let s = h * h * self.variance + r;
            if !(s.is_finite() && s > 0.0) {
                continue;
            }
            let gain = self.variance * h / s;
            self.vy += gain * (force - model.fy);
            self.variance *= 1.0 - gain * h;
        }
        if !self.vy.is_finite() {
            self.reset();
        }
    }

    /// Forgets the state, e.g. after a gap in the input.
    pub fn reset(&mut self) {
        self.vy = 0.0;
        self.variance = 0.01;
    }
}
