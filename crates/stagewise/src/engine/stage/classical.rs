//! The classical stage: `Q` formed explicitly, `Q_uu`'s diagnostics, the regularizations
//! (`regularization.rs`), the gains, the box-limited stage QP when the step leaves the
//! control limits (`box_qp.rs`), and `v_t`, `S_t` (see the module docs of `stage`).

use super::box_qp::BoxQp;
use super::regularization::{regularize, Regularized};
use super::{inside, StageOutcome, StageStats, StepBox};
use crate::engine::{col, col_mut, copy, first_order, symmetrize};
use crate::error::SolverError;
use crate::linalg::factor::{mm, Inverse, QuuFactor};
use crate::model::zeros;
use crate::options::Regularization;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef};

/// `out = c + f' (S g)`: `Q_xx`, `Q_ux`, `Q_uu` without the curvature term (`sg = S_{t+1} f_x`
/// or `S_{t+1} f_u`).
fn second_order(mut out: MatMut<'_, f64>, c: MatRef<'_, f64>, f: MatRef<'_, f64>, sg: &Mat<f64>) {
    out.copy_from(c);
    mm(out, Accum::Add, f.transpose(), sg.as_ref(), 1.0);
}

/// Scratch of one stage, and the control limits' box of the step.
pub(in crate::engine) struct Scratch {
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
    pub(in crate::engine) boxqp: Option<BoxQp>,
    pub(in crate::engine) k_lo: Vec<f64>,
    pub(in crate::engine) k_hi: Vec<f64>,
    hbox: Mat<f64>,
}

impl Scratch {
    pub(in crate::engine) fn new(nx: usize, nu: usize, bounded: bool) -> Self {
        let b = |n: usize| if bounded { n } else { 0 };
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
            k_lo: vec![0.0; b(nu)],
            k_hi: vec![0.0; b(nu)],
            hbox: zeros(b(nu), b(nu)),
        }
    }

    /// Whether a step lies inside the box of this stage (always, without limits).
    pub(in crate::engine) fn step_inside(&self, k: &[f64]) -> bool {
        self.boxqp.is_none() || inside(k, &self.k_lo, &self.k_hi)
    }

    /// This stage's box and its QP, with control limits (the fixed-size kernels' input).
    pub(in crate::engine) fn step_box(&mut self) -> Option<StepBox<'_>> {
        let (lo, hi) = (&self.k_lo[..], &self.k_hi[..]);
        self.boxqp.as_mut().map(|qp| StepBox { lo, hi, qp })
    }
}

/// The inputs of a classical stage: `S_{t+1}` as a matrix view.
pub(in crate::engine) type StageIn<'a> = super::StageIn<'a, MatRef<'a, f64>>;

/// The outputs of a classical stage: the gain and `S_t` as matrix views.
pub(in crate::engine) type StageOut<'a> = super::StageOut<'a, MatMut<'a, f64>, MatMut<'a, f64>>;

/// One classical stage (the box QP when the limits' box is set in `sw` and the step leaves
/// it): its diagnostics (`Q_uu` not positive definite, its smallest eigenvalue, the controls
/// clamped, the regularization used) added to `stats`, also when it stops the sweep; its
/// terms of the predicted change in [`StageOutcome::Done`].
pub(in crate::engine) fn stage(
    sw: &mut Scratch,
    inp: &StageIn<'_>,
    out: &mut StageOut<'_>,
    stats: &mut StageStats,
) -> Result<StageOutcome, SolverError> {
    form_q(sw, inp, out.s.rb_mut());
    if !crate::model::all_finite(&sw.quu) {
        return Ok(StageOutcome::NonFinite);
    }
    // diagnostics on the unregularized Q_uu; μ > 0 only under Levenberg-Marquardt: then
    // Q̃_uu differs from Q_uu
    let unshifted = inp.mu == 0.0;
    let nu = inp.d.cu().len();
    let lmin = if inp.record_eigs {
        let l = sw.factor.eigen(sw.quu.as_ref(), false);
        for i in 0..nu {
            out.quu_eigs[i] = sw.factor.evals[(i, 0)];
        }
        stats.min_eig = stats.min_eig.min(l);
        if !(l > 0.0) {
            stats.not_pd += 1;
        }
        l
    } else {
        // counted below from the factorization when Q̃_uu = Q_uu (no shift in force)
        if !unshifted && !sw.factor.cholesky(&sw.quu) {
            stats.not_pd += 1;
        }
        f64::NAN
    };
    let chol_ok = factor_regularized(sw, inp);
    if !inp.record_eigs && unshifted && !chol_ok {
        stats.not_pd += 1;
    }
    let regularized = regularize(
        inp.regularization,
        chol_ok,
        &mut sw.factor,
        (&sw.quu, &mut sw.quu_r),
        lmin,
        inp.at,
        &mut stats.reg_used,
    )?;
    if let Regularized::Stop(outcome) = regularized {
        return Ok(outcome);
    }
    gains_and_value(sw, inp, out, (unshifted, chol_ok), stats)
}

/// `Q_x`, `Q_u`, `Q_ux`, `Q_uu` into the scratch and `Q_xx` into `s` (S_t's buffer, which
/// the value update completes); `Q_uu` symmetrized (`Q_xx` is not: `S_t` is, and
/// symmetrizing is linear).
fn form_q(sw: &mut Scratch, inp: &StageIn<'_>, mut s: MatMut<'_, f64>) {
    let d = inp.d;
    first_order(sw.qx.col_as_slice_mut(0), d.cx(), d.fx(), inp.v_next);
    first_order(sw.qu.col_as_slice_mut(0), d.cu(), d.fu(), inp.v_next);
    mm(sw.sfx.as_mut(), Accum::Replace, inp.s_next, d.fx(), 1.0);
    mm(sw.sfu.as_mut(), Accum::Replace, inp.s_next, d.fu(), 1.0);
    second_order(s.rb_mut(), d.cxx(), d.fx(), &sw.sfx);
    second_order(sw.qux.as_mut(), d.cux(), d.fu(), &sw.sfx);
    second_order(sw.quu.as_mut(), d.cuu(), d.fu(), &sw.sfu);
    if let Some(h) = inp.h {
        s += h.xx();
        sw.qux += h.ux();
        sw.quu += h.uu();
    }
    symmetrize(sw.quu.as_mut());
}

/// Under a Levenberg-Marquardt μ, `Q̃_uu = Q_uu + μ (f_u'f_u + I)`, `Q̃_ux = Q_ux + μ f_u'f_x`;
/// then the Cholesky factorization of `Q̃_uu`. On failure `quu_r` holds `Q̃_uu` for the
/// regularization's fallbacks.
fn factor_regularized(sw: &mut Scratch, inp: &StageIn<'_>) -> bool {
    let (d, mu) = (inp.d, inp.mu);
    let unshifted = mu == 0.0;
    if !unshifted {
        copy(&mut sw.quu_r, &sw.quu);
        copy(&mut sw.qux_r, &sw.qux);
        mm(
            sw.quu_r.as_mut(),
            Accum::Add,
            d.fu().transpose(),
            d.fu(),
            mu,
        );
        mm(
            sw.qux_r.as_mut(),
            Accum::Add,
            d.fu().transpose(),
            d.fx(),
            mu,
        );
        for i in 0..sw.quu_r.nrows() {
            sw.quu_r[(i, i)] += mu;
        }
    }
    let chol_ok = sw
        .factor
        .cholesky(if unshifted { &sw.quu } else { &sw.quu_r });
    if !chol_ok && unshifted {
        copy(&mut sw.quu_r, &sw.quu);
    }
    chol_ok
}

/// Which matrix the box QP solves with.
#[derive(Clone, Copy)]
enum BoxMatrix {
    /// `H = V |Λ̃| V'` from the eigendecomposition (formed in `hbox`)
    Eigen,
    /// the unregularized `Q_uu`
    Quu,
    /// `Q̃_uu`
    QuuRegularized,
}

/// The box QP's matrix when the unconstrained step `k` leaves the limits' box: the matrix
/// the step minimizes (from an eigendecomposition, the eigenvalues as the regularization
/// modified them or, with none, their absolute values: a box QP needs a convex stage).
/// `None` when the step is inside.
fn box_matrix(sw: &mut Scratch, k: &[f64], unshifted: bool, chol_ok: bool) -> Option<BoxMatrix> {
    if sw.boxqp.is_none() || inside(k, &sw.k_lo, &sw.k_hi) {
        return None;
    }
    let nu = k.len();
    Some(if sw.factor.inverse == Inverse::Eigen {
        let f = &sw.factor;
        for j in 0..nu {
            for i in 0..nu {
                sw.hbox[(i, j)] = (0..nu)
                    .map(|p| f.evals[(p, 0)].abs() * f.evecs[(i, p)] * f.evecs[(j, p)])
                    .sum();
            }
        }
        BoxMatrix::Eigen
    } else if unshifted && chol_ok {
        BoxMatrix::Quu
    } else {
        BoxMatrix::QuuRegularized
    })
}

/// The gains `k = -Q̃_uu^{-1} Q_u`, `K = -Q̃_uu^{-1} Q̃_ux` (clamped rows of `K` zero,
/// `K_F = -H_FF^{-1} Q̃_ux,F`, where the box QP ran), the predicted-change terms
/// `d1 = k'Q_u`, `d2 = k'Q̃_uu k` (with the matrix the step minimizes, so that a regularized
/// step's prediction is consistent with the step), and `v_t`, `S_t`. `Some(outcome)` when
/// the box QP found its matrix not positive definite under Levenberg-Marquardt.
fn gains_and_value(
    sw: &mut Scratch,
    inp: &StageIn<'_>,
    out: &mut StageOut<'_>,
    (unshifted, chol_ok): (bool, bool),
    stats: &mut StageStats,
) -> Result<StageOutcome, SolverError> {
    sw.factor.solve_neg(sw.qu.as_ref(), col_mut(out.k));
    let which = box_matrix(sw, out.k, unshifted, chol_ok);
    let h_step = which.map(|w| match w {
        BoxMatrix::Eigen => sw.hbox.as_ref(),
        BoxMatrix::Quu => sw.quu.as_ref(),
        BoxMatrix::QuuRegularized => sw.quu_r.as_ref(),
    });
    let qux_r = if unshifted { &sw.qux } else { &sw.qux_r };
    let quad = if let Some(h) = h_step {
        let qp = sw.boxqp.as_mut().expect("allocated with the bounds");
        let q = sw.qu.col_as_slice(0);
        let lim = (&sw.k_lo[..], &sw.k_hi[..]);
        let Some(step) = qp.step((h, q), lim, out.k, (qux_r.as_ref(), out.gain.rb_mut())) else {
            if matches!(
                inp.regularization,
                Regularization::LevenbergMarquardt { .. }
            ) {
                return Ok(StageOutcome::NotPositiveDefinite);
            }
            return Err(SolverError::SingularQuu {
                stage: inp.at.0,
                iteration: inp.at.1,
                min_abs_eigenvalue: f64::NAN,
                max_abs_eigenvalue: f64::NAN,
            });
        };
        stats.clamped += step.clamped;
        step.d2
    } else {
        sw.factor.solve_neg(qux_r.as_ref(), out.gain.rb_mut());
        sw.factor.quad_form(out.k)
    };
    let k: &[f64] = out.k;
    let d1 = k
        .iter()
        .zip(sw.qu.col_as_slice(0))
        .map(|(a, b)| a * b)
        .sum::<f64>();
    let d2 = quad;
    let gk = out.gain.rb();
    let vt = &mut *out.v;
    let mut st = out.s.rb_mut();
    vt.copy_from_slice(sw.qx.col_as_slice(0));
    if !unshifted || h_step.is_some() {
        // Levenberg-Marquardt (Tassa et al.): the value function of the step with the
        // unregularized blocks, v = Q_x + K'(Q_uu k + Q_u) + Q_ux' k and
        // S = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K; with clamped controls the same long forms
        // (the short ones below assume the unconstrained k, K), with the box QP's matrix
        // when no μ shift is in force
        let hv = match h_step {
            Some(h) if unshifted => h,
            _ => sw.quu.as_ref(),
        };
        mm(sw.quu_k.as_mut(), Accum::Replace, hv, col(k), 1.0);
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
        mm(sw.quu_kk.as_mut(), Accum::Replace, hv, gk, 1.0);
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
    // Without a μ shift the gains solve with the matrix of the value function (Q_uu, or the
    // shifted Q̃_uu of the shift schemes, whose step is the solution of the QP with Q̃_uu),
    // K = -Q̃_uu^{-1} Q_ux, so K'(Q̃_uu k + Q_u) = 0 and K' Q̃_uu K + K' Q_ux = 0:
    // v = Q_x + Q_ux' k, S = Q_xx + Q_ux' K.
    mm(col_mut(vt), Accum::Add, sw.qux.transpose(), col(k), 1.0);
    mm(st.rb_mut(), Accum::Add, sw.qux.transpose(), gk, 1.0);
    symmetrize(st);
    Ok(StageOutcome::Done {
        d1,
        d2,
        quu_not_pd: false,
        clamped: 0,
        factored: false,
    })
}
