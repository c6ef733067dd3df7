//! The single-track (bicycle) model of the paper: Eq. 1 (lateral and yaw motion), Eq. 17 (axle
//! loads with longitudinal load transfer) and Eq. 18 (slip angles).

use serde::{Deserialize, Serialize};

use super::Measurement;

/// Also here, where the simulator has always found it.
pub use super::axles::{Axles, Sides};

/// Standard gravity, as the paper uses it.
pub const GRAVITY: f64 = 9.81;

/// Vehicle parameters. Defaults are Table 5 of the paper; `cg_height` and `track_width` are not
/// in the paper (values for a compact car), and `steering_ratio` only matters for CAN input,
/// where the bus carries the steering-wheel angle.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleParams {
    /// kg
    pub mass: f64,
    /// kg·m²
    pub yaw_inertia: f64,
    /// CG to front axle, m
    pub lf: f64,
    /// CG to rear axle, m
    pub lr: f64,
    /// CG height above ground, m (`h_g` of Eq. 17)
    pub cg_height: f64,
    /// m
    pub track_width: f64,
    /// steering-wheel angle / road-wheel angle
    pub steering_ratio: f64,
    /// Which axle drives: its tires carry the drag, and lose that share of their lateral
    /// grip (friction ellipse).
    pub drive: Drive,
    /// Aerodynamic drag ½ρC_dA, kg/m: traction the driven axle carries beyond `m a_x`.
    /// Default 0 (the traction is `m a_x` alone).
    pub drag_area: f64,
    /// Rolling-resistance coefficient: traction the driven axle carries beyond `m a_x`, as a
    /// share of the weight. Default 0.
    pub rolling_resistance: f64,
    /// Body roll per g of lateral acceleration, degrees (typically 3–7). With the two keys
    /// below it gives each wheel the camber (inclination) that roll leans it by, which the
    /// tire model's camber terms turn into force. Default 0: upright wheels.
    pub roll_gradient_deg_per_g: f64,
    /// Camber change per degree of body roll, front and rear axle: 1 leans the wheel with the
    /// body, 0 keeps it upright (typically 0.5–0.9).
    pub camber_per_roll_front: f64,
    pub camber_per_roll_rear: f64,
    /// Static camber, degrees; negative with the tops of the wheels inward (the usual).
    pub static_camber_front_deg: f64,
    pub static_camber_rear_deg: f64,
    /// Share of the lateral load transfer the front axle takes: its share of the roll
    /// stiffness (anti-roll bars), typically 0.5–0.65. Default: its share of the static load.
    pub front_roll_share: Option<f64>,
    /// Cornering stiffness of the front and the rear axle at its static load, N/rad (both
    /// tires; openpilot's `tireStiffnessFront/Rear`). Given, it scales the tire's `K_y` on
    /// that axle (its shape stays the tire's); `frictiond calibrate` learns it. Default: what
    /// the `[tire]` gives.
    pub tire_stiffness_front: Option<f64>,
    pub tire_stiffness_rear: Option<f64>,
    /// Share of the brake force on the front axle (the brake balance), 0 to 1: how the
    /// longitudinal path splits a braking between the axles. Default 0.65.
    pub brake_front_share: f64,
    /// Whether the accelerometers are fixed to the body (as an ESC cluster usually is) and
    /// report what they read as it rolls and pitches, uncompensated: their axes tilt, and
    /// read gravity's share along them, `a_y` about `1 + roll_gradient` (in rad per g) too
    /// much, 9–12 % at 5–7°/g. True takes that out ([`VehicleParams::level_imu`]) with
    /// `roll_gradient_deg_per_g` and `pitch_gradient_deg_per_g`. Default false: the
    /// signals are taken as the road-plane accelerations.
    pub imu_on_body: bool,
    /// Body pitch per g of longitudinal acceleration, degrees (the nose dips braking and
    /// rises accelerating; typically 1–2.5). Used with `imu_on_body`. Default 0.
    pub pitch_gradient_deg_per_g: f64,
}

/// The inclination of an axle's two wheels, rad, positive with the top to the right (ISO
/// 8855, about the forward axis). Inner and outer as in the turn the lateral acceleration
/// says (left inner for `a_y ≥ 0`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct WheelCambers {
    pub inner: f64,
    pub outer: f64,
}

/// How each tire's slip angle follows its axle's (Eq. 18 at the axle's centre): a tire at
/// `y` from the centre line moves forwards at `V_x − ω y`, so at the same lateral velocity
/// its slip differs from the axle's, `α_tire = gain α_axle + offset`. Inner and outer as for
/// [`WheelCambers`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TireSlips {
    pub inner: SlipMap,
    pub outer: SlipMap,
}

/// `α_tire = gain α_axle + offset`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipMap {
    pub gain: f64,
    pub offset: f64,
}

impl SlipMap {
    pub const IDENTITY: SlipMap = SlipMap {
        gain: 1.0,
        offset: 0.0,
    };

    pub fn apply(&self, alpha: f64) -> f64 {
        self.gain * alpha + self.offset
    }
}

impl Default for TireSlips {
    /// Both tires at the axle's slip: the single-track reading.
    fn default() -> Self {
        TireSlips {
            inner: SlipMap::IDENTITY,
            outer: SlipMap::IDENTITY,
        }
    }
}

/// The driven axle(s).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Drive {
    #[default]
    Front,
    Rear,
    All,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            mass: 1231.0,
            yaw_inertia: 2031.4,
            lf: 1.04,
            lr: 1.56,
            cg_height: 0.54,
            track_width: 1.48,
            steering_ratio: 16.0,
            drive: Drive::Front,
            drag_area: 0.0,
            rolling_resistance: 0.0,
            roll_gradient_deg_per_g: 0.0,
            camber_per_roll_front: 0.0,
            camber_per_roll_rear: 0.0,
            static_camber_front_deg: 0.0,
            static_camber_rear_deg: 0.0,
            front_roll_share: None,
            tire_stiffness_front: None,
            tire_stiffness_rear: None,
            brake_front_share: 0.65,
            imu_on_body: false,
            pitch_gradient_deg_per_g: 0.0,
        }
    }
}

impl VehicleParams {
    pub fn wheelbase(&self) -> f64 {
        self.lf + self.lr
    }

    /// The accelerations in the road's plane from an IMU fixed to the body
    /// ([`VehicleParams::imu_on_body`]; otherwise `m` as it is). Rolled by `φ = k a_y` (`k`
    /// the roll gradient per m/s²), the lateral axis reads `a_y cos φ + g sin φ`, which is
    /// `a_y (1 + g k)` to within `(k a_y)²/2` (0.5 % at 7°/g and 0.8 g); the longitudinal
    /// axis likewise with the pitch. The body's tilt is taken at its steady state: it lags
    /// the acceleration by the body's own dynamics (0.08 s in the truth simulator).
    pub fn level_imu(&self, m: Measurement) -> Measurement {
        if !self.imu_on_body {
            return m;
        }
        // `g k` is the gradient per g in radians.
        Measurement {
            ay: m.ay / (1.0 + self.roll_gradient_deg_per_g.to_radians()),
            ax: m.ax / (1.0 + self.pitch_gradient_deg_per_g.to_radians()),
            ..m
        }
    }

    /// The mean static load of one wheel, N.
    pub fn nominal_wheel_load(&self) -> f64 {
        0.25 * self.mass * GRAVITY
    }

    /// Axle loads (N) for a longitudinal acceleration `ax` (m/s²), Eq. 17.
    pub fn axle_loads(&self, ax: f64) -> Axles<f64> {
        let k = self.mass * GRAVITY / self.wheelbase();
        let shift = self.cg_height * ax / GRAVITY;
        // A load cannot pull: past the tip-over point the whole weight is on one axle.
        let front = (k * (self.lr - shift)).clamp(0.0, self.mass * GRAVITY);
        Axles {
            front,
            rear: self.mass * GRAVITY - front,
        }
    }

    /// Lateral load transfer per axle (N moved from the inner to the outer tire) at lateral
    /// acceleration `ay`: `m a_y h_g / t`, shared between the axles by `front_roll_share` (not
    /// a parameter of the paper's model; without it, like the static load).
    pub fn lateral_transfer(&self, ay: f64) -> Axles<f64> {
        let total = self.mass * ay.abs() * self.cg_height / self.track_width;
        let front = self.front_roll_share.unwrap_or(self.lr / self.wheelbase());
        Axles {
            front: total * front,
            rear: total * (1.0 - front),
        }
    }

    /// Each wheel's load (N) at accelerations `ax` and `ay` (m/s²): its axle's ([`Self::axle_loads`])
    /// shared between the sides, the lateral transfer ([`Self::lateral_transfer`]) moved onto
    /// the outer wheel (the right one when `ay` is positive, a left turn). A wheel does not
    /// pull: past the lift-off point the axle's whole load is on the outer one.
    pub fn wheel_loads(&self, ax: f64, ay: f64) -> Axles<Sides<f64>> {
        let transfer = self.lateral_transfer(ay);
        self.axle_loads(ax).zip(transfer).map(|(load, moved)| {
            let half = 0.5 * load;
            // max/min, not clamp: a NaN load leaves NaN loads, not a panic.
            let to_the_right = (moved * ay.signum()).max(-half).min(half);
            Sides::new(half - to_the_right, half + to_the_right)
        })
    }

    /// Longitudinal tire forces (N per axle) from the x force balance
    /// `m a_x = F_xf cos δ − F_yf sin δ + F_xr − drag − rolling`, with the traction on the
    /// driven axle(s). `ax` is what an IMU at the CG reads.
    pub fn longitudinal_forces(
        &self,
        ax: f64,
        speed: f64,
        fy_front: f64,
        steer: f64,
    ) -> Axles<f64> {
        let resistance =
            self.drag_area * speed * speed.abs() + self.rolling_resistance * self.mass * GRAVITY;
        let traction = self.mass * ax + resistance;
        let (sin, cos) = steer.sin_cos();
        let cos = cos.max(0.5);
        match self.drive {
            Drive::Front => Axles {
                front: (traction + fy_front * sin) / cos,
                rear: 0.0,
            },
            Drive::Rear => Axles {
                front: 0.0,
                rear: traction + fy_front * sin,
            },
            Drive::All => {
                let l = self.wheelbase();
                let front = (traction + fy_front * sin) * self.lr / l;
                Axles {
                    front: front / cos,
                    rear: (traction + fy_front * sin) * self.lf / l,
                }
            }
        }
    }

    /// Slip angles (rad) from Eq. 18, for speed `vx`, lateral velocity `vy` (m/s), yaw rate
    /// `yaw_rate` (rad/s) and road-wheel angle `steer` (rad).
    pub fn slip_angles(&self, vx: f64, vy: f64, yaw_rate: f64, steer: f64) -> Axles<f64> {
        Axles {
            front: (vy + yaw_rate * self.lf) / vx - steer,
            rear: (vy - yaw_rate * self.lr) / vx,
        }
    }

    /// Each tire's slip against its axle's (see [`TireSlips`]) at speed `vx` (m/s), yaw rate
    /// `yaw_rate` (rad/s), road-wheel angle `steer` (rad) and lateral acceleration `ay`
    /// (m/s², which says which tire is inner). The axle's `α = w/V_x − δ` with `w` the lateral
    /// velocity there; a tire's is `w/(V_x − ω y) − δ`. The inner tire of a turn moves the
    /// slower and slips the more, by `±a_y t / (2 V_x²)` in a steady turn (±1.9 % on the SUV
    /// at 0.65 g and 60 km/h), and with both at the axle's slip the outer, loaded one's
    /// smaller slip put the rear axle up to 0.45 % above the truth's force near the limit.
    pub fn tire_slips(&self, vx: f64, yaw_rate: f64, steer: f64, ay: f64) -> Axles<TireSlips> {
        let inner_y = 0.5 * self.track_width * if ay >= 0.0 { 1.0 } else { -1.0 };
        let gain = |y: f64| {
            let forward = vx - yaw_rate * y;
            // A tire cannot move backwards while the car moves forwards at any sane yaw rate;
            // near standstill (where slips mean nothing) the map stays the identity.
            let g = vx / forward.max(0.5 * vx);
            if g.is_finite() && vx > 0.0 { g } else { 1.0 }
        };
        let axle = |delta: f64| {
            let map = |y: f64| {
                let g = gain(y);
                SlipMap {
                    gain: g,
                    offset: delta * (g - 1.0),
                }
            };
            TireSlips {
                inner: map(inner_y),
                outer: map(-inner_y),
            }
        };
        Axles {
            front: axle(steer),
            rear: axle(0.0),
        }
    }

    /// Lateral acceleration and yaw acceleration produced by axle forces (Eq. 1).
    pub fn accelerations(&self, forces: Axles<f64>, steer: f64) -> (f64, f64) {
        let front = forces.front * steer.cos();
        (
            (front + forces.rear) / self.mass,
            (self.lf * front - self.lr * forces.rear) / self.yaw_inertia,
        )
    }

    /// The wheels' inclination at lateral acceleration `ay` (m/s²). A left turn rolls the body
    /// to the right, and the suspension leans both wheels of an axle with it by its camber
    /// change; static camber tilts the tops inward, which is to the right for a left wheel.
    pub fn wheel_cambers(&self, ay: f64) -> Axles<WheelCambers> {
        let roll = self.roll_gradient_deg_per_g.to_radians() * ay / GRAVITY;
        let axle = |per_roll: f64, static_deg: f64| {
            let (lean, tilt) = (per_roll * roll, static_deg.to_radians());
            let (left, right) = (lean - tilt, lean + tilt);
            if ay >= 0.0 {
                WheelCambers {
                    inner: left,
                    outer: right,
                }
            } else {
                WheelCambers {
                    inner: right,
                    outer: left,
                }
            }
        };
        Axles {
            front: axle(self.camber_per_roll_front, self.static_camber_front_deg),
            rear: axle(self.camber_per_roll_rear, self.static_camber_rear_deg),
        }
    }

    /// Rejects parameters that make the model meaningless, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("mass", self.mass),
            ("yaw_inertia", self.yaw_inertia),
            ("lf", self.lf),
            ("lr", self.lr),
            ("track_width", self.track_width),
            ("steering_ratio", self.steering_ratio),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(format!(
                    "vehicle.{key} must be a positive number, got {value}"
                ));
            }
        }
        let share = self.brake_front_share;
        if !(share.is_finite() && (0.0..=1.0).contains(&share)) {
            return Err(format!(
                "vehicle.brake_front_share must be 0 to 1, got {share}"
            ));
        }
        for (key, value) in [
            ("drag_area", self.drag_area),
            ("rolling_resistance", self.rolling_resistance),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(format!(
                    "vehicle.{key} must be a non-negative number, got {value}"
                ));
            }
        }
        for (key, value, limit) in [
            (
                "roll_gradient_deg_per_g",
                self.roll_gradient_deg_per_g,
                20.0,
            ),
            ("camber_per_roll_front", self.camber_per_roll_front, 2.0),
            ("camber_per_roll_rear", self.camber_per_roll_rear, 2.0),
            (
                "static_camber_front_deg",
                self.static_camber_front_deg,
                10.0,
            ),
            ("static_camber_rear_deg", self.static_camber_rear_deg, 10.0),
            (
                "pitch_gradient_deg_per_g",
                self.pitch_gradient_deg_per_g,
                20.0,
            ),
        ] {
            if !(value.is_finite() && value.abs() <= limit) {
                return Err(format!(
                    "vehicle.{key} must be a number within ±{limit}, got {value}"
                ));
            }
        }
        if self.imu_on_body && self.roll_gradient_deg_per_g == 0.0 {
            return Err(
                "vehicle.imu_on_body levels the accelerometers by the body's roll: it \
                 needs vehicle.roll_gradient_deg_per_g (and pitch_gradient_deg_per_g), which \
                 are 0"
                    .into(),
            );
        }
        if let Some(share) = self.front_roll_share
            && !(share.is_finite() && (0.0..=1.0).contains(&share))
        {
            return Err(format!(
                "vehicle.front_roll_share must be within [0, 1], got {share}"
            ));
        }
        for (key, value) in [
            ("tire_stiffness_front", self.tire_stiffness_front),
            ("tire_stiffness_rear", self.tire_stiffness_rear),
        ] {
            if let Some(k) = value
                && !(k.is_finite() && k > 0.0)
            {
                return Err(format!(
                    "vehicle.{key} must be a positive number (N/rad), got {k}"
                ));
            }
        }
        if !(self.cg_height.is_finite() && self.cg_height >= 0.0) {
            return Err(format!(
                "vehicle.cg_height must be a non-negative number, got {}",
                self.cg_height
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_tire_slips_as_its_own_forward_speed_says_in_both_directions() {
        let v = VehicleParams::default();
        let (vx, vy, steer) = (20.0, -0.4, 0.05);
        for turn in [1.0, -1.0] {
            let (vy, yaw_rate, steer, ay) = (turn * vy, turn * 0.3, turn * steer, turn * 6.0);
            let axle = v.slip_angles(vx, vy, yaw_rate, steer);
            let slips = v.tire_slips(vx, yaw_rate, steer, ay);
            // The inner tire is at +t/2 (left) in a left turn, at −t/2 in a right one.
            let inner_y = turn * 0.5 * v.track_width;
            for (y, map) in [(inner_y, slips.front.inner), (-inner_y, slips.front.outer)] {
                let own = (vy + yaw_rate * v.lf) / (vx - yaw_rate * y) - steer;
                assert!((map.apply(axle.front) - own).abs() < 1e-12, "{turn} {y}");
            }
            for (y, map) in [(inner_y, slips.rear.inner), (-inner_y, slips.rear.outer)] {
                let own = (vy - yaw_rate * v.lr) / (vx - yaw_rate * y);
                assert!((map.apply(axle.rear) - own).abs() < 1e-12, "{turn} {y}");
            }
            // The inner tire, slower, slips the more: the same in both directions.
            assert!(slips.rear.inner.gain > 1.01 && slips.rear.outer.gain < 0.99);
        }
        // Standing still, the map is the single-track one.
        assert_eq!(
            v.tire_slips(0.0, 0.3, 0.1, 2.0),
            Axles::both(TireSlips::default())
        );
    }

    /// The body-fixed IMU's reading, `a cos(k a) + g sin(k a)`, levelled back to `a` within
    /// `(k a)²/2` (0.5 % at 7°/g and 0.8 g), either way and either sign; untouched without
    /// `imu_on_body`.
    #[test]
    fn a_tilted_imu_is_levelled_to_the_road_plane() {
        let v = VehicleParams {
            roll_gradient_deg_per_g: 7.0,
            pitch_gradient_deg_per_g: 2.0,
            imu_on_body: true,
            ..Default::default()
        };
        let read = |deg_per_g: f64, a: f64| {
            let tilt = deg_per_g.to_radians() / GRAVITY * a;
            a * tilt.cos() + GRAVITY * tilt.sin()
        };
        for a in [-0.8 * GRAVITY, -2.0, 0.5, 0.8 * GRAVITY] {
            let m = Measurement {
                t: 0.0,
                speed: 20.0,
                steer: 0.0,
                yaw_rate: 0.0,
                ay: read(7.0, a),
                ax: read(2.0, a),
                wheel_speeds: None,
            };
            let level = v.level_imu(m);
            assert!((level.ay / a - 1.0).abs() < 0.005, "a_y {a}: {}", level.ay);
            assert!((level.ax / a - 1.0).abs() < 0.001, "a_x {a}: {}", level.ax);
            assert!(
                (m.ay / a - 1.0).abs() > 0.1,
                "the tilt reads {} for {a}",
                m.ay
            );
            let untouched = VehicleParams {
                imu_on_body: false,
                ..v.clone()
            };
            assert_eq!(untouched.level_imu(m), m);
        }
    }

    #[test]
    fn static_loads_sum_to_weight_and_follow_cg() {
        let v = VehicleParams::default();
        let l = v.axle_loads(0.0);
        assert!((l.front + l.rear - v.mass * GRAVITY).abs() < 1e-9);
        assert!((l.front / l.rear - v.lr / v.lf).abs() < 1e-12);
    }

    #[test]
    fn braking_moves_load_forward() {
        let v = VehicleParams::default();
        let (b, s) = (v.axle_loads(-3.0), v.axle_loads(0.0));
        assert!(b.front > s.front && b.rear < s.rear);
        assert!((b.front + b.rear - v.mass * GRAVITY).abs() < 1e-9);
    }

    #[test]
    fn slip_angles_of_kinematic_turn_are_zero() {
        // A car turning without slip on radius R with v_y from the rear axle's kinematics.
        let v = VehicleParams::default();
        let (vx, r) = (10.0, 50.0);
        let yaw = vx / r;
        let vy = yaw * v.lr;
        let steer = (v.wheelbase() / r).atan();
        let a = v.slip_angles(vx, vy, yaw, steer);
        assert!(a.rear.abs() < 1e-12);
        assert!(a.front.abs() < 2e-3);
    }

    #[test]
    fn validation_names_the_key() {
        let v = VehicleParams {
            mass: 0.0,
            ..Default::default()
        };
        assert!(v.validate().unwrap_err().contains("vehicle.mass"));
    }
}
