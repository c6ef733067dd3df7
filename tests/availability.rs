//! Availability, false-valid rate and the coverage of the bounds over 240 seeded drives
//! (issue 11): what `frictiond reproduce` prints, asserted.

use std::sync::LazyLock;

use frictiond::availability::{AvailabilityReport, measure};
use frictiond::sim::cars::Car;

static REPORT: LazyLock<AvailabilityReport> = LazyLock::new(|| {
    let r = measure(&Car::ALL, 4);
    eprintln!("{r}");
    r
});

#[test]
fn the_bounds_cover_the_truth_as_they_claim_and_are_informative() {
    let t = &REPORT.total;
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
        if name.starts_with("ramp 3°") || name.starts_with("ramp 6°") {
            assert!(
                t.availability() > 0.5,
                "{name}: {:.3} valid",
                t.availability()
            );
        }
    }
}
