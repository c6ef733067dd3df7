//! Restarts mid-turn, at random: a gap in the inputs of a random length at a random time in a
//! steady turn at the limit, on every car, turning either way, with the samples around it
//! arriving as the gateway delivers them (a jittered tick, held values, reader stalls; in a
//! quarter of the cases some steps twice at one time, as rows of a CSV may be). Whatever the pattern, the
//! estimator must never claim a wrong μ, must say again what it knows soon after the inputs
//! return, and its bounds must hold the truth. `tests/replay.rs` has the fixed cases (a 1 s
//! gap, reader stalls, the VM's capture); this is the search around them.

use frictiond::estimator::{Estimate, Method};
use frictiond::reproduce::run_on;
use frictiond::sim::cars::Car;
use frictiond::sim::scenario::{Overrides, Turn};
use frictiond::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use frictiond::trace::SensorSample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One random case: the drive and what happens to its samples.
#[derive(Debug)]
struct Case {
    car: Car,
    turn: Turn,
    steer_deg: f64,
    mu: f64,
    gap_start: f64,
    gap: f64,
}

/// The turns: steady from 3 s (the ramp's steer rises over 1–3 s), at the limit on each road.
const TURNS: [(f64, f64); 3] = [(3.0, 0.4), (4.0, 0.6), (6.0, 0.8)];
const DURATION: f64 = 14.0;

fn case(seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (steer_deg, mu) = TURNS[rng.random_range(0..TURNS.len())];
    Case {
        car: Car::ALL[rng.random_range(0..Car::ALL.len())],
        turn: Turn::BOTH[rng.random_range(0..2)],
        steer_deg,
        mu,
        gap_start: rng.random_range(5.0..8.0),
        gap: rng.random_range(0.05..2.5),
    }
}

/// The inputs' freshness timeout: older held values are stale, and no step is taken.
const TIMEOUT: f64 = 0.05;

/// What the estimator is given, the way the gateway gives it: a step every 10 ms, each up to
/// 3 ms late (the tick), with the newest sample that has arrived by then (each 0–2 ms after
/// its time; 3 % of the steps stall the reader for 10–50 ms, so that no new sample arrives
/// and the last one is held), none while the newest is older than the timeout; the samples
/// of the gap never arrive. With `duplicates`, 2 % of the steps come twice at one time, as
/// rows of a CSV may.
fn delivered(
    c: &Case,
    samples: &[SensorSample],
    duplicates: bool,
    rng: &mut ChaCha8Rng,
) -> Vec<SensorSample> {
    let gap = c.gap_start..c.gap_start + c.gap;
    let arrivals: Vec<(f64, &SensorSample)> = (samples.iter())
        .filter(|s| !gap.contains(&s.t))
        .map(|s| (s.t + rng.random_range(0.0..0.002), s))
        .collect();
    let mut out = Vec::with_capacity(samples.len());
    let (mut next, mut blocked_until, mut newest) = (0usize, f64::NEG_INFINITY, None);
    let mut tick = samples[0].t;
    while tick < DURATION {
        let t = tick + rng.random_range(0.0..0.003);
        if rng.random::<f64>() < 0.03 {
            blocked_until = t + rng.random_range(0.01..0.05);
        }
        if t >= blocked_until {
            while next < arrivals.len() && arrivals[next].0 <= t {
                newest = Some(arrivals[next].1);
                next += 1;
            }
        }
        if let Some(s) = newest.filter(|s| t - s.t <= TIMEOUT) {
            let step = SensorSample { t, ..*s };
            if duplicates && rng.random::<f64>() < 0.02 {
                out.push(step);
            }
            out.push(step);
        }
        tick += 0.01;
    }
    out
}

/// What one case gave.
struct Outcome {
    /// Valid at some step of the 0.5 s before the gap.
    valid_before: bool,
    /// From the inputs' return to the first step from which it is valid to the end, s.
    recovery: Option<f64>,
    /// Valid estimates, and those more than 10 % off the truth: in all, and in the second
    /// after the inputs' return (a repeated sample's estimate counts as one).
    valid: usize,
    false_valid: usize,
    false_valid_on_return: usize,
    /// Steps from 1 s after the return with the truth outside the bounds, of how many.
    outside: usize,
    after: usize,
}

fn outcome(c: &Case, estimates: &[Estimate]) -> Outcome {
    let back = c.gap_start + c.gap;
    let valid_before =
        (estimates.iter()).any(|e| e.valid && (c.gap_start - 0.5..c.gap_start).contains(&e.t));
    let after: Vec<&Estimate> = estimates.iter().filter(|e| e.t >= back).collect();
    let last_invalid = after.iter().rev().find(|e| !e.valid).map_or(back, |e| e.t);
    let recovery = (after.iter())
        .find(|e| e.t > last_invalid)
        .map(|e| e.t - back);
    let settled: Vec<&&Estimate> = after.iter().filter(|e| e.t >= back + 1.0).collect();
    let wrong = (estimates.iter()).filter(|e| e.valid && (e.mu - c.mu).abs() > 0.1 * c.mu);
    Outcome {
        valid_before,
        recovery,
        valid: estimates.iter().filter(|e| e.valid).count(),
        false_valid: wrong.clone().count(),
        false_valid_on_return: wrong.filter(|e| (back..back + 1.0).contains(&e.t)).count(),
        outside: (settled.iter())
            .filter(|e| !(e.mu_lower..=e.mu_upper).contains(&c.mu))
            .count(),
        after: settled.len(),
    }
}

/// Runs `cases` random cases with `method`; asserts no wrong valid μ in the second after the
/// inputs return, and at most `false_valid_share` of the valid steps wrong in all; valid
/// again to the end within `within` s of the return in every case valid before the gap; and
/// the truth within the bounds from 1 s after the return (5 % of the steps may miss, as
/// claimed).
fn assert_gaps_recovered(method: Method, cases: u64, within: f64, false_valid_share: f64) {
    let mut recoveries = Vec::new();
    let (mut outside, mut after, mut valid, mut false_valid) = (0, 0, 0, 0);
    let mut failures = Vec::new();
    for seed in 1..=cases {
        let c = case(seed);
        let scenario = Scenario::new(
            ScenarioKind::Ramp,
            &Overrides {
                steer_deg: Some(c.steer_deg),
                mu: Some(c.mu),
                duration: Some(DURATION),
                ..Default::default()
            },
        )
        .turning(c.turn);
        let truth = c.car.truth();
        let sensors = SensorModel {
            seed,
            ..Default::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
        let simulated = simulate(&scenario, &truth, &sensors);
        let samples = delivered(&c, &simulated, seed % 4 == 0, &mut rng);
        let run = run_on(method, samples, truth.estimator_params());
        let o = outcome(&c, &run.estimates);
        outside += o.outside;
        after += o.after;
        (valid, false_valid) = (valid + o.valid, false_valid + o.false_valid);
        if o.false_valid_on_return > 0 {
            failures.push(format!(
                "seed {seed}, {c:?}: {} valid steps more than 10 % off in the second after the return",
                o.false_valid_on_return
            ));
        }
        if o.valid_before {
            match o.recovery {
                Some(r) => recoveries.push((r, seed)),
                None => failures.push(format!("seed {seed}, {c:?}: not valid again to the end")),
            }
        }
    }
    assert!(
        !recoveries.is_empty(),
        "no case valid before the gap: {}",
        failures.join("\n")
    );
    recoveries.sort_by(|a, b| a.0.total_cmp(&b.0));
    let quantile = |q: f64| recoveries[((recoveries.len() - 1) as f64 * q) as usize];
    eprintln!(
        "{method:?}: {} of {cases} cases valid before the gap; recovery median {:.2} s, 90 % {:.2} s, worst {:.2} s \
         (seed {}); truth outside the bounds from 1 s after: {outside} of {after} steps; \
         valid and more than 10 % off: {false_valid} of {valid}",
        recoveries.len(),
        quantile(0.5).0,
        quantile(0.9).0,
        quantile(1.0).0,
        quantile(1.0).1,
    );
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(
        false_valid as f64 <= false_valid_share * valid as f64,
        "{false_valid} of {valid} valid steps more than 10 % off"
    );
    assert!(
        recoveries.len() as f64 >= 0.9 * cases as f64,
        "{} valid before",
        recoveries.len()
    );
    assert!(
        quantile(1.0).0 <= within,
        "worst recovery {:?}",
        quantile(1.0)
    );
    assert!(
        outside as f64 <= 0.05 * after as f64,
        "{outside} of {after} outside"
    );
}

/// Measured (100 cases): recovery median 0.02 s, 90 % 0.08 s, worst 0.58 s. (While the `V_y`
/// observer counted a restart's settling as drift, 0.03 and 0.15 s; with the unexplained
/// share of `FrontEnd::unexplained_share` that settling held the estimate invalid for up to
/// 1.5 s, so it is no longer counted.) No wrong valid μ,
/// the truth never outside the bounds. Before repeated times were passed over, the cases with
/// repeats took 2.1–7.3 s, and one was not valid again to the end; before a restart's `V_y`
/// was as unknown as a turn's, the 90 % point was 0.55 s and the worst 0.72 s.
#[test]
fn random_gaps_mid_turn_never_give_a_wrong_valid_mu_and_are_recovered_from() {
    assert_gaps_recovered(Method::Hierarchical, 100, 1.0, 0.0);
}

/// The MHE baseline, through the same front end (its 0.7 ms a step: 12 cases). Measured:
/// valid again 0.11–0.13 s after the return, no valid step of 11,185 more than 10 % off (1 of
/// 11,177 before each tire had its own slip angle: 10.25 %, 3.4 s after a gap; none in the
/// same cases without the gap). Before a restart's
/// `V_y` was as unknown as a turn's, 6 of the 12 cases were valid 10–12 % high 0.1–0.2 s after
/// the return (24 steps).
#[test]
fn random_gaps_mid_turn_are_recovered_from_by_the_mhe_too() {
    assert_gaps_recovered(Method::Mhe, 12, 1.5, 0.001);
}
