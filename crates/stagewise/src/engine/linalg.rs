//! Factorizing and inverting `Q_uu` without allocating.
//!
//! The Cholesky factorization is written by hand: it works in place on a preallocated matrix,
//! needs no scratch and reports failure as a value (faer's in-place variant needs a scratch
//! stack and dispatch that cost more than the m³/3 flops of a typical nu <= 50). The symmetric
//! eigendecomposition (for the eigenvalue trace, the shift schemes and the unregularized
//! indefinite case) is faer's, with its scratch allocated once.

use dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Mat, MatMut, MatRef, Par};

/// How `Q̃_uu^{-1}` is applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Inverse {
    /// `L L'` in `chol`
    Cholesky,
    /// `V diag(1/λ) V'` with `V` in `evecs` and the (modified) eigenvalues in `evals`
    Eigen,
}

/// Scratch for one `m×m` factorization.
pub(crate) struct QuuFactor {
    m: usize,
    pub(crate) chol: Mat<f64>,
    pub(crate) evals: Mat<f64>,
    pub(crate) evecs: Mat<f64>,
    tmp: Mat<f64>,
    /// one column of the factor, for the trailing update
    col: Vec<f64>,
    mem: MemBuffer,
    pub(crate) inverse: Inverse,
}

impl QuuFactor {
    pub(crate) fn new(m: usize, max_rhs: usize) -> Self {
        let req = self_adjoint_evd_scratch::<f64>(
            m,
            ComputeEigenvectors::Yes,
            Par::Seq,
            Default::default(),
        );
        Self {
            m,
            chol: Mat::zeros(m, m),
            evals: Mat::zeros(m, 1),
            evecs: Mat::zeros(m, m),
            tmp: Mat::zeros(m, max_rhs.max(1)),
            col: vec![0.0; m],
            mem: MemBuffer::new(req),
            inverse: Inverse::Cholesky,
        }
    }

    /// Cholesky `a = L L'` of the lower triangle of `a` into `chol`. Returns false if `a` is
    /// not (numerically) positive definite. Right-looking, column by column: the trailing
    /// update is an axpy on contiguous columns, which vectorizes (a row-oriented loop over a
    /// column-major matrix does not).
    pub(crate) fn cholesky(&mut self, a: &Mat<f64>) -> bool {
        let m = self.m;
        let (l, lj) = (&mut self.chol, &mut self.col);
        for j in 0..m {
            l.col_as_slice_mut(j)[j..].copy_from_slice(&a.col_as_slice(j)[j..]);
        }
        for j in 0..m {
            let d = l[(j, j)];
            if !(d > 0.0) || !d.is_finite() {
                return false;
            }
            let djj = d.sqrt();
            let inv = 1.0 / djj;
            let cj = l.col_as_slice_mut(j);
            cj[j] = djj;
            for v in &mut cj[j + 1..] {
                *v *= inv;
            }
            lj[j + 1..].copy_from_slice(&cj[j + 1..]);
            for k in (j + 1)..m {
                let lkj = lj[k];
                for (c, v) in l.col_as_slice_mut(k)[k..].iter_mut().zip(&lj[k..]) {
                    *c -= lkj * v;
                }
            }
        }
        self.inverse = Inverse::Cholesky;
        true
    }

    /// Eigenvalues (ascending) of the symmetric `a` into `evals`, and, if `vectors`, the
    /// eigenvectors into `evecs`. Returns the smallest eigenvalue (NaN if the decomposition
    /// failed to converge).
    pub(crate) fn eigen(&mut self, a: MatRef<'_, f64>, vectors: bool) -> f64 {
        if self.m == 1 {
            self.evals[(0, 0)] = a[(0, 0)];
            self.evecs[(0, 0)] = 1.0;
            return a[(0, 0)];
        }
        let stack = MemStack::new(&mut self.mem);
        let s = self.evals.as_mut().col_mut(0).as_diagonal_mut();
        let u = if vectors {
            Some(self.evecs.as_mut())
        } else {
            None
        };
        if self_adjoint_evd(a, s, u, Par::Seq, stack, Default::default()).is_err() {
            return f64::NAN;
        }
        (0..self.m)
            .map(|i| self.evals[(i, 0)])
            .fold(f64::INFINITY, f64::min)
    }

    /// `(min |λ|, max |λ|)` over the eigenvalues in `evals`.
    pub(crate) fn abs_eigenvalue_range(&self) -> (f64, f64) {
        (0..self.m)
            .map(|i| self.evals[(i, 0)].abs())
            .fold((f64::INFINITY, 0.0), |(lo, hi), a| (lo.min(a), hi.max(a)))
    }

    /// Uses the eigendecomposition in `evecs`, `evals` for the inverse.
    pub(crate) fn use_eigen(&mut self) {
        self.inverse = Inverse::Eigen;
    }

    /// `k' Q̃ k` for the factorized `Q̃` (`||L'k||²` or `sum λ̃_i (v_i'k)²`).
    pub(crate) fn quad_form(&self, k: &[f64]) -> f64 {
        let m = self.m;
        match self.inverse {
            Inverse::Cholesky => (0..m)
                .map(|j| {
                    let y: f64 = (j..m).map(|i| self.chol[(i, j)] * k[i]).sum();
                    y * y
                })
                .sum(),
            Inverse::Eigen => (0..m)
                .map(|j| {
                    let y: f64 = (0..m).map(|i| self.evecs[(i, j)] * k[i]).sum();
                    self.evals[(j, 0)] * y * y
                })
                .sum(),
        }
    }

    /// `out = -Q̃^{-1} rhs` for `rhs` m×r.
    pub(crate) fn solve_neg(&mut self, rhs: MatRef<'_, f64>, mut out: MatMut<'_, f64>) {
        let (m, r) = (self.m, rhs.ncols());
        match self.inverse {
            Inverse::Cholesky if m <= 8 => {
                // forward and back substitution by hand: below 8x8 faer's dispatch dominates
                let l = &self.chol;
                for c in 0..r {
                    for i in 0..m {
                        let mut s = rhs[(i, c)];
                        for k in 0..i {
                            s -= l[(i, k)] * out[(k, c)];
                        }
                        out[(i, c)] = s / l[(i, i)];
                    }
                    for i in (0..m).rev() {
                        let mut s = out[(i, c)];
                        for k in (i + 1)..m {
                            s -= l[(k, i)] * out[(k, c)];
                        }
                        out[(i, c)] = s / l[(i, i)];
                    }
                    for i in 0..m {
                        out[(i, c)] = -out[(i, c)];
                    }
                }
            }
            Inverse::Cholesky => {
                out.copy_from(rhs);
                let l = self.chol.as_ref();
                solve_lower_triangular_in_place(l, out.rb_mut(), Par::Seq);
                solve_upper_triangular_in_place(l.transpose(), out.rb_mut(), Par::Seq);
                for c in 0..r {
                    for i in 0..m {
                        out[(i, c)] = -out[(i, c)];
                    }
                }
            }
            Inverse::Eigen => {
                let mut tmp = self.tmp.as_mut().submatrix_mut(0, 0, m, r);
                faer::linalg::matmul::matmul(
                    tmp.rb_mut(),
                    faer::Accum::Replace,
                    self.evecs.transpose(),
                    rhs,
                    1.0,
                    Par::Seq,
                );
                for c in 0..r {
                    for i in 0..m {
                        tmp[(i, c)] /= -self.evals[(i, 0)];
                    }
                }
                faer::linalg::matmul::matmul(
                    out.rb_mut(),
                    faer::Accum::Replace,
                    self.evecs.as_ref(),
                    tmp.rb(),
                    1.0,
                    Par::Seq,
                );
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference: the inverse of [[4, 1], [1, 3]] is [[3, -1], [-1, 4]] / 11 (by hand), and
    // [[1, 2], [2, 1]] has eigenvalues -1 and 3.
    #[test]
    fn cholesky_and_eigen_solves_match_hand_inverse() {
        let a = faer::mat![[4.0, 1.0], [1.0, 3.0]];
        let rhs = faer::mat![[1.0], [2.0]];
        let expect = [-(3.0 - 2.0) / 11.0, -(-1.0 + 8.0) / 11.0];
        let mut f = QuuFactor::new(2, 1);
        assert!(f.cholesky(&a));
        let mut out = Mat::zeros(2, 1);
        f.solve_neg(rhs.as_ref(), out.as_mut());
        assert!((out[(0, 0)] - expect[0]).abs() < 1e-15 && (out[(1, 0)] - expect[1]).abs() < 1e-15);
        let lmin = f.eigen(a.as_ref(), true);
        assert!((lmin - (3.5 - 1.25f64.sqrt())).abs() < 1e-14);
        f.use_eigen();
        f.solve_neg(rhs.as_ref(), out.as_mut());
        assert!((out[(0, 0)] - expect[0]).abs() < 1e-14 && (out[(1, 0)] - expect[1]).abs() < 1e-14);
        let b = faer::mat![[1.0, 2.0], [2.0, 1.0]];
        assert!(!f.cholesky(&b));
        assert!((f.eigen(b.as_ref(), false) + 1.0).abs() < 1e-14);
    }
}
