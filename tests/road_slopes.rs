//! Sloped roads: the accelerometers read the tires' forces, not gravity along or across the
//! road, so a grade slows the car without the longitudinal accelerometer reading it, and a
//! bank moves it sideways without the lateral one. The truth simulator drives the paper's
//! ramps on such roads (`Scenario::slopes`), every car both ways, and the estimator,
//! configured with each car's own parameters and knowing nothing of the road, must still
//! read μ right and never be valid and wrong.
//!
//! Grades are asserted here. Banks are not yet: the estimator's `V_y` kinematics miss a
//! bank's `g sin φ`, and a curve banked 6 % into the turn reads μ 0.4 as 0.6–0.7 on the
//! paper's car, valid and wrong (README, "Banked and sloped roads").

use frictiond::estimator::Method;
use frictiond::reproduce::{drive, run_on};
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Slopes, Turn};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};

/// What one ramp on one road gave, over every car and both turns.
struct Outcome {
    /// The largest error of the settled μ (the mean over the last 2 s), relative.
    worst_error: f64,
    /// Valid steps, and those more than 10 % off the truth.
    valid: usize,
    wrong: usize,
    steps: usize,
}

fn ramp_on(method: Method, slopes: &Slopes, seeds: &[u64], steer_deg: f64, mu: f64) -> Outcome {
    let mut scenario = Scenario::new(
        ScenarioKind::Ramp,
        &Overrides {
            steer_deg: Some(steer_deg),
            mu: Some(mu),
            ..Default::default()
        },
    );
    scenario.slopes = slopes.clone();
    let mut o = Outcome {
        worst_error: 0.0,
        valid: 0,
        wrong: 0,
        steps: 0,
    };
    let cases = Car::ALL
        .into_iter()
        .flat_map(|car| Turn::BOTH.map(|turn| (car, turn)))
        .flat_map(|(car, turn)| seeds.iter().map(move |&seed| (car, turn, seed)));
    for (car, turn, seed) in cases {
        {
            let sensors = SensorModel {
                seed,
                ..Default::default()
            };
            let (scenario, sensors) = drive(&scenario, &sensors, turn);
            let truth = car.truth();
            let samples = simulate(&scenario, &truth, &sensors);
            let run = run_on(method, samples, truth.estimator_params());
            let error = (run.mean_mu_after(scenario.duration - 2.0) / mu - 1.0).abs();
            o.worst_error = o.worst_error.max(error);
            for (e, s) in run.estimates.iter().zip(&run.samples) {
                let truth = s.mu_true.expect("the simulator knows its road");
                o.steps += 1;
                if e.valid {
                    o.valid += 1;
                    if (e.mu - truth).abs() > 0.1 * truth {
                        o.wrong += 1;
                    }
                }
            }
        }
    }
    o
}

/// Runs `roads` on the ramps, printing each, and asserts each settles within `tolerance`
/// and is never valid and wrong (at most `wrong_share` of its valid steps).
fn assert_roads(
    method: Method,
    roads: &[(&str, Slopes)],
    seeds: &[u64],
    tolerance: f64,
    wrong_share: f64,
) {
    let mut failures = Vec::new();
    for (name, slopes) in roads {
        for (steer_deg, mu) in [(2.5, 0.4), (4.0, 0.6)] {
            let o = ramp_on(method, slopes, seeds, steer_deg, mu);
            let line = format!(
                "{method:?} {name}, {steer_deg}° ramp at μ {mu}: worst settled error {:.2} %, \
                 valid {:.1} %, valid and more than 10 % off {} of {}",
                100.0 * o.worst_error,
                100.0 * o.valid as f64 / o.steps as f64,
                o.wrong,
                o.valid
            );
            eprintln!("{line}");
            if o.worst_error > tolerance || o.wrong as f64 > wrong_share * o.valid as f64 {
                failures.push(line);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn grades_up_and_down_do_not_move_the_lateral_estimate() {
    let roads = [
        ("a 6 % climb", Slopes::uniform(0.06, 0.0)),
        ("a 6 % descent", Slopes::uniform(-0.06, 0.0)),
    ];
    assert_roads(Method::Hierarchical, &roads, &[1, 2], 0.02, 0.0);
}
