//! Mirror symmetry: a right turn is a left turn seen in a mirror, so the estimator must treat
//! both alike. Three levels:
//! - exact: random sample streams and their mirror images, with a tire that is itself
//!   symmetric (`p_Ey3 = 0`), give mirrored forces and lateral velocity and the same μ;
//! - on the truth simulator, with the paper's asymmetric tire and unmirrored sensor biases:
//!   the paper's tests agree left and right (asserted in `tests/paper.rs`); with every car's
//!   tire made symmetric, its mu-steps agree to the step, sensor biases and all;
//! - the real-car path: both directions as CAN traffic through `replay` (`tests/replay.rs`)
//!   and through the daemon on vcan (`tests/vcan.rs`).

use frictiond::estimator::{self, EstimatorParams, Measurement, Method, TireParams};
use frictiond::sim::vehicle::TruthParams;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A plausible but random drive: speed, steer, yaw rate and accelerations as random walks,
/// so that the estimator sees straight stretches, turns both ways and everything between.
fn random_drive(seed: u64, steps: usize) -> Vec<Measurement> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut m = Measurement {
        t: 0.0,
        speed: rng.random_range(12.0..30.0),
        ..Default::default()
    };
    let mut out = Vec::with_capacity(steps);
    let (mut yaw_gain, mut ay_gain) = (0.85_f64, 0.98_f64);
    for _ in 0..steps {
        m.t += 0.01;
        m.speed = (m.speed + rng.random_range(-0.05..0.05)).clamp(6.0, 40.0);
        m.steer = (m.steer + rng.random_range(-0.002..0.002)).clamp(-0.08, 0.08);
        // Yaw rate and a_y loosely follow the steer, with their own wander (random walks of
        // their gains, so that the forces do not jump every step, and noise): the estimator
        // must not care whether they are consistent, only that the mirror is.
        yaw_gain = (yaw_gain + rng.random_range(-0.01..0.01)).clamp(0.6, 1.1);
        ay_gain = (ay_gain + rng.random_range(-0.005..0.005)).clamp(0.9, 1.05);
        let kinematic = m.speed * m.steer / 2.6;
        m.yaw_rate = kinematic * yaw_gain + rng.random_range(-0.002..0.002);
        m.ay = m.yaw_rate * m.speed * ay_gain + rng.random_range(-0.1..0.1);
        m.ax = (m.ax + rng.random_range(-0.1..0.1)).clamp(-3.0, 2.0);
        out.push(m);
    }
    out
}

fn mirrored(m: &Measurement) -> Measurement {
    Measurement {
        steer: -m.steer,
        yaw_rate: -m.yaw_rate,
        ay: -m.ay,
        ..*m
    }
}

fn symmetric_params() -> EstimatorParams {
    let truth = TruthParams::default();
    // The tire's asymmetric terms: p_Ey3, and the slip-angle shift of the combined-slip
    // weight (r_By3).
    let tire = TireParams {
        p_ey3: 0.0,
        r_by3: 0.0,
        ..truth.tires[0].lateral.clone()
    };
    EstimatorParams::new(truth.vehicle, tire)
}

#[test]
fn mirrored_sample_streams_give_mirrored_forces_and_the_same_friction() {
    // The paper's method: the S-MHE and the inverse tire model are closed forms and
    // safeguarded Newton iterations, so the mirror holds to rounding. (The MHE baseline solves
    // its QPs with an interior-point method; on these random, physically inconsistent streams
    // it jumps apart by 1e-3 in μ at isolated steps. Its mirror is asserted on the truth
    // simulator's drives in tests/paper.rs.)
    let mut excited = 0;
    for seed in 1..=8 {
        let drive = random_drive(seed, 1500);
        let mut left = estimator::build(Method::Hierarchical, symmetric_params());
        let mut right = estimator::build(Method::Hierarchical, symmetric_params());
        for m in &drive {
            let (l, r) = (left.step(m), right.step(&mirrored(m)));
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * a.abs().max(1.0);
            let what = format!("seed {seed} t {:.2}: {l:?} vs {r:?}", m.t);
            assert!(close(l.fy_front, -r.fy_front), "{what}");
            assert!(close(l.fy_rear, -r.fy_rear), "{what}");
            assert!(close(l.vy, -r.vy), "{what}");
            assert!(close(l.mu, r.mu), "{what}");
            assert!(close(l.mu_front, r.mu_front), "{what}");
            assert!(close(l.mu_rear, r.mu_rear), "{what}");
            assert!(close(l.confidence, r.confidence), "{what}");
            assert!(close(l.mu_lower, r.mu_lower), "{what}");
            assert!(close(l.mu_upper, r.mu_upper), "{what}");
            assert_eq!(l.valid, r.valid, "{what}");
            excited += usize::from(l.confidence >= 0.5);
        }
    }
    // The drives must reach the estimates that count, or the equalities say little. (Random
    // streams are not consistent enough to be valid: they reach confidence, not validity.)
    eprintln!("{excited} confident steps");
    assert!(excited > 100, "{excited} confident steps");
}

#[test]
fn the_asymmetric_tire_is_the_only_asymmetry_in_a_simulated_turn() {
    // The paper's tire made symmetric, ideal sensors: the truth simulator's right turn is the
    // exact mirror of its left (camber, roll and wheel slip included), and so must the
    // estimate be (to rounding).
    use frictiond::reproduce::run;
    use frictiond::sim::scenario::{Overrides, Turn};
    use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
    let mut truth = TruthParams::default();
    // The tire's asymmetric terms: p_Ey3 in pure slip, and the slip-angle shifts of the
    // combined-slip weights (r_By3, r_Hx1).
    for t in truth.tires.iter_mut() {
        t.lateral.p_ey3 = 0.0;
        t.lateral.r_by3 = 0.0;
        t.combined.r_hx1 = 0.0;
    }
    let sc = Scenario::new(
        ScenarioKind::Ramp,
        &Overrides {
            mu: Some(0.3),
            steer_deg: Some(3.0),
            ..Default::default()
        },
    );
    let runs = Turn::BOTH.map(|turn| {
        let samples = simulate(&sc.turning(turn), &truth, &SensorModel::ideal());
        frictiond::reproduce::run_on(Method::Hierarchical, samples, truth.estimator_params())
    });
    let [left, right] = &runs;
    assert!(left.valid_share() > 0.1, "{}", left.valid_share());
    for (l, r) in left.estimates.iter().zip(&right.estimates) {
        assert!((l.mu - r.mu).abs() < 1e-6, "{l:?} vs {r:?}");
        assert!((l.mu_upper - r.mu_upper).abs() < 1e-6, "{l:?} vs {r:?}");
        assert_eq!(l.valid, r.valid, "{l:?} vs {r:?}");
    }
    // With the paper's own tire the right turn is not exact, but it is valid and accurate.
    let sc = sc.turning(Turn::Right);
    let r = run(Method::Hierarchical, &sc, &SensorModel::default());
    let (mean, _) = r
        .valid_errors()
        .expect("the right-hand sine is valid somewhere");
    assert!(mean < 0.03, "{mean}");
    assert!(r.valid_share() > 0.05, "{}", r.valid_share());
}

#[test]
fn what_keeps_the_mu_steps_mirror_images_apart_is_the_tire_s_asymmetry() {
    // mu-steps on every car, both methods, with sensor noise, quantization and the sensor
    // biases (which the mirror does not flip): with each car's own asymmetric tire the
    // valid shares left and right differ by up to 1.9 points (the MHE on the paper's car,
    // whose p_Ey3 of -0.63 makes the curvature factor 1 ∓ p_Ey3 1.63 one way and 0.37 the
    // other: a different curve). With that tire made symmetric (p_Ey3, r_By3, r_Hx1 zero), in
    // the truth and in the estimator alike, they agree to the step (measured: the same share
    // on every car, with both methods; 0.08 points with p_Ey3 alone zero), so no sign in the
    // estimator is left to find. (Nor did the biases matter, measured once but not asserted
    // here: without them μ moved by 1e-11, and no valid step changed.)
    use frictiond::reproduce::{drive, run_on};
    use frictiond::sim::cars::Car;
    use frictiond::sim::scenario::{Overrides, Turn};
    use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
    let sc = Scenario::new(ScenarioKind::MuSteps, &Overrides::default());
    let sensors = SensorModel::default();
    let mut report = Vec::new();
    for car in Car::ALL {
        let mut truth = car.truth();
        for t in truth.tires.iter_mut() {
            t.lateral.p_ey3 = 0.0;
            t.lateral.r_by3 = 0.0;
            t.combined.r_hx1 = 0.0;
        }
        for method in [Method::Hierarchical, Method::Mhe] {
            let [left, right] = Turn::BOTH.map(|turn| {
                let (sc, sensors) = drive(&sc, &sensors, turn);
                let samples = simulate(&sc, &truth, &sensors);
                run_on(method, samples, truth.estimator_params()).valid_share()
            });
            report.push(format!(
                "{car} {method:?}: valid left {:.2} %, right {:.2} %",
                100.0 * left,
                100.0 * right
            ));
            assert!(left > 0.2, "{car} {method:?} is valid on mu-steps: {left}");
            assert_eq!(left, right, "{car} {method:?}: the same steps valid");
        }
    }
    eprintln!("{}", report.join("\n"));
}
