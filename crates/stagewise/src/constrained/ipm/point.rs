//! The primal-dual point of the interior-point method and its evaluation.
//!
//! Variables, stage-major: states `x_0..x_T` (`x_0` fixed), controls `u_0..u_{T-1}`, the
//! dynamics multipliers `λ_0..λ_T` (`λ_{t+1}` of `f_t(x_t, u_t) - x_{t+1} = 0`), the equality
//! multipliers `ν` of `h_t = 0`, and per inequality row `g_t,i(x_t, u_t) <= 0` a slack
//! `s_i > 0` with `g + s = 0`, the multiplier `y_i` of that equality and the multiplier
//! `z_i > 0` of the slack's bound `s_i >= 0` (IPOPT's `y_d` and `v`: stationarity in `s` is
//! `y = z`, which holds at a solution but not along the way, where `y` moves with the primal
//! step and `z` by its own step size). The inequality rows of a stage are its general
//! constraints `g` first, then one row per finite control limit (`u_i - hi_i <= 0`,
//! `lo_i - u_i <= 0`): those are bounds on the controls, whose only multiplier is `z`
//! (IPOPT's `z_L`, `z_U`), so their `y` is kept equal to `z`.

use crate::error::ModelError;
use crate::model::constraint_set::sides_of;
use crate::model::{ConstraintSet, Model, Problem};

/// One control-limit row of the inequalities: `sign (u_source - limit) <= 0`.
pub(crate) use crate::model::constraint_set::Side as BoundRow;

/// A row's initial slack for the value `g`, pushed inside: `s = max(-g, push max(1, |g|))`
/// (IPOPT's `bound_push`; `warm_start_bound_push` for warm starts).
pub(crate) fn pushed_slack(g: f64, push: f64) -> f64 {
    (-g).max(push * g.abs().max(1.0))
}

/// Where each stage's rows are in the flat vectors of a [`Point`].
#[derive(Debug, Clone)]
pub(crate) struct Layout {
    pub nx: usize,
    pub nu: usize,
    pub horizon: usize,
    /// offsets of the equalities of stage `t` (`T + 2` entries)
    pub eq_off: Vec<usize>,
    /// offsets of the inequality rows (general and limits) of stage `t`
    pub ineq_off: Vec<usize>,
    /// general inequalities of stage `t` (the rows before its limit rows)
    pub general: Vec<usize>,
    /// the limit rows of stage `t`
    pub bound_rows: Vec<Vec<BoundRow>>,
}

impl Layout {
    pub fn new<M: Model>(problem: &Problem<M>) -> Self {
        let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon());
        let set = problem.constraints();
        let (mut eq_off, mut ineq_off) = (vec![0], vec![0]);
        let (mut general, mut bound_rows) = (Vec::new(), Vec::new());
        for t in 0..=horizon {
            let d = set.map(|s| s.dims(t)).unwrap_or_default();
            let rows = match (problem.bounds(), t < horizon) {
                (Some(b), true) => sides_of(b.lo(t), b.hi(t)),
                _ => Vec::new(),
            };
            eq_off.push(eq_off[t] + d.eq);
            ineq_off.push(ineq_off[t] + d.ineq + rows.len());
            general.push(d.ineq);
            bound_rows.push(rows);
        }
        Self {
            nx,
            nu,
            horizon,
            eq_off,
            ineq_off,
            general,
            bound_rows,
        }
    }
    /// Equalities of stage `t`.
    pub fn n_eq(&self, t: usize) -> usize {
        self.eq_off[t + 1] - self.eq_off[t]
    }
    /// Inequality rows of stage `t`.
    pub fn n_ineq(&self, t: usize) -> usize {
        self.ineq_off[t + 1] - self.ineq_off[t]
    }
    /// Controls of stage `t` (none at the terminal stage).
    pub fn nu_at(&self, t: usize) -> usize {
        if t < self.horizon {
            self.nu
        } else {
            0
        }
    }
    pub fn total_eq(&self) -> usize {
        self.eq_off[self.horizon + 1]
    }
    pub fn total_ineq(&self) -> usize {
        self.ineq_off[self.horizon + 1]
    }
}

/// A primal-dual point (see the module's documentation for the layout).
#[derive(Debug, Clone, PartialEq)]
pub struct Point {
    /// `x_0..x_T`, `(T+1)*nx`
    pub states: Vec<f64>,
    /// `u_0..u_{T-1}`, `T*nu`
    pub controls: Vec<f64>,
    /// `λ_0..λ_T`, `(T+1)*nx`
    pub dynamics: Vec<f64>,
    /// `ν` of the equalities, stage by stage
    pub eq: Vec<f64>,
    /// slacks `s > 0` of the inequality rows
    pub slacks: Vec<f64>,
    /// multipliers `z > 0` of the slacks' bounds `s >= 0`
    pub ineq: Vec<f64>,
    /// multipliers `y` of the inequality rows' equalities `g + s = 0` (`= z` on the control
    /// limits' rows)
    pub rows: Vec<f64>,
}

impl Point {
    /// Zeros of every variable of `problem`'s layout.
    pub fn for_problem<M: Model>(problem: &Problem<M>) -> Self {
        Self::zeros(&Layout::new(problem))
    }
    pub(crate) fn zeros(l: &Layout) -> Self {
        Self {
            states: vec![0.0; (l.horizon + 1) * l.nx],
            controls: vec![0.0; l.horizon * l.nu],
            dynamics: vec![0.0; (l.horizon + 1) * l.nx],
            eq: vec![0.0; l.total_eq()],
            slacks: vec![0.0; l.total_ineq()],
            ineq: vec![0.0; l.total_ineq()],
            rows: vec![0.0; l.total_ineq()],
        }
    }
    pub(crate) fn copy_from(&mut self, o: &Point) {
        self.states.copy_from_slice(&o.states);
        self.controls.copy_from_slice(&o.controls);
        self.dynamics.copy_from_slice(&o.dynamics);
        self.eq.copy_from_slice(&o.eq);
        self.slacks.copy_from_slice(&o.slacks);
        self.ineq.copy_from_slice(&o.ineq);
        self.rows.copy_from_slice(&o.rows);
    }
    /// `y = z` on the control limits' rows, which have no multiplier of their own.
    pub(crate) fn limit_rows_follow(&mut self, l: &Layout) {
        for t in 0..=l.horizon {
            let (a, b) = (l.ineq_off[t] + l.general[t], l.ineq_off[t + 1]);
            self.rows[a..b].copy_from_slice(&self.ineq[a..b]);
        }
    }
    /// The dynamics and equality multipliers `λ`, `ν` at zero.
    pub(crate) fn zero_equality_multipliers(&mut self) {
        self.dynamics.fill(0.0);
        self.eq.fill(0.0);
    }
    /// The rows' multipliers restarted: `y = 0` on the general rows (IPOPT's
    /// `constr_mult_init_max = 0`, as the equalities' `ν`), `y = z` on the limits' rows.
    pub(crate) fn restart_rows(&mut self, l: &Layout) {
        self.rows.fill(0.0);
        self.limit_rows_follow(l);
    }
    pub(crate) fn x(&self, l: &Layout, t: usize) -> &[f64] {
        &self.states[t * l.nx..(t + 1) * l.nx]
    }
    pub(crate) fn u(&self, l: &Layout, t: usize) -> &[f64] {
        if t < l.horizon {
            &self.controls[t * l.nu..(t + 1) * l.nu]
        } else {
            &[]
        }
    }
}

/// The values at a point: stage costs, gaps `f_t(x_t, u_t) - x_{t+1}`, `h`, `g` (rows of
/// the layout).
#[derive(Debug, Clone)]
pub(crate) struct Values {
    pub cost: f64,
    pub gaps: Vec<f64>,
    pub eq: Vec<f64>,
    pub ineq: Vec<f64>,
    next: Vec<f64>,
}

impl Values {
    pub fn zeros(l: &Layout) -> Self {
        Self {
            cost: 0.0,
            gaps: vec![0.0; l.horizon * l.nx],
            eq: vec![0.0; l.total_eq()],
            ineq: vec![0.0; l.total_ineq()],
            next: vec![0.0; l.nx],
        }
    }

    /// The residuals `a c(p)` of `v` at `p`: gaps, `h` and `g + s` (stored as `g` against the
    /// point's slacks `base`: `g = a (g_v + s_p) - s_base`). The second-order correction's start.
    pub fn copy_residuals(&mut self, v: &Values, p: &Point, a: f64) {
        self.cost = v.cost;
        for (o, g) in self.gaps.iter_mut().zip(&v.gaps) {
            *o = a * g;
        }
        for (o, h) in self.eq.iter_mut().zip(&v.eq) {
            *o = a * h;
        }
        for (i, o) in self.ineq.iter_mut().enumerate() {
            *o = a * (v.ineq[i] + p.slacks[i]) - p.slacks[i];
        }
    }

    /// `c ← a c + c(trial)`: the second-order correction's update of its residuals, which
    /// are held against the slacks of `base` (see [`copy_residuals`](Self::copy_residuals)).
    pub fn add_residuals(&mut self, v: &Values, trial: &Point, a: f64, base: &Point) {
        for (o, g) in self.gaps.iter_mut().zip(&v.gaps) {
            *o = a * *o + g;
        }
        for (o, h) in self.eq.iter_mut().zip(&v.eq) {
            *o = a * *o + h;
        }
        for (i, o) in self.ineq.iter_mut().enumerate() {
            let r = *o + base.slacks[i];
            *o = a * r + (v.ineq[i] + trial.slacks[i]) - base.slacks[i];
        }
    }

    /// Evaluates the model and the constraints at `p`'s primal variables; a non-finite value is
    /// a typed error naming it.
    pub fn evaluate<M: Model>(
        &mut self,
        problem: &Problem<M>,
        l: &Layout,
        p: &Point,
        ws: &mut M::Workspace,
    ) -> Result<(), ModelError> {
        let model = problem.model();
        let nx = l.nx;
        self.cost = 0.0;
        for t in 0..l.horizon {
            let c = model.step(t, p.x(l, t), p.u(l, t), &mut self.next, ws);
            let what = if !c.is_finite() {
                Some("stage cost")
            } else if self.next.iter().any(|v| !v.is_finite()) {
                Some("next state")
            } else {
                None
            };
            if let Some(what) = what {
                return Err(ModelError::NonFinite { what, stage: t });
            }
            self.cost += c;
            let gaps = &mut self.gaps[t * nx..(t + 1) * nx];
            for ((g, n), x) in gaps.iter_mut().zip(&self.next).zip(p.x(l, t + 1)) {
                *g = n - x;
            }
        }
        let c = model.terminal_cost(p.x(l, l.horizon), ws);
        if !c.is_finite() {
            return Err(ModelError::NonFinite {
                what: "terminal cost",
                stage: l.horizon,
            });
        }
        self.cost += c;
        self.constraints(problem.constraints(), l, p)
    }

    fn constraints(
        &mut self,
        set: Option<&ConstraintSet>,
        l: &Layout,
        p: &Point,
    ) -> Result<(), ModelError> {
        for t in 0..=l.horizon {
            let (e0, e1) = (l.eq_off[t], l.eq_off[t + 1]);
            let i0 = l.ineq_off[t];
            let ng = l.general[t];
            if let Some(set) = set {
                let at = set.at(t);
                set.constraints().evaluate(
                    at,
                    p.x(l, t),
                    p.u(l, t),
                    &mut self.eq[e0..e1],
                    &mut self.ineq[i0..i0 + ng],
                );
                let bad_eq = self.eq[e0..e1].iter().position(|v| !v.is_finite());
                let bad_in = self.ineq[i0..i0 + ng].iter().position(|v| !v.is_finite());
                if let Some((eq, r)) = bad_eq.map(|r| (true, r)).or(bad_in.map(|r| (false, r))) {
                    return Err(ModelError::NonFiniteConstraint {
                        name: set.constraints().name(at, eq, r),
                        what: "value",
                        at: at.to_string(),
                    });
                }
            }
            for (k, b) in l.bound_rows[t].iter().enumerate() {
                self.ineq[i0 + ng + k] = b.sign * (p.u(l, t)[b.source] - b.limit);
            }
        }
        Ok(())
    }
}
