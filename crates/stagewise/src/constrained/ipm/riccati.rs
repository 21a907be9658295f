//! The interior-point step by one Riccati recursion (the step FATROP and HPIPM compute).
//!
//! With the slacks and inequality multipliers eliminated stage by stage (`Σ = Z S⁻¹`,
//! `r = g + s`), the Newton step of the barrier KKT system is the equality-constrained QP
//!
//! ```text
//!   min  sum_t 1/2 dz_t' H̃_t dz_t + q̃_t' dz_t + 1/2 dx_T' H̃_T dx_T + q̃_T' dx_T
//!   s.t. dx_{t+1} = A_t dx_t + B_t du_t + d_t,   E_t dx_t + F_t du_t + h_t = 0,   dx_0 = 0,
//!        H̃ = H + δ_w I + G'ΣG,   q̃ = c_z + G'(μ/s + Σ r),
//! ```
//!
//! whose solution gives the new dynamics and equality multipliers directly, and
//! `ds = -r - G dz`, `dz_ineq = μ/s - z - Σ ds`.
//!
//! The equalities stay exact (a generalized Riccati recursion): at stage `t` the rows
//! `[E_t; C̃_{t+1} A_t] dx + [F_t; C̃_{t+1} B_t] du + [h_t; C̃_{t+1} d_t + c̃_{t+1}] = 0`
//! (the stage's own and those carried from `t+1`) are split by an SVD of their control block
//! `G_u = U Σ V'`: the `r` rows in its range fix `V_r' du`, the control's null-space part
//! `Z = V_⊥` minimizes the stage's Q-function (the reduced Hessian `Z'Q_uu Z` is factored: the
//! inertia test), and the rows left, `U_⊥'(G_x dx + g) = 0`, constrain `x_t` and are carried
//! to stage `t - 1` (compressed to their rank by a second SVD). Rows that vanish (duplicated
//! or dependent equalities) drop out; rows still left at `t = 0`, where `dx_0 = 0`, are
//! dependent on the fixed initial state and are reported.
//!
//! Value function: `V_t(dx) = 1/2 dx'S_t dx + s_t'dx` on `C̃_t dx + c̃_t = 0`, and the
//! multipliers come out of a forward recursion: `μ_t = U_r a_t + T_t π_t` with
//! `a_t = -Σ_r⁻¹ V_r'(Q_uu du + Q_ux dx + q_u)` and `π_t` the multiplier of the rows carried
//! into stage `t` (from stage `t - 1`'s `μ`), `λ_t = S_t dx_t + s_t + C̃_t'π_t`.

use super::fixed::{self, FreeStage};
use super::linearize::{add_times, add_transpose_times, StageLin};
use super::point::{Layout, Point, Values};
use super::rows::{resize, RowScratch};
use crate::linalg::factor::{mm, QuuFactor};
use crate::linalg::{add_cols, copy_cols};
use faer::{Accum, Mat, MatMut, MatRef};

/// What the backward sweep keeps of one stage.
#[derive(Debug, Clone)]
pub(super) struct StageFactor {
    /// `du = K dx + k`
    pub(super) gain: Mat<f64>,
    pub(super) ff: Vec<f64>,
    /// `Q_uu`, `Q_ux`, `q_u` (for the multipliers)
    pub(super) quu: Mat<f64>,
    pub(super) qux: Mat<f64>,
    pub(super) qu: Vec<f64>,
    /// `U_r Σ_r⁻¹` (m×r) and `V_r` (nu×r)
    pub(super) ur_inv: Mat<f64>,
    pub(super) vr: Mat<f64>,
    /// `T_t` (m×ρ): the carried rows `C̃_t = T' G_x`, `c̃_t = T' g`
    pub(super) carry: Mat<f64>,
    /// value function and the carried rows
    pub(super) s_mat: Mat<f64>,
    pub(super) s_vec: Vec<f64>,
    pub(super) c_mat: Mat<f64>,
    pub(super) c_vec: Vec<f64>,
    /// `π_t` of the last forward recursion: the carried rows' multipliers, for DDP's term
    pub(super) pi_last: Vec<f64>,
}

impl StageFactor {
    fn empty() -> Self {
        let z = || Mat::zeros(0, 0);
        Self {
            gain: z(),
            ff: Vec::new(),
            quu: z(),
            qux: z(),
            qu: Vec::new(),
            ur_inv: z(),
            vr: z(),
            carry: z(),
            s_mat: z(),
            s_vec: Vec::new(),
            c_mat: z(),
            c_vec: Vec::new(),
            pi_last: Vec::new(),
        }
    }
}

/// The step of every variable.
#[derive(Debug, Clone)]
pub struct Step {
    /// `dx_0..dx_T`
    pub dx: Vec<f64>,
    /// `du_0..du_{T-1}`
    pub du: Vec<f64>,
    /// the new dynamics multipliers minus the point's
    pub dlam: Vec<f64>,
    /// the new equality multipliers minus the point's
    pub deq: Vec<f64>,
    /// `ds` of the inequality rows' slacks
    pub ds: Vec<f64>,
    /// `dz` of the slacks' bound multipliers
    pub dz: Vec<f64>,
    /// `dy` of the inequality rows' multipliers
    pub dy: Vec<f64>,
    /// `G dz` of the inequality rows (the linearized change of `g`)
    pub gdz: Vec<f64>,
}

impl Step {
    /// `self = o` (of the same layout), without allocating.
    pub(crate) fn copy_from(&mut self, o: &Step) {
        self.dx.copy_from_slice(&o.dx);
        self.du.copy_from_slice(&o.du);
        self.dlam.copy_from_slice(&o.dlam);
        self.deq.copy_from_slice(&o.deq);
        self.ds.copy_from_slice(&o.ds);
        self.dz.copy_from_slice(&o.dz);
        self.dy.copy_from_slice(&o.dy);
        self.gdz.copy_from_slice(&o.gdz);
    }
    pub(crate) fn zeros(l: &Layout) -> Self {
        Self {
            dx: vec![0.0; (l.horizon + 1) * l.nx],
            du: vec![0.0; l.horizon * l.nu],
            dlam: vec![0.0; (l.horizon + 1) * l.nx],
            deq: vec![0.0; l.total_eq()],
            ds: vec![0.0; l.total_ineq()],
            dz: vec![0.0; l.total_ineq()],
            dy: vec![0.0; l.total_ineq()],
            gdz: vec![0.0; l.total_ineq()],
        }
    }
}

/// Why the sweep stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SweepError {
    /// the reduced Hessian of this stage is not positive definite
    NotPositiveDefinite { stage: usize },
    /// a non-finite entry appeared (at this stage)
    NonFinite { stage: usize },
}

/// Products of the backward sweep, allocated once: `S A`, `S B`, `s + S d`, `Q_uu K`,
/// `K'Q_ux`, `Q_uu k + q_u`.
pub(super) struct SweepScratch {
    sa: Mat<f64>,
    sb: Mat<f64>,
    grad: Vec<f64>,
    quu_k: Mat<f64>,
    cross: Mat<f64>,
    quu_kk: Vec<f64>,
    /// DDP's weight `s_{t+1} + C̃_{t+1}'π_{t+1}`
    costate: Vec<f64>,
}

/// The forward recursion's vectors, allocated once: `dx_t`, `du_t`, the control-gradient
/// residual `ρ`, the range part `a`, the stage's multipliers and those carried (`π`).
struct ForwardScratch {
    dx: Vec<f64>,
    du: Vec<f64>,
    rho: Vec<f64>,
    a: Vec<f64>,
    mult: Vec<f64>,
    pi: Vec<f64>,
}

/// The Riccati recursion's buffers and results.
pub(crate) struct Riccati {
    factors: Vec<StageFactor>,
    sweep: SweepScratch,
    rows: RowScratch,
    fwd: ForwardScratch,
    /// `H̃`, `q̃` of the stage being processed
    hxx: Mat<f64>,
    hux: Mat<f64>,
    huu: Mat<f64>,
    qx: Vec<f64>,
    qu: Vec<f64>,
    /// the inequality rows' gradient weights (`μ/s + Σ r` in the main phase) and `Σ`
    /// (`z/s + δ_w` on the general rows), set by the phase before each sweep
    pub w: Vec<f64>,
    pub sigma: Vec<f64>,
    /// the Cholesky factorization of the stages without rows
    chol: QuuFactor,
    /// rows dependent on the fixed initial state at the last sweep
    pub dependent_rows: usize,
    /// the largest residual of a dropped (inconsistent) equality row at the last sweep
    pub inconsistency: f64,
    /// stages without rows of the sizes [`fixed`] covers run there
    /// ([`Options::fixed_size_kernels`](crate::Options::fixed_size_kernels))
    fixed_size: bool,
}

/// The sweep's own dynamics term: `(t, s_{t+1}, [H_xx, H_ux, H_uu])` adds `s_{t+1}·∇²f_t` to
/// the blocks (the value-gradient curvature; a no-op for the others); `false` when the model's
/// Hessian is not finite.
pub(crate) type DynamicsTerm<'a> = dyn FnMut(usize, &[f64], &mut [&mut Mat<f64>; 3]) -> bool + 'a;

impl Riccati {
    pub fn new(l: &Layout, fixed_size: bool) -> Self {
        let (nx, nu) = (l.nx, l.nu);
        // at most nx + nu rows at a stage (its equalities and those carried, each <= nx)
        let rows = 2 * nx + nu;
        Self {
            factors: vec![StageFactor::empty(); l.horizon + 1],
            rows: RowScratch::new(l),
            sweep: SweepScratch {
                sa: Mat::zeros(nx, nx),
                sb: Mat::zeros(nx, nu),
                grad: vec![0.0; nx],
                quu_k: Mat::zeros(nu, nx),
                cross: Mat::zeros(nx, nx),
                quu_kk: vec![0.0; nu],
                costate: vec![0.0; nx],
            },
            fwd: ForwardScratch {
                dx: Vec::with_capacity(nx),
                du: Vec::with_capacity(nu),
                rho: Vec::with_capacity(nu),
                a: Vec::with_capacity(rows),
                mult: Vec::with_capacity(rows),
                pi: Vec::with_capacity(rows),
            },
            hxx: Mat::zeros(l.nx, l.nx),
            hux: Mat::zeros(l.nu, l.nx),
            huu: Mat::zeros(l.nu, l.nu),
            qx: vec![0.0; l.nx],
            qu: vec![0.0; l.nu],
            w: vec![0.0; l.total_ineq()],
            sigma: vec![0.0; l.total_ineq()],
            chol: QuuFactor::new(l.nu, l.nx),
            dependent_rows: 0,
            inconsistency: 0.0,
            fixed_size,
        }
    }

    /// Forgets the carried rows' multipliers `π` of the last forward recursion: DDP's next
    /// term takes the value gradient alone (where the point's multipliers restart).
    pub fn forget_carried_multipliers(&mut self) {
        for f in &mut self.factors {
            f.pi_last.clear();
        }
    }

    /// The main phase's row terms for the primal regularization `delta_w`: `Σ = z/s + δ_w`
    /// (IPOPT regularizes the slacks as the other primal variables; a control limit's row
    /// is a bound on `u`, regularized in the Hessian: `Σ = z/s`), `w = μ/s + Σ (g + s)`.
    pub fn interior_rows(&mut self, (l, p, v): (&Layout, &Point, &Values), mu: f64, delta_w: f64) {
        for t in 0..=l.horizon {
            for r in 0..l.n_ineq(t) {
                let i = l.ineq_off[t] + r;
                let (s, z) = (p.slacks[i], p.ineq[i]);
                let delta = if r < l.general[t] { delta_w } else { 0.0 };
                self.sigma[i] = z / s + delta;
                self.w[i] = mu / s + self.sigma[i] * (v.ineq[i] + s);
            }
        }
    }

    /// The main phase's slack and multiplier steps from `G dz`: `ds = -r - G dz`, the
    /// bound's `dz = μ/s - z - (z/s) ds`, the row's `dy = μ/s - Σ ds - y` (`y + dy = z + dz`
    /// without regularization).
    pub fn interior_steps(&self, p: &Point, v: &Values, mu: f64, out: &mut Step) {
        for i in 0..self.w.len() {
            let s = p.slacks[i];
            let ds = -(v.ineq[i] + s) - out.gdz[i];
            out.ds[i] = ds;
            out.dz[i] = mu / s - p.ineq[i] - p.ineq[i] / s * ds;
            out.dy[i] = mu / s - self.sigma[i] * ds - p.rows[i];
        }
    }

    /// The backward sweep with the row terms [`w`](Self::w), [`sigma`](Self::sigma) set.
    /// `dyn_term(t, s_{t+1}, hxx, hux, huu)` adds the sweep's own dynamics term (the
    /// value-gradient curvature; a no-op for the others).
    pub fn backward(
        &mut self,
        (l, lin, v): (&Layout, &[StageLin], &Values),
        delta_w: f64,
        dyn_term: &mut DynamicsTerm<'_>,
    ) -> Result<(), SweepError> {
        self.inconsistency = 0.0;
        for t in (0..=l.horizon).rev() {
            // the stage's rows: its own equalities and those carried from stage t + 1
            let rows = l.n_eq(t) + self.carried_into(t, l.horizon);
            self.stage_terms(l, &lin[t], t, delta_w);
            if t < l.horizon {
                let [a, bb] = [&lin[t].a, &lin[t].b];
                let w = costate_estimate(&self.factors[t + 1], &mut self.sweep.costate);
                let mut blocks = [&mut self.hxx, &mut self.hux, &mut self.huu];
                if !dyn_term(t, w, &mut blocks) {
                    return Err(SweepError::NonFinite { stage: t });
                }
                if rows == 0 && self.fixed_free_stage((l, v), &lin[t], t)? {
                    continue;
                }
                let (next, here) = split_next(&mut self.factors, t);
                let gap = &v.gaps[t * l.nx..(t + 1) * l.nx];
                let blocks = (&self.hxx, &self.hux, &self.huu);
                propagate(here, next, (a, bb, gap), blocks, &mut self.sweep);
                let (qx, qu) = (&self.qx, &self.qu);
                for (o, q) in here.s_vec.iter_mut().zip(qx) {
                    *o += q;
                }
                for (o, q) in here.qu.iter_mut().zip(qu) {
                    *o += q;
                }
            } else {
                let f = &mut self.factors[t];
                assign(&mut f.s_mat, &self.hxx);
                f.s_vec.clone_from(&self.qx);
                resize(&mut f.quu, 0, 0);
                resize(&mut f.qux, 0, l.nx);
                f.qu.clear();
            }
            if rows == 0 {
                // no rows: the Cholesky factorization, allocation-free
                let f = &mut self.factors[t];
                free_stage(f, (t, &mut self.chol), &mut self.sweep)?;
            } else {
                let (next, here) = split_next_opt(&mut self.factors, t, l.horizon);
                let m = self.rows.stage_rows((l, &lin[t], v), t, next);
                let incons = self.rows.eliminate(here, (m, t), &mut self.sweep)?;
                self.inconsistency = self.inconsistency.max(incons);
            }
        }
        self.dependent_rows = self.factors[0].c_vec.len();
        Ok(())
    }

    /// The rows stage `t + 1` carries into stage `t` (none into the terminal stage).
    fn carried_into(&self, t: usize, horizon: usize) -> usize {
        match t < horizon {
            true => self.factors[t + 1].c_vec.len(),
            false => 0,
        }
    }

    /// Stage `t < T`, which has no rows, by the fixed-size code ([`fixed`]) if its sizes are
    /// the code's: `Ok(true)` then.
    fn fixed_free_stage(
        &mut self,
        (l, v): (&Layout, &Values),
        s: &StageLin,
        t: usize,
    ) -> Result<bool, SweepError> {
        if !self.fixed_size {
            return Ok(false);
        }
        let (next, here) = split_next(&mut self.factors, t);
        let inp = FreeStage {
            hxx: &self.hxx,
            hux: &self.hux,
            huu: &self.huu,
            qx: &self.qx,
            qu: &self.qu,
            a: &s.a,
            b: &s.b,
            gap: &v.gaps[t * l.nx..(t + 1) * l.nx],
            s_next: &next.s_mat,
            v_next: &next.s_vec,
        };
        match fixed::free_stage(&inp, here, t) {
            Some(done) => done.map(|()| true),
            None => Ok(false),
        }
    }

    /// `H̃ = H + δ_w I + G'ΣG` and `q̃ = c + G'w` of stage `t` into the scratch.
    fn stage_terms(&mut self, l: &Layout, s: &StageLin, t: usize, delta_w: f64) {
        let nu = l.nu_at(t);
        copy_cols(self.hxx.as_mut(), s.hxx.as_ref());
        self.qx.copy_from_slice(&s.cx);
        if nu > 0 {
            copy_cols(self.hux.as_mut(), s.hux.as_ref());
            copy_cols(self.huu.as_mut(), s.huu.as_ref());
            self.qu.copy_from_slice(&s.cu);
        }
        for i in 0..l.nx {
            self.hxx[(i, i)] += delta_w;
        }
        for i in 0..nu {
            self.huu[(i, i)] += delta_w;
        }
        // the general rows entry by entry over the columns of `G` (the rows' sums in row
        // order), then the control limits' rows, whose `G` is `±e_source'` on `u` (the same
        // sums: their other products are zeros; the sweep's own instructions 0.114 M -> 0.094 M
        // an iteration on unicycle-obstacles, iLQR, callgrind)
        let (i0, ng) = (l.ineq_off[t], l.general[t]);
        let (sig, w) = (&self.sigma[i0..i0 + ng], &self.w[i0..i0 + ng]);
        let gx = |j: usize| &s.gx.col_as_slice(j)[..ng];
        let gu = |j: usize| &s.gu.col_as_slice(j)[..ng];
        for j in 0..l.nx {
            self.qx[j] = weighted_dot(self.qx[j], gx(j), w);
            for (i, h) in self.hxx.col_as_slice_mut(j).iter_mut().enumerate() {
                *h = scaled_dot(*h, gx(i), sig, gx(j));
            }
            for (i, h) in self.hux.col_as_slice_mut(j).iter_mut().enumerate().take(nu) {
                *h = scaled_dot(*h, gu(i), sig, gx(j));
            }
        }
        for j in 0..nu {
            self.qu[j] = weighted_dot(self.qu[j], gu(j), w);
            for (i, h) in self.huu.col_as_slice_mut(j).iter_mut().enumerate() {
                *h = scaled_dot(*h, gu(i), sig, gu(j));
            }
        }
        for (k, b) in l.bound_rows[t].iter().enumerate() {
            let i = i0 + ng + k;
            self.qu[b.source] += b.sign * self.w[i];
            self.huu[(b.source, b.source)] += b.sign * self.sigma[i] * b.sign;
        }
    }

    /// The forward recursion of the linear step and the multipliers, and `G dz` of every
    /// inequality row (the phase turns it into the slacks' and multipliers' steps).
    pub fn forward(
        &mut self,
        (l, lin, p, v): (&Layout, &[StageLin], &Point, &Values),
        out: &mut Step,
    ) {
        let (nx, nu) = (l.nx, l.nu);
        out.dx[..nx].fill(0.0);
        let w = &mut self.fwd;
        w.pi.clear();
        w.pi.resize(self.factors[0].carry.ncols(), 0.0);
        for t in 0..=l.horizon {
            let f = &self.factors[t];
            w.dx.clear();
            w.dx.extend_from_slice(&out.dx[t * nx..(t + 1) * nx]);
            // residual of the Q-function's control gradient at the step (for the rows'
            // multipliers: not needed where the stage has none in its range)
            w.rho.clone_from(&f.qu);
            w.du.clear();
            if t < l.horizon {
                w.du.extend_from_slice(&f.ff);
                add_times(&mut w.du, &f.gain, &w.dx);
                if f.vr.ncols() > 0 {
                    add_times(&mut w.rho, &f.quu, &w.du);
                    add_times(&mut w.rho, &f.qux, &w.dx);
                }
                out.du[t * nu..(t + 1) * nu].copy_from_slice(&w.du);
                let next = &mut out.dx[(t + 1) * nx..(t + 2) * nx];
                next.copy_from_slice(&v.gaps[t * nx..(t + 1) * nx]);
                add_times(next, &lin[t].a, &w.dx);
                add_times(next, &lin[t].b, &w.du);
            }
            // μ_t = U_r Σ_r⁻¹ (-V_r' ρ) + T π_t
            w.a.clear();
            w.a.resize(f.vr.ncols(), 0.0);
            add_transpose_times(&mut w.a, &f.vr, &w.rho);
            w.a.iter_mut().for_each(|x| *x = -*x);
            w.mult.clear();
            w.mult.resize(f.ur_inv.nrows(), 0.0);
            add_times(&mut w.mult, &f.ur_inv, &w.a);
            add_times(&mut w.mult, &f.carry, &w.pi);
            // λ_t = S dx + s + C̃'π
            let lam = &mut out.dlam[t * nx..(t + 1) * nx];
            lam.copy_from_slice(&f.s_vec);
            add_times(lam, &f.s_mat, &w.dx);
            add_transpose_times(lam, &f.c_mat, &w.pi);
            for (d, old) in lam.iter_mut().zip(&p.dynamics[t * nx..(t + 1) * nx]) {
                *d -= old;
            }
            let ne = l.n_eq(t);
            let e0 = l.eq_off[t];
            for (k, m) in w.mult[..ne].iter().enumerate() {
                out.deq[e0 + k] = m - p.eq[e0 + k];
            }
            self.factors[t].pi_last.clone_from(&w.pi);
            w.pi.clear();
            w.pi.extend_from_slice(&w.mult[ne..]);
            let (s, i0) = (&lin[t], l.ineq_off[t]);
            for r in 0..l.n_ineq(t) {
                out.gdz[i0 + r] = (0..l.nx).map(|j| s.gx[(r, j)] * w.dx[j]).sum::<f64>()
                    + (0..w.du.len()).map(|j| s.gu[(r, j)] * w.du[j]).sum::<f64>();
            }
        }
    }

    /// The gains `K_t` (nu×nx) and `k_t` of the last sweep.
    pub fn gains(&self, t: usize) -> (MatRef<'_, f64>, &[f64]) {
        (self.factors[t].gain.as_ref(), &self.factors[t].ff)
    }
}

/// `init + sum_r g_r w_r`, each term added to the running sum in row order (a `+=` per row).
#[inline(always)]
fn weighted_dot(init: f64, g: &[f64], w: &[f64]) -> f64 {
    g.iter().zip(w).fold(init, |acc, (g, w)| acc + g * w)
}

/// `init + sum_r a_r σ_r b_r` (as [`weighted_dot`]; each term `(a_r σ_r) b_r`).
#[inline(always)]
fn scaled_dot(init: f64, a: &[f64], sig: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(sig)
        .zip(b)
        .fold(init, |acc, ((a, s), b)| acc + a * s * b)
}

/// `(factors[t + 1] unless t = T, &mut factors[t])`.
fn split_next_opt(
    f: &mut [StageFactor],
    t: usize,
    horizon: usize,
) -> (Option<&StageFactor>, &mut StageFactor) {
    if t < horizon {
        let (next, here) = split_next(f, t);
        (Some(next), here)
    } else {
        (None, &mut f[t])
    }
}

/// `(&factors[t + 1], &mut factors[t])`.
fn split_next(f: &mut [StageFactor], t: usize) -> (&StageFactor, &mut StageFactor) {
    let (head, tail) = f.split_at_mut(t + 1);
    (&tail[0], &mut head[t])
}

/// `Q_xx, Q_ux, Q_uu` and the value-function parts of `q_x, q_u` (`A'(s + S d)`, `B'(s + S d)`)
/// of stage `t` from stage `t + 1`'s value function; the stage's `q̃` is added by the caller.
fn propagate(
    here: &mut StageFactor,
    next: &StageFactor,
    (a, b, gap): (&Mat<f64>, &Mat<f64>, &[f64]),
    (hxx, hux, huu): (&Mat<f64>, &Mat<f64>, &Mat<f64>),
    w: &mut SweepScratch,
) {
    let (nx, nu) = (a.ncols(), b.ncols());
    gemm_set(&mut w.sa, next.s_mat.as_ref(), a.as_ref());
    gemm_set(&mut w.sb, next.s_mat.as_ref(), b.as_ref());
    assign(&mut here.s_mat, hxx);
    gemm_add(&mut here.s_mat, a.transpose(), w.sa.as_ref());
    assign(&mut here.qux, hux);
    gemm_add(&mut here.qux, b.transpose(), w.sa.as_ref());
    assign(&mut here.quu, huu);
    gemm_add(&mut here.quu, b.transpose(), w.sb.as_ref());
    w.grad.copy_from_slice(&next.s_vec);
    add_times(&mut w.grad, &next.s_mat, gap);
    here.s_vec.clear();
    here.s_vec.resize(nx, 0.0);
    add_transpose_times(&mut here.s_vec, a, &w.grad);
    here.qu.clear();
    here.qu.resize(nu, 0.0);
    add_transpose_times(&mut here.qu, b, &w.grad);
}

/// The costate estimate DDP's term `w·f_zz` weighs stage `t`'s dynamics with, from stage
/// `t + 1` of this sweep: `λ_{t+1} = s_{t+1} + C̃_{t+1}'π` at `dx = 0`, with the carried rows'
/// multipliers `π` of the last forward recursion (their count unchanged; else, and at the
/// first sweep, `s_{t+1}` alone). Without the carried rows' term the step is not Newton's
/// where a terminal equality is carried back, and DDP converged linearly there
/// (`unicycle-min-time`: dual infeasibility falling by 0.84 an iteration at full steps).
fn costate_estimate<'a>(next: &'a StageFactor, out: &'a mut Vec<f64>) -> &'a [f64] {
    let rho = next.c_vec.len();
    if rho == 0 || next.pi_last.len() != rho {
        return &next.s_vec;
    }
    out.clone_from(&next.s_vec);
    add_transpose_times(out, &next.c_mat, &next.pi_last);
    out
}

/// `dst = src`, reallocating only when the shape changes.
fn assign(dst: &mut Mat<f64>, src: &Mat<f64>) {
    if dst.nrows() != src.nrows() || dst.ncols() != src.ncols() {
        *dst = src.clone();
    } else {
        copy_cols(dst.as_mut(), src.as_ref());
    }
}

/// `dst = a b` in place (`dst` already of the product's shape), by the engine's small-product
/// rule ([`mm`]: plain loops up to [`SMALL`](crate::linalg::factor::SMALL) multiply-adds,
/// faer's kernels above).
fn gemm_set(dst: &mut Mat<f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    mm(dst.as_mut(), Accum::Replace, a, b, 1.0);
}

/// `dst += a b` in place (as [`gemm_set`]).
fn gemm_add(dst: &mut Mat<f64>, a: MatRef<'_, f64>, b: MatRef<'_, f64>) {
    mm(dst.as_mut(), Accum::Add, a, b, 1.0);
}

/// A stage without equality rows (most of them): `K = -Q_uu⁻¹ Q_ux`, `k = -Q_uu⁻¹ q_u` by
/// the engine's allocation-free Cholesky factorization, no SVD (on unicycle-min-time the
/// general path's allocations were 40% of the solve's time); the terminal stage without rows
/// keeps its value function `S_T = H̃_T`, `s_T = q̃_T`. Allocates nothing once the stage's
/// buffers have their shapes.
fn free_stage(
    f: &mut StageFactor,
    (t, chol): (usize, &mut QuuFactor),
    w: &mut SweepScratch,
) -> Result<f64, SweepError> {
    let (nu, nx) = (f.quu.nrows(), f.qux.ncols());
    resize(&mut f.gain, nu, nx);
    f.ff.resize(nu, 0.0);
    if nu > 0 {
        if !all_finite(f.quu.as_ref()) {
            return Err(SweepError::NonFinite { stage: t });
        }
        if !chol.cholesky(&f.quu) {
            return Err(SweepError::NotPositiveDefinite { stage: t });
        }
        chol.solve_neg(f.qux.as_ref(), f.gain.as_mut());
        let qu = MatRef::from_column_major_slice(&f.qu, nu, 1);
        chol.solve_neg(qu, MatMut::from_column_major_slice_mut(&mut f.ff, nu, 1));
    }
    value_function(f, w);
    if !all_finite(f.s_mat.as_ref()) || f.s_vec.iter().any(|x| !x.is_finite()) {
        return Err(SweepError::NonFinite { stage: t });
    }
    resize(&mut f.ur_inv, 0, 0);
    resize(&mut f.vr, nu, 0);
    resize(&mut f.carry, 0, 0);
    resize(&mut f.c_mat, 0, nx);
    f.c_vec.clear();
    Ok(0.0)
}

/// `S_t = Q_xx + K'Q_uu K + K'Q_ux + Q_ux'K` (symmetrized), `s_t = q_x + K'Q_uu k + K'q_u + Q_ux'k`
/// (`f.s_mat`, `f.s_vec` hold `Q_xx`, `q_x` on entry).
pub(super) fn value_function(f: &mut StageFactor, w: &mut SweepScratch) {
    let (k, kk) = (&f.gain, &f.ff);
    if k.nrows() > 0 {
        gemm_set(&mut w.quu_k, f.quu.as_ref(), k.as_ref());
        gemm_set(&mut w.cross, k.transpose(), f.qux.as_ref());
        gemm_add(&mut f.s_mat, k.transpose(), w.quu_k.as_ref());
        add_cols(f.s_mat.as_mut(), w.cross.as_ref());
        for j in 0..w.cross.ncols() {
            for (i, d) in f.s_mat.col_as_slice_mut(j).iter_mut().enumerate() {
                *d += w.cross[(j, i)];
            }
        }
        w.quu_kk.copy_from_slice(&f.qu);
        add_times(&mut w.quu_kk, &f.quu, kk);
        add_transpose_times(&mut f.s_vec, k, &w.quu_kk);
        add_transpose_times(&mut f.s_vec, &f.qux, kk);
    }
    let n = f.s_mat.nrows();
    for j in 0..n {
        for i in 0..j {
            let a = 0.5 * (f.s_mat[(i, j)] + f.s_mat[(j, i)]);
            f.s_mat[(i, j)] = a;
            f.s_mat[(j, i)] = a;
        }
    }
}

pub(super) fn all_finite(a: MatRef<'_, f64>) -> bool {
    (0..a.ncols()).all(|j| (0..a.nrows()).all(|i| a[(i, j)].is_finite()))
}
