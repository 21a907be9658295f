//! The interior-point method as one solver reused from tick to tick of model predictive
//! control ([`IpmSolver`]).

use super::driver::Ipm;
use super::point::pushed_slack;
use super::IpmSolution;
use crate::error::{ModelError, SolverError};
use crate::model::Problem;
use crate::observer::Observer;
use crate::options::{Curvature, Options};
use crate::result::Status;
use crate::Differentiable;

/// A reusable interior-point solve for the ticks of model predictive control: the horizon
/// moves one stage ([`IpmSolver::shift`]: states, controls, every multiplier and slack), the
/// measured state replaces `x_0` ([`IpmSolver::set_initial_state`], the gap it opens closed by
/// the steps), and the barrier restarts at the shifted point's average complementarity
/// `μ = clamp(s'z / m, 1e-6, μ_init)` (a warm start needs no central path from `μ_init`, but
/// room to move its active set). After [`IpmSolver::new`], a tick allocates nothing (counted
/// in `crates/stagewise-problems/tests/allocation.rs`).
pub struct IpmSolver<'a, M: Differentiable> {
    run: Ipm<'a, M>,
    curvature: Curvature,
    status: Status,
    iterations: usize,
}

impl<'a, M: Differentiable> IpmSolver<'a, M> {
    /// The solver of `problem` from `controls` (single shooting), with `options` as for
    /// [`super::solve`]; nothing is solved yet.
    pub fn new(
        problem: &'a Problem<M>,
        options: &Options,
        controls: &[f64],
    ) -> Result<Self, SolverError> {
        options.validate()?;
        let run = Ipm::new(problem, options, &options.constraints.ipm, None, controls)?;
        Ok(Self {
            curvature: options.curvature,
            run,
            status: Status::MaxIterations,
            iterations: 0,
        })
    }

    /// Solves from the current point, at most
    /// [`IpmOptions::max_iterations`](super::IpmOptions::max_iterations) iterations
    /// ([`set_budget`](Self::set_budget)).
    pub fn solve(&mut self, observer: &mut dyn Observer) -> Result<Status, SolverError> {
        // Hybrid's switch to Gauss-Newton lasts one solve
        self.run.curvature = self.curvature;
        let (status, k) = self.run.run(observer)?;
        (self.status, self.iterations) = (status, k);
        Ok(status)
    }

    /// The iteration limit of the next solves.
    pub fn set_budget(&mut self, max_iterations: usize) {
        self.run.opts.max_iterations = max_iterations;
        let extra = (max_iterations + 1).saturating_sub(self.run.trace.capacity());
        self.run.trace.reserve(extra.min(10_000));
    }

    /// Replaces `x_0` by the measured state (`nx` finite entries).
    pub fn set_initial_state(&mut self, x0: &[f64]) -> Result<(), SolverError> {
        let nx = self.run.layout.nx;
        if x0.len() != nx {
            return Err(ModelError::X0Length {
                expected: nx,
                got: x0.len(),
            }
            .into());
        }
        if let Some((index, &value)) = x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteX0 { index, value }.into());
        }
        self.run.point.states[..nx].copy_from_slice(x0);
        self.evaluate()
    }

    /// Moves the horizon one stage: every stage takes the next one's states, controls,
    /// multipliers and slacks (the rows' where the two stages have the same number of them;
    /// otherwise, and at the last stage and the terminal one, a stage keeps its own), the
    /// last control is repeated and `x_T` is its step from the new `x_{T-1}`; then the
    /// barrier restarts (see [`IpmSolver`]).
    pub fn shift(&mut self) -> Result<(), SolverError> {
        let r = &mut self.run;
        let (l, p) = (&r.layout, &mut r.point);
        let (nx, nu, horizon) = (l.nx, l.nu, l.horizon);
        p.states.copy_within(nx.., 0);
        p.controls.copy_within(nu.., 0);
        p.dynamics.copy_within(nx..horizon * nx + nx, 0);
        for t in 0..horizon.saturating_sub(1) {
            if l.n_eq(t) == l.n_eq(t + 1) {
                let (a, b) = (l.eq_off[t], l.eq_off[t + 1]);
                p.eq.copy_within(b..b + l.n_eq(t), a);
            }
            if l.n_ineq(t) == l.n_ineq(t + 1) {
                let (a, b) = (l.ineq_off[t], l.ineq_off[t + 1]);
                p.slacks.copy_within(b..b + l.n_ineq(t), a);
                p.ineq.copy_within(b..b + l.n_ineq(t), a);
                p.rows.copy_within(b..b + l.n_ineq(t), a);
            }
        }
        let model = r.problem.model();
        let (last, next) = p.states.split_at_mut(horizon * nx);
        let u = &p.controls[(horizon - 1) * nu..];
        model.step(horizon - 1, &last[(horizon - 1) * nx..], u, next, &mut r.ws);
        self.evaluate()?;
        self.run.restart_barrier();
        Ok(())
    }

    /// The point's values after it moved; slacks pushed inside where a row's start was lost.
    fn evaluate(&mut self) -> Result<(), SolverError> {
        let r = &mut self.run;
        r.values
            .evaluate(r.problem, &r.layout, &r.point, &mut r.ws)?;
        for (i, g) in r.values.ineq.iter().enumerate() {
            if !(r.point.slacks[i] > 0.0 && r.point.ineq[i] > 0.0) {
                r.point.slacks[i] = pushed_slack(*g, r.opts.bound_push);
                r.point.ineq[i] = r.opts.mult_init;
                r.point.rows[i] = 0.0;
            }
        }
        r.point.limit_rows_follow(&r.layout);
        Ok(())
    }

    /// The controls of the current point, `T*nu`.
    pub fn controls(&self) -> &[f64] {
        &self.run.point.controls
    }
    /// The states of the current point, `(T+1)*nx`.
    pub fn states(&self) -> &[f64] {
        &self.run.point.states
    }
    /// `J` at the current point.
    pub fn cost(&self) -> f64 {
        self.run.values.cost
    }
    /// The status and iterations of the last solve.
    pub fn last_solve(&self) -> (Status, usize) {
        (self.status, self.iterations)
    }
    /// The dual infeasibility `||∇L||_∞` at the current point (the gradient norm the
    /// result reports).
    pub fn dual_infeasibility(&mut self) -> f64 {
        self.run.error().inf_du
    }
    /// The full result at the current point, as [`super::solve`] returns it (allocates).
    pub fn result(&mut self) -> Result<IpmSolution, SolverError> {
        self.run.finish(self.status, self.iterations)
    }
}
