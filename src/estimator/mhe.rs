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

use super::friction::{Observability, sample_weight, shrunk};
use super::front_end::FrontEnd;
use super::mhe_qp::{QpRows, QpWorkspace};
use super::tire::AxleTerms;
use super::vehicle::{Axles, GRAVITY};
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

/// What the window keeps of one sample.
#[derive(Debug, Clone, Copy)]
struct WindowSample {
    ay: f64,
    yaw_rate: f64,
    steer_cos: f64,
    speed: f64,
    alpha: Axles,
    front: AxleTerms,
    rear: AxleTerms,
    /// Time to the next sample (0 for the newest).
    dt: f64,
}

pub struct TraditionalMhe {
    p: EstimatorParams,
    window: VecDeque<WindowSample>,
    /// μ over the window from the last solve (same length as the window).
    trajectory: Vec<f64>,
    arrival: f64,
    front_end: FrontEnd,
    observability: Observability,
    qp: QpWorkspace,
    iterations: u64,
    solves: u64,
    unconverged: u64,
}

/// The model along the window at a given μ trajectory: outputs and their sensitivities.
struct Evaluation {
    ay: Vec<f64>,
    yaw: Vec<f64>,
    /// ∂a_y,k/∂μ_k
    day: Vec<f64>,
    /// ∂(yaw acceleration)_k/∂μ_k, times dt_k
    dyaw_step: Vec<f64>,
    cost: f64,
}

impl TraditionalMhe {
    pub fn new(p: EstimatorParams) -> Self {
        let n = p.mhe.horizon.max(2);
        TraditionalMhe {
            window: VecDeque::with_capacity(n),
            trajectory: Vec::with_capacity(n),
            arrival: p.mhe.prior,
            front_end: FrontEnd::new(&p),
            observability: Observability::default(),
            qp: QpWorkspace::new(n),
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
        self.trajectory.last().copied().unwrap_or(self.p.mhe.prior)
    }

    fn held(&self, t: f64) -> Estimate {
        let mu = self.mu();
        Estimate {
            t,
            mu,
            mu_front: mu,
            mu_rear: mu,
            valid: false,
            confidence: 0.0,
            fy_front: self.front_end.forces().front,
            fy_rear: self.front_end.forces().rear,
            vy: self.front_end.vy(),
        }
    }

    fn evaluate(&self, mu: &[f64]) -> Evaluation {
        let v = &self.p.vehicle;
        let t = &self.p.mhe;
        let n = self.window.len();
        let mut e = Evaluation {
            ay: Vec::with_capacity(n),
            yaw: Vec::with_capacity(n),
            day: Vec::with_capacity(n),
            dyaw_step: Vec::with_capacity(n),
            cost: 0.0,
        };
        let mut yaw = self.window[0].yaw_rate;
        for (k, s) in self.window.iter().enumerate() {
            let f = s.front.force(s.alpha.front, mu[k]);
            let r = s.rear.force(s.alpha.rear, mu[k]);
            e.ay.push((f.fy * s.steer_cos + r.fy) / v.mass);
            e.day.push((f.dfy_dmu * s.steer_cos + r.dfy_dmu) / v.mass);
            e.yaw.push(yaw);
            let yaw_acc = (v.lf * f.fy * s.steer_cos - v.lr * r.fy) / v.yaw_inertia;
            let dyaw = (v.lf * f.dfy_dmu * s.steer_cos - v.lr * r.dfy_dmu) / v.yaw_inertia;
            e.dyaw_step.push(dyaw * s.dt);
            yaw += yaw_acc * s.dt;
            e.cost += t.output_weight[0] * (s.ay - e.ay[k]).powi(2)
                + t.output_weight[1] * (s.yaw_rate - e.yaw[k]).powi(2);
            if k > 0 {
                e.cost += t.disturbance_weight * (mu[k] - mu[k - 1]).powi(2);
            }
        }
        e.cost += t.arrival_weight * (mu[0] - self.arrival).powi(2);
        e
    }

    /// One SQP step: the Gauss–Newton model of the cost around `mu`, as a QP in the change of
    /// `z = [μ_0, v_0 …]`, with every constraint linearised. Returns the step in μ.
    fn qp_step(&mut self, mu: &[f64], e: &Evaluation) -> Option<Vec<f64>> {
        let t = self.p.mhe;
        let n = mu.len();
        let mut h = vec![0.0; n * n];
        let mut g = vec![0.0; n];
        let mut add = |grad: &[f64], weight: f64, residual: f64| {
            for r in 0..n {
                if grad[r] == 0.0 {
                    continue;
                }
                g[r] += weight * residual * grad[r];
                for c in 0..n {
                    h[r * n + c] += weight * grad[r] * grad[c];
                }
            }
        };
        // a_y,k depends on μ_k, so on z_0 … z_k; ω_k on μ_j for j < k.
        let mut grad = vec![0.0; n];
        for k in 0..n {
            let s = &self.window[k];
            grad.iter_mut()
                .enumerate()
                .for_each(|(c, x)| *x = if c <= k { e.day[k] } else { 0.0 });
            add(&grad, t.output_weight[0], e.ay[k] - s.ay);
            let mut cumulative = 0.0;
            grad.iter_mut().for_each(|x| *x = 0.0);
            for c in (0..k).rev() {
                cumulative += e.dyaw_step[c];
                grad[c] = cumulative;
            }
            add(&grad, t.output_weight[1], e.yaw[k] - s.yaw_rate);
        }
        for k in 1..n {
            grad.iter_mut()
                .enumerate()
                .for_each(|(c, x)| *x = if c == k { 1.0 } else { 0.0 });
            add(&grad, t.disturbance_weight, mu[k] - mu[k - 1]);
        }
        grad.iter_mut()
            .enumerate()
            .for_each(|(c, x)| *x = if c == 0 { 1.0 } else { 0.0 });
        add(&grad, t.arrival_weight, mu[0] - self.arrival);

        let ay_limit = t.mu_max * GRAVITY;
        let mut rhs = Vec::with_capacity(6 * n);
        for (k, (sample, &mu_k)) in self.window.iter().zip(mu).enumerate() {
            let yaw_limit = ay_limit / sample.speed.max(1.0);
            rhs.extend([t.mu_max - mu_k, mu_k - t.mu_min]);
            rhs.extend([ay_limit - e.ay[k], ay_limit + e.ay[k]]);
            if k == 0 {
                rhs.extend([1.0, 1.0]); // empty rows: the first yaw rate is measured
            } else {
                rhs.extend([yaw_limit - e.yaw[k], yaw_limit + e.yaw[k]]);
            }
        }
        let rows = QpRows {
            day: &e.day,
            dyaw_step: &e.dyaw_step,
            rhs: &rhs,
        };
        let z = self.qp.solve(&h, &g, &rows)?;
        let mut cumulative = 0.0;
        Some(
            z.iter()
                .map(|dz| {
                    cumulative += dz;
                    cumulative
                })
                .collect(),
        )
    }

    fn solve(&mut self) {
        let t = self.p.mhe;
        let n = self.window.len();
        // Warm start: the previous trajectory shifted by one, its last value repeated.
        let mut mu: Vec<f64> = self.trajectory.iter().copied().skip(1).collect();
        while mu.len() < n {
            mu.push(mu.last().copied().unwrap_or(self.arrival));
        }
        mu.truncate(n);
        let mut e = self.evaluate(&mu);
        let mut converged = false;
        let mut previous_move = f64::INFINITY;
        for _ in 0..t.max_iterations {
            self.iterations += 1;
            let Some(step) = self.qp_step(&mu, &e) else {
                break;
            };
            let mut scale = 1.0;
            let mut accepted = false;
            while scale > 1e-4 {
                let trial: Vec<f64> = mu
                    .iter()
                    .zip(&step)
                    .map(|(m, d)| (m + scale * d).clamp(t.mu_min, t.mu_max))
                    .collect();
                let te = self.evaluate(&trial);
                if te.cost <= e.cost {
                    let moved = step.iter().fold(0.0f64, |a, d| a.max((scale * d).abs()));
                    mu = trial;
                    e = te;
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
        self.trajectory = mu;
    }
}

impl FrictionEstimator for TraditionalMhe {
    fn step(&mut self, raw: &Measurement) -> Estimate {
        let Some(s) = self.front_end.begin(&self.p, raw) else {
            self.window.clear();
            return self.held(raw.t);
        };
        let alpha = self.front_end.slip_angles(&self.p, &s);
        if let Some(last) = self.window.back_mut() {
            last.dt = s.dt;
        }
        if self.window.len() == self.p.mhe.horizon.max(2) {
            self.window.pop_front();
            // The window moved on: the arrival prior is the old solution's second element.
            if self.trajectory.len() > 1 {
                self.arrival = self.trajectory[1];
            }
        }
        self.window.push_back(WindowSample {
            ay: s.m.ay,
            yaw_rate: s.m.yaw_rate,
            steer_cos: s.m.steer.cos(),
            speed: s.m.speed,
            alpha,
            front: s.models.front,
            rear: s.models.rear,
            dt: 0.0,
        });
        if self.window.len() < self.p.mhe.horizon.max(2) {
            return self.held(raw.t); // the horizon is not full yet
        }
        self.solve();
        let p = &self.p;

        // Validity as for the hierarchical method: the excitation of the axle forces.
        let mu = self.mu();
        let f = s.models.front.force(alpha.front, mu);
        let r = s.models.rear.force(alpha.rear, mu);
        let total = f.fy.abs() + r.fy.abs();
        let slip_sigma = (self.front_end.slip_sigma(s.m.speed).powi(2)
            + p.friction.slip_uncertainty.powi(2))
        .sqrt();
        let nonlinear_at = |terms: &crate::estimator::tire::AxleTerms, alpha: f64, force: f64| {
            terms.nonlinearity(shrunk(alpha, slip_sigma), force) >= p.friction.nonlinearity_min
        };
        let nonlinear = nonlinear_at(&s.models.front, alpha.front, s.forces.front)
            || nonlinear_at(&s.models.rear, alpha.rear, s.forces.rear);
        let excitation = if total > 1e-9 && nonlinear {
            mu * (f.dfy_dmu.abs() + r.dfy_dmu.abs()) / total
        } else {
            0.0
        };
        self.observability.advance(&p.friction, s.dt, excitation);
        if excitation >= p.friction.excitation_min {
            let weight = sample_weight(&p.friction, f.dfy_dmu, f.fy, f.dfy_dalpha * slip_sigma)
                + sample_weight(&p.friction, r.dfy_dmu, r.fy, r.dfy_dalpha * slip_sigma);
            self.observability.add_information(weight);
        }
        let confidence = self
            .observability
            .confidence(&p.friction, s.models.loads.front.max(s.models.loads.rear));
        Estimate {
            t: raw.t,
            mu,
            mu_front: mu,
            mu_rear: mu,
            valid: confidence >= p.friction.valid_confidence,
            confidence,
            fy_front: f.fy,
            fy_rear: r.fy,
            vy: self.front_end.vy(),
        }
    }
}
