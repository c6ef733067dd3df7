//! The QP subproblem of the traditional MHE's SQP iteration, kept in one clarabel solver for
//! the life of the estimator.
//!
//! Every step solves QPs of the same shape (horizon `n`, the same constraint rows), so the
//! sparsity patterns of `P` and `A` are fixed: the solver is built once, with presolve off,
//! and each QP only overwrites the values (`update_P/q/A/b`). That skips the symbolic set-up
//! that dominates a fresh solve of a problem this small.
//!
//! Variables `z = [μ_0, v_0 … v_{n-2}]` (so `μ_k = Σ_{c≤k} z_c`). Rows, for each sample `k`:
//! `μ_k ≤ max`, `−μ_k ≤ −min`, `a_y,k ≤ lim`, `−a_y,k ≤ lim`, `ω_k ≤ lim_k`, `−ω_k ≤ lim_k`,
//! all linearised at the current iterate. The window's first yaw rate is the measurement
//! itself, so its two rows are empty and always satisfied.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};

/// The linearised constraints of one QP.
pub struct QpRows<'a> {
    /// `∂a_y,k/∂μ_k`.
    pub day: &'a [f64],
    /// `∂ω_{k+1}/∂μ_k` (yaw acceleration sensitivity times `dt_k`).
    pub dyaw_step: &'a [f64],
    /// Right-hand sides, 6 per sample, in row order.
    pub rhs: &'a [f64],
}

const ROWS_PER_SAMPLE: usize = 6;

pub struct QpWorkspace {
    n: usize,
    solver: Option<DefaultSolver<f64>>,
    p_values: Vec<f64>,
    a_values: Vec<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
}

impl QpWorkspace {
    pub fn new(n: usize) -> Self {
        QpWorkspace {
            n,
            solver: None,
            p_values: Vec::with_capacity(n * (n + 1) / 2),
            a_values: Vec::new(),
            q: vec![0.0; n],
            b: vec![0.0; ROWS_PER_SAMPLE * n],
        }
    }

    /// P's values (upper triangle of `2H`, column by column) in pattern order.
    fn fill_p(&mut self, h: &[f64]) {
        let n = self.n;
        self.p_values.clear();
        for c in 0..n {
            for r in 0..=c {
                self.p_values.push(2.0 * h[r * n + c]);
            }
        }
    }

    /// A's values in pattern order: column `c`, then samples `k ≥ c` with their rows.
    fn fill_a(&mut self, rows: &QpRows) -> (Vec<usize>, Vec<usize>) {
        let n = self.n;
        self.a_values.clear();
        let (mut colptr, mut rowval) = (vec![0], Vec::new());
        for c in 0..n {
            let mut cumulative = 0.0;
            for k in c..n {
                let base = ROWS_PER_SAMPLE * k;
                let mut push = |row: usize, value: f64| {
                    rowval.push(base + row);
                    self.a_values.push(value);
                };
                push(0, 1.0);
                push(1, -1.0);
                push(2, rows.day[k]);
                push(3, -rows.day[k]);
                if k > c {
                    cumulative += rows.dyaw_step[k - 1];
                    push(4, cumulative);
                    push(5, -cumulative);
                }
            }
            colptr.push(rowval.len());
        }
        (colptr, rowval)
    }

    /// Minimises `½ zᵀ(2H)z + (2g)ᵀz` under the rows; returns `z`, or None if clarabel does
    /// not report a solution.
    pub fn solve(&mut self, h: &[f64], g: &[f64], rows: &QpRows) -> Option<&[f64]> {
        let n = self.n;
        self.fill_p(h);
        let (colptr, rowval) = self.fill_a(rows);
        for (q, g) in self.q.iter_mut().zip(g) {
            *q = 2.0 * g;
        }
        self.b.copy_from_slice(rows.rhs);
        let updated = match self.solver.as_mut() {
            Some(s) => s
                .update_P(&self.p_values)
                .and_then(|_| s.update_A(&self.a_values))
                .and_then(|_| s.update_q(&self.q))
                .and_then(|_| s.update_b(&self.b))
                .is_ok(),
            None => false,
        };
        if !updated {
            let mut p_colptr = vec![0];
            let mut p_rowval = Vec::new();
            for c in 0..n {
                p_rowval.extend(0..=c);
                p_colptr.push(p_rowval.len());
            }
            let pm = CscMatrix::new(n, n, p_colptr, p_rowval, self.p_values.clone());
            let am = CscMatrix::new(self.b.len(), n, colptr, rowval, self.a_values.clone());
            let settings = DefaultSettingsBuilder::default()
                .verbose(false)
                .presolve_enable(false)
                .input_sparse_dropzeros(false)
                .build()
                .ok()?;
            let cones = [NonnegativeConeT(self.b.len())];
            self.solver =
                Some(DefaultSolver::new(&pm, &self.q, &am, &self.b, &cones, settings).ok()?);
        }
        let solver = self.solver.as_mut()?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Some(&solver.solution.x),
            _ => None,
        }
    }
}
