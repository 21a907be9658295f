//! A stage with equality rows in the generalized Riccati recursion ([`super::riccati`]): the
//! rows `G_x dx + G_u du + g = 0` (the stage's own equalities and those carried from `t + 1`)
//! split by an SVD of their control block `G_u = U Σ V'` into the `r` rows that fix
//! `V_r' du` and the rows left, `U_⊥'(G_x dx + g) = 0`, carried to stage `t - 1` compressed
//! to their rank by a second SVD; the control's null-space part `Z = V_⊥` minimizes the stage's
//! Q-function with the reduced Hessian `Z'Q_uu Z` factored by Cholesky (the inertia test).
//!
//! Every product, factorization and decomposition runs in place on buffers of the largest
//! shapes ([`RowScratch`], allocated once): faer's SVD and Cholesky through their in-place
//! forms with a preallocated stack, the same computations as its owning forms (a sweep's
//! results are identical to the bit).

use super::linearize::StageLin;
use super::point::{Layout, Values};
use super::riccati::{all_finite, value_function, StageFactor, SweepError, SweepScratch};
use crate::linalg::{add_cols, copy_cols, factor};
use dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::svd::{svd, svd_scratch, ComputeSvdVectors};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// A singular value counts toward the rank above `RANK_TOL · max(1, σ_max)`.
const RANK_TOL: f64 = 1e-10;

/// The buffers of the row elimination, of the largest shapes: `m <= M = n_eq,max + nx` rows
/// (a stage's equalities and at most `nx` carried), `nu` controls, `nx` states.
pub(super) struct RowScratch {
    /// the rows `[G_x G_u g]`
    gx: Mat<f64>,
    gu: Mat<f64>,
    g: Vec<f64>,
    /// the SVDs: `U` (M×M), `σ`, `V` (max(nu, nx) square), and the carried rows' `U_⊥'G_x`
    u: Mat<f64>,
    s: Mat<f64>,
    v: Mat<f64>,
    cr: Mat<f64>,
    /// `P` (r×nx) and `p` of `V_r'du = P dx + p`, `Q_uu V_r`, the null-space system and
    /// its right-hand sides (`(nu-r)×nx` and `nu-r`), `Q_uu V_r p + q_u`
    p_mat: Mat<f64>,
    p_vec: Vec<f64>,
    quu_vr: Mat<f64>,
    red: Mat<f64>,
    rhs_k: Mat<f64>,
    rhs_kk: Vec<f64>,
    qv: Vec<f64>,
    /// `Q_uu V_r P + Q_ux` (nu×nx)
    inner: Mat<f64>,
    /// `U_⊥` before compression, and the transform of the dropped rows
    carry: Mat<f64>,
    dropped: Mat<f64>,
    mem: MemBuffer,
}

impl RowScratch {
    pub(super) fn new(l: &Layout) -> Self {
        let (nx, nu) = (l.nx, l.nu);
        let max_eq = (0..=l.horizon).map(|t| l.n_eq(t)).max().unwrap_or(0);
        let m = (max_eq + nx).max(1);
        let full = ComputeSvdVectors::Full;
        let mut req = StackReq::EMPTY;
        for rows in 1..=m {
            for cols in [nu, nx] {
                req = req.or(svd_scratch::<f64>(
                    rows,
                    cols,
                    full,
                    full,
                    Par::Seq,
                    Default::default(),
                ));
            }
        }
        let chol = faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
            nu,
            Par::Seq,
            Default::default(),
        );
        let n = nu.max(nx);
        Self {
            gx: Mat::zeros(m, nx),
            gu: Mat::zeros(m, nu),
            g: vec![0.0; m],
            u: Mat::zeros(m, m),
            s: Mat::zeros(n, 1),
            v: Mat::zeros(n, n),
            cr: Mat::zeros(m, nx),
            p_mat: Mat::zeros(nu, nx),
            p_vec: vec![0.0; nu],
            quu_vr: Mat::zeros(nu, nu),
            red: Mat::zeros(nu, nu),
            rhs_k: Mat::zeros(nu, nx),
            rhs_kk: vec![0.0; nu],
            qv: vec![0.0; nu],
            inner: Mat::zeros(nu, nx),
            carry: Mat::zeros(m, m),
            dropped: Mat::zeros(m, m),
            mem: MemBuffer::new(req.or(chol)),
        }
    }

    /// The rows `[E; C̃_{t+1} A] dx + [F; C̃_{t+1} B] du + [h; C̃_{t+1} d + c̃_{t+1}]` of stage
    /// `t` into the buffers; returns their number.
    pub(super) fn stage_rows(
        &mut self,
        (l, s, v): (&Layout, &StageLin, &Values),
        t: usize,
        next: Option<&StageFactor>,
    ) -> usize {
        let (ne, nx, nu) = (l.n_eq(t), l.nx, l.nu_at(t));
        let carried = next.map_or(0, |n| n.c_vec.len());
        copy_cols(self.gx.as_mut().subrows_mut(0, ne), s.ex.as_ref());
        copy_cols(
            self.gu.as_mut().subcols_mut(0, nu).subrows_mut(0, ne),
            s.eu.as_ref(),
        );
        self.g[..ne].copy_from_slice(&v.eq[l.eq_off[t]..l.eq_off[t + 1]]);
        if let Some(n) = next.filter(|_| carried > 0) {
            let c = n.c_mat.as_ref();
            mm(self.gx.as_mut().subrows_mut(ne, carried), c, s.a.as_ref());
            let gu = self.gu.as_mut().subcols_mut(0, nu);
            mm(gu.subrows_mut(ne, carried), c, s.b.as_ref());
            let cg = &mut self.g[ne..ne + carried];
            cg.copy_from_slice(&n.c_vec);
            mv_add(cg, c, &v.gaps[t * nx..(t + 1) * nx]);
        }
        ne + carried
    }

    /// Eliminates the `m` rows [`stage_rows`](Self::stage_rows) wrote and the control (see
    /// the module's documentation): the gains, the value function and the rows carried back.
    /// Returns the largest residual of a dropped inconsistent row.
    pub(super) fn eliminate(
        &mut self,
        f: &mut StageFactor,
        (m, t): (usize, usize),
        w: &mut SweepScratch,
    ) -> Result<f64, SweepError> {
        let (nu, nx) = (f.quu.nrows(), f.qux.ncols());
        let sw = &mut *self;
        let gu = sw.gu.as_ref().submatrix(0, 0, m, nu);
        let svd = (&mut sw.u, &mut sw.s, &mut sw.v, &mut sw.mem);
        let n = decompose(gu, svd).ok_or(SweepError::NonFinite { stage: t })?;
        let r = rank(&sw.s, n);
        let u = sw.u.as_ref().submatrix(0, 0, m, m);
        let (ur, v) = (u.subcols(0, r), sw.v.as_ref().submatrix(0, 0, nu, nu));
        let (vr, z) = (v.subcols(0, r), v.subcols(r, nu - r));
        let (gx, g) = (sw.gx.as_ref().subrows(0, m), &sw.g[..m]);
        // V_r' du = -Σ_r⁻¹ U_r'(G_x dx + g): du_r = P dx + p in the range coordinates
        resize(&mut f.ur_inv, m, r);
        copy_cols(f.ur_inv.as_mut(), ur);
        for j in 0..r {
            let sj = sw.s[(j, 0)];
            f.ur_inv.col_mut(j).iter_mut().for_each(|x| *x /= sj);
        }
        let mut p_mat = sw.p_mat.as_mut().subrows_mut(0, r);
        mm(p_mat.rb_mut(), f.ur_inv.transpose(), gx);
        for c in p_mat.rb_mut().col_iter_mut() {
            c.iter_mut().for_each(|x| *x = -*x);
        }
        let p_vec = &mut sw.p_vec[..r];
        p_vec.fill(0.0);
        mtv_add(p_vec, f.ur_inv.as_ref(), g);
        p_vec.iter_mut().for_each(|x| *x = -*x);
        // the null-space part minimizes the Q-function: (Z'Q_uu Z) w = -Z'(Q_uu V_r P + Q_ux) dx ...
        let mut quu_vr = sw.quu_vr.as_mut().submatrix_mut(0, 0, nu, r);
        mm(quu_vr.rb_mut(), f.quu.as_ref(), vr);
        // (the product first, then the sum, as faer's operators round)
        let mut inner = sw.inner.as_mut().subrows_mut(0, nu);
        mm(inner.rb_mut(), quu_vr.rb(), sw.p_mat.as_ref().subrows(0, r));
        add_cols(inner.rb_mut(), f.qux.as_ref());
        let mut rhs_k = sw.rhs_k.as_mut().subrows_mut(0, nu - r);
        mm(rhs_k.rb_mut(), z.transpose(), inner.rb());
        let qv = &mut sw.qv[..nu];
        qv.copy_from_slice(&f.qu);
        mv_add(qv, quu_vr.rb(), &sw.p_vec[..r]);
        let rhs_kk = &mut sw.rhs_kk[..nu - r];
        rhs_kk.fill(0.0);
        mtv_add(rhs_kk, z, &sw.qv[..nu]);
        let mut rhs_kk = MatMut::from_column_major_slice_mut(rhs_kk, nu - r, 1);
        if nu > r {
            let mut red = sw.red.as_mut().submatrix_mut(0, 0, nu - r, nu - r);
            let mut zq = sw.quu_vr.as_mut().submatrix_mut(0, 0, nu - r, nu);
            mm(zq.rb_mut(), z.transpose(), f.quu.as_ref());
            mm(red.rb_mut(), zq.rb(), z);
            if !all_finite(red.rb()) {
                return Err(SweepError::NonFinite { stage: t });
            }
            let stack = MemStack::new(&mut sw.mem);
            faer::linalg::cholesky::llt::factor::cholesky_in_place(
                red.rb_mut(),
                Default::default(),
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|_| SweepError::NotPositiveDefinite { stage: t })?;
            let stack = MemStack::new(&mut sw.mem);
            faer::linalg::cholesky::llt::solve::solve_in_place_with_conj(
                red.rb(),
                faer::Conj::No,
                rhs_k.rb_mut(),
                Par::Seq,
                stack,
            );
            let stack = MemStack::new(&mut sw.mem);
            faer::linalg::cholesky::llt::solve::solve_in_place_with_conj(
                red.rb(),
                faer::Conj::No,
                rhs_kk.rb_mut(),
                Par::Seq,
                stack,
            );
        }
        // K = V_r P + Z w_K, k = V_r p + Z w_k (w = -(Z'Q_uu Z)⁻¹ rhs)
        for c in rhs_k.rb_mut().col_iter_mut() {
            c.iter_mut().for_each(|x| *x = -*x);
        }
        resize(&mut f.gain, nu, nx);
        mm(f.gain.as_mut(), vr, sw.p_mat.as_ref().subrows(0, r));
        let mut zw = sw.inner.as_mut().subrows_mut(0, nu);
        mm(zw.rb_mut(), z, rhs_k.rb());
        add_cols(f.gain.as_mut(), zw.rb());
        f.ff.clear();
        f.ff.resize(nu, 0.0);
        mv_add(&mut f.ff, vr, &sw.p_vec[..r]);
        for j in 0..nu - r {
            let wj = -rhs_kk[(j, 0)];
            if wj == 0.0 {
                continue;
            }
            for (o, zij) in f.ff.iter_mut().zip(z.col(j).iter()) {
                *o += zij * wj;
            }
        }
        value_function(f, w);
        if !all_finite(f.s_mat.as_ref()) || f.s_vec.iter().any(|x| !x.is_finite()) {
            return Err(SweepError::NonFinite { stage: t });
        }
        resize(&mut f.vr, nu, r);
        copy_cols(f.vr.as_mut(), vr);
        Ok(self.carry_rows(f, (m, r)))
    }

    /// The rows left, `U_⊥'(G_x dx + g) = 0`, compressed to their rank: `T = U_⊥ P_ρ`,
    /// `C̃ = T'G_x`, `c̃ = T'g`. Returns the largest residual of a dropped row.
    fn carry_rows(&mut self, f: &mut StageFactor, (m, r): (usize, usize)) -> f64 {
        let left = m - r;
        let nx = self.gx.ncols();
        if left == 0 {
            resize(&mut f.carry, m, 0);
            resize(&mut f.c_mat, 0, nx);
            f.c_vec.clear();
            return 0.0;
        }
        // T_0 = U_⊥ (kept: the SVD below overwrites u), then T_0'G_x and its SVD
        let mut t0 = self.carry.as_mut().submatrix_mut(0, 0, m, left);
        copy_cols(t0.rb_mut(), self.u.as_ref().submatrix(0, r, m, left));
        let gx = self.gx.as_ref().subrows(0, m);
        let mut cr = self.cr.as_mut().subrows_mut(0, left);
        mm(cr.rb_mut(), t0.rb().transpose(), gx);
        let cr = self.cr.as_ref().subrows(0, left);
        let svd = (&mut self.u, &mut self.s, &mut self.v, &mut self.mem);
        let rho = match decompose(cr, svd) {
            Some(n) => rank(&self.s, n),
            None => {
                // no SVD: every row dropped (P_c = I, its residual reported)
                let mut pc = self.u.as_mut().submatrix_mut(0, 0, left, left);
                pc.fill(0.0);
                pc.diagonal_mut().column_vector_mut().fill(1.0);
                0
            }
        };
        let t0 = self.carry.as_ref().submatrix(0, 0, m, left);
        let pc = self.u.as_ref().submatrix(0, 0, left, left);
        let g = &self.g[..m];
        let mut drop_t = self.dropped.as_mut().submatrix_mut(0, 0, m, left - rho);
        mm(drop_t.rb_mut(), t0, pc.subcols(rho, left - rho));
        let mut dropped = 0.0f64;
        for j in 0..left - rho {
            let res: f64 = drop_t.rb().col(j).iter().zip(g).map(|(a, b)| a * b).sum();
            dropped = dropped.max(res.abs());
        }
        resize(&mut f.carry, m, rho);
        mm(f.carry.as_mut(), t0, pc.subcols(0, rho));
        resize(&mut f.c_mat, rho, nx);
        mm(
            f.c_mat.as_mut(),
            f.carry.transpose(),
            self.gx.as_ref().subrows(0, m),
        );
        f.c_vec.clear();
        f.c_vec.resize(rho, 0.0);
        mtv_add(&mut f.c_vec, f.carry.as_ref(), g);
        dropped
    }
}

/// The SVD's buffers: `U`, `σ`, `V` and the stack.
type SvdBuffers<'a> = (
    &'a mut Mat<f64>,
    &'a mut Mat<f64>,
    &'a mut Mat<f64>,
    &'a mut MemBuffer,
);

/// `a = U Σ V'` (full) of an `m × n` block into the buffers' `U` (m×m), `σ`, `V` (n×n): the
/// number of singular values, `None` when `a` is not finite or the SVD does not converge.
fn decompose(a: MatRef<'_, f64>, (u, s, v, mem): SvdBuffers<'_>) -> Option<usize> {
    let (m, n) = a.shape();
    let k = m.min(n);
    let mut u = u.as_mut().submatrix_mut(0, 0, m, m);
    let mut v = v.as_mut().submatrix_mut(0, 0, n, n);
    u.fill(0.0);
    v.fill(0.0);
    if k == 0 {
        u.diagonal_mut().column_vector_mut().fill(1.0);
        v.diagonal_mut().column_vector_mut().fill(1.0);
        return Some(0);
    }
    if !all_finite(a) {
        return None;
    }
    let mut s = s.as_mut().subrows_mut(0, k);
    s.fill(0.0);
    let stack = MemStack::new(mem);
    let diag = s.col_mut(0).as_diagonal_mut();
    svd(
        a,
        diag,
        Some(u),
        Some(v),
        Par::Seq,
        stack,
        Default::default(),
    )
    .ok()?;
    Some(k)
}

/// The rank of the `n` singular values in `s` (descending): those above
/// `RANK_TOL · max(1, σ_max)`.
fn rank(s: &Mat<f64>, n: usize) -> usize {
    let smax = if n > 0 { s[(0, 0)] } else { 0.0 };
    (0..n)
        .take_while(|&i| s[(i, 0)] > RANK_TOL * smax.max(1.0))
        .count()
}

/// `dst` as a `rows × cols` matrix, reallocating only when the shape changes (contents
/// unspecified).
pub(super) fn resize(dst: &mut Mat<f64>, rows: usize, cols: usize) {
    if dst.nrows() != rows || dst.ncols() != cols {
        *dst = Mat::zeros(rows, cols);
    }
}

/// `dst = a b`, by the engine's small-product rule ([`factor::mm`]).
fn mm(dst: MatMut<'_, f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    factor::mm(dst, Accum::Replace, a, b, 1.0);
}

/// `out += m v`.
fn mv_add(out: &mut [f64], m: MatRef<'_, f64>, v: &[f64]) {
    for (j, vj) in v.iter().enumerate() {
        if *vj != 0.0 {
            for (i, o) in out.iter_mut().enumerate() {
                *o += m[(i, j)] * vj;
            }
        }
    }
}

/// `out += m' v`.
fn mtv_add(out: &mut [f64], m: MatRef<'_, f64>, v: &[f64]) {
    for (j, o) in out.iter_mut().enumerate() {
        *o += (0..v.len()).map(|i| m[(i, j)] * v[i]).sum::<f64>();
    }
}
