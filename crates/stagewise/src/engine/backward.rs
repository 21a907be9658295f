//! Phase 2: the QP step. The backward Riccati sweep (general stage, the fixed-size kernels of
//! `fixed.rs`, the regularizations and their Levenberg-Marquardt retries), the QP multipliers
//! `λ_t = v_t + S_t δx_t`, and the sparse KKT alternative of `kkt.rs`.

use super::box_qp::{BoxQp, BoxQpOutcome};
use super::linalg::{mm, Inverse, QuuFactor};
use super::square_root;
use super::{
    col, col_mut, copy, finite, first_order, fixed, forward::linear_step, symmetrize, Solver,
};
use crate::error::SolverError;
use crate::model::blocks::MatStack;
use crate::model::zeros;
use crate::options::{Curvature, Regularization, StepSolver};
use crate::result::Status;
use crate::Differentiable;
use faer::reborrow::ReborrowMut;
use faer::{Accum, Mat, MatMut, MatRef};

/// `out = c + f' (S g)`: `Q_xx`, `Q_ux`, `Q_uu` without the curvature term (`sg = S_{t+1} f_x`
/// or `S_{t+1} f_u`).
fn second_order(mut out: MatMut<'_, f64>, c: MatRef<'_, f64>, f: MatRef<'_, f64>, sg: &Mat<f64>) {
    out.copy_from(c);
    mm(out, Accum::Add, f.transpose(), sg.as_ref(), 1.0);
}

/// Scratch of one stage of the backward sweep.
pub(super) struct Sweep {
    qx: Mat<f64>,
    qu: Mat<f64>,
    qux: Mat<f64>,
    quu: Mat<f64>,
    quu_r: Mat<f64>,
    qux_r: Mat<f64>,
    sfx: Mat<f64>,
    sfu: Mat<f64>,
    quu_k: Mat<f64>,
    quu_kk: Mat<f64>,
    factor: QuuFactor,
    /// control limits: the box QP, its bounds on `k` (`u_lo - ū`, `u_hi - ū`) and its matrix
    /// when it has to be formed from an eigendecomposition
    boxqp: Option<BoxQp>,
    k_lo: Vec<f64>,
    k_hi: Vec<f64>,
    hbox: Mat<f64>,
}

/// Whether `k` lies in the box `[lo, hi]`.
fn inside(k: &[f64], lo: &[f64], hi: &[f64]) -> bool {
    k.iter()
        .zip(lo.iter().zip(hi))
        .all(|(k, (l, h))| *l <= *k && *k <= *h)
}

impl Sweep {
    pub(super) fn new(nx: usize, nu: usize, bounded: bool) -> Self {
        Self {
            qx: zeros(nx, 1),
            qu: zeros(nu, 1),
            qux: zeros(nu, nx),
            quu: zeros(nu, nu),
            quu_r: zeros(nu, nu),
            qux_r: zeros(nu, nx),
            sfx: zeros(nx, nx),
            sfu: zeros(nx, nu),
            quu_k: zeros(nu, 1),
            quu_kk: zeros(nu, nx),
            factor: QuuFactor::new(nu, nx),
            boxqp: bounded.then(|| BoxQp::new(nu)),
            k_lo: vec![0.0; if bounded { nu } else { 0 }],
            k_hi: vec![0.0; if bounded { nu } else { 0 }],
            hbox: zeros(if bounded { nu } else { 0 }, if bounded { nu } else { 0 }),
        }
    }
}

/// How stage `t`'s value Hessian is held: `S_t` as the matrix (in `Solver::s`), as its
/// factor `L_t` (in `Solver::lfac`, `S_t = L_t L_t'`), or both; `FACTOR_FAILED`: `S_t` is
/// not positive definite enough to factor (tried once a sweep).
pub(super) const S_MATRIX: u8 = 1;
pub(super) const S_FACTOR: u8 = 2;
const FACTOR_FAILED: u8 = 4;

/// `out += S_t x` from whichever form stage `t` holds.
pub(super) fn apply_s(
    s: &MatStack,
    lfac: &[f64],
    form: u8,
    t: usize,
    x: &[f64],
    tmp: &mut [f64],
    out: &mut [f64],
) {
    let n = x.len();
    if form & S_MATRIX != 0 {
        mm(col_mut(out), Accum::Add, s.get(t), col(x), 1.0);
    } else {
        square_root::apply_factor(&lfac[t * n * n..(t + 1) * n * n], n, x, tmp, out);
    }
}

/// Makes `S_t` available as a matrix (from its factor if that is all there is).
fn ensure_matrix(
    s: &mut MatStack,
    lfac: &[f64],
    form: &mut u8,
    t: usize,
    sc: &mut square_root::Scratch,
) {
    if *form & S_MATRIX == 0 {
        let n = s.get(t).nrows();
        sc.form(&lfac[t * n * n..(t + 1) * n * n], s.get_mut(t));
        *form |= S_MATRIX;
    }
}

/// Makes `S_t`'s factor available (factoring the matrix once a sweep); false if `S_t` is not
/// positive definite enough ([`square_root::PIVOT_REL`]).
fn ensure_factor(
    s: &MatStack,
    lfac: &mut [f64],
    form: &mut u8,
    t: usize,
    sc: &mut square_root::Scratch,
) -> bool {
    if *form & S_FACTOR != 0 {
        return true;
    }
    if *form & FACTOR_FAILED != 0 {
        return false;
    }
    let st = s.get(t);
    let n = st.nrows();
    if sc.factor(st, &mut lfac[t * n * n..(t + 1) * n * n]) {
        *form |= S_FACTOR;
        true
    } else {
        *form |= FACTOR_FAILED;
        false
    }
}

/// Why a backward sweep did not produce a step.
pub(super) enum SweepOutcome {
    Done,
    /// Levenberg-Marquardt: `Q̃_uu` not positive definite at this stage
    NotPositiveDefinite,
    /// `Q_uu` has a non-finite entry: the iterates diverged
    NonFinite,
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// Computes the QP step: the backward Riccati sweep (with the Levenberg-Marquardt retries
    /// it needs) or, for [`StepSolver::Kkt`], the sparse KKT solve. `Ok(None)` when a step was
    /// computed, `Ok(Some(status))` when it could not be (μ limit, divergence).
    pub fn backward_pass(&mut self) -> Result<Option<Status>, SolverError> {
        self.sweeps = 0;
        if self.opts.step == StepSolver::Kkt {
            self.sweeps = 1;
            return self.kkt_step().map(|_| None);
        }
        loop {
            self.sweeps += 1;
            match self.sweep()? {
                SweepOutcome::Done => return Ok(None),
                SweepOutcome::NonFinite => return Ok(Some(Status::Diverged)),
                SweepOutcome::NotPositiveDefinite => {
                    if !self.increase_mu() {
                        return Ok(Some(Status::RegularizationLimit));
                    }
                }
            }
        }
    }

    pub(super) fn increase_mu(&mut self) -> bool {
        if let Regularization::LevenbergMarquardt {
            min, max, factor, ..
        } = self.opts.regularization
        {
            self.lm.delta = (self.lm.delta * factor).max(factor);
            self.lm.mu = (self.lm.mu * self.lm.delta).max(min);
            self.lm.mu <= max
        } else {
            false
        }
    }

    pub(super) fn decrease_mu(&mut self) {
        if let Regularization::LevenbergMarquardt { min, factor, .. } = self.opts.regularization {
            self.lm.delta = (self.lm.delta / factor).min(1.0 / factor);
            self.lm.mu *= self.lm.delta;
            if self.lm.mu < min {
                self.lm.mu = 0.0;
            }
        }
    }

    fn sweep(&mut self) -> Result<SweepOutcome, SolverError> {
        let (nx, nu, t_end) = (self.nx, self.nu, self.horizon);
        let curvature = self.curvature_now();
        let record_eigs =
            self.opts.quu_eigenvalues || self.opts.quu_profile_iteration == Some(self.iteration);
        let it = self.iteration;
        self.v[t_end * nx..].copy_from_slice(self.lin.term.x());
        self.s.get_mut(t_end).copy_from(self.lin.term.xx());
        self.s_form[t_end] = S_MATRIX;
        self.square_root_stages = 0;
        self.d1 = 0.0;
        self.d2 = 0.0;
        self.gap_const = 0.0;
        let gapped = !self.cur.gaps.is_zero();
        self.min_eig = if record_eigs { f64::INFINITY } else { f64::NAN };
        self.not_pd = 0;
        self.clamped = 0;
        let bounds = self.bounds.as_ref();
        // the square-root stage: without a fixed-size kernel (small systems, where those win),
        // the eigenvalue diagnostics or a Levenberg-Marquardt shift (whose Q̃_ux is not a
        // product through S_{t+1})
        let square_root_on =
            self.opts.square_root && self.fixed.is_none() && !record_eigs && self.lm.mu == 0.0;
        self.reg_used = match self.opts.regularization {
            Regularization::LevenbergMarquardt { .. } => self.lm.mu,
            _ => 0.0,
        };
        for t in (0..t_end).rev() {
            if gapped {
                // multiple shooting: the value function of stage t+1 expanded at f(x̄_t, ū_t)
                // = x̄_{t+1} + d_t, v_{t+1} + S_{t+1} d_t, and its change there
                // v' d + d' S d / 2 = d' (v + (v + S d)) / 2
                let g = self.cur.gaps.stage(t);
                let vn = &self.v[(t + 1) * nx..(t + 2) * nx];
                self.v_gap.copy_from_slice(vn);
                apply_s(
                    &self.s,
                    &self.lfac,
                    self.s_form[t + 1],
                    t + 1,
                    g,
                    &mut self.tmp_n,
                    &mut self.v_gap,
                );
                self.gap_const += 0.5
                    * g.iter()
                        .zip(vn.iter().zip(&self.v_gap))
                        .map(|(d, (a, b))| d * (a + b))
                        .sum::<f64>();
            }
            let d = &self.lin.derivs[t];
            let sw = &mut self.sweep;
            let (v_lo, v_hi) = self.v.split_at_mut((t + 1) * nx);
            let v_next = if gapped { &self.v_gap[..] } else { &v_hi[..nx] };
            if let (Some(b), Some(qp)) = (bounds, sw.boxqp.as_mut()) {
                // the box of the step k (u_lo - ū, u_hi - ū) and the warm start: this
                // stage's k of the previous sweep
                let u = &self.cur.us[t * nu..(t + 1) * nu];
                for i in 0..nu {
                    sw.k_lo[i] = b.lo(t)[i] - u[i];
                    sw.k_hi[i] = b.hi(t)[i] - u[i];
                }
                qp.start.copy_from_slice(&self.k[t * nu..(t + 1) * nu]);
            }
            // DDP: w = v_{t+1}, evaluated now
            if curvature == Curvature::ValueGradient {
                let h = &mut self.lin.hess[t];
                h.clear();
                self.problem.model().dynamics_hessian(
                    t,
                    &self.cur.xs[t * nx..(t + 1) * nx],
                    &self.cur.us[t * nu..(t + 1) * nu],
                    v_next,
                    h,
                    &mut self.ws,
                );
                finite(h.first_non_finite(), t, it)?;
            }
            if square_root_on
                && ensure_factor(
                    &self.s,
                    &mut self.lfac,
                    &mut self.s_form[t + 1],
                    t + 1,
                    &mut self.sqrt,
                )
            {
                let nn = nx * nx;
                let (l_lo, l_hi) = self.lfac.split_at_mut((t + 1) * nn);
                let inp = square_root::StageIn {
                    d,
                    h: (curvature != Curvature::GaussNewton).then(|| &self.lin.hess[t]),
                    l_next: &l_hi[..nn],
                    v_next,
                };
                let mut out = square_root::StageOut {
                    k: &mut self.k[t * nu..(t + 1) * nu],
                    gain: self.gains.get_mut(t),
                    v: &mut v_lo[t * nx..(t + 1) * nx],
                    l: &mut l_lo[t * nn..],
                    s: self.s.get_mut(t),
                };
                if let square_root::Outcome::Done { d1, d2, factored } =
                    square_root::stage(&mut self.sqrt, &inp, &mut out)
                {
                    // a step outside the control limits: the classical stage solves the box QP
                    if bounds.is_none() || inside(out.k, &sw.k_lo, &sw.k_hi) {
                        self.d1 += d1;
                        self.d2 += d2;
                        self.square_root_stages += 1;
                        self.s_form[t] = if factored { S_FACTOR } else { S_MATRIX };
                        continue;
                    }
                }
            }
            // the classical stage reads S_{t+1} as a matrix
            ensure_matrix(
                &mut self.s,
                &self.lfac,
                &mut self.s_form[t + 1],
                t + 1,
                &mut self.sqrt,
            );
            self.s_form[t] = S_MATRIX;
            let (mut st, s_next) = self.s.split_next_cols(t);
            if let (Some(kernel), false) = (self.fixed, record_eigs) {
                let inp = fixed::StageIn {
                    d,
                    h: (curvature != Curvature::GaussNewton).then(|| &self.lin.hess[t]),
                    s_next,
                    v_next,
                    mu: self.lm.mu,
                };
                let mut out = fixed::StageOut {
                    k: &mut self.k[t * nu..(t + 1) * nu],
                    gain: self.gains.cols_mut(t),
                    v: &mut v_lo[t * nx..],
                    s: st.rb(),
                };
                match kernel(&inp, &mut out) {
                    // a step outside the control limits: the general stage solves the box QP
                    fixed::Outcome::Done { .. }
                        if bounds.is_some() && !inside(out.k, &sw.k_lo, &sw.k_hi) => {}
                    fixed::Outcome::Done { d1, d2, quu_not_pd } => {
                        self.d1 += d1;
                        self.d2 += d2;
                        self.not_pd += usize::from(quu_not_pd);
                        continue;
                    }
                    fixed::Outcome::NonFinite => return Ok(SweepOutcome::NonFinite),
                    // the general stage below handles it (fallbacks, diagnostics)
                    fixed::Outcome::NotPositiveDefinite => {}
                }
            }
            let (mut st, s_next) = (st.mat(), s_next.mat());
            // Q_x, Q_u
            first_order(sw.qx.col_as_slice_mut(0), d.cx(), d.fx(), v_next);
            first_order(sw.qu.col_as_slice_mut(0), d.cu(), d.fu(), v_next);
            // S f_x, S f_u
            mm(sw.sfx.as_mut(), Accum::Replace, s_next, d.fx(), 1.0);
            mm(sw.sfu.as_mut(), Accum::Replace, s_next, d.fu(), 1.0);
            // Q_xx is formed in S_t's buffer, which the value update below completes
            second_order(st.rb_mut(), d.cxx(), d.fx(), &sw.sfx);
            second_order(sw.qux.as_mut(), d.cux(), d.fu(), &sw.sfx);
            second_order(sw.quu.as_mut(), d.cuu(), d.fu(), &sw.sfu);
            if curvature != Curvature::GaussNewton {
                let h = &self.lin.hess[t];
                st += h.xx();
                sw.qux += h.ux();
                sw.quu += h.uu();
            }
            // Q_xx is not symmetrized: S_t is, and symmetrizing is linear
            symmetrize(sw.quu.as_mut());
            if !crate::model::all_finite(&sw.quu) {
                return Ok(SweepOutcome::NonFinite);
            }
            // diagnostics on the unregularized Q_uu
            // μ > 0 only under Levenberg-Marquardt: then Q̃_uu differs from Q_uu
            let unshifted = self.lm.mu == 0.0;
            let lmin = if record_eigs {
                let l = sw.factor.eigen(sw.quu.as_ref(), false);
                for i in 0..nu {
                    self.quu_eigs[t * nu + i] = sw.factor.evals[(i, 0)];
                }
                self.min_eig = self.min_eig.min(l);
                if !(l > 0.0) {
                    self.not_pd += 1;
                }
                l
            } else {
                // counted below from the factorization when Q̃_uu = Q_uu (no shift in force)
                if !unshifted && !sw.factor.cholesky(&sw.quu) {
                    self.not_pd += 1;
                }
                f64::NAN
            };
            let count_from_factor = !record_eigs && unshifted;
            // regularized blocks and the factorization
            if !unshifted {
                copy(&mut sw.quu_r, &sw.quu);
                copy(&mut sw.qux_r, &sw.qux);
                mm(
                    sw.quu_r.as_mut(),
                    Accum::Add,
                    d.fu().transpose(),
                    d.fu(),
                    self.lm.mu,
                );
                mm(
                    sw.qux_r.as_mut(),
                    Accum::Add,
                    d.fu().transpose(),
                    d.fx(),
                    self.lm.mu,
                );
                for i in 0..nu {
                    sw.quu_r[(i, i)] += self.lm.mu;
                }
            }
            let chol_ok = sw
                .factor
                .cholesky(if unshifted { &sw.quu } else { &sw.quu_r });
            if !chol_ok && unshifted {
                // the fallbacks below work on Q̃_uu
                copy(&mut sw.quu_r, &sw.quu);
            }
            if count_from_factor && !chol_ok {
                self.not_pd += 1;
            }
            match self.opts.regularization {
                Regularization::LevenbergMarquardt { .. } => {
                    if !chol_ok {
                        return Ok(SweepOutcome::NotPositiveDefinite);
                    }
                }
                Regularization::None => {
                    if !chol_ok {
                        if !sw.factor.eigen(sw.quu_r.as_ref(), true).is_finite() {
                            return Ok(SweepOutcome::NonFinite);
                        }
                        let (amin, amax) = sw.factor.abs_eigenvalue_range();
                        if !(amin > 1e-13 * amax.max(1.0)) {
                            return Err(SolverError::SingularQuu {
                                stage: t,
                                iteration: it,
                                min_abs_eigenvalue: amin,
                                max_abs_eigenvalue: amax,
                            });
                        }
                        sw.factor.use_eigen();
                    }
                }
                Regularization::ShiftIfIndefinite { margin } => {
                    if !chol_ok {
                        let l = if lmin.is_nan() {
                            sw.factor.eigen(sw.quu.as_ref(), false)
                        } else {
                            lmin
                        };
                        if !l.is_finite() {
                            return Ok(SweepOutcome::NonFinite);
                        }
                        // the shifted Q_uu's smallest eigenvalue: the margin, but at least
                        // 1e-3 of the largest |eigenvalue|, so that Q̃_uu^{-1} stays bounded
                        let lmax = sw.factor.abs_eigenvalue_range().1;
                        let floor = margin.max(1e-3 * lmax);
                        let beta = (-l).max(0.0) + floor;
                        for i in 0..nu {
                            sw.quu_r[(i, i)] += beta;
                        }
                        self.reg_used = self.reg_used.max(beta);
                        if !sw.factor.cholesky(&sw.quu_r) {
                            // rounding: shift by the margin once more
                            for i in 0..nu {
                                sw.quu_r[(i, i)] += margin.max(1e-12 * beta);
                            }
                            if !sw.factor.cholesky(&sw.quu_r) {
                                return Err(SolverError::SingularQuu {
                                    stage: t,
                                    iteration: it,
                                    min_abs_eigenvalue: l.abs(),
                                    max_abs_eigenvalue: beta,
                                });
                            }
                        }
                    }
                }
                Regularization::EigenShift { delta } => {
                    if !chol_ok {
                        if !sw.factor.eigen(sw.quu_r.as_ref(), true).is_finite() {
                            return Ok(SweepOutcome::NonFinite);
                        }
                        let lmax = sw.factor.abs_eigenvalue_range().1;
                        let floor = delta.max(1e-3 * lmax);
                        for i in 0..nu {
                            let l = sw.factor.evals[(i, 0)];
                            let lm = l.abs().max(floor);
                            self.reg_used = self.reg_used.max(lm - l);
                            sw.factor.evals[(i, 0)] = lm;
                        }
                        sw.factor.use_eigen();
                    }
                }
            }
            // gains (Q̃_ux = Q_ux without a μ shift)
            let qux_r = if unshifted { &sw.qux } else { &sw.qux_r };
            let kt = &mut self.k[t * nu..(t + 1) * nu];
            sw.factor.solve_neg(sw.qu.as_ref(), col_mut(kt));
            // control limits: when the unconstrained step leaves the box, the box QP with the
            // matrix the step minimizes; clamped rows of K are zero, K_F = -H_FF^{-1} Q̃_ux,F
            let clamp = bounds.is_some() && !inside(kt, &sw.k_lo, &sw.k_hi);
            let h_step = if !clamp {
                None
            } else if sw.factor.inverse == Inverse::Eigen {
                // H = V |Λ̃| V' (the eigenvalues as modified by the regularization; with none,
                // their absolute values: a box QP needs a convex stage)
                let f = &sw.factor;
                for j in 0..nu {
                    for i in 0..nu {
                        sw.hbox[(i, j)] = (0..nu)
                            .map(|p| f.evals[(p, 0)].abs() * f.evecs[(i, p)] * f.evecs[(j, p)])
                            .sum();
                    }
                }
                Some(sw.hbox.as_ref())
            } else if unshifted && chol_ok {
                Some(sw.quu.as_ref())
            } else {
                Some(sw.quu_r.as_ref())
            };
            let gk_out = self.gains.get_mut(t);
            let quad = if let Some(h) = h_step {
                let qp = sw.boxqp.as_mut().expect("allocated with the bounds");
                match qp.solve(h, sw.qu.col_as_slice(0), &sw.k_lo, &sw.k_hi, kt) {
                    BoxQpOutcome::Solved { .. } => {}
                    BoxQpOutcome::NotPositiveDefinite => {
                        if matches!(
                            self.opts.regularization,
                            Regularization::LevenbergMarquardt { .. }
                        ) {
                            return Ok(SweepOutcome::NotPositiveDefinite);
                        }
                        return Err(SolverError::SingularQuu {
                            stage: t,
                            iteration: it,
                            min_abs_eigenvalue: f64::NAN,
                            max_abs_eigenvalue: f64::NAN,
                        });
                    }
                }
                self.clamped += nu - qp.free().len();
                qp.solve_free_neg(qux_r.as_ref(), gk_out);
                let kt_ref: &[f64] = kt;
                (0..nu)
                    .map(|j| kt_ref[j] * (0..nu).map(|i| h[(i, j)] * kt_ref[i]).sum::<f64>())
                    .sum::<f64>()
            } else {
                sw.factor.solve_neg(qux_r.as_ref(), gk_out);
                sw.factor.quad_form(kt)
            };
            let gk = self.gains.get(t);
            let kt_ref: &[f64] = kt;
            self.d1 += kt_ref
                .iter()
                .zip(sw.qu.col_as_slice(0))
                .map(|(a, b)| a * b)
                .sum::<f64>();
            // d2 = k' Q̃_uu k with the matrix the step minimizes (Q_uu itself when unregularized),
            // so that a regularized step's prediction is consistent with the step
            self.d2 += quad;
            let vt = &mut v_lo[t * nx..];
            vt.copy_from_slice(sw.qx.col_as_slice(0));
            if !unshifted || clamp {
                // Levenberg-Marquardt (Tassa et al.): the value function of the step with the
                // unregularized blocks, v = Q_x + K'(Q_uu k + Q_u) + Q_ux' k and
                // S = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K; with clamped controls the same
                // long forms (the short ones below assume the unconstrained k, K), with the
                // box QP's matrix when no μ shift is in force
                let hv = match h_step {
                    Some(h) if unshifted => h,
                    _ => sw.quu.as_ref(),
                };
                mm(sw.quu_k.as_mut(), Accum::Replace, hv, col(kt_ref), 1.0);
                for (q, a) in sw
                    .quu_k
                    .col_as_slice_mut(0)
                    .iter_mut()
                    .zip(sw.qu.col_as_slice(0))
                {
                    *q += a;
                }
                mm(
                    col_mut(vt),
                    Accum::Add,
                    gk.transpose(),
                    sw.quu_k.as_ref(),
                    1.0,
                );
                mm(sw.quu_kk.as_mut(), Accum::Replace, hv, gk.as_ref(), 1.0);
                mm(
                    st.rb_mut(),
                    Accum::Add,
                    gk.transpose(),
                    sw.quu_kk.as_ref(),
                    1.0,
                );
                mm(
                    st.rb_mut(),
                    Accum::Add,
                    gk.transpose(),
                    sw.qux.as_ref(),
                    1.0,
                );
            }
            // Without a μ shift the gains solve with the matrix of the value function (Q_uu,
            // or the shifted Q̃_uu of the shift schemes, whose step is the solution of the QP
            // with Q̃_uu), K = -Q̃_uu^{-1} Q_ux, so K'(Q̃_uu k + Q_u) = 0 and
            // K' Q̃_uu K + K' Q_ux = 0: v = Q_x + Q_ux' k, S = Q_xx + Q_ux' K.
            mm(
                col_mut(vt),
                Accum::Add,
                sw.qux.transpose(),
                col(kt_ref),
                1.0,
            );
            mm(
                st.rb_mut(),
                Accum::Add,
                sw.qux.transpose(),
                gk.as_ref(),
                1.0,
            );
            symmetrize(st.rb_mut());
        }
        if self.opts.quu_profile_iteration == Some(self.iteration) && self.quu_profile.is_none() {
            // allocation outside the steady state: only at the requested iteration
            self.quu_profile = Some(self.quu_eigs.clone());
        }
        // the QP multipliers are needed every iteration only by Newton-SQP; otherwise on demand
        self.qp_fresh = false;
        if self.opts.curvature == Curvature::Multipliers || gapped {
            let d1 = self.compute_qp_multipliers();
            if gapped {
                self.merit_model(d1);
            }
        }
        Ok(SweepOutcome::Done)
    }

    /// `λ_t = v_t + S_t δx_t` along the linear propagation of the full step (with gaps,
    /// `δx_0 = x_0 - x̄_0` and `+ d_t` in each step); returns, with gaps, the directional
    /// derivative of `J` along the step, `sum_t (c_x' δx_t + c_u' δu_t) + C_T,x' δx_T` (0
    /// without).
    pub(super) fn compute_qp_multipliers(&mut self) -> f64 {
        self.qp_fresh = true;
        let (nx, nu) = (self.nx, self.nu);
        let gapped = !self.cur.gaps.is_zero();
        if gapped {
            self.dx.copy_from_slice(self.cur.gaps.initial());
        } else {
            self.dx.fill(0.0);
        }
        let dot = super::linalg::dot;
        let mut slope = 0.0;
        for t in 0..=self.horizon {
            let lam = &mut self.qp_multipliers[t * nx..(t + 1) * nx];
            lam.copy_from_slice(&self.v[t * nx..(t + 1) * nx]);
            apply_s(
                &self.s,
                &self.lfac,
                self.s_form[t],
                t,
                &self.dx,
                &mut self.tmp_n,
                lam,
            );
            if t == self.horizon {
                if gapped {
                    slope += dot(self.lin.term.x(), &self.dx);
                }
                break;
            }
            // δu = k + K δx ; δx' = f_x δx + f_u δu
            self.du.copy_from_slice(&self.k[t * nu..(t + 1) * nu]);
            mm(
                col_mut(&mut self.du),
                Accum::Add,
                self.gains.get(t),
                col(&self.dx),
                1.0,
            );
            self.qp_du[t * nu..(t + 1) * nu].copy_from_slice(&self.du);
            let d = &self.lin.derivs[t];
            if gapped {
                slope += dot(d.cx(), &self.dx) + dot(d.cu(), &self.du);
            }
            linear_step(d, &mut self.dx, &self.du, &mut self.dxn);
            if gapped {
                for (x, g) in self.dx.iter_mut().zip(self.cur.gaps.stage(t)) {
                    *x += g;
                }
            }
        }
        slope
    }

    /// `S_t` as a matrix in `s` (formed from its factor if needed).
    pub(super) fn value_hessian_formed(&mut self, t: usize) {
        ensure_matrix(
            &mut self.s,
            &self.lfac,
            &mut self.s_form[t],
            t,
            &mut self.sqrt,
        );
    }

    fn kkt_step(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let kkt = self.kkt.as_mut().expect("allocated for StepSolver::Kkt");
        let use_hess = self.opts.curvature != Curvature::GaussNewton && !self.gauss_newton_now;
        let hess = if use_hess {
            Some(&self.lin.hess[..])
        } else {
            None
        };
        let (d1, d2) = kkt
            .solve(&self.lin.derivs, hess, &self.lin.term)
            .map_err(|_| SolverError::SingularKkt {
                iteration: self.iteration,
            })?;
        self.d1 = d1;
        self.d2 = d2;
        for t in 0..self.horizon {
            self.k[t * nu..(t + 1) * nu].copy_from_slice(kkt.du(t));
            self.gains.get_mut(t).fill(0.0);
        }
        self.qp_du.copy_from_slice(&self.k);
        self.qp_fresh = true;
        for t in 0..=self.horizon {
            self.qp_multipliers[t * nx..(t + 1) * nx].copy_from_slice(kkt.lambda(t));
        }
        self.min_eig = f64::NAN;
        self.not_pd = 0;
        self.reg_used = 0.0;
        Ok(())
    }
}
