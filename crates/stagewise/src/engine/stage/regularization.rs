//! The regularizations of `Q_uu` in the classical stage ([`Regularization`]): what happens
//! when the Cholesky factorization of `Q̃_uu` (`Q_uu`, or `Q_uu + μ (f_u'f_u + I)` under
//! Levenberg-Marquardt) failed.

use super::StageOutcome;
use crate::error::SolverError;
use crate::linalg::factor::QuuFactor;
use crate::options::Regularization;
use faer::Mat;

/// What the regularization made of a failed factorization.
pub(super) enum Regularized {
    /// `factor` holds the (modified) factorization the step solves with
    Factored,
    /// the stage ends with this outcome
    Stop(StageOutcome),
}

/// The fallback of `regularization` after `chol_ok` reported the factorization of `quu_r`
/// (`Q̃_uu`, the matrix being regularized; `quu` the unregularized one, `lmin` its smallest
/// eigenvalue if recorded) at stage `t` of iteration `it`; `reg_used` rises to the largest
/// shift it applied:
///
/// * Levenberg-Marquardt: a failure asks for more μ and another sweep;
/// * none: the eigendecomposition of an indefinite but invertible `Q_uu` (a singular one is
///   [`SolverError::SingularQuu`]);
/// * shift if indefinite: `Q_uu + β I`, `β = -λ_min + max(margin, 1e-3 max|λ|)`;
/// * eigenvalue shift: `V diag(max(|λ_i|, f)) V'`, `f = max(δ, 1e-3 max|λ|)`.
pub(super) fn regularize(
    regularization: Regularization,
    chol_ok: bool,
    factor: &mut QuuFactor,
    (quu, quu_r): (&Mat<f64>, &mut Mat<f64>),
    lmin: f64,
    (t, it): (usize, usize),
    reg_used: &mut f64,
) -> Result<Regularized, SolverError> {
    let nu = quu.nrows();
    if chol_ok {
        return Ok(Regularized::Factored);
    }
    match regularization {
        Regularization::LevenbergMarquardt { .. } => {
            Ok(Regularized::Stop(StageOutcome::NotPositiveDefinite))
        }
        Regularization::None => {
            if !factor.eigen(quu_r.as_ref(), true).is_finite() {
                return Ok(Regularized::Stop(StageOutcome::NonFinite));
            }
            let (amin, amax) = factor.abs_eigenvalue_range();
            if !(amin > 1e-13 * amax.max(1.0)) {
                return Err(SolverError::SingularQuu {
                    stage: t,
                    iteration: it,
                    min_abs_eigenvalue: amin,
                    max_abs_eigenvalue: amax,
                });
            }
            factor.use_eigen();
            Ok(Regularized::Factored)
        }
        Regularization::ShiftIfIndefinite { margin } => {
            let l = if lmin.is_nan() {
                factor.eigen(quu.as_ref(), false)
            } else {
                lmin
            };
            if !l.is_finite() {
                return Ok(Regularized::Stop(StageOutcome::NonFinite));
            }
            // the shifted Q_uu's smallest eigenvalue: the margin, but at least 1e-3 of the
            // largest |eigenvalue|, so that Q̃_uu^{-1} stays bounded
            let lmax = factor.abs_eigenvalue_range().1;
            let floor = margin.max(1e-3 * lmax);
            let beta = (-l).max(0.0) + floor;
            for i in 0..nu {
                quu_r[(i, i)] += beta;
            }
            *reg_used = reg_used.max(beta);
            if !factor.cholesky(quu_r) {
                // rounding: shift by the margin once more
                for i in 0..nu {
                    quu_r[(i, i)] += margin.max(1e-12 * beta);
                }
                if !factor.cholesky(quu_r) {
                    return Err(SolverError::SingularQuu {
                        stage: t,
                        iteration: it,
                        min_abs_eigenvalue: l.abs(),
                        max_abs_eigenvalue: beta,
                    });
                }
            }
            Ok(Regularized::Factored)
        }
        Regularization::EigenShift { delta } => {
            if !factor.eigen(quu_r.as_ref(), true).is_finite() {
                return Ok(Regularized::Stop(StageOutcome::NonFinite));
            }
            let lmax = factor.abs_eigenvalue_range().1;
            let floor = delta.max(1e-3 * lmax);
            for i in 0..nu {
                let l = factor.evals[(i, 0)];
                let lm = l.abs().max(floor);
                *reg_used = reg_used.max(lm - l);
                factor.evals[(i, 0)] = lm;
            }
            factor.use_eigen();
            Ok(Regularized::Factored)
        }
    }
}
