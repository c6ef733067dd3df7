//! What both methods do before they estimate μ: timing and gap checks, sensor offsets, a
//! body-fixed IMU levelled ([`VehicleParams::level_imu`](super::VehicleParams::level_imu)),
//! axle loads, the S-MHE forces and the lateral velocity. Sharing it means the two methods differ
//! only in how they get μ, which is what the comparison is about.

use super::axles::Axles;
use super::lateral_velocity::{CorrectionInput, LateralVelocityObserver};
use super::offsets::SensorOffsets;
use super::smhe::{SmheInput, SmheProblem, solve_fast};
use super::{AxleModels, EstimatorParams, Measurement};

/// [`FrontEnd::unexplained_share`] is taken of at least this lateral acceleration, m/s²:
/// near straight driving a small drift is no evidence of a large relative error.
const UNEXPLAINED_SHARE_MIN_AY: f64 = 1.0;

/// One step's prepared inputs.
#[derive(Debug, Clone, Copy)]
pub struct Prepared {
    /// The measurement with sensor offsets removed, and levelled if the IMU is on the body.
    pub m: Measurement,
    pub dt: f64,
    pub models: AxleModels,
    /// S-MHE axle forces, N.
    pub forces: Axles<f64>,
    /// The front axle's longitudinal force (N), whose push sideways the S-MHE's outputs had on
    /// top of Eq. 1 (see [`SmheInput`]).
    pub front_longitudinal: f64,
}

pub struct FrontEnd {
    previous: Option<Measurement>,
    offsets: SensorOffsets,
    forces: Axles<f64>,
    vy: LateralVelocityObserver,
    /// The S-MHE's own yaw rate at the last step (its model output), from which its yaw
    /// equation starts (see [`FrontEnd::begin`]).
    model_yaw_rate: Option<f64>,
}

impl FrontEnd {
    pub fn new(p: &EstimatorParams) -> Self {
        FrontEnd {
            previous: None,
            offsets: SensorOffsets::default(),
            forces: Axles::default(),
            vy: LateralVelocityObserver::new(p.lateral_velocity),
            model_yaw_rate: None,
        }
    }

    pub fn forces(&self) -> Axles<f64> {
        self.forces
    }

    pub fn vy(&self) -> f64 {
        self.vy.vy()
    }

    /// The share of the lateral acceleration `ay` that the kinematics leave unexplained
    /// ([`LateralVelocityObserver::unexplained`]) where the accelerometer reads more than the
    /// turn needs, which the estimators' deviations own as a share of μ. The observer cannot
    /// tell why its kinematics drift: on a bank the accelerometer is right and only `V_y`'s
    /// prediction is off, which its variance owns; an accelerometer that reads gravity too (a
    /// body-fixed IMU not levelled, `g sin φ` more in the roll) puts the S-MHE's forces high
    /// by that share, and μ by at least as much. Not knowing which, the estimate assumes the
    /// latter where it would read high: a drift against `ay` (the corrections pulling `V_y`
    /// back from the turn's side). A drift with `ay`, the accelerometer short of the turn, is
    /// a bank into it, which a body's roll never makes, and would read μ low, not high.
    pub fn unexplained_share(&self, ay: f64) -> f64 {
        if self.vy.drift() * ay < 0.0 {
            self.vy.unexplained() / ay.abs().max(UNEXPLAINED_SHARE_MIN_AY)
        } else {
            0.0
        }
    }

    /// Standard deviation of the slip angles from the `V_y` uncertainty, rad.
    pub fn slip_sigma(&self, speed: f64) -> f64 {
        self.vy.vy_sigma() / speed.max(1.0)
    }

    /// Everything up to the forces. None when this sample cannot be used: values that are not
    /// finite or not plausible (see [`Measurement::is_plausible`]), the first sample, a gap or
    /// time going backwards, or a speed too low for slip angles. The dynamic states restart
    /// after such a sample. (A sample at the time of the one before never gets here: the
    /// estimators [`super::build`] makes pass it over.)
    pub fn begin(&mut self, p: &EstimatorParams, raw: &Measurement) -> Option<Prepared> {
        if !raw.is_plausible() {
            return None;
        }
        let previous = self.previous.replace(*raw);
        let dt = previous.map(|prev| raw.t - prev.t).unwrap_or(0.0);
        let usable = previous.is_some() && dt > 0.0 && dt <= p.max_gap;
        if !usable || raw.speed < p.min_speed {
            match previous {
                // Time going backwards: how long the gap was is unknown.
                Some(_) => self.vy.restart(if dt >= 0.0 { dt } else { f64::INFINITY }),
                None => self.vy.reset(),
            }
            // The S-MHE's force prior restarts where a steady turn at this a_y would have it
            // (the axles' split by the moments about the CG), not at zero: from zero, the
            // forces of a restart mid-turn trail the real ones for ~0.1 s.
            let v = &p.vehicle;
            let total = v.mass * v.level_imu(raw.corrected(&self.offsets)).ay;
            let wheelbase = v.lf + v.lr;
            self.forces = Axles {
                front: total * v.lr / wheelbase,
                rear: total * v.lf / wheelbase,
            };
            self.model_yaw_rate = None;
            return None;
        }
        self.offsets
            .observe(&p.offsets, raw.t, raw.steer, raw.yaw_rate, raw.ay, dt);
        let m = p.vehicle.level_imu(raw.corrected(&self.offsets));
        // The yaw equation `ω_k = ω_{k−1} + dt (l_f F_f − l_r F_r)/I_z` starts from the
        // S-MHE's own last yaw rate, as a recursive estimator's state would, not from the
        // measured one: from the measurement, the yaw acceleration it infers (the axles'
        // split) carries the gyro's noise twice, so the split must be smoothed, and it lags a
        // changing yaw moment (in 0.5 Hz slaloms the SUV's rear force read 8 % low). The
        // measured one only to start.
        let prev_yaw_rate = match self.model_yaw_rate {
            Some(model) => model,
            None => previous.map(|x| x.corrected(&self.offsets).yaw_rate)?,
        };
        let loads = p.vehicle.axle_loads(m.ax);
        self.vy.predict(m.ay, m.yaw_rate, m.speed, dt);
        let front_longitudinal = p
            .vehicle
            .longitudinal_forces(m.ax, m.speed, self.forces.front, m.steer)
            .front;
        let limit_scale = 1.1 * p.friction.mu_max;
        let problem = SmheProblem::new(
            &p.vehicle,
            p.smhe.weights(dt, p.vehicle.yaw_inertia),
            &SmheInput {
                ay: m.ay,
                yaw_rate: m.yaw_rate,
                yaw_rate_prev: prev_yaw_rate,
                steer: m.steer,
                dt,
                speed: m.speed,
                front_longitudinal,
            },
            self.forces,
            loads.map(|load| limit_scale * load),
            p.friction.mu_max,
        );
        // The QP is strictly convex and always feasible; a solver fault keeps the old forces.
        match solve_fast(&problem) {
            Ok(s) => {
                self.forces = s.forces;
                self.model_yaw_rate = Some(s.outputs[1]);
            }
            Err(_) => self.model_yaw_rate = None,
        }
        Some(Prepared {
            m,
            dt,
            models: p.axle_models(&m, self.forces.front),
            forces: self.forces,
            front_longitudinal,
        })
    }

    /// Corrects `V_y` with the tire models, and returns the slip angles (Eq. 18).
    pub fn slip_angles(&mut self, p: &EstimatorParams, s: &Prepared) -> Axles<f64> {
        self.vy.correct(
            &p.vehicle,
            &CorrectionInput {
                speed: s.m.speed,
                yaw_rate: s.m.yaw_rate,
                steer: s.m.steer,
                forces: s.forces,
                terms: s.models.terms,
                loads: s.models.loads,
            },
        );
        p.vehicle
            .slip_angles(s.m.speed, self.vy.vy(), s.m.yaw_rate, s.m.steer)
    }
}

/// The longitudinal acceleration the tires make: the measured one less what drag and rolling
/// resistance do (they slow the car without the tires' friction).
pub fn tire_ax(p: &EstimatorParams, m: &Measurement) -> f64 {
    let v = &p.vehicle;
    let resistance = v.drag_area * m.speed * m.speed.abs()
        + v.rolling_resistance * v.mass * super::vehicle::GRAVITY;
    m.ax + resistance / v.mass
}
