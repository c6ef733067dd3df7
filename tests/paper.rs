//! The estimator issue's acceptance criteria, on the truth simulator with sensor noise on:
//! what `frictiond reproduce` prints, asserted.

use std::sync::LazyLock;

use frictiond::estimator::Method;
use frictiond::reproduce::{Report, TRUE_MU_RAMP, run, run_all};
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Turn};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel};

/// Every test of `reproduce`, on every car, both ways: run once, asserted by the tests below.
static REPORT: LazyLock<Report> = LazyLock::new(|| run_all(1, true));

#[test]
fn the_paper_s_ramps_on_its_car_meet_the_paper_s_bar_in_both_directions() {
    let car = REPORT.car(Car::Paper);
    for r in car.ramps.iter().filter(|r| r.case.paper.is_some()) {
        let paper = r.case.paper.unwrap();
        for turn in Turn::BOTH {
            let runs = r.runs.get(turn);
            let (ours, mhe) = (runs.smhe_itm.settled, runs.mhe.settled);
            let deg = r.case.steer_deg;
            // Hierarchical: within 0.008 of the truth (98 %) at every level.
            assert!(
                (ours - TRUE_MU_RAMP).abs() <= 0.008,
                "ramp {deg} deg {turn}: settled {ours}"
            );
            // Baseline at least as accurate as the paper's MHE.
            let paper_mhe_error = (paper.mhe - TRUE_MU_RAMP).abs();
            assert!(
                (mhe - TRUE_MU_RAMP).abs() <= paper_mhe_error,
                "MHE ramp {deg} deg {turn}: settled {mhe}"
            );
        }
    }
}

/// Issue 9's target: every car, with its own parameters, within 2 % on every ramp in both
/// directions. Measured (seed 1): the worst is the SUV, -1.9 % on the 6° ramp at μ 0.8, then
/// the hatchback, -1.4 % at 120 km/h (never valid there).
#[test]
fn every_car_settles_within_two_percent_on_every_ramp_in_both_directions() {
    let mut failures = Vec::new();
    for car in &REPORT.cars {
        for r in &car.ramps {
            for turn in Turn::BOTH {
                let run = &r.runs.get(turn).smhe_itm;
                if r.error(run).abs() > 0.02 {
                    failures.push(format!(
                        "{} {:.1} deg mu {} {} km/h {turn}: {:.4} ({:+.2} %, {:.0} % valid)",
                        car.car,
                        r.case.steer_deg,
                        r.case.mu,
                        r.case.speed_kph,
                        run.settled,
                        100.0 * r.error(run),
                        100.0 * run.valid_share
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn mirror_images_agree_on_every_car() {
    let mut failures = Vec::new();
    for car in &REPORT.cars {
        for method in [Method::Hierarchical, Method::Mhe] {
            for r in &car.ramps {
                let (left, right) = (r.runs.left.get(method), r.runs.right.get(method));
                // Settled μ within 0.005 and valid share within 2 points, for both methods.
                // (While the MHE was valid on a confidence of 0.5 rather than a deviation,
                // its validity was marginal on the highway ramps and the hatchback's 6° ramp,
                // 12-54 % valid, and its mirror images differed by up to 15 points there.)
                let share_differs = (left.valid_share - right.valid_share).abs() > 0.02;
                if (left.settled - right.settled).abs() > 0.005 || share_differs {
                    failures.push(format!(
                        "{} {method:?} ramp {} deg mu {} {} km/h: left {:.4} ({:.1} %) right {:.4} ({:.1} %)",
                        car.car,
                        r.case.steer_deg,
                        r.case.mu,
                        r.case.speed_kph,
                        left.settled,
                        100.0 * left.valid_share,
                        right.settled,
                        100.0 * right.valid_share
                    ));
                }
            }
            let (left, right) = (
                car.mu_steps.left.get(method),
                car.mu_steps.right.get(method),
            );
            // Within 2 points, for both methods. With the S-MHE the paper's car is 1.4, the
            // SUV 2.0 (1.5 and 1.8 before each tire had its own slip angle; 2.8 on the
            // paper's car while its yaw equation started from the measured yaw rate); with
            // the MHE the paper's car is 1.8 (1.9 before the per-tire slips, 2.3 before the V_y
            // observer's adaptive noise, when this bound was 2.5). The MHE's validity comes
            // 0.1-0.2 s later in the right turn after each step. That is the tire's
            // asymmetry (p_Ey3 -0.63: a different curve each way), not the sensor biases:
            // with the tire made symmetric the two agree to the step (tests/mirror.rs).
            if (left.valid_share - right.valid_share).abs() > 0.02 {
                failures.push(format!(
                    "{} {method:?} mu-steps: valid left {:.3} right {:.3}",
                    car.car, left.valid_share, right.valid_share
                ));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Every car, turning either way, meets the paper's bar: mean error over the valid samples
/// 0.01, and back within 5 % of each new μ within 1 s of the step. (Before validity asked for
/// a small deviation, the hatchback's was 0.011 and the paper's car turning right took 2.0 s
/// after the 0.5 -> 0.3 step: samples taken while the rear axle's force changed fast read it
/// low; they are no longer used.)
#[test]
fn friction_steps_are_followed_on_every_car_in_both_directions() {
    let mut failures = Vec::new();
    for car in &REPORT.cars {
        for turn in Turn::BOTH {
            let (mae_bound, recovery_bound) = (0.01, 1.0);
            let steps = &car.mu_steps.get(turn).smhe_itm;
            if steps.mae.is_nan() || steps.mae > mae_bound {
                failures.push(format!("{} {turn}: mean abs error {}", car.car, steps.mae));
            }
            assert_eq!(steps.recoveries.len(), 3);
            for rec in &steps.recoveries {
                let after = rec.after.unwrap_or(f64::INFINITY);
                if after > recovery_bound {
                    failures.push(format!(
                        "{} {turn}: recovery after the step at {:.2} s: {after} s",
                        car.car, rec.t
                    ));
                }
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn straight_driving_is_not_valid_on_any_car() {
    for car in &REPORT.cars {
        for s in &car.straight {
            for turn in Turn::BOTH {
                for method in [Method::Hierarchical, Method::Mhe] {
                    let run = s.runs.get(turn).get(method);
                    assert!(
                        run.valid_share <= 0.01,
                        "{} straight mu {} {turn} {method:?}: {} valid",
                        car.car,
                        s.mu,
                        run.valid_share
                    );
                    assert!(
                        run.worst_valid_error <= 0.1,
                        "{} straight mu {} {turn} {method:?}: worst valid error {}",
                        car.car,
                        s.mu,
                        run.worst_valid_error
                    );
                }
            }
        }
    }
}

#[test]
fn the_estimate_never_is_nan_and_runs_are_deterministic() {
    let sc = Scenario::new(ScenarioKind::Sine, &Overrides::default());
    for method in [Method::Hierarchical, Method::Mhe] {
        let a = run(method, &sc, &SensorModel::default());
        let b = run(method, &sc, &SensorModel::default());
        assert_eq!(a.estimates, b.estimates);
        for e in &a.estimates {
            assert!(e.mu.is_finite() && e.confidence.is_finite() && e.fy_front.is_finite());
            assert!((0.0..=1.0).contains(&e.confidence));
        }
    }
}

#[test]
fn a_sine_steer_on_low_friction_is_never_falsely_valid_and_keeps_its_bounds() {
    // A 0.5 Hz slalom on μ 0.3 past the limit (the car spins out after 4 s). The transients
    // make the slip angles uncertain, so little is valid; what is must be right, for both
    // methods, and the hierarchical method's bounds must hold the truth. (The MHE's are
    // printed: 10.5 % outside turning left, where it reads 0.11 from the spin on, past the
    // peak at small forces, with a deviation that does not know it.)
    for turn in Turn::BOTH {
        let sc = Scenario::new(
            ScenarioKind::Sine,
            &Overrides {
                mu: Some(0.3),
                steer_deg: Some(3.0),
                ..Default::default()
            },
        )
        .turning(turn);
        for method in [Method::Hierarchical, Method::Mhe] {
            let r = run(method, &sc, &SensorModel::default());
            let mut outside = 0;
            for (e, s) in r.estimates.iter().zip(&r.samples) {
                let truth = s.mu_true.unwrap();
                assert!(
                    !e.valid || (e.mu - truth).abs() <= 0.1 * truth,
                    "{turn} {method:?}: valid and wrong: {e:?}"
                );
                outside += usize::from(truth < e.mu_lower || truth > e.mu_upper);
            }
            let share = outside as f64 / r.estimates.len() as f64;
            eprintln!(
                "{turn} {method:?}: truth outside the bounds {:.1} % of the time",
                100.0 * share
            );
            assert!(
                method == Method::Mhe || share <= 0.1,
                "{turn} {method:?}: truth outside the bounds {share:.3}"
            );
        }
    }
}
