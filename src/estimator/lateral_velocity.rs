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
//!   the Jacobian `[∂F/∂α / V_x, ∂F/∂μ]` and a noise of force noise, relative model error and
//!   the S-MHE's lag behind a changing force (`τ Ḟ`); one axle after the other, and the
//!   covariance in Joseph form, which stays symmetric and positive semi-definite under
//!   round-off and for any gain.
//!
//! In the linear range `∂F/∂μ ≈ 0`: μ is not observed and the cornering stiffness alone pins
//! `V_y`; there only `V_y` is corrected (the gain's μ row is scaled to zero), and μ is held. Why not
//! let the filter's tiny `∂F/∂μ` decide: any error of `V_y` makes the model's force larger
//! than the measured one, which `∂F/∂μ` (of the force's sign) turns into a lower μ, whatever
//! the error's sign. A bias out of zero-mean noise: with the sensors' noise μ walked from
//! 0.6 to its floor 0.05 in 5 s of straight road, and the next curve began on a saturated
//! model; at a curve's exit, where the S-MHE's forces are 1–2 % off for a second, both
//! states walked along the ridge where a larger slip at a lower μ gives the same forces
//! (`V_y` 0.06–0.09 m/s out, μ from 0.8 to 0.13, even with ideal sensors; fed the true
//! forces, the same filter stays within 0.007 m/s). So μ is corrected by an axle only when
//! it carries [`LateralVelocityTuning::mu_use_min`] of its load, and then either is excited
//! at the filter's μ ([`LateralVelocityTuning::mu_excitation_min`]; the μ gain ramps in from
//! half to one and a half times it, as a hard gate would turn the tire's own asymmetry,
//! p_Ey3, into a left/right difference) or has a force far from anything the model at that
//! μ gives ([`LateralVelocityTuning::mu_innovation_min`]): a μ held far too high keeps the
//! model linear, and without that escape it would stay. (On a road whose μ is below
//! `mu_use_min` no axle carries that share, and the observer's μ stays where it was.)
//! The filter's μ is an internal state of the observer; the estimate the methods report is
//! still their own (the inverse tire model, or the MHE).
//!
//! **A bank the kinematics miss.** On a road banked by φ the accelerometer reads the tires'
//! force, `g sin φ` short of a turn into the bank, and the kinematics drift at that rate
//! (0.59 m/s² on 6 %), which the offsets learnt on straights hold only where the bank was
//! already there.
//! A fixed process noise of `V_y` then trusts a drifting prediction: the corrections, pulling
//! `V_y` back at the bank's rate, were too weak, the observer's μ took up the rest along the
//! ridge above, and a curve banked 6 % into the turn read μ 0.4 as 0.67, valid. So the
//! filter watches its own corrections: the rate at which they move `V_y`, smoothed over
//! [`LateralVelocityTuning::drift_smoothing`], is what the kinematics leave unexplained, and
//! beyond [`LateralVelocityTuning::drift_free`] it grows the variance of `V_y` as an unknown
//! acceleration of that size would over [`LateralVelocityTuning::drift_memory`] (an
//! innovation-based adaptive process noise). `V_y` then follows the tires, and its larger
//! deviation reaches the friction filter through the slip angles' noise. The first correction
//! after a start, and the corrections of the first `drift_smoothing` seconds after a restart,
//! which pull `V_y` from its guess to the tires', are not counted; a restart holds the drift,
//! faded over the gap.
//! On level roads the availability figures moved by at most 0.1 point (README). Why not
//! learn the bank as a state: a third state, a random walk in the kinematics, learnt the tire
//! model's own mismatch in S-bends as well, and the truth was above the upper bound 7.4 % of
//! the normal drive instead of 0.7 % (README, "Banked and sloped roads").

use nalgebra::{Matrix2, RowVector2, Vector2};

use super::axles::{Axle, Axles};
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
    /// How far the S-MHE's force trails a changing one, s: a force changing at `Ḟ` is off
    /// by about `τ Ḟ` (the faster axle's rate counts for both: the S-MHE's split trails a
    /// changing yaw moment), and that error joins the force noise.
    pub force_lag: f64,
    /// Time constant of the smoothed force rate, s: long against the S-MHE's step-to-step
    /// noise, short against a steering transient.
    pub force_rate_smoothing: f64,
    /// Excitation `ρ = μ ∂F/∂μ / F` at the filter's state at which an axle's μ gain is
    /// half: it ramps from 0 at half this to 1 at one and a half times it (see the module
    /// doc)...
    pub mu_excitation_min: f64,
    /// ...unless its innovation exceeds this many standard deviations: the model at the
    /// filter's μ cannot explain the force at all (a road much slipperier than the μ held,
    /// whose linear model pins `V_y` where no μ update would start).
    pub mu_innovation_min: f64,
    /// Share of its load an axle must carry before it corrects μ at all: below it the tire
    /// says nothing about any friction above that share, and the noise decides.
    pub mu_use_min: f64,
    /// Standard deviation of `V_y` at a restart, m/s. Mid-turn the side slip is unknown, up
    /// to what a turn at the limit has (3–4° at 20 m/s: about 1 m/s). With the start's
    /// 0.1 m/s the observer trusted its restarted `V_y` of zero, and the MHE, refitting its
    /// window from slip angles that small, was valid 10–12 % high 0.1–0.2 s after the inputs
    /// returned, on 6 of 12 random gaps (`tests/gaps.rs`).
    pub vy_restart_uncertainty: f64,
    /// Time constant of the smoothed rate at which the corrections move `V_y`, s: long
    /// against the noise of single corrections, short against a bank met in a curve's entry.
    pub drift_smoothing: f64,
    /// The smoothed correction rate that costs nothing, m/s²: room for a level road's tire
    /// model mismatch and the S-MHE's lag, set on the availability drives (at 0.03 the MHE's
    /// mu-steps mirror images part by 2.6 points; at 0.045 the hatchback runs off a curve
    /// banked 6 % into the turn: README, "Banked and sloped roads").
    pub drift_free: f64,
    /// Beyond `drift_free`, the smoothed correction rate `c` adds
    /// `(|c| − drift_free)² · drift_memory` to the density of `V_y`'s random walk, (m/s)²/s:
    /// an unknown acceleration of that size, over this many seconds, s.
    pub drift_memory: f64,
    /// The largest smoothed correction rate counted, m/s²: a 10 % bank's `g sin φ`.
    pub drift_max: f64,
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
            force_lag: 0.1,
            force_rate_smoothing: 0.2,
            mu_excitation_min: 0.2,
            mu_innovation_min: 5.0,
            mu_use_min: 0.1,
            vy_restart_uncertainty: 1.0,
            drift_smoothing: 1.0,
            drift_free: 0.04,
            drift_memory: 4.0,
            drift_max: 1.0,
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
    /// The state `[V_y, μ]` (indices `VY`, `MU`).
    x: Vector2<f64>,
    /// Its covariance.
    p: Matrix2<f64>,
    /// The last step's forces and their smoothed rate of change, N/s; the last `dt`, s.
    previous_forces: Option<Axles<f64>>,
    force_rate: Axles<f64>,
    dt: f64,
    /// The smoothed rate at which the corrections move `V_y`, m/s².
    drift: f64,
    /// Seconds of corrections left, after a restart, that settle `V_y` and are not counted
    /// in `drift`.
    settling: f64,
}

/// Where the state keeps `V_y`, m/s.
const VY: usize = 0;
/// Where the state keeps the road friction.
const MU: usize = 1;

/// What the correction needs about one step.
#[derive(Debug, Clone, Copy)]
pub struct CorrectionInput {
    pub speed: f64,
    pub yaw_rate: f64,
    pub steer: f64,
    /// S-MHE axle forces, N.
    pub forces: Axles<f64>,
    /// The tire models at this step's loads.
    pub terms: Axles<AxleTerms>,
    /// The axle loads, N.
    pub loads: Axles<f64>,
}

impl LateralVelocityObserver {
    pub fn new(tuning: LateralVelocityTuning) -> Self {
        let mut o = LateralVelocityObserver {
            tuning,
            x: Vector2::zeros(),
            p: Matrix2::zeros(),
            previous_forces: None,
            force_rate: Axles::default(),
            dt: 0.0,
            drift: 0.0,
            settling: 0.0,
        };
        o.reset();
        o
    }

    pub fn vy(&self) -> f64 {
        self.x[VY]
    }

    /// Standard deviation of `V_y`, m/s.
    pub fn vy_sigma(&self) -> f64 {
        self.p[(VY, VY)].max(0.0).sqrt()
    }

    /// The observer's own road friction state.
    pub fn mu(&self) -> f64 {
        self.x[MU]
    }

    /// The smoothed rate at which the corrections move `V_y`, m/s²: what the kinematics
    /// leave unexplained (a bank's `g sin φ`, in a steady turn).
    pub fn drift(&self) -> f64 {
        self.drift
    }

    /// The smoothed correction rate beyond [`LateralVelocityTuning::drift_free`], m/s².
    pub fn unexplained(&self) -> f64 {
        (self.drift.abs() - self.tuning.drift_free).max(0.0)
    }

    /// `V_y` by the kinematics, with a variance that grows faster while the corrections
    /// have to pull it back (see the module doc); μ as a random walk whose variance is
    /// capped at the prior's.
    pub fn predict(&mut self, ay: f64, yaw_rate: f64, speed: f64, dt: f64) {
        let t = &self.tuning;
        self.dt = dt;
        self.x[VY] += dt * (ay - yaw_rate * speed);
        let density = t.process_noise.powi(2) + self.unexplained().powi(2) * t.drift_memory;
        self.p[(VY, VY)] += density * dt;
        self.p[(MU, MU)] =
            (self.p[(MU, MU)] + t.mu_process_noise.powi(2) * dt).min(t.mu_uncertainty.powi(2));
    }

    /// One scalar update per axle, front first; the rear's slip angle uses the `V_y` the
    /// front's update left.
    pub fn correct(&mut self, vehicle: &VehicleParams, m: &CorrectionInput) {
        let t = self.tuning;
        let speed = m.speed.max(1.0);
        // The first correction after a start, and those of the first `drift_smoothing`
        // seconds after a restart (from a `V_y` as unknown as a turn's), pull `V_y` from its
        // guess to the tires': a settling, not an unexplained acceleration (counted after a
        // restart, they held the estimate invalid for up to 1.5 s after a gap mid-turn).
        let settling = self.previous_forces.is_none() || self.settling > 0.0;
        self.settling = (self.settling - self.dt).max(0.0);
        let previous = self.previous_forces.replace(m.forces).unwrap_or(m.forces);
        if self.dt > 0.0 {
            let k = self.dt / (t.force_rate_smoothing + self.dt);
            for axle in Axle::BOTH {
                let rate = (m.forces[axle] - previous[axle]) / self.dt;
                self.force_rate[axle] += k * (rate - self.force_rate[axle]);
            }
        }
        let lag = t.force_lag * self.force_rate.front.abs().max(self.force_rate.rear.abs());
        let predicted_vy = self.x[VY];
        for axle in Axle::BOTH {
            let alpha = vehicle.slip_angles(speed, self.x[VY], m.yaw_rate, m.steer)[axle];
            let model = m.terms[axle].force(alpha, self.x[MU]);
            let h = RowVector2::new(model.dfy_dalpha / speed, model.dfy_dmu);
            let r = t.force_noise.powi(2) + (t.model_error * model.fy).powi(2) + lag * lag;
            let s = (h * self.p * h.transpose())[0] + r;
            if !(s.is_finite() && s > 0.0) {
                continue;
            }
            let mut k = self.p * h.transpose() / s;
            let innovation = m.forces[axle] - model.fy;
            // A model force of exactly 0 (no slip) has no excitation, not a NaN gain.
            let excitation = if model.fy.abs() > 1e-9 {
                self.x[MU] * model.dfy_dmu / model.fy
            } else {
                0.0
            };
            let surprising = innovation.abs() >= t.mu_innovation_min * s.sqrt();
            let loaded = m.forces[axle].abs() >= t.mu_use_min * m.loads[axle];
            // A soft gate: a hard one at the tire's excitation turns the tire's own asymmetry
            // (p_Ey3) into a left/right difference of the filter's behaviour.
            let use_mu = if !loaded {
                0.0
            } else if surprising {
                1.0
            } else {
                ((excitation - 0.5 * t.mu_excitation_min) / t.mu_excitation_min).clamp(0.0, 1.0)
            };
            k[MU] *= use_mu;

            self.x += k * innovation;
            self.x[MU] = self.x[MU].clamp(t.mu_min, t.mu_max);
            // Joseph form: symmetric and positive semi-definite whatever the round-off, and
            // right for any gain (also one whose μ row is zeroed).
            let i_kh = Matrix2::identity() - k * h;
            self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        }
        if self.dt > 0.0 && !settling {
            let rate = (self.x[VY] - predicted_vy) / self.dt;
            self.drift += self.dt / (t.drift_smoothing + self.dt) * (rate - self.drift);
            self.drift = self.drift.clamp(-t.drift_max, t.drift_max);
        }
        let finite = (self.x.iter().chain(self.p.iter()))
            .chain([&self.drift])
            .all(|x| x.is_finite());
        if !finite || self.p[(VY, VY)] < 0.0 || self.p[(MU, MU)] < 0.0 {
            self.reset();
        }
    }

    /// Starts again after `elapsed` s without a step (a gap in the input, a stop; infinite
    /// when unknown): `V_y` from zero, as at the start but as unknown as a turn's (see
    /// [`LateralVelocityTuning::vy_restart_uncertainty`]), and the road keeps its μ, whose
    /// variance has grown by the random walk over the gap, up to the initial uncertainty.
    /// Forgetting μ too sends the filter, restarted in a turn, back along the ridge where a
    /// larger slip at a lower μ gives the same forces, from its initial μ: after a 1 s gap at
    /// the limit of a μ 0.4 turn it took 1.4–2.3 s to be valid again, and on one replay of a
    /// VM's bus it settled at 0.5 (the front axle's estimate with it). The drift is held
    /// through the settling that follows, as what made it (a bank, an accelerometer that
    /// reads gravity) most likely still is, but fades over the gap with `drift_memory`: after
    /// a stop the road is another.
    pub fn restart(&mut self, elapsed: f64) {
        let t = &self.tuning;
        let mu = self.x[MU];
        let drift = self.drift * (-elapsed.max(0.0) / t.drift_memory).exp();
        let grown = self.p[(MU, MU)] + t.mu_process_noise.powi(2) * elapsed.max(0.0);
        let mu_variance = grown.min(t.mu_uncertainty.powi(2));
        self.reset();
        self.x[MU] = mu;
        self.p[(MU, MU)] = mu_variance;
        self.p[(VY, VY)] = self.tuning.vy_restart_uncertainty.powi(2);
        self.drift = drift;
        self.settling = self.tuning.drift_smoothing;
    }

    /// Forgets the state: at the start, and after a fault.
    pub fn reset(&mut self) {
        self.x = Vector2::new(0.0, self.tuning.mu_initial);
        self.p = Matrix2::from_diagonal(&Vector2::new(0.01, self.tuning.mu_uncertainty.powi(2)));
        self.previous_forces = None;
        self.force_rate = Axles::default();
        self.drift = 0.0;
        self.settling = 0.0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::tire::TireParams;
    use crate::estimator::vehicle::GRAVITY;

    #[test]
    fn a_restart_keeps_mu_with_the_random_walk_of_the_gap_and_forgets_vy() {
        let tuning = LateralVelocityTuning::default();
        let mut o = LateralVelocityObserver::new(tuning);
        o.x = Vector2::new(-0.3, 0.4);
        o.p = Matrix2::from_diagonal(&Vector2::new(1e-4, 1e-4));
        o.restart(1.0);
        assert_eq!(o.vy(), 0.0);
        assert_eq!(
            o.vy_sigma(),
            tuning.vy_restart_uncertainty,
            "V_y as unknown as a turn's"
        );
        assert_eq!(o.mu(), 0.4);
        let grown = 1e-4 + tuning.mu_process_noise.powi(2);
        assert!((o.p[(MU, MU)] - grown).abs() < 1e-15, "{}", o.p[(MU, MU)]);
        // A gap of unknown length (time went backwards), or a long one: the whole initial
        // uncertainty, but still the same road's μ.
        o.restart(f64::INFINITY);
        assert_eq!(o.p[(MU, MU)], tuning.mu_uncertainty.powi(2));
        assert_eq!(o.mu(), 0.4);
        // A fresh start forgets μ.
        o.reset();
        assert_eq!(o.mu(), tuning.mu_initial);
    }

    /// A steady turn of the default car at 16.7 m/s, its forces from the estimator's own
    /// model at `(V_y, μ)`.
    fn steady_turn(vy: f64, mu: f64) -> (VehicleParams, CorrectionInput) {
        let vehicle = VehicleParams::default();
        let tire = TireParams::default();
        let (speed, yaw_rate, steer) = (16.7, 0.19, 0.04);
        let loads = vehicle.axle_loads(0.0);
        let terms = loads.map(|load| AxleTerms::new(&tire, load, 0.0));
        let alpha = vehicle.slip_angles(speed, vy, yaw_rate, steer);
        let forces = terms
            .zip(alpha)
            .map(|(terms, alpha)| terms.force(alpha, mu).fy);
        let input = CorrectionInput {
            speed,
            yaw_rate,
            steer,
            forces,
            terms,
            loads,
        };
        (vehicle, input)
    }

    /// A steady turn whose kinematics drift at a 6 % bank's 0.59 m/s² (the accelerometer
    /// reads the tires, `g sin φ` short of the turn), forces from the estimator's own model at
    /// the true `(V_y, μ)`: the corrections' smoothed rate reads the bank, `V_y` stays with the
    /// tires, and its deviation owns the error left. With the variance of a level road's
    /// kinematics (`drift_free` infinite) the same filter trusts the drift.
    #[test]
    fn a_bank_the_kinematics_miss_is_read_from_the_corrections_and_held_off() {
        let (vy_true, mu_true) = (-0.25, 0.6);
        let (vehicle, turn) = steady_turn(vy_true, mu_true);
        let bank_rate = GRAVITY * 0.06_f64.atan().sin();
        let run = |tuning: LateralVelocityTuning| {
            let mut o = LateralVelocityObserver::new(tuning);
            o.x[VY] = vy_true;
            o.x[MU] = mu_true;
            for _ in 0..1000 {
                // a_y − ω V_x = −g sin φ: the turn itself cancels.
                let ay = turn.yaw_rate * turn.speed - bank_rate;
                o.predict(ay, turn.yaw_rate, turn.speed, 0.01);
                o.correct(&vehicle, &turn);
            }
            o
        };
        let adaptive = run(LateralVelocityTuning::default());
        let fixed = run(LateralVelocityTuning {
            drift_free: f64::INFINITY,
            ..Default::default()
        });
        // A restart holds the drift, faded over the gap, and the settling of the next
        // `drift_smoothing` (1 s) is not counted in it; after that, on a level road, it fades.
        let mut restarted = adaptive.clone();
        restarted.restart(0.5);
        let held = adaptive.drift() * (-0.5 / LateralVelocityTuning::default().drift_memory).exp();
        assert!(
            (restarted.drift() - held).abs() < 1e-12,
            "{}",
            restarted.drift()
        );
        let level = |o: &mut LateralVelocityObserver, steps| {
            for _ in 0..steps {
                o.predict(turn.yaw_rate * turn.speed, turn.yaw_rate, turn.speed, 0.01);
                o.correct(&vehicle, &turn);
            }
        };
        level(&mut restarted, 1);
        assert!(restarted.vy() < -0.2, "settled at {}", restarted.vy());
        level(&mut restarted, 90);
        assert_eq!(restarted.drift(), held);
        level(&mut restarted, 200);
        assert!(
            restarted.drift().abs() < 0.5 * held.abs(),
            "{} held {held}",
            restarted.drift()
        );
        // A gap of unknown length forgets it.
        let mut forgotten = adaptive.clone();
        forgotten.restart(f64::INFINITY);
        assert_eq!(forgotten.drift(), 0.0);
        let error = |o: &LateralVelocityObserver| (o.vy() - vy_true).abs();
        eprintln!(
            "bank {bank_rate:.3} m/s²: adaptive reads {:.3}, V_y off by {:.4} (σ {:.4}); \
             fixed off by {:.4} (σ {:.4})",
            adaptive.drift(),
            error(&adaptive),
            adaptive.vy_sigma(),
            error(&fixed),
            fixed.vy_sigma()
        );
        assert!(
            (adaptive.drift() - bank_rate).abs() < 0.05 * bank_rate,
            "the corrections read {} m/s², the bank {bank_rate}",
            adaptive.drift()
        );
        assert!(error(&adaptive) < 0.02, "V_y off by {}", error(&adaptive));
        assert!(
            error(&fixed) > 3.0 * error(&adaptive) && fixed.vy_sigma() < adaptive.vy_sigma(),
            "fixed: off by {} (σ {}), adaptive: off by {} (σ {})",
            error(&fixed),
            fixed.vy_sigma(),
            error(&adaptive),
            adaptive.vy_sigma()
        );
    }

    /// Forces from the estimator's own model at a known (V_y, μ): the filter must find both,
    /// starting from the wrong friction, with the kinematics held still.
    #[test]
    fn finds_lateral_velocity_and_friction_jointly_in_a_steady_turn() {
        let (vy_true, mu_true) = (-0.25, 0.4);
        let (vehicle, turn) = steady_turn(vy_true, mu_true);
        let mut o = LateralVelocityObserver::new(LateralVelocityTuning::default());
        o.x[VY] = -0.1;
        for _ in 0..3000 {
            o.predict(0.0, 0.0, turn.speed, 0.01);
            o.correct(&vehicle, &turn);
        }
        assert!((o.vy() - vy_true).abs() < 0.005, "{}", o.vy());
        assert!((o.mu() - mu_true).abs() < 0.005, "{}", o.mu());
    }
}
