//! Multiple shooting: an iterate whose states need not satisfy the dynamics.
//!
//! [`Solver::set_trajectory`] takes a state trajectory `x̄` and controls `ū` as they are; the
//! gaps
//!
//! ```text
//! d_{-1} = x_0 - x̄_0,    d_t = f(x̄_t, ū_t) - x̄_{t+1}    (t = 0..T-1)
//! ```
//!
//! enter the stage QP as affine terms of the linearized dynamics, `δx_{t+1} = f_x δx_t + f_u δu_t
//! + d_t`, `δx_0 = d_{-1}` (Mastalli et al., "Crocoddyl", ICRA 2020, FDDP). In the backward
//! sweep the value function of stage `t+1` is expanded at `f(x̄_t, ū_t) = x̄_{t+1} + d_t`
//! instead of `x̄_{t+1}`:
//!
//! ```text
//! Q_x = c_x + f_x' (v_{t+1} + S_{t+1} d_t),   Q_u = c_u + f_u' (v_{t+1} + S_{t+1} d_t)
//! ```
//!
//! (the DDP weights `w = v_{t+1} + S_{t+1} d_t` too), and the QP's change of `J` at the full
//! step gains `sum_t (v_{t+1}' d_t + d_t' S_{t+1} d_t / 2) + v_0' d_{-1} + d_{-1}' S_0 d_{-1} / 2`.
//! The forward pass with step `a` closes the gaps by `a`:
//!
//! ```text
//! x̂_0 = x_0 - (1 - a) d_{-1},   x̂_{t+1} = f(x̂_t, û_t) - (1 - a) d_t
//! ```
//!
//! (the linear propagation adds `a d_t`), so that `a = 1` closes every gap exactly and the
//! iterate is a rollout again. The line search judges the merit `φ = J + ν ||d||_1`; its
//! change along the step is `J(a) - J - a ν ||d||_1` exactly, and the model is `a D_1 + a² D_2
//! / 2 - a ν ||d||_1` with `D_1 = sum_t (c_x' δx_t + c_u' δu_t) + C_T,x' δx_T` along the QP
//! step (the directional derivative of `J`), `D_1 + D_2 / 2` the QP's predicted change and
//! `ν >= 2 max |λ|` (the QP's multipliers), large enough that the model decreases. While gaps
//! are open the best iterate is the one with the smallest `||d||_1`; converged needs every
//! gap within [`Stopping::gap_tol`](crate::options::Stopping::gap_tol). With zero gaps every
//! one of these terms is skipped: single shooting is unchanged, bit for bit.

use super::Solver;
use crate::error::{ModelError, SolverError};
use crate::options::StepSolver;
use crate::Differentiable;

/// The gaps of one iterate (`(T+1)*nx`: the initial gap, then `d_0..d_{T-1}`), with their
/// ℓ1 norm and largest |entry|.
#[derive(Debug, Clone)]
pub(crate) struct Gaps {
    pub(super) d: Vec<f64>,
    nx: usize,
    /// `||d||_1`
    pub(super) sum: f64,
    /// `max |d|`
    pub(super) max: f64,
}

impl Gaps {
    pub(super) fn zeros(horizon: usize, nx: usize) -> Self {
        Self {
            d: vec![0.0; (horizon + 1) * nx],
            nx,
            sum: 0.0,
            max: 0.0,
        }
    }
    /// Every gap is zero (single shooting).
    #[inline]
    pub(super) fn is_zero(&self) -> bool {
        self.sum == 0.0
    }
    /// `x_0 - x̄_0`.
    pub(super) fn initial(&self) -> &[f64] {
        &self.d[..self.nx]
    }
    /// `d_t = f(x̄_t, ū_t) - x̄_{t+1}`.
    pub(super) fn stage(&self, t: usize) -> &[f64] {
        &self.d[(t + 1) * self.nx..(t + 2) * self.nx]
    }
    /// Recomputes the norms after the entries changed.
    pub(super) fn refresh(&mut self) {
        let (mut sum, mut max) = (0.0f64, 0.0f64);
        for v in &self.d {
            sum += v.abs();
            max = max.max(v.abs());
        }
        self.sum = sum;
        self.max = max;
    }
    pub(super) fn clear(&mut self) {
        if !self.is_zero() {
            self.d.fill(0.0);
            self.sum = 0.0;
            self.max = 0.0;
        }
    }
    pub(super) fn copy_from(&mut self, other: &Self) {
        self.d.copy_from_slice(&other.d);
        self.sum = other.sum;
        self.max = other.max;
    }
}

/// `J` at `(states, controls)` as they are, with their gaps (refreshed) and stage costs;
/// `next` (nx) is scratch. A non-finite model value is an error naming its stage.
fn evaluate<M: Differentiable>(
    model: &M,
    x0: &[f64],
    (states, controls): (&[f64], &[f64]),
    (gaps, costs): (&mut Gaps, &mut [f64]),
    next: &mut [f64],
    ws: &mut M::Workspace,
) -> Result<f64, ModelError> {
    let nx = x0.len();
    let t_end = costs.len() - 1;
    let nu = controls.len() / t_end;
    let g = &mut gaps.d;
    for i in 0..nx {
        g[i] = x0[i] - states[i];
    }
    let mut total = 0.0;
    for t in 0..t_end {
        let c = model.step(
            t,
            &states[t * nx..(t + 1) * nx],
            &controls[t * nu..(t + 1) * nu],
            next,
            ws,
        );
        let what = if !c.is_finite() {
            Some("stage cost")
        } else if next.iter().any(|v| !v.is_finite()) {
            Some("next state")
        } else {
            None
        };
        if let Some(what) = what {
            return Err(ModelError::NonFinite { what, stage: t });
        }
        costs[t] = c;
        total += c;
        for i in 0..nx {
            g[(t + 1) * nx + i] = next[i] - states[(t + 1) * nx + i];
        }
    }
    let ct = model.terminal_cost(&states[t_end * nx..], ws);
    if !ct.is_finite() {
        return Err(ModelError::NonFinite {
            what: "terminal cost",
            stage: t_end,
        });
    }
    costs[t_end] = ct;
    gaps.refresh();
    Ok(total + ct)
}

impl<M: Differentiable> Solver<'_, M> {
    /// Makes `(states, controls)` the iterate as they are (`(T+1)*nx` and `T*nu`, stage-major):
    /// an infeasible start, whose gaps `x_0 - x̄_0` and `d_t = f(x̄_t, ū_t) - x̄_{t+1}` the next
    /// [`solve`](Self::solve) closes (see the [module](self)). The controls are clamped into the
    /// control limits. Feedback gains, multipliers and the regularization state are kept as a
    /// warm start. Does not allocate.
    ///
    /// Errors: wrong lengths, a non-finite entry (naming its stage), a model value that is not
    /// finite at the given trajectory, or gaps with the sparse KKT step (which has no affine
    /// dynamics terms).
    pub fn set_trajectory(&mut self, states: &[f64], controls: &[f64]) -> Result<(), SolverError> {
        let (nx, nu, t_end) = (self.nx, self.nu, self.horizon);
        self.problem.check_states(states)?;
        self.problem.check_controls(controls)?;
        // the candidate's buffers first, the iterate after (an error changes nothing)
        self.cand.us.copy_from_slice(controls);
        if let Some(b) = self.bounds.as_ref() {
            for t in 0..t_end {
                b.clamp(t, &mut self.cand.us[t * nu..(t + 1) * nu]);
            }
        }
        let total = evaluate(
            self.problem.model(),
            &self.x0,
            (states, &self.cand.us),
            (&mut self.cand.gaps, &mut self.cand.stage_costs),
            &mut self.cand.xs[..nx],
            &mut self.ws,
        )?;
        if !self.cand.gaps.is_zero() && self.opts.step == StepSolver::Kkt {
            return Err(SolverError::InvalidOption {
                field: "step",
                reason: "the sparse KKT step has no gaps (multiple shooting); use the Riccati \
                         sweep"
                    .into(),
            });
        }
        std::mem::swap(&mut self.cur.gaps, &mut self.cand.gaps);
        std::mem::swap(&mut self.cur.us, &mut self.cand.us);
        std::mem::swap(&mut self.cur.stage_costs, &mut self.cand.stage_costs);
        self.cur.xs.copy_from_slice(states);
        self.cur.cost = total;
        self.lin.fresh = false;
        self.linearized_here = false;
        self.qp_fresh = false;
        Ok(())
    }

    /// Re-evaluates the current iterate after the model's data changed ([`StageData`]
    /// written, a parameter moved): its cost, its gaps if it has any, and marks its
    /// derivatives stale, so that the next [`solve`](Self::solve) sees the new model. Call it
    /// after every change of the model between solves. Does not allocate.
    ///
    /// [`StageData`]: crate::model::StageData
    pub fn model_changed(&mut self) -> Result<(), SolverError> {
        if self.cur.gaps.is_zero() {
            return self.reroll();
        }
        self.reevaluate()
    }

    /// `J`, the gaps and the stage costs of the current states and controls as they are
    /// (no rollout; an error leaves the iterate as it was).
    pub(super) fn reevaluate(&mut self) -> Result<(), SolverError> {
        let nx = self.nx;
        let total = evaluate(
            self.problem.model(),
            &self.x0,
            (&self.cur.xs, &self.cur.us),
            (&mut self.cand.gaps, &mut self.cand.stage_costs),
            &mut self.cand.xs[..nx],
            &mut self.ws,
        )?;
        std::mem::swap(&mut self.cur.gaps, &mut self.cand.gaps);
        std::mem::swap(&mut self.cur.stage_costs, &mut self.cand.stage_costs);
        self.cur.cost = total;
        self.lin.fresh = false;
        self.linearized_here = false;
        self.qp_fresh = false;
        Ok(())
    }

    /// The largest |gap| of the current iterate (`0` in single shooting).
    pub fn max_gap(&self) -> f64 {
        self.cur.gaps.max
    }

    /// The gaps of the current iterate: `x_0 - x̄_0`, then `d_t = f(x̄_t, ū_t) - x̄_{t+1}`
    /// (`(T+1)*nx`; all zero in single shooting).
    pub fn gaps(&self) -> &[f64] {
        &self.cur.gaps.d
    }

    /// After a sweep at a gapped iterate, with `d1` the directional derivative of `J` along
    /// the QP step: the merit model `dφ(a) = a (D_1 - ν ||d||_1) + a² D_2 / 2` in `d1`, `d2`.
    pub(super) fn merit_model(&mut self, d1: f64) {
        let nx = self.nx;
        // the initial gap's terms of the QP's change at the full step
        let mut sd = std::mem::take(&mut self.dxn);
        sd.fill(0.0);
        super::stage::value::apply_s(
            &self.s,
            &self.lfac,
            self.s_form[0],
            0,
            self.cur.gaps.initial(),
            &mut self.tmp_n,
            &mut sd,
        );
        let dx0 = self.cur.gaps.initial();
        let v0 = &self.v[..nx];
        let mut c = 0.0;
        for i in 0..nx {
            c += dx0[i] * (v0[i] + 0.5 * sd[i]);
        }
        self.dxn = sd;
        let m1 = self.qp_stats.d1 + 0.5 * self.qp_stats.d2 + self.gap_const + c;
        let lam = self
            .qp_multipliers
            .iter()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        let l1 = self.cur.gaps.sum;
        self.merit_weight = self.merit_weight.max(2.0 * lam).max(2.0 * d1.max(m1) / l1);
        self.qp_stats.d1 = d1 - self.merit_weight * l1;
        self.qp_stats.d2 = 2.0 * (m1 - d1);
    }
}
