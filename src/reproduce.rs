//! The paper's tests (Section 5), run with both methods on the truth simulator, and their
//! metrics:
//!
//! - **settled μ** of a ramp: the mean estimate over the last 2 s; accuracy `1 − |μ̂ − μ|/μ`;
//! - **mean absolute error** of `mu-steps` over the valid samples, against the truth the
//!   wheels stand on (load-weighted across the four wheels);
//! - **recovery** after each friction step: from the moment the front wheels reach the new
//!   surface to the first sample from which the estimate stays within 5 % of the new μ until
//!   the next step;
//! - **straight**: the share of valid samples, and the largest error among them;
//! - **compute time** per step: median over the ramp at 2.5°, as the paper reports it.

use std::fmt;
use std::time::Instant;

use crate::estimator::{self, Estimate, EstimatorParams, Method};
use crate::sim::scenario::Overrides;
use crate::sim::vehicle::TruthParams;
use crate::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use crate::trace::SensorSample;

/// One run of one estimator on one drive.
pub struct Run {
    pub samples: Vec<SensorSample>,
    pub estimates: Vec<Estimate>,
    /// Per-step compute time, ns, sorted.
    pub step_ns: Vec<u64>,
}

impl Run {
    pub fn median_ns(&self) -> u64 {
        self.step_ns
            .get(self.step_ns.len() / 2)
            .copied()
            .unwrap_or(0)
    }

    /// Mean estimate over `t ≥ from`.
    pub fn mean_mu_after(&self, from: f64) -> f64 {
        let v: Vec<f64> = self
            .estimates
            .iter()
            .filter(|e| e.t >= from)
            .map(|e| e.mu)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    }

    /// Share of valid samples.
    pub fn valid_share(&self) -> f64 {
        self.estimates.iter().filter(|e| e.valid).count() as f64
            / self.estimates.len().max(1) as f64
    }

    /// Mean and largest absolute error over the valid samples (None if none is valid).
    pub fn valid_errors(&self) -> Option<(f64, f64)> {
        let errors: Vec<f64> = self
            .estimates
            .iter()
            .zip(&self.samples)
            .filter(|(e, _)| e.valid)
            .filter_map(|(e, s)| s.mu_true.map(|m| (e.mu - m).abs()))
            .collect();
        if errors.is_empty() {
            return None;
        }
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        Some((mean, errors.iter().cloned().fold(0.0, f64::max)))
    }

    /// For each change of the truth μ, how long the estimate took to be within `band` of the
    /// new value for good.
    pub fn recoveries(&self, band: f64) -> Vec<Recovery> {
        let truth: Vec<f64> = self
            .samples
            .iter()
            .map(|s| s.mu_true.unwrap_or(f64::NAN))
            .collect();
        // A step starts where the truth first leaves its settled value (the front wheels
        // reach the new surface); the new value is the truth a second later, once all four
        // wheels are on it.
        let mut steps = Vec::new();
        let mut settled = truth.first().copied().unwrap_or(f64::NAN);
        let mut i = 0;
        while i < truth.len() {
            if (truth[i] - settled).abs() > 1e-9 {
                let later_t = self.samples[i].t + 1.0;
                let j = self
                    .samples
                    .partition_point(|s| s.t < later_t)
                    .min(truth.len() - 1);
                steps.push((i, settled, truth[j]));
                settled = truth[j];
                // Past the crossing: on to where all four wheels are on the new surface.
                while i < truth.len() && (truth[i] - settled).abs() > 1e-9 {
                    i += 1;
                }
            }
            i += 1;
        }
        let mut out = Vec::new();
        for (k, &(i, old, new)) in steps.iter().enumerate() {
            let end = steps
                .get(k + 1)
                .map(|s| s.0)
                .unwrap_or(self.estimates.len());
            let within = |e: &Estimate| (e.mu - new).abs() <= band * new;
            // The last sample in [i, end) that is outside the band.
            let last_out = (i..end).rev().find(|&n| !within(&self.estimates[n]));
            let recovered = match last_out {
                None => Some(0.0),
                Some(n) if n + 1 < end => Some(self.samples[n + 1].t - self.samples[i].t),
                Some(_) => None,
            };
            out.push(Recovery {
                t: self.samples[i].t,
                from: old,
                to: new,
                after: recovered,
            });
        }
        out
    }
}

/// The recovery after one friction step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recovery {
    /// When the front wheels reached the new surface, s.
    pub t: f64,
    pub from: f64,
    pub to: f64,
    /// Seconds until the estimate stayed within the band, or None if it never did.
    pub after: Option<f64>,
}

/// One method on `mu-steps`.
pub struct StepsResult {
    /// Mean absolute error over the valid samples.
    pub mae: f64,
    pub valid_share: f64,
    pub recoveries: Vec<Recovery>,
}

/// Simulates `scenario` and runs `method` over it.
pub fn run(method: Method, scenario: &Scenario, sensors: &SensorModel) -> Run {
    let truth = TruthParams::default();
    let samples = simulate(scenario, &truth, sensors);
    run_on(
        method,
        samples,
        EstimatorParams::new(truth.vehicle, truth.tires[0].clone()),
    )
}

/// Runs `method` over given samples.
pub fn run_on(method: Method, samples: Vec<SensorSample>, params: EstimatorParams) -> Run {
    let mut est = estimator::build(method, params);
    let mut estimates = Vec::with_capacity(samples.len());
    let mut step_ns = Vec::with_capacity(samples.len());
    for s in &samples {
        let m = s.measurement();
        let start = Instant::now();
        estimates.push(est.step(&m));
        step_ns.push(start.elapsed().as_nanos() as u64);
    }
    step_ns.sort_unstable();
    Run {
        samples,
        estimates,
        step_ns,
    }
}

/// The paper's results, for the table.
const PAPER_RAMP: [(f64, f64, f64); 3] = [
    (2.0, 0.431, 0.430),
    (2.5, 0.423, 0.419),
    (3.0, 0.412, 0.408),
];

pub struct RampResult {
    pub steer_deg: f64,
    pub settled: [f64; 2],
    pub paper: [f64; 2],
}

pub struct Report {
    pub noise: bool,
    pub ramps: Vec<RampResult>,
    /// Per method.
    pub mu_steps: Vec<StepsResult>,
    /// Per μ, per method: (valid share, worst valid error).
    pub straight: Vec<(f64, [(f64, f64); 2])>,
    /// Median ns per step on the 2.5° ramp, per method.
    pub median_ns: [u64; 2],
}

const METHODS: [Method; 2] = [Method::Hierarchical, Method::Mhe];
pub const TRUE_MU_RAMP: f64 = 0.4;

pub fn run_all(seed: u64, noise: bool) -> Report {
    let sensors = SensorModel {
        enabled: noise,
        seed,
        ..Default::default()
    };
    let mut ramps = Vec::new();
    let mut median_ns = [0; 2];
    for &(deg, mhe, itm) in &PAPER_RAMP {
        let sc = Scenario::new(
            ScenarioKind::Ramp,
            &Overrides {
                steer_deg: Some(deg),
                ..Default::default()
            },
        );
        let mut settled = [0.0; 2];
        for (i, m) in METHODS.iter().enumerate() {
            let r = run(*m, &sc, &sensors);
            settled[i] = r.mean_mu_after(sc.duration - 2.0);
            if deg == 2.5 {
                median_ns[i] = r.median_ns();
            }
        }
        ramps.push(RampResult {
            steer_deg: deg,
            settled,
            paper: [itm, mhe],
        });
    }
    let sc = Scenario::new(ScenarioKind::MuSteps, &Overrides::default());
    let mu_steps = METHODS
        .iter()
        .map(|m| {
            let r = run(*m, &sc, &sensors);
            StepsResult {
                mae: r.valid_errors().map(|e| e.0).unwrap_or(f64::NAN),
                valid_share: r.valid_share(),
                recoveries: r.recoveries(0.05),
            }
        })
        .collect();
    let straight = [0.4, 1.0]
        .iter()
        .map(|&mu| {
            let sc = Scenario::new(
                ScenarioKind::Straight,
                &Overrides {
                    mu: Some(mu),
                    ..Default::default()
                },
            );
            let per = METHODS.map(|m| {
                let r = run(m, &sc, &sensors);
                (
                    r.valid_share(),
                    r.valid_errors().map(|e| e.1).unwrap_or(0.0),
                )
            });
            (mu, per)
        })
        .collect();
    Report {
        noise,
        ramps,
        mu_steps,
        straight,
        median_ns,
    }
}

fn accuracy(mu: f64, truth: f64) -> f64 {
    100.0 * (1.0 - (mu - truth).abs() / truth)
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "frictiond reproduce: sensor noise, bias and quantization {}",
            if self.noise { "on" } else { "off" }
        )?;
        writeln!(f)?;
        writeln!(f, "Ramp steer, 60 km/h, true mu 0.4: settled mu (accuracy)")?;
        writeln!(
            f,
            "| steer | S-MHE+ITM (ours) | paper S-MHE+ITM | MHE (ours) | paper MHE |"
        )?;
        writeln!(f, "| --- | --- | --- | --- | --- |")?;
        for r in &self.ramps {
            writeln!(
                f,
                "| {:.1} deg | {:.4} ({:.2} %) | {:.3} ({:.2} %) | {:.4} ({:.2} %) | {:.3} ({:.2} %) |",
                r.steer_deg,
                r.settled[0],
                accuracy(r.settled[0], TRUE_MU_RAMP),
                r.paper[0],
                accuracy(r.paper[0], TRUE_MU_RAMP),
                r.settled[1],
                accuracy(r.settled[1], TRUE_MU_RAMP),
                r.paper[1],
                accuracy(r.paper[1], TRUE_MU_RAMP),
            )?;
        }
        writeln!(f)?;
        writeln!(f, "mu-steps, 80 km/h, road 0.8 -> 0.5 -> 0.3 -> 0.6")?;
        writeln!(
            f,
            "| method | mean abs error (valid) | valid share | recovery to 5 % after each step |"
        )?;
        writeln!(f, "| --- | --- | --- | --- |")?;
        let paper = ["paper -0.0033 (mean error)", "paper 0.0062 (mean error)"];
        for (i, steps) in self.mu_steps.iter().enumerate() {
            let rec: Vec<String> = steps
                .recoveries
                .iter()
                .map(|r| {
                    let head = format!("{:.2}->{:.2} at {:.2} s", r.from, r.to, r.t);
                    match r.after {
                        Some(after) => format!("{head}: {after:.2} s"),
                        None => format!("{head}: never"),
                    }
                })
                .collect();
            writeln!(
                f,
                "| {} | {:.4} ({}) | {:.1} % | {} |",
                ["S-MHE+ITM", "MHE"][i],
                steps.mae,
                paper[i],
                100.0 * steps.valid_share,
                rec.join("; ")
            )?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "straight, 60 km/h: share of valid samples (worst valid error)"
        )?;
        writeln!(f, "| true mu | S-MHE+ITM | MHE |")?;
        writeln!(f, "| --- | --- | --- |")?;
        for (mu, per) in &self.straight {
            writeln!(
                f,
                "| {mu:.1} | {:.2} % ({:.3}) | {:.2} % ({:.3}) |",
                100.0 * per[0].0,
                per[0].1,
                100.0 * per[1].0,
                per[1].1
            )?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "compute time per step, ramp 2.5 deg (median, this machine, unoptimised timing loop): \
             S-MHE+ITM {} ns, MHE {} ns, ratio {:.0}x (paper: 12.6 ms vs 18.3 ms, 1.45x)",
            self.median_ns[0],
            self.median_ns[1],
            self.median_ns[1] as f64 / self.median_ns[0].max(1) as f64
        )?;
        writeln!(
            f,
            "(use `cargo bench --bench estimator` for benchmark-grade timings)"
        )
    }
}
