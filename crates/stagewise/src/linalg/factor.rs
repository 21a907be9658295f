//! Small dense kernels of the sweep: products of tiny blocks, dot products, and factorizing
//! and inverting `Q_uu` without allocating.
//!
//! The Cholesky factorization is written by hand: it works in place on a preallocated matrix,
//! needs no scratch and reports failure as a value (faer's in-place variant needs a scratch
//! stack and dispatch that cost more than the m³/3 flops of a typical nu <= 50). The symmetric
//! eigendecomposition (for the eigenvalue trace, the shift schemes and the unregularized
//! indefinite case) is faer's, with its scratch allocated once.

use crate::linalg::{col_slice, col_slice_mut, zeros};
use dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self_adjoint_evd, self_adjoint_evd_scratch, ComputeEigenvectors};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// `a · b` with eight partial sums, which the compiler keeps in one SIMD register: a single
/// running sum is a chain of dependent additions (m = 50: `quad_form` 1.5 us against 0.3 us).
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    const L: usize = 8;
    let (ca, cb) = (a.chunks_exact(L), b.chunks_exact(L));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    let mut acc = [0.0; L];
    for (x, y) in ca.zip(cb) {
        for l in 0..L {
            acc[l] += x[l] * y[l];
        }
    }
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7])) + tail
}

/// Multiply-adds up to which a product is done by plain loops rather than faer's kernels.
pub(crate) const SMALL: usize = 512;

/// `dst (+)= alpha a b`. Products of at most `SMALL` multiply-adds are done by plain loops:
/// faer's dispatch costs about 50 ns a call, more than the arithmetic of the 4x4 and smaller
/// blocks of small systems (nx <= 8); larger products go to faer's kernels. The loops run
/// along contiguous columns: `a` column-major adds columns of `a` (`dst_j += a b_j`), `a` a
/// transposed column-major matrix takes dot products of its columns (`f' w`).
///
/// The loops over contiguous columns take their lengths as constants up to 8 (the compiler
/// then unrolls them; the operations and their order are those of the runtime-length loop,
/// so the results are the same to the bit) and the large product is a call of its own: a
/// call on the interior point's 3x3 and 2x3 blocks took about 860 instructions with the
/// kernel's call inlined and runtime lengths (callgrind, `unicycle-obstacles`).
pub(crate) fn mm(
    mut dst: MatMut<'_, f64>,
    accum: Accum,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    alpha: f64,
) {
    let (m, k, n) = (a.nrows(), a.ncols(), b.ncols());
    if m * k * n > SMALL {
        return large_mm(dst, accum, a, b, alpha);
    }
    let replace = accum == Accum::Replace;
    // (the column slices below cannot fail: each view's unit row stride is checked first)
    if a.row_stride() == 1 && dst.row_stride() == 1 && b.row_stride() == 1 {
        macro_rules! cols {
            ($m:expr) => {
                for j in 0..n {
                    let dj = &mut col_slice_mut(&mut dst, j)[..$m];
                    if replace {
                        dj.fill(0.0);
                    }
                    let bj = col_slice(b, j);
                    for (p, bpj) in bj.iter().enumerate() {
                        let ap = &col_slice(a, p)[..$m];
                        let w = alpha * bpj;
                        for (d, x) in dj.iter_mut().zip(ap) {
                            *d += w * x;
                        }
                    }
                }
            };
        }
        match m {
            1 => cols!(1),
            2 => cols!(2),
            3 => cols!(3),
            4 => cols!(4),
            5 => cols!(5),
            6 => cols!(6),
            7 => cols!(7),
            8 => cols!(8),
            _ => cols!(m),
        }
        return;
    }
    if replace {
        dst.fill(0.0);
    }
    if a.row_stride() == 1 && dst.row_stride() == 1 {
        for j in 0..n {
            let dj = col_slice_mut(&mut dst, j);
            for p in 0..k {
                let ap = col_slice(a, p);
                let w = alpha * b[(p, j)];
                for (d, x) in dj.iter_mut().zip(ap) {
                    *d += w * x;
                }
            }
        }
    } else if a.col_stride() == 1 && b.row_stride() == 1 && dst.row_stride() == 1 {
        // a = g' with g column-major: dst_ij += alpha g_i . b_j
        let g = a.transpose();
        for j in 0..n {
            let bj = col_slice(b, j);
            let dj = col_slice_mut(&mut dst, j);
            for (i, d) in dj.iter_mut().enumerate() {
                *d += alpha * dot(col_slice(g, i), bj);
            }
        }
    } else if a.col_stride() == 1 && b.row_stride() == 1 {
        let g = a.transpose();
        for j in 0..n {
            let bj = col_slice(b, j);
            for i in 0..m {
                let gi = col_slice(g, i);
                dst[(i, j)] += alpha * dot(gi, bj);
            }
        }
    } else {
        // strided operands: entry by entry
        for j in 0..n {
            for i in 0..m {
                let s: f64 = (0..k).map(|p| a[(i, p)] * b[(p, j)]).sum();
                dst[(i, j)] += alpha * s;
            }
        }
    }
}

/// [`mm`] above [`SMALL`]: faer's kernels.
#[inline(never)]
fn large_mm(
    dst: MatMut<'_, f64>,
    accum: Accum,
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    alpha: f64,
) {
    matmul(dst, accum, a, b, alpha, Par::Seq);
}

/// Columns per block of the blocked Cholesky factorization.
pub(crate) const CHOL_BLOCK: usize = 16;

/// Unblocked right-looking Cholesky of the diagonal block `k0..k1` of `l` (whose trailing
/// part is already updated by the earlier blocks), in place; `lj` is scratch of length
/// `l.nrows()`. False at a pivot that is not positive (or not finite).
fn factor_diagonal_block(l: &mut Mat<f64>, lj: &mut [f64], k0: usize, k1: usize) -> bool {
    for j in k0..k1 {
        let d = l[(j, j)];
        if !(d > 0.0) || !d.is_finite() {
            return false;
        }
        let djj = d.sqrt();
        let inv = 1.0 / djj;
        let cj = &mut l.col_as_slice_mut(j)[j..k1];
        cj[0] = djj;
        for v in &mut cj[1..] {
            *v *= inv;
        }
        lj[j + 1..k1].copy_from_slice(&cj[1..]);
        for k in (j + 1)..k1 {
            let lkj = lj[k];
            for (c, v) in l.col_as_slice_mut(k)[k..k1].iter_mut().zip(&lj[k..k1]) {
                *c -= lkj * v;
            }
        }
    }
    true
}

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
    /// `max_rhs x m`: the transposed right-hand side of the triangular solves
    tmp_t: Mat<f64>,
    /// m: one column of the factor (the factorization's scratch), or the vector being solved
    /// for a single right-hand side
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
            chol: zeros(m, m),
            evals: zeros(m, 1),
            evecs: zeros(m, m),
            tmp: zeros(m, max_rhs.max(1)),
            tmp_t: zeros(max_rhs.max(1), m),
            col: vec![0.0; m],
            mem: MemBuffer::new(req),
            inverse: Inverse::Cholesky,
        }
    }

    /// Cholesky `a = L L'` of the lower triangle of `a` into `chol` (zero above the diagonal
    /// after a successful factorization). Returns false if `a` is not (numerically) positive
    /// definite. Blocked right-looking in blocks of [`CHOL_BLOCK`] columns: each diagonal
    /// block is factored column by column (an axpy on contiguous columns), the panel below it
    /// by one triangular solve and the trailing matrix updated by one product. Unblocked, the
    /// m²/2 short axpys cost more than their arithmetic (m = 50: 8.8 us against 5.1 us in the sweep).
    pub(crate) fn cholesky(&mut self, a: &Mat<f64>) -> bool {
        let m = self.m;
        let (l, lj) = (&mut self.chol, &mut self.col);
        for j in 0..m {
            l.col_as_slice_mut(j)[j..].copy_from_slice(&a.col_as_slice(j)[j..]);
        }
        let mut k0 = 0;
        while k0 < m {
            let k1 = (k0 + CHOL_BLOCK).min(m);
            if !factor_diagonal_block(l, lj, k0, k1) {
                return false;
            }
            if k1 < m {
                let (top, bottom) = l.as_mut().split_at_row_mut(k1);
                let l11 = top.rb().submatrix(k0, k0, k1 - k0, k1 - k0);
                let (left, a22) = bottom.split_at_col_mut(k1);
                let mut l21 = left.submatrix_mut(0, k0, m - k1, k1 - k0);
                // L21 L11' = A21, solved as L11 L21' = A21'
                solve_lower_triangular_in_place(l11, l21.rb_mut().transpose_mut(), Par::Seq);
                // A22 -= L21 L21' (the full square; the strict upper triangle is zeroed below)
                faer::linalg::matmul::matmul(
                    a22,
                    faer::Accum::Add,
                    l21.rb(),
                    l21.rb().transpose(),
                    -1.0,
                    Par::Seq,
                );
            }
            k0 = k1;
        }
        if m > CHOL_BLOCK {
            // the trailing products wrote into the strict upper triangle: zero it, so that
            // `chol` is exactly L for every reader (m²/2 stores, a few % of the factorization)
            for j in 1..m {
                l.col_as_slice_mut(j)[..j].fill(0.0);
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
                    let y = dot(&self.chol.col_as_slice(j)[j..], &k[j..]);
                    y * y
                })
                .sum(),
            Inverse::Eigen => (0..m)
                .map(|j| {
                    let y = dot(self.evecs.col_as_slice(j), k);
                    self.evals[(j, 0)] * y * y
                })
                .sum(),
        }
    }

    /// `out = -Q̃^{-1} rhs` for `rhs` m×r.
    pub(crate) fn solve_neg(&mut self, rhs: MatRef<'_, f64>, mut out: MatMut<'_, f64>) {
        let (m, r) = (self.m, rhs.ncols());
        match self.inverse {
            Inverse::Cholesky if m <= 8 || r == 1 => {
                // by substitution along contiguous columns of L, one right-hand side at a time:
                // below 8x8 faer's dispatch dominates, and for a single right-hand side (k)
                // faer would solve a strided vector
                let (l, y) = (&self.chol, &mut self.col);
                for c in 0..r {
                    if rhs.row_stride() == 1 {
                        y.copy_from_slice(col_slice(rhs, c));
                    } else {
                        for (i, v) in y.iter_mut().enumerate() {
                            *v = rhs[(i, c)];
                        }
                    }
                    for j in 0..m {
                        let lj = l.col_as_slice(j);
                        y[j] /= lj[j];
                        let yj = y[j];
                        for (v, a) in y[j + 1..].iter_mut().zip(&lj[j + 1..]) {
                            *v -= yj * a;
                        }
                    }
                    for j in (0..m).rev() {
                        let lj = l.col_as_slice(j);
                        y[j] = (y[j] - dot(&lj[j + 1..], &y[j + 1..])) / lj[j];
                    }
                    if out.row_stride() == 1 {
                        for (o, v) in col_slice_mut(&mut out, c).iter_mut().zip(y.iter()) {
                            *o = -v;
                        }
                    } else {
                        for (i, v) in y.iter().enumerate() {
                            out[(i, c)] = -v;
                        }
                    }
                }
            }
            Inverse::Cholesky => {
                // L L' X = rhs on a transposed copy (X' stored column-major, r x m): faer's
                // triangular solves run 9-20% faster on that layout at m = 9..50, r = 2m
                // (measured with the copies included); out = -X
                let mut xt = self.tmp_t.as_mut().submatrix_mut(0, 0, r, m);
                xt.rb_mut().transpose_mut().copy_from(rhs);
                let l = self.chol.as_ref();
                solve_lower_triangular_in_place(l, xt.rb_mut().transpose_mut(), Par::Seq);
                solve_upper_triangular_in_place(
                    l.transpose(),
                    xt.rb_mut().transpose_mut(),
                    Par::Seq,
                );
                faer::zip!(out.rb_mut(), xt.rb().transpose())
                    .for_each(|faer::unzip!(o, x)| *o = -*x);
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
    use faer::linalg::solvers::Solve;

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

    /// A test matrix from a hash, every entry nonzero.
    fn hashed(r: usize, c: usize, seed: f64) -> Mat<f64> {
        Mat::from_fn(r, c, |i, j| {
            ((i * 7 + j * 13) as f64 * 0.37 + seed).sin() + 1.5
        })
    }

    // Reference: faer's product. Every branch of `mm`'s small path (a column-major, a the
    // transpose of a column-major matrix, strided operands), both accumulation modes, a
    // non-unit alpha, and one product above the small-path limit.
    #[test]
    fn small_products_match_faer() {
        let shapes = [
            (4, 4, 1),
            (1, 4, 4),
            (4, 1, 1),
            (12, 4, 1),
            (4, 12, 1),
            (8, 8, 8),
            (3, 5, 2),
            (9, 8, 8), // 576 multiply-adds: faer's product
        ];
        for (m, k, n) in shapes {
            let a = hashed(m, k, 0.1);
            let at = hashed(k, m, 0.2); // used as at'
            let b = hashed(k, n, 0.3);
            let bt = hashed(n, k, 0.4); // used as bt' (row stride != 1)
            let c0 = hashed(m, n, 0.5);
            let cases: [(MatRef<'_, f64>, MatRef<'_, f64>); 4] = [
                (a.as_ref(), b.as_ref()),
                (at.transpose(), b.as_ref()),
                (a.as_ref(), bt.transpose()),
                (at.transpose(), bt.transpose()),
            ];
            for (lhs, rhs) in cases {
                for accum in [Accum::Replace, Accum::Add] {
                    let mut expect = c0.clone();
                    matmul(expect.as_mut(), accum, lhs, rhs, -0.7, Par::Seq);
                    let mut got = c0.clone();
                    mm(got.as_mut(), accum, lhs, rhs, -0.7);
                    let err = (&got - &expect).norm_max();
                    assert!(err < 1e-13, "{m}x{k}x{n} {accum:?}: {err:e}");
                }
            }
        }
    }

    /// A well-conditioned SPD test matrix `B B' / m + I` from a hash.
    fn spd(m: usize, seed: u64) -> Mat<f64> {
        let b = Mat::from_fn(m, m, |i, j| {
            (((i * 31 + j * 17) as u64 ^ seed) as f64 * 0.618).sin()
        });
        let mut a = &b * b.transpose() * (1.0 / m as f64);
        for i in 0..m {
            a[(i, i)] += 1.0;
        }
        a
    }

    // Reference: faer's own Cholesky (an independent implementation) and faer's LLT solve, at
    // sizes around the block size (1 block, exact multiples, a remainder of one column).
    #[test]
    fn blocked_cholesky_and_solve_match_faer() {
        let nb = CHOL_BLOCK;
        for m in [
            1,
            2,
            7,
            8,
            9,
            nb - 1,
            nb,
            nb + 1,
            2 * nb,
            2 * nb + 1,
            50,
            3 * nb + 2,
            70,
        ] {
            let a = spd(m, m as u64);
            let mut f = QuuFactor::new(m, 2 * m + 1);
            assert!(f.cholesky(&a), "m = {m}");
            let llt = a.llt(faer::Side::Lower).unwrap();
            let lref = llt.L();
            let mut err = 0.0f64;
            for j in 0..m {
                for i in j..m {
                    err = err.max((f.chol[(i, j)] - lref[(i, j)]).abs());
                }
            }
            assert!(err < 1e-13, "m = {m}: |L - L_faer| = {err:e}");
            assert!(
                (1..m).all(|j| (0..j).all(|i| f.chol[(i, j)] == 0.0)),
                "m = {m}: upper"
            );
            let rhs = Mat::from_fn(m, 2 * m + 1, |i, j| ((i * 3 + j * 7) as f64).cos());
            let mut out = Mat::zeros(m, 2 * m + 1);
            f.solve_neg(rhs.as_ref(), out.as_mut());
            let expect = -llt.solve(&rhs);
            let e = (&out - &expect).norm_max() / expect.norm_max();
            assert!(e < 1e-13, "m = {m}: solve error {e:e}");
            // one right-hand side (its own substitution), and another width
            for cols in [1, m + 2] {
                let rhs = rhs.subcols(0, cols);
                let mut out = Mat::zeros(m, cols);
                f.solve_neg(rhs, out.as_mut());
                let expect = -llt.solve(rhs);
                let e = (&out - &expect).norm_max() / expect.norm_max();
                assert!(e < 1e-13, "m = {m}, {cols} columns: solve error {e:e}");
            }
        }
    }

    // Not positive definite in the last block (a negative eigenvalue there only), and a NaN
    // below the diagonal of the last row: both reported as false.
    #[test]
    fn blocked_cholesky_rejects_indefinite_and_non_finite() {
        for m in [5, CHOL_BLOCK + 3, 50] {
            let mut a = spd(m, 7);
            a[(m - 1, m - 1)] -= 10.0 * m as f64;
            let mut f = QuuFactor::new(m, 1);
            assert!(!f.cholesky(&a), "indefinite, m = {m}");
            let mut a = spd(m, 7);
            a[(m - 1, 0)] = f64::NAN;
            assert!(!f.cholesky(&a), "NaN, m = {m}");
            assert!(f.cholesky(&spd(m, 7)), "m = {m}");
        }
    }
}
