//! Continuous-time models `xdot = g(x, u)` and their exact discretization.
//!
//! A control interval of length `Δt` is split into `N` substeps of `h = Δt / N` (the paper's `dt`
//! inside `Δt`), with the control held constant over the interval (zero-order hold). Each
//! substep is one step of an explicit Runge-Kutta scheme ([`Scheme::Euler`]:
//! `x_{k+1} = x_k + h g(x_k, u)`; [`Scheme::Rk4`]: the classic four-stage rule). The stage map
//! `f(x_0, u) = x_N` is the composition of the N substeps.
//!
//! **Running cost** ([`QuadraticCost`]) `ℓ(x, u) = 1/2 (x-x_f)'Q(x-x_f) + 1/2 u'Ru`, integrated
//! on the same substeps by default ([`CostRule::Substeps`]): `c(x_0, u) = sum_{k<N} h ℓ(x_k, u)`,
//! with `x_k` the state at the start of substep k. [`CostRule::ControlStep`] uses the coarser
//! `c = Δt ℓ(x_0, u)`. Terminal cost `C_T(x) = 1/2 (x-x_f)'Q_f(x-x_f)`.
//!
//! **Derivatives are propagated exactly** through the substeps, not by finite differences.
//! Write `z_k = (x_k, u)` and `D_k = ∂z_{k+1}/∂z_k = [F_x F_u; 0 I]` for the substep map `F`.
//! For an objective `φ_k(z_k) = sum_{j>=k} h ℓ(z_j) + w' x_N` the backward recursion
//!
//! ```text
//!   μ_k = F_x' μ_{k+1} + h ℓ_x,      ν_k = ν_{k+1} + F_u' μ_{k+1} + h ℓ_u,
//!   P_k = D_k' P_{k+1} D_k + Hess_z(μ_{k+1}' F)(z_k) + h ℓ_zz,     M_k = M_{k+1} D_k,
//! ```
//!
//! started from `μ_N = w, ν_N = 0, P_N = 0, M_N = [I 0]`, gives the gradient `(μ_0, ν_0)`, the
//! Hessian `P_0` of `φ_0` and the Jacobian `M_0 = [f_x f_u]` of the stage map. With `w = 0` and
//! the cost on, this yields `c_x, c_u, c_xx, c_ux, c_uu, f_x, f_u`; with the cost off and a given
//! `w`, `P_0` is the contraction `w·f_zz`. Inside one RK substep the same rule is applied to its
//! stages: with stage states `s_i = x + h sum_{j<i} a_ij k_j`, `k_i = g(s_i, u)`, the adjoints
//! `ā_i = h b_i λ + h sum_{l>i} a_li g_x(s_l)' ā_l` and `Z_i = ∂(s_i, u)/∂z`, the substep's
//! weighted Hessian is `sum_i Z_i' Hess(ā_i' g)(s_i, u) Z_i`.
//!
//! **Speed.** For `nx <= 6`, `nu <= 2` the recursion and the rollout's step run in a copy with
//! the sizes and the scheme as constants (`continuous/fixed.rs`: pendulum derivatives 11.5 -> 4.7 us per
//! stage, Test Problem 1 82 -> 19.6 us, results equal to the bit); a model whose Jacobians and
//! weighted Hessian share work overrides
//! [`jacobians_and_weighted_hessian`](ContinuousDynamics::jacobians_and_weighted_hessian).
//! Where the solver will ask for `w·f_zz` (every curvature but Gauss-Newton), the workspace
//! keeps each stage's substep linearizations from the derivatives' pass, and the contraction
//! at the same point runs the backward recursion over them (`SubstepMemo`: pendulum DDP 10.8 ->
//! 9.0 M instructions an iteration, the same results to the bit).

use super::{DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};
use crate::error::ModelError;
use crate::linalg::small::{gemm, gemm_tn, gemv, gemv_t};
use crate::model::Scalar;
use crate::Differentiable;
use faer::{Mat, MatMut};

pub mod ad;
mod fixed;

/// Runs `$fixed!(N, M, N + M, S)` when `$dims = (nx, nu)` is one of the sizes with a
/// fixed-size copy of the substep recursion (`continuous/fixed.rs`: `nx <= 6`, `nu <= 2`), `S`
/// the stage count of `$scheme` (Euler 1, RK4 4); else `$general`.
#[rustfmt::skip]
macro_rules! with_fixed_size {
    ($dims:expr, $scheme:expr, $fixed:ident, $general:expr) => {
        match $dims {
            (1, 1) => with_fixed_size!(@ $scheme, $fixed, 1, 1, 2),
            (2, 1) => with_fixed_size!(@ $scheme, $fixed, 2, 1, 3),
            (3, 1) => with_fixed_size!(@ $scheme, $fixed, 3, 1, 4),
            (4, 1) => with_fixed_size!(@ $scheme, $fixed, 4, 1, 5),
            (5, 1) => with_fixed_size!(@ $scheme, $fixed, 5, 1, 6),
            (6, 1) => with_fixed_size!(@ $scheme, $fixed, 6, 1, 7),
            (1, 2) => with_fixed_size!(@ $scheme, $fixed, 1, 2, 3),
            (2, 2) => with_fixed_size!(@ $scheme, $fixed, 2, 2, 4),
            (3, 2) => with_fixed_size!(@ $scheme, $fixed, 3, 2, 5),
            (4, 2) => with_fixed_size!(@ $scheme, $fixed, 4, 2, 6),
            (5, 2) => with_fixed_size!(@ $scheme, $fixed, 5, 2, 7),
            (6, 2) => with_fixed_size!(@ $scheme, $fixed, 6, 2, 8),
            _ => $general,
        }
    };
    (@ $scheme:expr, $fixed:ident, $n:literal, $m:literal, $p:literal) => {
        match $scheme {
            Scheme::Euler => $fixed!($n, $m, $p, 1),
            Scheme::Rk4 => $fixed!($n, $m, $p, 4),
        }
    };
}

/// A continuous-time model `xdot = g(x, u)`.
///
/// `xdot` is written once, generic over the scalar, so that the same function serves the
/// values and the derivatives: [`jacobians`](Self::jacobians) and
/// [`weighted_hessian`](Self::weighted_hessian) default to forward-mode automatic
/// differentiation of `xdot` (exact; `nx + nu` dual evaluations for the Jacobians,
/// `(nx+nu)(nx+nu+1)/2` hyper-dual ones for the Hessian, per substep, without allocating up to
/// `nx + nu = 32`), and a model may override them with hand-written ones for speed (the
/// built-in problems do). Output buffers arrive zeroed.
///
/// A model that branches on a state (a saturation, a contact) branches on the value part of
/// the scalar, `x[0].re() > 0.0` ([`num_dual::DualStruct::re`]), so that every scalar type takes
/// the same branch.
pub trait ContinuousDynamics: Send + Sync {
    /// State dimension.
    fn nx(&self) -> usize;
    /// Control dimension.
    fn nu(&self) -> usize;
    /// `out = g(x, u)`.
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]);
    /// `gx = ∂g/∂x` (nx×nx), `gu = ∂g/∂u` (nx×nu). Default: dual numbers through `xdot`.
    fn jacobians(&self, x: &[f64], u: &[f64], gx: MatMut<'_, f64>, gu: MatMut<'_, f64>) {
        ad::jacobians(self, x, u, gx, gu)
    }
    /// The Hessian of `w' g(x, u)`: `hxx` (nx×nx), `hux` (nu×nx), `huu` (nu×nu). Default:
    /// hyper-dual numbers through `xdot`.
    fn weighted_hessian(
        &self,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) {
        ad::weighted_hessian(self, x, u, w, (hxx, hux, huu))
    }
    /// [`jacobians`](Self::jacobians) and [`weighted_hessian`](Self::weighted_hessian) at one
    /// point in one call, for a model whose two share work (one `sin_cos`, common
    /// subexpressions); it must write what the two write. The substep recursion calls it where
    /// it needs both at the same point (every stage of an Euler substep, the last stage of an
    /// RK4 one, when the weight is not zero). Default: the two methods.
    #[inline]
    fn jacobians_and_weighted_hessian(
        &self,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        (gx, gu): (MatMut<'_, f64>, MatMut<'_, f64>),
        (hxx, hux, huu): (MatMut<'_, f64>, MatMut<'_, f64>, MatMut<'_, f64>),
    ) {
        self.jacobians(x, u, gx, gu);
        self.weighted_hessian(x, u, w, hxx, hux, huu);
    }
}

/// A running cost `ℓ(τ, x, u)` (τ the time from the start of the horizon, so that references
/// `x_ref(τ)` may vary) and a terminal cost `C_T(x)`, integrated by [`Discretized`] on its
/// substeps. Written once over the scalar; the derivative methods default to automatic
/// differentiation (exact), and [`QuadraticCost`] overrides them.
///
/// `scratch` has at least `nx² + nx + nu` entries, free to overwrite.
pub trait RunningCost: Send + Sync {
    /// `ℓ(τ, x, u)`.
    fn running<D: Scalar>(&self, time: f64, x: &[D], u: &[D]) -> D;
    /// `C_T(x)`.
    fn terminal<D: Scalar>(&self, x: &[D]) -> D;
    /// `(nx, nu)` the cost is defined for, checked by [`Discretized::new`] (`None`: any).
    fn shape(&self) -> Option<(usize, usize)> {
        None
    }
    /// `gx += scale ℓ_x`, `gu += scale ℓ_u` at `(τ, x, u)`.
    fn add_gradient(
        &self,
        time: f64,
        x: &[f64],
        u: &[f64],
        scale: f64,
        gx: &mut [f64],
        gu: &mut [f64],
        scratch: &mut [f64],
    ) {
        let _ = scratch;
        ad::cost_gradient(self, time, x, u, scale, gx, gu)
    }
    /// `h += scale ℓ_zz` for the column-major `(nx+nu)²` Hessian `h` over `z = (x, u)`.
    fn add_hessian(&self, time: f64, x: &[f64], u: &[f64], scale: f64, h: &mut [f64]) {
        ad::cost_hessian(self, time, x, u, scale, h)
    }
    /// `gx = C_T,x`, `hxx = C_T,xx` (both zeroed on entry).
    fn terminal_derivatives(
        &self,
        x: &[f64],
        gx: &mut [f64],
        hxx: MatMut<'_, f64>,
        scratch: &mut [f64],
    ) {
        let _ = scratch;
        ad::terminal(self, x, gx, hxx)
    }
}

/// Explicit Runge-Kutta scheme of each substep.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scheme {
    /// `x_{k+1} = x_k + h g(x_k, u)` (the paper's integrator).
    Euler,
    /// The classic fourth-order Runge-Kutta rule.
    Rk4,
}

pub(crate) struct Tableau {
    pub(crate) stages: usize,
    a: [[f64; 4]; 4],
    b: [f64; 4],
}

const EULER: Tableau = Tableau {
    stages: 1,
    a: [[0.0; 4]; 4],
    b: [1.0, 0.0, 0.0, 0.0],
};

const RK4: Tableau = Tableau {
    stages: 4,
    a: [
        [0.0, 0.0, 0.0, 0.0],
        [0.5, 0.0, 0.0, 0.0],
        [0.0, 0.5, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ],
    b: [1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0],
};

impl Scheme {
    pub(crate) fn tableau(self) -> &'static Tableau {
        match self {
            Scheme::Euler => &EULER,
            Scheme::Rk4 => &RK4,
        }
    }
}

/// How the running cost is integrated over a control interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CostRule {
    /// `sum_{k<N} h ℓ(x_k, u)` over the substeps (default; the paper's integral on its Euler grid).
    Substeps,
    /// `Δt ℓ(x_0, u)`, once per control interval.
    ControlStep,
}

/// `ℓ(x,u) = 1/2 (x-x_f)'Q(x-x_f) + 1/2 u'Ru` and `C_T(x) = 1/2 (x-x_f)'Q_f(x-x_f)`.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticCost {
    q: Mat<f64>,
    r: Mat<f64>,
    qf: Mat<f64>,
    xf: Vec<f64>,
}

impl QuadraticCost {
    /// Checks shapes (Q, Q_f nx×nx, R nu×nu, x_f of length nx) and finiteness.
    pub fn new(q: Mat<f64>, r: Mat<f64>, qf: Mat<f64>, xf: Vec<f64>) -> Result<Self, ModelError> {
        let nx = xf.len();
        let shape = |m: &Mat<f64>| format!("{}x{}", m.nrows(), m.ncols());
        if q.nrows() != nx || q.ncols() != nx {
            return Err(ModelError::Shape {
                what: "Q",
                expected: format!("{nx}x{nx}"),
                got: shape(&q),
            });
        }
        if qf.nrows() != nx || qf.ncols() != nx {
            return Err(ModelError::Shape {
                what: "Q_f",
                expected: format!("{nx}x{nx}"),
                got: shape(&qf),
            });
        }
        if r.nrows() != r.ncols() {
            return Err(ModelError::Shape {
                what: "R",
                expected: "square".into(),
                got: shape(&r),
            });
        }
        for (name, m) in [("Q", &q), ("R", &r), ("Q_f", &qf)] {
            for j in 0..m.ncols() {
                if m.col_as_slice(j).iter().any(|v| !v.is_finite()) {
                    return Err(ModelError::InvalidParameter {
                        name: name.into(),
                        reason: "has a non-finite entry".into(),
                    });
                }
            }
        }
        if xf.iter().any(|v| !v.is_finite()) {
            return Err(ModelError::InvalidParameter {
                name: "x_f".into(),
                reason: "has a non-finite entry".into(),
            });
        }
        Ok(Self { q, r, qf, xf })
    }

    /// `Q = q I`, `R = r I`, `Q_f = qf I`.
    pub fn scaled_identity(
        nu: usize,
        q: f64,
        r: f64,
        qf: f64,
        xf: Vec<f64>,
    ) -> Result<Self, ModelError> {
        let nx = xf.len();
        let diag = |n: usize, s: f64| super::from_fn(n, n, |i, j| if i == j { s } else { 0.0 });
        Self::new(diag(nx, q), diag(nu, r), diag(nx, qf), xf)
    }

    /// `Q`.
    pub fn q(&self) -> &Mat<f64> {
        &self.q
    }
    /// `R`.
    pub fn r(&self) -> &Mat<f64> {
        &self.r
    }
    /// `Q_f`.
    pub fn qf(&self) -> &Mat<f64> {
        &self.qf
    }
    /// `x_f`.
    pub fn xf(&self) -> &[f64] {
        &self.xf
    }

    /// `1/2 (v-s)' M (v-s)`, by columns (faer's indexing checks both indices of every entry,
    /// and this runs in every substep of every rollout).
    #[inline]
    fn quad<D: Scalar>(m: &Mat<f64>, v: &[D], shift: Option<&[f64]>) -> D {
        let n = v.len();
        let mut acc = D::from(0.0);
        for j in 0..n {
            let vj = shift.map_or(v[j], |s| v[j] - s[j]);
            let mut col = D::from(0.0);
            let mj = &m.col_as_slice(j)[..n];
            for i in 0..n {
                let mij = mj[i];
                if mij != 0.0 {
                    let vi = shift.map_or(v[i], |s| v[i] - s[i]);
                    col += vi * mij;
                }
            }
            acc += col * vj;
        }
        acc * 0.5
    }

    /// `ℓ(x, u)`.
    #[inline]
    pub fn running<D: Scalar>(&self, x: &[D], u: &[D]) -> D {
        Self::quad(&self.q, x, Some(&self.xf)) + Self::quad(&self.r, u, None)
    }

    /// `C_T(x)`.
    pub fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        Self::quad(&self.qf, x, Some(&self.xf))
    }
}

/// The hand-written derivatives (constant `Q`, `R`, `Q_f`; the time is not used).
impl RunningCost for QuadraticCost {
    #[inline]
    fn running<D: Scalar>(&self, _time: f64, x: &[D], u: &[D]) -> D {
        QuadraticCost::running(self, x, u)
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        QuadraticCost::terminal(self, x)
    }
    fn shape(&self) -> Option<(usize, usize)> {
        Some((self.xf.len(), self.r.nrows()))
    }
    #[inline(always)]
    fn add_gradient(
        &self,
        _time: f64,
        x: &[f64],
        u: &[f64],
        scale: f64,
        gx: &mut [f64],
        gu: &mut [f64],
        scratch: &mut [f64],
    ) {
        add_cost_gradient(gx, gu, self, x, u, scale, &mut scratch[..x.len()]);
    }
    #[inline(always)]
    fn add_hessian(&self, _time: f64, x: &[f64], u: &[f64], scale: f64, h: &mut [f64]) {
        add_cost_hessian(h, self, scale, x.len(), u.len());
    }
    fn terminal_derivatives(
        &self,
        x: &[f64],
        gx: &mut [f64],
        mut hxx: MatMut<'_, f64>,
        scratch: &mut [f64],
    ) {
        let n = x.len();
        let (dx, tmp) = scratch.split_at_mut(n);
        for (d, (xi, fi)) in dx.iter_mut().zip(x.iter().zip(&self.xf)) {
            *d = xi - fi;
        }
        gemv(gx, qf_slice(&self.qf, tmp, n), dx, n, 1.0, 0.0);
        hxx.copy_from(&self.qf);
    }
}

/// A continuous-time model discretized on `N` substeps per control interval `Δt`, with its
/// quadratic cost integrated on the same grid. Implements [`Model`] and [`Differentiable`]
/// with exactly propagated derivatives (see the module docs), and [`AdModel`](crate::derivatives::AdModel) (the composed map
/// written generically) as the automatic-differentiation reference.
#[derive(Debug, Clone)]
pub struct Discretized<C, L = QuadraticCost> {
    pub(crate) ode: C,
    pub(crate) cost: L,
    control_dt: f64,
    substeps: usize,
    pub(crate) scheme: Scheme,
    rule: CostRule,
}

impl<C: ContinuousDynamics, L: RunningCost> Discretized<C, L> {
    /// `control_dt = Δt > 0`, `substeps = N >= 1` (so `h = Δt/N`), the scheme and the cost rule.
    pub fn new(
        ode: C,
        cost: L,
        control_dt: f64,
        substeps: usize,
        scheme: Scheme,
        rule: CostRule,
    ) -> Result<Self, ModelError> {
        if !(control_dt.is_finite() && control_dt > 0.0) {
            return Err(ModelError::InvalidParameter {
                name: "Dt".into(),
                reason: format!("control interval must be finite and > 0, got {control_dt}"),
            });
        }
        if substeps == 0 {
            return Err(ModelError::InvalidParameter {
                name: "substeps".into(),
                reason: "must be at least 1".into(),
            });
        }
        if let Some((n, m)) = cost.shape().filter(|&s| s != (ode.nx(), ode.nu())) {
            return Err(ModelError::Shape {
                what: "cost",
                expected: format!("nx={}, nu={}", ode.nx(), ode.nu()),
                got: format!("nx={n}, nu={m}"),
            });
        }
        Ok(Self {
            ode,
            cost,
            control_dt,
            substeps,
            scheme,
            rule,
        })
    }

    /// The continuous-time model.
    pub fn ode(&self) -> &C {
        &self.ode
    }
    /// The cost.
    pub fn cost(&self) -> &L {
        &self.cost
    }
    /// `Δt`.
    pub fn control_dt(&self) -> f64 {
        self.control_dt
    }
    /// `N`.
    pub fn substeps(&self) -> usize {
        self.substeps
    }
    /// `h = Δt / N`.
    pub fn substep_dt(&self) -> f64 {
        self.control_dt / self.substeps as f64
    }
    /// `τ_t = t Δt`, the time at the start of stage `t` (the running cost's time argument).
    pub fn start_time(&self, t: usize) -> f64 {
        t as f64 * self.control_dt
    }
    /// The integration scheme.
    pub fn scheme(&self) -> Scheme {
        self.scheme
    }
    /// The cost rule.
    pub fn cost_rule(&self) -> CostRule {
        self.rule
    }

    /// Integrates one control interval; `x` in, `next` out; returns the running cost.
    /// `k` holds `stages*nx` scalars, `s` holds `nx`; `store`, if given, receives
    /// `x_0..x_N` ((N+1)*nx); the cost is 0 unless `with_cost`.
    pub(crate) fn integrate<D: Scalar>(
        &self,
        t0: f64,
        (x, u): (&[D], &[D]),
        next: &mut [D],
        (k, s): (&mut [D], &mut [D]),
        mut store: Option<&mut [D]>,
        with_cost: bool,
    ) -> D {
        let n = self.ode.nx();
        let h = self.substep_dt();
        let tab = self.scheme.tableau();
        next.copy_from_slice(x);
        let mut cost = D::from(0.0);
        for sub in 0..self.substeps {
            if let Some(st) = store.as_deref_mut() {
                st[sub * n..(sub + 1) * n].copy_from_slice(next);
            }
            if with_cost && self.rule == CostRule::Substeps {
                cost += self.cost.running(t0 + sub as f64 * h, next, u) * h;
            }
            for i in 0..tab.stages {
                s.copy_from_slice(next);
                for j in 0..i {
                    let a = tab.a[i][j];
                    if a != 0.0 {
                        for r in 0..n {
                            s[r] += k[j * n + r] * (h * a);
                        }
                    }
                }
                let (_, ki) = k.split_at_mut(i * n);
                self.ode.xdot(s, u, &mut ki[..n]);
            }
            for i in 0..tab.stages {
                for r in 0..n {
                    next[r] += k[i * n + r] * (h * tab.b[i]);
                }
            }
        }
        if let Some(st) = store {
            st[self.substeps * n..].copy_from_slice(next);
        }
        if with_cost && self.rule == CostRule::ControlStep {
            cost = self.cost.running(t0, x, u) * self.control_dt;
        }
        cost
    }

    /// Stage quantities of one substep at `x` (RK stage states, Jacobians, `F_z`, `D`).
    #[inline]
    fn substep_linearize(
        &self,
        (n, m): (usize, usize),
        x: &[f64],
        u: &[f64],
        ws: &mut DiscretizedWorkspace,
    ) {
        let p = n + m;
        let h = self.substep_dt();
        let tab = self.scheme.tableau();
        for i in 0..tab.stages {
            // s_i = x + h sum_j a_ij k_j, and its Jacobian S_i = [I 0] + h sum_j a_ij K_j
            let si = &mut ws.stage_x[i * n..(i + 1) * n];
            si.copy_from_slice(x);
            let (done, rest) = ws.kz.split_at_mut(i * n * p);
            let sz = &mut ws.sz[i * n * p..(i + 1) * n * p];
            identity_top(sz, n, p);
            for j in 0..i {
                let a = tab.a[i][j];
                if a != 0.0 {
                    for r in 0..n {
                        si[r] += h * a * ws.stage_k[j * n + r];
                    }
                    for (dst, src) in sz.iter_mut().zip(&done[j * n * p..(j + 1) * n * p]) {
                        *dst += h * a * src;
                    }
                }
            }
            self.ode.xdot(si, u, &mut ws.stage_k[i * n..(i + 1) * n]);
            let gx = &mut ws.gx[i * n * n..(i + 1) * n * n];
            let gu = &mut ws.gu[i * n * m..(i + 1) * n * m];
            gx.fill(0.0);
            gu.fill(0.0);
            self.ode.jacobians(
                si,
                u,
                MatMut::from_column_major_slice_mut(gx, n, n),
                MatMut::from_column_major_slice_mut(gu, n, m),
            );
            // K_i = g_x S_i + [0 g_u]
            let ki = &mut rest[..n * p];
            gemm(ki, gx, sz, n, n, p, 1.0, 0.0);
            for (dst, src) in ki[n * n..].iter_mut().zip(gu.iter()) {
                *dst += src;
            }
        }
        // F_z = [I 0] + h sum_i b_i K_i ; D = [F_z; 0 I]
        identity_top(&mut ws.fz, n, p);
        for i in 0..tab.stages {
            let b = h * tab.b[i];
            for (dst, src) in ws.fz.iter_mut().zip(&ws.kz[i * n * p..(i + 1) * n * p]) {
                *dst += b * src;
            }
        }
        ws.d.fill(0.0);
        for c in 0..p {
            ws.d[c * p..c * p + n].copy_from_slice(&ws.fz[c * n..(c + 1) * n]);
        }
        for r in n..p {
            ws.d[r * p + r] = 1.0;
        }
    }

    /// Adds the substep's weighted Hessian `Hess_z(λ' F)` into `ws.pn` (p×p), for the substep
    /// linearized last by [`substep_linearize`](Self::substep_linearize).
    #[inline]
    fn substep_weighted_hessian_add(
        &self,
        (n, m): (usize, usize),
        u: &[f64],
        lambda: &[f64],
        ws: &mut DiscretizedWorkspace,
    ) {
        let p = n + m;
        let h = self.substep_dt();
        let tab = self.scheme.tableau();
        // adjoints ā_i, from the last stage back
        for i in (0..tab.stages).rev() {
            let (lo, hi) = ws.abar.split_at_mut((i + 1) * n);
            let ai = &mut lo[i * n..];
            for r in 0..n {
                ai[r] = h * tab.b[i] * lambda[r];
            }
            for l in (i + 1)..tab.stages {
                let a = tab.a[l][i];
                if a != 0.0 {
                    // β_l = g_x(s_l)' ā_l
                    let al = &hi[(l - i - 1) * n..(l - i) * n];
                    gemv_t(
                        &mut ws.beta,
                        &ws.gx[l * n * n..(l + 1) * n * n],
                        al,
                        n,
                        1.0,
                        0.0,
                    );
                    for r in 0..n {
                        ai[r] += h * a * ws.beta[r];
                    }
                }
            }
        }
        for i in 0..tab.stages {
            let ai = &ws.abar[i * n..(i + 1) * n];
            if ai.iter().all(|v| *v == 0.0) {
                continue;
            }
            ws.hxx.fill(0.0);
            ws.hux.fill(0.0);
            ws.huu.fill(0.0);
            self.ode.weighted_hessian(
                &ws.stage_x[i * n..(i + 1) * n],
                u,
                ai,
                MatMut::from_column_major_slice_mut(&mut ws.hxx, n, n),
                MatMut::from_column_major_slice_mut(&mut ws.hux, m, n),
                MatMut::from_column_major_slice_mut(&mut ws.huu, m, m),
            );
            // W = [hxx hux'; hux huu]
            for c in 0..n {
                for r in 0..n {
                    ws.wloc[c * p + r] = ws.hxx[c * n + r];
                }
                for r in 0..m {
                    ws.wloc[c * p + n + r] = ws.hux[c * m + r];
                    ws.wloc[(n + r) * p + c] = ws.hux[c * m + r];
                }
            }
            for c in 0..m {
                for r in 0..m {
                    ws.wloc[(n + c) * p + n + r] = ws.huu[c * m + r];
                }
            }
            if i == 0 {
                // Z_0 = I: the first stage is evaluated at the substep's own state
                for (dst, src) in ws.pn.iter_mut().zip(&ws.wloc) {
                    *dst += src;
                }
            } else {
                // Z_i = [S_i; 0 I]
                ws.zi.fill(0.0);
                for c in 0..p {
                    ws.zi[c * p..c * p + n].copy_from_slice(&ws.sz[i * n * p + c * n..][..n]);
                }
                for r in n..p {
                    ws.zi[r * p + r] = 1.0;
                }
                gemm(&mut ws.tmp, &ws.wloc, &ws.zi, p, p, p, 1.0, 0.0);
                gemm_tn(&mut ws.pn, &ws.zi, &ws.tmp, p, p, p, 1.0, 1.0);
            }
        }
    }

    /// The backward recursion of the module docs, after a forward pass stored `x_0..x_N` in
    /// `ws.xs`. Leaves `(μ_0, ν_0)` in `ws.mu, ws.nu`, `P_0` in `ws.p` and, if `jacobian`,
    /// `M_0` in `ws.m`.
    fn backward(
        &self,
        t0: f64,
        u: &[f64],
        w: Option<&[f64]>,
        with_cost: bool,
        jacobian: bool,
        memo: Option<&mut [f64]>,
        ws: &mut DiscretizedWorkspace,
    ) {
        let dims = (self.ode.nx(), self.ode.nu());
        macro_rules! fixed {
            ($n:literal, $m:literal, $p:literal, $s:literal) => {
                self.backward_fixed::<$n, $m, $p, $s>(t0, u, w, with_cost, jacobian, memo, ws)
            };
        }
        with_fixed_size!(
            dims,
            self.scheme,
            fixed,
            self.backward_in(dims, t0, u, w, with_cost, jacobian, ws)
        )
    }

    fn backward_in(
        &self,
        (n, m): (usize, usize),
        t0: f64,
        u: &[f64],
        w: Option<&[f64]>,
        with_cost: bool,
        jacobian: bool,
        ws: &mut DiscretizedWorkspace,
    ) {
        let p = n + m;
        let h = self.substep_dt();
        let substep_cost = with_cost && self.rule == CostRule::Substeps;
        match w {
            Some(w) => ws.mu.copy_from_slice(w),
            None => ws.mu.fill(0.0),
        }
        ws.nu.fill(0.0);
        ws.p.fill(0.0);
        if jacobian {
            identity_top(&mut ws.m, n, p);
        }
        for k in (0..self.substeps).rev() {
            ws.xk.copy_from_slice(&ws.xs[k * n..(k + 1) * n]);
            let xk = std::mem::take(&mut ws.xk);
            self.substep_linearize((n, m), &xk, u, ws);
            // P_k = D' P D + Hess(μ' F) + h ℓ_zz
            gemm(&mut ws.tmp, &ws.p, &ws.d, p, p, p, 1.0, 0.0);
            gemm_tn(&mut ws.pn, &ws.d, &ws.tmp, p, p, p, 1.0, 0.0);
            if ws.mu.iter().any(|v| *v != 0.0) {
                let mu = std::mem::take(&mut ws.mu);
                self.substep_weighted_hessian_add((n, m), u, &mu, ws);
                ws.mu = mu;
            }
            if substep_cost {
                self.cost
                    .add_hessian(t0 + k as f64 * h, &xk, u, h, &mut ws.pn);
            }
            std::mem::swap(&mut ws.p, &mut ws.pn);
            // ν += F_u' μ + h R u ; μ = F_x' μ + h Q (x_k - x_f)
            gemv_t(&mut ws.nu, &ws.fz[n * n..], &ws.mu, n, 1.0, 1.0);
            gemv_t(&mut ws.mun, &ws.fz[..n * n], &ws.mu, n, 1.0, 0.0);
            std::mem::swap(&mut ws.mu, &mut ws.mun);
            if substep_cost {
                let time = t0 + k as f64 * h;
                self.cost.add_gradient(
                    time,
                    &xk,
                    u,
                    h,
                    &mut ws.mu,
                    &mut ws.nu,
                    &mut ws.cost_scratch,
                );
            }
            if jacobian {
                gemm(&mut ws.mn, &ws.m, &ws.d, n, p, p, 1.0, 0.0);
                std::mem::swap(&mut ws.m, &mut ws.mn);
            }
            ws.xk = xk;
        }
        if with_cost && self.rule == CostRule::ControlStep {
            let dt = self.control_dt;
            ws.xk.copy_from_slice(&ws.xs[..n]);
            self.cost.add_hessian(t0, &ws.xk, u, dt, &mut ws.p);
            self.cost.add_gradient(
                t0,
                &ws.xk,
                u,
                dt,
                &mut ws.mu,
                &mut ws.nu,
                &mut ws.cost_scratch,
            );
        }
    }

    /// The forward pass of [`Differentiable::derivatives`]: `x_0..x_N` into `ws.xs` (the cost
    /// is not needed there).
    fn forward_store(&self, t0: f64, x: &[f64], u: &[f64], ws: &mut DiscretizedWorkspace) {
        macro_rules! fixed {
            ($n:literal, $m:literal, $p:literal, $s:literal) => {{
                let (next, xs) = (&mut ws.next, Some(&mut ws.xs[..]));
                self.integrate_fixed::<$n, $s>(t0, (x, u), next, xs, false);
            }};
        }
        let dims = (self.ode.nx(), self.ode.nu());
        with_fixed_size!(dims, self.scheme, fixed, {
            let mut next = std::mem::take(&mut ws.next);
            let mut xs = std::mem::take(&mut ws.xs);
            let ks = (&mut ws.stage_k[..], &mut ws.s[..]);
            self.integrate(t0, (x, u), &mut next, ks, Some(&mut xs), false);
            ws.next = next;
            ws.xs = xs;
        })
    }
}

#[inline(always)]
fn identity_top(a: &mut [f64], n: usize, p: usize) {
    a[..n * p].fill(0.0);
    for r in 0..n {
        a[r * n + r] = 1.0;
    }
}

#[inline(always)]
fn add_cost_hessian(pmat: &mut [f64], cost: &QuadraticCost, scale: f64, n: usize, m: usize) {
    let p = n + m;
    // by column slices: faer's indexing checks both indices of every entry, and this runs in
    // every substep
    for c in 0..n {
        let (dst, q) = (&mut pmat[c * p..c * p + n], cost.q.col_as_slice(c));
        for (d, q) in dst.iter_mut().zip(q) {
            *d += scale * q;
        }
    }
    for c in 0..m {
        let (dst, r) = (
            &mut pmat[(n + c) * p + n..(n + c) * p + p],
            cost.r.col_as_slice(c),
        );
        for (d, r) in dst.iter_mut().zip(r) {
            *d += scale * r;
        }
    }
}

#[inline(always)]
fn add_cost_gradient(
    mu: &mut [f64],
    nu: &mut [f64],
    cost: &QuadraticCost,
    x: &[f64],
    u: &[f64],
    scale: f64,
    dx: &mut [f64],
) {
    for (d, (xi, fi)) in dx.iter_mut().zip(x.iter().zip(&cost.xf)) {
        *d = xi - fi;
    }
    for (c, dxc) in dx.iter().enumerate() {
        for (m, q) in mu.iter_mut().zip(cost.q.col_as_slice(c)) {
            *m += scale * q * dxc;
        }
    }
    for (c, uc) in u.iter().enumerate() {
        for (v, r) in nu.iter_mut().zip(cost.r.col_as_slice(c)) {
            *v += scale * r * uc;
        }
    }
}

/// Scratch of a [`Discretized`] model: the substep states and the propagated matrices.
#[derive(Debug, Clone)]
pub struct DiscretizedWorkspace {
    xs: Vec<f64>,
    next: Vec<f64>,
    xk: Vec<f64>,
    s: Vec<f64>,
    stage_k: Vec<f64>,
    stage_x: Vec<f64>,
    gx: Vec<f64>,
    gu: Vec<f64>,
    kz: Vec<f64>,
    sz: Vec<f64>,
    fz: Vec<f64>,
    d: Vec<f64>,
    abar: Vec<f64>,
    beta: Vec<f64>,
    hxx: Vec<f64>,
    hux: Vec<f64>,
    huu: Vec<f64>,
    wloc: Vec<f64>,
    zi: Vec<f64>,
    tmp: Vec<f64>,
    p: Vec<f64>,
    pn: Vec<f64>,
    mu: Vec<f64>,
    mun: Vec<f64>,
    nu: Vec<f64>,
    m: Vec<f64>,
    mn: Vec<f64>,
    /// the running cost's scratch (nx² + nx + nu)
    cost_scratch: Vec<f64>,
    /// the substep linearizations of the stages whose derivatives were taken with this
    /// workspace, for the contraction `w·f_zz` at the same points
    memo: SubstepMemo,
}

/// The substep linearizations (RK stage states, `F_z`, and with RK4 `g_z`, `S_i`) of each
/// stage's last [`Differentiable::derivatives`] call in one workspace, at the fixed sizes
/// (`continuous/fixed.rs`), with the point `(x, u)` they belong to. A later
/// [`Differentiable::dynamics_hessian`] of the same stage at the same point (bit for bit)
/// runs the backward recursion over them instead of integrating and linearizing the
/// substeps again: DDP asks for `w·f_zz` at every sweep of an iteration, its inertia retries
/// included, at the point of the iteration's derivatives. The memo of a stage is a function
/// of `(t, x, u)` alone (for the model whose workspace it is, as [`Model::workspace`] makes
/// one per model), so a hit gives the recomputed result.
///
/// Kept only in a workspace prepared for dynamics Hessians
/// ([`Differentiable::prepare_workspace`]: iLQR's keeps none), for the stages it was
/// prepared for (all, or a thread's chunk) as far as [`MEMO_BYTES`] holds them; the slots are
/// allocated there, so the iterations allocate nothing.
#[derive(Debug, Clone, Default)]
struct SubstepMemo {
    /// the stage of the first slot
    first: usize,
    stages: Vec<StageMemo>,
}

/// The most bytes of substep linearizations one workspace keeps (the pendulum's 50 stages of
/// 100 Euler substeps take 0.3 MB, the cart-pole's 30 of 100 0.6 MB; Test Problem 1's 2500
/// of 1000 would take 60 MB: it keeps its first 699 stages).
const MEMO_BYTES: usize = 16 << 20;

#[derive(Debug, Clone, Default)]
struct StageMemo {
    /// `(x, u)` of the stored linearizations; empty: none
    point: Vec<f64>,
    /// `substeps` linearizations of `fixed::memo_len` values each
    lin: Vec<f64>,
}

impl SubstepMemo {
    /// Slots for the stages `stages` (the first of them, as many as [`MEMO_BYTES`] holds) of
    /// `len` values each, for points of `dim = nx + nu` values.
    fn reserve(&mut self, stages: core::ops::Range<usize>, len: usize, dim: usize) {
        let count = stages.len().min(MEMO_BYTES / 8 / len.max(1));
        self.first = stages.start;
        self.stages.clear();
        self.stages.resize_with(count, || StageMemo {
            point: Vec::with_capacity(dim),
            lin: vec![0.0; len],
        });
    }

    /// Stage `t`'s slot, if it has one.
    fn slot(&self, t: usize) -> Option<&StageMemo> {
        self.stages.get(t.checked_sub(self.first)?)
    }

    /// Whether stage `t`'s linearizations of `len` values each are kept.
    fn keeps(&self, t: usize, len: usize) -> bool {
        self.slot(t).is_some_and(|s| s.lin.len() == len)
    }

    /// Stage `t`'s linearization buffer (a kept stage's), taken out for the derivatives to
    /// fill (its point cleared until [`put`](Self::put) returns it).
    fn take(&mut self, t: usize) -> Vec<f64> {
        let slot = &mut self.stages[t - self.first];
        slot.point.clear();
        std::mem::take(&mut slot.lin)
    }

    /// Returns stage `t`'s buffer, filled at `(x, u)`.
    fn put(&mut self, t: usize, lin: Vec<f64>, (x, u): (&[f64], &[f64])) {
        let slot = &mut self.stages[t - self.first];
        slot.lin = lin;
        slot.point.extend_from_slice(x);
        slot.point.extend_from_slice(u);
    }

    /// Stage `t`'s linearizations if they were taken at `(x, u)`, bit for bit.
    fn get(&self, t: usize, (x, u): (&[f64], &[f64])) -> Option<&[f64]> {
        let slot = self.slot(t)?;
        let same = slot.point.len() == x.len() + u.len()
            && slot
                .point
                .iter()
                .zip(x.iter().chain(u))
                .all(|(a, b)| a.to_bits() == b.to_bits());
        same.then_some(&slot.lin[..])
    }
}

impl<C: ContinuousDynamics, L: RunningCost> Model for Discretized<C, L> {
    type Workspace = DiscretizedWorkspace;

    fn nx(&self) -> usize {
        self.ode.nx()
    }
    fn nu(&self) -> usize {
        self.ode.nu()
    }

    fn workspace(&self) -> DiscretizedWorkspace {
        let (n, m) = (self.ode.nx(), self.ode.nu());
        let p = n + m;
        let st = self.scheme.tableau().stages;
        DiscretizedWorkspace {
            xs: vec![0.0; (self.substeps + 1) * n],
            next: vec![0.0; n],
            xk: vec![0.0; n],
            s: vec![0.0; n],
            stage_k: vec![0.0; st * n],
            stage_x: vec![0.0; st * n],
            gx: vec![0.0; st * n * n],
            gu: vec![0.0; st * n * m],
            kz: vec![0.0; st * n * p],
            sz: vec![0.0; st * n * p],
            fz: vec![0.0; n * p],
            d: vec![0.0; p * p],
            abar: vec![0.0; st * n],
            beta: vec![0.0; n],
            hxx: vec![0.0; n * n],
            hux: vec![0.0; m * n],
            huu: vec![0.0; m * m],
            wloc: vec![0.0; p * p],
            zi: vec![0.0; p * p],
            tmp: vec![0.0; p * p],
            p: vec![0.0; p * p],
            pn: vec![0.0; p * p],
            mu: vec![0.0; n],
            mun: vec![0.0; n],
            nu: vec![0.0; m],
            m: vec![0.0; n * p],
            mn: vec![0.0; n * p],
            cost_scratch: vec![0.0; n * n + p],
            memo: SubstepMemo::default(),
        }
    }

    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut DiscretizedWorkspace,
    ) -> f64 {
        self.interval(t, (x, u), next, ws, true)
    }

    fn terminal_cost(&self, x: &[f64], _ws: &mut DiscretizedWorkspace) -> f64 {
        self.cost.terminal(x)
    }

    /// As [`step`](Model::step) without the running cost's quadrature (a quarter of a
    /// closed-loop simulation of the pendulum and the cart-pole, measured by `perf` on the
    /// report's Monte Carlo runs).
    fn next_state(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut DiscretizedWorkspace,
    ) {
        self.interval(t, (x, u), next, ws, false);
    }
}

impl<C: ContinuousDynamics, L: RunningCost> Discretized<C, L> {
    /// The control interval `t`'s substeps from `x` under `u` into `next` (the fixed-size
    /// recursion where the sizes allow), with the running cost's quadrature when `with_cost`
    /// (else 0): [`Model::step`] and [`Model::next_state`].
    fn interval(
        &self,
        t: usize,
        (x, u): (&[f64], &[f64]),
        next: &mut [f64],
        ws: &mut DiscretizedWorkspace,
        with_cost: bool,
    ) -> f64 {
        let t0 = self.start_time(t);
        macro_rules! fixed {
            ($n:literal, $m:literal, $p:literal, $s:literal) => {
                self.integrate_fixed::<$n, $s>(t0, (x, u), next, None, with_cost)
            };
        }
        let dims = (self.ode.nx(), self.ode.nu());
        with_fixed_size!(
            dims,
            self.scheme,
            fixed,
            self.integrate(
                t0,
                (x, u),
                next,
                (&mut ws.stage_k, &mut ws.s),
                None,
                with_cost
            )
        )
    }
}

impl<C: ContinuousDynamics, L: RunningCost> Discretized<C, L> {
    /// Values of a stage's [`SubstepMemo`] at the fixed sizes, `None` for the general code
    /// (which keeps none).
    fn memo_len(&self) -> Option<usize> {
        macro_rules! fixed {
            ($n:literal, $m:literal, $p:literal, $s:literal) => {
                Some(self.substeps * fixed::memo_len::<$n, $m, $p, $s>())
            };
        }
        with_fixed_size!((self.ode.nx(), self.ode.nu()), self.scheme, fixed, None)
    }

    /// `w·f_zz` into `ws.p` from the memo of stage `t` if its derivatives were taken at
    /// `(x, u)`; `false` (nothing done) otherwise.
    fn hessian_from_memo(
        &self,
        t: usize,
        point: (&[f64], &[f64]),
        w: &[f64],
        ws: &mut DiscretizedWorkspace,
    ) -> bool {
        let memo = std::mem::take(&mut ws.memo);
        let hit = match memo.get(t, point) {
            Some(lin) => {
                macro_rules! fixed {
                    ($n:literal, $m:literal, $p:literal, $s:literal) => {{
                        self.hessian_from_memo_fixed::<$n, $m, $p, $s>(point.1, w, lin, ws);
                        true
                    }};
                }
                with_fixed_size!((self.ode.nx(), self.ode.nu()), self.scheme, fixed, false)
            }
            None => false,
        };
        ws.memo = memo;
        hit
    }
}

impl<C: ContinuousDynamics, L: RunningCost> Differentiable for Discretized<C, L> {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut DiscretizedWorkspace,
    ) {
        let (n, m) = (self.ode.nx(), self.ode.nu());
        let t0 = self.start_time(t);
        self.forward_store(t0, x, u, ws);
        match self.memo_len().filter(|&len| ws.memo.keeps(t, len)) {
            Some(_) => {
                let mut lin = ws.memo.take(t);
                self.backward(t0, u, None, true, true, Some(&mut lin), ws);
                ws.memo.put(t, lin, (x, u));
            }
            None => self.backward(t0, u, None, true, true, None, ws),
        }
        let mut out = out.blocks_mut();
        for c in 0..n {
            super::col_slice_mut(&mut out.fx, c).copy_from_slice(&ws.m[c * n..(c + 1) * n]);
        }
        for c in 0..m {
            super::col_slice_mut(&mut out.fu, c)
                .copy_from_slice(&ws.m[(n + c) * n..(n + c + 1) * n]);
        }
        split_hessian(&ws.p, n, m, out.cxx, out.cux, out.cuu);
        out.cx.copy_from_slice(&ws.mu);
        out.cu.copy_from_slice(&ws.nu);
    }

    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut DiscretizedWorkspace,
    ) {
        let out = out.blocks_mut();
        let (n, m) = (self.ode.nx(), self.ode.nu());
        if !self.hessian_from_memo(t, (x, u), w, ws) {
            let t0 = self.start_time(t);
            self.forward_store(t0, x, u, ws);
            self.backward(t0, u, Some(w), false, false, None, ws);
        }
        split_hessian(&ws.p, n, m, out.xx, out.ux, out.uu);
    }

    /// With dynamics Hessians to come, the slots of the substep memo (module docs), at the
    /// fixed sizes.
    fn prepare_workspace(
        &self,
        ws: &mut DiscretizedWorkspace,
        stages: core::ops::Range<usize>,
        dynamics_hessians: bool,
    ) {
        if let Some(len) = self.memo_len().filter(|_| dynamics_hessians) {
            ws.memo.reserve(stages, len, self.ode.nx() + self.ode.nu());
        }
    }

    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut DiscretizedWorkspace,
    ) {
        let out = out.blocks_mut();
        self.cost
            .terminal_derivatives(x, out.x, out.xx, &mut ws.cost_scratch);
    }
}

/// The blocks `xx` (n×n), `ux` (m×n), `uu` (m×m) of the column-major `(n+m)×(n+m)` Hessian `h`
/// over `z = (x, u)`.
fn split_hessian(
    h: &[f64],
    n: usize,
    m: usize,
    mut xx: MatMut<'_, f64>,
    mut ux: MatMut<'_, f64>,
    mut uu: MatMut<'_, f64>,
) {
    use super::col_slice_mut;
    let p = n + m;
    for c in 0..n {
        col_slice_mut(&mut xx, c).copy_from_slice(&h[c * p..c * p + n]);
        col_slice_mut(&mut ux, c).copy_from_slice(&h[c * p + n..(c + 1) * p]);
    }
    for c in 0..m {
        col_slice_mut(&mut uu, c).copy_from_slice(&h[(n + c) * p + n..(n + c + 1) * p]);
    }
}

/// Copies `qf` into a column-major scratch slice (`tmp` has at least n*n entries when
/// p*p >= n*n, which holds since p = n + nu).
fn qf_slice<'a>(qf: &Mat<f64>, tmp: &'a mut [f64], n: usize) -> &'a [f64] {
    for c in 0..n {
        tmp[c * n..(c + 1) * n].copy_from_slice(qf.col_as_slice(c));
    }
    &tmp[..n * n]
}
