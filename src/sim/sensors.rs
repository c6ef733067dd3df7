//! Sensors as a production car has them: sampled at a fixed rate, with white noise, a constant
//! bias and the quantization of the CAN signal that carries them.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::vehicle::{Outputs, State};
use crate::trace::SensorSample;

/// Noise, bias and quantization of one channel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Channel {
    pub noise: f64,
    pub bias: f64,
    pub resolution: f64,
}

impl Channel {
    const fn new(noise: f64, bias: f64, resolution: f64) -> Self {
        Channel {
            noise,
            bias,
            resolution,
        }
    }
}

/// The sensor set. Defaults are those of a typical ESC cluster and steering-angle sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    /// Samples per second.
    pub rate: f64,
    pub speed: Channel,
    /// The steering-wheel angle sensor; its noise, bias and resolution are at the steering
    /// wheel and divided by the steering ratio.
    pub steering_wheel: Channel,
    pub yaw_rate: Channel,
    pub ay: Channel,
    pub ax: Channel,
    /// Each wheel-speed sensor (m/s at the rolling radius): the jitter of a toothed wheel
    /// over 10 ms, and the 0.01 km/h of the project DBC's WHEEL_SPEEDS signals.
    pub wheel: Channel,
    /// Whether the samples carry the wheel speeds (`wheel_fl` … `wheel_rr`). Off by default,
    /// so the paper's tests (`reproduce`) run on the lateral path alone, as in the paper;
    /// `frictiond simulate` turns it on. Their noise has its own random stream, so turning
    /// them on leaves every other channel's noise as it was.
    pub wheel_speeds: bool,
    /// Whether the accelerometers are fixed to the body, as a production ESC cluster is, and
    /// tilt with its roll and pitch ([`Outputs::body_ax`](super::vehicle::Outputs::body_ax)),
    /// rather than at the CG in the road's plane. Off by default: the paper's tests, and every
    /// figure measured before it existed, read the road-plane accelerations.
    pub imu_on_body: bool,
    /// False turns off noise, bias and quantization: ideal sensors.
    pub enabled: bool,
    /// Negates the noise of the lateral channels (steering wheel, yaw rate, a_y): with a
    /// mirrored drive, the same noise seen in the mirror, so that a left and a right turn
    /// differ only by what should make them differ (the biases, the tire), not by the luck
    /// of another noise sequence.
    pub mirror_lateral_noise: bool,
    pub seed: u64,
}

impl Default for SensorModel {
    fn default() -> Self {
        const DEG: f64 = std::f64::consts::PI / 180.0;
        SensorModel {
            rate: 100.0,
            speed: Channel::new(0.03, 0.0, 0.01 / 3.6),
            steering_wheel: Channel::new(0.1 * DEG, 0.2 * DEG, 0.1 * DEG),
            yaw_rate: Channel::new(0.1 * DEG, 0.05 * DEG, 0.01 * DEG),
            ay: Channel::new(0.05, 0.02, 0.01),
            ax: Channel::new(0.05, 0.02, 0.01),
            wheel: Channel::new(0.02, 0.0, 0.01 / 3.6),
            wheel_speeds: false,
            imu_on_body: false,
            enabled: true,
            mirror_lateral_noise: false,
            seed: 1,
        }
    }
}

impl SensorModel {
    pub fn ideal() -> Self {
        SensorModel {
            enabled: false,
            ..Default::default()
        }
    }

    /// The same sensors with the lateral biases (steering wheel, yaw rate, a_y) negated: the
    /// sensor set of the mirror-image car. With [`Scenario::turning`](super::scenario::Scenario::turning)
    /// it makes the whole drive a mirror image, so only the tire's own asymmetry remains.
    pub fn mirrored(&self) -> Self {
        let flip = |c: Channel| Channel { bias: -c.bias, ..c };
        SensorModel {
            steering_wheel: flip(self.steering_wheel),
            yaw_rate: flip(self.yaw_rate),
            ay: flip(self.ay),
            ..self.clone()
        }
    }

    /// The same sensors with the noise of the lateral channels mirrored (biases kept), for
    /// a mirrored drive.
    pub fn with_mirrored_lateral_noise(&self) -> Self {
        SensorModel {
            mirror_lateral_noise: !self.mirror_lateral_noise,
            ..self.clone()
        }
    }

    /// The same sensors with the wheel speeds in the samples.
    pub fn with_wheel_speeds(&self) -> Self {
        SensorModel {
            wheel_speeds: true,
            ..self.clone()
        }
    }

    /// The same sensors with the accelerometers fixed to the body ([`Self::imu_on_body`]).
    pub fn with_imu_on_body(&self) -> Self {
        SensorModel {
            imu_on_body: true,
            ..self.clone()
        }
    }

    pub fn reader(&self) -> SensorReader {
        let mut wheel_rng = ChaCha8Rng::seed_from_u64(self.seed);
        wheel_rng.set_stream(1);
        SensorReader {
            model: self.clone(),
            rng: ChaCha8Rng::seed_from_u64(self.seed),
            wheel_rng,
            unit: Normal::new(0.0, 1.0).expect("unit normal is valid"),
        }
    }
}

/// A sensor set with its random state.
pub struct SensorReader {
    model: SensorModel,
    rng: ChaCha8Rng,
    /// The wheel speeds' own stream (see [`SensorModel::wheel_speeds`]).
    wheel_rng: ChaCha8Rng,
    unit: Normal<f64>,
}

impl SensorReader {
    fn measure(&mut self, c: Channel, truth: f64, lateral: bool) -> f64 {
        if !self.model.enabled {
            return truth;
        }
        let draw = self.unit.sample(&mut self.rng);
        let draw = if lateral && self.model.mirror_lateral_noise {
            -draw
        } else {
            draw
        };
        quantize(c, truth + c.bias + c.noise * draw)
    }

    fn measure_wheel(&mut self, truth: f64) -> f64 {
        let c = self.model.wheel;
        if !self.model.enabled {
            return truth;
        }
        let draw = self.unit.sample(&mut self.wheel_rng);
        // A wheel-speed sensor reads a magnitude: no negative speeds on the bus.
        quantize(c, (truth + c.bias + c.noise * draw).max(0.0))
    }

    /// One sample at time `t`. `steer` is the true road-wheel angle.
    pub fn read(
        &mut self,
        t: f64,
        s: &State,
        o: &Outputs,
        steer: f64,
        steering_ratio: f64,
    ) -> SensorSample {
        let m = self.model.clone();
        let steering_wheel = self.measure(m.steering_wheel, steer * steering_ratio, true);
        let wheels = m
            .wheel_speeds
            .then(|| o.wheel_speeds.map(|w| self.measure_wheel(w)));
        let wheel = |i: usize| wheels.map(|w| w[i]);
        SensorSample {
            t,
            speed: self.measure(m.speed, s.vx, false),
            steer: steering_wheel / steering_ratio,
            yaw_rate: self.measure(m.yaw_rate, s.yaw_rate, true),
            ay: self.measure(m.ay, if m.imu_on_body { o.body_ay } else { o.ay }, true),
            ax: self.measure(m.ax, if m.imu_on_body { o.body_ax } else { o.ax }, false),
            mu_true: Some(o.mu),
            fy_front_true: Some(o.fy_front),
            fy_rear_true: Some(o.fy_rear),
            vy_true: Some(s.vy),
            wheel_fl: wheel(0),
            wheel_fr: wheel(1),
            wheel_rl: wheel(2),
            wheel_rr: wheel(3),
        }
    }
}

fn quantize(c: Channel, value: f64) -> f64 {
    if c.resolution > 0.0 {
        (value / c.resolution).round() * c.resolution
    } else {
        value
    }
}
