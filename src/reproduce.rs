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
//!
//! Every test runs in both directions ([`Turn`]): the right turn is the left one's mirror
//! image, its sensor noise mirrored with it, but with the same sensor biases, which so meet
//! it with the other sign. The straight run, which has no turn, is mirrored by negating its
//! lateral sensor biases instead. Only the tire's own asymmetry (`p_Ey3`) and the biases
//! keep the two from agreeing exactly.

use std::fmt;
use std::time::Instant;

use crate::estimator::{self, Estimate, EstimatorParams, Method};
use crate::sim::cars::Car;
use crate::sim::scenario::{Overrides, Turn};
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

/// Simulates `scenario` on the paper's car and runs `method` over it.
pub fn run(method: Method, scenario: &Scenario, sensors: &SensorModel) -> Run {
    run_car(Car::Paper, method, scenario, sensors)
}

/// Simulates `scenario` on `car` and runs `method` over it, with the car's own vehicle and
/// tire parameters (as its config would give them).
pub fn run_car(car: Car, method: Method, scenario: &Scenario, sensors: &SensorModel) -> Run {
    let truth = car.truth();
    let samples = simulate(scenario, &truth, sensors);
    run_on(method, samples, truth.estimator_params())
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

/// One value for each method, by name.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ByMethod<T> {
    pub smhe_itm: T,
    pub mhe: T,
}

impl<T> ByMethod<T> {
    pub fn from_fn(mut f: impl FnMut(Method) -> T) -> Self {
        ByMethod {
            smhe_itm: f(Method::Hierarchical),
            mhe: f(Method::Mhe),
        }
    }

    pub fn get(&self, method: Method) -> &T {
        match method {
            Method::Hierarchical => &self.smhe_itm,
            Method::Mhe => &self.mhe,
        }
    }
}

/// One value for each turn direction.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ByTurn<T> {
    pub left: T,
    pub right: T,
}

impl<T> ByTurn<T> {
    pub fn from_fn(mut f: impl FnMut(Turn) -> T) -> Self {
        ByTurn {
            left: f(Turn::Left),
            right: f(Turn::Right),
        }
    }

    pub fn get(&self, turn: Turn) -> &T {
        match turn {
            Turn::Left => &self.left,
            Turn::Right => &self.right,
        }
    }
}

/// The paper's settled μ on one ramp (Table 6).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperRamp {
    pub steer_deg: f64,
    pub results: ByMethod<f64>,
}

pub const PAPER_RAMPS: [PaperRamp; 3] = [
    PaperRamp {
        steer_deg: 2.0,
        results: ByMethod {
            smhe_itm: 0.430,
            mhe: 0.431,
        },
    },
    PaperRamp {
        steer_deg: 2.5,
        results: ByMethod {
            smhe_itm: 0.419,
            mhe: 0.423,
        },
    },
    PaperRamp {
        steer_deg: 3.0,
        results: ByMethod {
            smhe_itm: 0.408,
            mhe: 0.412,
        },
    },
];

/// One ramp test: a steer held on a uniform road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RampCase {
    pub steer_deg: f64,
    pub mu: f64,
    pub speed_kph: f64,
    /// The paper's figures, for its own ramps on its own car.
    pub paper: Option<ByMethod<f64>>,
}

/// The ramps every car runs: the paper's three at μ 0.4, the higher friction levels at the
/// steer that reaches them, and the μ 0.4 ramp at highway speeds, where the driven axle
/// carries the most drag.
pub fn ramp_cases() -> Vec<RampCase> {
    let paper = PAPER_RAMPS.iter().map(|p| RampCase {
        steer_deg: p.steer_deg,
        mu: TRUE_MU_RAMP,
        speed_kph: 60.0,
        paper: Some(p.results),
    });
    let more = [
        (4.0, 0.6, 60.0),
        (6.0, 0.8, 60.0),
        (1.2, 0.4, 100.0),
        (1.0, 0.4, 120.0),
    ]
    .map(|(steer_deg, mu, speed_kph)| RampCase {
        steer_deg,
        mu,
        speed_kph,
        paper: None,
    });
    paper.chain(more).collect()
}

/// What one run of a ramp gives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RampRun {
    /// Mean estimate over the last 2 s.
    pub settled: f64,
    pub valid_share: f64,
}

pub struct RampResult {
    pub case: RampCase,
    pub runs: ByTurn<ByMethod<RampRun>>,
}

impl RampResult {
    /// Relative error of a settled μ.
    pub fn error(&self, run: &RampRun) -> f64 {
        (run.settled - self.case.mu) / self.case.mu
    }
}

/// One straight run: the share of valid samples and the worst error among them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StraightRun {
    pub valid_share: f64,
    pub worst_valid_error: f64,
}

pub struct StraightResult {
    pub mu: f64,
    pub runs: ByTurn<ByMethod<StraightRun>>,
}

/// Everything one car gives.
pub struct CarReport {
    pub car: Car,
    pub ramps: Vec<RampResult>,
    pub mu_steps: ByTurn<ByMethod<StepsResult>>,
    pub straight: Vec<StraightResult>,
}

pub struct Report {
    pub noise: bool,
    pub cars: Vec<CarReport>,
    /// Median ns per step on the paper's car, left 2.5° ramp.
    pub median_ns: ByMethod<u64>,
}

impl Report {
    pub fn car(&self, car: Car) -> &CarReport {
        self.cars
            .iter()
            .find(|c| c.car == car)
            .expect("every car is reported")
    }
}

pub const TRUE_MU_RAMP: f64 = 0.4;

/// `scenario` turning the way `turn` says, with the sensors it meets (see the module doc).
pub fn drive(scenario: &Scenario, sensors: &SensorModel, turn: Turn) -> (Scenario, SensorModel) {
    match turn {
        Turn::Left => (scenario.clone(), sensors.clone()),
        // The same road, bank and all: the biases meet it with the other sign (the world's
        // mirror with the biases negated too would be the left run again, noise apart).
        Turn::Right if scenario.kind.is_straight_line() => (scenario.clone(), sensors.mirrored()),
        Turn::Right => (
            scenario.turning(turn),
            sensors.with_mirrored_lateral_noise(),
        ),
    }
}

/// Runs every test on every car.
pub fn run_all(seed: u64, noise: bool) -> Report {
    run_cars(&Car::ALL, seed, noise)
}

pub fn run_cars(cars: &[Car], seed: u64, noise: bool) -> Report {
    let sensors = SensorModel {
        enabled: noise,
        seed,
        ..Default::default()
    };
    // One thread per car: the cars are independent, and the machines this runs on have cores.
    let reports: Vec<(CarReport, ByMethod<u64>)> = std::thread::scope(|scope| {
        let threads: Vec<_> = cars
            .iter()
            .map(|&car| {
                let sensors = &sensors;
                scope.spawn(move || run_one_car(car, sensors))
            })
            .collect();
        threads
            .into_iter()
            .map(|t| t.join().expect("a car's run panicked"))
            .collect()
    });
    let median_ns = reports
        .iter()
        .find(|(r, _)| r.car == Car::Paper)
        .map(|(_, ns)| *ns)
        .unwrap_or_default();
    let cars = reports.into_iter().map(|(r, _)| r).collect();
    Report {
        noise,
        cars,
        median_ns,
    }
}

/// Every test on one car, and the median step times of its left 2.5° ramp.
fn run_one_car(car: Car, sensors: &SensorModel) -> (CarReport, ByMethod<u64>) {
    let mut median_ns = ByMethod::default();
    let run_turn = |method: Method, sc: &Scenario, turn: Turn| {
        let (sc, sensors) = drive(sc, sensors, turn);
        run_car(car, method, &sc, &sensors)
    };
    let ramps = ramp_cases()
        .into_iter()
        .map(|case| {
            let sc = Scenario::new(
                ScenarioKind::Ramp,
                &Overrides {
                    steer_deg: Some(case.steer_deg),
                    mu: Some(case.mu),
                    speed_kph: Some(case.speed_kph),
                    ..Default::default()
                },
            );
            let runs = ByTurn::from_fn(|turn| {
                ByMethod::from_fn(|method| {
                    let r = run_turn(method, &sc, turn);
                    let timed = car == Car::Paper
                        && turn == Turn::Left
                        && case.steer_deg == 2.5
                        && case.speed_kph == 60.0;
                    if timed {
                        match method {
                            Method::Hierarchical => median_ns.smhe_itm = r.median_ns(),
                            Method::Mhe => median_ns.mhe = r.median_ns(),
                        }
                    }
                    RampRun {
                        settled: r.mean_mu_after(sc.duration - 2.0),
                        valid_share: r.valid_share(),
                    }
                })
            });
            RampResult { case, runs }
        })
        .collect();
    let sc = Scenario::new(ScenarioKind::MuSteps, &Overrides::default());
    let mu_steps = ByTurn::from_fn(|turn| {
        ByMethod::from_fn(|method| {
            let r = run_turn(method, &sc, turn);
            StepsResult {
                mae: r.valid_errors().map(|e| e.0).unwrap_or(f64::NAN),
                valid_share: r.valid_share(),
                recoveries: r.recoveries(0.05),
            }
        })
    });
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
            let runs = ByTurn::from_fn(|turn| {
                ByMethod::from_fn(|method| {
                    let r = run_turn(method, &sc, turn);
                    StraightRun {
                        valid_share: r.valid_share(),
                        worst_valid_error: r.valid_errors().map(|e| e.1).unwrap_or(0.0),
                    }
                })
            });
            StraightResult { mu, runs }
        })
        .collect();
    (
        CarReport {
            car,
            ramps,
            mu_steps,
            straight,
        },
        median_ns,
    )
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "frictiond reproduce: sensor noise, bias and quantization {}",
            if self.noise { "on" } else { "off" }
        )?;
        for car in &self.cars {
            writeln!(f)?;
            write!(f, "{car}")?;
        }
        writeln!(f)?;
        writeln!(
            f,
            "compute time per step, paper's car, ramp 2.5 deg (median, this machine, unoptimised timing loop): \
             S-MHE+ITM {} ns, MHE {} ns, ratio {:.0}x (paper: 12.6 ms vs 18.3 ms, 1.45x)",
            self.median_ns.smhe_itm,
            self.median_ns.mhe,
            self.median_ns.mhe as f64 / self.median_ns.smhe_itm.max(1) as f64
        )?;
        writeln!(
            f,
            "(use `cargo bench --bench estimator` for benchmark-grade timings)"
        )
    }
}

impl fmt::Display for CarReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "## car: {}", self.car)?;
        writeln!(f)?;
        writeln!(
            f,
            "Ramps: settled mu (error), share of valid samples; paper's figures for its own ramps"
        )?;
        writeln!(
            f,
            "| steer | true mu | km/h | turn | S-MHE+ITM (ours) | valid | paper S-MHE+ITM | MHE (ours) | valid | paper MHE |"
        )?;
        writeln!(
            f,
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
        )?;
        for r in &self.ramps {
            for turn in Turn::BOTH {
                let runs = r.runs.get(turn);
                let cell =
                    |run: &RampRun| format!("{:.4} ({:+.2} %)", run.settled, 100.0 * r.error(run));
                let paper_figures = r.case.paper.filter(|_| self.car == Car::Paper);
                let paper = |pick: fn(&ByMethod<f64>) -> f64| match &paper_figures {
                    Some(p) => format!(
                        "{:.3} ({:+.2} %)",
                        pick(p),
                        100.0 * (pick(p) - r.case.mu) / r.case.mu
                    ),
                    None => "-".into(),
                };
                writeln!(
                    f,
                    "| {:.1} deg | {:.1} | {:.0} | {turn} | {} | {:.1} % | {} | {} | {:.1} % | {} |",
                    r.case.steer_deg,
                    r.case.mu,
                    r.case.speed_kph,
                    cell(&runs.smhe_itm),
                    100.0 * runs.smhe_itm.valid_share,
                    paper(|p| p.smhe_itm),
                    cell(&runs.mhe),
                    100.0 * runs.mhe.valid_share,
                    paper(|p| p.mhe),
                )?;
            }
        }
        writeln!(f)?;
        writeln!(f, "mu-steps, 80 km/h, road 0.8 -> 0.5 -> 0.3 -> 0.6")?;
        writeln!(
            f,
            "| method | turn | mean abs error (valid) | valid share | recovery to 5 % after each step |"
        )?;
        writeln!(f, "| --- | --- | --- | --- | --- |")?;
        for method in [Method::Hierarchical, Method::Mhe] {
            let (name, paper) = match method {
                Method::Hierarchical => ("S-MHE+ITM", " (paper: mean error -0.0033)"),
                Method::Mhe => ("MHE", " (paper: mean error 0.0062)"),
            };
            let paper = if self.car == Car::Paper { paper } else { "" };
            for turn in Turn::BOTH {
                let steps = self.mu_steps.get(turn).get(method);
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
                    "| {name} | {turn} | {:.4}{paper} | {:.1} % | {} |",
                    steps.mae,
                    100.0 * steps.valid_share,
                    rec.join("; ")
                )?;
            }
        }
        writeln!(f)?;
        writeln!(
            f,
            "straight, 60 km/h: share of valid samples (worst valid error); lateral sensor biases as they are and negated"
        )?;
        writeln!(f, "| true mu | biases | S-MHE+ITM | MHE |")?;
        writeln!(f, "| --- | --- | --- | --- |")?;
        for s in &self.straight {
            for turn in Turn::BOTH {
                let runs = s.runs.get(turn);
                writeln!(
                    f,
                    "| {:.1} | {} | {:.2} % ({:.3}) | {:.2} % ({:.3}) |",
                    s.mu,
                    match turn {
                        Turn::Left => "as is",
                        Turn::Right => "negated",
                    },
                    100.0 * runs.smhe_itm.valid_share,
                    runs.smhe_itm.worst_valid_error,
                    100.0 * runs.mhe.valid_share,
                    runs.mhe.worst_valid_error
                )?;
            }
        }
        Ok(())
    }
}
