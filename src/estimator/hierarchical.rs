//! The paper's method: S-MHE for the axle forces, then the inverse tire model per axle, fused
//! by load. Per step:
//!
//! 1. axle loads from `a_x` (Eq. 17);
//! 2. `V_y` predicted from the kinematics;
//! 3. the S-MHE QP gives `[F_yf, F_yr]` from `a_y` and the yaw rate;
//! 4. `V_y` corrected with the tire model (see [`super::lateral_velocity`]);
//! 5. slip angles (Eq. 18), then μ per axle (Eq. 28–31) and the fusion (Eq. 32).

use super::friction::{AxleFriction, AxleSample, fuse};
use super::lateral_velocity::{CorrectionInput, LateralVelocityObserver};
use super::smhe::{SmheInput, SmheProblem, solve_fast};
use super::vehicle::Axles;
use super::{Estimate, EstimatorParams, FrictionEstimator, Measurement};

pub struct Hierarchical {
    p: EstimatorParams,
    previous: Option<Measurement>,
    forces: Axles,
    vy: LateralVelocityObserver,
    front: AxleFriction,
    rear: AxleFriction,
    mu: f64,
}

impl Hierarchical {
    pub fn new(p: EstimatorParams) -> Self {
        Hierarchical {
            vy: LateralVelocityObserver::new(p.lateral_velocity),
            front: AxleFriction::new(&p.friction),
            rear: AxleFriction::new(&p.friction),
            mu: p.friction.mu_initial,
            previous: None,
            forces: Axles::default(),
            p,
        }
    }

    fn held(&self, t: f64) -> Estimate {
        Estimate {
            t,
            mu: self.mu,
            mu_front: self.front.mu(),
            mu_rear: self.rear.mu(),
            valid: false,
            confidence: 0.0,
            fy_front: self.forces.front,
            fy_rear: self.forces.rear,
            vy: self.vy.vy(),
        }
    }
}

impl FrictionEstimator for Hierarchical {
    fn step(&mut self, m: &Measurement) -> Estimate {
        if !m.is_finite() {
            return self.held(m.t);
        }
        let Some(prev) = self.previous.replace(*m) else {
            return self.held(m.t);
        };
        let dt = m.t - prev.t;
        if !(dt > 0.0 && dt <= self.p.max_gap) || m.speed < self.p.min_speed {
            // A gap, time going backwards, or too slow for slip angles: restart the dynamics.
            self.vy.reset();
            self.forces = Axles::default();
            return self.held(m.t);
        }
        let p = &self.p;
        let loads = p.vehicle.axle_loads(m.ax);
        self.vy.predict(m.ay, m.yaw_rate, m.speed, dt);

        let input = SmheInput {
            ay: m.ay,
            yaw_rate: m.yaw_rate,
            yaw_rate_prev: prev.yaw_rate,
            steer: m.steer,
            dt,
            speed: m.speed,
        };
        let limit_scale = 1.1 * p.friction.mu_max;
        let limits = Axles {
            front: limit_scale * loads.front,
            rear: limit_scale * loads.rear,
        };
        let problem = SmheProblem::new(
            &p.vehicle,
            p.smhe.weights(dt),
            &input,
            self.forces,
            limits,
            p.friction.mu_max,
        );
        match solve_fast(&problem) {
            Ok(s) => {
                self.forces = Axles {
                    front: s.forces[0],
                    rear: s.forces[1],
                }
            }
            // The QP is strictly convex and always feasible, so this is a solver fault: keep
            // the previous forces and report nothing new.
            Err(_) => return self.held(m.t),
        }

        let unknown = p.lateral_velocity.mu_uncertainty_unknown;
        let sigma = |axle: &AxleFriction| axle.sigma().min(unknown);
        self.vy.correct(
            &p.vehicle,
            &p.tire,
            &CorrectionInput {
                speed: m.speed,
                yaw_rate: m.yaw_rate,
                steer: m.steer,
                forces: self.forces,
                loads,
                mu: Axles {
                    front: self.front.mu(),
                    rear: self.rear.mu(),
                },
                mu_uncertainty: Axles {
                    front: sigma(&self.front),
                    rear: sigma(&self.rear),
                },
            },
        );
        let alpha = p
            .vehicle
            .slip_angles(m.speed, self.vy.vy(), m.yaw_rate, m.steer);
        self.front.step(
            &p.tire,
            &p.friction,
            &AxleSample {
                slip_angle: alpha.front,
                force: self.forces.front,
                load: loads.front,
            },
            dt,
        );
        self.rear.step(
            &p.tire,
            &p.friction,
            &AxleSample {
                slip_angle: alpha.rear,
                force: self.forces.rear,
                load: loads.rear,
            },
            dt,
        );
        let confidence = [
            self.front.confidence(&p.friction, loads.front),
            self.rear.confidence(&p.friction, loads.rear),
        ];
        self.mu = fuse(
            [self.front.mu(), self.rear.mu()],
            [loads.front, loads.rear],
            confidence,
            self.mu,
        );
        let c = confidence[0].max(confidence[1]);
        Estimate {
            t: m.t,
            mu: self.mu,
            mu_front: self.front.mu(),
            mu_rear: self.rear.mu(),
            valid: c >= p.friction.valid_confidence,
            confidence: c,
            fy_front: self.forces.front,
            fy_rear: self.forces.rear,
            vy: self.vy.vy(),
        }
    }
}
