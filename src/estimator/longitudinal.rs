//! The longitudinal path: μ from braking and traction, in a straight line, with wheel speeds.
//!
//! Per step and axle, when the car sends wheel speeds ([`Measurement::wheel_speeds`]):
//! - the **longitudinal force** of the axle from the x force balance: traction goes to the
//!   driven axle(s) ([`VehicleParams::longitudinal_forces`]), a braking is split by the brake
//!   balance `brake_front_share`;
//! - the **slip ratio** `κ = (ω R − v)/v` of each wheel against the ground under it (the
//!   vehicle speed less the yaw rate's share across the track, the front wheels' along their
//!   own heading);
//! - μ from the **inverse longitudinal MF 5.2** (pure slip, Eq. 4.E9–4.E18, weighted by the
//!   combined-slip `G_xα` of the axle's slip angle, Eq. 4.E50–4.E57): the μ at which the
//!   car's four tires, each at its own load (the lateral transfer on the outer wheel) and
//!   slip, carry that force between them. Not the axle's mean slip: an open differential
//!   gives both wheels the same torque, and where one is lighter (a bank, a turn) it spins
//!   while the other grips; the mean of their slips carries more force on the concave curve
//!   than the two do, and read the SUV's wheel spin on μ 0.2 on a 3 % bank as 0.17, valid.
//!
//! As on the lateral side, a sample says something about μ only away from the linear range
//! (`F_x ≈ K_x κ` does not depend on μ). Its **excitation** is the nonlinearity
//! `1 − F_x/(K_x κ)` with κ shrunk by its noise, less what a turn's combined-slip weights
//! could be wrong by ([`LongitudinalTuning::combined_slip_error`]), so that no estimate of μ
//! enters it; its
//! **weight** is its information `(∂F/∂μ)² / (σ_F² + (ε F)² + (∂F/∂κ σ_κ)²)`. A filter per axle
//! forgets like the lateral one ([`Observability`]); [`merge`] then fuses each axle's two
//! paths by information. A strong force at a linear slip takes no sample and leaves the held
//! μ unchecked ([`Longitudinal::is_checkable`]): the hierarchical method's validity then rests
//! on the lateral paths alone.
//!
//! The inverse is solved for the **whole car** (the sum of both axles' forces at their own
//! slips), not per axle: the IMU gives the sum well, but its split between the axles (the
//! brake balance, and the wheels' own inertia while ABS cycles them) only roughly, and a
//! per-axle inverse turned a 1 % error in the split into 10 % in μ near 0.8 μ g. The vehicle
//! speed the slip is taken against goes through a Kalman filter (a_x integrated, corrected
//! by the speed signal, with a_x's offset against the speed's rate, a grade's gravity
//! included, as a second state): white speed noise otherwise biases μ low, since a sample
//! whose slip the noise made smaller looks more saturated and weighs more. The force takes
//! a_x as it is, and its deviation owns the offset a grade's pull cannot be told from
//! ([`LongitudinalTuning::ax_offset`]).
//!
//! Known limits: on μ ≥ 0.5, brakings below about 0.8 μ g are not excited enough to be
//! valid, and the held μ after a gentle braking (0.2 g) on μ 0.3–0.5 reads about 0.21 (not
//! valid, but it becomes the most probable μ when the lateral path has nothing); the truth's
//! drag and rolling resistance must be configured (`drag_area`, `rolling_resistance`), or
//! every force, and μ, reads ~10 % off at low μ; an accelerometer offset beyond the
//! 0.02 m/s² the deviation owns ([`LongitudinalTuning::ax_offset`]) can make wheel spin valid
//! and wrong (±0.04 m/s²: up to 1.7 % of its valid steps more than 10 % off).
//!
//! Without wheel speeds nothing here runs and [`merge`] returns the lateral path unchanged,
//! bit for bit.

use super::axles::Axles;
use super::friction::{Decay, FrictionTuning, Observability};
use super::tire::TireParams;
use super::vehicle::{GRAVITY, Sides, VehicleParams};
use super::{EstimatorParams, Measurement, WheelSpeeds};
use nalgebra::{Matrix2, RowVector2, Vector2};

/// Tuning of the longitudinal path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LongitudinalTuning {
    /// Noise of a wheel's slip ratio: its wheel-speed sensor over the speed, plus what a
    /// rolling radius a fraction of a per cent off does. Taken as one error that every wheel
    /// shares (tuned when the slip was an axle's mean of two sensors).
    pub slip_noise: f64,
    /// Noise of one axle's longitudinal force, N (the IMU's a_x noise times the mass, and
    /// the brake balance's error).
    pub force_noise: f64,
    /// Relative error of the force model (load transfer lag, brake balance, pitch).
    pub model_error: f64,
    /// Nonlinearity below which a sample is not used (the tire is still linear).
    pub nonlinearity_min: f64,
    /// Nonlinearity at which a sample counts as fully excited.
    pub nonlinearity_full: f64,
    /// A force below this share of the car's weight carries no information worth the noise.
    pub force_share_min: f64,
    /// Below this speed (m/s) the slip ratio is meaningless.
    pub min_speed: f64,
    /// Noise of the speed signal, m/s (the speed filter's measurement noise, `SpeedFilter`).
    pub speed_noise: f64,
    /// Noise of the accelerometer's speed rate `a_x + ω V_y`, m/s² (the speed filter's
    /// process noise): its own, and what the turn's `ω V_y` and the body's pitch add. With
    /// `speed_noise` and `ax_offset_drift` it sets how much the filter smooths the speed: the
    /// speed signal's 0.03 m/s noise comes out as about 0.01 m/s (a time constant near 0.08 s
    /// at 100 Hz; `σ_v/σ_a`, 0.3 s, were the offset known, as a drift of 0.02 nearly makes it,
    /// which lags a changing grade). Without smoothing, the speed noise alone (a few 0.001 of
    /// slip) biases μ low. Slip and force themselves are not smoothed: under ABS they cycle,
    /// and the mean of a curve is not the curve of the mean.
    pub rate_noise: f64,
    /// Offset of the longitudinal acceleration the estimator cannot take out, m/s² (one
    /// standard deviation): the accelerometer's own and its mounting pitch, and the body's
    /// pitch under a braking or a traction force. Every sample of a manoeuvre shares it, so
    /// averaging does not remove it, and it costs the most where the force says the least
    /// about μ: near the linear range a 1 % force error is several per cent of μ. In a
    /// front-drive car's wheel spin on μ 0.2 (about 1 m/s²), 0.02 m/s² is 2 % of μ.
    pub ax_offset: f64,
    /// Relative error of what the combined-slip weights `G_xα` take from the tires'
    /// longitudinal stiffness at their slip angles: a sample must look nonlinear by this
    /// share of it more. Near the limit of a turn the weights keep 60–75 % of the stiffness,
    /// and a small drive force there read 15–27 % "nonlinear" where the truth's tires (each
    /// at its own slip angle and load) were not: the SUV's μ 0.16–0.2 on a μ 0.8 road in a
    /// 6° ramp, which pulled its estimate 5 % low, the truth above the upper bound.
    pub combined_slip_error: f64,
    /// Prior deviation of the a_x offset the speed filter learns, m/s²: a sensor's and a
    /// 6 % grade's (0.59 m/s²).
    pub ax_offset_prior: f64,
    /// How fast that offset may wander, m/s² per √s: a grade that changes by 6 % over 15 m
    /// changes it by 0.35 m/s² a second at 30 km/h. At 0.02–0.1 the filter lagged such a
    /// change in wheel spin, and 24–1,057 valid steps read μ more than 10 % off; more than
    /// 0.3 costs the level road's wheel spin a few per cent of accuracy.
    pub ax_offset_drift: f64,
}

impl Default for LongitudinalTuning {
    fn default() -> Self {
        LongitudinalTuning {
            slip_noise: 0.001,
            force_noise: 150.0,
            model_error: 0.04,
            nonlinearity_min: 0.15,
            nonlinearity_full: 0.3,
            force_share_min: 0.08,
            min_speed: 5.0,
            speed_noise: 0.03,
            rate_noise: 0.1,
            ax_offset: 0.02,
            combined_slip_error: 0.3,
            ax_offset_prior: 0.6,
            ax_offset_drift: 0.3,
        }
    }
}

/// The longitudinal model of one tire at its load: Eq. 4.E9–4.E18 less what is zero in
/// MF 5.2's defaults (`S_Hx`, `S_Vx`, `p_Ex4`).
#[derive(Debug, Clone, Copy)]
struct LongitudinalTire {
    c: f64,
    /// `μ_x / μ` at this load.
    mu_x0: f64,
    fz: f64,
    e: f64,
    kx: f64,
    /// `G_xα` at κ = 0's shape parameters.
    g: CombinedLongitudinal,
}

#[derive(Debug, Clone, Copy)]
struct CombinedLongitudinal {
    r_bx1: f64,
    r_bx2: f64,
    c: f64,
    e: f64,
    shift: f64,
}

/// `cos[C atan{B x − E (B x − atan B x)}]`.
fn weight_shape(b: f64, c: f64, e: f64, x: f64) -> f64 {
    let bx = b * x;
    (c * (bx - e * (bx - bx.atan())).atan()).cos()
}

impl CombinedLongitudinal {
    /// `G_xα`: the share of its pure-slip force a tire keeps at slip angle `alpha`.
    fn weight(&self, kappa: f64, alpha: f64) -> f64 {
        // cos(atan x) = 1/√(1 + x²), without two transcendental calls.
        let x = self.r_bx2 * kappa;
        let b = self.r_bx1 / (1.0 + x * x).sqrt();
        let g = weight_shape(b, self.c, self.e, alpha + self.shift)
            / weight_shape(b, self.c, self.e, self.shift);
        if g.is_finite() {
            g.clamp(0.0, 1.0)
        } else {
            1.0
        }
    }
}

impl LongitudinalTire {
    fn new(p: &TireParams, fz: f64) -> Self {
        let fz = fz.max(0.0);
        let fz0 = p.fz0 * p.lambda_fz0;
        let dfz = (fz - fz0) / fz0;
        LongitudinalTire {
            c: p.p_cx1,
            mu_x0: p.p_dx1 + p.p_dx2 * dfz,
            fz,
            e: (p.p_ex1 + p.p_ex2 * dfz + p.p_ex3 * dfz * dfz).min(1.0),
            kx: p.slip_stiffness(fz),
            g: CombinedLongitudinal {
                r_bx1: p.r_bx1,
                r_bx2: p.r_bx2,
                c: p.r_cx1,
                e: (p.r_ex1 + p.r_ex2 * dfz).min(1.0),
                shift: p.r_hx1,
            },
        }
    }

    #[cfg(test)]
    /// Pure-slip force at slip `kappa` and friction `mu`.
    fn force(&self, kappa: f64, mu: f64) -> f64 {
        let d = self.mu_x0 * mu * self.fz;
        if d <= 0.0 || self.c == 0.0 {
            return 0.0;
        }
        let bk = self.kx / (self.c * d) * kappa;
        d * (self.c * (bk - self.e * (bk - bk.atan())).atan()).sin()
    }

    /// The pure-slip force at slip `kappa` and friction `mu`, with its derivatives in μ and in
    /// κ, analytically. With `x = B κ` (B ∝ 1/μ, so `∂x/∂μ = −x/μ`), `φ = x − E (x − atan x)`
    /// and `θ = C atan φ`:
    /// `∂F/∂μ = D/μ (sin θ − x cos θ ∂θ/∂x)` and `∂F/∂κ = D cos θ ∂θ/∂x B`, where
    /// `∂θ/∂x = C φ'/(1 + φ²)` and `D B C = K_x`.
    fn force_and_slopes(&self, kappa: f64, mu: f64) -> Slopes {
        // The products in `force`'s order: the same force to the bit (a test holds it).
        let d = self.mu_x0 * mu * self.fz;
        let per_mu = self.mu_x0 * self.fz;
        if d <= 0.0 || self.c == 0.0 {
            return Slopes::default();
        }
        let x = self.kx / (self.c * d) * kappa;
        let inv = 1.0 / (1.0 + x * x);
        let phi = x - self.e * (x - x.atan());
        let dphi = 1.0 - self.e + self.e * inv;
        let (sin, cos) = (self.c * phi.atan()).sin_cos();
        let shape = cos * dphi / (1.0 + phi * phi);
        Slopes {
            force: d * sin,
            per_mu: per_mu * (sin - self.c * x * shape),
            per_kappa: self.kx * shape,
        }
    }
}

/// A force with its derivatives in μ and in the slip ratio.
#[derive(Debug, Clone, Copy, Default)]
struct Slopes {
    force: f64,
    per_mu: f64,
    per_kappa: f64,
}

impl std::ops::Add for Slopes {
    type Output = Slopes;
    fn add(self, o: Slopes) -> Slopes {
        Slopes {
            force: self.force + o.force,
            per_mu: self.per_mu + o.per_mu,
            per_kappa: self.per_kappa + o.per_kappa,
        }
    }
}

/// One tire at its load and slip.
#[derive(Debug, Clone, Copy)]
struct WheelModel {
    tire: LongitudinalTire,
    /// `G_xα` at this step's slips.
    weight: f64,
    /// The wheel's slip ratio.
    kappa: f64,
}

impl WheelModel {
    fn new(p: &TireParams, load: f64, kappa: f64, alpha: f64) -> Self {
        let tire = LongitudinalTire::new(p, load);
        WheelModel {
            weight: tire.g.weight(kappa, alpha),
            tire,
            kappa,
        }
    }

    #[cfg(test)]
    fn force(&self, kappa: f64, mu: f64) -> f64 {
        self.weight * self.tire.force(kappa, mu)
    }

    fn force_and_slopes(&self, kappa: f64, mu: f64) -> Slopes {
        let t = self.tire.force_and_slopes(kappa, mu);
        Slopes {
            force: self.weight * t.force,
            per_mu: self.weight * t.per_mu,
            per_kappa: self.weight * t.per_kappa,
        }
    }

    /// The most force the tire can carry per unit μ (`|sin| ≤ 1`).
    fn peak_per_mu(&self) -> f64 {
        (self.weight * self.tire.mu_x0 * self.tire.fz).max(0.0)
    }

    /// Slip stiffness at this slip angle, N per unit slip.
    fn stiffness(&self) -> f64 {
        self.weight * self.tire.kx
    }
}
/// Newton steps below which the solve stops: the bisection it replaced ended within
/// (1.2 − 0.05)/2⁴¹ ≈ 5e-13 of the root.
const MU_TOLERANCE: f64 = 1e-12;

/// The μ in `[lo, hi]` at which `force(μ)` has the magnitude of `fx` (the force grows in
/// magnitude with μ at a fixed slip); None when no μ there does. Newton from `start`, kept
/// inside the bracket the iterates shrink, a bisection step whenever Newton would leave it:
/// 5–7 force evaluations where 40 bisections took 42.
fn newton_mu(force: impl Fn(f64) -> Slopes, fx: f64, lo: f64, hi: f64, start: f64) -> Option<f64> {
    let target = fx.abs();
    let residual = |mu: f64| {
        let s = force(mu);
        (s.force.abs() - target, s.force.signum() * s.per_mu)
    };
    if residual(lo).0 > 0.0 || residual(hi).0 < 0.0 {
        return None;
    }
    let (mut a, mut b) = (lo, hi);
    let mut mu = if start > lo && start < hi {
        start
    } else {
        0.5 * (lo + hi)
    };
    for _ in 0..100 {
        let (r, slope) = residual(mu);
        if r == 0.0 {
            return Some(mu);
        }
        if r > 0.0 {
            b = mu;
        } else {
            a = mu;
        }
        let newton = mu - r / slope;
        let next = if newton > a && newton < b {
            newton
        } else {
            0.5 * (a + b)
        };
        if (next - mu).abs() <= MU_TOLERANCE || b - a <= MU_TOLERANCE {
            return Some(next);
        }
        mu = next;
    }
    Some(mu)
}

#[cfg(test)]
/// The μ in `[lo, hi]` at which `force(μ)` has the magnitude of `fx`, by 40 bisections: what
/// [`newton_mu`] replaced, and is held to.
fn bisect_mu(force: impl Fn(f64) -> f64, fx: f64, lo: f64, hi: f64) -> Option<f64> {
    let residual = |mu: f64| force(mu).abs() - fx.abs();
    let (mut a, mut b) = (lo, hi);
    if residual(a) > 0.0 || residual(b) < 0.0 {
        return None;
    }
    for _ in 0..40 {
        let mid = 0.5 * (a + b);
        if residual(mid) > 0.0 {
            b = mid;
        } else {
            a = mid;
        }
    }
    Some(0.5 * (a + b))
}

/// The car's four tires, front left, front right, rear left, rear right, each at its own
/// load and slip: an open differential gives an axle's two wheels the same torque, and on a
/// bank or in a turn the lighter one spins while the other grips. The mean of their slips
/// then carries more force on the concave curve than the two do (the SUV's wheel spin on a
/// 3 % bank read μ 0.2 as 0.17, valid).
#[derive(Debug, Clone, Copy)]
struct CarModel {
    wheels: [WheelModel; 4],
}

impl CarModel {
    /// The wheels of each axle at their loads, slips and the axle's slip angle.
    fn new(
        p: &TireParams,
        loads: Axles<Sides<f64>>,
        kappa: Axles<Sides<f64>>,
        alpha: Axles<f64>,
    ) -> Self {
        let axle = |loads: Sides<f64>, kappa: Sides<f64>, alpha: f64| {
            loads
                .zip(kappa)
                .map(|(load, kappa)| WheelModel::new(p, load, kappa, alpha))
        };
        let front = axle(loads.front, kappa.front, alpha.front);
        let rear = axle(loads.rear, kappa.rear, alpha.rear);
        CarModel {
            wheels: [front.left, front.right, rear.left, rear.right],
        }
    }

    #[cfg(test)]
    fn force(&self, mu: f64) -> f64 {
        self.wheels.iter().map(|w| w.force(w.kappa, mu)).sum()
    }

    /// The car's force, its `∂F/∂μ`, and its `∂F/∂κ` with every slip moving together (what a
    /// slip error costs in force).
    fn force_and_slopes(&self, mu: f64) -> Slopes {
        (self.wheels.iter())
            .map(|w| w.force_and_slopes(w.kappa, mu))
            .fold(Slopes::default(), |a, b| a + b)
    }

    /// The share of their pure-slip stiffness the tires keep at their slip angles (the
    /// combined-slip weights `G_xα`, weighted by each tire's stiffness and the size of
    /// `kappa`, one slip per wheel).
    fn stiffness_share(&self, kappa: [f64; 4]) -> f64 {
        let (pure, kept) = (self.wheels.iter().zip(kappa))
            .fold((0.0, 0.0), |(pure, kept), (w, k)| {
                (pure + w.tire.kx * k.abs(), kept + w.stiffness() * k.abs())
            });
        if pure > f64::EPSILON {
            kept / pure
        } else {
            1.0
        }
    }

    /// How far the force `fx` at slips `kappa` is from the linear range, beyond what the
    /// combined-slip weights could be wrong by: [`CarModel::nonlinearity`] less
    /// `combined_slip_error` times what the weights take from the stiffness. In a straight
    /// line the weights are 1 and this is the nonlinearity.
    fn saturation(&self, t: &LongitudinalTuning, kappa: [f64; 4], fx: f64) -> f64 {
        let doubt = t.combined_slip_error * (1.0 - self.stiffness_share(kappa));
        self.nonlinearity(kappa, fx) - doubt
    }

    /// `1 − F/Σ(K_x κ)` at slips `kappa`: 0 in the linear range, towards 1 sliding. A force
    /// of the other sign than the slips' linear force gives 0.
    fn nonlinearity(&self, kappa: [f64; 4], fx: f64) -> f64 {
        let linear: f64 = (self.wheels.iter().zip(kappa))
            .map(|(w, k)| w.stiffness() * k)
            .sum();
        if linear.abs() <= f64::EPSILON || fx * linear <= 0.0 {
            return 0.0;
        }
        (1.0 - fx / linear).clamp(0.0, 1.0)
    }

    /// The wheels' slips.
    fn slips(&self) -> [f64; 4] {
        self.wheels.map(|w| w.kappa)
    }

    /// The most force the tires can carry per unit μ.
    fn peak_per_mu(&self) -> f64 {
        self.wheels.iter().map(WheelModel::peak_per_mu).sum()
    }

    /// The μ in `[lo, hi]` at which the tires carry `fx` between them, as [`newton_mu`],
    /// which starts at the μ whose peak force is `fx`, a lower bound of the root, from which
    /// the concave residual rises to it without overshoot.
    fn solve_mu(&self, fx: f64, lo: f64, hi: f64) -> Option<f64> {
        newton_mu(
            |mu| self.force_and_slopes(mu),
            fx,
            lo,
            hi,
            fx.abs() / self.peak_per_mu(),
        )
    }
}

/// The force on each axle from the x force balance (N, positive driving).
pub fn axle_forces(v: &VehicleParams, m: &Measurement, fy_front: f64) -> Axles<f64> {
    let resistance =
        v.drag_area * m.speed * m.speed.abs() + v.rolling_resistance * v.mass * GRAVITY;
    let traction = v.mass * m.ax + resistance;
    if traction >= 0.0 {
        v.longitudinal_forces(m.ax, m.speed, fy_front, m.steer)
    } else {
        // Braking: every wheel brakes, by the brake balance.
        Axles {
            front: traction * v.brake_front_share / m.steer.cos().max(0.5),
            rear: traction * (1.0 - v.brake_front_share),
        }
    }
}

/// The slip ratio of each wheel against the ground under it: a wheel `y` to the left of
/// the centre line moves at `v − r y` (in a turn the outer wheels roll faster), and the front
/// wheels roll along their own heading, at `(v − r y) cos δ + (V_y + r l_f) sin δ`. An axle's
/// mean wheel speed is taken against the axle's centre (`y` = 0), its slip on both sides.
pub fn slip_ratios(
    v: &VehicleParams,
    m: &Measurement,
    wheels: WheelSpeeds,
    vy: f64,
) -> Axles<Sides<f64>> {
    let (sin, cos) = m.steer.sin_cos();
    let ground = |y: f64| {
        let along = m.speed - m.yaw_rate * y;
        Axles {
            front: along * cos + (vy + m.yaw_rate * v.lf) * sin,
            rear: along,
        }
    };
    let slip = |w: f64, g: f64| (w - g) / g.abs().max(1.0);
    match wheels {
        WheelSpeeds::Wheels(w) => {
            let half_track = 0.5 * v.track_width;
            let (left, right) = (ground(half_track), ground(-half_track));
            let sides = Axles::new(
                Sides::new(left.front, right.front),
                Sides::new(left.rear, right.rear),
            );
            w.zip(sides).map(|(w, g)| w.zip(g).map(|(w, g)| slip(w, g)))
        }
        WheelSpeeds::AxleMeans(a) => a.zip(ground(0.0)).map(|(w, g)| Sides::both(slip(w, g))),
    }
}

/// The vehicle speed the slip ratios are taken against, and the offset of a_x against the
/// speed's rate: a Kalman filter on `x = [v, b]`,
///
/// ```text
/// v_k+1 = v_k + (a_k − b_k) dt + w_v     w_v ~ N(0, (σ_a dt)²)
/// b_k+1 = b_k + w_b                      w_b ~ N(0, q_b² dt)
/// z_k   = v_k + n_k                      n_k ~ N(0, σ_v²)
/// ```
///
/// `a_k` the accelerometer's speed rate (`a_x + ω V_y`), `z_k` the speed signal. Without it,
/// white speed noise biases μ low (a sample whose slip the noise made smaller looks more
/// saturated and weighs more); without `b`, an offset integrates into a lead of
/// `b σ_v/σ_a` over the speed signal (at 0.02 m/s², 0.06 % of slip at 10 m/s: μ 4 % off in a
/// front-drive car's wheel spin on μ 0.2). `b` is whatever a_x and the speed's rate differ
/// by: the sensor's offset, and a grade's gravity (0.59 m/s² on 6 %), which the force takes
/// as it is (a grade pulls on the tires too). Its prior ([`LongitudinalTuning::ax_offset_prior`])
/// lets it learn a grade within half a second of a start, and its random walk
/// ([`LongitudinalTuning::ax_offset_drift`]) lets it follow one that changes. The complementary
/// filter this replaced learnt the offset with a fixed gain in 2–3 s, clamped at 0.5 m/s²:
/// wheel spin on a 6 % grade read μ up to 74 % off, valid, on every car.
#[derive(Debug, Clone, Copy)]
struct SpeedFilter {
    /// `[v, b]`: the speed (m/s) and the offset of a_x (m/s²).
    x: Vector2<f64>,
    /// Its covariance.
    p: Matrix2<f64>,
    /// Whether `v` follows the signal; false at the start and after a step without a usable
    /// speed, when `v` starts again from the next measurement and `b` is kept.
    tracking: bool,
}

const SPEED: usize = 0;
const OFFSET: usize = 1;

impl SpeedFilter {
    fn new(t: &LongitudinalTuning) -> Self {
        SpeedFilter {
            x: Vector2::zeros(),
            p: Matrix2::from_diagonal(&Vector2::new(0.0, t.ax_offset_prior.powi(2))),
            tracking: false,
        }
    }

    /// One step of `dt` with the speed signal `measured` (None: not usable now) and its rate
    /// from the accelerometer, `rate`.
    fn step(
        &mut self,
        t: &LongitudinalTuning,
        measured: Option<f64>,
        rate: f64,
        dt: f64,
    ) -> Option<f64> {
        let Some(z) = measured else {
            self.restart();
            return None;
        };
        let r = t.speed_noise.powi(2);
        if !self.tracking {
            self.start_from(z, r);
            return Some(self.x[SPEED]);
        }
        // Predict.
        let f = Matrix2::new(1.0, -dt, 0.0, 1.0);
        self.x = f * self.x + Vector2::new(rate * dt, 0.0);
        let q = Vector2::new((t.rate_noise * dt).powi(2), t.ax_offset_drift.powi(2) * dt);
        self.p = f * self.p * f.transpose() + Matrix2::from_diagonal(&q);
        // Correct.
        let innovation = z - self.x[SPEED];
        if innovation.abs() > SPEED_JUMP {
            // A speed signal that jumps (a reference speed reset) says nothing about the
            // offset: start again from it.
            self.start_from(z, r);
            return Some(self.x[SPEED]);
        }
        let h = RowVector2::new(1.0, 0.0);
        let s = self.p[(SPEED, SPEED)] + r;
        let k = self.p * h.transpose() / s;
        self.x += k * innovation;
        // Far beyond the prior (0.6): the covariance is left as it is.
        self.x[OFFSET] = self.x[OFFSET].clamp(-AX_OFFSET_MAX, AX_OFFSET_MAX);
        // Joseph form, as in the lateral velocity observer.
        let i_kh = Matrix2::identity() - k * h;
        self.p = i_kh * self.p * i_kh.transpose() + k * r * k.transpose();
        let finite = self.x.iter().chain(self.p.iter()).all(|x| x.is_finite());
        if !finite || self.p[(SPEED, SPEED)] < 0.0 || self.p[(OFFSET, OFFSET)] < 0.0 {
            // A non-finite rate or step (the front end passes neither): start again, not
            // with an offset that stays NaN through every restart.
            *self = SpeedFilter::new(t);
            return Some(z);
        }
        Some(self.x[SPEED])
    }

    /// `v` from the measurement `z` of variance `r`, uncorrelated with the offset, which is
    /// kept: it is mostly the sensor's, and a grade's part is learnt again within a second.
    fn start_from(&mut self, z: f64, r: f64) {
        self.x[SPEED] = z;
        self.p[(SPEED, SPEED)] = r;
        self.p[(SPEED, OFFSET)] = 0.0;
        self.p[(OFFSET, SPEED)] = 0.0;
        self.tracking = true;
    }

    /// The learned offset of a_x, m/s².
    #[cfg(test)]
    fn ax_offset(&self) -> f64 {
        self.x[OFFSET]
    }

    /// Starts the speed again from the next measurement (after a gap, or a step that could
    /// not be used); the offset stays.
    fn restart(&mut self) {
        self.tracking = false;
    }
}

/// The largest a_x offset the speed filter learns, m/s²: a 15 % grade's.
const AX_OFFSET_MAX: f64 = 1.5;

/// A step's difference between the speed signal and the filter's prediction, m/s, beyond which
/// the signal jumped: ten times its noise on a production car (0.03 m/s), where a step's
/// prediction is off by the offset times 10 ms.
const SPEED_JUMP: f64 = 0.3;

/// The longitudinal filter.
#[derive(Debug, Clone)]
struct AxleFilter {
    mu: f64,
    observability: Observability,
    /// The variance of μ that the accelerometer's offset puts into the recent samples,
    /// smoothed like the lateral paths' shared error ([`super::friction::Deviation`]), from
    /// the first sample's (infinite before one).
    offset_variance: f64,
}

/// The longitudinal path of both axles.
#[derive(Debug, Clone)]
pub struct Longitudinal {
    tuning: LongitudinalTuning,
    filter: AxleFilter,
    speed: SpeedFilter,
    /// Whether the last step took a sample.
    sampled: bool,
    /// Whether the last step's tires carried a strong force in their linear range.
    linear_at_strong_force: bool,
}

/// One path's view of an axle, for [`merge`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxleView {
    pub mu: f64,
    pub confidence: f64,
    /// Information about μ, 1/σ².
    pub information: f64,
}

impl AxleView {
    /// The deviation of the longitudinal path's μ, for the bounds: its statistics, and a
    /// relative error of [`LONGITUDINAL_MODEL_ERROR`] through its confidence (which stands for
    /// its excitation); infinite without either.
    pub fn sigma(&self) -> f64 {
        if !(self.confidence > 0.0 && self.information > 0.0) {
            return f64::INFINITY;
        }
        let model = LONGITUDINAL_MODEL_ERROR * self.mu / self.confidence;
        (1.0 / self.information + model * model).sqrt()
    }
}

/// The longitudinal path's relative error at full confidence. Its samples are not yet checked
/// against the truth the way the lateral path's are (coverage); this makes it valid from a
/// confidence of about 0.4 on, where tests/longitudinal.rs finds it within 5 % (8 % in wheel
/// spin).
pub const LONGITUDINAL_MODEL_ERROR: f64 = 0.02;

impl Longitudinal {
    pub fn new(friction: &FrictionTuning) -> Self {
        let tuning = LongitudinalTuning::default();
        Longitudinal {
            tuning,
            filter: AxleFilter {
                mu: friction.mu_initial,
                observability: Observability::default(),
                offset_variance: f64::INFINITY,
            },
            speed: SpeedFilter::new(&tuning),
            sampled: false,
            linear_at_strong_force: false,
        }
    }

    /// The estimator did not step (a gap, a stop, an implausible sample): the speed starts
    /// again from the next measurement, not from a prediction across the gap (whose first
    /// error, metres a second, the offset would have learnt from).
    pub fn restart(&mut self) {
        self.speed.restart();
    }

    /// Whether the last [`Longitudinal::step`] took a sample: the road was observed then.
    pub fn sampled(&self) -> bool {
        self.sampled
    }

    /// Whether the path's held μ may be vouched for at the last step: not when the tires
    /// carried a strong force in their linear range. The wheels of a driven axle that reach a
    /// grippier road stop slipping at the same force (a front-drive car accelerating at its
    /// limit on μ 0.3 onto 0.7: the slip from 8 % to 2 % in two steps), and the held μ of the
    /// old road stayed valid for 3–8 steps, 0.15 % of the normal drive's valid steps more than
    /// 10 % off. A foot easing off looks the same, so this costs availability, not accuracy.
    pub fn is_checkable(&self) -> bool {
        !self.linear_at_strong_force
    }

    /// One step: `m` is the offset-corrected measurement (with its wheel speeds), `alpha`
    /// and `vy` the lateral path's slip angles and lateral velocity, `fy_front` its front
    /// force. Without wheel speeds it ages what it knows and learns nothing.
    pub fn step(
        &mut self,
        p: &EstimatorParams,
        m: &Measurement,
        alpha: Axles<f64>,
        vy: f64,
        fy_front: f64,
        decay: &Decay,
    ) {
        let t = self.tuning;
        let dt = decay.dt;
        self.sampled = false;
        let usable = m.wheel_speeds.is_some() && m.speed >= t.min_speed;
        // The body's a_x is the speed's rate less the turn's `ω V_y` (a few tenths of a m/s²
        // near the limit of a turn): the filter would learn that as an offset.
        let speed_rate = m.ax + m.yaw_rate * vy;
        let speed = self
            .speed
            .step(&t, usable.then_some(m.speed), speed_rate, dt);
        let m = &Measurement {
            speed: speed.unwrap_or(m.speed),
            ..*m
        };
        let filter = &mut self.filter;
        let observation = sample(&t, p, m, alpha, vy, fy_front);
        self.linear_at_strong_force = matches!(observation, Observation::LinearAtStrongForce);
        let Observation::Sample(s) = observation else {
            filter.observability.advance(decay, 0.0);
            return;
        };
        filter.observability.advance(decay, s.excitation);
        if s.weight.is_finite() && s.weight > 0.0 {
            filter.observability.add_information(s.weight);
            filter.offset_variance = if filter.offset_variance.is_finite() {
                let k = decay.smoothing();
                filter.offset_variance + k * (s.offset_variance - filter.offset_variance)
            } else {
                s.offset_variance
            };
            let info = filter.observability.information();
            filter.mu += s.weight / info * (s.mu - filter.mu);
            self.sampled = true;
        }
    }

    /// The deviation of the path's μ: its view's ([`AxleView::sigma`]) and the error the
    /// accelerometer's offset puts into its recent samples.
    pub fn sigma(&self, view: &AxleView) -> f64 {
        view.sigma().hypot(self.filter.offset_variance.sqrt())
    }

    /// What the path knows, for an axle: the car's μ, its confidence at the car's `weight`
    /// (N), and its information.
    pub fn view(&self, f: &FrictionTuning, weight: f64) -> AxleView {
        let a = &self.filter;
        AxleView {
            mu: a.mu,
            confidence: a.observability.confidence(f, weight),
            information: a.observability.information(),
        }
    }
}

/// One step's sample of the car's μ: the μ, its information and the excitation it came with.
struct Sample {
    mu: f64,
    weight: f64,
    excitation: f64,
    /// The variance of `mu` from the accelerometer's offset.
    offset_variance: f64,
}

/// What one step's wheel speeds and force say about μ.
enum Observation {
    Sample(Sample),
    /// A strong force with the tires too near linear to tell μ; also one with more force
    /// than the slip can carry at any μ, or with force and slip of opposite signs.
    LinearAtStrongForce,
    /// Nothing: no usable wheel speeds, too weak a force, or no root in the search range
    /// (rare past the checks above).
    Nothing,
}

/// What the step `m` (its speed already filtered) gives: a sample, or why none (no usable
/// wheel speeds, too weak a force, the tires too near linear to tell μ, no root).
fn sample(
    t: &LongitudinalTuning,
    p: &EstimatorParams,
    m: &Measurement,
    alpha: Axles<f64>,
    vy: f64,
    fy_front: f64,
) -> Observation {
    let f = &p.friction;
    let Some(wheels) = m
        .wheel_speeds
        .filter(|w| w.is_finite() && m.speed >= t.min_speed)
    else {
        return Observation::Nothing;
    };
    // The whole car, not each axle: the IMU measures the sum of the tire forces well,
    // but how it splits between the axles (brake balance, the wheels' own inertia while
    // ABS cycles them) is only known roughly.
    let fx = axle_forces(&p.vehicle, m, fy_front);
    let total = fx.front + fx.rear;
    // Checked before the tire models are built, which most steps of a drive would build for
    // nothing (issue 12). A NaN force is weak.
    let strong = total.abs() >= t.force_share_min * p.vehicle.mass * GRAVITY;
    if !strong {
        return Observation::Nothing;
    }
    let kappa = slip_ratios(&p.vehicle, m, wheels, vy);
    let model = CarModel::new(&p.tire, p.vehicle.wheel_loads(m.ax, m.ay), kappa, alpha);
    let shrunk = model
        .slips()
        .map(|k| k.signum() * (k.abs() - t.slip_noise).max(0.0));
    let nonlinearity = model.saturation(t, shrunk, total);
    let nonlinear = nonlinearity >= t.nonlinearity_min;
    if !nonlinear {
        return Observation::LinearAtStrongForce;
    }
    let Some(mu) = model.solve_mu(total, f.mu_min, f.mu_max) else {
        return Observation::Nothing;
    };
    let excitation = ((nonlinearity - t.nonlinearity_min)
        / (t.nonlinearity_full - t.nonlinearity_min))
        .clamp(0.0, 1.0);
    // Analytic: the central differences these replaced were off by up to 5e-7 (in μ) and
    // 7e-5 (in κ) relative, and cost four evaluations of the car.
    let slopes = model.force_and_slopes(mu);
    let weight = slopes.per_mu.powi(2)
        / (t.force_noise.powi(2)
            + (t.model_error * total).powi(2)
            + (slopes.per_kappa * t.slip_noise).powi(2));
    let offset_variance = (p.vehicle.mass * t.ax_offset / slopes.per_mu).powi(2);
    Observation::Sample(Sample {
        mu,
        weight,
        excitation,
        offset_variance,
    })
}

/// Fuses an axle's lateral and longitudinal views by information, each weighted by its
/// confidence (a path that is not excited does not drag the other). The confidence is the
/// better of the two. With no longitudinal confidence it is the lateral view, unchanged.
pub fn merge(lateral: AxleView, longitudinal: AxleView) -> (f64, f64) {
    let wx = longitudinal.confidence * longitudinal.information;
    if !(wx > 0.0 && wx.is_finite()) {
        return (lateral.mu, lateral.confidence);
    }
    let wy = lateral.confidence * lateral.information;
    let wy = if wy.is_finite() { wy } else { 0.0 };
    let mu = (wy * lateral.mu + wx * longitudinal.mu) / (wy + wx);
    (mu, lateral.confidence.max(longitudinal.confidence))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four tires at `load` each, all at slip `kappa`, in a straight line.
    fn straight(load: f64, kappa: f64) -> CarModel {
        let p = TireParams::default();
        CarModel::new(
            &p,
            Axles::both(Sides::both(load)),
            Axles::both(Sides::both(kappa)),
            Axles::both(0.0),
        )
    }

    #[test]
    fn the_inverse_returns_the_friction_of_a_saturating_force_either_way() {
        for mu in [0.15, 0.3, 0.5, 0.9] {
            for kappa in [-0.15, -0.05, 0.05, 0.2] {
                let car = straight(1750.0, kappa);
                let fx = car.force(mu);
                if car.nonlinearity([kappa; 4], fx) < 0.1 {
                    continue;
                }
                let got = car.solve_mu(fx, 0.05, 2.0).unwrap();
                assert!((got - mu).abs() < 1e-6, "μ {mu} κ {kappa}: {got}");
            }
        }
        // Linear range: the force hardly depends on μ, and it says so.
        let car = straight(1750.0, 0.002);
        assert!(car.nonlinearity([0.002; 4], car.force(0.9)) < 0.05);
    }

    /// An open differential on a bank: the driven axle's two wheels carry the same force, the
    /// lighter one spinning far past its peak while the heavier one grips. The inverse at
    /// each wheel's own slip and load returns the road's μ; the mean of the slips at the
    /// mean load (the axle model this replaced) reads it low.
    #[test]
    fn wheels_that_spin_apart_read_the_road_at_their_own_slips() {
        let p = TireParams::default();
        let mu = 0.2;
        let (heavy, light) = (3300.0, 2900.0);
        let tire = |load| LongitudinalTire::new(&p, load);
        // Each wheel's slip at the force the lighter one carries at 15 % (past its peak).
        let force = tire(light).force(0.15, mu);
        let heavy_slip = (1..2000)
            .map(|i| i as f64 * 1e-5)
            .find(|&k| tire(heavy).force(k, mu) >= force)
            .unwrap();
        let loads = Axles::new(Sides::new(heavy, light), Sides::both(0.0));
        let slips = Axles::new(Sides::new(heavy_slip, 0.15), Sides::both(0.0));
        let own = CarModel::new(&p, loads, slips, Axles::both(0.0));
        let got = own.solve_mu(2.0 * force, 0.05, 1.2).unwrap();
        // Within what the heavy wheel's slip, found on a grid of 1e-5, leaves.
        assert!((got - mu).abs() < 1e-3, "{got}");
        let mean_load = Sides::both(0.5 * (heavy + light));
        let mean_slip = Sides::both(0.5 * (heavy_slip + 0.15));
        let averaged = CarModel::new(
            &p,
            Axles::new(mean_load, Sides::both(0.0)),
            Axles::new(mean_slip, Sides::both(0.0)),
            Axles::both(0.0),
        );
        let low = averaged.solve_mu(2.0 * force, 0.05, 1.2).unwrap();
        println!("own slips {got:.4}, the mean slip {low:.4}, on μ {mu}");
        assert!(low < 0.95 * mu, "{low}");
    }

    /// In a left turn the right wheels roll faster than the left: four wheel speeds at each
    /// wheel's own ground speed slip by nothing, and so do the axles' means at the axles'
    /// centres, without the `±r t/(2v)` (here ±1.5 %) a mean taken against each wheel's
    /// ground would give.
    #[test]
    fn a_turn_s_wheel_speeds_slip_by_nothing_per_wheel_or_per_axle() {
        let p = EstimatorParams::default();
        let v = &p.vehicle;
        let (speed, yaw_rate) = (15.0, 0.3);
        let m = Measurement {
            speed,
            yaw_rate,
            ..Default::default()
        };
        let half = 0.5 * v.track_width;
        let (left, right) = (speed - yaw_rate * half, speed + yaw_rate * half);
        let wheels = WheelSpeeds::Wheels(Axles::both(Sides::new(left, right)));
        let per_wheel = slip_ratios(v, &m, wheels, 0.0);
        let means = WheelSpeeds::AxleMeans(Axles::both(speed));
        let per_axle = slip_ratios(v, &m, means, 0.0);
        for kappa in [per_wheel, per_axle] {
            for s in [kappa.front, kappa.rear] {
                assert!(s.left.abs() < 1e-12 && s.right.abs() < 1e-12, "{kappa:?}");
            }
        }
        let split = slip_ratios(
            v,
            &m,
            WheelSpeeds::Wheels(Axles::both(Sides::both(speed))),
            0.0,
        );
        assert!(
            split.rear.left > 0.01 && split.rear.right < -0.01,
            "{split:?}"
        );
    }

    /// A driven axle's wheels that stop slipping at the same force (onto a grippier road)
    /// leave the held μ unchecked; a weak force does not, nor does a saturating one.
    #[test]
    fn a_strong_force_at_a_linear_slip_leaves_the_held_mu_unchecked() {
        let p = EstimatorParams::default();
        let decay = Decay::new(&p.friction, 0.01);
        let mut path = Longitudinal::new(&p.friction);
        let speed = 20.0;
        let mut step = |ax: f64, slip: f64| {
            let m = Measurement {
                speed,
                ax,
                wheel_speeds: Some(WheelSpeeds::Wheels(Axles::both(Sides::both(
                    speed * (1.0 + slip),
                )))),
                ..Default::default()
            };
            path.step(&p, &m, Axles::default(), 0.0, 0.0, &decay);
            (path.sampled(), path.is_checkable())
        };
        // Wheel spin at the limit of a slippery road: sampled, and checked.
        assert_eq!(step(2.0, 0.10), (true, true));
        // The same force with the wheels gripping: nothing checks the μ of the spin.
        assert_eq!(step(2.0, 0.01), (false, false));
        // Coasting: nothing to check against, and nothing that says the road changed.
        assert_eq!(step(0.1, 0.0), (false, true));
        // Braking, the same both ways.
        assert_eq!(step(-2.0, -0.10), (true, true));
        assert_eq!(step(-2.0, -0.01), (false, false));
        assert_eq!(step(-0.1, 0.0), (false, true));
    }

    /// An accelerometer offset of either sign: the filtered speed does not lead or trail the
    /// speed signal by `offset × τ` (15 mm/s at 0.05 m/s², 0.15 % of slip at 10 m/s), and the
    /// offset learned survives a restart of the speed.
    #[test]
    fn the_speed_filter_learns_the_accelerometer_offset_of_either_sign() {
        let t = LongitudinalTuning::default();
        let dt = 0.01;
        for offset in [-0.05, 0.05] {
            let mut filter = SpeedFilter::new(&t);
            let speed = |k: usize| 10.0 + 1.5 * k as f64 * dt;
            let mut last = 0.0;
            for k in 0..=500 {
                last = filter.step(&t, Some(speed(k)), 1.5 + offset, dt).unwrap();
            }
            let lead = last - speed(500);
            assert!(lead.abs() < 2e-4, "offset {offset}: {lead} m/s");
            assert!(
                (filter.ax_offset() - offset).abs() < 2e-3,
                "{}",
                filter.ax_offset()
            );
            // A step without a usable speed restarts the speed, not the offset; so does a
            // speed signal that jumps.
            assert_eq!(filter.step(&t, None, 0.0, dt), None);
            assert_eq!(filter.step(&t, Some(12.0), 0.0, dt), Some(12.0));
            assert_eq!(filter.step(&t, Some(15.0), 0.0, dt), Some(15.0));
            assert!((filter.ax_offset() - offset).abs() < 2e-3);
        }
    }

    /// A start on a 6 % grade (the accelerometer reads `g sin θ`, 0.59 m/s², beyond the
    /// speed's change), then the road turning to a 6 % descent over 2 s: the offset is learnt
    /// within half a second, and followed through the change, the speed within a few mm/s.
    #[test]
    fn the_speed_filter_learns_a_grade_at_once_and_follows_one_that_changes() {
        let t = LongitudinalTuning::default();
        let dt = 0.01;
        let grade = |time: f64| 0.59 * (1.0 - (time - 2.0).clamp(0.0, 2.0));
        let mut filter = SpeedFilter::new(&t);
        let (mut speed, mut worst_lead, mut worst_lag) = (10.0, 0.0f64, 0.0f64);
        for k in 0..=600 {
            let time = k as f64 * dt;
            // Accelerating at 1 m/s²: the accelerometer reads that and the grade.
            speed += dt;
            let v = filter.step(&t, Some(speed), 1.0 + grade(time), dt).unwrap();
            if time >= 0.5 {
                worst_lead = worst_lead.max((v - speed).abs());
                worst_lag = worst_lag.max((filter.ax_offset() - grade(time)).abs());
            }
        }
        println!("from 0.5 s: speed within {worst_lead:.4} m/s, offset within {worst_lag:.3}");
        assert!(worst_lead < 0.01, "{worst_lead} m/s");
        assert!(worst_lag < 0.1, "{worst_lag} m/s²");
        assert!((filter.ax_offset() + 0.59).abs() < 0.01);
    }

    /// The speed signal's white noise (0.03 m/s, uniform here) comes out of the filter
    /// about three times smaller: its purpose, since a noisy slip biases μ low.
    #[test]
    fn the_speed_filter_smooths_the_speed_signal() {
        let t = LongitudinalTuning::default();
        let dt = 0.01;
        let mut filter = SpeedFilter::new(&t);
        let mut state: u64 = 7;
        let (mut sum_in, mut sum_out, mut n) = (0.0, 0.0, 0);
        for k in 0..3000 {
            let speed = 10.0 + k as f64 * dt;
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // Uniform on ±0.052: σ 0.03.
            let noise =
                0.03 * 3f64.sqrt() * (2.0 * (state >> 11) as f64 / (1u64 << 53) as f64 - 1.0);
            let v = filter.step(&t, Some(speed + noise), 1.0, dt).unwrap();
            if k >= 100 {
                sum_in += noise * noise;
                sum_out += (v - speed).powi(2);
                n += 1;
            }
        }
        let (rms_in, rms_out) = ((sum_in / n as f64).sqrt(), (sum_out / n as f64).sqrt());
        println!("speed noise {rms_in:.4} m/s in, {rms_out:.4} m/s out");
        assert!(rms_out < 0.4 * rms_in, "{rms_out} of {rms_in}");
    }

    /// Near the limit of a turn the combined-slip weights take a third of the stiffness, and
    /// a force 20 % below the linear one is within what they could be wrong by; in a
    /// straight line the same force is saturation.
    #[test]
    fn a_turn_s_combined_slip_must_be_exceeded_before_a_sample_counts() {
        let t = LongitudinalTuning::default();
        let kappa = [0.01; 4];
        // Either turn: the weights are near even in α (`r_Hx1` shifts them a little).
        for alpha in [0.0, 0.1, -0.1] {
            let car = CarModel::new(
                &TireParams::default(),
                Axles::new(Sides::both(3000.0), Sides::both(2500.0)),
                Axles::both(Sides::both(0.01)),
                Axles::both(alpha),
            );
            // Slips of opposite signs (one axle braking, one driving) weigh by their size.
            let mixed = car.stiffness_share([0.01, 0.01, -0.009, -0.009]);
            let low = car.wheels.iter().map(|w| w.weight).fold(1.0, f64::min);
            assert!(mixed >= low - 1e-12 && mixed <= 1.0 + 1e-12, "{mixed}");
            let linear: f64 = car.wheels.iter().map(|w| w.stiffness() * w.kappa).sum();
            let fx = 0.8 * linear;
            let share = car.stiffness_share(kappa);
            assert!((car.nonlinearity(kappa, fx) - 0.2).abs() < 1e-12);
            let saturation = car.saturation(&t, kappa, fx);
            if alpha == 0.0 {
                assert!((share - 1.0).abs() < 1e-3, "{share}");
                assert!(saturation >= t.nonlinearity_min, "{saturation}");
            } else {
                assert!(share < 0.75, "{share}");
                assert!(saturation < t.nonlinearity_min, "{share} {saturation}");
            }
        }
    }

    #[test]
    fn merging_without_longitudinal_confidence_is_the_lateral_view() {
        let lateral = AxleView {
            mu: 0.41,
            confidence: 0.7,
            information: 3e4,
        };
        let none = AxleView {
            mu: 0.9,
            confidence: 0.0,
            information: 1e9,
        };
        assert_eq!(merge(lateral, none), (0.41, 0.7));
        let sure = AxleView {
            mu: 0.5,
            confidence: 0.9,
            information: 3e4,
        };
        let (mu, c) = merge(lateral, sure);
        assert!(mu > 0.41 && mu < 0.5 && c == 0.9, "{mu} {c}");
    }

    /// xorshift64*, in [0, 1): reproducible random cases without a dependency.
    fn uniform(state: &mut u64) -> f64 {
        *state ^= *state >> 12;
        *state ^= *state << 25;
        *state ^= *state >> 27;
        (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A car of random wheel loads and slips (all of one sign), random slip angles, and a
    /// force that some μ in [0.02, 1.5] gives, a few per cent off: some outside [0.05, 1.2],
    /// some linear.
    fn random_case(state: &mut u64) -> (CarModel, f64) {
        let mut u = |lo: f64, hi: f64| lo + (hi - lo) * uniform(state);
        let sign = if u(0.0, 1.0) < 0.5 { -1.0 } else { 1.0 };
        let mut sides =
            |lo: f64, hi: f64, scale: f64| Sides::new(scale * u(lo, hi), scale * u(lo, hi));
        let kappa = Axles::new(sides(0.001, 0.4, sign), sides(0.001, 0.4, sign));
        let loads = Axles::new(sides(750.0, 6500.0, 1.0), sides(750.0, 6500.0, 1.0));
        let alpha = Axles::new(u(-0.1, 0.1), u(-0.1, 0.1));
        let car = CarModel::new(&TireParams::default(), loads, kappa, alpha);
        let fx = car.force(u(0.02, 1.5)) * u(0.97, 1.03);
        (car, fx)
    }

    #[test]
    fn the_newton_inverse_is_the_bisection_it_replaced() {
        let mut state = 0x9e37_79b9_7f4a_7c15;
        let (mut solved, mut outside, mut evaluations) = (0, 0, 0);
        for _ in 0..20_000 {
            let (car, fx) = random_case(&mut state);
            let old = bisect_mu(|mu| car.force(mu), fx, 0.05, 1.2);
            let count = std::cell::Cell::new(0);
            let counted = |mu| {
                count.set(count.get() + 1);
                car.force_and_slopes(mu)
            };
            let new = newton_mu(counted, fx, 0.05, 1.2, fx.abs() / car.peak_per_mu());
            match (old, new) {
                (Some(old), Some(new)) => {
                    assert!(
                        (old - new).abs() <= 1e-10,
                        "κ {:?} fx {fx}: bisection {old}, Newton {new}",
                        car.slips()
                    );
                    solved += 1;
                    evaluations += count.get();
                }
                (None, None) => outside += 1,
                _ => panic!(
                    "κ {:?} fx {fx}: bisection {old:?}, Newton {new:?}",
                    car.slips()
                ),
            }
        }
        // Both kinds of case are there, and Newton is the cheaper by far.
        assert!(solved > 10_000 && outside > 1_000, "{solved} {outside}");
        let mean = evaluations as f64 / solved as f64;
        assert!(mean < 8.0, "{mean} evaluations a solve");
    }

    #[test]
    fn the_analytic_slopes_are_the_finite_differences() {
        let mut state = 0x2545_f491_4f6c_dd1d;
        for _ in 0..2_000 {
            let (car, _) = random_case(&mut state);
            let mu = 0.05 + 1.15 * uniform(&mut state);
            let s = car.force_and_slopes(mu);
            assert_eq!(s.force, car.force(mu));
            let h = 1e-6;
            let per_mu = (car.force(mu + h) - car.force(mu - h)) / (2.0 * h);
            let at = |shift: f64| -> f64 {
                (car.wheels.iter())
                    .map(|w| w.force(w.kappa + shift, mu))
                    .sum()
            };
            let d = 1e-7;
            let per_kappa = (at(d) - at(-d)) / (2.0 * d);
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1.0);
            assert!(
                close(s.per_mu, per_mu),
                "∂F/∂μ {} against {per_mu}",
                s.per_mu
            );
            assert!(
                close(s.per_kappa, per_kappa),
                "∂F/∂κ {} against {per_kappa}",
                s.per_kappa
            );
        }
    }

    #[test]
    fn a_slip_angle_costs_braking_force() {
        let t = LongitudinalTire::new(&TireParams::default(), 3000.0);
        assert!((t.g.weight(-0.05, 0.0) - 1.0).abs() < 0.01);
        assert!(t.g.weight(-0.05, 0.08) < 0.95);
    }
}
