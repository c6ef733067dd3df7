//! Sloped roads: the accelerometers read the tires' forces, not gravity along or across the
//! road, so a grade slows the car without the longitudinal accelerometer reading it, and a
//! bank moves it sideways without the lateral one. The truth simulator drives the paper's
//! ramps on such roads (`Scenario::slopes`), every car both ways, and the estimator,
//! configured with each car's own parameters and knowing nothing of the road, must still
//! read μ right and never be valid and wrong.
//!
//! Grades and banks are both asserted here. A bank the estimator's `V_y` kinematics miss
//! (its `g sin φ`) is held off by the observer's adaptive process noise; before it, a curve
//! banked 6 % into the turn read μ 0.4 as up to 0.67, valid and wrong on most of its valid
//! steps (README, "Banked and sloped roads").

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

/// The ramp at `steer_deg` and `mu` on `slopes`, whose grade (if any) is the same all along.
fn ramp_on(slopes: &Slopes, steer_deg: f64, mu: f64) -> Outcome {
    let grade = slopes.angles_at(0.0).0.tan();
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
            let o = ramp_on(&Slopes::uniform(grade, 0.0), steer_deg, mu);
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

/// Runs the 2.5° ramp at μ 0.4 and the 4° ramp at μ 0.6 on each road: settled within
/// `max_error` of the truth, and never valid and more than 10 % off.
fn banked_ramps(roads: &[(&str, Slopes)], max_error: f64) {
    let mut failures = Vec::new();
    for (name, slopes) in roads {
        for (steer_deg, mu) in [(2.5, 0.4), (4.0, 0.6)] {
            let o = ramp_on(slopes, steer_deg, mu);
            let line = format!(
                "{name}, {steer_deg}° ramp at μ {mu}: worst settled error {:.1} %, valid {:.1} %, \
                 valid and more than 10 % off {} of {}",
                100.0 * o.worst_error,
                100.0 * o.valid as f64 / o.steps as f64,
                o.wrong,
                o.valid,
            );
            eprintln!("{line}");
            if o.worst_error > max_error || o.wrong > 0 {
                failures.push(line);
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Curves banked 6 % into and against the turn: level for the ramp's first second (17 m at
/// 60 km/h), the bank built up during the steer's 2 s ramp (to 50 m). The right turns are
/// the mirror images, their banks mirrored too. Measured (every car, both turns, seeds 1 and
/// 2): into the turn settled within 5.3 % (2.5°) and 1.8 % (4°), never valid on the 2.5°
/// ramp nor the 4°; against it within 0.7 % and 0.7 %, never valid (16.5 % and 29.5 % of the
/// time before the accelerometer's unexplained share: against the turn the accelerometer
/// reads more than the kinematics, as a body-fixed one does in the roll); none valid and
/// more than 10 % off. Before the observer's adaptive noise, into the turn
/// read up to 68 % and 76 % high, valid and more than 10 % off on 4,352 of 6,682 and 4,048 of
/// 7,790 valid steps. Where the bank is met in the curve the margin is thin: with
/// `drift_free` at 0.045 m/s² instead of 0.04 the hatchback's 4° ramp ran off (its `V_y` past
/// the tires' peak, where the corrections no longer move it) and read 8.5 % low, valid and
/// more than 10 % off on 1,489 steps.
#[test]
fn curves_banked_into_and_against_the_turn_read_the_road() {
    let curve = |bank: f64| Slopes {
        grade: Vec::new(),
        bank: vec![(16.67, 0.0), (50.0, bank)],
    };
    banked_ramps(
        &[
            ("a curve banked 6 % into the turn", curve(0.06)),
            ("a curve banked 6 % against the turn", curve(-0.06)),
        ],
        0.06,
    );
}

/// Banks all along the road, so also on the straight before the turn, where the offsets
/// learn a crown that reads within 0.25 m/s² of them as the accelerometer's offset: 3 % and
/// a 2 % crown, into and against the turn. Measured: within 2.2 / 1.8 % (3 % into, 2.5° / 4°),
/// 1.3 / 0.9 % (3 % against), 7.3 / 4.2 % (the crown into; the worst is the hatchback's seed
/// 2 turning left, 0.429 on 0.4, as before) and 5.0 / 4.2 % (the crown against), none valid
/// and more than 10 % off. Before: up to 61 % high into the turn, valid and wrong on 4,772
/// of 7,697 valid steps.
#[test]
fn banks_all_along_read_the_road() {
    banked_ramps(
        &[
            ("a 3 % bank into the turn", Slopes::uniform(0.0, 0.03)),
            ("a 3 % bank against the turn", Slopes::uniform(0.0, -0.03)),
            ("a 2 % crown into the turn", Slopes::uniform(0.0, 0.02)),
            ("a 2 % crown against the turn", Slopes::uniform(0.0, -0.02)),
        ],
        0.08,
    );
}

/// A manoeuvre of the longitudinal path: its scenario, μ and g, and where (m) a road that
/// changes grade under it does so.
struct Manoeuvre {
    name: &'static str,
    kind: ScenarioKind,
    mu: f64,
    accel_g: Option<f64>,
    grade_change: (f64, f64),
}

/// Valid steps, and those more than 10 % off the truth, of one manoeuvre on `grade` (by
/// distance) over every car and seeds 1 and 2 (the second with the accelerometer's offset
/// negated), each car configured with its own parameters, drag and rolling resistance.
fn longitudinal_on(m: &Manoeuvre, slopes: &Slopes) -> Vec<(Car, usize, usize)> {
    let o = Overrides {
        mu: Some(m.mu),
        accel_g: m.accel_g,
        ..Default::default()
    };
    let mut scenario = Scenario::new(m.kind, &o);
    scenario.slopes = slopes.clone();
    Car::ALL
        .into_iter()
        .map(|car| {
            let (mut valid, mut wrong) = (0, 0);
            // The accelerometer's offset (0.02 m/s²) of either sign.
            for (seed, offset_sign) in [(1, 1.0), (2, -1.0)] {
                let mut sensors = SensorModel {
                    seed,
                    ..Default::default()
                }
                .with_wheel_speeds();
                sensors.ax.bias *= offset_sign;
                let truth = car.truth();
                let samples = simulate(&scenario, &truth, &sensors);
                let run = run_on(
                    Method::Hierarchical,
                    samples,
                    truth.estimator_params_with_resistance(),
                );
                for (e, s) in run.estimates.iter().zip(&run.samples) {
                    let truth = s.mu_true.expect("the simulator knows its road");
                    if e.valid {
                        valid += 1;
                        wrong += usize::from((e.mu - truth).abs() > 0.1 * truth);
                    }
                }
            }
            (car, valid, wrong)
        })
        .collect()
}

/// The longitudinal path's manoeuvres. Wheel spin from 8 m (1 s at 30 km/h) to about 50 m;
/// the brakings from 44 m.
fn manoeuvres() -> [Manoeuvre; 4] {
    let manoeuvre = |name, kind, mu, accel_g, grade_change| Manoeuvre {
        name,
        kind,
        mu,
        accel_g,
        grade_change,
    };
    [
        manoeuvre(
            "wheel spin on μ 0.2",
            ScenarioKind::Accelerate,
            0.2,
            None,
            (15.0, 30.0),
        ),
        manoeuvre(
            "a 0.3 g braking on μ 0.3",
            ScenarioKind::Brake,
            0.3,
            Some(0.3),
            (50.0, 70.0),
        ),
        manoeuvre("ABS on μ 0.15", ScenarioKind::Abs, 0.15, None, (50.0, 70.0)),
        manoeuvre(
            "a 0.4 g braking on μ 0.5",
            ScenarioKind::Brake,
            0.5,
            Some(0.4),
            (50.0, 70.0),
        ),
    ]
}

/// ±3 % banks all along: more than the offsets learn from a fresh start (0.25 m/s²), so the
/// accelerometer reads `g sin φ` that the kinematics do not, as an unlevelled IMU's roll.
fn banks() -> Vec<(String, Slopes)> {
    [-0.03, 0.03]
        .into_iter()
        .map(|bank| {
            (
                format!("a {:+.0} % bank", 100.0 * bank),
                Slopes::uniform(0.0, bank),
            )
        })
        .collect()
}

/// Runs `m` on each road against the level road: the rows that fail, more than 0.5 % of the
/// valid steps more than 10 % off or a car valid less than half as often as on the level.
fn longitudinal_failures(m: &Manoeuvre, roads: &[(String, Slopes)]) -> Vec<String> {
    let level = longitudinal_on(m, &Slopes::default());
    let mut failures = Vec::new();
    for (road, slopes) in roads {
        let rows = longitudinal_on(m, slopes);
        let (valid, wrong) = rows.iter().fold((0, 0), |(v, w), r| (v + r.1, w + r.2));
        let per_car: Vec<String> = rows
            .iter()
            .zip(&level)
            .map(|(r, l)| format!("{} {} (level {})", r.0, r.1, l.1))
            .collect();
        let line = format!(
            "{}, {road}: valid and more than 10 % off {wrong} of {valid}; valid {}",
            m.name,
            per_car.join(", ")
        );
        eprintln!("{line}");
        let scarce = rows.iter().zip(&level).any(|(r, l)| 2 * r.1 < l.1);
        if wrong as f64 > 0.005 * valid as f64 || scarce {
            failures.push(line);
        }
    }
    failures
}

/// Traction and braking on grades: the accelerometer reads a grade's `g sin θ` beyond the
/// speed's change, and the speed filter learns it as an offset of a_x within half a second,
/// and follows a grade that changes under the wheels. Wheel spin on μ 0.2, a 0.3 g braking on
/// μ 0.3, ABS on ice (μ 0.15) and a 0.4 g braking on μ 0.5 (under 0.8 μ g: not valid on the
/// level), on 2 % and 6 % climbs and descents and on a road that goes from level to 6 % over
/// 15–20 m during the manoeuvre (a sharp sag or crest), and on ±3 % banks (none more than
/// 10 % off; before each wheel's own slip, the SUV's wheel spin there read 0.17–0.18 on μ
/// 0.2, valid and more than 10 % off on 107 and 140 of its about 700 valid steps). Asserted: on
/// every row at most 0.5 % of the valid steps more than 10 % off, and each car valid at
/// least half as often as on the level road. Before the speed filter was a Kalman filter,
/// wheel spin on ±6 % was valid and more than 10 % off on 28–100 % of its valid steps on
/// every car, and the 0.4 g braking uphill on nearly all. A change over 7 m (a ramp's) is too
/// fast: with the accelerometer reading 0.02 m/s² low, wheel spin into a descent read
/// 10–11.5 % low on 19 of 1,563 valid steps.
#[test]
fn traction_and_braking_on_grades_read_the_road() {
    let mut failures = Vec::new();
    for m in manoeuvres() {
        let (from, to) = m.grade_change;
        let mut roads: Vec<(String, Slopes)> = Vec::new();
        for grade in [-0.06, -0.02, 0.02, 0.06] {
            roads.push((
                format!("a {:+.0} % grade", 100.0 * grade),
                Slopes::uniform(grade, 0.0),
            ));
        }
        for grade in [-0.06, 0.06] {
            roads.push((
                format!("level to {:+.0} % at {from}-{to} m", 100.0 * grade),
                Slopes {
                    grade: vec![(from, 0.0), (to, grade)],
                    bank: Vec::new(),
                },
            ));
        }
        roads.extend(banks());
        failures.extend(longitudinal_failures(&m, &roads));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
