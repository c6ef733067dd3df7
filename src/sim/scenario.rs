//! The named test scenarios, after Section 5 of the paper.
//!
//! | name | what | defaults |
//! | --- | --- | --- |
//! | `ramp` | 5.1: 1 s straight, then the front-wheel angle ramps to `steer` over 2 s and holds | 2.5°, 60 km/h, μ 0.4, 10 s |
//! | `mu-steps` | 5.2: 1 s straight, then a step steer, on a road whose μ steps 0.8 → 0.5 → 0.3 → 0.6 at 80, 135 and 190 m | 2.5°, 80 km/h, 12 s |
//! | `straight` | no steering at all | 60 km/h, μ 0.4, 20 s |
//! | `sine` | sine steer of amplitude `steer` at 0.5 Hz after 1 s | 2°, 60 km/h, μ 0.4, 10 s |
//! | `brake` | straight; 2 s cruise, then braking at `accel_g` for 3 s (or down to 6 m/s), with ABS | 0.4 g, 80 km/h, μ 0.5, 8 s |
//! | `accelerate` | straight; 1 s cruise, then full throttle asking `accel_g` for 4 s: the driven wheels spin, traction control caps them | 0.5 g, 30 km/h, μ 0.2, 7 s |
//! | `abs` | straight; 2 s cruise, then a panic stop asking `accel_g` on ice for 4 s: ABS cycles | 0.8 g, 80 km/h, μ 0.15, 8 s |
//! | `normal-drive` | ten minutes of curves both ways, S-bends, brakings (0.1–0.5 g), accelerations and straights, on a road whose μ changes every 600–1500 m (0.3 to 0.9) | 70 km/h, 600 s |
//!
//! The paper does not give the μ values of its step road; ours include a high-to-low step
//! (0.5 → 0.3) and a low-to-high one (0.3 → 0.6). The step steer of `mu-steps` is applied over
//! 0.2 s, as a driver or a steering robot would; 2.5° at 80 km/h asks for more grip than the
//! best segment has, so every segment is excited.

use std::fmt;

/// The steering input, front-wheel angle in rad as a function of time.
#[derive(Debug, Clone, PartialEq)]
pub enum Steering {
    /// Zero until `start`, linear to `max` over `duration`, then held.
    Ramp { start: f64, duration: f64, max: f64 },
    /// A ramp so short it is a step.
    Step { start: f64, rise: f64, max: f64 },
    Sine {
        start: f64,
        amplitude: f64,
        frequency: f64,
    },
    /// Linear interpolation through `(t, angle)` points, held beyond the ends.
    Scripted(Vec<(f64, f64)>),
}

impl Steering {
    pub fn angle(&self, t: f64) -> f64 {
        match *self {
            Steering::Ramp {
                start,
                duration,
                max,
            } => max * ((t - start) / duration).clamp(0.0, 1.0),
            Steering::Step { start, rise, max } => max * ((t - start) / rise).clamp(0.0, 1.0),
            Steering::Sine {
                start,
                amplitude,
                frequency,
            } => {
                if t < start {
                    0.0
                } else {
                    amplitude * (2.0 * std::f64::consts::PI * frequency * (t - start)).sin()
                }
            }
            Steering::Scripted(ref points) => interpolate(points, t),
        }
    }

    /// The same profile steering the other way: the mirror image of the drive.
    pub fn mirrored(&self) -> Steering {
        match *self {
            Steering::Ramp {
                start,
                duration,
                max,
            } => Steering::Ramp {
                start,
                duration,
                max: -max,
            },
            Steering::Step { start, rise, max } => Steering::Step {
                start,
                rise,
                max: -max,
            },
            Steering::Sine {
                start,
                amplitude,
                frequency,
            } => Steering::Sine {
                start,
                amplitude: -amplitude,
                frequency,
            },
            Steering::Scripted(ref points) => {
                Steering::Scripted(points.iter().map(|&(t, a)| (t, -a)).collect())
            }
        }
    }
}

fn interpolate(points: &[(f64, f64)], t: f64) -> f64 {
    match points {
        [] => 0.0,
        [(_, only)] => *only,
        _ => {
            let i = points.partition_point(|&(pt, _)| pt <= t);
            if i == 0 {
                return points[0].1;
            }
            if i == points.len() {
                return points[i - 1].1;
            }
            let ((t0, a0), (t1, a1)) = (points[i - 1], points[i]);
            a0 + (a1 - a0) * (t - t0) / (t1 - t0)
        }
    }
}

/// Road friction as a function of distance: `mu[i]` from `starts[i]` on.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    pub segments: Vec<(f64, f64)>,
}

impl Road {
    pub fn uniform(mu: f64) -> Self {
        Road {
            segments: vec![(f64::NEG_INFINITY, mu)],
        }
    }

    pub fn mu_at(&self, distance: f64) -> f64 {
        let i = self.segments.partition_point(|&(s, _)| s <= distance);
        self.segments[i.saturating_sub(1)].1
    }

    /// Distances at which μ changes.
    pub fn steps(&self) -> impl Iterator<Item = (f64, f64, f64)> + '_ {
        self.segments.windows(2).map(|w| (w[1].0, w[0].1, w[1].1))
    }
}

/// The road's slopes as functions of distance, each a fraction (rise over run: 0.04 is 4 %)
/// interpolated linearly through `(distance, slope)` points and held beyond the ends (none:
/// level). `grade` is positive uphill; `bank` positive where the road falls to the left, as
/// a left curve is banked into the turn (negative there: an adverse camber).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Slopes {
    pub grade: Vec<(f64, f64)>,
    pub bank: Vec<(f64, f64)>,
}

impl Slopes {
    /// The same slopes all along the road.
    pub fn uniform(grade: f64, bank: f64) -> Self {
        let everywhere = |slope: f64| {
            if slope == 0.0 {
                Vec::new()
            } else {
                vec![(0.0, slope)]
            }
        };
        Slopes {
            grade: everywhere(grade),
            bank: everywhere(bank),
        }
    }

    /// Grade and bank at `distance`, as angles (rad).
    pub fn angles_at(&self, distance: f64) -> (f64, f64) {
        (
            interpolate(&self.grade, distance).atan(),
            interpolate(&self.bank, distance).atan(),
        )
    }

    /// The slopes of the mirror image of a drive: the bank falls the other way.
    pub fn mirrored(&self) -> Slopes {
        Slopes {
            grade: self.grade.clone(),
            bank: self.bank.iter().map(|&(s, b)| (s, -b)).collect(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScenarioKind {
    Ramp,
    MuSteps,
    Straight,
    Sine,
    Brake,
    Accelerate,
    Abs,
    NormalDrive,
}

impl ScenarioKind {
    /// The drives that do not steer: their mirror image is the same drive with the lateral
    /// sensors' biases negated, not a turn the other way.
    pub fn is_straight_line(self) -> bool {
        matches!(
            self,
            ScenarioKind::Straight
                | ScenarioKind::Brake
                | ScenarioKind::Accelerate
                | ScenarioKind::Abs
        )
    }
}

impl fmt::Display for ScenarioKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ScenarioKind::Ramp => "ramp",
            ScenarioKind::MuSteps => "mu-steps",
            ScenarioKind::Straight => "straight",
            ScenarioKind::Sine => "sine",
            ScenarioKind::Brake => "brake",
            ScenarioKind::Accelerate => "accelerate",
            ScenarioKind::Abs => "abs",
            ScenarioKind::NormalDrive => "normal-drive",
        })
    }
}

/// A fully specified run.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub kind: ScenarioKind,
    /// m/s
    pub speed: f64,
    pub duration: f64,
    pub steering: Steering,
    pub road: Road,
    /// Level unless a test or `--grade-pct`/`--bank-pct` says otherwise.
    pub slopes: Slopes,
    /// Where a driver's pedal replaces the speed controller; between them the controller
    /// holds the speed the car has.
    pub pedal: Vec<PedalPhase>,
    /// ABS and traction control ([`SlipControl`](super::vehicle::SlipControl)) on.
    pub slip_control: bool,
}

/// A time span with the longitudinal acceleration a driver asks for, m/s² (negative:
/// braking). A braking ends early once the car is down to [`PedalPhase::MIN_SPEED`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PedalPhase {
    pub start: f64,
    pub duration: f64,
    pub accel: f64,
}

impl PedalPhase {
    /// m/s: below it a braking stops (the estimator holds its estimate below 5 m/s anyway).
    pub const MIN_SPEED: f64 = 6.0;

    /// The pedal at time `t` and speed `speed`, if a phase is on.
    pub fn at(phases: &[PedalPhase], t: f64, speed: f64) -> Option<f64> {
        phases
            .iter()
            .find(|p| t >= p.start && t < p.start + p.duration)
            .filter(|p| p.accel >= 0.0 || speed > Self::MIN_SPEED)
            .map(|p| p.accel)
    }
}

/// Optional overrides of a scenario's defaults.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub steer_deg: Option<f64>,
    pub speed_kph: Option<f64>,
    pub mu: Option<f64>,
    pub duration: Option<f64>,
    /// Replaces the steering with a scripted profile.
    pub steering: Option<Steering>,
    /// The braking or acceleration of `brake`, `accelerate` and `abs`, in g (its magnitude).
    pub accel_g: Option<f64>,
    /// A grade and a bank all along the road, per cent (see [`Slopes`]).
    pub grade_pct: Option<f64>,
    pub bank_pct: Option<f64>,
}

impl Scenario {
    pub fn new(kind: ScenarioKind, o: &Overrides) -> Self {
        let deg = |d: f64| d.to_radians();
        let (speed_kph, duration, steer_deg) = match kind {
            ScenarioKind::Ramp => (60.0, 10.0, 2.5),
            ScenarioKind::MuSteps => (80.0, 12.0, 2.5),
            ScenarioKind::Straight => (60.0, 20.0, 0.0),
            ScenarioKind::Sine => (60.0, 10.0, 2.0),
            ScenarioKind::Brake | ScenarioKind::Abs => (80.0, 8.0, 0.0),
            ScenarioKind::Accelerate => (30.0, 7.0, 0.0),
            ScenarioKind::NormalDrive => (70.0, 600.0, 0.0),
        };
        let straight = Steering::Ramp {
            start: 0.0,
            duration: 1.0,
            max: 0.0,
        };
        let steer = deg(o.steer_deg.unwrap_or(steer_deg));
        let steering = o.steering.clone().unwrap_or(match kind {
            ScenarioKind::Ramp => Steering::Ramp {
                start: 1.0,
                duration: 2.0,
                max: steer,
            },
            ScenarioKind::MuSteps => Steering::Step {
                start: 1.0,
                rise: 0.2,
                max: steer,
            },
            ScenarioKind::Straight
            | ScenarioKind::Brake
            | ScenarioKind::Accelerate
            | ScenarioKind::Abs => straight,
            ScenarioKind::NormalDrive => normal_drive::steering(),
            ScenarioKind::Sine => Steering::Sine {
                start: 1.0,
                amplitude: steer,
                frequency: 0.5,
            },
        });
        let road = match (kind, o.mu) {
            (_, Some(mu)) => Road::uniform(mu),
            (ScenarioKind::MuSteps, None) => Road {
                segments: vec![
                    (f64::NEG_INFINITY, 0.8),
                    (80.0, 0.5),
                    (135.0, 0.3),
                    (190.0, 0.6),
                ],
            },
            (ScenarioKind::Brake, None) => Road::uniform(0.5),
            (ScenarioKind::Accelerate, None) => Road::uniform(0.2),
            (ScenarioKind::Abs, None) => Road::uniform(0.15),
            (ScenarioKind::NormalDrive, None) => normal_drive::road(),
            _ => Road::uniform(0.4),
        };
        let g =
            |default: f64| o.accel_g.unwrap_or(default).abs() * crate::estimator::vehicle::GRAVITY;
        let pedal = match kind {
            ScenarioKind::Brake => vec![PedalPhase {
                start: 2.0,
                duration: 3.0,
                accel: -g(0.4),
            }],
            ScenarioKind::Accelerate => vec![PedalPhase {
                start: 1.0,
                duration: 4.0,
                accel: g(0.5),
            }],
            ScenarioKind::Abs => vec![PedalPhase {
                start: 2.0,
                duration: 4.0,
                accel: -g(0.8),
            }],
            ScenarioKind::NormalDrive => normal_drive::pedal(),
            _ => Vec::new(),
        };
        Scenario {
            kind,
            speed: o.speed_kph.unwrap_or(speed_kph) / 3.6,
            duration: o.duration.unwrap_or(duration),
            steering,
            road,
            slopes: Slopes::uniform(
                o.grade_pct.unwrap_or(0.0) / 100.0,
                o.bank_pct.unwrap_or(0.0) / 100.0,
            ),
            slip_control: !pedal.is_empty(),
            pedal,
        }
    }
}

/// The ten-minute mixed drive: ten one-minute blocks, each with a curve (alternately left and
/// right in pairs), a braking, an acceleration back to speed and an S-bend between straights, with
/// amplitudes that vary from block to block; the road changes μ every 600–1500 m.
mod normal_drive {
    use super::{PedalPhase, Road, Steering};
    use crate::estimator::vehicle::GRAVITY;

    const BLOCK: f64 = 60.0;
    /// Peak road-wheel angle of each block's curve, degrees.
    const CURVE_DEG: [f64; 10] = [2.0, 1.2, 3.0, 1.6, 2.5, 0.8, 2.2, 1.4, 2.8, 1.8];
    /// Each block's braking, g, for 2 s.
    const BRAKE_G: [f64; 10] = [0.3, 0.15, 0.45, 0.2, 0.5, 0.1, 0.35, 0.25, 0.4, 0.2];
    const ACCEL_G: f64 = 0.2;

    pub fn steering() -> Steering {
        let mut points = vec![(0.0, 0.0)];
        for (k, deg) in CURVE_DEG.iter().enumerate() {
            let t0 = BLOCK * k as f64;
            // Left, left, right, right, …: big and small curves both ways.
            let side = if k % 4 < 2 { 1.0 } else { -1.0 };
            let peak = side * deg.to_radians();
            points.extend([
                (t0 + 6.0, 0.0),
                (t0 + 8.0, peak),
                (t0 + 14.0, peak),
                (t0 + 16.0, 0.0),
                (t0 + 36.0, 0.0),
            ]);
            // The S-bend: three periods of a 0.25 Hz sine at 60 % of the curve's angle.
            for i in 1..48 {
                let t = 0.25 * f64::from(i);
                let angle = 0.6 * peak * (2.0 * std::f64::consts::PI * 0.25 * t).sin();
                points.push((t0 + 36.0 + t, angle));
            }
            points.push((t0 + 48.0, 0.0));
        }
        Steering::Scripted(points)
    }

    pub fn pedal() -> Vec<PedalPhase> {
        let mut phases = Vec::new();
        for (k, g) in BRAKE_G.iter().enumerate() {
            let t0 = BLOCK * k as f64;
            phases.push(PedalPhase {
                start: t0 + 20.0,
                duration: 2.0,
                accel: -g * GRAVITY,
            });
            // Back to about the speed before the braking.
            phases.push(PedalPhase {
                start: t0 + 30.0,
                duration: 2.0 * g / ACCEL_G,
                accel: ACCEL_G * GRAVITY,
            });
        }
        phases
    }

    pub fn road() -> Road {
        const LENGTH: [f64; 8] = [900.0, 1200.0, 700.0, 1500.0, 600.0, 1000.0, 800.0, 1300.0];
        const MU: [f64; 7] = [0.9, 0.5, 0.3, 0.7, 0.4, 0.8, 0.6];
        let mut segments = vec![(f64::NEG_INFINITY, MU[0])];
        let mut at = 0.0;
        for i in 1..20 {
            at += LENGTH[(i - 1) % LENGTH.len()];
            segments.push((at, MU[i % MU.len()]));
        }
        Road { segments }
    }
}

/// Which way a drive turns, for running every scenario and its mirror image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turn {
    /// As the scenario is defined: positive steer, a left turn in ISO 8855.
    Left,
    /// The mirror image: steer, yaw rate and lateral acceleration negated.
    Right,
}

impl Turn {
    pub const BOTH: [Turn; 2] = [Turn::Left, Turn::Right];
}

impl fmt::Display for Turn {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Turn::Left => "left",
            Turn::Right => "right",
        })
    }
}

impl Scenario {
    /// The scenario turning the way `turn` says (a right turn is the mirror of the left one).
    pub fn turning(&self, turn: Turn) -> Scenario {
        match turn {
            Turn::Left => self.clone(),
            Turn::Right => Scenario {
                steering: self.steering.mirrored(),
                slopes: self.slopes.mirrored(),
                ..self.clone()
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steering_profiles() {
        let r = Steering::Ramp {
            start: 1.0,
            duration: 2.0,
            max: 0.04,
        };
        assert_eq!(r.angle(0.5), 0.0);
        assert!((r.angle(2.0) - 0.02).abs() < 1e-12);
        assert_eq!(r.angle(9.0), 0.04);
        let s = Steering::Scripted(vec![(0.0, 0.0), (1.0, 0.1), (3.0, -0.1)]);
        assert!((s.angle(0.5) - 0.05).abs() < 1e-12);
        assert!((s.angle(2.0) - 0.0).abs() < 1e-12);
        assert_eq!(s.angle(5.0), -0.1);
        assert_eq!(s.angle(-1.0), 0.0);
        for profile in [
            r,
            s,
            Steering::Sine {
                start: 1.0,
                amplitude: 0.03,
                frequency: 0.5,
            },
        ] {
            for t in [0.0, 1.3, 2.0, 4.7] {
                assert_eq!(profile.mirrored().angle(t), -profile.angle(t));
            }
        }
    }

    #[test]
    fn road_segments() {
        let o = Overrides::default();
        let sc = Scenario::new(ScenarioKind::MuSteps, &o);
        assert_eq!(sc.road.mu_at(0.0), 0.8);
        assert_eq!(sc.road.mu_at(80.0), 0.5);
        assert_eq!(sc.road.mu_at(1000.0), 0.6);
        assert_eq!(sc.road.steps().count(), 3);
    }

    #[test]
    fn slopes_are_linear_in_distance_level_by_default_and_mirror_their_bank() {
        let level = Scenario::new(ScenarioKind::Ramp, &Overrides::default()).slopes;
        assert_eq!(level.angles_at(123.0), (0.0, 0.0));
        let o = Overrides {
            grade_pct: Some(6.0),
            bank_pct: Some(-3.0),
            ..Default::default()
        };
        let sloped = Scenario::new(ScenarioKind::Ramp, &o);
        let (grade, bank) = sloped.slopes.angles_at(50.0);
        assert!((grade - 0.06_f64.atan()).abs() < 1e-15 && (bank + 0.03_f64.atan()).abs() < 1e-15);
        let mirror = sloped.turning(Turn::Right).slopes;
        assert_eq!(mirror.angles_at(50.0), (grade, -bank));
        let curve = Slopes {
            grade: Vec::new(),
            bank: vec![(10.0, 0.0), (30.0, 0.06)],
        };
        assert_eq!(curve.angles_at(0.0).1, 0.0);
        assert!((curve.angles_at(20.0).1 - 0.03_f64.atan()).abs() < 1e-15);
        assert!((curve.angles_at(99.0).1 - 0.06_f64.atan()).abs() < 1e-15);
    }

    #[test]
    fn longitudinal_scenarios_brake_and_accelerate_in_a_straight_line() {
        let o = Overrides {
            accel_g: Some(0.3),
            ..Default::default()
        };
        let brake = Scenario::new(ScenarioKind::Brake, &o);
        assert_eq!(brake.steering.angle(3.0), 0.0);
        assert!(brake.slip_control);
        let g = crate::estimator::vehicle::GRAVITY;
        assert_eq!(PedalPhase::at(&brake.pedal, 1.0, 20.0), None);
        assert_eq!(PedalPhase::at(&brake.pedal, 3.0, 20.0), Some(-0.3 * g));
        assert_eq!(
            PedalPhase::at(&brake.pedal, 3.0, 5.0),
            None,
            "too slow to brake on"
        );
        let go = Scenario::new(ScenarioKind::Accelerate, &o);
        assert_eq!(PedalPhase::at(&go.pedal, 2.0, 5.0), Some(0.3 * g));
        // The paper's scenarios have no pedal and no slip control.
        let ramp = Scenario::new(ScenarioKind::Ramp, &Overrides::default());
        assert!(ramp.pedal.is_empty() && !ramp.slip_control);
    }

    #[test]
    fn the_normal_drive_turns_both_ways_and_changes_friction() {
        let sc = Scenario::new(ScenarioKind::NormalDrive, &Overrides::default());
        assert_eq!(sc.duration, 600.0);
        let angles: Vec<f64> = (0..6000)
            .map(|i| sc.steering.angle(0.1 * f64::from(i)))
            .collect();
        assert!(angles.iter().any(|&a| a > 0.045) && angles.iter().any(|&a| a < -0.045));
        assert!(sc.road.steps().count() >= 10);
        assert_eq!(sc.pedal.len(), 20);
        let mirror = sc.turning(Turn::Right);
        assert_eq!(mirror.steering.angle(10.0), -sc.steering.angle(10.0));
        assert_eq!(mirror.pedal, sc.pedal);
    }
}
