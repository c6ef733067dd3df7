//! Issue 11's claims on a tally of seeded drives, as the availability tests assert them.

use frictiond::availability::Tally;

/// The truth below the lower bound and above the upper one at most 7 % of the time each
/// (5 % claimed, and a tolerance).
pub fn assert_covered(what: &str, t: &Tally) {
    assert!(
        t.below_lower_rate() <= 0.07,
        "{what}: {:.3} below",
        t.below_lower_rate()
    );
    assert!(
        t.above_upper_rate() <= 0.07,
        "{what}: {:.3} above",
        t.above_upper_rate()
    );
}

/// Valid means within 10 % of the truth: issue 11's bound on the share of valid steps further
/// off is 0.5 %, and some drives are held to less.
pub fn assert_false_valid_at_most(what: &str, t: &Tally, rate: f64) {
    assert!(
        t.false_valid_rate() <= rate,
        "{what}: {:.4} of the valid steps more than 10 % off",
        t.false_valid_rate()
    );
}
