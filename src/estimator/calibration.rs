//! Learning a car's cornering stiffness per axle and its steering ratio in the linear range,
//! as openpilot's `paramsd` learns a stiffness factor and a steer ratio, so that a user who
//! knows the car's mass and geometry but no tire coefficients gets a working estimator.
//!
//! The lateral velocity is not measured, but it cancels between the axles. With the slip
//! angles of Eq. 18 and a linear tire `F_y = K α` on each axle,
//!
//! ```text
//! α_f − α_r = L ω / V_x − δ   ⇒   F_yf / K_f − F_yr / K_r + s δ_m = L ω / V_x
//! ```
//!
//! where `δ_m` is the road-wheel angle the configured steering ratio gives and `s` corrects it
//! (`δ = s δ_m`, so the true ratio is `steering_ratio / s`). That is linear in
//! `θ = [1/K_f, 1/K_r, s]`, with the S-MHE's axle forces (which need no tire model) and the
//! measured yaw rate, speed and steer as regressors: a Bayesian linear regression, kept in
//! information form (`Λ = Λ₀ + Σ h hᵀ/σ²`, `η = η₀ + Σ h y/σ²`), whose posterior covariance
//! `Λ⁻¹` is the uncertainty of what was learnt.
//!
//! In a steady turn both axle forces are proportional to `a_y`, so only two combinations of
//! the three unknowns can be told apart there (the steering ratio and the understeer
//! gradient). Transients (S-curves, lane changes) move the forces apart by the yaw
//! acceleration `I_z ω̇ / L`, which separates the axles, but weakly at the frequencies of
//! ordinary steering (on the linear model, S-curves at one speed leave each stiffness ±20 %).
//! Bends at different speeds separate them well: how the steer and the forces relate in a
//! steady turn changes with speed. Ordinary driving has both.
//! The prior (the configured tire's stiffness, loosely) keeps what the drive has not excited
//! where it was, and the posterior's spread says so.
//!
//! Only samples where the tires are linear count: a lateral acceleration below
//! [`CalibrationTuning::max_ay`], and speed, steer and turn large enough that the ratio means
//! something. What this learns is an effective stiffness: it includes what roll camber and
//! compliance add to the slope at the axle, which is what the estimator needs.

use nalgebra::{Matrix4, Vector4};

use super::axles::Axles;
use super::offsets::SensorOffsets;
use super::tire::AxleTerms;
use super::vehicle::{GRAVITY, VehicleParams};
use super::{EstimatorParams, Measurement};

/// What counts as a linear-range sample, and how loose the prior is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationTuning {
    /// Above this |a_y| (m/s²) the tires are no longer linear enough.
    pub max_ay: f64,
    /// Below this |a_y| a sample says little and mostly carries sensor offsets.
    pub min_ay: f64,
    /// Below this speed (m/s) the slip angles are too large and uncertain for a linear model.
    pub min_speed: f64,
    /// Noise of one sample's equation, rad: yaw-rate noise times `L/V_x`, the S-MHE's force
    /// error over the stiffness, and what the single-track model leaves out.
    pub equation_noise: f64,
    /// Prior standard deviation of each axle's stiffness, as a share of the configured one.
    pub stiffness_prior_share: f64,
    /// Prior standard deviation of the steer correction `s`.
    pub steer_scale_prior: f64,
    /// A learnt value is reported only once its standard deviation is below this share.
    pub max_share_sigma: f64,
}

impl Default for CalibrationTuning {
    fn default() -> Self {
        CalibrationTuning {
            max_ay: 0.2 * GRAVITY,
            min_ay: 0.3,
            min_speed: 8.0,
            equation_noise: 1.5e-3,
            stiffness_prior_share: 0.5,
            steer_scale_prior: 0.25,
            max_share_sigma: 0.05,
        }
    }
}

/// What was learnt, with its uncertainty (one standard deviation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    /// Cornering stiffness of each axle at its static load, N/rad (positive).
    pub stiffness: Axles<f64>,
    pub stiffness_sigma: Axles<f64>,
    /// Steering-wheel angle per road-wheel angle.
    pub steering_ratio: f64,
    pub steering_ratio_sigma: f64,
    /// Linear-range samples that went into it.
    pub samples: u64,
}

impl Calibration {
    /// Whether every learnt value is known to within `share` of itself.
    pub fn is_converged(&self, share: f64) -> bool {
        self.stiffness_sigma.front <= share * self.stiffness.front
            && self.stiffness_sigma.rear <= share * self.stiffness.rear
            && self.steering_ratio_sigma <= share * self.steering_ratio
    }
}

/// The axles' cornering stiffness at their static loads and cambers, N/rad (positive): what
/// the configured tire gives before any calibration.
pub fn static_stiffness(p: &EstimatorParams) -> Axles<f64> {
    tire_stiffness_at(p, 0.0)
        .zip(p.stiffness_scale)
        .map(|(stiffness, scale)| stiffness * scale)
}

/// Each axle's cornering stiffness (N/rad, positive) at lateral acceleration `ay` as the
/// configured tire gives it, uncalibrated: the lateral load transfer the model moves onto the
/// outer tire, whose stiffness grows less than the inner one's falls, and the roll's cambers.
/// (The model's per-tire slips and longitudinal load transfer are left out: second order at
/// the calibration's 0.28 g.)
fn tire_stiffness_at(p: &EstimatorParams, ay: f64) -> Axles<f64> {
    p.vehicle
        .axle_loads(0.0)
        .zip(p.modelled_transfer(ay))
        .zip(p.vehicle.wheel_cambers(ay))
        .map(|((load, transfer), cambers)| {
            -AxleTerms::cambered(&p.tire, load, transfer, cambers).cornering_stiffness()
        })
}

/// One linear-range sample of the regression: the equation of the module doc with its
/// regressors, all taken through the same low-pass filter (see [`SampleFilter`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinearSample {
    /// Axle lateral forces from Eq. 1, N.
    pub forces: Axles<f64>,
    /// Road-wheel angle, rad.
    pub steer: f64,
    /// `ω / V_x`, 1/m.
    pub yaw_per_speed: f64,
    /// Lateral acceleration, m/s² (for the linear-range gate only).
    pub ay: f64,
}

/// The regression of the module doc, fed one sample at a time. θ = `[1/K_f, 1/K_r, s, c]`;
/// the constant `c` takes what the offset learning leaves of a steering-angle offset.
#[derive(Debug, Clone)]
pub struct StiffnessRegression {
    tuning: CalibrationTuning,
    information: Matrix4<f64>,
    weighted_sum: Vector4<f64>,
    samples: u64,
    steering_ratio: f64,
}

impl StiffnessRegression {
    /// Starts from `prior` (positive N/rad per axle) and the configured steering ratio.
    pub fn new(prior: Axles<f64>, steering_ratio: f64, tuning: CalibrationTuning) -> Self {
        // The paper's K is negative; a share σ of K is the same share of 1/K to first order.
        let mean = Vector4::new(-1.0 / prior.front, -1.0 / prior.rear, 1.0, 0.0);
        let sigma = Vector4::new(
            tuning.stiffness_prior_share / prior.front,
            tuning.stiffness_prior_share / prior.rear,
            tuning.steer_scale_prior,
            STEER_OFFSET_PRIOR,
        );
        let information = Matrix4::from_diagonal(&sigma.map(|s| s.powi(-2)));
        StiffnessRegression {
            tuning,
            weighted_sum: information * mean,
            information,
            samples: 0,
            steering_ratio,
        }
    }

    /// Takes one filtered sample; returns whether it was in the linear range and counted.
    pub fn observe(&mut self, wheelbase: f64, x: &LinearSample) -> bool {
        let t = &self.tuning;
        if !(t.min_ay..=t.max_ay).contains(&x.ay.abs()) {
            return false;
        }
        let h = Vector4::new(x.forces.front, -x.forces.rear, x.steer, 1.0);
        let y = wheelbase * x.yaw_per_speed;
        if !(h.iter().all(|v| v.is_finite()) && y.is_finite()) {
            return false;
        }
        let w = t.equation_noise.powi(-2);
        self.information += h * h.transpose() * w;
        self.weighted_sum += h * (y * w);
        self.samples += 1;
        true
    }

    /// The posterior: mean and standard deviations mapped back to stiffness and ratio.
    pub fn calibration(&self) -> Option<Calibration> {
        let covariance = self.information.try_inverse()?;
        let theta = covariance * self.weighted_sum;
        let sd = |i: usize| covariance[(i, i)].max(0.0).sqrt();
        // K = −1/θ; σ_K = σ_θ / θ² (first order).
        let stiffness = |i: usize| (-1.0 / theta[i], sd(i) / (theta[i] * theta[i]));
        let (front, front_sigma) = stiffness(0);
        let (rear, rear_sigma) = stiffness(1);
        let scale = theta[2];
        if !(front > 0.0 && rear > 0.0 && scale > 0.0) {
            return None;
        }
        Some(Calibration {
            stiffness: Axles { front, rear },
            stiffness_sigma: Axles {
                front: front_sigma,
                rear: rear_sigma,
            },
            steering_ratio: self.steering_ratio / scale,
            steering_ratio_sigma: self.steering_ratio * sd(2) / (scale * scale),
            samples: self.samples,
        })
    }

    pub fn samples(&self) -> u64 {
        self.samples
    }
}

/// Prior standard deviation of the residual steering offset, rad.
const STEER_OFFSET_PRIOR: f64 = 0.01;

/// Forces from Eq. 1 need the yaw acceleration, which differentiating a noisy yaw rate
/// ruins. So every signal of the equation goes through the same critically damped low-pass
/// (two first-order stages), and `ω̇` is the central difference of the filtered `ω`: a linear
/// equation between signals still holds between the signals filtered alike, and the filter
/// adds no lag between its two sides (the S-MHE's forces, which trail the yaw rate in
/// transients, bias the stiffness low by 20–35 % in S-curves).
#[derive(Debug, Clone, Default)]
pub struct SampleFilter {
    /// Two stages of `[a_y, ω, δ, ω/V_x]`.
    stages: [Vector4<f64>; 2],
    /// The filtered values of the last two steps, for the central difference.
    history: [Option<Vector4<f64>>; 2],
}

impl SampleFilter {
    /// Time constant of each stage, s.
    const TIME_CONSTANT: f64 = 0.08;

    pub fn reset(&mut self) {
        *self = SampleFilter::default();
    }

    /// Filters one sample taken `dt` after the previous one; returns the filtered sample of
    /// the step before (the centre of the difference) once two are in.
    pub fn step(
        &mut self,
        vehicle: &VehicleParams,
        m: &Measurement,
        dt: f64,
    ) -> Option<LinearSample> {
        let raw = Vector4::new(m.ay, m.yaw_rate, m.steer, m.yaw_rate / m.speed);
        let k = dt / (Self::TIME_CONSTANT + dt);
        if self.history[1].is_none() {
            self.stages = [raw, raw];
        }
        self.stages[0] += (raw - self.stages[0]) * k;
        self.stages[1] += (self.stages[0] - self.stages[1]) * k;
        let now = self.stages[1];
        let [older, centre] = self.history;
        self.history = [centre, Some(now)];
        let (older, centre) = (older?, centre?);
        let yaw_acceleration = (now[1] - older[1]) / (2.0 * dt);
        let (l, mass) = (vehicle.wheelbase(), vehicle.mass);
        let yaw_moment = vehicle.yaw_inertia * yaw_acceleration;
        Some(LinearSample {
            forces: Axles {
                front: (mass * vehicle.lr * centre[0] + yaw_moment) / (l * centre[2].cos()),
                rear: (mass * vehicle.lf * centre[0] - yaw_moment) / l,
            },
            steer: centre[2],
            yaw_per_speed: centre[3],
            ay: centre[0],
        })
    }
}

/// The learning as a drive feeds it: the estimator's sensor-offset learning and its gap rules
/// in front of the filter and the regression. (Not the S-MHE: see [`SampleFilter`].)
pub struct Calibrator {
    params: EstimatorParams,
    offsets: SensorOffsets,
    /// The last usable sample's time.
    previous: Option<f64>,
    filter: SampleFilter,
    regression: StiffnessRegression,
    /// [`tire_stiffness_at`] driving straight: what a turn's stiffness is taken relative to.
    straight_stiffness: Axles<f64>,
}

impl Calibrator {
    /// Learns for the car of `params`, from the stiffness its tire gives.
    pub fn new(params: EstimatorParams, tuning: CalibrationTuning) -> Self {
        let prior = static_stiffness(&params);
        Calibrator {
            offsets: SensorOffsets::default(),
            previous: None,
            filter: SampleFilter::default(),
            regression: StiffnessRegression::new(prior, params.vehicle.steering_ratio, tuning),
            straight_stiffness: tire_stiffness_at(&params, 0.0),
            params,
        }
    }

    /// Each axle's stiffness at `ay` relative to driving straight, as the configured tire has
    /// it. The regression divides this out of its forces, so that what it learns is the
    /// stiffness at the static load (what `tire_stiffness_front/rear` mean), which the
    /// estimator's model then lowers in a turn by the same load transfer and camber; learnt as
    /// it came, the turns' lower stiffness would be lowered twice. On the gentle drive of
    /// `tests/calibration.rs` (up to 0.28 g) it moves what is learnt by less than 0.4 %; a
    /// drive of harder turns would show more.
    fn relative_stiffness(&self, ay: f64) -> Axles<f64> {
        tire_stiffness_at(&self.params, ay)
            .zip(self.straight_stiffness)
            .map(|(turning, straight)| {
                let ratio = turning / straight;
                if ratio.is_finite() && ratio > 0.0 {
                    ratio
                } else {
                    1.0
                }
            })
    }

    /// Takes one sample; returns whether it counted. Implausible samples, gaps and low speeds
    /// restart the filter, as they restart the estimator's dynamic states.
    pub fn observe(&mut self, m: &Measurement) -> bool {
        let p = &self.params;
        let dt = if m.is_plausible() {
            self.previous.replace(m.t).map(|previous| m.t - previous)
        } else {
            None
        };
        let usable = dt.is_some_and(|dt| dt > 0.0 && dt <= p.max_gap)
            && m.speed >= self.regression.tuning.min_speed;
        let Some(dt) = dt.filter(|_| usable) else {
            self.filter.reset();
            return false;
        };
        self.offsets
            .observe(&p.offsets, m.t, m.steer, m.yaw_rate, m.ay, dt);
        let m = p.vehicle.level_imu(m.corrected(&self.offsets));
        let Some(mut x) = self.filter.step(&p.vehicle, &m, dt) else {
            return false;
        };
        let relative = self.relative_stiffness(x.ay);
        x.forces = x.forces.zip(relative).map(|(force, k)| force / k);
        self.regression.observe(self.params.vehicle.wheelbase(), &x)
    }

    pub fn calibration(&self) -> Option<Calibration> {
        self.regression.calibration()
    }

    pub fn samples(&self) -> u64 {
        self.regression.samples()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear single-track car (the model the regression inverts) steered by `steer(t)` at
    /// `speed`: the measurements of its exact response, at 100 Hz.
    fn linear_car(
        v: &VehicleParams,
        stiffness: Axles<f64>,
        speed: f64,
        steer: impl Fn(f64) -> f64,
        seconds: f64,
    ) -> Vec<Measurement> {
        let (mut vy, mut r) = (0.0, 0.0);
        let dt = 1e-3;
        let mut out = Vec::new();
        for k in 0..(seconds / dt) as usize {
            let t = k as f64 * dt;
            let delta = steer(t);
            let alpha = v.slip_angles(speed, vy, r, delta);
            let forces = Axles {
                front: -stiffness.front * alpha.front,
                rear: -stiffness.rear * alpha.rear,
            };
            let (ay, yaw_acceleration) = v.accelerations(forces, delta);
            if k % 10 == 0 {
                out.push(Measurement {
                    t,
                    speed,
                    steer: delta,
                    yaw_rate: r,
                    ay,
                    ax: 0.0,
                    wheel_speeds: None,
                });
            }
            vy += (ay - r * speed) * dt;
            r += yaw_acceleration * dt;
        }
        out
    }

    fn learn(measurements: &[Measurement], v: &VehicleParams, prior: Axles<f64>) -> Calibration {
        let mut filter = SampleFilter::default();
        let mut regression = StiffnessRegression::new(prior, v.steering_ratio, Default::default());
        let mut previous: Option<f64> = None;
        for m in measurements {
            let dt = m.t - previous.replace(m.t).unwrap_or(m.t);
            if !(0.0..0.02).contains(&dt) || dt == 0.0 {
                filter.reset();
                continue;
            }
            if let Some(x) = filter.step(v, m, dt) {
                regression.observe(v.wheelbase(), &x);
            }
        }
        regression.calibration().unwrap()
    }

    #[test]
    fn s_curves_give_back_each_axles_stiffness_and_the_steer_scale() {
        let v = VehicleParams::default();
        let truth = Axles {
            front: 70_000.0,
            rear: 90_000.0,
        };
        let prior = Axles::both(120_000.0);
        // S-curves at two speeds (at one, steady cornering sees only one direction of the
        // three), with a steering ratio 5 % off: the measured road-wheel angle is 1/1.05 of
        // the real one.
        let mut measured = Vec::new();
        for (speed, amplitude) in [(12.0, 0.03), (25.0, 0.008)] {
            let start = measured.last().map_or(0.0, |m: &Measurement| m.t + 1.0);
            let drive = linear_car(&v, truth, speed, |t| amplitude * (3.0 * t).sin(), 40.0);
            measured.extend(drive.iter().map(|m| Measurement {
                t: m.t + start,
                steer: m.steer / 1.05,
                ..*m
            }));
        }
        let c = learn(&measured, &v, prior);
        assert!(
            (c.stiffness.front / truth.front - 1.0).abs() < 0.01,
            "{c:?}"
        );
        assert!((c.stiffness.rear / truth.rear - 1.0).abs() < 0.01, "{c:?}");
        assert!(
            (c.steering_ratio / (v.steering_ratio / 1.05) - 1.0).abs() < 0.005,
            "{c:?}"
        );
        assert!(c.is_converged(0.03), "{c:?}");
    }

    #[test]
    fn a_steady_turn_cannot_tell_the_axles_apart_and_says_so() {
        let v = VehicleParams::default();
        let truth = Axles {
            front: 70_000.0,
            rear: 90_000.0,
        };
        // Held steer: after the transient dies out only the understeer gradient is seen.
        let steady: Vec<_> = linear_car(&v, truth, 20.0, |_| 0.01, 40.0)
            .into_iter()
            .filter(|m| m.t > 5.0)
            .collect();
        let c = learn(&steady, &v, Axles::both(120_000.0));
        assert!(!c.is_converged(0.03), "{c:?}");
        // And nothing is learnt from a straight line at all.
        let straight = linear_car(&v, truth, 20.0, |_| 0.0, 10.0);
        let mut regression = StiffnessRegression::new(truth, 16.0, Default::default());
        let mut filter = SampleFilter::default();
        for m in &straight {
            if let Some(x) = filter.step(&v, m, 0.01) {
                assert!(!regression.observe(v.wheelbase(), &x));
            }
        }
        assert_eq!(regression.samples(), 0);
    }
}
