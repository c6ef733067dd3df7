//! The paper's method: S-MHE for the axle forces, then the inverse tire model per axle, fused
//! by load. Per step:
//!
//! 1. the shared [`FrontEnd`]: sensor offsets, a body-fixed IMU levelled, axle loads (Eq. 17), the S-MHE QP for
//!    `[F_yf, F_yr]` (Eq. 25–27), and `V_y` with the slip angles (Eq. 18);
//! 2. μ per axle from the inverse tire model (Eq. 28–31), filtered by information;
//! 3. the load fusion (Eq. 32), with the deviation, the bounds and the validity of
//!    [`super::friction`].

use super::axles::{Axle, Axles};
use super::friction::{
    AxleFriction, AxleSample, Bounds, Decay, bounds, fuse, fuse_sigma, is_valid,
    road_change_probability, used_friction,
};
use super::front_end::{FrontEnd, tire_ax};
use super::longitudinal::{AxleView, Longitudinal, merge};
use super::transients::Transients;
use super::{Estimate, EstimatorParams, FrictionEstimator, Measurement};

pub struct Hierarchical {
    p: EstimatorParams,
    front_end: FrontEnd,
    friction: Axles<AxleFriction>,
    /// μ from braking and traction, when the car sends wheel speeds.
    longitudinal: Longitudinal,
    mu: f64,
    transients: Transients,
    /// Metres driven since the last sample of either axle or of the longitudinal path: the
    /// road may have changed since.
    quiet_distance: f64,
    /// The last step's bounds, where the next step's search for them starts.
    last_bounds: Option<Bounds>,
    /// The step's decay of the filters' memories, shared by the three filters.
    decay: Decay,
}

impl Hierarchical {
    pub fn new(p: EstimatorParams) -> Self {
        Hierarchical {
            front_end: FrontEnd::new(&p),
            friction: Axles::both(AxleFriction::new(&p.friction)),
            longitudinal: Longitudinal::new(&p.friction),
            mu: p.friction.mu_initial,
            transients: Transients::default(),
            quiet_distance: 0.0,
            last_bounds: None,
            decay: Decay::default(),
            p,
        }
    }

    fn held(&self, m: &Measurement) -> Estimate {
        let forces = self.front_end.forces();
        let t = &self.p.friction;
        let used = if m.is_plausible() {
            let m = &self.p.vehicle.level_imu(*m);
            used_friction(t, tire_ax(&self.p, m), m.ay)
        } else {
            0.0
        };
        let b = bounds(t, self.mu, f64::INFINITY, used, 1.0, None);
        Estimate {
            t: m.t,
            mu: self.mu,
            mu_lower: b.lower,
            mu_upper: b.upper,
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
            for axle in Axle::BOTH {
                self.friction[axle].forget_shared_change();
            }
            self.longitudinal.restart();
            self.transients.reset();
            return self.held(raw);
        };
        let transient = self.transients.step(&s);
        let p = &self.p;
        let alpha = self.front_end.slip_angles(p, &s);
        let loads = s.models.loads;
        let slip_sigma = self.front_end.slip_sigma(s.m.speed);
        let sample = |axle| AxleSample {
            slip_angle: alpha[axle],
            slip_sigma,
            force: s.forces[axle],
            force_rate: transient.force_rate,
            slip_transient: transient.slip,
            load: loads[axle],
            terms: s.models.terms[axle],
        };
        let samples = Axles {
            front: sample(Axle::Front),
            rear: sample(Axle::Rear),
        };
        self.decay = self.decay.at(&p.friction, s.dt);
        AxleFriction::step_both(&mut self.friction, &p.friction, &samples, &self.decay);
        let vy = self.front_end.vy();
        (self.longitudinal).step(p, &s.m, alpha, vy, s.forces.front, &self.decay);
        // Each axle's lateral and longitudinal paths by information: the lateral alone
        // without wheel speeds. The deviations combine the same way.
        let longitudinal = self
            .longitudinal
            .view(&p.friction, loads.front + loads.rear);
        let longitudinal_sigma = self.longitudinal.sigma(&longitudinal);
        let sampled = Axle::BOTH
            .into_iter()
            .any(|axle| self.friction[axle].evidence_age() == 0.0)
            || self.longitudinal.sampled();
        self.quiet_distance = if sampled {
            0.0
        } else {
            self.quiet_distance + s.m.speed.abs() * s.dt
        };
        // The lateral paths' forces come from the accelerometer, and own the share of it
        // that the kinematics leave unexplained; the longitudinal path's do not.
        let share = self.front_end.unexplained_share(s.m.ay);
        let lateral = self
            .friction
            .as_ref()
            .zip(loads)
            .map(|(friction, load)| Belief {
                mu: friction.mu(),
                confidence: friction.confidence(&p.friction, load),
                sigma: friction.sigma(&p.friction).hypot(friction.mu() * share),
            });
        let merged = lateral.map(|lateral| {
            let (mu, confidence) = merge(
                AxleView {
                    mu: lateral.mu,
                    confidence: lateral.confidence,
                    information: lateral.sigma.powi(-2),
                },
                longitudinal,
            );
            // 1/√ rather than `powf(-0.5)`: the same value, without a `pow` call a step.
            let sigma = 1.0 / (lateral.sigma.powi(-2) + longitudinal_sigma.powi(-2)).sqrt();
            Belief {
                mu,
                confidence,
                sigma,
            }
        });
        let confidence = merged.map(|b| b.confidence);
        let mu = merged.map(|b| b.mu);
        let sigma = merged.map(|b| b.sigma);
        let used = used_friction(&p.friction, tire_ax(p, &s.m), s.m.ay);
        // The road carries what the car uses: the most probable value is not below it, and
        // an estimate the car is exceeding has been shown wrong by that much (the road
        // changed since its samples, or they were off), which its deviation must own.
        let fused = fuse(mu, loads, confidence, self.mu);
        self.mu = fused.max(used);
        let refuted_by = (used - fused).max(0.0);
        let sigma = fused_deviation(mu, sigma, loads, confidence).hypot(refuted_by);
        let changed = road_change_probability(&p.friction, self.quiet_distance);
        let b = bounds(&p.friction, self.mu, sigma, used, changed, self.last_bounds);
        self.last_bounds = Some(b);
        let c = confidence.front.max(confidence.rear);
        // In a quick or sudden transient no lateral sample is taken and nothing checks the
        // held lateral μ against the tires (`Transient::is_checkable`): only the longitudinal
        // path's deviation can make the estimate valid then. And while the tires carry a
        // strong force in their linear range, nothing checks the longitudinal path's held μ
        // (`Longitudinal::is_checkable`): only the lateral paths' deviations can.
        let checkable_sigma = match (
            transient.is_checkable(&p.friction, s.forces),
            self.longitudinal.is_checkable(),
        ) {
            (true, true) => sigma,
            (false, true) => at_least(sigma, longitudinal_sigma),
            (true, false) => at_least(sigma, lateral_deviation(&lateral, loads, self.mu)),
            (false, false) => f64::INFINITY,
        };
        Estimate {
            t: raw.t,
            mu: self.mu,
            mu_lower: b.lower,
            mu_upper: b.upper,
            mu_front: mu.front,
            mu_rear: mu.rear,
            valid: is_valid(&p.friction, self.mu, checkable_sigma),
            confidence: c,
            fy_front: s.forces.front,
            fy_rear: s.forces.rear,
            vy: self.front_end.vy(),
        }
    }
}

/// What one path, or the paths merged, believe of an axle's μ.
#[derive(Debug, Clone, Copy)]
struct Belief {
    mu: f64,
    confidence: f64,
    sigma: f64,
}

/// The deviation of the estimate `mu` from what the lateral paths alone (`lateral`) say: their
/// fused deviation, as the estimate's own is fused, and how far `mu` is from their fused μ.
fn lateral_deviation(lateral: &Axles<Belief>, loads: Axles<f64>, mu: f64) -> f64 {
    let confidence = lateral.map(|b| b.confidence);
    let lateral_mu = lateral.map(|b| b.mu);
    let sigma = lateral.map(|b| b.sigma);
    let fused = fuse(lateral_mu, loads, confidence, mu);
    fused_deviation(lateral_mu, sigma, loads, confidence).hypot(mu - fused)
}

/// The axles' deviations fused ([`fuse_sigma`]), times how far their μ disagree beyond them.
fn fused_deviation(
    mu: Axles<f64>,
    sigma: Axles<f64>,
    loads: Axles<f64>,
    confidence: Axles<f64>,
) -> f64 {
    fuse_sigma(sigma, loads, confidence) * disagreement(mu, sigma)
}

/// The larger of two deviations, infinite if either is not a number: `f64::max` would drop a
/// NaN, and a deviation that is not a number checks nothing. (None is reachable now; a fused
/// deviation with an axle that never had a sample was one until `fuse_sigma` gave it no part.)
fn at_least(sigma: f64, other: f64) -> f64 {
    if sigma.is_nan() || other.is_nan() {
        f64::INFINITY
    } else {
        sigma.max(other)
    }
}

/// How far the axles' μ disagree beyond their deviations, as a factor (≥ 1) on the fused
/// deviation: both axles stand on the same road, so a difference larger than their
/// deviations explain is an error of the models they share (a lagging force split, a slip
/// angle off in a transient), of unknown sign. The particle physicists' scale factor
/// `√(χ²/(N − 1))` for inconsistent measurements of one quantity, with N = 2.
fn disagreement(mu: Axles<f64>, sigma: Axles<f64>) -> f64 {
    let ratio = (mu.front - mu.rear).abs() / sigma.front.hypot(sigma.rear);
    if ratio.is_finite() {
        ratio.max(1.0)
    } else {
        1.0
    }
}
