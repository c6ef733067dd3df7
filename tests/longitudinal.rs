//! The longitudinal path (issue 11 §3) from outside: the truth simulator brakes, accelerates
//! and cycles its ABS with wheel speeds in the samples, and the estimator reads μ from them.
//! Targets: valid within 0.5 s of a braking at ≥ 0.8 μ g, within 5 %; straight driving ≤ 1 %
//! valid; the normal drive's availability printed with and without wheel speeds. The WHEEL_SPEEDS
//! frames the simulator writes are decoded by cantools.

mod support;

use frictiond::estimator::vehicle::GRAVITY;
use frictiond::estimator::{EstimatorParams, Method};
use frictiond::reproduce::run_on;
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Turn};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use frictiond::trace::SensorSample;

/// A car's own parameters with its drag and rolling resistance, as a user who knows the car
/// would configure them (the longitudinal force is `m a_x` plus these).
fn params_of(car: Car) -> EstimatorParams {
    car.truth().estimator_params_with_resistance()
}

fn params() -> EstimatorParams {
    params_of(Car::Paper)
}

fn drive_of(car: Car, kind: ScenarioKind, o: &Overrides, turn: Turn) -> Vec<SensorSample> {
    let sc = Scenario::new(kind, o).turning(turn);
    simulate(
        &sc,
        &car.truth(),
        &SensorModel::default().with_wheel_speeds(),
    )
}

fn drive(kind: ScenarioKind, o: &Overrides, turn: Turn) -> Vec<SensorSample> {
    drive_of(Car::Paper, kind, o, turn)
}

struct Braking {
    decel_g: f64,
    first_valid: Option<f64>,
    worst_error: f64,
    valid: usize,
}

fn braking(car: Car, mu: f64, g: f64) -> Braking {
    let o = Overrides {
        mu: Some(mu),
        accel_g: Some(g),
        ..Default::default()
    };
    let samples = drive_of(car, ScenarioKind::Brake, &o, Turn::Left);
    let run = run_on(Method::Hierarchical, samples, params_of(car));
    // The braking starts at 2 s; its deceleration once the load has transferred.
    let window: Vec<f64> = (run.samples.iter())
        .filter(|s| (2.5..4.0).contains(&s.t))
        .map(|s| -s.ax)
        .collect();
    let decel_g = window.iter().sum::<f64>() / window.len() as f64 / GRAVITY;
    let valid: Vec<_> = run.estimates.iter().filter(|e| e.valid).collect();
    Braking {
        decel_g,
        first_valid: valid.first().map(|e| e.t - 2.0),
        worst_error: valid
            .iter()
            .map(|e| (e.mu - mu).abs() / mu)
            .fold(0.0, f64::max),
        valid: valid.len(),
    }
}

#[test]
fn a_braking_at_0_8_mu_g_is_valid_within_half_a_second_and_within_5_percent() {
    println!("car        μ   asked  decel  first valid   valid  worst error");
    let mut checked = 0;
    for car in Car::ALL {
        for mu in [0.3, 0.5, 0.9] {
            for g in [0.2, 0.4, 0.6] {
                let b = braking(car, mu, g);
                println!(
                    "{car:<9}  {mu:.1}  {g:.1} g  {:.2} g  {:>9}  {:>6}  {:.1} %",
                    b.decel_g,
                    b.first_valid
                        .map_or("never".into(), |t| format!("{t:.2} s")),
                    b.valid,
                    100.0 * b.worst_error
                );
                // Whatever the braking, a valid μ is never more than 10 % off.
                assert!(
                    b.worst_error <= 0.10,
                    "{car} μ {mu}, {g} g: {:.3}",
                    b.worst_error
                );
                if b.decel_g >= 0.8 * mu {
                    checked += 1;
                    let t = b.first_valid.expect("valid during a braking at ≥ 0.8 μ g");
                    assert!(t <= 0.5, "{car} μ {mu}, {g} g: first valid {t:.2} s after");
                    assert!(
                        b.worst_error <= 0.05,
                        "{car} μ {mu}, {g} g: {:.3}",
                        b.worst_error
                    );
                }
            }
        }
    }
    // On each car μ 0.3 at 0.4 and 0.6 g (ABS holds about 0.28 g), μ 0.5 at 0.6 g.
    assert!(checked >= 9, "{checked} brakings at ≥ 0.8 μ g");
}

#[test]
fn abs_on_ice_and_wheel_spin_on_snow_give_the_road_friction() {
    for car in Car::ALL {
        for (kind, mu, tolerance) in [
            (ScenarioKind::Abs, 0.15, 0.05),
            // Traction control cycles the spinning wheels; the valid samples read up to 8 %
            // high (11 % while the speed filter did not learn the a_x offset).
            (ScenarioKind::Accelerate, 0.2, 0.10),
        ] {
            let run = run_on(
                Method::Hierarchical,
                drive_of(car, kind, &Overrides::default(), Turn::Left),
                params_of(car),
            );
            let valid: Vec<_> = run.estimates.iter().filter(|e| e.valid).collect();
            let worst = valid
                .iter()
                .map(|e| (e.mu - mu).abs() / mu)
                .fold(0.0, f64::max);
            println!(
                "{car} {kind}: μ {mu}, {} valid, first at {:?} s, worst error {:.1} %",
                valid.len(),
                valid.first().map(|e| e.t),
                100.0 * worst
            );
            assert!(valid.len() > 100, "{car} {kind}: {} valid", valid.len());
            assert!(worst <= tolerance, "{car} {kind}: {worst:.3}");
        }
    }
}

/// An accelerometer offset of either sign, twice the 0.02 m/s² the estimator owns in its
/// deviation (`LongitudinalTuning::ax_offset`), in wheel spin on μ 0.2 and in ABS braking on
/// μ 0.15, on every car and four sensor seeds. The offset used to integrate into the speed the slip is taken against (a lead
/// of `offset × τ`): at −0.04 the paper's car read 12.5 % low on average, 79 % of its valid
/// steps more than 10 % off. What remains is the force's own error (`m × offset`, which a
/// grade's pull cannot be told from) and the seeds' scatter.
#[test]
fn an_accelerometer_offset_of_either_sign_does_not_carry_traction_or_braking_off() {
    for (kind, mu) in [(ScenarioKind::Accelerate, 0.2), (ScenarioKind::Abs, 0.15)] {
        for car in Car::ALL {
            for offset in [-0.04, 0.04] {
                let (mut valid, mut wrong, mut error) = (0, 0, 0.0);
                for seed in 1..=4 {
                    let mut sensors = SensorModel {
                        seed,
                        ..Default::default()
                    }
                    .with_wheel_speeds();
                    sensors.ax.bias = offset;
                    let sc = Scenario::new(kind, &Overrides::default());
                    let samples = simulate(&sc, &car.truth(), &sensors);
                    let run = run_on(Method::Hierarchical, samples, params_of(car));
                    for e in run.estimates.iter().filter(|e| e.valid) {
                        valid += 1;
                        error += e.mu / mu - 1.0;
                        wrong += usize::from((e.mu - mu).abs() > 0.1 * mu);
                    }
                }
                let mean = error / valid as f64;
                let false_valid = wrong as f64 / valid as f64;
                println!(
                    "{car} {kind}, a_x offset {offset:+}: {valid} valid, mean error {:+.1} %, {:.1} % of them more than 10 % off",
                    100.0 * mean,
                    100.0 * false_valid
                );
                assert!(valid > 400, "{car} {kind} {offset}: {valid} valid");
                assert!(
                    mean.abs() <= 0.06,
                    "{car} {kind} {offset}: mean error {mean:.3}"
                );
                assert!(
                    false_valid <= 0.10,
                    "{car} {kind} {offset}: {false_valid:.3}"
                );
            }
        }
    }
}

#[test]
fn straight_driving_without_braking_is_hardly_ever_valid() {
    for car in Car::ALL {
        for mu in [0.4, 0.9] {
            let o = Overrides {
                mu: Some(mu),
                ..Default::default()
            };
            let run = run_on(
                Method::Hierarchical,
                drive_of(car, ScenarioKind::Straight, &o, Turn::Left),
                params_of(car),
            );
            let share = run.estimates.iter().filter(|e| e.valid).count() as f64
                / run.estimates.len() as f64;
            println!(
                "{car} straight, μ {mu}, with wheel speeds: {:.2} % valid",
                100.0 * share
            );
            assert!(share <= 0.01, "{car} μ {mu}: {share}");
        }
    }
}

/// Share of the time valid, and of the time valid but more than 10 % off the truth.
fn availability(samples: &[SensorSample], with_wheels: bool) -> (f64, f64) {
    let samples: Vec<_> = if with_wheels {
        samples.to_vec()
    } else {
        samples
            .iter()
            .map(SensorSample::without_wheel_speeds)
            .collect()
    };
    let run = run_on(Method::Hierarchical, samples, params());
    let n = run.estimates.len() as f64;
    let (mut valid, mut wrong) = (0.0, 0.0);
    for (s, e) in run.samples.iter().zip(&run.estimates) {
        if e.valid {
            valid += 1.0;
            let truth = s.mu_true.expect("simulated");
            if (e.mu - truth).abs() > 0.1 * truth {
                wrong += 1.0;
            }
        }
    }
    (valid / n, wrong / n)
}

#[test]
fn the_normal_drive_is_available_more_often_with_wheel_speeds() {
    println!("normal drive (600 s)  lateral only          with wheel speeds");
    for turn in Turn::BOTH {
        let samples = drive(ScenarioKind::NormalDrive, &Overrides::default(), turn);
        let (lateral, lateral_wrong) = availability(&samples, false);
        let (both, both_wrong) = availability(&samples, true);
        println!(
            "{turn:>5}  valid {:5.1} % (wrong {:.2} %)   valid {:5.1} % (wrong {:.2} %)",
            100.0 * lateral,
            100.0 * lateral_wrong,
            100.0 * both,
            100.0 * both_wrong
        );
        assert!(both > lateral, "{turn}: {both} vs {lateral}");
    }
}

#[test]
fn the_simulated_wheel_speeds_go_on_the_bus_as_cantools_decodes_them() {
    let dir = support::temp_dir();
    let (csv, log) = (dir.path().join("brake.csv"), dir.path().join("brake.log"));
    let s = support::frictiond()
        .args(["simulate", "--scenario", "brake", "--mu", "0.3", "--csv"])
        .arg(&csv)
        .arg("--candump")
        .arg(&log)
        .status()
        .expect("frictiond simulate");
    assert!(s.success());
    let script = r##"
import sys, json, cantools
db = cantools.database.load_file("dbc/frictiond.dbc")
m = db.get_message_by_name("WHEEL_SPEEDS")
out = []
with open(sys.argv[1]) as f:
    for line in f:
        _, _, frame = line.split()
        ident, data = frame.split("#")
        if int(ident, 16) == m.frame_id:
            out.append(m.decode(bytes.fromhex(data)))
print(json.dumps(out))
"##;
    let o = support::python()
        .arg("-c")
        .arg(script)
        .arg(&log)
        .output()
        .expect("python3 with cantools");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let decoded: Vec<serde_json::Value> = serde_json::from_slice(&o.stdout).unwrap();
    let file = std::fs::File::open(&csv).unwrap();
    let samples = frictiond::trace::read_samples(&csv, file).unwrap();
    assert_eq!(
        decoded.len(),
        samples.len(),
        "one WHEEL_SPEEDS frame per 10 ms sample"
    );
    let mut slipped = 0;
    for (d, s) in decoded.iter().zip(&samples) {
        for (signal, value) in [
            ("WHEEL_SPEED_FL", s.wheel_fl),
            ("WHEEL_SPEED_FR", s.wheel_fr),
            ("WHEEL_SPEED_RL", s.wheel_rl),
            ("WHEEL_SPEED_RR", s.wheel_rr),
        ] {
            let kph = value.expect("simulate writes the wheel speeds") * 3.6;
            let got = d[signal].as_f64().unwrap();
            assert!(
                (got - kph).abs() <= 0.0051,
                "t {}: {signal} {got} vs {kph}",
                s.t
            );
        }
        // Braking, the wheels turn slower than the car moves.
        if s.wheel_rl.unwrap() < 0.98 * s.speed {
            slipped += 1;
        }
    }
    assert!(
        slipped > 50,
        "{slipped} samples with the rear wheels slipping"
    );
}
