//! Upper layer: the single-step moving-horizon estimator (S-MHE, Eq. 25–27) of the axle lateral
//! forces.
//!
//! Decision variables are the forces `x = [F_yf, F_yr]` and the output disturbance
//! `v = [v_1, v_2]`. The model output `ξ = h(x) + v` is linear in them:
//!
//! ```text
//! a_y     = (F_yf cos δ + F_yr) / m
//! ω_k     = ω_{k-1} + dt (l_f F_yf cos δ − l_r F_yr) / I_z
//! ```
//!
//! and the cost is `‖ξ̃ − ξ‖²_Γξ + ‖x − x̄‖²_Γζ + ‖v‖²_Γv` (Eq. 26), with box bounds on the
//! forces and on the outputs (Eq. 27). It is a strictly convex QP with 4 variables.
//!
//! Two solvers give the same answer:
//! - [`solve_clarabel`], the reference: the QP exactly as written, solved by clarabel;
//! - [`solve_fast`], the fast path: `v` is eliminated in closed form (for each output, the
//!   optimal `v` given `x` splits the residual in the ratio of the weights), the remaining
//!   2-variable box QP is solved by enumerating its active sets, and only if an output bound is
//!   then violated does it hand over to clarabel. Tests hold the two together on random problems.

use super::vehicle::{Axles, VehicleParams};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};

/// The weights of Eq. 26, in SI units (outputs in m/s² and rad/s, forces in N).
///
/// Table 5's values (14000, 0.1, 1) carry no units and, read in SI, let the force prior swamp
/// the yaw equation (its sensitivity is `dt·l/I_z`, about 5·10⁻⁶ per N), so the defaults are
/// derived from noise levels instead: `Γ = 1/σ²`, with σ the sensor noise of each output for
/// `Γξ`, the model error of each output for `Γv`, and the expected force change per step for
/// `Γζ` (so the prior is a random walk, as a Kalman filter would have it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmheWeights {
    /// `Γξ'`: [lateral acceleration, yaw rate].
    pub output: [f64; 2],
    /// `Γv`: [lateral acceleration, yaw rate].
    pub disturbance: [f64; 2],
    /// `Γζ'`: [front, rear].
    pub force_change: [f64; 2],
}

/// One step's QP.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmheProblem {
    /// Output `i` of the model is `a[i]·x + c[i] + v[i]`.
    pub a: [[f64; 2]; 2],
    pub c: [f64; 2],
    /// `ξ̃`, the measured outputs.
    pub measured: [f64; 2],
    /// `x̄`, the previous estimate.
    pub prior: [f64; 2],
    pub weights: SmheWeights,
    pub force_lo: [f64; 2],
    pub force_hi: [f64; 2],
    pub output_lo: [f64; 2],
    pub output_hi: [f64; 2],
}

/// One step's measurements as the S-MHE needs them.
#[derive(Debug, Clone, Copy)]
pub struct SmheInput {
    pub ay: f64,
    pub yaw_rate: f64,
    pub yaw_rate_prev: f64,
    pub steer: f64,
    pub dt: f64,
    pub speed: f64,
}

impl SmheProblem {
    /// Builds Eq. 27 for one step. Forces are bounded by `force_limit` (N, per axle); outputs by
    /// `|a_y| ≤ μ_max g`, `|ω| ≤ μ_max g / V_x` as in the paper.
    pub fn new(
        vehicle: &VehicleParams,
        weights: SmheWeights,
        input: &SmheInput,
        prior: Axles,
        force_limit: Axles,
        mu_max: f64,
    ) -> Self {
        let cos = input.steer.cos();
        let ay_limit = mu_max * super::vehicle::GRAVITY;
        let yaw_limit = ay_limit / input.speed.abs().max(1.0);
        SmheProblem {
            a: [
                [cos / vehicle.mass, 1.0 / vehicle.mass],
                [
                    input.dt * vehicle.lf * cos / vehicle.yaw_inertia,
                    -input.dt * vehicle.lr / vehicle.yaw_inertia,
                ],
            ],
            c: [0.0, input.yaw_rate_prev],
            measured: [input.ay, input.yaw_rate],
            prior: [prior.front, prior.rear],
            weights,
            force_lo: [-force_limit.front, -force_limit.rear],
            force_hi: [force_limit.front, force_limit.rear],
            output_lo: [-ay_limit, -yaw_limit],
            output_hi: [ay_limit, yaw_limit],
        }
    }

    /// The objective of Eq. 26 at `x`, `v`.
    pub fn cost(&self, x: [f64; 2], v: [f64; 2]) -> f64 {
        let w = &self.weights;
        (0..2)
            .map(|i| {
                let e = self.measured[i] - self.output(i, x, v);
                w.output[i] * e * e
                    + w.disturbance[i] * v[i] * v[i]
                    + w.force_change[i] * (x[i] - self.prior[i]).powi(2)
            })
            .sum()
    }

    fn output(&self, i: usize, x: [f64; 2], v: [f64; 2]) -> f64 {
        self.a[i][0] * x[0] + self.a[i][1] * x[1] + self.c[i] + v[i]
    }
}

/// Forces, disturbance and model outputs at the optimum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmheSolution {
    pub forces: [f64; 2],
    pub disturbance: [f64; 2],
    pub outputs: [f64; 2],
}

/// Why the reference solver gave no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("S-MHE QP not solved: {0}")]
pub struct SmheError(String);

/// The fast path; exact whenever it does not need to fall back to clarabel.
pub fn solve_fast(p: &SmheProblem) -> Result<SmheSolution, SmheError> {
    let w = &p.weights;
    // With v eliminated, output i contributes W_i (d_i − a_i·x)² with the weights in series.
    let mut h = [[0.0; 2]; 2];
    let mut g = [0.0; 2];
    for i in 0..2 {
        let wi = w.output[i] * w.disturbance[i] / (w.output[i] + w.disturbance[i]);
        let d = p.measured[i] - p.c[i];
        let a = p.a[i];
        for (r, row) in h.iter_mut().enumerate() {
            g[r] -= wi * d * a[r];
            for (c, cell) in row.iter_mut().enumerate() {
                *cell += wi * a[r] * a[c];
            }
        }
    }
    for j in 0..2 {
        h[j][j] += w.force_change[j];
        g[j] -= w.force_change[j] * p.prior[j];
    }
    let x = box_qp_2(h, g, p.force_lo, p.force_hi);
    let mut v = [0.0; 2];
    let mut outputs = [0.0; 2];
    for i in 0..2 {
        let e = p.measured[i] - p.output(i, x, [0.0; 2]);
        v[i] = w.output[i] / (w.output[i] + w.disturbance[i]) * e;
        outputs[i] = p.output(i, x, v);
        if !(p.output_lo[i]..=p.output_hi[i]).contains(&outputs[i]) {
            return solve_clarabel(p);
        }
    }
    Ok(SmheSolution {
        forces: x,
        disturbance: v,
        outputs,
    })
}

/// Minimises `½xᵀHx + gᵀx` over a box, for a positive definite 2×2 `H`, by trying every
/// combination of free / at-lower / at-upper per variable. The optimum is the feasible
/// candidate of least cost.
fn box_qp_2(h: [[f64; 2]; 2], g: [f64; 2], lo: [f64; 2], hi: [f64; 2]) -> [f64; 2] {
    let cost = |x: [f64; 2]| {
        0.5 * (h[0][0] * x[0] * x[0] + 2.0 * h[0][1] * x[0] * x[1] + h[1][1] * x[1] * x[1])
            + g[0] * x[0]
            + g[1] * x[1]
    };
    let det = h[0][0] * h[1][1] - h[0][1] * h[1][0];
    let free = [
        (-g[0] * h[1][1] + g[1] * h[0][1]) / det,
        (-g[1] * h[0][0] + g[0] * h[1][0]) / det,
    ];
    if (lo[0]..=hi[0]).contains(&free[0]) && (lo[1]..=hi[1]).contains(&free[1]) {
        return free;
    }
    let mut best = [lo[0], lo[1]];
    let mut best_cost = f64::INFINITY;
    let mut consider = |x: [f64; 2]| {
        let c = cost(x);
        if c < best_cost {
            best_cost = c;
            best = x;
        }
    };
    for fixed in 0..2 {
        let other = 1 - fixed;
        for value in [lo[fixed], hi[fixed]] {
            // The other variable at its own 1-D optimum, clamped: for a convex 1-D quadratic the
            // clamped optimum covers both its free and its bound cases.
            let x_other = (-(g[other] + h[other][fixed] * value) / h[other][other])
                .clamp(lo[other], hi[other]);
            let mut x = [0.0; 2];
            x[fixed] = value;
            x[other] = x_other;
            consider(x);
        }
    }
    best
}

/// The reference: Eq. 26–27 as a 4-variable QP for clarabel. Forces are scaled to kN so that
/// the problem is well conditioned.
pub fn solve_clarabel(p: &SmheProblem) -> Result<SmheSolution, SmheError> {
    const SCALE: f64 = 1000.0;
    let w = &p.weights;
    // b_i: gradient of output i with respect to z = [F_f/S, F_r/S, v_1, v_2].
    let b = |i: usize| {
        let mut row = [p.a[i][0] * SCALE, p.a[i][1] * SCALE, 0.0, 0.0];
        row[2 + i] = 1.0;
        row
    };
    let mut pm = [[0.0; 4]; 4];
    let mut q = [0.0; 4];
    for i in 0..2 {
        let bi = b(i);
        let d = p.measured[i] - p.c[i];
        for r in 0..4 {
            q[r] -= 2.0 * w.output[i] * d * bi[r];
            for c in 0..4 {
                pm[r][c] += 2.0 * w.output[i] * bi[r] * bi[c];
            }
        }
    }
    for j in 0..2 {
        pm[j][j] += 2.0 * w.force_change[j] * SCALE * SCALE;
        q[j] -= 2.0 * w.force_change[j] * SCALE * p.prior[j];
        pm[2 + j][2 + j] += 2.0 * w.disturbance[j];
    }
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for c in 0..4 {
        for (r, row) in pm.iter().enumerate().take(c + 1) {
            rows.push(r);
            cols.push(c);
            vals.push(row[c]);
        }
    }
    let pcsc = CscMatrix::new_from_triplets(4, 4, rows, cols, vals);

    // Inequalities G z ≤ h: force box, then output box.
    let mut g_rows: Vec<[f64; 4]> = Vec::with_capacity(8);
    let mut h_vec = Vec::with_capacity(8);
    for j in 0..2 {
        let mut e = [0.0; 4];
        e[j] = 1.0;
        g_rows.push(e);
        h_vec.push(p.force_hi[j] / SCALE);
        g_rows.push(e.map(|x| -x));
        h_vec.push(-p.force_lo[j] / SCALE);
    }
    for i in 0..2 {
        let bi = b(i);
        g_rows.push(bi);
        h_vec.push(p.output_hi[i] - p.c[i]);
        g_rows.push(bi.map(|x| -x));
        h_vec.push(p.c[i] - p.output_lo[i]);
    }
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for (r, row) in g_rows.iter().enumerate() {
        for (c, &value) in row.iter().enumerate() {
            if value != 0.0 {
                rows.push(r);
                cols.push(c);
                vals.push(value);
            }
        }
    }
    let acsc = CscMatrix::new_from_triplets(g_rows.len(), 4, rows, cols, vals);
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .build()
        .map_err(|e| SmheError(e.to_string()))?;
    let cones = [NonnegativeConeT(h_vec.len())];
    let mut solver = DefaultSolver::new(&pcsc, &q, &acsc, &h_vec, &cones, settings)
        .map_err(|e| SmheError(e.to_string()))?;
    solver.solve();
    match solver.solution.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => {}
        other => return Err(SmheError(format!("{other:?}"))),
    }
    let z = &solver.solution.x;
    // Interior-point iterates can sit a hair outside the box.
    let forces = [
        (z[0] * SCALE).clamp(p.force_lo[0], p.force_hi[0]),
        (z[1] * SCALE).clamp(p.force_lo[1], p.force_hi[1]),
    ];
    let disturbance = [z[2], z[3]];
    Ok(SmheSolution {
        forces,
        disturbance,
        outputs: [
            p.output(0, forces, disturbance),
            p.output(1, forces, disturbance),
        ],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimator::default_smhe_weights;

    /// A small deterministic generator, so the random problems are reproducible.
    struct Lcg(u64);
    impl Lcg {
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((self.0 >> 11) as f64 / (1u64 << 53) as f64)
        }
    }

    fn random_problem(rng: &mut Lcg) -> SmheProblem {
        let vehicle = VehicleParams::default();
        let dt = 0.01;
        let speed = rng.uniform(5.0, 35.0);
        let yaw_rate = rng.uniform(-0.6, 0.6);
        let input = SmheInput {
            ay: rng.uniform(-12.0, 12.0),
            yaw_rate,
            yaw_rate_prev: yaw_rate + rng.uniform(-0.02, 0.02),
            steer: rng.uniform(-0.1, 0.1),
            dt,
            speed,
        };
        let prior = Axles {
            front: rng.uniform(-8000.0, 8000.0),
            rear: rng.uniform(-6000.0, 6000.0),
        };
        let limit = Axles {
            front: rng.uniform(2000.0, 9000.0),
            rear: rng.uniform(2000.0, 7000.0),
        };
        let mut weights = default_smhe_weights(dt);
        for w in weights
            .output
            .iter_mut()
            .chain(weights.disturbance.iter_mut())
        {
            *w *= rng.uniform(0.1, 10.0);
        }
        SmheProblem::new(
            &vehicle,
            weights,
            &input,
            prior,
            limit,
            rng.uniform(0.3, 1.2),
        )
    }

    #[test]
    fn fast_path_agrees_with_clarabel_on_random_problems() {
        let mut rng = Lcg(7);
        let mut bound_active = 0;
        for n in 0..2000 {
            let p = random_problem(&mut rng);
            let fast = solve_fast(&p).unwrap();
            let reference = solve_clarabel(&p).unwrap();
            let (cf, cr) = (
                p.cost(fast.forces, fast.disturbance),
                p.cost(reference.forces, reference.disturbance),
            );
            for j in 0..2 {
                let scale = p.force_hi[j];
                assert!(
                    (fast.forces[j] - reference.forces[j]).abs() < 1e-4 * scale,
                    "problem {n}: {fast:?} vs {reference:?}"
                );
            }
            assert!(cf <= cr * (1.0 + 1e-6) + 1e-9, "problem {n}: {cf} > {cr}");
            if (0..2).any(|j| fast.forces[j] == p.force_lo[j] || fast.forces[j] == p.force_hi[j]) {
                bound_active += 1;
            }
        }
        // The generator must exercise the constrained cases, or the test proves little.
        assert!(bound_active > 200, "{bound_active}");
    }

    #[test]
    fn recovers_forces_from_consistent_measurements() {
        let vehicle = VehicleParams::default();
        let truth = Axles {
            front: 3000.0,
            rear: 2500.0,
        };
        let steer = 0.03;
        let (ay, yaw_acc) = vehicle.accelerations(truth, steer);
        let dt = 0.01;
        let input = SmheInput {
            ay,
            yaw_rate: 0.2 + yaw_acc * dt,
            yaw_rate_prev: 0.2,
            steer,
            dt,
            speed: 20.0,
        };
        let mut prior = Axles::default();
        let limit = Axles {
            front: 8000.0,
            rear: 8000.0,
        };
        // Repeated steps with the same data converge on the truth.
        for _ in 0..2000 {
            let p = SmheProblem::new(
                &vehicle,
                default_smhe_weights(dt),
                &input,
                prior,
                limit,
                1.0,
            );
            let s = solve_fast(&p).unwrap();
            prior = Axles {
                front: s.forces[0],
                rear: s.forces[1],
            };
        }
        assert!((prior.front - truth.front).abs() < 5.0, "{prior:?}");
        assert!((prior.rear - truth.rear).abs() < 5.0, "{prior:?}");
    }
}
