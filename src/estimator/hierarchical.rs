//! The paper's method: S-MHE for the axle forces, then the inverse tire model per axle, fused
//! by load. Per step:
//!
//! 1. the shared [`FrontEnd`]: sensor offsets, axle loads (Eq. 17), the S-MHE QP for
//!    `[F_yf, F_yr]` (Eq. 25–27), and `V_y` with the slip angles (Eq. 18);
//! 2. μ per axle from the inverse tire model (Eq. 28–31), filtered by information;
//! 3. the load fusion (Eq. 32).

use super::friction::{AxleFriction, AxleSample, fuse};
use super::front_end::FrontEnd;
use super::{Estimate, EstimatorParams, FrictionEstimator, Measurement};

pub struct Hierarchical {
    p: EstimatorParams,
    front_end: FrontEnd,
    front: AxleFriction,
    rear: AxleFriction,
    mu: f64,
}

impl Hierarchical {
    pub fn new(p: EstimatorParams) -> Self {
        Hierarchical {
            front_end: FrontEnd::new(&p),
            front: AxleFriction::new(&p.friction),
            rear: AxleFriction::new(&p.friction),
            mu: p.friction.mu_initial,
            p,
        }
    }

    fn held(&self, t: f64) -> Estimate {
        let forces = self.front_end.forces();
        Estimate {
            t,
            mu: self.mu,
            mu_front: self.front.mu(),
            mu_rear: self.rear.mu(),
            valid: false,
            confidence: 0.0,
            fy_front: forces.front,
            fy_rear: forces.rear,
            vy: self.front_end.vy(),
        }
    }
}

impl FrictionEstimator for Hierarchical {
    fn step(&mut self, raw: &Measurement) -> Estimate {
        let Some(s) = self.front_end.begin(&self.p, raw) else {
            return self.held(raw.t);
        };
        let p = &self.p;
        let alpha = self.front_end.slip_angles(p, &s);
        let loads = s.models.loads;
        let slip_sigma = self.front_end.slip_sigma(s.m.speed);
        self.front.step(
            &p.friction,
            &AxleSample {
                slip_angle: alpha.front,
                slip_sigma,
                force: s.forces.front,
                load: loads.front,
                terms: s.models.front,
            },
            s.dt,
        );
        self.rear.step(
            &p.friction,
            &AxleSample {
                slip_angle: alpha.rear,
                slip_sigma,
                force: s.forces.rear,
                load: loads.rear,
                terms: s.models.rear,
            },
            s.dt,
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
            t: raw.t,
            mu: self.mu,
            mu_front: self.front.mu(),
            mu_rear: self.rear.mu(),
            valid: c >= p.friction.valid_confidence,
            confidence: c,
            fy_front: s.forces.front,
            fy_rear: s.forces.rear,
            vy: self.front_end.vy(),
        }
    }
}
