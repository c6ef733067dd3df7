//! Lower layer: friction per axle from the inverse tire model (Eq. 28–31), a per-axle filter
//! that weighs each sample by the information it carries, and the load fusion of Eq. 32.
//!
//! Each step and axle, the ITM gives the μ at which the tire model reproduces the S-MHE force
//! at the current slip angle. How much that sample says about μ is the sensitivity
//! `∂F/∂μ`: zero in the linear range (`F ≈ K_y α` does not depend on μ), largest at and past
//! the peak. Two numbers follow from it:
//! - the sample's **weight** `(∂F/∂μ / σ_F)²`, its information in the least-squares sense;
//! - the **excitation** `ρ = μ ∂F/∂μ / |F|`, the share of the force that friction explains,
//!   from 0 (linear range) to 1 (saturated). It drives the confidence.
//!
//! The filter is a recursive weighted mean with exponential forgetting. A CUSUM test on the
//! normalised innovations detects a change of road friction; it then restarts the mean from the
//! new samples, and the estimate is not valid until enough information has built up again.
//! Both axles stand on one road, so a change one axle detects restarts the other too, at its
//! first sample that points the same way: the less excited axle's samples are each too noisy
//! for its own test to see a step from 0.3 to 0.6 (about 1.1 σ a sample), and its mean would
//! creep there over a second or more.
//! While the tires are not excited nothing updates: the last good value is held.
//!
//! **Bounds and validity.** Each axle also keeps how uncertain its μ is ([`Deviation`]), as a
//! standard deviation made of three parts:
//! - the statistics of the samples, `1/√I` from the filter's information `I`;
//! - the errors the samples share, which averaging does not remove: a relative error `ε` of
//!   the tire model's force, a residual slip-angle bias, and the S-MHE's lag behind a
//!   changing force (`τ Ḟ`), each turned into μ through `∂F/∂μ`, so that samples near the
//!   linear range or in a transient are uncertain however many there are;
//! - the road since the last sample: μ drifts by `μ √(q t)` over a time `t` without one.
//!
//! The MHE baseline keeps a [`Deviation`] of its own, from the same parts but the S-MHE's lag
//! (it fits the measured `a_y` and yaw rate, not the S-MHE's forces); see [`super::mhe`].
//!
//! And the road may have changed altogether since the last sample (a new surface, a wet
//! patch): [`bounds`] takes the probability of that and gives the 5 % points of the mixture of
//! the normal belief and a uniform one over what the car's use allows.
//!
//! The fused μ gets the load-weighted deviation of the axles (their errors share the tire
//! model, so they are not averaged down), and [`bounds`] turns it into a 5 % lower and a 5 %
//! upper bound. The lower bound never falls below the friction the car is using right now,
//! `√(a_x² + a_y²)/g` less its noise: the road is carrying it. The estimate is valid when μ is
//! within [`FrictionTuning::valid_error`] of the truth with 95 % probability. A path the
//! tires do not check at a step does not count towards it: the lateral paths in a quick or
//! sudden transient ([`super::transients::Transient::is_checkable`]), the hierarchical
//! method's longitudinal path while the tires carry a strong force in their linear range
//! ([`super::longitudinal::Longitudinal::is_checkable`]).

use super::axles::Axles;
use super::tire::{AxleTerms, MU_TOLERANCE, MuSolution};

/// Tuning of the lower layer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionTuning {
    /// Bounds of μ searched by the inverse model.
    pub mu_min: f64,
    pub mu_max: f64,
    /// Value reported before anything has been observed.
    pub mu_initial: f64,
    /// Force noise of one S-MHE sample, per axle, N.
    pub force_noise: f64,
    /// Relative error of the axle force model (the truth has four wheels, relaxation, roll…):
    /// it bounds the weight of samples where little of the force depends on μ.
    pub model_error: f64,
    /// Excitation below which a sample is ignored.
    pub excitation_min: f64,
    /// Nonlinearity `1 − F/(K_y α)` below which a sample is ignored: the tire is still in its
    /// linear range, where model error (relaxation, load transfer) swamps what μ explains.
    pub nonlinearity_min: f64,
    /// Uncertainty of the slip angle (rad) beyond the `V_y` observer's own: steering-sensor
    /// zero and the single-track simplification. A sample must look nonlinear even with its
    /// slip angle this much smaller, and the force error it implies, `∂F/∂α · σ_α`, counts
    /// against its weight. Without it, tiny forces at slip angles that are mostly error pass
    /// for saturation (seen on the real RAV4 drive: μ 0.1 "valid" on a dry road).
    pub slip_uncertainty: f64,
    /// The part of the slip angle's error that stays after averaging, rad: what the
    /// offset learning leaves of a steering-angle zero error (the rest of
    /// `slip_uncertainty` and the observer's deviation scatter from sample to sample).
    pub slip_bias: f64,
    /// Share of its grip `μ F_z` that a tire carries at the μ a sample gives, below which the
    /// sample is not used. The inverse has a root far past the peak for any small force (the
    /// curve falls towards zero there), but a real tire past its peak still carries most of
    /// its grip: a force of 1 % of the load "explained" by a μ of 0.2 is a slip-angle error
    /// (seen on the real RAV4 drive in right-hand bends, as μ 0.1–0.25 on a dry road).
    pub grip_share_min: f64,
    /// Memory of the mean, s.
    pub memory: f64,
    /// Information (in units of a fully informative sample's) at which confidence reaches half.
    pub information_half: f64,
    /// Time constant of the smoothed excitation, s.
    pub excitation_smoothing: f64,
    /// CUSUM drift and threshold, in standard deviations.
    pub change_drift: f64,
    pub change_threshold: f64,
    /// How long a change the other axle detected restarts this one, s, at its first sample
    /// beyond the drift in the same direction: the time the rear takes to reach the front's
    /// new surface at low speed, and the detection's own delay.
    pub change_shared_for: f64,
    /// Relative error `ε` of the tire model's force at a given slip angle, for the model part
    /// of the uncertainty (`ε μ / ρ`).
    pub mu_model_error: f64,
    /// How far the S-MHE's force trails a changing one, s: a force changing at `Ḟ` is off by
    /// about `τ Ḟ`, an error shared by the samples of a transient.
    pub force_lag: f64,
    /// A sample whose force is off by more than this share of itself from the lag (`τ |Ḟ| >
    /// share |F|`) is not used: in a quick transient the S-MHE force and the slip angle
    /// disagree, and the inverse finds a low μ that explains the disagreement (seen on a
    /// 0.5 Hz sine steer at μ 0.4 as μ 0.15, confidently).
    pub transient_share_max: f64,

    /// How fast the road's μ may drift while nothing is observed: variance per second,
    /// relative to μ².
    pub mu_drift: f64,
    /// Mean distance between changes of the road's friction, m: a new surface, a wet or an
    /// icy patch. `d` metres after the last evidence the road is another one with probability
    /// `1 − exp(−d / road_change_distance)`, and of that one nothing is known but what the car
    /// uses (see [`bounds`]). The drift above is the slow change of one surface; this is the
    /// step to the next, which a random walk cannot cover (from μ 0.3 it took ~18 s to admit
    /// 0.7). The normal drive's road changes every 600–1500 m; shorter is the cautious side.
    pub road_change_distance: f64,
    /// Valid: within this share of the truth with 95 % probability.
    pub valid_error: f64,
    /// Noise of the friction in use, `√(a_x² + a_y²)/g`, in m/s² of acceleration: the
    /// sensors', and what the body's pitch and roll and an unconfigured drag put into it.
    pub used_friction_noise: f64,
}

impl Default for FrictionTuning {
    fn default() -> Self {
        FrictionTuning {
            mu_min: 0.05,
            mu_max: 1.2,
            mu_initial: 0.5,
            force_noise: 250.0,
            model_error: 0.02,
            excitation_min: 0.2,
            nonlinearity_min: 0.05,
            slip_uncertainty: 0.15_f64.to_radians(),
            slip_bias: 0.05_f64.to_radians(),
            grip_share_min: 0.5,
            memory: 0.5,
            information_half: 5.0,
            excitation_smoothing: 0.2,
            change_drift: 1.0,
            change_threshold: 12.0,
            change_shared_for: 0.5,
            mu_model_error: 0.02,
            force_lag: 0.1,
            transient_share_max: 0.15,

            mu_drift: 0.02,
            road_change_distance: 500.0,
            valid_error: 0.10,
            used_friction_noise: 0.3,
        }
    }
}

/// One axle's view of a step.
#[derive(Debug, Clone, Copy)]
pub struct AxleSample {
    pub slip_angle: f64,
    /// Standard deviation of the slip angle from the `V_y` observer, rad.
    pub slip_sigma: f64,
    pub force: f64,
    /// How fast the car's axle forces change (the faster axle's), N/s: the S-MHE's forces
    /// trail a changing force, and its split between the axles trails a changing yaw moment,
    /// so a transient of either axle carries an error the statistics do not show.
    pub force_rate: f64,
    /// The slip-angle error of a transient, rad: while the lateral velocity changes
    /// (`a_y ≠ ω V_x`) the `V_y` observer trails it, and the slip angles with it. Near the
    /// peak of the curve it hardly matters (∂F/∂α ≈ 0); below it, it does.
    pub slip_transient: f64,
    pub load: f64,
    /// The axle's tire model at this step's loads.
    pub terms: AxleTerms,
}

/// What a step of `dt` does to a filter's memory: the information's forgetting factor and the
/// excitation's smoothing factor. Every filter of an estimator steps by the same `dt`, so the
/// estimator computes this once a step and hands it to each (two `exp` calls; a real log's
/// sample period jitters, so no filter could keep it from the step before).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Decay {
    pub dt: f64,
    forget: f64,
    smoothing: f64,
}

impl Decay {
    pub fn new(t: &FrictionTuning, dt: f64) -> Self {
        Decay {
            dt,
            forget: (-dt / t.memory).exp(),
            smoothing: 1.0 - (-dt / t.excitation_smoothing).exp(),
        }
    }

    /// The excitation's smoothing factor over this step.
    pub fn smoothing(&self) -> f64 {
        self.smoothing
    }

    /// This decay if it is of `dt` (a simulated drive's period never changes), else a new one.
    pub fn at(self, t: &FrictionTuning, dt: f64) -> Self {
        if self.dt == dt {
            self
        } else {
            Decay::new(t, dt)
        }
    }
}

/// Smoothed excitation and information with forgetting: the two ingredients of a confidence.
/// Shared by both methods so that their confidences mean the same thing.
#[derive(Debug, Clone, Default)]
pub struct Observability {
    excitation: f64,
    information: f64,
    /// The excitation's smoothing factor of the last step.
    smoothing: f64,
}

impl Observability {
    /// Ages the information by a step and smooths in this step's excitation.
    pub fn advance(&mut self, decay: &Decay, excitation: f64) {
        self.smoothing = decay.smoothing;
        self.information *= decay.forget;
        self.excitation += decay.smoothing * (excitation.clamp(0.0, 1.0) - self.excitation);
    }

    pub fn information(&self) -> f64 {
        self.information
    }

    /// The excitation's smoothing factor of the last [`Observability::advance`].
    fn smoothing(&self) -> f64 {
        self.smoothing
    }

    pub fn add_information(&mut self, weight: f64) {
        self.information += weight;
    }

    /// Confidence in [0, 1]: the smoothed excitation times a saturation of the information,
    /// which reaches half at `information_half` fully informative samples of an axle with
    /// this `load` (one such sample has `|∂F/∂μ| ≈ 0.9·load`).
    pub fn confidence(&self, t: &FrictionTuning, load: f64) -> f64 {
        let unit = (0.9 * load / t.force_noise).powi(2);
        let info = self.information / (unit * t.information_half).max(f64::MIN_POSITIVE);
        let c = self.excitation * info / (1.0 + info);
        if c.is_finite() {
            c.clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// The filter of one axle.
#[derive(Debug, Clone)]
pub struct AxleFriction {
    mu: f64,
    observability: Observability,
    cusum_up: f64,
    cusum_down: f64,
    /// A change of road the other axle detected: its direction (±1) and how much longer it
    /// may restart this axle, s.
    shared_change: Option<(f64, f64)>,
    /// The direction of the change this axle detected at this step (±1), if it did.
    detected: Option<f64>,
    deviation: Deviation,
}

/// How uncertain a μ is (see the module doc): the statistics of its samples and the error
/// they share, at the last sample used, and the road's drift since. Shared by both methods so
/// that their bounds and validity mean the same thing.
#[derive(Debug, Clone)]
pub struct Deviation {
    /// Standard deviation of μ at the last sample used (infinite before one), and the time
    /// since, s.
    evidence_sigma: f64,
    evidence_age: f64,
    /// The recent samples' error that averaging does not remove (model, slip angle, and for
    /// the hierarchical method the S-MHE's lag), as a variance of μ, smoothed over the
    /// excitation's time constant.
    correlated_variance: f64,
}

impl Default for Deviation {
    fn default() -> Self {
        Deviation {
            evidence_sigma: f64::INFINITY,
            evidence_age: 0.0,
            correlated_variance: f64::INFINITY,
        }
    }
}

impl Deviation {
    /// Standard deviation of `mu`: infinite before any sample.
    pub fn sigma(&self, t: &FrictionTuning, mu: f64) -> f64 {
        let drift = t.mu_drift * self.evidence_age * mu * mu;
        (self.evidence_sigma.powi(2) + drift).sqrt()
    }

    /// Seconds since the last sample taken: 0 on a step that took one.
    pub fn evidence_age(&self) -> f64 {
        self.evidence_age
    }

    /// A step of `dt` without a sample.
    pub fn age(&mut self, dt: f64) {
        self.evidence_age += dt;
    }

    /// The deviation just after a sample: the statistics of the mean (from `observability`'s
    /// information), and the error its samples share (`correlated`, this sample's, as a
    /// variance of μ), smoothed so that one lucky sample does not make it small.
    pub fn settle(&mut self, observability: &Observability, correlated: f64) {
        let statistics = 1.0 / observability.information.max(f64::MIN_POSITIVE);
        // The same time constant as the excitation's, which this step's `advance` has
        // already turned into a factor.
        let k = observability.smoothing();
        self.correlated_variance = if self.correlated_variance.is_finite() {
            self.correlated_variance + k * (correlated - self.correlated_variance)
        } else {
            correlated
        };
        self.evidence_sigma = (statistics + self.correlated_variance).sqrt();
        if !self.evidence_sigma.is_finite() {
            self.evidence_sigma = f64::INFINITY;
        }
        self.evidence_age = 0.0;
    }
}

impl AxleFriction {
    pub fn new(tuning: &FrictionTuning) -> Self {
        AxleFriction {
            mu: tuning.mu_initial,
            observability: Observability::default(),
            cusum_up: 0.0,
            cusum_down: 0.0,
            shared_change: None,
            detected: None,
            deviation: Deviation::default(),
        }
    }

    pub fn mu(&self) -> f64 {
        self.mu
    }

    /// Seconds since the last sample taken: 0 on a step that took one.
    pub fn evidence_age(&self) -> f64 {
        self.deviation.evidence_age()
    }

    /// Standard deviation of the estimate (see the module doc): infinite before any sample.
    pub fn sigma(&self, t: &FrictionTuning) -> f64 {
        self.deviation.sigma(t, self.mu)
    }

    /// Confidence in [0, 1]: the observability, lowered while the change detector is
    /// building up evidence that the road changed (the held mean may be stale then).
    pub fn confidence(&self, t: &FrictionTuning, load: f64) -> f64 {
        let suspicion = self.cusum_up.max(self.cusum_down) / t.change_threshold;
        self.observability.confidence(t, load) * (1.0 - suspicion).clamp(0.0, 1.0)
    }

    pub fn step(&mut self, t: &FrictionTuning, s: &AxleSample, dt: f64) {
        let solution = self.is_usable(t, s).then(|| {
            s.terms
                .solve_mu(s.slip_angle, s.force, self.mu, t.mu_min, t.mu_max)
        });
        if let Some(error) = self.take(t, s, &Decay::new(t, dt), solution) {
            let smaller = s.terms.solve_mu_within(
                error.smaller_slip,
                s.force,
                error.start,
                t.mu_min,
                t.mu_max,
                SLIP_ERROR_TOLERANCE,
            );
            self.settle(t, s, &error, &smaller);
        }
    }

    /// [`AxleFriction::step`] of both axles, their inverses solved side by side
    /// ([`AxleTerms::solve_mu_pair`]): the same results, in less time than one after the other.
    pub fn step_both(
        axles: &mut Axles<AxleFriction>,
        t: &FrictionTuning,
        s: &Axles<AxleSample>,
        decay: &Decay,
    ) {
        let dt = decay.dt;
        let (front, rear) = (&mut axles.front, &mut axles.rear);
        let (sf, sr) = (&s.front, &s.rear);
        let wanted = [
            front.is_usable(t, sf).then_some((sf.slip_angle, front.mu)),
            rear.is_usable(t, sr).then_some((sr.slip_angle, rear.mu)),
        ];
        let solutions = solve_axles(t, [sf, sr], wanted, MU_TOLERANCE);
        let errors = [
            front.take(t, sf, decay, solutions[0]),
            rear.take(t, sr, decay, solutions[1]),
        ];
        let wanted = errors.map(|e| e.map(|e| (e.smaller_slip, e.start)));
        let smaller = solve_axles(t, [sf, sr], wanted, SLIP_ERROR_TOLERANCE);
        if let (Some(e), Some(smaller)) = (&errors[0], &smaller[0]) {
            front.settle(t, sf, e, smaller);
        }
        if let (Some(e), Some(smaller)) = (&errors[1], &smaller[1]) {
            rear.settle(t, sr, e, smaller);
        }
        let detected = [front.detected, rear.detected];
        for (to, own, other) in [
            (front, detected[0], detected[1]),
            (rear, detected[1], detected[0]),
        ] {
            // An axle that restarted at this step on its own evidence has nothing to follow.
            to.shared_change = match (other, own, to.shared_change) {
                (Some(direction), None, _) => Some((direction, t.change_shared_for)),
                (None, None, Some((direction, left))) if left > dt => Some((direction, left - dt)),
                _ => None,
            };
        }
    }

    /// The estimator did not step (a gap, a stop, an implausible sample): a change the other
    /// axle detected before it no longer says anything about the road after it.
    pub fn forget_shared_change(&mut self) {
        self.shared_change = None;
    }

    /// The slip angle's deviation: the observer's, the tuning's and a transient's.
    fn slip_sigma(t: &FrictionTuning, s: &AxleSample) -> f64 {
        (s.slip_sigma.powi(2) + t.slip_uncertainty.powi(2) + s.slip_transient.powi(2)).sqrt()
    }

    /// Whether the sample is worth an inverse: a force and slip of the tire's nonlinear
    /// range, not in a quick transient.
    fn is_usable(&self, t: &FrictionTuning, s: &AxleSample) -> bool {
        let quasi_steady =
            t.force_lag * s.force_rate.abs() <= t.transient_share_max * s.force.abs();
        s.load > 0.0
            && quasi_steady
            && s.force.is_finite()
            && s.slip_angle.is_finite()
            && s.terms
                .nonlinearity(shrunk(s.slip_angle, Self::slip_sigma(t, s)), s.force)
                >= t.nonlinearity_min
    }

    /// Takes the sample's inverse (None when it was not usable) into the filter; for an
    /// informative sample, returns the solve that sizes its slip-angle error.
    fn take(
        &mut self,
        t: &FrictionTuning,
        s: &AxleSample,
        decay: &Decay,
        solution: Option<MuSolution>,
    ) -> Option<SlipError> {
        self.detected = None;
        let dt = decay.dt;
        let Some(sol) = solution else {
            self.observability.advance(decay, 0.0);
            self.deviation.age(dt);
            return None;
        };
        let mut excitation = 0.0;
        let sensitivity = sol.point.dfy_dmu;
        // ρ = μ (∂F/∂μ) / F: a ratio of two quantities of the force's sign, so it is the
        // same in a left and a right turn. A sensitivity of the other sign (far past the
        // peak, where the curve changes sign) gives ρ < 0: no excitation.
        let carries_its_grip = s.force.abs() >= t.grip_share_min * sol.mu * s.load;
        if s.force.abs() > 1e-9 && sol.bracketed && carries_its_grip {
            excitation = (sol.mu * sensitivity / s.force).clamp(0.0, 1.0);
        }
        self.observability.advance(decay, excitation);
        if excitation < t.excitation_min {
            self.deviation.age(dt);
            return None;
        }
        let alpha_noise = sol.point.dfy_dalpha * Self::slip_sigma(t, s);
        let weight = sample_weight(t, sensitivity, s.force, alpha_noise);
        self.absorb(t, sol.mu, weight);
        // A slip angle too large by the bias (or by a transient's error, which lasts as
        // long as the transient) puts the sample past the peak, where μ reads F/D: so
        // the μ at the smaller slip angle, not a derivative, says what it costs.
        let slip_error = t.slip_bias.hypot(s.slip_transient);
        let smaller_slip = shrunk(s.slip_angle, slip_error);
        Some(SlipError {
            solution: sol,
            smaller_slip,
            start: sol.start_at_slip_moved_by(smaller_slip - s.slip_angle),
        })
    }

    /// The sample's shared error from the μ at its smaller slip angle (`smaller`), into the
    /// deviation.
    fn settle(&mut self, t: &FrictionTuning, s: &AxleSample, e: &SlipError, smaller: &MuSolution) {
        let sol = &e.solution;
        let lag = t.force_lag * s.force_rate;
        let slip_part = if smaller.bracketed {
            smaller.mu - sol.mu
        } else {
            t.mu_max - sol.mu
        };
        let correlated = ((t.mu_model_error * s.force).powi(2) + lag * lag)
            / sol.point.dfy_dmu.powi(2)
            + slip_part.powi(2);
        self.deviation.settle(&self.observability, correlated);
    }

    fn absorb(&mut self, t: &FrictionTuning, sample: f64, weight: f64) {
        let info = &mut self.observability.information;
        if *info > 0.0 {
            let variance = 1.0 / weight + 1.0 / *info;
            let z = (sample - self.mu) / variance.sqrt();
            self.cusum_up = (self.cusum_up + z - t.change_drift).max(0.0);
            self.cusum_down = (self.cusum_down - z - t.change_drift).max(0.0);
            let own = if self.cusum_up > t.change_threshold {
                Some(1.0)
            } else if self.cusum_down > t.change_threshold {
                Some(-1.0)
            } else {
                None
            };
            let shared = self
                .shared_change
                .filter(|&(direction, _)| z * direction > t.change_drift);
            if own.is_some() || shared.is_some() {
                // The road changed: forget the old mean.
                *info = 0.0;
                self.cusum_up = 0.0;
                self.cusum_down = 0.0;
                self.shared_change = None;
                // Its own detection, if the other axle's did not already explain it: a
                // change both see restarts each once.
                self.detected = own.filter(|_| shared.is_none());
            }
        }
        *info += weight;
        self.mu += weight / *info * (sample - self.mu);
    }
}

/// The inverses the axles want (`wanted`: a slip angle and a start in μ, or None), to
/// `tolerance`: side by side when both want one ([`AxleTerms::solve_mu_pair`]), which gives
/// each what it would get alone.
fn solve_axles(
    t: &FrictionTuning,
    s: [&AxleSample; 2],
    wanted: [Option<(f64, f64)>; 2],
    tolerance: f64,
) -> [Option<MuSolution>; 2] {
    if let [
        Some((slip_front, start_front)),
        Some((slip_rear, start_rear)),
    ] = wanted
    {
        return AxleTerms::solve_mu_pair(
            [&s[0].terms, &s[1].terms],
            [slip_front, slip_rear],
            [s[0].force, s[1].force],
            [start_front, start_rear],
            t.mu_min,
            t.mu_max,
            tolerance,
        )
        .map(Some);
    }
    std::array::from_fn(|i| {
        wanted[i].map(|(slip, start)| {
            s[i].terms
                .solve_mu_within(slip, s[i].force, start, t.mu_min, t.mu_max, tolerance)
        })
    })
}

/// The μ at a slip angle smaller by the slip's bias only sizes an error: a thousandth of μ
/// is close enough.
const SLIP_ERROR_TOLERANCE: f64 = 1e-3;

/// What an informative sample asks of the inverse to size its slip-angle error.
#[derive(Debug, Clone, Copy)]
struct SlipError {
    /// The sample's own inverse.
    solution: MuSolution,
    /// Its slip angle less the bias, and a start for the μ there.
    smaller_slip: f64,
    start: f64,
}

/// Information of one sample: `(∂F/∂μ)² / (σ_F² + (ε F)² + (∂F/∂α σ_α)²)`, the inverse
/// variance of the μ it gives under force noise `σ_F`, relative model error `ε` and slip-angle
/// uncertainty `σ_α`.
pub fn sample_weight(t: &FrictionTuning, sensitivity: f64, force: f64, alpha_noise: f64) -> f64 {
    sensitivity.powi(2)
        / (t.force_noise.powi(2) + (t.model_error * force).powi(2) + alpha_noise.powi(2))
}

/// A slip angle made smaller in magnitude by `sigma` (towards zero, not past it).
pub fn shrunk(alpha: f64, sigma: f64) -> f64 {
    alpha.signum() * (alpha.abs() - sigma).max(0.0)
}

/// A 5 % lower and a 5 % upper bound of μ, in the sense of COVESA VSS
/// `Vehicle.ADAS.ESC.RoadFriction.{LowerBound, UpperBound}`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    pub lower: f64,
    pub upper: f64,
}

/// One-sided 95 % quantile of a normal distribution: 5 % below `μ − zσ`, 5 % above `μ + zσ`.
const Z_ONE_SIDED_5: f64 = 1.645;
/// Two-sided 95 %: what "valid" asks for.
const Z_TWO_SIDED_5: f64 = 1.96;

/// The friction the tires carry now: `√(a_x² + a_y²)/g` less `z` times its noise.
pub fn used_friction(t: &FrictionTuning, ax: f64, ay: f64) -> f64 {
    let used = ax.hypot(ay) - Z_ONE_SIDED_5 * t.used_friction_noise;
    (used / super::vehicle::GRAVITY).max(0.0)
}

/// The probability that the road changed in `distance` metres without evidence.
pub fn road_change_probability(t: &FrictionTuning, distance: f64) -> f64 {
    let p = 1.0 - (-distance.max(0.0) / t.road_change_distance).exp();
    if p.is_finite() { p } else { 1.0 }
}

/// The bounds of a most probable `mu` with deviation `sigma`, when the car uses `used` of its
/// friction and the road may have changed since the evidence with probability `changed`:
/// μ is normal about `mu` with probability `1 − changed`, and uniform on `[used, μ_max]`
/// (a new road, of which only the car's use is known) with probability `changed`. Never below
/// `used`, never above the search range; an infinite deviation gives `[used, μ_max]`, all that
/// is known without excitation. `near`, the last step's bounds, only speeds the search up.
pub fn bounds(
    t: &FrictionTuning,
    mu: f64,
    sigma: f64,
    used: f64,
    changed: f64,
    near: Option<Bounds>,
) -> Bounds {
    let floor = used.max(0.0).min(t.mu_max);
    let unknown = Bounds {
        lower: floor,
        upper: t.mu_max,
    };
    if !(mu.is_finite() && sigma.is_finite() && sigma >= 0.0) {
        return unknown;
    }
    let changed = changed.clamp(0.0, 1.0);
    let normal_lower = mu - Z_ONE_SIDED_5 * sigma;
    let normal_upper = mu + Z_ONE_SIDED_5 * sigma;
    // Below 10⁻⁴ a change moves the bounds by less than 10⁻⁴ of μ.
    let (lower, upper) = if changed < 1e-4 || sigma == 0.0 || t.mu_max - floor <= 0.0 {
        (normal_lower, normal_upper)
    } else {
        let same = 1.0 - changed;
        let new_density = changed / (t.mu_max - floor);
        // P(μ > u) and P(μ < l) of the mixture, with their derivatives; both tails are
        // monotone, so a safeguarded Newton search finds the 5 % points.
        let above = |u: f64| {
            let z = (u - mu) / sigma;
            (
                same * normal_tail(z) + new_density * (t.mu_max - u).max(0.0),
                -same * normal_density(z) / sigma - new_density,
            )
        };
        let below = |l: f64| {
            let z = (l - mu) / sigma;
            (
                same * normal_tail(-z) + new_density * (l - floor).max(0.0),
                same * normal_density(z) / sigma + new_density,
            )
        };
        // Start at the last step's bounds, which move little from step to step, or where the
        // larger of the two parts alone leaves 5 %: the search then takes one to three steps.
        let uniform_share = TAIL / new_density;
        let start = near.unwrap_or(Bounds {
            lower: normal_lower.min(floor + uniform_share),
            upper: normal_upper.max(t.mu_max - uniform_share),
        });
        (
            tail_point(below, Tail::Rising, floor, t.mu_max, start.lower),
            tail_point(above, Tail::Falling, floor, t.mu_max, start.upper),
        )
    };
    let lower = lower.max(floor).min(t.mu_max);
    let upper = upper.min(t.mu_max).max(lower);
    if lower.is_finite() && upper.is_finite() {
        Bounds { lower, upper }
    } else {
        unknown
    }
}

/// `P(Z > z)` of a standard normal `Z`.
fn normal_tail(z: f64) -> f64 {
    0.5 * libm::erfc(z / std::f64::consts::SQRT_2)
}

/// The standard normal density.
fn normal_density(z: f64) -> f64 {
    const INV_SQRT_2PI: f64 = 0.398_942_280_401_432_7;
    INV_SQRT_2PI * (-0.5 * z * z).exp()
}

/// The probability each bound leaves outside.
const TAIL: f64 = 0.05;

/// Which way a tail probability goes as its bound moves up.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Tail {
    Rising,
    Falling,
}

/// Where a monotone tail probability `tail` (with its derivative) crosses 5 % in `[lo, hi]`,
/// searched from `start` by Newton's steps kept inside a shrinking bracket: to 10⁻⁴ in
/// probability or in μ (the wire carries 10⁻³). If it does not cross inside, the search ends
/// at the end where the tail is nearest 5 %.
fn tail_point(
    tail: impl Fn(f64) -> (f64, f64),
    direction: Tail,
    mut lo: f64,
    mut hi: f64,
    start: f64,
) -> f64 {
    let mut x = start.clamp(lo, hi);
    for _ in 0..60 {
        let (p, slope) = tail(x);
        let excess = p - TAIL;
        if excess.abs() < 1e-4 || hi - lo < 1e-4 {
            break;
        }
        if (excess > 0.0) == (direction == Tail::Rising) {
            hi = x;
        } else {
            lo = x;
        }
        let newton = x - excess / slope;
        x = if newton > lo && newton < hi {
            newton
        } else {
            0.5 * (lo + hi)
        };
    }
    x
}

/// Valid: `mu` within `valid_error` of the truth with 95 % probability.
pub fn is_valid(t: &FrictionTuning, mu: f64, sigma: f64) -> bool {
    Z_TWO_SIDED_5 * sigma <= t.valid_error * mu
}

/// The fused deviation: load- and confidence-weighted like [`fuse`], not averaged down (the
/// axles share the tire model's error); an axle without evidence does not count.
pub fn fuse_sigma(sigma: Axles<f64>, load: Axles<f64>, confidence: Axles<f64>) -> f64 {
    // Each axle's weight and weighted deviation; an axle without evidence has neither
    // (its weight times its infinite deviation would be NaN).
    let parts = load
        .zip(confidence)
        .zip(sigma)
        .map(|((load, confidence), sigma)| {
            if sigma.is_finite() {
                (load * confidence, load * confidence * sigma)
            } else {
                (0.0, 0.0)
            }
        });
    let total = parts.front.0 + parts.rear.0;
    if total > 1e-9 && total.is_finite() {
        (parts.front.1 + parts.rear.1) / total
    } else {
        sigma.front.min(sigma.rear)
    }
}

/// Load fusion (Eq. 32), with each axle's load weighted by its confidence so that an axle that
/// is not excited does not drag the fused value. With both axles fully confident it is Eq. 32.
pub fn fuse(mu: Axles<f64>, load: Axles<f64>, confidence: Axles<f64>, held: f64) -> f64 {
    let w = load
        .zip(confidence)
        .map(|(load, confidence)| load * confidence);
    let total = w.front + w.rear;
    if total > 1e-9 && total.is_finite() {
        (w.front * mu.front + w.rear * mu.rear) / total
    } else {
        held
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::tire::{TireParams, axle_force};

    const DEG: f64 = std::f64::consts::PI / 180.0;

    fn run(alpha_deg: f64, mu: f64, steps: usize) -> (AxleFriction, f64) {
        let tire = TireParams::default();
        let t = FrictionTuning::default();
        let mut f = AxleFriction::new(&t);
        let load = 6000.0;
        let force = axle_force(&tire, alpha_deg * DEG, mu, load).fy;
        let terms = AxleTerms::new(&tire, load, 0.0);
        for _ in 0..steps {
            f.step(
                &t,
                &AxleSample {
                    slip_angle: alpha_deg * DEG,
                    slip_sigma: 0.0,
                    force,
                    force_rate: 0.0,
                    slip_transient: 0.0,
                    load,
                    terms,
                },
                0.01,
            );
        }
        let c = f.confidence(&t, load);
        (f, c)
    }

    #[test]
    fn saturated_axle_converges_and_is_confident_in_either_direction() {
        // −3° is a left turn's front slip (positive force), +3° a right turn's.
        for alpha_deg in [-3.0, 3.0] {
            let (f, c) = run(alpha_deg, 0.4, 200);
            assert!((f.mu() - 0.4).abs() < 1e-6, "{alpha_deg}: {}", f.mu());
            assert!(c > 0.8, "{alpha_deg}: {c}");
        }
    }

    #[test]
    fn a_small_force_far_past_the_peak_is_not_taken_for_low_friction() {
        // The falling side of the curve reproduces any small force at some low μ; a tire
        // carrying 1 % of its load at 5° of slip is a slip-angle error, not ice.
        let tire = TireParams::default();
        let t = FrictionTuning::default();
        let mut f = AxleFriction::new(&t);
        let load = 6000.0;
        for alpha_deg in [-5.0, 5.0] {
            let sample = AxleSample {
                slip_angle: alpha_deg * DEG,
                slip_sigma: 0.0,
                force: -alpha_deg.signum() * 0.01 * load,
                force_rate: 0.0,
                slip_transient: 0.0,
                load,
                terms: AxleTerms::new(&tire, load, 0.0),
            };
            for _ in 0..200 {
                f.step(&t, &sample, 0.01);
            }
            assert_eq!(f.mu(), t.mu_initial, "{alpha_deg}");
            assert!(f.confidence(&t, load) < 0.01, "{alpha_deg}");
        }
    }

    #[test]
    fn both_axles_side_by_side_step_as_each_alone() {
        // A front past its peak and a rear below it, then one of them linear (solved alone
        // in the side-by-side step), with a transient that makes the slip-error solves differ.
        let tire = TireParams::default();
        let t = FrictionTuning::default();
        let sample = |alpha_deg: f64, load: f64, mu: f64| AxleSample {
            slip_angle: alpha_deg * DEG,
            slip_sigma: 0.001,
            force: axle_force(&tire, alpha_deg * DEG, mu, load).fy,
            force_rate: 500.0,
            slip_transient: 0.002,
            load,
            terms: AxleTerms::new(&tire, load, 300.0).with_longitudinal(400.0),
        };
        let mut alone = Axles::both(AxleFriction::new(&t));
        let mut paired = alone.clone();
        for i in 0..300 {
            let mu = if i < 150 { 0.4 } else { 0.7 };
            let rear_deg = if i % 50 < 10 { -0.05 } else { -2.4 };
            let s = Axles::new(sample(-3.5, 6000.0, mu), sample(rear_deg, 4500.0, mu));
            alone.front.step(&t, &s.front, 0.01);
            alone.rear.step(&t, &s.rear, 0.01);
            AxleFriction::step_both(&mut paired, &t, &s, &Decay::new(&t, 0.01));
            for axle in crate::estimator::Axle::BOTH {
                let (a, p) = (&alone[axle], &paired[axle]);
                assert_eq!(a.mu(), p.mu(), "{i} {axle:?}");
                assert_eq!(a.sigma(&t), p.sigma(&t), "{i} {axle:?}");
                assert_eq!(a.confidence(&t, 5000.0), p.confidence(&t, 5000.0));
            }
        }
        assert!(
            (alone.front.mu() - 0.7).abs() < 0.01,
            "{}",
            alone.front.mu()
        );
        assert!(alone.rear.sigma(&t).is_finite());
    }

    #[test]
    fn linear_range_holds_and_is_not_confident() {
        let (f, c) = run(-0.05, 0.4, 200);
        assert_eq!(f.mu(), FrictionTuning::default().mu_initial);
        assert!(c < 0.1, "{c}");
    }

    #[test]
    fn garbage_input_never_gives_nan() {
        let tire = TireParams::default();
        let t = FrictionTuning::default();
        let mut f = AxleFriction::new(&t);
        for (a, fy, fz) in [
            (f64::NAN, 1.0, 1.0),
            (0.1, f64::INFINITY, 5000.0),
            (0.0, 0.0, 0.0),
            (1e9, -1e9, 5000.0),
            (-0.05, 1e5, -3.0),
        ] {
            let terms = AxleTerms::new(&tire, fz, 0.0);
            let sample = AxleSample {
                slip_angle: a,
                slip_sigma: f64::NAN,
                force: fy,
                force_rate: fy,
                slip_transient: a,
                load: fz,
                terms,
            };
            f.step(&t, &sample, 0.01);
            assert!(f.mu().is_finite());
            assert!(f.confidence(&t, 5000.0).is_finite());
        }
    }

    /// An axle without evidence (infinite deviation, no confidence) leaves the other's: the
    /// bounds come down on one axle's samples (they stayed at the top of the range, a NaN,
    /// until both axles had one).
    #[test]
    fn an_axle_without_evidence_leaves_the_others_deviation() {
        let load = Axles::new(5000.0, 4000.0);
        // Its deviation, not its confidence, takes it out.
        for (sigma, confidence, expected) in [
            (Axles::new(0.03, f64::INFINITY), Axles::new(0.6, 0.0), 0.03),
            (Axles::new(f64::INFINITY, 0.02), Axles::new(0.0, 0.4), 0.02),
            (Axles::new(0.03, f64::INFINITY), Axles::new(0.6, 0.3), 0.03),
        ] {
            let fused = fuse_sigma(sigma, load, confidence);
            assert!((fused - expected).abs() < 1e-15, "{fused}");
        }
        let both = fuse_sigma(Axles::new(0.03, 0.02), load, Axles::new(0.5, 0.5));
        assert!((both - (5000.0 * 0.03 + 4000.0 * 0.02) / 9000.0).abs() < 1e-15);
        let none = Axles::both(f64::INFINITY);
        assert_eq!(fuse_sigma(none, load, Axles::both(0.0)), f64::INFINITY);
    }

    /// The bounds' claim, checked by drawing from the belief they describe: 5 % of the draws
    /// below the lower and 5 % above the upper bound, with and without a road change.
    #[test]
    fn bounds_leave_five_percent_on_each_side_of_the_belief() {
        use rand::{Rng, SeedableRng};
        use rand_chacha::ChaCha8Rng;
        use rand_distr::{Distribution, Normal};
        let t = FrictionTuning::default();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for (mu, sigma, used, changed) in [
            (0.4, 0.03, 0.2, 0.0),
            (0.4, 0.03, 0.2, 0.02),
            (0.3, 0.05, 0.1, 0.2),
            (0.8, 0.08, 0.3, 0.5),
            (0.25, 0.02, 0.0, 0.9),
        ] {
            let b = bounds(&t, mu, sigma, used, changed, None);
            let normal = Normal::new(mu, sigma).unwrap();
            let n = 400_000;
            let (mut below, mut above) = (0, 0);
            for _ in 0..n {
                let x = if rng.random_bool(changed) {
                    rng.random_range(used..t.mu_max)
                } else {
                    normal.sample(&mut rng)
                };
                below += usize::from(x < b.lower);
                above += usize::from(x > b.upper);
            }
            let (below, above) = (below as f64 / n as f64, above as f64 / n as f64);
            let case = format!("{mu} ± {sigma}, used {used}, changed {changed}: {b:?}");
            assert!((below - 0.05).abs() < 0.002, "{case}: {below} below");
            assert!((above - 0.05).abs() < 0.002, "{case}: {above} above");
        }
    }

    #[test]
    fn without_a_road_change_the_bounds_are_the_normal_quantiles() {
        let t = FrictionTuning::default();
        let b = bounds(&t, 0.5, 0.04, 0.2, 0.0, None);
        assert_eq!(b.lower, 0.5 - Z_ONE_SIDED_5 * 0.04);
        assert_eq!(b.upper, 0.5 + Z_ONE_SIDED_5 * 0.04);
        // Never below what the car uses, never above the range; nothing known: all of it.
        assert_eq!(bounds(&t, 0.5, 0.04, 0.6, 0.0, None).lower, 0.6);
        assert_eq!(bounds(&t, 1.19, 0.1, 0.2, 0.0, None).upper, t.mu_max);
        let unknown = bounds(&t, 0.5, f64::INFINITY, 0.3, 0.0, None);
        assert_eq!((unknown.lower, unknown.upper), (0.3, t.mu_max));
    }

    #[test]
    fn the_bounds_open_as_the_road_may_have_changed() {
        let t = FrictionTuning::default();
        let mut last = bounds(&t, 0.3, 0.02, 0.0, 0.0, None);
        for metres in [50.0, 200.0, 500.0, 2000.0, 10_000.0] {
            let changed = road_change_probability(&t, metres);
            let b = bounds(&t, 0.3, 0.02, 0.0, changed, None);
            // Started from the last bounds, the same to the search's tolerance.
            let near = bounds(&t, 0.3, 0.02, 0.0, changed, Some(last));
            assert!((near.upper - b.upper).abs() < 1e-3 && (near.lower - b.lower).abs() < 1e-3);
            assert!(
                b.upper > last.upper && b.lower < last.lower,
                "{metres} m: {b:?}"
            );
            last = b;
        }
        // Far enough, only the uniform belief is left: its 5 % points.
        let range = t.mu_max;
        assert!((last.upper - 0.95 * range).abs() < 1e-3, "{last:?}");
        assert!((last.lower - 0.05 * range).abs() < 1e-3, "{last:?}");
    }

    #[test]
    fn fusion_is_eq32_when_both_confident() {
        let (mu, load) = (Axles::new(0.3, 0.5), Axles::new(6000.0, 4000.0));
        let m = fuse(mu, load, Axles::both(1.0), 0.0);
        assert!((m - (0.6 * 0.3 + 0.4 * 0.5)).abs() < 1e-12);
        assert_eq!(fuse(mu, load, Axles::both(0.0), 0.7), 0.7);
    }
}
