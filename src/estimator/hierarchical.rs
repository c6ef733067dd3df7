//! The paper's method: S-MHE for the axle forces, then the inverse tire model per axle, fused
//! by load. Per step:
//!
//! 1. the shared [`FrontEnd`]: sensor offsets, axle loads (Eq. 17), the S-MHE QP for
//!    `[F_yf, F_yr]` (Eq. 25–27), and `V_y` with the slip angles (Eq. 18);
//! 2. μ per axle from the inverse tire model (Eq. 28–31), filtered by information;
//! 3. the load fusion (Eq. 32).

use super::axles::{Axle, Axles};
use super::friction::{AxleFriction, AxleSample, fuse};
use super::front_end::FrontEnd;
use super::longitudinal::{AxleView, Longitudinal, merge};
use super::{Estimate, EstimatorParams, FrictionEstimator, Measurement};

pub struct Hierarchical {
    p: EstimatorParams,
    front_end: FrontEnd,
    friction: Axles<AxleFriction>,
    /// μ from braking and traction, when the car sends wheel speeds.
    longitudinal: Longitudinal,
    mu: f64,
}

impl Hierarchical {
    pub fn new(p: EstimatorParams) -> Self {
        Hierarchical {
            front_end: FrontEnd::new(&p),
            friction: Axles::both(AxleFriction::new(&p.friction)),
            longitudinal: Longitudinal::new(&p.friction),
            mu: p.friction.mu_initial,
            p,
        }
    }

    fn held(&self, t: f64) -> Estimate {
        let forces = self.front_end.forces();
        Estimate {
            t,
            mu: self.mu,
            mu_front: self.friction.front.mu(),
            mu_rear: self.friction.rear.mu(),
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
        for axle in Axle::BOTH {
            self.friction[axle].step(
                &p.friction,
                &AxleSample {
                    slip_angle: alpha[axle],
                    slip_sigma,
                    force: s.forces[axle],
                    load: loads[axle],
                    terms: s.models.terms[axle],
                },
                s.dt,
            );
        }
        self.longitudinal
            .step(p, &s.m, alpha, self.front_end.vy(), s.forces.front, s.dt);
        // Each axle's lateral and longitudinal paths by information: the lateral alone
        // without wheel speeds.
        let merge_axle = |axle| {
            let lateral = &self.friction[axle];
            merge(
                AxleView {
                    mu: lateral.mu(),
                    confidence: lateral.confidence(&p.friction, loads[axle]),
                    information: lateral.sigma().powi(-2),
                },
                self.longitudinal
                    .view(&p.friction, loads.front + loads.rear),
            )
        };
        let merged = Axles {
            front: merge_axle(Axle::Front),
            rear: merge_axle(Axle::Rear),
        };
        let confidence = merged.map(|(_, c)| c);
        let mu = merged.map(|(mu, _)| mu);
        self.mu = fuse(mu, loads, confidence, self.mu);
        let c = confidence.front.max(confidence.rear);
        Estimate {
            t: raw.t,
            mu: self.mu,
            mu_front: mu.front,
            mu_rear: mu.rear,
            valid: c >= p.friction.valid_confidence,
            confidence: c,
            fy_front: s.forces.front,
            fy_rear: s.forces.rear,
            vy: self.front_end.vy(),
        }
    }
}
