//! The form a stage's feedback gain `K_t` is held in: the matrix (written by the fixed-size
//! and classical stages), or the square-root stage's factor columns `[L_uu; L_xu]`, from which
//! `K_t = -L_uu^{-T} L_xu'` is applied without being formed (HPIPM's forward solve):
//!
//! ```text
//! K δx = -L_uu^{-T} (L_xu' δx)     (m·n + m²/2 multiply-adds a stage and application)
//! ```
//!
//! The square-root stage's gain `K' = -L_xu L_uu^{-1}` costs `m²n/2` multiply-adds and its
//! transpose (8% of the 50x25 and 100x50 stages by `perf`); a solve applies it a few times an
//! iteration (the line search's trials), so the iteration forms it never, and a gain is formed
//! only where it is read as a matrix: the result, model predictive control's last-gain tail
//! and policy rollout, the accessors ([`Gains::get`]). A formed gain has the bits the
//! square-root stage gave it before (the same operations in the same order), and forming it
//! does not change the form the forward pass applies: a step has the same bits whether or not
//! a gain was read first.

use crate::engine::{col, col_mut};
use crate::linalg::blocks::{ColsMut, MatStack};
use crate::linalg::factor::{dot, mm};
use crate::linalg::kernels::{self, Isa, Kernels, WithKernels};
use faer::{Accum, MatRef};

/// Which form of `K_t` is held, and so applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GainForm {
    /// the matrix `K_t` (nu×nx)
    Matrix,
    /// the factor columns `[L_uu; L_xu]` ((nx+nu)×nu) only
    Factor,
    /// the factor columns, applied, and the matrix formed from them, read
    Formed,
}

/// The gains `K_t` of a sweep, each as a matrix or as its factor columns (module docs).
pub(in crate::engine) struct Gains {
    nx: usize,
    nu: usize,
    matrices: MatStack,
    /// per stage `(nx+nu)*nu`: `[L_uu; L_xu]` column-major, `L_uu` lower (empty without
    /// square-root stages)
    factors: Vec<f64>,
    form: Vec<GainForm>,
    /// nu scratch: `L_xu' δx`, then `L_uu^{-T}` of it
    tmp: Vec<f64>,
    /// the instance the factor's application runs in
    isa: Isa,
}

impl Gains {
    /// Zero matrices for `horizon` stages; room for the factor columns if `square_root`.
    pub(in crate::engine) fn new(horizon: usize, nx: usize, nu: usize, square_root: bool) -> Self {
        let per = if square_root { (nx + nu) * nu } else { 0 };
        Self {
            nx,
            nu,
            matrices: MatStack::zeros(horizon, nu, nx),
            factors: vec![0.0; horizon * per],
            form: vec![GainForm::Matrix; horizon],
            tmp: vec![0.0; nu],
            isa: kernels::isa(),
        }
    }

    /// Bytes [`new`](Self::new) allocates with the factor columns.
    pub(in crate::engine) fn allocated_bytes(horizon: usize, nx: usize, nu: usize) -> u128 {
        let (t, n, m) = (horizon as u128, nx as u128, nu as u128);
        MatStack::allocated_bytes(horizon, nu, nx).saturating_add(
            t.saturating_mul(n.saturating_add(m).saturating_mul(m))
                .saturating_mul(8),
        )
    }

    /// The slot of stage `t`'s factor columns (`(nx+nu)*nu`), for the square-root stage to
    /// write; [`set_factor`](Self::set_factor) makes them the stage's gain.
    pub(in crate::engine) fn factor_slot(&mut self, t: usize) -> &mut [f64] {
        let r = self.slot(t);
        &mut self.factors[r]
    }

    /// Entries of one stage's factor columns, `(nx+nu)*nu`.
    fn per_stage(&self) -> usize {
        (self.nx + self.nu) * self.nu
    }

    /// Where stage `t`'s factor columns are in `factors`.
    fn slot(&self, t: usize) -> std::ops::Range<usize> {
        let per = self.per_stage();
        t * per..(t + 1) * per
    }

    /// Stage `t`'s factor columns.
    fn factor(&self, t: usize) -> &[f64] {
        &self.factors[self.slot(t)]
    }

    /// Stage `t`'s gain is the factor columns of its slot.
    pub(in crate::engine) fn set_factor(&mut self, t: usize) {
        self.form[t] = GainForm::Factor;
    }

    /// Matrix `t` to be written (it becomes the stage's gain).
    pub(in crate::engine) fn matrix_mut(&mut self, t: usize) -> faer::MatMut<'_, f64> {
        self.form[t] = GainForm::Matrix;
        self.matrices.get_mut(t)
    }

    /// Matrix `t` to be written, as its storage (it becomes the stage's gain).
    pub(in crate::engine) fn cols_mut(&mut self, t: usize) -> ColsMut<'_> {
        self.form[t] = GainForm::Matrix;
        self.matrices.cols_mut(t)
    }

    /// `du += K_t dx` in the form held: the matrix product, or `-L_uu^{-T} (L_xu' dx)`.
    pub(in crate::engine) fn apply(&mut self, t: usize, dx: &[f64], du: &mut [f64]) {
        if self.form[t] == GainForm::Matrix {
            mm(col_mut(du), Accum::Add, self.matrices.get(t), col(dx), 1.0);
            return;
        }
        let r = self.slot(t);
        let work = ApplyFactor {
            f: &self.factors[r],
            n: self.nx,
            dx,
            z: &mut self.tmp,
            du,
        };
        kernels::dispatch(self.isa, work);
    }

    /// Matrix `t` formed from the factor columns if it is not yet (the form applied stays
    /// the factor's).
    pub(in crate::engine) fn form(&mut self, t: usize) {
        if self.form[t] == GainForm::Factor {
            let r = self.slot(t);
            matrix_from_factor(
                &self.factors[r],
                (self.nx, self.nu),
                self.matrices.cols_mut(t),
            );
            self.form[t] = GainForm::Formed;
        }
    }

    /// Matrix `t` (formed if needed).
    pub(in crate::engine) fn get(&mut self, t: usize) -> MatRef<'_, f64> {
        self.form(t);
        self.matrices.get(t)
    }

    /// Column `j` of matrix `t` (formed if needed).
    pub(in crate::engine) fn col(&mut self, t: usize, j: usize) -> &[f64] {
        self.form(t);
        self.matrices.col(t, j)
    }

    /// Matrix `t` into `out` (nu*nx, column-major), from whichever form is held.
    pub(in crate::engine) fn write_into(&self, t: usize, out: &mut [f64]) {
        let (n, m) = (self.nx, self.nu);
        if self.form[t] == GainForm::Factor {
            let out = ColsMut::new(&mut out[..n * m], m, n, m);
            matrix_from_factor(self.factor(t), (n, m), out);
        } else {
            for (j, o) in out[..n * m].chunks_exact_mut(m).enumerate() {
                o.copy_from_slice(self.matrices.col(t, j));
            }
        }
    }

    /// Zero matrices again.
    pub(in crate::engine) fn clear(&mut self) {
        self.matrices.clear();
        self.form.fill(GainForm::Matrix);
    }

    /// `K_t <- K_{t+1}` for `t < count - 1`, each in the form it is held in (the matrices,
    /// the factor columns and the forms shift together; nothing is formed), `K_{count-1}`
    /// unchanged.
    pub(in crate::engine) fn shift_down(&mut self, count: usize) {
        if count < 2 {
            return;
        }
        self.matrices.shift_down(count);
        let per = self.per_stage();
        if !self.factors.is_empty() {
            self.factors.copy_within(per..count * per, 0);
        }
        self.form.copy_within(1..count, 0);
    }
}

/// `du -= L_uu^{-T} (L_xu' dx)` from the factor columns `f` ([`Gains::apply`]), run in the
/// kernels' instruction-set instance (compiled for the x86-64 baseline, two doubles a
/// register, the loops took twice the formed matrix's product, which faer runs in AVX2). The
/// operations and their order are the same in every instance (no fused multiply-adds), so
/// the bits are too. A sweep of 100 stages at 100x50 from memory (the forward pass's case:
/// 60 kB a stage), best of 7 on the AMD EPYC: 5.4-6.5 us a stage against 3.1-4.0 for the
/// formed matrix's product (`m n + m²/2` multiply-adds and `(n + m) m` doubles read against
/// `m n`).
struct ApplyFactor<'a> {
    f: &'a [f64],
    n: usize,
    dx: &'a [f64],
    z: &'a mut [f64],
    du: &'a mut [f64],
}

impl WithKernels for ApplyFactor<'_> {
    type Output = ();
    #[inline(always)]
    fn run<K: Kernels>(self) {
        let (n, m) = (self.n, self.z.len());
        let p = n + m;
        let (f, z) = (self.f, self.z);
        // z = L_xu' dx, one column at a time (one sequential stream from memory: four
        // columns at once, sharing the loads of dx, took 8.3-8.7 us a 100x50 stage from memory
        // against 5.4-6.5 for this)
        for (j, zj) in z.iter_mut().enumerate() {
            *zj = dot(&f[j * p + m..(j + 1) * p], &self.dx[..n]);
        }
        back_substitute(f, p, z);
        for (d, zi) in self.du.iter_mut().zip(z.iter()) {
            *d -= zi;
        }
    }
}

/// `L_uu' z = r` in place (`r` given in `z`), `L_uu` the leading `m x m` block (lower) of the
/// column-major `f` with leading dimension `p`: `z_i = (r_i - L_uu[i+1.., i] · z[i+1..]) /
/// L_ii` from the last row, in blocks of 4 rows: the block's 4 dot products with the rows
/// solved before it are independent of each other (row by row, each waited on the one
/// before), then the block's own triangle, with the pivots' reciprocals taken before the
/// chain reaches them (blocks of 8: no faster).
#[inline(always)]
fn back_substitute(f: &[f64], p: usize, z: &mut [f64]) {
    const B: usize = 4;
    let m = z.len();
    let mut hi = m;
    while hi > 0 {
        let lo = hi.saturating_sub(B);
        // the pivots' reciprocals, off the chain of the substitution
        let mut inv = [0.0; B];
        for (i, v) in (lo..hi).zip(inv.iter_mut()) {
            *v = 1.0 / f[i * p + i];
        }
        let (head, solved) = z.split_at_mut(hi);
        for (i, zi) in head.iter_mut().enumerate().skip(lo) {
            *zi -= dot(&f[i * p + hi..i * p + m], solved);
        }
        for i in (lo..hi).rev() {
            let c = &f[i * p..i * p + hi];
            let mut r = z[i];
            for j in i + 1..hi {
                r -= c[j] * z[j];
            }
            z[i] = r * inv[i - lo];
        }
        hi = lo;
    }
}

/// `K = -L_uu^{-T} L_xu'` (m x n) into `k` from the factor columns `f` ((n+m) x m, `L_uu`
/// its leading m x m block, `L_xu` the n x m block below it), by `K' = -L_xu L_uu^{-1}`,
/// column `i` from the last: `K'_i = (-L_xu,i - sum_{r>i} L_ri K'_r) / L_ii`. Each row of
/// `K'` (one state, a column of `K`) is independent of the others: the rows are taken in
/// chunks of 16, 8, 4, 2 and 1 whose partial sums stay in registers over the whole sum (a
/// row-by-row substitution is one chain of dependent subtractions). Every entry takes the
/// same operations in the same order in each form (a multiply, then a subtraction).
fn matrix_from_factor(f: &[f64], (n, m): (usize, usize), mut k: ColsMut<'_>) {
    let mut r0 = 0;
    while r0 < n {
        r0 += match n - r0 {
            16.. => gain_chunk::<16>(f, (n, m), &mut k, r0),
            8.. => gain_chunk::<8>(f, (n, m), &mut k, r0),
            4.. => gain_chunk::<4>(f, (n, m), &mut k, r0),
            2.. => gain_chunk::<2>(f, (n, m), &mut k, r0),
            _ => gain_chunk::<1>(f, (n, m), &mut k, r0),
        };
    }
}

/// Columns `r0..r0 + W` of `K` (rows of `K'`, [`matrix_from_factor`]); returns `W`.
#[inline(always)]
fn gain_chunk<const W: usize>(
    f: &[f64],
    (n, m): (usize, usize),
    k: &mut ColsMut<'_>,
    r0: usize,
) -> usize {
    let p = n + m;
    for i in (0..m).rev() {
        let mut acc = [0.0f64; W];
        let li = &f[i * p + m + r0..i * p + m + r0 + W];
        for (a, l) in acc.iter_mut().zip(li) {
            *a = -l;
        }
        for r in i + 1..m {
            let lri = f[r + i * p];
            for (w, a) in acc.iter_mut().enumerate() {
                *a -= lri * k.col_mut(r0 + w)[r];
            }
        }
        let inv = 1.0 / f[i + i * p];
        for (w, a) in acc.iter().enumerate() {
            k.col_mut(r0 + w)[i] = a * inv;
        }
    }
    W
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A factor `[L_uu; L_xu]` with a well-conditioned `L_uu` (pseudo-random entries).
    fn factor(n: usize, m: usize, seed: u64) -> Vec<f64> {
        let p = n + m;
        let mut next = crate::linalg::test_entries(seed);
        let mut f: Vec<f64> = (0..p * m).map(|_| next()).collect();
        for j in 0..m {
            f[j * p..j * p + j].fill(0.0);
            f[j * p + j] = 2.0 + f[j * p + j].abs();
        }
        f
    }

    /// Gains of `horizon` stages whose stage `t` holds [`factor`]`(n, m, seed)`, and that
    /// factor.
    fn with_factor(
        horizon: usize,
        (n, m): (usize, usize),
        t: usize,
        seed: u64,
    ) -> (Gains, Vec<f64>) {
        let mut g = Gains::new(horizon, n, m, true);
        let f = factor(n, m, seed);
        g.factor_slot(t).copy_from_slice(&f);
        g.set_factor(t);
        (g, f)
    }

    /// `n` pseudo-random entries.
    fn entries(n: usize, seed: u64) -> Vec<f64> {
        let mut next = crate::linalg::test_entries(seed);
        (0..n).map(|_| next()).collect()
    }

    /// The formed `K` against its definition `L_uu' K = -L_xu'` (residual at rounding), and
    /// the application of the factor against the formed matrix's product (rounding), at
    /// sizes covering every chunk width of [`matrix_from_factor`].
    #[test]
    fn the_factor_applies_the_gain_it_forms() {
        for (n, m) in [(1, 1), (3, 2), (7, 1), (17, 5), (31, 9), (50, 25)] {
            let p = n + m;
            let (mut g, f) = with_factor(2, (n, m), 1, (n * 31 + m) as u64);
            let dx = entries(n, 7);
            let mut du_factor = vec![0.5; m];
            g.apply(1, &dx, &mut du_factor);
            let mut written = vec![0.0; n * m];
            g.write_into(1, &mut written);
            let k = g.get(1).to_owned();
            for j in 0..n {
                for i in 0..m {
                    assert_eq!(k[(i, j)], written[i + j * m], "{n}x{m} ({i}, {j})");
                    // (L_uu' K)_ij + L_xu(j, i) = 0
                    let r: f64 =
                        (i..m).map(|l| f[l + i * p] * k[(l, j)]).sum::<f64>() + f[m + j + i * p];
                    assert!(r.abs() < 1e-12, "{n}x{m} residual {r:e}");
                }
            }
            // the matrix form gives K dx by the product
            let mut du_matrix = vec![0.5; m];
            g.apply(1, &dx, &mut du_matrix);
            for i in 0..m {
                let direct: f64 = 0.5 + (0..n).map(|j| k[(i, j)] * dx[j]).sum::<f64>();
                assert!((du_matrix[i] - direct).abs() < 1e-12 * (1.0 + direct.abs()));
                assert!(
                    (du_factor[i] - direct).abs() < 1e-12 * (1.0 + direct.abs()),
                    "{n}x{m}: {} against {direct}",
                    du_factor[i]
                );
            }
        }
    }

    /// Reading a gain as a matrix does not change the bits of its application (the
    /// factor's, before and after).
    #[test]
    fn reading_a_gain_leaves_its_application() {
        let (n, m) = (9, 4);
        let (mut g, _) = with_factor(1, (n, m), 0, 11);
        let dx = entries(n, 3);
        let mut before = vec![0.0; m];
        g.apply(0, &dx, &mut before);
        let _ = g.get(0);
        let mut after = vec![0.0; m];
        g.apply(0, &dx, &mut after);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&before), bits(&after));
    }

    /// A written matrix is the gain again (later writers, the clear); the shift keeps forms.
    #[test]
    fn writers_and_clear_take_the_matrix_form() {
        let (n, m) = (4, 2);
        let (mut g, _) = with_factor(3, (n, m), 0, 3);
        g.matrix_mut(0).fill(1.0);
        let dx = [1.0; 4];
        let mut du = vec![0.0; 2];
        g.apply(0, &dx, &mut du);
        assert_eq!(du, [4.0, 4.0]);
        g.factor_slot(2).copy_from_slice(&factor(n, m, 5));
        g.set_factor(2);
        let formed = g.get(2).to_owned();
        g.set_factor(2);
        g.shift_down(3);
        // the factor moved with its form, unformed, and forms the same matrix
        assert_eq!(g.form[1], GainForm::Factor);
        assert_eq!(g.get(1).to_owned(), formed);
        g.clear();
        let mut du = vec![0.0; 2];
        g.apply(0, &dx, &mut du);
        assert_eq!(du, [0.0, 0.0]);
    }
}
