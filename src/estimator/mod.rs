//! The friction estimator core: pure, deterministic, no I/O and no clock.
//!
//! Time enters only through the timestamps of the [`Measurement`]s, so the same samples give
//! the same estimates whether they come from the simulator, a CSV, a candump log or the bus.
//!
//! Layout follows the paper's hierarchy:
//! - [`axles`]: the front/rear pair every per-axle quantity comes in;
//! - [`tire`]: Pacejka MF 5.2 lateral force and its inverse in μ;
//! - [`vehicle`]: the single-track model, axle loads and slip angles;
//! - [`smhe`]: upper layer, the single-step MHE of the axle forces (a QP per step);
//! - [`lateral_velocity`]: the `V_y` observer the paper leaves out;
//! - [`offsets`]: the sensor zero-point learning that keeps that observer from drifting;
//! - [`longitudinal`]: μ from braking and traction with wheel speeds (slip ratio, inverse
//!   longitudinal MF 5.2), fused with the lateral path by information;
//! - [`friction`]: lower layer, the inverse tire model per axle, its filter and the fusion;
//! - [`front_end`] and [`transients`]: what both methods share, the inputs prepared for a
//!   step and how far the car is from a steady state;
//! - [`hierarchical`]: the paper's method, the layers put together;
//! - [`mhe`]: the paper's baseline, a traditional MHE on μ with horizon 10.
//!
//! Signs are ISO 8855 throughout (x forward, y left, z up; left turn positive) and units SI.

pub mod axles;
pub mod calibration;
pub mod friction;
pub mod front_end;
pub mod hierarchical;
pub mod lateral_velocity;
pub mod longitudinal;
pub mod mhe;
mod mhe_qp;
pub mod offsets;
pub mod smhe;
pub mod tire;
pub mod transients;
pub mod vehicle;

pub use axles::{Axle, Axles, Sides};
pub use hierarchical::Hierarchical;
pub use mhe::TraditionalMhe;
pub use tire::TireParams;
pub use vehicle::VehicleParams;

use nalgebra::Vector2;

/// One sample of the estimator's inputs.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Measurement {
    /// Time, s (any origin; only differences matter).
    pub t: f64,
    /// Longitudinal speed, m/s.
    pub speed: f64,
    /// Road-wheel steering angle, rad.
    pub steer: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Lateral acceleration, m/s².
    pub ay: f64,
    /// Longitudinal acceleration, m/s².
    pub ax: f64,
    /// The wheel speeds, when the car sends them: what the longitudinal path
    /// ([`longitudinal`]) takes the slip ratios from. None leaves that path out.
    pub wheel_speeds: Option<WheelSpeeds>,
}

/// Circumferential wheel speeds `ω R`, m/s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WheelSpeeds {
    /// Each wheel's: each at its own slip against the ground under it.
    Wheels(Axles<Sides<f64>>),
    /// Each axle's mean, where the source gives no more: both wheels of an axle at the slip
    /// of the mean against the axle's centre (not against each wheel's own ground speed,
    /// which would invent a split of `±r t/(2v)` in a turn).
    AxleMeans(Axles<f64>),
}

impl WheelSpeeds {
    pub fn is_finite(&self) -> bool {
        match self {
            WheelSpeeds::Wheels(w) => [w.front.left, w.front.right, w.rear.left, w.rear.right]
                .iter()
                .all(|s| s.is_finite()),
            WheelSpeeds::AxleMeans(a) => a.front.is_finite() && a.rear.is_finite(),
        }
    }
}

impl Measurement {
    /// The sample with the learnt sensor offsets taken off.
    pub fn corrected(&self, o: &offsets::SensorOffsets) -> Measurement {
        Measurement {
            ay: self.ay - o.ay(),
            yaw_rate: self.yaw_rate - o.yaw_rate(),
            steer: self.steer - o.steer(),
            ..*self
        }
    }

    /// Finite and within what a road vehicle can do ([`PLAUSIBLE`]): a sample outside is a
    /// sensor or decoding fault, and it is not used (the estimate is held, not valid).
    pub fn is_plausible(&self) -> bool {
        let values = [self.speed, self.steer, self.yaw_rate, self.ay, self.ax];
        self.t.is_finite()
            && values
                .iter()
                .zip(PLAUSIBLE)
                .all(|(v, (_, lo, hi))| (lo..=hi).contains(v))
    }
}

/// What a road vehicle can do, per input (SI units; steer is the road-wheel angle):
/// (name, lowest, highest). Speed, steer, yaw rate, lateral and longitudinal acceleration.
pub const PLAUSIBLE: [(&str, f64, f64); 5] = [
    ("speed", -10.0, 120.0),
    ("steer", -1.2, 1.2),
    ("yaw_rate", -5.0, 5.0),
    ("ay", -40.0, 40.0),
    ("ax", -40.0, 40.0),
];

/// One step's output; the same for both methods.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimate {
    pub t: f64,
    /// Fused friction coefficient, the most probable value (held while not excited).
    pub mu: f64,
    /// 5 % lower and 5 % upper bounds of μ (VSS `RoadFriction.LowerBound`/`UpperBound`).
    pub mu_lower: f64,
    pub mu_upper: f64,
    pub mu_front: f64,
    pub mu_rear: f64,
    /// True when μ is within `valid_error` (10 %) of the truth with 95 % probability.
    pub valid: bool,
    /// In [0, 1]; driven by how much of its friction the tires use.
    pub confidence: f64,
    /// Estimated axle lateral forces, N.
    pub fy_front: f64,
    pub fy_rear: f64,
    /// Estimated lateral velocity, m/s.
    pub vy: f64,
}

/// Which estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The paper's method: S-MHE + inverse tire model.
    #[default]
    Hierarchical,
    /// The paper's baseline: traditional MHE on μ, horizon 10.
    Mhe,
}

/// Everything that parameterises an estimator. The default is the working configuration
/// (Table 5's vehicle and tire); [`EstimatorParams::new`] is the same with a given vehicle and
/// tire.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorParams {
    pub vehicle: VehicleParams,
    pub tire: TireParams,
    pub smhe: SmheTuning,
    pub friction: friction::FrictionTuning,
    pub lateral_velocity: lateral_velocity::LateralVelocityTuning,
    pub mhe: mhe::MheTuning,
    pub offsets: offsets::OffsetTuning,
    /// Below this speed (m/s) slip angles are meaningless; the estimate is held.
    pub min_speed: f64,
    /// A gap between samples longer than this (s) restarts the dynamic states.
    pub max_gap: f64,
    /// Split each axle's load between its tires by the lateral load transfer of the measured
    /// `a_y` (see [`tire::AxleTerms`]). Off is the plain single-track reading.
    pub lateral_load_transfer: bool,
    /// Each axle's cornering stiffness relative to what the tire gives at its static load
    /// (MF 5.2's `λ_Kyα` per axle): 1 unless `[vehicle]` sets `tire_stiffness_front/rear`
    /// (see [`EstimatorParams::new`] and [`calibration`]).
    pub stiffness_scale: Axles<f64>,
}

impl Default for EstimatorParams {
    fn default() -> Self {
        EstimatorParams {
            vehicle: VehicleParams::default(),
            tire: TireParams::default(),
            smhe: SmheTuning::default(),
            friction: friction::FrictionTuning::default(),
            lateral_velocity: lateral_velocity::LateralVelocityTuning::default(),
            mhe: mhe::MheTuning::default(),
            offsets: offsets::OffsetTuning::default(),
            min_speed: 5.0,
            max_gap: 0.5,
            lateral_load_transfer: true,
            stiffness_scale: Axles::both(1.0),
        }
    }
}

/// The axle loads and tire models of one step, shared by every stage that uses the tires.
#[derive(Debug, Clone, Copy)]
pub struct AxleModels {
    pub loads: Axles<f64>,
    pub terms: Axles<tire::AxleTerms>,
}

impl EstimatorParams {
    /// The default configuration for this vehicle and tire, with the axles' stiffness scaled
    /// to the vehicle's `tire_stiffness_front/rear` where it gives them.
    pub fn new(vehicle: VehicleParams, tire: TireParams) -> Self {
        let mut p = EstimatorParams {
            vehicle,
            tire,
            ..Default::default()
        };
        let own = calibration::static_stiffness(&p);
        let target = Axles {
            front: p.vehicle.tire_stiffness_front,
            rear: p.vehicle.tire_stiffness_rear,
        };
        p.stiffness_scale = own
            .zip(target)
            .map(|(own, target)| target.map_or(1.0, |k| k / own));
        p
    }

    /// The load (N) the lateral model moves from each axle's inner tire to its outer one at
    /// lateral acceleration `ay`: half of [`VehicleParams::lateral_transfer`], as the truth
    /// simulator moves it (README, "What is not done yet": the physical transfer is the
    /// whole, and both move to it together); none with `lateral_load_transfer` off.
    pub fn modelled_transfer(&self, ay: f64) -> Axles<f64> {
        if self.lateral_load_transfer {
            self.vehicle.lateral_transfer(ay).map(|t| 0.5 * t)
        } else {
            Axles::default()
        }
    }

    /// Loads (Eq. 17) and tire models of both axles for a measurement, with the lateral load
    /// transfer and the wheel cambers (body roll) of its `a_y`, and the drive force that the
    /// front lateral force `fy_front` implies with it.
    pub fn axle_models(&self, m: &Measurement, fy_front: f64) -> AxleModels {
        let loads = self.vehicle.axle_loads(m.ax);
        let transfer = self.modelled_transfer(m.ay);
        let fx = self
            .vehicle
            .longitudinal_forces(m.ax, m.speed, fy_front, m.steer);
        let cambers = self.vehicle.wheel_cambers(m.ay);
        let slips = self.vehicle.tire_slips(m.speed, m.yaw_rate, m.steer, m.ay);
        let terms = loads
            .zip(transfer)
            .zip(fx)
            .zip(cambers)
            .zip(slips)
            .map(|((((load, transfer), fx), cambers), slips)| {
                tire::AxleTerms::cambered(&self.tire, load, transfer, cambers)
                    .with_longitudinal(fx)
                    .with_tire_slips(slips)
            })
            .zip(self.stiffness_scale)
            .map(|(terms, scale)| terms.with_stiffness_scale(scale));
        AxleModels { loads, terms }
    }
}

/// The physical noise levels from which the S-MHE weights are derived (see
/// [`smhe::SmheWeights`] for why not Table 5's raw numbers).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmheTuning {
    /// Sensor noise of `a_y` (m/s²) and of the yaw rate (rad/s).
    pub ay_noise: f64,
    pub yaw_rate_noise: f64,
    /// Model error of the single-track `a_y` (roll, load transfer, …), m/s².
    pub ay_model_error: f64,
    /// The yaw moment the yaw equation leaves out (aligning torques, left and right tires'
    /// different forces), N·m. A step's yaw rate is off by `dt M / I_z`: a moment, not a
    /// yaw rate, so that a heavy car's yaw equation is trusted as much as a light one's
    /// (at 0.005 rad/s a step on every car, the SUV's axle split lagged its yaw moment and
    /// its rear read μ 0.3 on a 0.9 road in slaloms; at 0.0025, the paper car's split was
    /// noisy enough at 100 km/h to halve its valid share).
    pub yaw_moment_model_error: f64,
    /// Expected rate of change of an axle force, N/s.
    pub force_rate: f64,
}

impl Default for SmheTuning {
    fn default() -> Self {
        SmheTuning {
            ay_noise: 0.05,
            yaw_rate_noise: 0.0025,
            ay_model_error: 0.1,
            yaw_moment_model_error: 1000.0,
            force_rate: 20_000.0,
        }
    }
}

impl SmheTuning {
    /// The weights at step `dt` for a car of `yaw_inertia` (kg m²).
    pub fn weights(&self, dt: f64, yaw_inertia: f64) -> smhe::SmheWeights {
        let step = (self.force_rate * dt).max(1e-3);
        let yaw_rate_model_error = (dt * self.yaw_moment_model_error / yaw_inertia).max(1e-6);
        smhe::SmheWeights {
            output: Vector2::new(self.ay_noise.powi(-2), self.yaw_rate_noise.powi(-2)),
            disturbance: Vector2::new(self.ay_model_error.powi(-2), yaw_rate_model_error.powi(-2)),
            force_change: Axles::both(step.powi(-2)),
        }
    }
}

/// The S-MHE weights of the default tuning at step `dt`, for the default car.
pub fn default_smhe_weights(dt: f64) -> smhe::SmheWeights {
    SmheTuning::default().weights(dt, VehicleParams::default().yaw_inertia)
}

/// The interface both methods share.
pub trait FrictionEstimator {
    /// Consumes one sample and returns the estimate at its time.
    fn step(&mut self, m: &Measurement) -> Estimate;
}

/// Builds the estimator for `method`.
pub fn build(method: Method, params: EstimatorParams) -> Box<dyn FrictionEstimator + Send> {
    match method {
        Method::Hierarchical => Box::new(RepeatsPassedOver::new(Hierarchical::new(params))),
        Method::Mhe => Box::new(RepeatsPassedOver::new(TraditionalMhe::new(params))),
    }
}

/// A sample at the time of the one before adds no time to integrate over: the estimate at
/// that time stands, and the sample is passed over. (A CSV may repeat a row. Taken as a
/// restart, a gap of 0 s, a repeat threw the lateral velocity and the MHE's window away
/// mid-turn: with 2 % of the samples repeated, a turn at the limit was not valid at each
/// repeat, and after a gap valid again to the end only 2–7 s later, not within 0.7 s.)
struct RepeatsPassedOver<E> {
    inner: E,
    /// The time of the last sample stepped on, and its estimate.
    last: Option<(f64, Estimate)>,
}

impl<E> RepeatsPassedOver<E> {
    fn new(inner: E) -> Self {
        RepeatsPassedOver { inner, last: None }
    }
}

impl<E: FrictionEstimator> FrictionEstimator for RepeatsPassedOver<E> {
    fn step(&mut self, m: &Measurement) -> Estimate {
        if let Some((t, estimate)) = self.last
            && t == m.t
        {
            return estimate;
        }
        let estimate = self.inner.step(m);
        self.last = Some((m.t, estimate));
        estimate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_params_are_the_working_ones() {
        let p = EstimatorParams::default();
        assert_eq!(
            p,
            EstimatorParams::new(VehicleParams::default(), TireParams::default())
        );
        // They step: a steady turn gives axle forces (a held estimate has none).
        let mut est = build(Method::Hierarchical, p);
        let mut estimate = Estimate::default();
        for i in 0..50 {
            estimate = est.step(&Measurement {
                t: 0.01 * f64::from(i),
                speed: 20.0,
                steer: 0.03,
                yaw_rate: 0.15,
                ay: 3.0,
                ax: 0.0,
                wheel_speeds: None,
            });
        }
        assert!(
            estimate.fy_front > 0.0 && estimate.fy_rear > 0.0,
            "{estimate:?}"
        );
    }
}
