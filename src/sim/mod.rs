//! The truth simulator: a four-wheel vehicle ([`vehicle`]), driven through the paper's named
//! scenarios ([`scenario`]) and read by sensors with realistic rate, noise, bias and
//! quantization ([`sensors`]).
//!
//! Deterministic for a given seed, so every run of `reproduce` is the same.

pub mod can_frames;
pub mod cars;
pub mod scenario;
pub mod sensors;
pub mod tire;
pub mod vehicle;

pub use scenario::{Scenario, ScenarioKind};
pub use sensors::SensorModel;

use crate::trace::SensorSample;
use vehicle::{Inputs, State, TruthParams};

/// Integration step of the truth model, s.
pub const TRUTH_STEP: f64 = 1e-3;

/// Runs `scenario` on `truth` and returns one row per sensor sample.
pub fn simulate(
    scenario: &Scenario,
    truth: &TruthParams,
    sensors: &SensorModel,
) -> Vec<SensorSample> {
    let mut state = State::rolling(truth, scenario.speed);
    let road = |s: f64| scenario.road.mu_at(s);
    let steps = (scenario.duration / TRUTH_STEP).round() as usize;
    let every = ((1.0 / sensors.rate) / TRUTH_STEP).round().max(1.0) as usize;
    let mut reader = sensors.reader();
    let mut out = Vec::with_capacity(steps / every + 1);
    for k in 0..=steps {
        let t = k as f64 * TRUTH_STEP;
        let input = Inputs {
            steer: scenario.steering.angle(t),
            speed_target: scenario.speed,
        };
        if k % every == 0 {
            let o = truth.outputs(&state, &input, &road);
            out.push(reader.read(t, &state, &o, input.steer, truth.vehicle.steering_ratio));
        }
        state = truth.step(&state, &input, &road, TRUTH_STEP);
    }
    out
}
