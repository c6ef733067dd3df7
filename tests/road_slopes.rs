//! Sloped roads: the accelerometers read the tires' forces, not gravity along or across the
//! road, so a grade slows the car without the longitudinal accelerometer reading it, and a
//! bank moves it sideways without the lateral one. The truth simulator drives the paper's
//! ramps on such roads (`Scenario::slopes`), every car both ways, and the estimator,
//! configured with each car's own parameters and knowing nothing of the road, must still
//! read μ right and never be valid and wrong.
//!
//! Grades are asserted here. Banks are not yet: the estimator's `V_y` kinematics miss a
//! bank's `g sin φ`, and a curve banked 6 % into the turn reads μ 0.4 as up to 0.67, valid
//! and wrong on most of its valid steps (README, "Banked and sloped roads"; the bank cases
//! are this file on the branch `bank-random-walk`).

use frictiond::estimator::Method;
use frictiond::estimator::vehicle::GRAVITY;
use frictiond::reproduce::{drive, run_on};
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Slopes, Turn};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};

/// What one ramp on one road gave, over every car, both turns and seeds 1 and 2.
struct Outcome {
    /// The largest error of the settled μ (the mean over the last 2 s), relative.
    worst_error: f64,
    /// Over the last 2 s, how far what the accelerometer reads beyond the speed's change
    /// (`a_x + ω V_y − V̇_x`) is from the grade's `g sin θ` at most, m/s²: that the road's
    /// slope reached the drive at all.
    worst_ax_off_the_grade: f64,
    /// Valid steps, and those more than 10 % off the truth.
    valid: usize,
    wrong: usize,
    steps: usize,
}

fn ramp_on(grade: f64, steer_deg: f64, mu: f64) -> Outcome {
    let mut scenario = Scenario::new(
        ScenarioKind::Ramp,
        &Overrides {
            steer_deg: Some(steer_deg),
            mu: Some(mu),
            ..Default::default()
        },
    );
    scenario.slopes = Slopes::uniform(grade, 0.0);
    let mut o = Outcome {
        worst_error: 0.0,
        worst_ax_off_the_grade: 0.0,
        valid: 0,
        wrong: 0,
        steps: 0,
    };
    for car in Car::ALL {
        for (turn, seed) in Turn::BOTH.into_iter().flat_map(|t| [(t, 1), (t, 2)]) {
            let sensors = SensorModel {
                seed,
                ..Default::default()
            };
            let (scenario, sensors) = drive(&scenario, &sensors, turn);
            let truth = car.truth();
            let samples = simulate(&scenario, &truth, &sensors);
            let settled = scenario.duration - 2.0;
            let late: Vec<_> = samples.iter().filter(|s| s.t >= settled).collect();
            let body_rate = (late.iter())
                .map(|s| s.ax + s.yaw_rate * s.vy_true.expect("the simulator knows V_y"))
                .sum::<f64>()
                / late.len() as f64;
            let (first, last) = (late[0], late[late.len() - 1]);
            let speed_rate = (last.speed - first.speed) / (last.t - first.t);
            let off = (body_rate - speed_rate - GRAVITY * grade.atan().sin()).abs();
            o.worst_ax_off_the_grade = o.worst_ax_off_the_grade.max(off);
            let run = run_on(Method::Hierarchical, samples, truth.estimator_params());
            let error = (run.mean_mu_after(settled) / mu - 1.0).abs();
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

/// A 6 % climb and a 6 % descent on the 2.5° ramp at μ 0.4 and the 4° ramp at μ 0.6:
/// measured, settled within 0.6 / 1.2 % (climb) and 1.7 / 0.8 % (descent) of the truth, and
/// never valid and more than 10 % off; asserted within 2 %, none wrong, and the
/// accelerometer reading the grade's `g sin θ` (0.59 m/s²) beyond the speed's change,
/// within 0.1 (its bias is 0.02, the speed's noise 0.03 m/s).
#[test]
fn grades_up_and_down_do_not_move_the_lateral_estimate() {
    let mut failures = Vec::new();
    for (name, grade) in [("a 6 % climb", 0.06), ("a 6 % descent", -0.06)] {
        for (steer_deg, mu) in [(2.5, 0.4), (4.0, 0.6)] {
            let o = ramp_on(grade, steer_deg, mu);
            let line = format!(
                "{name}, {steer_deg}° ramp at μ {mu}: worst settled error {:.2} %, valid {:.1} %, \
                 valid and more than 10 % off {} of {}, a_x off g sin θ by {:.3} m/s² at most",
                100.0 * o.worst_error,
                100.0 * o.valid as f64 / o.steps as f64,
                o.wrong,
                o.valid,
                o.worst_ax_off_the_grade,
            );
            eprintln!("{line}");
            if o.worst_error > 0.02 || o.wrong > 0 || o.worst_ax_off_the_grade > 0.1 {
                failures.push(line);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
