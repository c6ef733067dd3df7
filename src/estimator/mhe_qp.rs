//! The QP subproblem of the traditional MHE's SQP iteration, `min ½zᵀPz + qᵀz` subject to
//! `A z ≤ b`, kept in one clarabel solver for the life of the estimator.
//!
//! Every step solves QPs of the same shape (horizon `n`, the same constraint rows), so the
//! sparsity patterns of `P` and `A` stay put: the solver is built once from the dense matrices
//! (`CscMatrix::from`, `P` by its upper triangle), with presolve off, and each QP only
//! overwrites the values in those patterns (`update_P/q/A/b`). That skips the symbolic set-up
//! that dominates a fresh solve of a problem this small. A QP with a nonzero where the pattern
//! has none (an entry that happened to be exactly zero when the solver was built) builds it
//! anew.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus,
};
use nalgebra::{DMatrix, DVector};

/// The solver, and the patterns it was built with holding the current QP's values.
struct Built {
    solver: DefaultSolver<f64>,
    p: CscMatrix<f64>,
    a: CscMatrix<f64>,
}

#[derive(Default)]
pub struct QpWorkspace {
    built: Option<Built>,
}

impl QpWorkspace {
    /// Constraint rows per sample of the window: `μ_k`, `a_y,k` and `ω_k`, each bounded above
    /// and below.
    pub const ROWS_PER_SAMPLE: usize = 6;

    /// Minimises `½zᵀPz + qᵀz` subject to `A z ≤ b` (only `P`'s upper triangle is read);
    /// returns `z`, or None if clarabel does not report a solution.
    pub fn solve(
        &mut self,
        p: &DMatrix<f64>,
        q: &DVector<f64>,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
    ) -> Option<&[f64]> {
        let updated = match self.built.as_mut() {
            Some(built) => {
                refill(&mut built.p, p, Triangle::Upper)
                    && refill(&mut built.a, a, Triangle::Whole)
                    && (built.solver.update_P(&built.p))
                        .and_then(|_| built.solver.update_A(&built.a))
                        .and_then(|_| built.solver.update_q(q.data.as_vec()))
                        .and_then(|_| built.solver.update_b(b.data.as_vec()))
                        .is_ok()
            }
            None => false,
        };
        if !updated {
            let p = CscMatrix::from(p.row_iter()).to_triu();
            let a = CscMatrix::from(a.row_iter());
            let settings = DefaultSettingsBuilder::default()
                .verbose(false)
                .presolve_enable(false)
                .input_sparse_dropzeros(false)
                .build()
                .ok()?;
            let cones = [NonnegativeConeT(b.len())];
            let solver =
                DefaultSolver::new(&p, q.as_slice(), &a, b.as_slice(), &cones, settings).ok()?;
            self.built = Some(Built { solver, p, a });
        }
        let solver = &mut self.built.as_mut()?.solver;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => Some(&solver.solution.x),
            _ => None,
        }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Triangle {
    Upper,
    Whole,
}

/// Writes `dense`'s values (of its upper triangle, or all of it) into `csc`'s pattern; false if
/// the shapes differ or `dense` has a nonzero outside the pattern.
fn refill(csc: &mut CscMatrix<f64>, dense: &DMatrix<f64>, part: Triangle) -> bool {
    if (csc.m, csc.n) != dense.shape() {
        return false;
    }
    let mut written = 0;
    for c in 0..csc.n {
        for i in csc.colptr[c]..csc.colptr[c + 1] {
            csc.nzval[i] = dense[(csc.rowval[i], c)];
            written += usize::from(csc.nzval[i] != 0.0);
        }
    }
    let rows = |c: usize| match part {
        Triangle::Upper => c + 1,
        Triangle::Whole => dense.nrows(),
    };
    let nonzero: usize = (0..dense.ncols())
        .map(|c| (0..rows(c)).filter(|&r| dense[(r, c)] != 0.0).count())
        .sum();
    written == nonzero
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `min (z_0 − 1)² + (z_1 − 2)²` with `z_0 + z_1 ≤ 2`: the optimum is (0.5, 1.5). Then the
    /// same with a new nonzero in `A`, which the first pattern does not have.
    #[test]
    fn solves_and_rebuilds_when_the_pattern_grows() {
        let mut qp = QpWorkspace::default();
        let p = DMatrix::from_row_slice(2, 2, &[2.0, 0.0, 0.0, 2.0]);
        let q = DVector::from_row_slice(&[-2.0, -4.0]);
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 0.0]);
        let b = DVector::from_row_slice(&[2.0, 10.0]);
        let z = qp.solve(&p, &q, &a, &b).unwrap();
        assert!(
            (z[0] - 0.5).abs() < 1e-6 && (z[1] - 1.5).abs() < 1e-6,
            "{z:?}"
        );
        // A second row z_1 ≤ 0.5 appears where the pattern had none.
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let b = DVector::from_row_slice(&[2.0, 0.5]);
        let z = qp.solve(&p, &q, &a, &b).unwrap();
        assert!(
            (z[0] - 1.0).abs() < 1e-6 && (z[1] - 0.5).abs() < 1e-6,
            "{z:?}"
        );
    }

    #[test]
    fn refill_keeps_the_pattern_and_reports_new_nonzeros() {
        let dense = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 0.0, 3.0]);
        let mut csc = CscMatrix::from(dense.row_iter());
        let zeroed = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 4.0]);
        assert!(refill(&mut csc, &zeroed, Triangle::Whole));
        assert_eq!(csc.nzval, vec![1.0, 0.0, 4.0]);
        let grown = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 5.0, 3.0]);
        assert!(!refill(&mut csc, &grown, Triangle::Whole));
        // The lower triangle does not count for P.
        let mut upper = CscMatrix::from(dense.row_iter()).to_triu();
        assert!(refill(&mut upper, &grown, Triangle::Upper));
    }
}
