//! The paper's baseline: a traditional moving-horizon estimator with state `ζ = μ` (Eq. 19–24).
//!
//! Over the last `N` samples the decision variables are the friction at the window's start
//! `μ_0` and the disturbances `v_0 … v_{N-2}`, with `μ_{k+1} = μ_k + v_k` (`ζ̇ = 0` plus noise).
//! The model outputs are, per sample, `a_y,k = (F_f(α_f,k, μ_k) cos δ_k + F_r(α_r,k, μ_k))/m` and
//! the yaw rate integrated over the window from the measured yaw rate at its start. The cost
//! (Eq. 23) is
//!
//! ```text
//! Σ_k ‖ξ̃_k − ξ_k‖²_Γξ + Σ_k ‖v_k‖²_Γv + ‖μ_0 − μ̄‖²_Γζ
//! ```
//!
//! with `0 ≤ μ_k ≤ 1`, `|a_y,k| ≤ μ_max g` and `|ω_k| ≤ μ_max g / V_x,k`. Table 5's weights read
//! sensibly in SI here and are the defaults. `μ̄` is the previous solution's second element,
//! which is the new window's first; at start it is 0.1.
//!
//! The problem is nonlinear in μ, so it is solved by sequential quadratic programming: each
//! iteration linearises the outputs (Gauss–Newton), solves the QP with all the constraints by
//! clarabel, and takes the longest step of 1, ½, ¼, … that lowers the cost. It stops when no
//! μ in the window moves by more than `tolerance` (default 1e-6), or after `max_iterations`
//! (default 30), counted in [`TraditionalMhe::iterations`] so that a benchmark can show the
//! solves are converged, not cut short.
//!
//! The slip angles need `V_y`; both methods use the same observer (fed by the same S-MHE
//! forces), so that they differ only in how they get μ.

use std::collections::VecDeque;

use nalgebra::{DMatrix, DVector, DVectorView};

use super::axles::Axles;
use super::friction::{
    Bounds, Decay, Deviation, Observability, bounds, is_valid, road_change_probability,
    sample_weight, shrunk, used_friction,
};
use super::front_end::{FrontEnd, tire_ax};
use super::mhe_qp::QpWorkspace;
use super::tire::{AxleAtSlip, AxleTerms};
use super::transients::Transients;
use super::vehicle::GRAVITY;
use super::{Estimate, EstimatorParams, FrictionEstimator, Measurement};

/// Settings of the baseline; defaults are Table 5.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MheTuning {
    pub horizon: usize,
    /// `Γξ`: [lateral acceleration, yaw rate].
    pub output_weight: [f64; 2],
    /// `Γv`.
    pub disturbance_weight: f64,
    /// `Γζ`.
    pub arrival_weight: f64,
    /// `ζ̄(0)`.
    pub prior: f64,
    pub mu_min: f64,
    pub mu_max: f64,
    pub tolerance: f64,
    pub max_iterations: usize,
}

impl Default for MheTuning {
    fn default() -> Self {
        MheTuning {
            horizon: 10,
            output_weight: [1400.0, 1400.0],
            disturbance_weight: 1.0,
            arrival_weight: 500.0,
            prior: 0.1,
            // The paper's bound is 0, but at μ = 0 the MF's `B_y = K_y/(C_y D_y)` is infinite
            // and the force and its gradient vanish: a trap no descent method leaves.
            mu_min: 0.05,
            mu_max: 1.0,
            tolerance: 1e-6,
            max_iterations: 30,
        }
    }
}

impl MheTuning {
    /// The number of samples in the window (at least 2).
    fn window(&self) -> usize {
        self.horizon.max(2)
    }
}

/// What the window keeps of one sample.
#[derive(Debug, Clone, Copy)]
struct WindowSample {
    ay: f64,
    yaw_rate: f64,
    steer_cos: f64,
    /// The steered drive force's push sideways, `F_xf sin δ` (N): what the S-MHE's outputs
    /// have on top of Eq. 1, which this model's must have too, or it explains its yaw moment
    /// by μ.
    front_push: f64,
    speed: f64,
    /// The tire models at the sample's slip angles.
    axles: Axles<AxleAtSlip>,
    /// Time to the next sample (0 for the newest).
    dt: f64,
}

pub struct TraditionalMhe {
    p: EstimatorParams,
    window: VecDeque<WindowSample>,
    /// μ over the window from the last solve, once there was one.
    trajectory: Option<DVector<f64>>,
    arrival: f64,
    front_end: FrontEnd,
    observability: Observability,
    /// The step's decay of the observability's memory (see [`Decay`]).
    decay: Decay,
    /// The deviation of μ, as the hierarchical method keeps it per axle (see
    /// [`super::friction`]), so that the two methods' bounds and validity mean the same.
    deviation: Deviation,
    transients: Transients,
    /// μ smoothed over the excitation's time constant: what "within 10 %" is a share of.
    smoothed_mu: Option<f64>,
    /// Metres driven since the last informative sample.
    quiet_distance: f64,
    /// The last step's bounds, where the next step's search for them starts.
    last_bounds: Option<Bounds>,
    sqp: Sqp,
    qp: QpWorkspace,
    iterations: u64,
    solves: u64,
    unconverged: u64,
}

/// The model along the window at a given μ trajectory: outputs and their sensitivities.
struct Evaluation {
    ay: DVector<f64>,
    yaw: DVector<f64>,
    /// ∂a_y,k/∂μ_k
    day: DVector<f64>,
    /// ∂(yaw acceleration)_k/∂μ_k, times dt_k
    dyaw_step: DVector<f64>,
    cost: f64,
}

impl Evaluation {
    fn new(n: usize) -> Self {
        Evaluation {
            ay: DVector::zeros(n),
            yaw: DVector::zeros(n),
            day: DVector::zeros(n),
            dyaw_step: DVector::zeros(n),
            cost: 0.0,
        }
    }
}

/// The SQP's working set, sized to the window once so that a solve allocates nothing.
///
/// The QP of an iteration is in the change of `z = [μ_0, v_0 …]`, so `μ = L z` with `L` the
/// lower-triangular matrix of ones. Its Gauss–Newton model of the cost (Eq. 23) has
///
/// ```text
/// P = 2 (Γξ,1 J_ayᵀ J_ay + Γξ,2 J_ωᵀ J_ω + Γv Σ_{k≥1} e_k e_kᵀ + Γζ e_0 e_0ᵀ)
/// q = 2 (Γξ,1 J_ayᵀ r_ay + Γξ,2 J_ωᵀ r_ω + Γv [0, μ_1 − μ_0, …] + Γζ (μ_0 − μ̄) e_0)
/// ```
///
/// with `r` the model outputs minus the measured and `J` their Jacobians in `z`: `a_y,k`
/// depends on `μ_k`, so on `z_0 … z_k`; `ω_k` on `μ_j` for `j < k`. The rows `A z ≤ b` are
/// the bounds of `μ`, `a_y` and `ω`, linearised: `A = [L; −L; J_ay; −J_ay; J_ω; −J_ω]`.
struct Sqp {
    /// The iterate and its model; a trial point and its model.
    mu: DVector<f64>,
    at_mu: Evaluation,
    trial: DVector<f64>,
    at_trial: Evaluation,
    /// The step in μ the last QP gave.
    step: DVector<f64>,
    measured_ay: DVector<f64>,
    measured_yaw: DVector<f64>,
    residual_ay: DVector<f64>,
    residual_yaw: DVector<f64>,
    /// `L`: `∂μ_k/∂z_c`, 1 for `c ≤ k`.
    mu_jacobian: DMatrix<f64>,
    /// `J_ay`, `J_ω`: row `k` is the gradient of `a_y,k`, `ω_k` in `z`.
    ay_jacobian: DMatrix<f64>,
    yaw_jacobian: DMatrix<f64>,
    /// `P` and `q`.
    hessian: DMatrix<f64>,
    gradient: DVector<f64>,
    /// `A` and `b`.
    rows: DMatrix<f64>,
    bounds: DVector<f64>,
}

impl Sqp {
    fn new(n: usize) -> Self {
        Sqp {
            mu: DVector::zeros(n),
            at_mu: Evaluation::new(n),
            trial: DVector::zeros(n),
            at_trial: Evaluation::new(n),
            step: DVector::zeros(n),
            measured_ay: DVector::zeros(n),
            measured_yaw: DVector::zeros(n),
            residual_ay: DVector::zeros(n),
            residual_yaw: DVector::zeros(n),
            mu_jacobian: DMatrix::from_fn(n, n, |k, c| if c <= k { 1.0 } else { 0.0 }),
            ay_jacobian: DMatrix::zeros(n, n),
            yaw_jacobian: DMatrix::zeros(n, n),
            hessian: DMatrix::zeros(n, n),
            gradient: DVector::zeros(n),
            rows: DMatrix::zeros(QpWorkspace::ROWS_PER_SAMPLE * n, n),
            bounds: DVector::zeros(QpWorkspace::ROWS_PER_SAMPLE * n),
        }
    }

    /// The Jacobians in `z` of the outputs at `mu`, and their residuals.
    fn linearise(&mut self) {
        let e = &self.at_mu;
        for k in 0..self.mu.len() {
            for c in 0..=k {
                self.ay_jacobian[(k, c)] = e.day[k];
            }
            let mut cumulative = 0.0;
            for c in (0..k).rev() {
                cumulative += e.dyaw_step[c];
                self.yaw_jacobian[(k, c)] = cumulative;
            }
        }
        self.residual_ay.copy_from(&e.ay);
        self.residual_ay -= &self.measured_ay;
        self.residual_yaw.copy_from(&e.yaw);
        self.residual_yaw -= &self.measured_yaw;
    }

    /// `P` (`hessian`) and `q` (`gradient`) of the Gauss–Newton model.
    fn cost_model(&mut self, t: &MheTuning, arrival: f64) {
        let [w_ay, w_yaw] = t.output_weight.map(|w| 2.0 * w);
        let (w_v, w_arrival) = (2.0 * t.disturbance_weight, 2.0 * t.arrival_weight);
        let (j_ay, j_yaw) = (&self.ay_jacobian, &self.yaw_jacobian);
        self.hessian.gemm_tr(w_ay, j_ay, j_ay, 0.0);
        self.hessian.gemm_tr(w_yaw, j_yaw, j_yaw, 1.0);
        self.gradient.gemv_tr(w_ay, j_ay, &self.residual_ay, 0.0);
        self.gradient.gemv_tr(w_yaw, j_yaw, &self.residual_yaw, 1.0);
        let mu = &self.mu;
        for k in 1..mu.len() {
            self.hessian[(k, k)] += w_v;
            self.gradient[k] += w_v * (mu[k] - mu[k - 1]);
        }
        self.hessian[(0, 0)] += w_arrival;
        self.gradient[0] += w_arrival * (mu[0] - arrival);
    }

    /// `A` (`rows`) and `b` (`bounds`): the bounds of μ, `a_y` and `ω`, linearised.
    fn constraints(&mut self, t: &MheTuning, window: &VecDeque<WindowSample>) {
        let n = self.mu.len();
        let blocks = [
            (&self.mu_jacobian, 1.0),
            (&self.mu_jacobian, -1.0),
            (&self.ay_jacobian, 1.0),
            (&self.ay_jacobian, -1.0),
            (&self.yaw_jacobian, 1.0),
            (&self.yaw_jacobian, -1.0),
        ];
        for (block, (jacobian, sign)) in blocks.into_iter().enumerate() {
            (self.rows.view_mut((block * n, 0), (n, n)))
                .zip_apply(jacobian, |row, j| *row = sign * j);
        }
        let (mu, e, b) = (&self.mu, &self.at_mu, &mut self.bounds);
        let ay_limit = t.mu_max * GRAVITY;
        for (k, sample) in window.iter().enumerate() {
            b[k] = t.mu_max - mu[k];
            b[n + k] = mu[k] - t.mu_min;
            b[2 * n + k] = ay_limit - e.ay[k];
            b[3 * n + k] = ay_limit + e.ay[k];
            // The first yaw rate is the measurement itself: its rows are empty.
            let yaw_limit = ay_limit / sample.speed.max(1.0);
            (b[4 * n + k], b[5 * n + k]) = if k == 0 {
                (1.0, 1.0)
            } else {
                (yaw_limit - e.yaw[k], yaw_limit + e.yaw[k])
            };
        }
    }
}

/// The model along `window` at the μ trajectory `mu`, into `e`.
fn evaluate(
    p: &EstimatorParams,
    window: &VecDeque<WindowSample>,
    arrival: f64,
    mu: &DVector<f64>,
    e: &mut Evaluation,
) {
    let v = &p.vehicle;
    let t = &p.mhe;
    e.cost = 0.0;
    let mut yaw = window[0].yaw_rate;
    for (k, s) in window.iter().enumerate() {
        let f = s.axles.front.force(mu[k]);
        let r = s.axles.rear.force(mu[k]);
        e.ay[k] = (f.fy * s.steer_cos + r.fy + s.front_push) / v.mass;
        e.day[k] = (f.dfy_dmu * s.steer_cos + r.dfy_dmu) / v.mass;
        e.yaw[k] = yaw;
        let yaw_acc =
            (v.lf * f.fy * s.steer_cos - v.lr * r.fy + v.lf * s.front_push) / v.yaw_inertia;
        let dyaw = (v.lf * f.dfy_dmu * s.steer_cos - v.lr * r.dfy_dmu) / v.yaw_inertia;
        e.dyaw_step[k] = dyaw * s.dt;
        yaw += yaw_acc * s.dt;
        e.cost += t.output_weight[0] * (s.ay - e.ay[k]).powi(2)
            + t.output_weight[1] * (s.yaw_rate - e.yaw[k]).powi(2);
        if k > 0 {
            e.cost += t.disturbance_weight * (mu[k] - mu[k - 1]).powi(2);
        }
    }
    e.cost += t.arrival_weight * (mu[0] - arrival).powi(2);
}

impl TraditionalMhe {
    pub fn new(p: EstimatorParams) -> Self {
        let n = p.mhe.window();
        TraditionalMhe {
            window: VecDeque::with_capacity(n),
            trajectory: None,
            arrival: p.mhe.prior,
            front_end: FrontEnd::new(&p),
            observability: Observability::default(),
            decay: Decay::default(),
            deviation: Deviation::default(),
            transients: Transients::default(),
            smoothed_mu: None,
            quiet_distance: 0.0,
            last_bounds: None,
            sqp: Sqp::new(n),
            qp: QpWorkspace::default(),
            iterations: 0,
            solves: 0,
            unconverged: 0,
            p,
        }
    }

    /// SQP iterations so far, solves so far, and solves that hit `max_iterations`.
    pub fn iterations(&self) -> (u64, u64, u64) {
        (self.iterations, self.solves, self.unconverged)
    }

    fn mu(&self) -> f64 {
        match &self.trajectory {
            Some(mu) => mu[mu.len() - 1],
            None => self.p.mhe.prior,
        }
    }

    fn held(&self, m: &Measurement) -> Estimate {
        let mu = self.mu();
        let t = &self.p.friction;
        let used = if m.is_plausible() {
            let m = &self.p.vehicle.level_imu(*m);
            used_friction(t, tire_ax(&self.p, m), m.ay)
        } else {
            0.0
        };
        let b = bounds(t, mu, f64::INFINITY, used, 1.0, None);
        Estimate {
            t: m.t,
            mu,
            mu_lower: b.lower,
            mu_upper: b.upper,
            mu_front: mu,
            mu_rear: mu,
            valid: false,
            confidence: 0.0,
            fy_front: self.front_end.forces().front,
            fy_rear: self.front_end.forces().rear,
            vy: self.front_end.vy(),
        }
    }

    /// One SQP step: the QP of the Gauss–Newton model around `sqp.mu` (see [`Sqp`]), solved
    /// for `z`, and the step in μ, `L z`, left in `sqp.step`. False if the QP was not solved.
    fn qp_step(&mut self) -> bool {
        let s = &mut self.sqp;
        s.linearise();
        s.cost_model(&self.p.mhe, self.arrival);
        s.constraints(&self.p.mhe, &self.window);
        let Some(z) = self.qp.solve(&s.hessian, &s.gradient, &s.rows, &s.bounds) else {
            return false;
        };
        let z = DVectorView::from_slice(z, z.len());
        s.step.gemv(1.0, &s.mu_jacobian, &z, 0.0);
        true
    }

    fn solve(&mut self) {
        let t = self.p.mhe;
        let n = self.window.len();
        let s = &mut self.sqp;
        for (k, sample) in self.window.iter().enumerate() {
            s.measured_ay[k] = sample.ay;
            s.measured_yaw[k] = sample.yaw_rate;
        }
        // Warm start: the previous trajectory shifted by one, its last value repeated.
        match &self.trajectory {
            Some(previous) => {
                s.mu.rows_mut(0, n - 1).copy_from(&previous.rows(1, n - 1));
                s.mu[n - 1] = previous[n - 1];
            }
            None => s.mu.fill(self.arrival),
        }
        evaluate(&self.p, &self.window, self.arrival, &s.mu, &mut s.at_mu);
        let mut converged = false;
        let mut previous_move = f64::INFINITY;
        for _ in 0..t.max_iterations {
            self.iterations += 1;
            if !self.qp_step() {
                break;
            }
            let s = &mut self.sqp;
            let mut scale = 1.0;
            let mut accepted = false;
            while scale > 1e-4 {
                for ((trial, m), d) in s.trial.iter_mut().zip(&s.mu).zip(&s.step) {
                    *trial = (m + scale * d).clamp(t.mu_min, t.mu_max);
                }
                evaluate(
                    &self.p,
                    &self.window,
                    self.arrival,
                    &s.trial,
                    &mut s.at_trial,
                );
                if s.at_trial.cost <= s.at_mu.cost {
                    let moved = s.step.iter().fold(0.0f64, |a, d| a.max((scale * d).abs()));
                    std::mem::swap(&mut s.mu, &mut s.trial);
                    std::mem::swap(&mut s.at_mu, &mut s.at_trial);
                    accepted = true;
                    // Converged when the step, or the error left after it, is below the
                    // tolerance. Full steps converge superlinearly here (each step is about
                    // the square of the last, relative to the first), so the error left after
                    // a step is about `moved · moved / previous_move`.
                    let remaining = if scale == 1.0 {
                        moved * (moved / previous_move).min(1.0)
                    } else {
                        moved
                    };
                    converged = moved < t.tolerance || remaining < t.tolerance;
                    previous_move = moved;
                    break;
                }
                scale *= 0.5;
            }
            // No descent from a full QP step means we are at the optimum to within round-off.
            if !accepted || converged {
                converged = true;
                break;
            }
        }
        self.solves += 1;
        if !converged {
            self.unconverged += 1;
        }
        match &mut self.trajectory {
            Some(trajectory) => trajectory.copy_from(&self.sqp.mu),
            None => self.trajectory = Some(self.sqp.mu.clone()),
        }
    }
}

impl FrictionEstimator for TraditionalMhe {
    fn step(&mut self, raw: &Measurement) -> Estimate {
        let Some(s) = self.front_end.begin(&self.p, raw) else {
            self.window.clear();
            self.transients.reset();
            self.smoothed_mu = None;
            return self.held(raw);
        };
        let transient = self.transients.step(&s);
        let alpha = self.front_end.slip_angles(&self.p, &s);
        if let Some(last) = self.window.back_mut() {
            last.dt = s.dt;
        }
        if self.window.len() == self.p.mhe.window() {
            self.window.pop_front();
            // The window moved on: the arrival prior is the old solution's second element.
            if let Some(trajectory) = &self.trajectory {
                self.arrival = trajectory[1];
            }
        }
        self.window.push_back(WindowSample {
            ay: s.m.ay,
            yaw_rate: s.m.yaw_rate,
            steer_cos: s.m.steer.cos(),
            front_push: Some(s.front_longitudinal * s.m.steer.sin())
                .filter(|push| push.is_finite())
                .unwrap_or(0.0),
            speed: s.m.speed,
            axles: Axles {
                front: s.models.terms.front.at_slip(alpha.front),
                rear: s.models.terms.rear.at_slip(alpha.rear),
            },
            dt: 0.0,
        });
        if self.window.len() < self.p.mhe.window() {
            return self.held(raw); // the horizon is not full yet
        }
        self.solve();
        let p = &self.p;

        // Validity and bounds as for the hierarchical method: samples of loaded, excited,
        // quasi-steady tires carry information, and the deviation is their statistics, the
        // error they share and the accelerometer's unexplained share.
        let mu = self.mu();
        // The window is short (10 samples), so its μ scatters from step to step (by ±0.011
        // at μ 0.4 on the hatchback's 2.5° ramp): what "within 10 %" is a share of is the
        // smoothed μ, or validity would flicker with the scatter near the threshold.
        let k = s.dt / (p.friction.excitation_smoothing + s.dt);
        let smoothed = self.smoothed_mu.get_or_insert(mu);
        *smoothed += k * (mu - *smoothed);
        let reference_mu = *smoothed;
        let f = s.models.terms.front.force(alpha.front, mu);
        let r = s.models.terms.rear.force(alpha.rear, mu);
        let total = f.fy.abs() + r.fy.abs();
        let sensitivity = f.dfy_dmu.abs() + r.dfy_dmu.abs();
        let slip_sigma = (self.front_end.slip_sigma(s.m.speed).powi(2)
            + p.friction.slip_uncertainty.powi(2))
        .sqrt();
        let nonlinear_at = |terms: &AxleTerms, alpha: f64, force: f64| {
            terms.nonlinearity(shrunk(alpha, slip_sigma), force) >= p.friction.nonlinearity_min
        };
        let nonlinear = nonlinear_at(&s.models.terms.front, alpha.front, s.forces.front)
            || nonlinear_at(&s.models.terms.rear, alpha.rear, s.forces.rear);
        let excitation = if total > 1e-9 && nonlinear {
            mu * sensitivity / total
        } else {
            0.0
        };
        self.decay = self.decay.at(&p.friction, s.dt);
        self.observability.advance(&self.decay, excitation);
        let excited = excitation >= p.friction.excitation_min;
        let lag = transient.force_lag(&p.friction);
        let slope = f.dfy_dalpha.abs() + r.dfy_dalpha.abs();
        let model_forces = Axles {
            front: f.fy,
            rear: r.fy,
        };
        let quasi_steady = transient.is_quasi_steady(&p.friction, model_forces);
        if excited && quasi_steady {
            let weight = sample_weight(&p.friction, f.dfy_dmu, f.fy, f.dfy_dalpha * slip_sigma)
                + sample_weight(&p.friction, r.dfy_dmu, r.fy, r.dfy_dalpha * slip_sigma);
            self.observability.add_information(weight);
            // What the window's samples share: the tire model's relative error, and the slip
            // angle's residual bias and its transient's error, through how both axles' force
            // moves with μ. (The MHE fits the measured a_y and yaw rate, not the S-MHE's
            // forces, so their lag is not in its quasi-steady samples; it counts below, while
            // the forces change fast.)
            let slip_error = p.friction.slip_bias.hypot(transient.slip);
            let correlated = ((p.friction.mu_model_error * total).powi(2)
                + (slope * slip_error).powi(2))
                / sensitivity.powi(2);
            self.deviation.settle(&self.observability, correlated);
            self.quiet_distance = 0.0;
        } else {
            self.deviation.age(s.dt);
            self.quiet_distance += s.m.speed.abs() * s.dt;
        }
        let confidence = self
            .observability
            .confidence(&p.friction, s.models.loads.front.max(s.models.loads.rear));
        // The road carries what the car uses: an estimate below it owns the difference.
        let used = used_friction(&p.friction, tire_ax(p, &s.m), s.m.ay);
        // While the forces change fast the MHE's μ follows its window through the
        // transient (the hierarchical method holds its mean): its error is the transient's
        // now, the S-MHE's lag and the slip angle's, through ∂F/∂μ.
        let transient_error = if quasi_steady {
            0.0
        } else {
            lag.hypot(slope * transient.slip) / sensitivity
        };
        let sigma = self
            .deviation
            .sigma(&p.friction, mu)
            .hypot(transient_error)
            .hypot((used - mu).max(0.0))
            .hypot(mu * self.front_end.unexplained_share(s.m.ay));
        let changed = road_change_probability(&p.friction, self.quiet_distance);
        let b = bounds(&p.friction, mu, sigma, used, changed, self.last_bounds);
        self.last_bounds = Some(b);
        Estimate {
            t: raw.t,
            mu,
            mu_lower: b.lower,
            mu_upper: b.upper,
            mu_front: mu,
            mu_rear: mu,
            // Not valid in a transient (in a 0.5 Hz slalom on μ 0.3 it read 0.27 and less,
            // confidently, before this gate and the slip transient in its deviation).
            valid: transient.is_checkable(&p.friction, model_forces)
                && is_valid(&p.friction, reference_mu, sigma),
            confidence,
            fy_front: f.fy,
            fy_rear: r.fy,
            vy: self.front_end.vy(),
        }
    }
}
