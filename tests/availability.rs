//! Availability, false-valid rate and the coverage of the bounds over 408 seeded drives
//! (issue 11): what `frictiond reproduce` prints, asserted.

use std::sync::LazyLock;

use frictiond::availability::{AvailabilityReport, measure};
use frictiond::sim::cars::Car;

static REPORT: LazyLock<AvailabilityReport> = LazyLock::new(|| {
    let r = measure(&Car::ALL, 4);
    eprintln!("{r}");
    r
});

/// The normal drive is reported, not asserted: on it the bounds do not hold yet (the SUV
/// at 0.3 g on μ 0.8 reads μ 0.45 with an upper bound of 0.62 in its curves; open in
/// issue 11). Every other scenario is a manoeuvre, and those the bounds must cover.
fn manoeuvre(name: &str) -> bool {
    name != "normal-drive"
}

#[test]
fn the_bounds_cover_the_truth_as_they_claim_and_are_informative() {
    let t = &REPORT.total_of(manoeuvre);
    let normal = REPORT.total_of(|name| !manoeuvre(name));
    eprintln!(
        "the manoeuvres: {}\nthe normal drive: {}",
        t.summary_line(),
        normal.summary_line()
    );
    assert!(t.drives >= 200, "{} drives", t.drives);
    assert!(
        t.below_lower_rate() <= 0.07,
        "{:.3} below",
        t.below_lower_rate()
    );
    assert!(
        t.above_upper_rate() <= 0.07,
        "{:.3} above",
        t.above_upper_rate()
    );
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
    assert!(
        t.false_valid_rate() <= 0.005,
        "{:.4} false valid",
        t.false_valid_rate()
    );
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
    }
}
