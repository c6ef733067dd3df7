//! The estimator issue's acceptance criteria, on the truth simulator with sensor noise on:
//! what `frictiond reproduce` prints, asserted.

use frictiond::estimator::Method;
use frictiond::reproduce::{TRUE_MU_RAMP, run, run_all};
use frictiond::sim::scenario::Overrides;
use frictiond::sim::{Scenario, ScenarioKind, SensorModel};

#[test]
fn paper_tests_meet_the_bar() {
    let report = run_all(1, true);
    for r in &report.ramps {
        let [ours, mhe] = r.settled;
        // Hierarchical: within 0.008 of the truth (98 %) at every level.
        assert!(
            (ours - TRUE_MU_RAMP).abs() <= 0.008,
            "ramp {} deg: settled {ours}",
            r.steer_deg
        );
        // Baseline at least as accurate as the paper's MHE.
        let paper_mhe_error = (r.paper[1] - TRUE_MU_RAMP).abs();
        assert!(
            (mhe - TRUE_MU_RAMP).abs() <= paper_mhe_error,
            "MHE ramp {} deg: settled {mhe}",
            r.steer_deg
        );
    }
    let steps = &report.mu_steps[0];
    assert!(steps.mae <= 0.01, "mu-steps mean abs error {}", steps.mae);
    assert_eq!(steps.recoveries.len(), 3);
    for rec in &steps.recoveries {
        let after = rec.after.unwrap_or(f64::INFINITY);
        assert!(
            after <= 1.0,
            "recovery after the step at {} s: {after} s",
            rec.t
        );
    }
    for (mu, per) in &report.straight {
        for (valid_share, worst) in per {
            assert!(
                *valid_share <= 0.01,
                "straight mu {mu}: {valid_share} valid"
            );
            assert!(*worst <= 0.1, "straight mu {mu}: worst valid error {worst}");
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
fn a_sine_steer_on_low_friction_is_estimated_while_excited() {
    let sc = Scenario::new(
        ScenarioKind::Sine,
        &Overrides {
            mu: Some(0.3),
            steer_deg: Some(3.0),
            ..Default::default()
        },
    );
    let r = run(Method::Hierarchical, &sc, &SensorModel::default());
    let (mean, _) = r.valid_errors().expect("some samples are valid");
    assert!(mean < 0.03, "mean abs error over valid samples {mean}");
    // The sine passes through zero slip twice a period, so only part of it is observable.
    assert!(r.valid_share() > 0.05, "valid share {}", r.valid_share());
}
