//! The augmented model: the problem's model with the augmented-Lagrangian terms of its
//! constraints added to the stage and terminal costs (Powell-Hestenes-Rockafellar form),
//!
//! ```text
//!     c̃_t = c_t + sum_i (λ_i h_i + ρ/2 h_i²) + sum_j ψ(g_j, μ_j),
//!     ψ(g, μ) = (max(0, μ + ρ g)² - μ²) / (2ρ),
//! ```
//!
//! and the same at the terminal state; control limits treated this way enter as the
//! inequalities `u_lo - u <= 0`, `u - u_hi <= 0`. Derivatives: `∂ψ/∂z = max(0, μ + ρ g) g_z`,
//! and Gauss-Newton second derivatives `ρ g_z' g_z` where `μ + ρ g > 0` (`ρ h_z' h_z` for the
//! equalities); the constraints' own second derivatives are left out, as in ALTRO.

use super::Multipliers;
use crate::model::{
    ConstraintJacobians, ConstraintSet, ControlBounds, DynamicsHessian, Model, StageDerivatives,
    TerminalDerivatives,
};
use crate::Differentiable;
use faer::MatRef;
use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard};

/// The multipliers and the penalty of one outer iteration, shared by the outer loop (which
/// updates them between inner solves) and the [`Augmented`] model the engine's solver runs on
/// (which reads them): one solver and its buffers serve every outer iteration.
///
/// The model reads them under a read lock, once per stage evaluation; the outer loop writes
/// them only between solves, so the lock is never contended.
#[derive(Debug)]
pub struct AlParams(RwLock<AlTerms>);

/// The values [`AlParams`] shares.
#[derive(Debug, Clone)]
pub struct AlTerms {
    /// `λ`, `μ` of the constraints (and of the limits the augmented Lagrangian treats)
    pub multipliers: Multipliers,
    /// `ρ`
    pub penalty: f64,
}

impl AlParams {
    /// The multipliers `mult` ([`Multipliers::for_problem`] for zeros) and penalty `rho`.
    pub fn new(mult: Multipliers, rho: f64) -> Self {
        Self(RwLock::new(AlTerms {
            multipliers: mult,
            penalty: rho,
        }))
    }
    /// The multipliers and penalty, for reading.
    pub fn read(&self) -> RwLockReadGuard<'_, AlTerms> {
        // a poisoned lock holds values a panicking writer left; the outer loop writes
        // whole updates only, so they are still a consistent set
        self.0.read().unwrap_or_else(|e| e.into_inner())
    }
    /// The multipliers and penalty, for the outer loop's update (between solves).
    pub fn write(&self) -> RwLockWriteGuard<'_, AlTerms> {
        self.0.write().unwrap_or_else(|e| e.into_inner())
    }
}

/// The model `M` with augmented-Lagrangian terms at the multipliers and penalty of
/// [`AlParams`], which may change between solves of one solver. [`crate::solve`] runs one
/// solver on it for every outer iteration of a constrained problem; [`new`](Self::new) is
/// public for running the engine on it directly.
pub struct Augmented<'a, M> {
    pub(super) inner: &'a M,
    pub(super) set: Option<&'a ConstraintSet>,
    /// control limits handled by the augmented Lagrangian (not in the stage QP)
    pub(super) bounds: Option<&'a ControlBounds>,
    pub(super) params: &'a AlParams,
    pub(super) horizon: usize,
}

/// Scratch of [`Augmented`]: the inner model's, the constraint values and Jacobians.
pub struct AugmentedWorkspace<W> {
    inner: W,
    eq: Vec<f64>,
    ineq: Vec<f64>,
    jac: ConstraintJacobians,
}

/// `max(0, μ + ρ g)`: the multiplier estimate of an inequality (the PHR gradient weight).
#[inline]
pub(super) fn weight(g: f64, mu: f64, rho: f64) -> f64 {
    (mu + rho * g).max(0.0)
}

/// `ψ(g, μ) = (max(0, μ + ρ g)² - μ²) / (2ρ)`.
#[inline]
fn psi(g: f64, mu: f64, rho: f64) -> f64 {
    let w = weight(g, mu, rho);
    (w * w - mu * mu) / (2.0 * rho)
}

/// `out += s a' b` for rows of `a` (r×p) and `b` (r×q) as a dense p×q update.
fn add_gram(
    mut out: faer::MatMut<'_, f64>,
    a: MatRef<'_, f64>,
    row: usize,
    b: MatRef<'_, f64>,
    s: f64,
) {
    for j in 0..b.ncols() {
        let bj = b[(row, j)] * s;
        if bj != 0.0 {
            for i in 0..a.ncols() {
                out[(i, j)] += a[(row, i)] * bj;
            }
        }
    }
}

impl<'a, M: Model> Augmented<'a, M> {
    /// The augmented model of `problem`'s constraints (and, for
    /// [`BoundsTreatment::AugmentedLagrangian`](super::BoundsTreatment::AugmentedLagrangian),
    /// its control limits) at the multipliers and penalty `params` holds.
    pub fn new(
        problem: &'a crate::Problem<M>,
        params: &'a AlParams,
        bounds: super::BoundsTreatment,
    ) -> Self {
        Self {
            inner: problem.model(),
            set: problem.constraints(),
            bounds: match bounds {
                super::BoundsTreatment::StageQp | super::BoundsTreatment::Automatic => None,
                // the interior-point method does not run on this model; its limits would be
                // inequalities here as in the augmented Lagrangian
                super::BoundsTreatment::AugmentedLagrangian
                | super::BoundsTreatment::InteriorPoint => problem.bounds(),
            },
            params,
            horizon: problem.horizon(),
        }
    }
}

/// The inequalities of the control limits at stage `t`: `(control i, g, μ, ∂g/∂u_i)` with
/// `g = u_lo - u_i` (`∂g/∂u_i = -1`) and `g = u_i - u_hi` (`+1`) for each finite side.
fn limit_terms<'b>(
    b: &'b ControlBounds,
    t: usize,
    u: &'b [f64],
    mb: &'b [f64],
) -> impl Iterator<Item = (usize, f64, f64, f64)> + 'b {
    (0..u.len()).flat_map(move |i| {
        let (lo, hi) = (b.lo(t)[i], b.hi(t)[i]);
        [
            (lo.is_finite()).then(|| (i, lo - u[i], mb[2 * i], -1.0)),
            (hi.is_finite()).then(|| (i, u[i] - hi, mb[2 * i + 1], 1.0)),
        ]
        .into_iter()
        .flatten()
    })
}

impl<M: Model> Augmented<'_, M> {
    /// The augmented-Lagrangian terms of stage `t` (T: terminal) at `(x, u)`, with the
    /// constraint values left in the workspace.
    fn penalty(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        ws: &mut AugmentedWorkspace<M::Workspace>,
    ) -> f64 {
        let mut total = 0.0;
        let params = self.params.read();
        let (mult, rho) = (&params.multipliers, params.penalty);
        if let Some(set) = self.set {
            let d = set.dims(t);
            let (eq, ineq) = (&mut ws.eq[..d.eq], &mut ws.ineq[..d.ineq]);
            set.constraints().evaluate(set.at(t), x, u, eq, ineq);
            for (h, l) in eq.iter().zip(mult.eq(t)) {
                total += l * h + 0.5 * rho * h * h;
            }
            for (g, m) in ineq.iter().zip(mult.ineq(t)) {
                total += psi(*g, *m, rho);
            }
        }
        if let (Some(b), true) = (self.bounds, t < self.horizon) {
            for (_, g, mu, _) in limit_terms(b, t, u, mult.bounds(t)) {
                total += psi(g, mu, rho);
            }
        }
        total
    }
}

impl<M: Model> Model for Augmented<'_, M> {
    type Workspace = AugmentedWorkspace<M::Workspace>;
    fn nx(&self) -> usize {
        self.inner.nx()
    }
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    fn workspace(&self) -> Self::Workspace {
        let max = self.set.map(|s| s.max_dims()).unwrap_or_default();
        AugmentedWorkspace {
            inner: self.inner.workspace(),
            eq: vec![0.0; max.eq],
            ineq: vec![0.0; max.ineq],
            jac: ConstraintJacobians::new(self.nx(), self.nu(), max),
        }
    }
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) -> f64 {
        let c = self.inner.step(t, x, u, next, &mut ws.inner);
        c + self.penalty(t, x, u, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64 {
        let c = self.inner.terminal_cost(x, &mut ws.inner);
        c + self.penalty(self.horizon, x, &[], ws)
    }
}

impl<M: Differentiable> Augmented<'_, M> {
    /// Adds the gradient and Gauss-Newton Hessian of the penalty at stage `t` to the blocks
    /// `(c_x, c_u, c_xx, c_ux, c_uu)` (`u` blocks absent at the terminal stage).
    fn add_penalty_derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        ws: &mut AugmentedWorkspace<M::Workspace>,
        blocks: &mut PenaltyBlocks<'_>,
    ) {
        let params = self.params.read();
        let (mult, rho) = (&params.multipliers, params.penalty);
        if let Some(set) = self.set {
            let d = set.dims(t);
            if d.eq + d.ineq > 0 {
                let at = set.at(t);
                let (eq, ineq) = (&mut ws.eq[..d.eq], &mut ws.ineq[..d.ineq]);
                set.constraints().evaluate(at, x, u, eq, ineq);
                ws.jac.reset(d);
                set.constraints().jacobians(at, x, u, &mut ws.jac);
                if ws.jac.first_non_finite().is_some() {
                    // reported by the engine as a non-finite c_x, then named by the outer
                    // loop, whatever the multiplier
                    blocks.cx[0] = f64::NAN;
                    return;
                }
                let jac = &ws.jac;
                let rows = (0..d.eq)
                    .map(|r| (true, r, mult.eq(t)[r] + rho * ws.eq[r]))
                    .chain(
                        (0..d.ineq).map(|r| (false, r, weight(ws.ineq[r], mult.ineq(t)[r], rho))),
                    );
                for (is_eq, r, w) in rows {
                    if w == 0.0 && !is_eq {
                        continue;
                    }
                    let (jx, ju) = if is_eq {
                        (jac.eq_x(), jac.eq_u())
                    } else {
                        (jac.ineq_x(), jac.ineq_u())
                    };
                    blocks.add(jx, ju, r, w, rho);
                }
            }
        }
        if let (Some(b), true) = (self.bounds, t < self.horizon) {
            for (i, g, mu, sign) in limit_terms(b, t, u, mult.bounds(t)) {
                let w = weight(g, mu, rho);
                if w > 0.0 {
                    blocks.add_control(i, sign * w, rho);
                }
            }
        }
    }
}

/// The cost blocks the penalty's derivatives are added to.
struct PenaltyBlocks<'a> {
    cx: &'a mut [f64],
    cu: &'a mut [f64],
    cxx: faer::MatMut<'a, f64>,
    cux: Option<faer::MatMut<'a, f64>>,
    cuu: Option<faer::MatMut<'a, f64>>,
}

impl PenaltyBlocks<'_> {
    /// The terms of one constraint row `r` with weight `w`: `c_z += w j_z`, `c_zz += ρ j_z' j_z`.
    fn add(&mut self, jx: MatRef<'_, f64>, ju: MatRef<'_, f64>, r: usize, w: f64, rho: f64) {
        use faer::reborrow::ReborrowMut;
        for (i, c) in self.cx.iter_mut().enumerate() {
            *c += w * jx[(r, i)];
        }
        for (i, c) in self.cu.iter_mut().enumerate() {
            *c += w * ju[(r, i)];
        }
        add_gram(self.cxx.rb_mut(), jx, r, jx, rho);
        if let (Some(cux), Some(cuu)) = (self.cux.as_mut(), self.cuu.as_mut()) {
            add_gram(cux.rb_mut(), ju, r, jx, rho);
            add_gram(cuu.rb_mut(), ju, r, ju, rho);
        }
    }
    /// A limit on control `i`: gradient `w` (signed), curvature `ρ`.
    fn add_control(&mut self, i: usize, w: f64, rho: f64) {
        self.cu[i] += w;
        if let Some(cuu) = self.cuu.as_mut() {
            cuu[(i, i)] += rho;
        }
    }
}

impl<M: Differentiable> Differentiable for Augmented<'_, M> {
    fn prepare_derivatives(&self, xs: &[f64], us: &[f64]) {
        self.inner.prepare_derivatives(xs, us)
    }
    fn prepare_workspace(
        &self,
        ws: &mut Self::Workspace,
        stages: core::ops::Range<usize>,
        dynamics_hessians: bool,
    ) {
        self.inner
            .prepare_workspace(&mut ws.inner, stages, dynamics_hessians)
    }
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.inner.derivatives(t, x, u, out, &mut ws.inner);
        let b = out.blocks_mut();
        let mut blocks = PenaltyBlocks {
            cx: b.cx,
            cu: b.cu,
            cxx: b.cxx,
            cux: Some(b.cux),
            cuu: Some(b.cuu),
        };
        self.add_penalty_derivatives(t, x, u, ws, &mut blocks);
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut Self::Workspace,
    ) {
        self.inner.dynamics_hessian(t, x, u, w, out, &mut ws.inner)
    }
    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.inner.terminal_derivatives(x, out, &mut ws.inner);
        let b = out.blocks_mut();
        let mut none: [f64; 0] = [];
        let mut blocks = PenaltyBlocks {
            cx: b.x,
            cu: &mut none,
            cxx: b.xx,
            cux: None,
            cuu: None,
        };
        self.add_penalty_derivatives(self.horizon, x, &[], ws, &mut blocks);
    }
}
