//! Availability, false-valid rate and the coverage of the bounds over 408 seeded drives
//! (issue 11): what `frictiond reproduce` prints, asserted.

use std::sync::LazyLock;

mod support;

use frictiond::availability::{AvailabilityReport, Tally, measure};
use frictiond::sim::cars::Car;
use support::coverage::{assert_covered, assert_false_valid_at_most};

static REPORT: LazyLock<AvailabilityReport> = LazyLock::new(|| {
    let r = measure(&Car::ALL, 4);
    eprintln!("{r}");
    r
});

/// The manoeuvres, apart from the ten-minute normal drive, whose steps outnumber all the
/// others four to one.
fn manoeuvre(name: &str) -> bool {
    name != "normal-drive"
}

/// Issue 11's claim, over all drives of all scenarios and cars, over the manoeuvres on their
/// own (so that the normal drive's many steps cannot hide them), and over the normal drive
/// alone. The normal drive was 7.3 % above its upper bound (the SUV 14.6 %) while the SUV's
/// axle split lagged its yaw moment and its `V_y` observer corrected μ from unexcited tires;
/// before the bounds owned a change of road since the last sample (`road_change_distance`)
/// it was 19.9 %.
#[test]
fn the_bounds_cover_the_truth_as_they_claim_and_are_informative() {
    let all = &REPORT.total;
    let manoeuvres = &REPORT.total_of(manoeuvre);
    let normal = REPORT.total_of(|name| !manoeuvre(name));
    eprintln!(
        "all: {}\nthe manoeuvres: {}\nthe normal drive: {}",
        all.summary_line(),
        manoeuvres.summary_line(),
        normal.summary_line()
    );
    assert!(all.drives >= 200, "{} drives", all.drives);
    for (what, t) in [
        ("all drives", all),
        ("the manoeuvres", manoeuvres),
        ("the normal drive", &normal),
    ] {
        assert_covered(what, t);
    }
    // A bound that is never informative does not count: on the normal drive the band is
    // 0.93 wide on average (a straight road's is 1.2). It was 0.79 while the SUV's rear and
    // its V_y observer read μ 0.3–0.35 on roads of 0.6–0.9: narrower, and 14.6 % above.
    assert!(
        normal.mean_width() < 0.95,
        "the normal drive: mean width {:.3}",
        normal.mean_width()
    );
    // A steady turn at the limit with a little drive force: the longitudinal path has
    // nothing to add there. Once its speed filter learnt the a_x offset, and before its
    // combined-slip weights were doubted (`LongitudinalTuning::combined_slip_error`), it
    // pulled the SUV's 6° ramp 5 % low, the truth above the upper bound in 0.5 % of the
    // SUV's steps (0.17 % of the ramp's over the three cars): each car on its own.
    for (car, tallies) in &REPORT.by_car_and_scenario {
        for ((name, _), t) in REPORT.by_scenario.iter().zip(tallies) {
            if name.starts_with("ramp") {
                assert!(
                    t.above_upper_rate() <= 0.001,
                    "{car}, {name}: truth above the upper bound {:.2} %",
                    100.0 * t.above_upper_rate()
                );
            }
        }
    }
    // Informative where the tires are excited; on a straight road all that is known is
    // [what the car uses, the top of the range].
    for (name, t) in &REPORT.by_scenario {
        if name.starts_with("ramp") || name.starts_with("mu-steps") {
            assert!(
                t.mean_width() < 0.45,
                "{name}: mean width {:.3}",
                t.mean_width()
            );
        }
        // On a gentle sine one axle often has evidence while the other has none yet: 0.41
        // and 0.48 wide since that axle's evidence counts (0.87 and 1.09 while a never-sampled
        // axle made the fused deviation NaN, `fuse_sigma`).
        if name.starts_with("sine 2°") {
            assert!(
                t.mean_width() < 0.6,
                "{name}: mean width {:.3}",
                t.mean_width()
            );
        }
        if name.starts_with("straight") {
            assert!(
                t.mean_width() > 1.0,
                "{name}: mean width {:.3}",
                t.mean_width()
            );
        }
    }
}

#[test]
fn valid_means_within_ten_percent() {
    let t = &REPORT.total;
    assert_false_valid_at_most("all drives", t, 0.005);
    for (name, t) in &REPORT.by_scenario {
        if name.starts_with("straight") {
            assert!(
                t.availability() <= 0.01,
                "{name}: {:.3} valid",
                t.availability()
            );
        }
        // Straight-line traction on μ 0.2 and ABS on ice: the longitudinal path, from wheel
        // speeds.
        let longitudinal = name.starts_with("accelerate") || name.starts_with("abs");
        if longitudinal {
            assert!(
                t.availability() > 0.3,
                "{name}: {:.3} valid",
                t.availability()
            );
        }
        if name.starts_with("ramp 3°") || name.starts_with("ramp 6°") {
            assert!(
                t.availability() > 0.5,
                "{name}: {:.3} valid",
                t.availability()
            );
        }
        // A road that changes under a car at the limit: not valid on the old road once the
        // front wheels are on the new one (0 %; 1.15 % while the mean was held valid through
        // the sudden drop of force, `Transient::is_checkable`).
        if name.starts_with("mu-steps") {
            assert_mu_steps_false_valid_at_most_a_tenth_of_a_percent(name, t);
        }
        // A driven axle reaching a grippier road at its traction limit: its wheels stop
        // slipping at the same force, and the longitudinal path's μ of the old road is not
        // valid then (0.01 %; 0.15 % while it was, `Longitudinal::is_checkable`).
        if name.starts_with("normal-drive") {
            assert_false_valid_at_most(name, t, 0.0005);
        }
    }
}

/// Mu-steps' false-valid rate, whose steps were all on the old road before
/// `Transient::is_checkable`.
fn assert_mu_steps_false_valid_at_most_a_tenth_of_a_percent(name: &str, t: &Tally) {
    assert_false_valid_at_most(name, t, 0.001);
}

/// The MHE baseline's bounds, over the lateral manoeuvres (ramps, mu-steps, sines; on the
/// others it is never excited and its bounds are all the range), one sensor seed: 54 drives.
/// Its 0.65–0.76 ms a step (reproduce's median) makes more seeds a long test:
/// `FRICTIOND_MHE_SEEDS=3` runs 162.
/// Measured with 3 seeds over every manoeuvre (288 drives, 503 s): truth below the lower bound
/// 0.5 %, above the upper 0.4 % (the worst, the 2° sine on μ 0.4: 5.6 % below), false valid
/// 0.02 %, valid 20.6 %.
#[test]
fn the_mhe_s_bounds_cover_the_truth_as_they_claim() {
    let seeds = std::env::var("FRICTIOND_MHE_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let lateral = |name: &str| {
        ["ramp", "mu-steps", "sine"]
            .iter()
            .any(|k| name.starts_with(k))
    };
    let r = frictiond::availability::measure_with(
        frictiond::estimator::Method::Mhe,
        &Car::ALL,
        seeds,
        frictiond::availability::Imu::RoadPlane,
        lateral,
    );
    eprintln!("{r}");
    let t = &r.total;
    assert_eq!(t.drives, 54 * seeds, "{} drives", t.drives);
    assert_covered("the MHE's lateral manoeuvres", t);
    assert_false_valid_at_most("the MHE's lateral manoeuvres", t, 0.005);
    // Valid where the hierarchical method is (the 3°, 4° and 6° ramps: 66.8–68.7 % over 288).
    for (name, t) in &r.by_scenario {
        if name.starts_with("mu-steps") {
            assert_mu_steps_false_valid_at_most_a_tenth_of_a_percent(name, t);
        }
        if ["ramp 3°", "ramp 4°", "ramp 6°"]
            .iter()
            .any(|r| name.starts_with(r))
        {
            assert!(
                t.availability() > 0.5,
                "{name}: {:.3} valid",
                t.availability()
            );
        }
    }
}
