//! How often frictiond has something to say, and how often it is wrong when it does: over
//! many seeded drives of every scenario on every car, turning both ways,
//!
//! - **availability**: the share of steps marked valid;
//! - **false-valid rate**: the share of valid steps whose μ is more than 10 % off the truth;
//! - **time to valid**: from the first step above 0.1 g (steering, braking or traction) to
//!   the first valid step, per drive that becomes valid;
//! - **coverage** of the bounds: the share of steps with the truth below the lower bound, and
//!   above the upper one (5 % each is what they claim), and their mean width.
//!
//! The truth is the load-weighted friction under the four wheels, as in [`crate::reproduce`].

use std::fmt;

use crate::estimator::{Estimate, Method};
use crate::reproduce::{drive, run_on};
use crate::sim::cars::Car;
use crate::sim::scenario::{Overrides, Turn};
use crate::sim::{Scenario, ScenarioKind, SensorModel, simulate};
use crate::trace::SensorSample;

/// The drives: each scenario kind on a few roads and steers.
pub fn scenarios() -> Vec<(String, Scenario)> {
    let mut out = Vec::new();
    let ramp = |steer_deg: f64, mu: f64, speed_kph: f64| {
        Scenario::new(
            ScenarioKind::Ramp,
            &Overrides {
                steer_deg: Some(steer_deg),
                mu: Some(mu),
                speed_kph: Some(speed_kph),
                ..Default::default()
            },
        )
    };
    for (steer, mu, speed) in [
        (2.0, 0.4, 60.0),
        (3.0, 0.4, 60.0),
        (4.0, 0.6, 60.0),
        (6.0, 0.8, 60.0),
        (1.2, 0.4, 100.0),
    ] {
        out.push((
            format!("ramp {steer}° μ {mu} {speed} km/h"),
            ramp(steer, mu, speed),
        ));
    }
    out.push((
        "mu-steps".into(),
        Scenario::new(ScenarioKind::MuSteps, &Overrides::default()),
    ));
    for (steer, mu) in [(2.0, 0.3), (2.0, 0.4), (4.0, 0.8)] {
        let sine = Scenario::new(
            ScenarioKind::Sine,
            &Overrides {
                steer_deg: Some(steer),
                mu: Some(mu),
                ..Default::default()
            },
        );
        out.push((format!("sine {steer}° μ {mu}"), sine));
    }
    // Straight-line braking and traction (the longitudinal path, with wheel speeds).
    for (accel_g, mu) in [(0.25, 0.3), (0.4, 0.5), (0.6, 0.9)] {
        let brake = Scenario::new(
            ScenarioKind::Brake,
            &Overrides {
                accel_g: Some(accel_g),
                mu: Some(mu),
                ..Default::default()
            },
        );
        out.push((format!("brake {accel_g} g μ {mu}"), brake));
    }
    for kind in [ScenarioKind::Accelerate, ScenarioKind::Abs] {
        let name = format!("{kind} (its defaults)");
        out.push((name, Scenario::new(kind, &Overrides::default())));
    }
    // Ten minutes of curves, brakings and straights on a changing road.
    out.push((
        "normal-drive".into(),
        Scenario::new(ScenarioKind::NormalDrive, &Overrides::default()),
    ));
    for mu in [0.4, 1.0] {
        let straight = Scenario::new(
            ScenarioKind::Straight,
            &Overrides {
                mu: Some(mu),
                duration: Some(10.0),
                ..Default::default()
            },
        );
        out.push((format!("straight μ {mu}"), straight));
    }
    out
}

/// Counts over a set of drives.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Tally {
    pub drives: u64,
    pub steps: u64,
    pub valid: u64,
    /// Valid and more than 10 % off.
    pub false_valid: u64,
    pub below_lower: u64,
    pub above_upper: u64,
    pub width_sum: f64,
    /// Seconds from the first step above 0.1 g to the first valid step, per drive that
    /// became valid.
    pub time_to_valid: Durations,
}

/// Durations, summed for their mean.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Durations {
    sum: f64,
    count: u64,
    max: f64,
}

impl Durations {
    fn push(&mut self, x: f64) {
        self.sum += x;
        self.count += 1;
        self.max = self.max.max(x);
    }

    pub fn mean(&self) -> f64 {
        self.sum / self.count.max(1) as f64
    }

    pub fn max(&self) -> f64 {
        self.max
    }

    pub fn count(&self) -> u64 {
        self.count
    }
}

impl Tally {
    fn add(&mut self, o: &Tally) {
        self.drives += o.drives;
        self.steps += o.steps;
        self.valid += o.valid;
        self.false_valid += o.false_valid;
        self.below_lower += o.below_lower;
        self.above_upper += o.above_upper;
        self.width_sum += o.width_sum;
        self.time_to_valid.sum += o.time_to_valid.sum;
        self.time_to_valid.count += o.time_to_valid.count;
        self.time_to_valid.max = self.time_to_valid.max.max(o.time_to_valid.max);
    }

    pub fn availability(&self) -> f64 {
        self.valid as f64 / self.steps.max(1) as f64
    }

    /// Among the valid steps.
    pub fn false_valid_rate(&self) -> f64 {
        self.false_valid as f64 / self.valid.max(1) as f64
    }

    pub fn below_lower_rate(&self) -> f64 {
        self.below_lower as f64 / self.steps.max(1) as f64
    }

    pub fn above_upper_rate(&self) -> f64 {
        self.above_upper as f64 / self.steps.max(1) as f64
    }

    pub fn mean_width(&self) -> f64 {
        self.width_sum / self.steps.max(1) as f64
    }
}

/// What [`measure`] found, per car and per scenario, and over all.
pub struct AvailabilityReport {
    pub method: Method,
    pub seeds: u64,
    pub by_car: Vec<(Car, Tally)>,
    pub by_scenario: Vec<(String, Tally)>,
    /// Each car's tally of each scenario, in the order of `by_car` and `by_scenario`: a
    /// scenario's pooled figure can hide one car's.
    pub by_car_and_scenario: Vec<(Car, Vec<Tally>)>,
    pub total: Tally,
}

/// The acceleration (`√(a_x² + a_y²)`, m/s²) from which a drive counts as excited, for the
/// time to valid.
const EXCITATION_START: f64 = 1.0;

impl Tally {
    /// Counts one step: its estimate against the truth at its time, and whether the car was
    /// excited by then (the clock of the time to valid starts at the first excited step).
    fn push(&mut self, e: &Estimate, truth: f64, excited: bool, clock: &mut DriveClock) {
        self.steps += 1;
        if excited {
            clock.excitation_start.get_or_insert(e.t);
        }
        if e.valid {
            self.valid += 1;
            if (e.mu - truth).abs() > 0.1 * truth {
                self.false_valid += 1;
            }
            clock.first_valid.get_or_insert(e.t);
        }
        self.below_lower += u64::from(truth < e.mu_lower);
        self.above_upper += u64::from(truth > e.mu_upper);
        self.width_sum += e.mu_upper - e.mu_lower;
    }

    /// Closes a drive: its time to valid, if it became valid after it was excited.
    fn finish(&mut self, clock: DriveClock) {
        self.drives += 1;
        if let (Some(first), Some(start)) = (clock.first_valid, clock.excitation_start) {
            self.time_to_valid.push((first - start).max(0.0));
        }
    }

    /// A replayed drive against the truth of the simulation that made it (`simulate`'s CSV):
    /// the truth's clock is moved so that its first row is at `first_frame`, the log's first
    /// frame (how `simulate` writes the pair), and each estimate is compared with the truth
    /// row at or before its time.
    pub fn of_replay(estimates: &[Estimate], truth: &[SensorSample], first_frame: f64) -> Tally {
        let mut t = Tally::default();
        let mut clock = DriveClock::default();
        let Some(first) = truth.first() else {
            return t;
        };
        let offset = first_frame - first.t;
        let mut row = 0;
        for e in estimates {
            while row + 1 < truth.len() && truth[row + 1].t + offset <= e.t {
                row += 1;
            }
            let s = &truth[row];
            if let Some(mu) = s.mu_true {
                t.push(e, mu, s.ax.hypot(s.ay) > EXCITATION_START, &mut clock);
            }
        }
        t.finish(clock);
        t
    }

    /// One line for a report: availability, false-valid rate, coverage, width, time to valid.
    pub fn summary_line(&self) -> String {
        let to_valid = if self.time_to_valid.count() > 0 {
            format!("{:.2} s", self.time_to_valid.mean())
        } else {
            "never".into()
        };
        format!(
            "valid {:.1} % of {} steps, {:.2} % of them more than 10 % off; truth below the \
             lower bound {:.1} %, above the upper {:.1} % (5 % each claimed); mean width {:.3}; \
             first valid after excitation: {to_valid}",
            100.0 * self.availability(),
            self.steps,
            100.0 * self.false_valid_rate(),
            100.0 * self.below_lower_rate(),
            100.0 * self.above_upper_rate(),
            self.mean_width(),
        )
    }
}

/// When a drive was first excited and first valid.
#[derive(Debug, Default, Clone, Copy)]
struct DriveClock {
    excitation_start: Option<f64>,
    first_valid: Option<f64>,
}

/// Where the simulated accelerometers are, the estimator configured to match.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Imu {
    /// At the CG, in the road's plane: every figure measured before the body-fixed IMU.
    RoadPlane,
    /// Fixed to the body that rolls and pitches, and `[vehicle] imu_on_body` levelling it.
    OnBody,
    /// Fixed to the body, and the estimator not told: a config that leaves `imu_on_body` out.
    OnBodyNotLevelled,
}

/// One drive's tally.
fn tally(
    method: Method,
    car: Car,
    scenario: &Scenario,
    sensors: &SensorModel,
    imu: Imu,
    turn: Turn,
) -> Tally {
    let sensors = match imu {
        Imu::RoadPlane => sensors.with_wheel_speeds(),
        Imu::OnBody | Imu::OnBodyNotLevelled => sensors.with_wheel_speeds().with_imu_on_body(),
    };
    let (scenario, sensors) = drive(scenario, &sensors, turn);
    // As a user who knows the car configures it: its drag and rolling resistance too.
    let truth = car.truth();
    let mut params = truth.estimator_params_with_resistance();
    params.vehicle.imu_on_body = imu == Imu::OnBody;
    let samples = simulate(&scenario, &truth, &sensors);
    let run = run_on(method, samples, params);
    let mut t = Tally::default();
    let mut clock = DriveClock::default();
    for (e, s) in run.estimates.iter().zip(&run.samples) {
        let Some(truth) = s.mu_true else { continue };
        t.push(e, truth, s.ax.hypot(s.ay) > EXCITATION_START, &mut clock);
    }
    t.finish(clock);
    t
}

/// Runs every scenario on every car of `cars`, both turns, for `seeds` sensor seeds (one
/// thread per car), with the hierarchical method.
pub fn measure(cars: &[Car], seeds: u64) -> AvailabilityReport {
    measure_with(Method::Hierarchical, cars, seeds, Imu::RoadPlane, |_| true)
}

/// [`measure`] with `method` and `imu`, on the scenarios whose names `keep` accepts (the MHE
/// takes 0.65–0.76 ms a step, reproduce's median: its ten-minute normal drives would take
/// minutes each).
pub fn measure_with(
    method: Method,
    cars: &[Car],
    seeds: u64,
    imu: Imu,
    keep: impl Fn(&str) -> bool,
) -> AvailabilityReport {
    let scenarios: Vec<_> = scenarios()
        .into_iter()
        .filter(|(name, _)| keep(name))
        .collect();
    let per_car: Vec<(Car, Vec<Tally>)> = std::thread::scope(|scope| {
        let threads: Vec<_> = cars
            .iter()
            .map(|&car| {
                let scenarios = &scenarios;
                scope.spawn(move || {
                    let tallies = scenarios
                        .iter()
                        .map(|(_, sc)| {
                            let mut t = Tally::default();
                            for seed in 1..=seeds {
                                let sensors = SensorModel {
                                    seed,
                                    ..Default::default()
                                };
                                for turn in Turn::BOTH {
                                    t.add(&tally(method, car, sc, &sensors, imu, turn));
                                }
                            }
                            t
                        })
                        .collect();
                    (car, tallies)
                })
            })
            .collect();
        threads
            .into_iter()
            .map(|t| t.join().expect("a car's drives panicked"))
            .collect()
    });
    let mut by_scenario: Vec<(String, Tally)> = scenarios
        .iter()
        .map(|(name, _)| (name.clone(), Tally::default()))
        .collect();
    let mut by_car = Vec::new();
    let mut total = Tally::default();
    for (car, tallies) in &per_car {
        let mut car_total = Tally::default();
        for (i, t) in tallies.iter().enumerate() {
            by_scenario[i].1.add(t);
            car_total.add(t);
        }
        total.add(&car_total);
        by_car.push((*car, car_total));
    }
    AvailabilityReport {
        method,
        seeds,
        by_car,
        by_scenario,
        by_car_and_scenario: per_car,
        total,
    }
}

impl AvailabilityReport {
    /// The tally of the scenarios whose names `keep` accepts, over every car.
    pub fn total_of(&self, keep: impl Fn(&str) -> bool) -> Tally {
        let mut t = Tally::default();
        for (name, tally) in &self.by_scenario {
            if keep(name) {
                t.add(tally);
            }
        }
        t
    }
}

impl fmt::Display for AvailabilityReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "Availability and bounds, {} ({} drives: every scenario below on every car, left \
             and right, {} sensor seed{})",
            match self.method {
                Method::Hierarchical => "S-MHE + ITM",
                Method::Mhe => "MHE",
            },
            self.total.drives,
            self.seeds,
            if self.seeds == 1 { "" } else { "s" }
        )?;
        writeln!(
            f,
            "  {:<28} {:>7} {:>9} {:>8} {:>8} {:>8} {:>7} {:>10}",
            "", "valid", "false-val", "below", "above", "width", "to valid", "(drives)"
        )?;
        let row = |f: &mut fmt::Formatter<'_>, name: &str, t: &Tally| {
            writeln!(
                f,
                "  {:<28} {:>6.1}% {:>8.2}% {:>7.1}% {:>7.1}% {:>8.3} {:>6.2}s {:>4}/{:<4}",
                name,
                100.0 * t.availability(),
                100.0 * t.false_valid_rate(),
                100.0 * t.below_lower_rate(),
                100.0 * t.above_upper_rate(),
                t.mean_width(),
                t.time_to_valid.mean(),
                t.time_to_valid.count(),
                t.drives
            )
        };
        for (name, t) in &self.by_scenario {
            row(f, name, t)?;
        }
        for (car, t) in &self.by_car {
            row(f, &format!("car: {car}"), t)?;
        }
        row(f, "all", &self.total)?;
        writeln!(
            f,
            "  valid: share of steps; false-val: of the valid steps, more than 10 % off; below, \
             above: truth outside the 5 % bounds (5 % each claimed); width: mean upper − lower; \
             to valid: mean time from the first step above 0.1 g to the first valid step"
        )
    }
}
