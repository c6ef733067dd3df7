//! The truth vehicle: a four-wheel model, deliberately richer than the estimator's single-track
//! model so that agreement between them means something.
//!
//! Beyond the estimator's model it has:
//! - four wheels with their own loads: longitudinal and lateral load transfer through the CG
//!   height, the track width and a front roll-stiffness share, lagged by a first-order
//!   roll/pitch time constant;
//! - body roll with the lateral acceleration (a roll gradient), which cambers each wheel by the
//!   suspension's camber change per degree of roll on top of its static camber;
//! - a Pacejka MF 5.2 tire per wheel ([`super::tire`]) with its camber terms and combined slip,
//!   each at its own load, inclination and slip, on its own patch of road;
//! - tire relaxation length (the slip angle lags its steady-state value);
//! - wheel spin dynamics: a PI speed controller asks for a longitudinal force, which becomes
//!   a drive torque on the driven wheels (front, rear or all) or a brake torque on all four
//!   (by a brake balance); the wheels spin up or slow down against their tire's force, and
//!   the longitudinal slip that follows sets that force (combined with the lateral one);
//! - aerodynamic drag and rolling resistance;
//! - road friction as a function of distance travelled, seen by each wheel where it is;
//! - the road's grade and bank under the car: gravity along and across it, which the
//!   accelerometers do not read (they measure the tires' and the air's forces) but the
//!   speed and the lateral velocity follow;
//! - an IMU that can be fixed to the body ([`Outputs::body_ax`]): the body pitches and rolls
//!   on its suspension, and the accelerometers' tilted axes read a share of the road's
//!   normal force.
//!
//! Integrated with classic RK4 at a fixed step (1 ms by default).

use super::tire::{TireState, TruthTire};
use crate::estimator::vehicle::{Axles, Drive, GRAVITY, VehicleParams};

/// What the suspension does to the wheels' inclination.
#[derive(Debug, Clone, PartialEq)]
pub struct Suspension {
    /// Body roll per lateral acceleration, rad per m/s² (5°/g is 0.0089).
    pub roll_gradient: f64,
    /// Change of a wheel's inclination per unit of body roll, per axle: 1 leans the wheel
    /// with the body, 0 keeps it upright.
    pub camber_per_roll: Axles,
    /// Static camber per axle, rad; negative with the top of the wheels inward (the usual).
    pub static_camber: Axles,
    /// Body pitch per longitudinal acceleration, rad per m/s²: the nose dips in a braking and
    /// rises in a traction (1.2°/g is 0.0021). Only a body-mounted IMU reads it.
    pub pitch_gradient: f64,
}

impl Default for Suspension {
    fn default() -> Self {
        Suspension {
            roll_gradient: 5.0_f64.to_radians() / GRAVITY,
            camber_per_roll: Axles {
                front: 0.75,
                rear: 0.6,
            },
            static_camber: Axles {
                front: -1.0_f64.to_radians(),
                rear: -1.5_f64.to_radians(),
            },
            pitch_gradient: 1.2_f64.to_radians() / GRAVITY,
        }
    }
}

/// Parameters only the truth model has.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthParams {
    pub vehicle: VehicleParams,
    /// Per wheel: FL, FR, RL, RR.
    pub tires: [TruthTire; 4],
    pub suspension: Suspension,
    /// m
    pub relaxation_length: f64,
    /// Time constant of roll and pitch, through which load transfer lags the accelerations, s.
    pub load_transfer_lag: f64,
    /// Share of the lateral load transfer taken by the front axle.
    pub front_roll_share: f64,
    /// ½ ρ C_d A, kg/m
    pub drag: f64,
    pub rolling_resistance: f64,
    /// Share of the brake torque on the front axle.
    pub brake_front_share: f64,
    /// PI gains of the speed controller, N per m/s and N per m.
    pub speed_kp: f64,
    pub speed_ki: f64,
}

impl Default for TruthParams {
    fn default() -> Self {
        TruthParams {
            vehicle: VehicleParams::default(),
            tires: std::array::from_fn(|_| TruthTire::default()),
            suspension: Suspension::default(),
            relaxation_length: 0.4,
            load_transfer_lag: 0.08,
            front_roll_share: 0.55,
            drag: 0.42,
            rolling_resistance: 0.012,
            brake_front_share: 0.65,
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
    /// Lagged accelerations that drive the load transfer and the roll.
    pub ax_lagged: f64,
    pub ay_lagged: f64,
    /// Speed controller integrator, m.
    pub speed_error_integral: f64,
    /// Wheel spin rates, FL FR RL RR, rad/s.
    pub wheel_speed: [f64; 4],
}

impl State {
    /// Driving straight at `vx` with the wheels rolling freely.
    pub fn rolling(truth: &TruthParams, vx: f64) -> State {
        State {
            vx,
            wheel_speed: std::array::from_fn(|i| vx / truth.tires[i].radius),
            ..Default::default()
        }
    }
}

/// What the inputs are at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Inputs {
    pub steer: f64,
    pub speed_target: f64,
    /// A driver's pedal instead of the speed controller: the longitudinal acceleration asked
    /// for, m/s² (negative braking). The controller's integrator is held meanwhile.
    pub pedal: Option<f64>,
    /// What the slip control ([`SlipControl`]: ABS and traction control) leaves of each
    /// wheel's drive or brake torque, FL FR RL RR, 0 to 1.
    pub torque_scale: [f64; 4],
    /// The road's slope under the car as angles, rad: `grade_angle` positive uphill,
    /// `bank_angle` positive where the road falls to the left (gravity pulls the car left,
    /// into a left curve).
    pub grade_angle: f64,
    pub bank_angle: f64,
}

impl Inputs {
    /// Steering and the speed controller, full torque on every wheel.
    pub fn cruise(steer: f64, speed_target: f64) -> Self {
        Inputs {
            steer,
            speed_target,
            pedal: None,
            torque_scale: [1.0; 4],
            grade_angle: 0.0,
            bank_angle: 0.0,
        }
    }
}

/// ABS and traction control as a production ESC does them, reduced to their effect: a wheel
/// that slips beyond `release` (lengthwise, either way) has its torque cut at `dump_rate`, and
/// gets it back at `apply_rate` once its slip is below `reapply`. Braking hard on ice it
/// cycles, a few times a second, around the peak of the tire's curve; without it a hard stop
/// locks the rear wheels and traction spins the driven ones up without bound.
#[derive(Debug, Clone, PartialEq)]
pub struct SlipControl {
    pub release: f64,
    pub reapply: f64,
    /// Per second.
    pub dump_rate: f64,
    pub apply_rate: f64,
    scale: [f64; 4],
    dumping: [bool; 4],
}

impl Default for SlipControl {
    fn default() -> Self {
        SlipControl {
            release: 0.08,
            reapply: 0.03,
            dump_rate: 12.0,
            apply_rate: 4.0,
            scale: [1.0; 4],
            dumping: [false; 4],
        }
    }
}

impl SlipControl {
    /// Updates each wheel's torque share from its slip ratio over `dt`, and returns it.
    pub fn update(&mut self, slip_ratio: &[f64; 4], dt: f64) -> [f64; 4] {
        for (i, k) in slip_ratio.iter().enumerate() {
            let k = k.abs();
            if k > self.release {
                self.dumping[i] = true;
            } else if k < self.reapply {
                self.dumping[i] = false;
            }
            let rate = if self.dumping[i] {
                -self.dump_rate
            } else {
                self.apply_rate
            };
            self.scale[i] = (self.scale[i] + rate * dt).clamp(0.0, 1.0);
        }
        self.scale
    }
}

/// Quantities derived at a state: what sensors and truth columns read.
#[derive(Debug, Clone, Copy, Default)]
pub struct Outputs {
    /// Accelerations an IMU at the CG measures, m/s², in the road's plane.
    pub ax: f64,
    pub ay: f64,
    /// What the same IMU reads fixed to the body, which pitches and rolls on its suspension
    /// ([`Suspension::pitch_gradient`], [`Suspension::roll_gradient`]): its axes tilt, and
    /// read gravity's share along them. A left turn rolls the body right and tilts the
    /// lateral axis up: `a_y cos φ + g sin φ`, 9–12 % more than `a_y` at 5–7°/g; a braking
    /// dips the nose: `a_x cos θ − g sin θ`, more deceleration.
    pub body_ax: f64,
    pub body_ay: f64,
    /// Axle lateral forces in the wheel frame (sum of the two tires), N.
    pub fy_front: f64,
    pub fy_rear: f64,
    /// Axle longitudinal forces in the wheel frame, N.
    pub fx_front: f64,
    pub fx_rear: f64,
    /// Load-weighted friction under the four wheels.
    pub mu: f64,
    pub loads: [f64; 4],
    /// Per wheel: inclination (rad) and longitudinal slip.
    pub camber: [f64; 4],
    pub slip_ratio: [f64; 4],
    /// Wheel circumferential speeds `ω R`, m/s, as wheel-speed sensors report them.
    pub wheel_speeds: [f64; 4],
}

const STATES: usize = 15;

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
            self.wheel_speed[0],
            self.wheel_speed[1],
            self.wheel_speed[2],
            self.wheel_speed[3],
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
            wheel_speed: [a[11], a[12], a[13], a[14]],
        }
    }
}

/// Below this wheel speed (m/s) the slip ratio is taken relative to it: the ratio is
/// undefined at standstill and stiff near it.
const SLIP_SPEED_FLOOR: f64 = 1.0;

/// Speed (m/s of the tread) over which a brake torque builds up from zero: a smooth stand-in
/// for dry friction, so that a locked wheel does not chatter.
const BRAKE_SMOOTHING: f64 = 0.3;

impl TruthParams {
    /// Wheel positions relative to the CG (x forward, y left), FL FR RL RR.
    fn wheel_positions(&self) -> [(f64, f64); 4] {
        let v = &self.vehicle;
        let half = 0.5 * v.track_width;
        [(v.lf, half), (v.lf, -half), (-v.lr, half), (-v.lr, -half)]
    }

    /// Loads for the weight's component normal to the road, `weight`, N.
    fn wheel_loads(&self, s: &State, weight: f64) -> [f64; 4] {
        let v = &self.vehicle;
        let l = v.wheelbase();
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

    /// Inclination of each wheel, rad (positive: top to the right). A left turn rolls the
    /// body to the right (roll positive about the forward axis), and the wheels lean with it
    /// by the suspension's camber change; static camber tilts the tops inward, which is
    /// to the right for a left wheel and to the left for a right one.
    fn cambers(&self, s: &State) -> [f64; 4] {
        let sp = &self.suspension;
        let roll = sp.roll_gradient * s.ay_lagged;
        let (front, rear) = (
            sp.camber_per_roll.front * roll,
            sp.camber_per_roll.rear * roll,
        );
        [
            front - sp.static_camber.front,
            front + sp.static_camber.front,
            rear - sp.static_camber.rear,
            rear + sp.static_camber.rear,
        ]
    }

    /// Drive and brake torque per wheel (N·m, positive driving) for a longitudinal force
    /// demand (N).
    fn wheel_torques(&self, demand: f64, wheel_speed: &[f64; 4], scale: &[f64; 4]) -> [f64; 4] {
        let r: [f64; 4] = std::array::from_fn(|i| self.tires[i].radius);
        if demand >= 0.0 {
            let v = &self.vehicle;
            let front_share = match v.drive {
                Drive::Front => 1.0,
                Drive::Rear => 0.0,
                Drive::All => v.lr / v.wheelbase(),
            };
            let share = [
                front_share,
                front_share,
                1.0 - front_share,
                1.0 - front_share,
            ];
            std::array::from_fn(|i| 0.5 * share[i] * demand * r[i] * scale[i])
        } else {
            let share = [
                self.brake_front_share,
                self.brake_front_share,
                1.0 - self.brake_front_share,
                1.0 - self.brake_front_share,
            ];
            std::array::from_fn(|i| {
                let tread = wheel_speed[i] * r[i];
                0.5 * share[i] * demand * r[i] * (tread / BRAKE_SMOOTHING).tanh() * scale[i]
            })
        }
    }

    /// Time derivative of the state and the outputs at it.
    fn derivative(
        &self,
        s: &State,
        input: &Inputs,
        road: &dyn Fn(f64) -> f64,
    ) -> ([f64; STATES], Outputs) {
        let v = &self.vehicle;
        // The forces at the ground (what the accelerometers read) set the load transfer and
        // the roll; gravity acts at the CG and changes only the weight normal to the road.
        let weight = v.mass * GRAVITY;
        let normal_weight = weight * input.grade_angle.cos() * input.bank_angle.cos();
        let loads = self.wheel_loads(s, normal_weight);
        let cambers = self.cambers(s);
        let speed_error = input.speed_target - s.vx;
        // In this order, not `rolling_resistance * normal_weight`, which rounds differently:
        // a level road's drive stays the same to the bit.
        let resist = self.drag * s.vx * s.vx.abs()
            + self.rolling_resistance
                * v.mass
                * GRAVITY
                * input.grade_angle.cos()
                * input.bank_angle.cos();
        // A pedal can ask for more braking than the speed controller ever does.
        let demand = match input.pedal {
            Some(ax) => (v.mass * ax + resist).clamp(-1.2 * weight, 0.5 * weight),
            None => (resist + self.speed_kp * speed_error + self.speed_ki * s.speed_error_integral)
                .clamp(-0.8 * weight, 0.5 * weight),
        };
        let torques = self.wheel_torques(demand, &s.wheel_speed, &input.torque_scale);

        let mut fx_body = -resist;
        let mut fy_body = 0.0;
        let mut moment = 0.0;
        let mut d_alpha = [0.0; 4];
        let mut d_wheel = [0.0; 4];
        let mut o = Outputs {
            loads,
            camber: cambers,
            ..Default::default()
        };
        let mut mu_weighted = 0.0;
        for (i, &(x, y)) in self.wheel_positions().iter().enumerate() {
            let tire = &self.tires[i];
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
            let tread = s.wheel_speed[i] * tire.radius;
            let kappa = (tread - u_wheel) / u_wheel.abs().max(SLIP_SPEED_FLOOR);
            let f = tire.forces(&TireState {
                alpha: s.alpha[i],
                kappa,
                gamma: cambers[i],
                mu,
                fz: loads[i],
            });
            d_wheel[i] = (torques[i] - f.fx * tire.radius) / tire.inertia;
            if i < 2 {
                o.fy_front += f.fy;
                o.fx_front += f.fx;
            } else {
                o.fy_rear += f.fy;
                o.fx_rear += f.fx;
            }
            o.slip_ratio[i] = kappa;
            o.wheel_speeds[i] = tread;
            let fxb = f.fx * cos - f.fy * sin;
            let fyb = f.fx * sin + f.fy * cos;
            fx_body += fxb;
            fy_body += fyb;
            moment += x * fyb - y * fxb;
        }
        o.ax = fx_body / v.mass;
        o.ay = fy_body / v.mass;
        let total_load: f64 = loads.iter().sum();
        o.mu = if total_load > 0.0 {
            mu_weighted / total_load
        } else {
            road(s.distance)
        };
        // The body's tilt on its suspension (lagging the accelerations like the load
        // transfer): the road's normal force per unit mass projects onto the tilted axes.
        // The weight's share normal to the road (the loads' sum, but for a lifted wheel).
        let normal = normal_weight / v.mass;
        let roll = self.suspension.roll_gradient * s.ay_lagged;
        let nose_up = self.suspension.pitch_gradient * s.ax_lagged;
        o.body_ax = o.ax * nose_up.cos() + normal * nose_up.sin();
        o.body_ay = o.ay * roll.cos() + normal * roll.sin();
        // Gravity along the road and across it, in the body's frame.
        let gravity_x = -GRAVITY * input.grade_angle.sin();
        let gravity_y = GRAVITY * input.grade_angle.cos() * input.bank_angle.sin();
        let derivative = [
            s.vx,
            o.ax + s.yaw_rate * s.vy + gravity_x,
            o.ay - s.yaw_rate * s.vx + gravity_y,
            moment / v.yaw_inertia,
            d_alpha[0],
            d_alpha[1],
            d_alpha[2],
            d_alpha[3],
            (o.ax - s.ax_lagged) / self.load_transfer_lag,
            (o.ay - s.ay_lagged) / self.load_transfer_lag,
            if input.pedal.is_some() {
                0.0
            } else {
                speed_error
            },
            d_wheel[0],
            d_wheel[1],
            d_wheel[2],
            d_wheel[3],
        ];
        (derivative, o)
    }

    /// The estimator's parameters for this car, as a config with its `[vehicle]` and `[tire]`
    /// tables would give them: what a user who knows the car could configure.
    pub fn estimator_params(&self) -> crate::estimator::EstimatorParams {
        let sp = &self.suspension;
        let vehicle = VehicleParams {
            roll_gradient_deg_per_g: (sp.roll_gradient * GRAVITY).to_degrees(),
            camber_per_roll_front: sp.camber_per_roll.front,
            camber_per_roll_rear: sp.camber_per_roll.rear,
            static_camber_front_deg: sp.static_camber.front.to_degrees(),
            static_camber_rear_deg: sp.static_camber.rear.to_degrees(),
            front_roll_share: Some(self.front_roll_share),
            brake_front_share: self.brake_front_share,
            pitch_gradient_deg_per_g: (sp.pitch_gradient * GRAVITY).to_degrees(),
            ..self.vehicle.clone()
        };
        let c = &self.tires[0].combined;
        let tire = crate::estimator::TireParams {
            p_cx1: c.p_cx1,
            p_dx1: c.p_dx1,
            p_dx2: c.p_dx2,
            p_ex1: c.p_ex1,
            p_ex2: c.p_ex2,
            p_ex3: c.p_ex3,
            r_bx1: c.r_bx1,
            r_bx2: c.r_bx2,
            r_cx1: c.r_cx1,
            r_ex1: c.r_ex1,
            r_ex2: c.r_ex2,
            r_hx1: c.r_hx1,
            ..self.tires[0].lateral.clone()
        };
        crate::estimator::EstimatorParams::new(vehicle, tire)
    }

    /// [`Self::estimator_params`] with the car's drag and rolling resistance too, as a user
    /// who uses the longitudinal path configures them (its force is `m a_x` plus these).
    pub fn estimator_params_with_resistance(&self) -> crate::estimator::EstimatorParams {
        let mut params = self.estimator_params();
        params.vehicle.drag_area = self.drag;
        params.vehicle.rolling_resistance = self.rolling_resistance;
        params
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
        let mut s = State::rolling(&p, speed);
        let input = Inputs::cruise(steer, speed);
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
        // Static camber and the drive slip meet the tire's own asymmetry (p_Ey3) with opposite
        // signs on the two sides: a pull of 1e-7 rad/s, which no sensor resolves.
        assert!(s.vy.abs() < 1e-5 && s.yaw_rate.abs() < 1e-5, "{s:?}");
        assert!(o.ay.abs() < 1e-5, "{}", o.ay);
    }

    /// The accelerometers read what the tires and the air do, not gravity along or across
    /// the road: climbing at a steady speed they read the climb's `g sin θ`, and in a steady
    /// turn on a bank the lateral one reads `ω V_x` less the bank's `g sin φ`.
    #[test]
    fn on_slopes_the_accelerometers_read_the_tires_not_gravity() {
        let p = TruthParams::default();
        let road = |_: f64| 0.8;
        for (grade, bank, steer) in [
            (0.06, 0.0, 0.0),
            (-0.06, 0.0, 0.0),
            (0.0, 0.06, 0.03),
            (0.0, -0.06, 0.03),
        ] {
            let (grade, bank) = (f64::atan(grade), f64::atan(bank));
            let input = Inputs {
                grade_angle: grade,
                bank_angle: bank,
                ..Inputs::cruise(steer, 20.0)
            };
            let mut s = State::rolling(&p, 20.0);
            for _ in 0..10_000 {
                s = p.step(&s, &input, &road, 1e-3);
            }
            let o = p.outputs(&s, &input, &road);
            assert!((s.vx - 20.0).abs() < 0.05, "{grade} {bank}: {}", s.vx);
            // Steady: `V̇_x = a_x + ω V_y − g sin θ = 0` (the drag is in `a_x`: the air pushes).
            let climb = GRAVITY * grade.sin();
            assert!(
                (o.ax + s.yaw_rate * s.vy - climb).abs() < 0.01,
                "{grade}: a_x {} ({climb})",
                o.ax
            );
            let turn = s.yaw_rate * s.vx;
            let lean = GRAVITY * bank.sin();
            assert!(
                (o.ay - (turn - lean)).abs() < 0.01,
                "{bank}: a_y {} (turn {turn}, lean {lean})",
                o.ay
            );
            // The weight on the road carries the slopes' cosines.
            let total: f64 = o.loads.iter().sum();
            let normal = p.vehicle.mass * GRAVITY * grade.cos() * bank.cos();
            assert!((total - normal).abs() < 1.0, "{total} {normal}");
        }
    }

    /// A body-fixed IMU in a steady turn either way reads `a_y` times `1 + g k_roll` (to
    /// within the tilt's square), and in a braking `a_x` times `1 + g k_pitch`, more
    /// deceleration.
    #[test]
    fn a_body_fixed_imu_reads_the_tilt_of_roll_and_pitch() {
        let p = TruthParams::default();
        let road = |_: f64| 0.8;
        let sp = &p.suspension;
        for steer in [0.03, -0.03] {
            let input = Inputs::cruise(steer, 20.0);
            let mut s = State::rolling(&p, 20.0);
            for _ in 0..10_000 {
                s = p.step(&s, &input, &road, 1e-3);
            }
            let o = p.outputs(&s, &input, &road);
            let ratio = o.body_ay / o.ay;
            let expected = 1.0 + GRAVITY * sp.roll_gradient;
            assert!(o.ay.abs() > 3.0, "{steer}: a_y {}", o.ay);
            assert!(
                (ratio / expected - 1.0).abs() < 0.003,
                "{steer}: {ratio} ({expected})"
            );
        }
        let braking = Inputs {
            pedal: Some(-4.0),
            ..Inputs::cruise(0.0, 20.0)
        };
        let mut s = State::rolling(&p, 25.0);
        for _ in 0..1_000 {
            s = p.step(&s, &braking, &road, 1e-3);
        }
        let o = p.outputs(&s, &braking, &road);
        let ratio = o.body_ax / o.ax;
        let expected = 1.0 + GRAVITY * sp.pitch_gradient;
        assert!(o.ax < -3.0, "a_x {}", o.ax);
        assert!(
            (ratio / expected - 1.0).abs() < 0.002,
            "{ratio} ({expected})"
        );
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
    fn the_estimators_axle_model_carries_the_truths_steady_turns() {
        // The four-wheel truth, its tires each at its own load, camber and slip, against the
        // estimator's axle model given what a config and the sensors would give it (and the
        // true lateral velocity): in steady turns both ways, from the linear range to near
        // the limit, the model's axle forces are the truth's, and its inverse reads the road.
        // Before each tire had its own slip angle, the rear axles' forces were up to 0.45 %
        // above the truth's near the limit on μ 0.8 (1.3 % of μ on the SUV's rear with the
        // whole lateral load transfer).
        for car in crate::sim::cars::Car::ALL {
            let truth = car.truth();
            let params = truth.estimator_params();
            for (mu, speed) in [(0.4, 14.0), (0.8, 16.7)] {
                let road = move |_: f64| mu;
                for steer_deg in [2.0, 5.0, -2.0, -5.0] {
                    let steer = f64::to_radians(steer_deg);
                    let mut s = State::rolling(&truth, speed);
                    let mut input = Inputs::cruise(0.0, speed);
                    for i in 0..8_000 {
                        input.steer = steer * (i as f64 / 2_000.0).min(1.0);
                        s = truth.step(&s, &input, &road, 1e-3);
                    }
                    let o = truth.outputs(&s, &input, &road);
                    let m = crate::estimator::Measurement {
                        t: 0.0,
                        speed: s.vx,
                        steer,
                        yaw_rate: s.yaw_rate,
                        ay: o.ay,
                        ax: o.ax,
                        wheel_speeds: None,
                    };
                    let models = params.axle_models(&m, o.fy_front);
                    let alpha = params.vehicle.slip_angles(s.vx, s.vy, s.yaw_rate, steer);
                    let case = format!("{car} μ {mu} steer {steer_deg}° a_y {:.2}", o.ay);
                    for (terms, alpha, force) in [
                        (models.terms.front, alpha.front, o.fy_front),
                        (models.terms.rear, alpha.rear, o.fy_rear),
                    ] {
                        let model = terms.force(alpha, mu).fy;
                        assert!(
                            (model - force).abs() < 0.003 * force.abs(),
                            "{case}: {model} vs {force}"
                        );
                        let read = terms.solve_mu(alpha, force, 0.6, 0.05, 1.5).mu;
                        if o.ay.abs() > 0.5 * mu * GRAVITY {
                            assert!((read - mu).abs() < 0.005 * mu, "{case}: μ {read}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn lateral_acceleration_cannot_exceed_friction() {
        let (_, o, _) = settle(0.08, 22.0, 0.3, 6.0);
        assert!(o.ay.abs() <= 0.3 * GRAVITY * 1.02, "{}", o.ay);
    }

    #[test]
    fn the_driven_wheels_slip_to_carry_the_drag_and_the_others_roll_free() {
        let (_, o, p) = settle(0.0, 33.0, 0.8, 6.0);
        let resistance = p.drag * 33.0 * 33.0 + p.rolling_resistance * p.vehicle.mass * GRAVITY;
        assert!(
            (o.fx_front - resistance).abs() < 0.03 * resistance,
            "{} vs {resistance}",
            o.fx_front
        );
        assert!(
            o.slip_ratio[0] > 1e-4 && o.slip_ratio[0] < 0.02,
            "{:?}",
            o.slip_ratio
        );
        assert!(o.slip_ratio[2].abs() < 1e-6, "{:?}", o.slip_ratio);
    }

    #[test]
    fn the_estimator_configured_from_the_truth_sees_the_truths_cambers() {
        // The same geometry written twice (the truth in radians per wheel, the estimator from
        // its config keys per inner and outer wheel) must agree, in both directions.
        for car in crate::sim::cars::Car::ALL {
            let truth = car.truth();
            let vehicle = truth.estimator_params().vehicle;
            for ay in [-6.0, -2.0, 0.5, 4.0] {
                let state = State {
                    ay_lagged: ay,
                    ..Default::default()
                };
                let wheels = truth.cambers(&state);
                let axles = vehicle.wheel_cambers(ay);
                // A left turn (a_y > 0) has its left wheels (FL, RL) inside.
                let (inner, outer) = if ay >= 0.0 { (0, 1) } else { (1, 0) };
                for (axle, offset) in [(axles.front, 0), (axles.rear, 2)] {
                    assert!(
                        (axle.inner - wheels[offset + inner]).abs() < 1e-12,
                        "{car} {ay}"
                    );
                    assert!(
                        (axle.outer - wheels[offset + outer]).abs() < 1e-12,
                        "{car} {ay}"
                    );
                }
            }
        }
    }

    /// Drives `car` straight at 25 m/s towards `target` (m/s) for `seconds` on μ 0.8.
    fn change_speed(car: crate::sim::cars::Car, target: f64, seconds: f64) -> (State, Outputs) {
        let p = car.truth();
        let mut s = State::rolling(&p, 25.0);
        let input = Inputs::cruise(0.0, target);
        let road = |_: f64| 0.8;
        for _ in 0..(seconds / 1e-3) as usize {
            s = p.step(&s, &input, &road, 1e-3);
        }
        (s, p.outputs(&s, &input, &road))
    }

    #[test]
    fn braking_slows_every_car_with_every_wheel_slipping_backwards() {
        for car in crate::sim::cars::Car::ALL {
            // 0.1 s into a 1.5 m/s speed cut the controller asks for 0.15-0.3 g (by mass): every wheel
            // slips a little, none locks.
            let (s, o) = change_speed(car, 23.5, 0.1);
            assert!(
                s.vx < 24.9 && o.ax < -1.0,
                "{car}: {} m/s, a_x {}",
                s.vx,
                o.ax
            );
            for (i, k) in o.slip_ratio.iter().enumerate() {
                assert!(*k < 0.0 && *k > -0.05, "{car} wheel {i}: slip {k}");
            }
            // The brake balance puts more on the front.
            assert!(o.fx_front < o.fx_rear && o.fx_rear < 0.0, "{car}: {o:?}");
            // The truth has no ABS: asking for 0.8 g on μ 0.8 locks the unloaded rear wheels.
            let (_, hard) = change_speed(car, 10.0, 1.0);
            assert!(hard.slip_ratio[2] < -0.5, "{car}: {:?}", hard.slip_ratio);
        }
    }

    #[test]
    fn traction_slips_the_driven_wheels_forwards() {
        use crate::sim::cars::Car;
        for car in Car::ALL {
            let (_, o) = change_speed(car, 35.0, 1.0);
            assert!(o.ax > 1.0, "{car}: a_x {}", o.ax);
            let (front, rear) = (o.slip_ratio[0], o.slip_ratio[2]);
            assert!(front > 0.0, "{car}: front slip {front}");
            match car.truth().vehicle.drive {
                Drive::Front => assert!(rear.abs() < 1e-3, "{car}: rear slip {rear}"),
                Drive::Rear | Drive::All => assert!(rear > 0.0, "{car}: rear slip {rear}"),
            }
        }
    }

    #[test]
    fn body_roll_leans_both_wheels_of_an_axle_out_of_the_turn() {
        let (_, left, _) = settle(0.03, 16.7, 0.8, 6.0);
        let (_, right, _) = settle(-0.03, 16.7, 0.8, 6.0);
        // Left turn: tops to the right (γ > 0) beyond static camber on both front wheels; the
        // right turn is its mirror image (the left wheel of one is the right wheel of the other).
        assert!(
            left.camber[0] > 0.0 && left.camber[1] > 0.0,
            "{:?}",
            left.camber
        );
        for (l, r) in [(0, 1), (1, 0), (2, 3), (3, 2)] {
            assert!(
                (left.camber[l] + right.camber[r]).abs() < 1e-3,
                "{:?} {:?}",
                left.camber,
                right.camber
            );
        }
    }
}
