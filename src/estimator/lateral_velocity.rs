//! Lateral velocity `V_y`, which the slip angles of Eq. 18 need and no CAN bus carries.
//!
//! Why it is not simple: integrating the kinematics `V̇_y = a_y − ω V_x` drifts with any
//! sensor offset, and the tires tie `V_y` to the measured forces only together with μ once
//! they leave their linear range (a larger slip at a lower μ gives the same force). `V_y` and μ
//! are observable *jointly*, because both axles stand on the same road: only one pair
//! `(V_y, μ)` makes the front and the rear tire model agree with the S-MHE forces at once.
//!
//! So this is a two-state extended Kalman filter on `x = [V_y, μ_road]`:
//! - **predict**: `V_y` by the kinematics (with the sensor offsets already removed), μ as a
//!   random walk;
//! - **correct** with each axle's S-MHE force `F̂`, against the tire model `F(α(V_y), μ)`, with
//!   the Jacobian `[∂F/∂α / V_x, ∂F/∂μ]` and a noise of force noise plus relative model error.
//!
//! In the linear range `∂F/∂μ ≈ 0`: μ is not observed (its variance grows to a cap) and the
//! cornering stiffness alone pins `V_y`. In the nonlinear range both states are corrected.
//! The filter's μ is an internal state of the observer; the estimate the methods report is
//! still their own (the inverse tire model, or the MHE).

use super::tire::AxleTerms;
use super::vehicle::VehicleParams;

/// Noise settings of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LateralVelocityTuning {
    /// Random-walk density of the kinematic prediction, m/s per √s: what is left of the
    /// sensor offsets, and the sensor noise.
    pub process_noise: f64,
    /// Random-walk density of the road friction, per √s.
    pub mu_process_noise: f64,
    /// Force noise of the S-MHE estimate, per axle, N.
    pub force_noise: f64,
    /// Relative error of the axle force model.
    pub model_error: f64,
    /// Friction before anything is known, and its standard deviation (also the cap).
    pub mu_initial: f64,
    pub mu_uncertainty: f64,
    pub mu_min: f64,
    pub mu_max: f64,
}

impl Default for LateralVelocityTuning {
    fn default() -> Self {
        LateralVelocityTuning {
            process_noise: 0.02,
            mu_process_noise: 0.3,
            force_noise: 60.0,
            model_error: 0.02,
            mu_initial: 0.6,
            mu_uncertainty: 0.35,
            mu_min: 0.05,
            mu_max: 1.2,
        }
    }
}

#[derive(Debug, Clone)]
pub struct LateralVelocityObserver {
    tuning: LateralVelocityTuning,
    vy: f64,
    mu: f64,
    /// Covariance of [V_y, μ].
    p: [[f64; 2]; 2],
}

/// What the correction needs about one step.
#[derive(Debug, Clone, Copy)]
pub struct CorrectionInput {
    pub speed: f64,
    pub yaw_rate: f64,
    pub steer: f64,
    /// S-MHE axle forces, front and rear, N.
    pub forces: [f64; 2],
    /// Front and rear tire models at this step's loads.
    pub terms: [AxleTerms; 2],
}

impl LateralVelocityObserver {
    pub fn new(tuning: LateralVelocityTuning) -> Self {
        let mut o = LateralVelocityObserver {
            tuning,
            vy: 0.0,
            mu: 0.0,
            p: [[0.0; 2]; 2],
        };
        o.reset();
        o
    }

    pub fn vy(&self) -> f64 {
        self.vy
    }

    /// Standard deviation of `V_y`, m/s.
    pub fn vy_sigma(&self) -> f64 {
        self.p[0][0].max(0.0).sqrt()
    }

    /// The observer's own road friction state.
    pub fn mu(&self) -> f64 {
        self.mu
    }

    pub fn predict(&mut self, ay: f64, yaw_rate: f64, speed: f64, dt: f64) {
        let t = &self.tuning;
        self.vy += dt * (ay - yaw_rate * speed);
        self.p[0][0] += t.process_noise.powi(2) * dt;
        self.p[1][1] =
            (self.p[1][1] + t.mu_process_noise.powi(2) * dt).min(t.mu_uncertainty.powi(2));
    }

    pub fn correct(&mut self, vehicle: &VehicleParams, m: &CorrectionInput) {
        let t = self.tuning;
        let speed = m.speed.max(1.0);
        for index in 0..2 {
            let alpha = vehicle.slip_angles(speed, self.vy, m.yaw_rate, m.steer);
            let alpha = if index == 0 { alpha.front } else { alpha.rear };
            let model = m.terms[index].force(alpha, self.mu);
            let h = [model.dfy_dalpha / speed, model.dfy_dmu];
            let r = t.force_noise.powi(2) + (t.model_error * model.fy).powi(2);
            let ph = [
                self.p[0][0] * h[0] + self.p[0][1] * h[1],
                self.p[1][0] * h[0] + self.p[1][1] * h[1],
            ];
            let s = h[0] * ph[0] + h[1] * ph[1] + r;
            if !(s.is_finite() && s > 0.0) {
                continue;
            }
            let k = [ph[0] / s, ph[1] / s];
            let innovation = m.forces[index] - model.fy;
            self.vy += k[0] * innovation;
            self.mu = (self.mu + k[1] * innovation).clamp(t.mu_min, t.mu_max);
            for (i, row) in self.p.iter_mut().enumerate() {
                for (j, cell) in row.iter_mut().enumerate() {
                    *cell -= k[i] * ph[j];
                }
            }
        }
        let finite = self.vy.is_finite() && self.p.iter().flatten().all(|x| x.is_finite());
        if !finite || self.p[0][0] < 0.0 || self.p[1][1] < 0.0 {
            self.reset();
        }
    }

    /// Forgets the state, e.g. after a gap in the input.
    pub fn reset(&mut self) {
        self.vy = 0.0;
        self.mu = self.tuning.mu_initial;
        self.p = [[0.01, 0.0], [0.0, self.tuning.mu_uncertainty.powi(2)]];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::tire::TireParams;

    /// Forces from the estimator's own model at a known (V_y, μ): the filter must find both,
    /// starting from the wrong friction, with the kinematics held still.
    #[test]
    fn finds_lateral_velocity_and_friction_jointly_in_a_steady_turn() {
        let vehicle = VehicleParams::default();
        let tire = TireParams::default();
        let (speed, yaw_rate, steer, vy_true, mu_true) = (16.7, 0.19, 0.04, -0.25, 0.4);
        let loads = vehicle.axle_loads(0.0);
        let terms = [
            AxleTerms::new(&tire, loads.front, 0.0),
            AxleTerms::new(&tire, loads.rear, 0.0),
        ];
        let alpha = vehicle.slip_angles(speed, vy_true, yaw_rate, steer);
        let forces = [
            terms[0].force(alpha.front, mu_true).fy,
            terms[1].force(alpha.rear, mu_true).fy,
        ];
        let mut o = LateralVelocityObserver::new(LateralVelocityTuning::default());
        o.vy = -0.1;
        for _ in 0..3000 {
            o.predict(0.0, 0.0, speed, 0.01);
            o.correct(
                &vehicle,
                &CorrectionInput {
                    speed,
                    yaw_rate,
                    steer,
                    forces,
                    terms,
                },
            );
        }
        assert!((o.vy() - vy_true).abs() < 0.005, "{}", o.vy());
        assert!((o.mu() - mu_true).abs() < 0.005, "{}", o.mu());
    }
}
