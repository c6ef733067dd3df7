//! A body-fixed IMU: a production ESC cluster sits on the body, which rolls in a turn and
//! pitches in a braking, and its accelerometers read gravity's share along their tilted axes
//! (`a_y cos φ + g sin φ`: 9–12 % more than the road-plane `a_y` at 5–7°/g). The truth
//! simulator's `SensorModel::imu_on_body` reads them so; the estimator levels them with the
//! car's configured roll and pitch gradients (`[vehicle] imu_on_body`). Every car, both turns,
//! the paper's ramps and the longitudinal manoeuvres.

mod support;

use frictiond::estimator::Method;
use frictiond::reproduce::{drive, run_on};
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Turn};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use support::coverage::{assert_covered, assert_false_valid_at_most};

/// Over every car and both turns: the worst settled error (the mean of the last 2 s,
/// relative), and the valid steps more than 10 % off.
fn run(kind: ScenarioKind, o: &Overrides, mu: f64, level: bool) -> (f64, usize, usize) {
    let (mut worst, mut valid, mut wrong) = (0.0f64, 0, 0);
    for car in Car::ALL {
        for turn in Turn::BOTH {
            let sensors = SensorModel::default()
                .with_wheel_speeds()
                .with_imu_on_body();
            let (scenario, sensors) = drive(&Scenario::new(kind, o), &sensors, turn);
            let truth = car.truth();
            let mut params = truth.estimator_params_with_resistance();
            params.vehicle.imu_on_body = level;
            let samples = simulate(&scenario, &truth, &sensors);
            let run = run_on(Method::Hierarchical, samples, params);
            let settled = run.mean_mu_after(scenario.duration - 2.0);
            worst = worst.max((settled / mu - 1.0).abs());
            for (e, s) in run.estimates.iter().zip(&run.samples) {
                let truth = s.mu_true.expect("the simulator knows its road");
                if e.valid {
                    valid += 1;
                    wrong += usize::from((e.mu - truth).abs() > 0.1 * truth);
                }
            }
        }
    }
    (worst, valid, wrong)
}

/// Measured: levelled, the 2.5°, 4° and 6° ramps settle within 1.5, 2.2 and 3.1 % and the
/// manoeuvres within 2.0 %, none valid and more than 10 % off; taken as road-plane
/// accelerations, the ramps read 17, 16 and 13 % high (55, 44 and 30 % before the `V_y`
/// observer's adaptive noise took the roll's `g sin φ` out of its kinematics, as a bank's), and
/// never valid (the deviation owns the accelerometer's unexplained share). Asserted: within
/// 3.5 % levelled, the ramps more than 10 % off without, and none valid and wrong either way.
#[test]
fn a_body_fixed_imu_is_levelled_by_the_roll_and_pitch_gradients() {
    let ramp = |steer_deg: f64, mu: f64| Overrides {
        steer_deg: Some(steer_deg),
        mu: Some(mu),
        ..Default::default()
    };
    let mut failures = Vec::new();
    for (name, kind, o, mu) in [
        ("2.5° ramp, μ 0.4", ScenarioKind::Ramp, ramp(2.5, 0.4), 0.4),
        ("4° ramp, μ 0.6", ScenarioKind::Ramp, ramp(4.0, 0.6), 0.6),
        ("6° ramp, μ 0.8", ScenarioKind::Ramp, ramp(6.0, 0.8), 0.8),
        (
            "0.3 g braking, μ 0.3",
            ScenarioKind::Brake,
            Overrides {
                mu: Some(0.3),
                accel_g: Some(0.3),
                ..Default::default()
            },
            0.3,
        ),
        ("ABS, μ 0.15", ScenarioKind::Abs, Overrides::default(), 0.15),
        (
            "wheel spin, μ 0.2",
            ScenarioKind::Accelerate,
            Overrides::default(),
            0.2,
        ),
    ] {
        let (worst, valid, wrong) = run(kind, &o, mu, true);
        let (unlevelled, unlevelled_valid, unlevelled_wrong) = run(kind, &o, mu, false);
        let line = format!(
            "{name}: levelled, worst settled error {:.1} %, valid and more than 10 % off {wrong} \
             of {valid}; not levelled, {:.1} %, {unlevelled_wrong} of {unlevelled_valid}",
            100.0 * worst,
            100.0 * unlevelled
        );
        eprintln!("{line}");
        let ramp = kind == ScenarioKind::Ramp;
        if worst > 0.035 || wrong > 0 || unlevelled_wrong > 0 || (ramp && unlevelled <= 0.10) {
            failures.push(line);
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Issue 11's claims with a body-fixed IMU: every scenario of the availability test on every
/// car, both turns, one sensor seed (102 drives). Measured levelled: valid 7.7 % of the steps,
/// 0.01 % of them more than 10 % off, the truth below the lower bound 0.0 % and above the
/// upper 0.5 % (the road-plane IMU's 7.5, 0.01, 0.0 and 0.5 % on this seed). Not levelled (a config that
/// leaves `imu_on_body` out), the ramps read 13–17 % high, but the share of `a_y` that the
/// kinematics leave unexplained is owned by the deviation (`FrontEnd::unexplained_share`):
/// valid 1.3 %, 0.05 % of them more than 10 % off, the truth below the lower bound 0.1 %,
/// above the upper 2.3 % (without it: valid 4.7 %, 43 % of them more than 10 % off, below
/// the lower bound 5.0 %). Asserted either way as the availability test does: the truth
/// outside each bound at most 7 % of the steps, at most 0.5 % of the valid steps more than
/// 10 % off; levelled, the 3° ramp valid at least half the time.
#[test]
fn validity_and_bounds_hold_with_a_body_fixed_imu_levelled_or_not() {
    use frictiond::availability::{Imu, measure_with};
    let unlevelled = measure_with(
        Method::Hierarchical,
        &Car::ALL,
        1,
        Imu::OnBodyNotLevelled,
        |_| true,
    );
    eprintln!("not levelled: {unlevelled}");
    let t = &unlevelled.total;
    eprintln!("all, not levelled: {}", t.summary_line());
    assert_covered("not levelled", t);
    assert_false_valid_at_most("not levelled", t, 0.005);
    let r = measure_with(Method::Hierarchical, &Car::ALL, 1, Imu::OnBody, |_| true);
    eprintln!("{r}");
    let t = &r.total;
    eprintln!("all: {}", t.summary_line());
    assert_eq!(t.drives, 102, "{} drives", t.drives);
    assert_covered("levelled", t);
    assert_false_valid_at_most("levelled", t, 0.005);
    let (_, ramp) = (r.by_scenario.iter())
        .find(|(name, _)| name.starts_with("ramp 3°"))
        .expect("the 3° ramp is a scenario");
    assert!(
        ramp.availability() > 0.5,
        "3° ramp: {:.3} valid",
        ramp.availability()
    );
}
