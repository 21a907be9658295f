//! One stage of the backward sweep as a unit: from `v_{t+1}`, `S_{t+1}` and the stage's
//! derivatives to the step `k_t`, the gain `K_t` and `v_t`, `S_t`,
//!
//! ```text
//! Q_x  = c_x  + f_x' v_{t+1}              Q_u  = c_u  + f_u' v_{t+1}
//! Q_xx = c_xx + f_x' S_{t+1} f_x + w·f_xx    (likewise Q_ux, Q_uu)
//! k = -Q̃_uu^{-1} Q_u,   K = -Q̃_uu^{-1} Q̃_ux
//! v_t = Q_x + K' Q_uu k + K' Q_u + Q_ux' k,   S_t = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K
//! ```
//!
//! by one of four stages, tried in this order by the sweep:
//!
//! * `square_root.rs`: HPIPM's recursion on `S_{t+1} = L L'` (large systems, `Q_uu` positive
//!   definite, no Levenberg-Marquardt shift);
//! * `fixed_size.rs`: the same equations in fixed-size code (`nx <= 16`, `nu <= 8`), with the
//!   box-limited stage QP (`box_qp.rs`) when the step leaves the control limits;
//! * `classical.rs`: the general stage, with the diagnostics and every regularization
//!   (`regularization.rs`), and the box-limited stage QP (`box_qp.rs`) when the step leaves
//!   the control limits.
//!
//! Each reads one [`StageIn`], writes one [`StageOut`] and reports one [`StageOutcome`]; they
//! differ in the form they read `S_{t+1}` in and write the gain and `S_t` in (a faer view, the
//! fixed-size kernels' column storage, or the factor `L_t` of the square-root stage), which
//! the type parameters name. `value.rs` says in which form `S_t` is held, `gain.rs` in which
//! form `K_t` is (the matrix, or the square-root stage's factor columns, applied unformed).

pub(super) mod box_qp;
pub(super) mod classical;
pub(super) mod fixed_size;
pub(super) mod gain;
pub(super) mod regularization;
pub(super) mod square_root;
pub(super) mod value;

/// What every stage reads: the stage's derivatives, the curvature term, `S_{t+1}` in the form
/// `V` the stage works on (a matrix view, fixed-size columns, or the factor `L_{t+1}` of
/// `S_{t+1} = L L'`), `v_{t+1}` (with gaps `v_{t+1} + S_{t+1} d_t`), the Levenberg-Marquardt
/// μ in force (0 without) and, for the classical stage, the regularization rule, whether to
/// record `Q_uu`'s eigenvalues, and where it is (stage, iteration) for its errors.
pub(in crate::engine) struct StageIn<'a, V> {
    pub d: &'a crate::model::StageDerivatives,
    /// the curvature term `w·f_zz`, if any
    pub h: Option<&'a crate::model::DynamicsHessian>,
    pub s_next: V,
    pub v_next: &'a [f64],
    pub mu: f64,
    pub regularization: crate::options::Regularization,
    /// record `Q_uu`'s eigenvalues into [`StageOut::quu_eigs`]
    pub record_eigs: bool,
    pub at: (usize, usize),
}

/// Where every stage writes: the step `k_t`, the gain `K_t` (in the form `G`), `v_t`, `S_t`
/// (in the form `S`) and, when recorded, `Q_uu`'s eigenvalues (ascending; empty otherwise).
pub(in crate::engine) struct StageOut<'a, G, S> {
    pub k: &'a mut [f64],
    pub gain: G,
    pub v: &'a mut [f64],
    pub s: S,
    pub quu_eigs: &'a mut [f64],
}

/// What a stage did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(in crate::engine) enum StageOutcome {
    /// `k_t`, `K_t`, `v_t`, `S_t` written, with the stage's terms of the predicted change,
    /// `d1 = k'Q_u` and `d2 = k'Q̃_uu k`; `quu_not_pd`: the unregularized `Q_uu` is not
    /// positive definite (the kernels' own count; the classical stage counts its diagnostics
    /// in [`StageStats`] itself, also when it stops the sweep); `clamped`: the controls the
    /// box QP clamped (the fixed-size kernels' count, likewise); `factored`: `S_t` is held as
    /// its factor `L_t`
    Done {
        d1: f64,
        d2: f64,
        quu_not_pd: bool,
        clamped: usize,
        factored: bool,
    },
    /// `Q̃_uu` is not positive definite (Levenberg-Marquardt: more μ and another sweep; the
    /// kernels: the classical stage decides)
    NotPositiveDefinite,
    /// `Q_uu` has a non-finite entry: the iterates diverged
    NonFinite,
}

/// What one stage contributed to the sweep's totals (also when it stopped the sweep: the
/// trace counts what the stages saw before the stop).
#[derive(Debug, Clone, Copy)]
pub(super) struct StageStats {
    /// `k' Q_u`
    pub d1: f64,
    /// `k' Q̃_uu k` (the matrix the step minimizes)
    pub d2: f64,
    /// 1 if the unregularized `Q_uu` is not positive definite
    pub not_pd: usize,
    /// controls the box QP clamped
    pub clamped: usize,
    /// the smallest eigenvalue of `Q_uu` (NaN unless recorded)
    pub min_eig: f64,
    /// the regularization the stage used (the shift schemes' β; 0 otherwise)
    pub reg_used: f64,
}

impl StageStats {
    /// Nothing yet (the smallest eigenvalue NaN: not recorded).
    pub fn new() -> Self {
        Self {
            d1: 0.0,
            d2: 0.0,
            not_pd: 0,
            clamped: 0,
            min_eig: f64::NAN,
            reg_used: 0.0,
        }
    }
}

/// The control limits' box of a stage's step, `lo = u_lo - ū <= k <= hi = u_hi - ū`, and the
/// box QP that keeps the step in it (its warm start set).
pub(in crate::engine) struct StepBox<'a> {
    pub lo: &'a [f64],
    pub hi: &'a [f64],
    pub qp: &'a mut box_qp::BoxQp,
}

/// Whether `k` lies in the box `[lo, hi]`.
pub(super) fn inside(k: &[f64], lo: &[f64], hi: &[f64]) -> bool {
    k.iter()
        .zip(lo.iter().zip(hi))
        .all(|(k, (l, h))| *l <= *k && *k <= *h)
}
