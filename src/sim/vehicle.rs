//! The truth vehicle: a four-wheel model, deliberately richer than the estimator's single-track
//! model so that agreement between them means something.
//!
//! Beyond the estimator's model it has:
//! - four wheels with their own loads: longitudinal and lateral load transfer through the CG
//!   height, the track width and a front roll-stiffness share, lagged by a first-order
//!   roll/pitch time constant;
//! - a Pacejka MF 5.2 tire per wheel, each at its own load and on its own patch of road;
//! - tire relaxation length (the slip angle lags its steady-state value);
//! - front-wheel drive force from a PI speed controller, with the friction ellipse taking its
//!   share of the tire's grip, plus aerodynamic drag and rolling resistance;
//! - road friction as a function of distance travelled, seen by each wheel where it is.
//!
//! Integrated with classic RK4 at a fixed step (1 ms by default).

use crate::estimator::tire::TireParams;
use crate::estimator::vehicle::{GRAVITY, VehicleParams};

/// Parameters only the truth model has.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthParams {
    pub vehicle: VehicleParams,
    /// Per wheel: FL, FR, RL, RR.
    pub tires: [TireParams; 4],
    /// m
    pub relaxation_length: f64,
    /// Time constant of roll and pitch, through which load transfer lags the accelerations, s.
    pub load_transfer_lag: f64,
    /// Share of the lateral load transfer taken by the front axle.
    pub front_roll_share: f64,
    /// ½ ρ C_d A, kg/m
    pub drag: f64,
    pub rolling_resistance: f64,
    /// PI gains of the speed controller, N per m/s and N per m.
    pub speed_kp: f64,
    pub speed_ki: f64,
}

impl Default for TruthParams {
    fn default() -> Self {
        TruthParams {
            vehicle: VehicleParams::default(),
            tires: std::array::from_fn(|_| TireParams::default()),
            relaxation_length: 0.4,
            load_transfer_lag: 0.08,
            front_roll_share: 0.55,
            drag: 0.42,
            rolling_resistance: 0.012,
            speed_kp: 2500.0,
            speed_ki: 600.0,
        }
    }
}

/// The integrated state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct State {
    /// Distance travelled, m.
    pub distance: f64,
    pub vx: f64,
    pub vy: f64,
    pub yaw_rate: f64,
    /// Lagged slip angles, FL FR RL RR, rad.
    pub alpha: [f64; 4],
    /// Lagged accelerations that drive the load transfer.
    pub ax_lagged: f64,
    pub ay_lagged: f64,
    /// Speed controller integrator, m.
    pub speed_error_integral: f64,
}

/// What the inputs are at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Inputs {
    pub steer: f64,
    pub speed_target: f64,
}

/// Quantities derived at a state: what sensors and truth columns read.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outputs {
    /// Accelerations an IMU at the CG measures, m/s².
    pub ax: f64,
    pub ay: f64,
    /// Axle lateral forces in the wheel frame (sum of the two tires), N.
    pub fy_front: f64,
    pub fy_rear: f64,
    /// Load-weighted friction under the four wheels.
    pub mu: f64,
    pub loads: [f64; 4],
}

const STATES: usize = 11;

impl State {
    fn to_array(self) -> [f64; STATES] {
        [
            self.distance,
            self.vx,
            self.vy,
            self.yaw_rate,
            self.alpha[0],
            self.alpha[1],
            self.alpha[2],
            self.alpha[3],
            self.ax_lagged,
            self.ay_lagged,
            self.speed_error_integral,
        ]
    }

    fn from_array(a: [f64; STATES]) -> Self {
        State {
            distance: a[0],
            vx: a[1],
            vy: a[2],
            yaw_rate: a[3],
            alpha: [a[4], a[5], a[6], a[7]],
            ax_lagged: a[8],
            ay_lagged: a[9],
            speed_error_integral: a[10],
        }
    }
}

impl TruthParams {
    /// Wheel positions relative to the CG (x forward, y left), FL FR RL RR.
    fn wheel_positions(&self) -> [(f64, f64); 4] {
        let v = &self.vehicle;
        let half = 0.5 * v.track_width;
        [(v.lf, half), (v.lf, -half), (-v.lr, half), (-v.lr, -half)]
    }

    fn wheel_loads(&self, s: &State) -> [f64; 4] {
        let v = &self.vehicle;
        let l = v.wheelbase();
        let weight = v.mass * GRAVITY;
        let long = v.mass * s.ax_lagged * v.cg_height / l;
        let lat = v.mass * s.ay_lagged * v.cg_height / v.track_width;
        let front = 0.5 * (weight * v.lr / l - long);
        let rear = 0.5 * (weight * v.lf / l + long);
        let lat_f = 0.5 * lat * self.front_roll_share;
        let lat_r = 0.5 * lat * (1.0 - self.front_roll_share);
        // A left turn (a_y > 0) loads the right-hand (outer) wheels.
        [
            (front - lat_f).max(0.0),
            (front + lat_f).max(0.0),
            (rear - lat_r).max(0.0),
            (rear + lat_r).max(0.0),
        ]
    }

    /// Time derivative of the state and the outputs at it.
    fn derivative(
        &self,
        s: &State,
        input: &Inputs,
        road: &dyn Fn(f64) -> f64,
    ) -> ([f64; STATES], Outputs) {
        let v = &self.vehicle;
        let loads = self.wheel_loads(s);
        let speed_error = input.speed_target - s.vx;
        let resist = self.drag * s.vx * s.vx.abs() + self.rolling_resistance * v.mass * GRAVITY;
        let drive = (resist + self.speed_kp * speed_error + self.speed_ki * s.speed_error_integral)
            .clamp(-0.8 * v.mass * GRAVITY, 0.5 * v.mass * GRAVITY);

        let mut fx_body = -resist;
        let mut fy_body = 0.0;
        let mut moment = 0.0;
        let mut d_alpha = [0.0; 4];
        let mut fy_axle = [0.0; 2];
        let mut mu_weighted = 0.0;
        for (i, &(x, y)) in self.wheel_positions().iter().enumerate() {
            let delta = if i < 2 { input.steer } else { 0.0 };
            let (sin, cos) = delta.sin_cos();
            let u = s.vx - s.yaw_rate * y;
            let w = s.vy + s.yaw_rate * x;
            let u_wheel = u * cos + w * sin;
            let w_wheel = -u * sin + w * cos;
            let alpha_ss = w_wheel.atan2(u_wheel.abs().max(0.1));
            d_alpha[i] = u_wheel.abs() / self.relaxation_length * (alpha_ss - s.alpha[i]);

            let mu = road(s.distance + x).max(0.0);
            mu_weighted += mu * loads[i];
            let fx = if i < 2 { 0.5 * drive } else { 0.0 };
            // Friction ellipse: the drive force takes its share of the grip.
            let grip = mu * loads[i];
            let fx = fx.clamp(-grip, grip);
            let lateral_share = if grip > 0.0 {
                (1.0 - (fx / grip).powi(2)).max(0.0).sqrt()
            } else {
                0.0
            };
            let fy = self.tires[i].force(s.alpha[i], mu, loads[i]) * lateral_share;
            fy_axle[i / 2] += fy;
            let fxb = fx * cos - fy * sin;
            let fyb = fx * sin + fy * cos;
            fx_body += fxb;
            fy_body += fyb;
            moment += x * fyb - y * fxb;
        }
        let ax = fx_body / v.mass;
        let ay = fy_body / v.mass;
        let total_load: f64 = loads.iter().sum();
        let derivative = [
            s.vx,
            ax + s.yaw_rate * s.vy,
            ay - s.yaw_rate * s.vx,
            moment / v.yaw_inertia,
            d_alpha[0],
            d_alpha[1],
            d_alpha[2],
            d_alpha[3],
            (ax - s.ax_lagged) / self.load_transfer_lag,
            (ay - s.ay_lagged) / self.load_transfer_lag,
            speed_error,
        ];
        let outputs = Outputs {
            ax,
            ay,
            fy_front: fy_axle[0],
            fy_rear: fy_axle[1],
            mu: if total_load > 0.0 {
                mu_weighted / total_load
            } else {
                road(s.distance)
            },
            loads,
        };
        (derivative, outputs)
    }

    /// Outputs at a state without stepping.
    pub fn outputs(&self, s: &State, input: &Inputs, road: &dyn Fn(f64) -> f64) -> Outputs {
        self.derivative(s, input, road).1
    }

    /// One RK4 step of length `dt`, inputs held over the step.
    pub fn step(&self, s: &State, input: &Inputs, road: &dyn Fn(f64) -> f64, dt: f64) -> State {
        let x = s.to_array();
        let eval = |y: [f64; STATES]| self.derivative(&State::from_array(y), input, road).0;
        let add =
            |a: [f64; STATES], b: [f64; STATES], k: f64| std::array::from_fn(|i| a[i] + k * b[i]);
        let k1 = eval(x);
        let k2 = eval(add(x, k1, 0.5 * dt));
        let k3 = eval(add(x, k2, 0.5 * dt));
        let k4 = eval(add(x, k3, dt));
        State::from_array(std::array::from_fn(|i| {
            x[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settle(steer: f64, speed: f64, mu: f64, seconds: f64) -> (State, Outputs, TruthParams) {
        let p = TruthParams::default();
        let mut s = State {
            vx: speed,
            ..Default::default()
        };
        let input = Inputs {
            steer,
            speed_target: speed,
        };
        let road = move |_: f64| mu;
        for _ in 0..(seconds / 1e-3) as usize {
            s = p.step(&s, &input, &road, 1e-3);
        }
        let o = p.outputs(&s, &input, &road);
        (s, o, p)
    }

    #[test]
    fn straight_running_holds_speed_and_stays_straight() {
        let (s, o, _) = settle(0.0, 20.0, 0.8, 5.0);
        assert!((s.vx - 20.0).abs() < 0.05, "{}", s.vx);
        assert!(s.vy.abs() < 1e-9 && s.yaw_rate.abs() < 1e-9);
        assert!(o.ay.abs() < 1e-9);
    }

    #[test]
    fn low_speed_turn_follows_ackermann_geometry() {
        // At low speed and small steer the yaw rate is close to v δ / L.
        let steer = 0.02;
        let (s, _, p) = settle(steer, 5.0, 1.0, 6.0);
        let kinematic = s.vx * steer / p.vehicle.wheelbase();
        assert!(
            (s.yaw_rate - kinematic).abs() < 0.03 * kinematic,
            "{} vs {kinematic}",
            s.yaw_rate
        );
    }

    #[test]
    fn steady_turn_is_in_force_balance_with_load_transfer() {
        let (s, o, p) = settle(0.03, 16.7, 0.8, 8.0);
        // Steady state: a_y = v_x ω (v̇_y = 0), and both axle forces carry it.
        assert!(
            (o.ay - s.vx * s.yaw_rate).abs() < 0.02,
            "{} {}",
            o.ay,
            s.vx * s.yaw_rate
        );
        let v = &p.vehicle;
        assert!(
            (o.fy_front * 0.03f64.cos() + o.fy_rear - v.mass * o.ay).abs() < 0.02 * v.mass * o.ay
        );
        // Outer (right) wheels carry more load in a left turn.
        assert!(o.loads[1] > o.loads[0] && o.loads[3] > o.loads[2]);
        let total: f64 = o.loads.iter().sum();
        assert!((total - v.mass * GRAVITY).abs() < 1.0);
    }

    #[test]
    fn lateral_acceleration_cannot_exceed_friction() {
        let (_, o, _) = settle(0.08, 22.0, 0.3, 6.0);
        assert!(o.ay.abs() <= 0.3 * GRAVITY * 1.02, "{}", o.ay);
    }
}
