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
use scenario::PedalPhase;
use vehicle::{Inputs, SlipControl, State, TruthParams};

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
    let mut speed_target = scenario.speed;
    let mut slip_control = SlipControl::default();
    let mut torque_scale = [1.0; 4];
    for k in 0..=steps {
        let t = k as f64 * TRUTH_STEP;
        let pedal = PedalPhase::at(&scenario.pedal, t, state.vx);
        let (grade_angle, bank_angle) = scenario.slopes.angles_at(state.distance);
        if pedal.is_some() {
            // After the pedal, the controller holds the speed the driver left the car at.
            speed_target = state.vx;
        }
        let input = Inputs {
            pedal,
            torque_scale,
            grade_angle,
            bank_angle,
            ..Inputs::cruise(scenario.steering.angle(t), speed_target)
        };
        let o =
            (scenario.slip_control || k % every == 0).then(|| truth.outputs(&state, &input, &road));
        if let Some(o) = &o
            && k % every == 0
        {
            out.push(reader.read(t, &state, o, input.steer, truth.vehicle.steering_ratio));
        }
        state = truth.step(&state, &input, &road, TRUTH_STEP);
        if scenario.slip_control
            && let Some(o) = &o
        {
            torque_scale = slip_control.update(&o.slip_ratio, TRUTH_STEP);
        }
    }
    out
}
