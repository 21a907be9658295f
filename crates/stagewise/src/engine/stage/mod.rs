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
//! * `fixed_size.rs`: the same equations in fixed-size code (`nx <= 16`, `nu <= 8`);
//! * `classical.rs`: the general stage, with the diagnostics and every regularization
//!   (`regularization.rs`), and the box-limited stage QP (`box_qp.rs`) when the step leaves
//!   the control limits.
//!
//! Each reports a [`StageOutcome`]; `value.rs` says in which form `S_t` is held.

pub(super) mod box_qp;
pub(super) mod classical;
pub(super) mod fixed_size;
pub(super) mod regularization;
pub(super) mod square_root;
pub(super) mod value;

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

/// How a stage ended.
pub(super) enum StageOutcome {
    /// the step, gain and value function written
    Done,
    /// Levenberg-Marquardt: `Q̃_uu` not positive definite (more μ and another sweep)
    NotPositiveDefinite,
    /// `Q_uu` has a non-finite entry: the iterates diverged
    NonFinite,
}

/// Whether `k` lies in the box `[lo, hi]`.
pub(super) fn inside(k: &[f64], lo: &[f64], hi: &[f64]) -> bool {
    k.iter()
        .zip(lo.iter().zip(hi))
        .all(|(k, (l, h))| *l <= *k && *k <= *h)
}
