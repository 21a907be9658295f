//! The KKT error of the barrier problem at a point (IPOPT's optimality error, eq. (5) of
//! Wächter and Biegler 2006):
//!
//! ```text
//!   E_μ = max( ||∇L||_∞ / s_d,  ||(gaps, h, g + s)||_∞,  ||S z - μ e||_∞ / s_c ),
//!   s_d = max(100, (||λ||_1 + ||ν||_1 + ||y||_1 + ||z||_1) / (#λ + #ν + #y + #z)) / 100,
//!   s_c = max(100, ||z||_1 / #z) / 100,
//!   ∇_u L_t = c_u + f_u'λ_{t+1} + h_u'ν_t + g_u'y_t,
//!   ∇_x L_t = c_x + f_x'λ_{t+1} + h_x'ν_t + g_x'y_t - λ_t   (t >= 1; x_0 is fixed),
//!   ∇_s L   = y - z   (the general rows; on the control limits' rows y is z).
//! ```
//!
//! `y` counts only the general rows in `s_d` (the limits' rows have `z` alone, IPOPT's bound
//! multipliers).

use super::linearize::{add_transpose_times, StageLin};
use super::point::{Layout, Point, Values};

/// The parts of the KKT error at one point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct KktError {
    /// `||(gaps, h, g + s)||_∞`
    pub inf_pr: f64,
    /// `||∇L||_∞` (unscaled)
    pub inf_du: f64,
    /// `max_i s_i z_i` (unscaled, at μ = 0)
    pub compl: f64,
    /// `max_i |s_i z_i - μ|` at the barrier parameter asked for
    pub compl_mu: f64,
    /// the dual infeasibility's scaling `s_d`
    pub s_d: f64,
    /// the complementarity's scaling `s_c`
    pub s_c: f64,
}

impl KktError {
    /// `E_μ` with the complementarity at `μ` (`compl_mu`), or at 0.
    pub fn scaled(&self, at_mu: bool) -> f64 {
        let c = if at_mu { self.compl_mu } else { self.compl };
        (self.inf_du / self.s_d).max(self.inf_pr).max(c / self.s_c)
    }

    /// Each part at most `tol` (scaled as in [`scaled`](Self::scaled), the primal one
    /// unscaled).
    pub fn within(&self, tol: f64) -> bool {
        self.inf_du / self.s_d <= tol && self.inf_pr <= tol && self.compl / self.s_c <= tol
    }
}

/// The KKT error at `p` with values `v` and the linearization `lin` at `p`; `grad` receives
/// the Lagrangian's gradient, `(T+1)*nx + T*nu` (states then controls).
pub(crate) fn kkt_error(
    (l, lin, p, v): (&Layout, &[StageLin], &Point, &Values),
    mu: f64,
    grad: &mut [f64],
) -> KktError {
    let nx = l.nx;
    let (gx_part, gu_part) = grad.split_at_mut((l.horizon + 1) * nx);
    let mut inf_du = 0.0f64;
    for t in 0..=l.horizon {
        let s = &lin[t];
        let (nu, ne0, ne1, ni0, ni1) = (
            l.nu_at(t),
            l.eq_off[t],
            l.eq_off[t + 1],
            l.ineq_off[t],
            l.ineq_off[t + 1],
        );
        let gx = &mut gx_part[t * nx..(t + 1) * nx];
        gx.copy_from_slice(&s.cx);
        add_transpose_times(gx, &s.ex, &p.eq[ne0..ne1]);
        add_transpose_times(gx, &s.gx, &p.rows[ni0..ni1]);
        for (g, lam) in gx.iter_mut().zip(&p.dynamics[t * nx..(t + 1) * nx]) {
            *g -= lam;
        }
        if t < l.horizon {
            let next = &p.dynamics[(t + 1) * nx..(t + 2) * nx];
            add_transpose_times(gx, &s.a, next);
            let gu = &mut gu_part[t * nu..(t + 1) * nu];
            gu.copy_from_slice(&s.cu);
            add_transpose_times(gu, &s.b, next);
            add_transpose_times(gu, &s.eu, &p.eq[ne0..ne1]);
            add_transpose_times(gu, &s.gu, &p.rows[ni0..ni1]);
            inf_du = gu.iter().fold(inf_du, |m, g| m.max(g.abs()));
        }
        if t > 0 {
            inf_du = gx.iter().fold(inf_du, |m, g| m.max(g.abs()));
        } else {
            gx.fill(0.0);
        }
        let general = ni0..ni0 + l.general[t];
        for (y, z) in p.rows[general.clone()].iter().zip(&p.ineq[general]) {
            inf_du = inf_du.max((y - z).abs());
        }
    }
    let mut inf_pr = v
        .gaps
        .iter()
        .chain(&v.eq)
        .fold(0.0f64, |m, g| m.max(g.abs()));
    let (mut compl, mut compl_mu) = (0.0f64, 0.0f64);
    for i in 0..l.total_ineq() {
        inf_pr = inf_pr.max((v.ineq[i] + p.slacks[i]).abs());
        let sz = p.slacks[i] * p.ineq[i];
        compl = compl.max(sz);
        compl_mu = compl_mu.max((sz - mu).abs());
    }
    let l1 = |v: &[f64]| v.iter().map(|x| x.abs()).sum::<f64>();
    let (mut y1, mut ny) = (0.0, 0);
    for t in 0..=l.horizon {
        let i0 = l.ineq_off[t];
        y1 += l1(&p.rows[i0..i0 + l.general[t]]);
        ny += l.general[t];
    }
    let n_mult = (p.dynamics.len() + p.eq.len() + ny + p.ineq.len()).max(1) as f64;
    let s_max = 100.0;
    let s_d = (l1(&p.dynamics) + l1(&p.eq) + y1 + l1(&p.ineq)) / n_mult;
    let s_c = l1(&p.ineq) / (p.ineq.len().max(1) as f64);
    KktError {
        inf_pr,
        inf_du,
        compl,
        compl_mu,
        s_d: s_d.max(s_max) / s_max,
        s_c: s_c.max(s_max) / s_max,
    }
}

/// `θ = ||(gaps, h, g + s)||_1`.
pub(crate) fn theta(p: &Point, v: &Values) -> f64 {
    let mut t: f64 = v.gaps.iter().chain(&v.eq).map(|g| g.abs()).sum();
    for (g, s) in v.ineq.iter().zip(&p.slacks) {
        t += (g + s).abs();
    }
    t
}

/// `φ = J - μ Σ ln s`.
pub(crate) fn barrier_objective(p: &Point, v: &Values, mu: f64) -> f64 {
    v.cost - mu * p.slacks.iter().map(|s| s.ln()).sum::<f64>()
}

/// The largest violation of the actual constraints: `max |gap|, |h|, max(g, 0)`.
pub(crate) fn violation(v: &Values) -> f64 {
    let eq = v
        .gaps
        .iter()
        .chain(&v.eq)
        .fold(0.0f64, |m, g| m.max(g.abs()));
    v.ineq.iter().fold(eq, |m, g| m.max(*g))
}
