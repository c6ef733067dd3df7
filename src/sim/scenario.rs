//! The named test scenarios, after Section 5 of the paper.
//!
//! | name | what | defaults |
//! | --- | --- | --- |
//! | `ramp` | 5.1: 1 s straight, then the front-wheel angle ramps to `steer` over 2 s and holds | 2.5°, 60 km/h, μ 0.4, 10 s |
//! | `mu-steps` | 5.2: 1 s straight, then a step steer, on a road whose μ steps 0.8 → 0.5 → 0.3 → 0.6 at 80, 135 and 190 m | 2.5°, 80 km/h, 12 s |
//! | `straight` | no steering at all | 60 km/h, μ 0.4, 20 s |
//! | `sine` | sine steer of amplitude `steer` at 0.5 Hz after 1 s | 2°, 60 km/h, μ 0.4, 10 s |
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

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScenarioKind {
    Ramp,
    MuSteps,
    Straight,
    Sine,
}

impl fmt::Display for ScenarioKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ScenarioKind::Ramp => "ramp",
            ScenarioKind::MuSteps => "mu-steps",
            ScenarioKind::Straight => "straight",
            ScenarioKind::Sine => "sine",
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
}

impl Scenario {
    pub fn new(kind: ScenarioKind, o: &Overrides) -> Self {
        let deg = |d: f64| d.to_radians();
        let (speed_kph, duration, steer_deg) = match kind {
            ScenarioKind::Ramp => (60.0, 10.0, 2.5),
            ScenarioKind::MuSteps => (80.0, 12.0, 2.5),
            ScenarioKind::Straight => (60.0, 20.0, 0.0),
            ScenarioKind::Sine => (60.0, 10.0, 2.0),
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
            ScenarioKind::Straight => Steering::Ramp {
                start: 0.0,
                duration: 1.0,
                max: 0.0,
            },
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
            _ => Road::uniform(0.4),
        };
        Scenario {
            kind,
            speed: o.speed_kph.unwrap_or(speed_kph) / 3.6,
            duration: o.duration.unwrap_or(duration),
            steering,
            road,
        }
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
}
