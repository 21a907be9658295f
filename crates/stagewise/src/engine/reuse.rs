//! Reusing one [`Solver`] every control tick, as model predictive control does, without
//! allocating: a new measured initial state, a shift of the horizon by one stage, and a
//! budget for the next [`Solver::solve`] (which starts its own trace each time).
//!
//! ```
//! # use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
//! # struct Cubic;
//! # impl AdModel for Cubic {
//! #     fn nx(&self) -> usize { 1 }
//! #     fn nu(&self) -> usize { 1 }
//! #     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
//! #         next[0] = x[0] + (u[0] - x[0] * x[0] * x[0]) * 0.1;
//! #         x[0] * x[0] + u[0] * u[0]
//! #     }
//! #     fn terminal<D: Scalar>(&self, x: &[D]) -> D { (x[0] - 1.0) * (x[0] - 1.0) * 10.0 }
//! # }
//! use stagewise::engine::reuse::ShiftTail;
//! use stagewise::{Method, NoObserver, Problem, Solver};
//! let problem = Problem::new(AutoDiff(Cubic), vec![0.5], 20).unwrap();
//! let mut solver = Solver::new(&problem, Method::Ddp.options(), &[0.0; 20]).unwrap();
//! solver.solve(&mut NoObserver).unwrap();
//! let mut x = 0.5;
//! for _tick in 0..5 {
//!     // apply the first control to the plant (here the model itself), measure, shift, resolve
//!     let u = solver.controls()[0];
//!     x = x + (u - x * x * x) * 0.1;
//!     solver.shift(ShiftTail::RepeatLast).unwrap();
//!     solver.set_initial_state(&[x]).unwrap();
//!     solver.set_budget(Some(10), None).unwrap();
//!     let status = solver.solve(&mut NoObserver).unwrap();
//!     assert!(status.converged());
//!     assert!(solver.trace().len() <= 11, "each solve keeps its own trace");
//! }
//! ```

use super::iterate::LmState;
use super::Solver;
use crate::error::{ModelError, SolverError};
use crate::observer::Observer;
use crate::options::{Curvature, Options};
use crate::result::Status;
use crate::Differentiable;
use std::time::Instant;

/// How [`Solver::set_initial_state`] and [`Solver::shift`] make the new iterate from the
/// warm start (the controls, gains and states of the last solve) and the new `x_0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum WarmStart {
    /// roll the controls out open loop from `x_0` (single shooting; the default). On an
    /// unstable system a small change of `x_0` can make this rollout diverge (a rollout that
    /// leaves the finite numbers keeps the states instead, as [`WarmStart::Gap`] does)
    #[default]
    OpenLoop,
    /// roll out from `x_0` with the last sweep's feedback, `u_t = ū_t + K_t (x_t - x̄_t)`
    /// (clamped into the control limits): the neighbouring-extremal correction of the warm
    /// start (single shooting; a rollout that leaves the finite numbers keeps the states)
    Feedback,
    /// keep the states: the new `x_0` opens the initial gap `x_0 - x̄_0`, which the next
    /// step closes (multiple shooting, see [`shooting`](super::shooting); Crocoddyl's FDDP
    /// warm start). No rollout: the derivatives of a real-time iteration are taken at the
    /// shifted trajectory
    Gap,
}

impl std::str::FromStr for WarmStart {
    type Err = crate::options::ParseNameError;
    /// The CLI names: `open-loop`, `feedback`, `gap`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "open-loop" => Ok(WarmStart::OpenLoop),
            "feedback" => Ok(WarmStart::Feedback),
            "gap" => Ok(WarmStart::Gap),
            _ => Err(crate::options::ParseNameError::new(
                "warm start",
                s,
                "gap, feedback or open-loop",
            )),
        }
    }
}

/// The step of a real-time iteration ([`Solver::solve_rti`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RtiStep {
    /// the line search of the options (the first accepted trial of `a = 1, a·factor, ...`)
    LineSearch,
    /// this step size, taken whatever the cost does (acados' SQP-RTI takes `a = 1`); a
    /// non-finite candidate is not taken
    Fixed(f64),
}

/// How [`Solver::shift`] fills the last stage's control after dropping the first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShiftTail {
    /// `u_{T-1} ← u_{T-1}` of before (the old last control, repeated)
    RepeatLast,
    /// `u_{T-1} ← ū_{T-1} + K_{T-1} (x̄_T - x̄_{T-1})`: the last feedback gain of the last sweep
    /// applied at the old terminal state, the new last stage's predicted start
    LastGain,
}

impl<M: Differentiable> Solver<'_, M> {
    /// The initial state of the next solve (the problem's `x_0` until changed).
    pub fn initial_state(&self) -> &[f64] {
        &self.x0
    }

    /// Sets a new initial state `x_0` (a measured state) and makes the iterate from it by the
    /// [`WarmStart`] rule ([`set_warm_start`](Self::set_warm_start); by default the current
    /// controls rolled out from it); the controls, gains, multipliers and regularization state
    /// are kept as the warm start. Does not allocate.
    pub fn set_initial_state(&mut self, x0: &[f64]) -> Result<(), SolverError> {
        if x0.len() != self.nx {
            return Err(ModelError::X0Length {
                expected: self.nx,
                got: x0.len(),
            }
            .into());
        }
        if let Some((index, &value)) = x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteX0 { index, value }.into());
        }
        self.x0.copy_from_slice(x0);
        self.reinit()
    }

    /// How [`set_initial_state`](Self::set_initial_state) and [`shift`](Self::shift) make the
    /// new iterate (default [`WarmStart::OpenLoop`]).
    /// Errors for [`WarmStart::Gap`] with the sparse KKT step, which has no gaps.
    pub fn set_warm_start(&mut self, warm: WarmStart) -> Result<(), SolverError> {
        if warm == WarmStart::Gap && self.opts.step == crate::options::StepSolver::Kkt {
            return Err(SolverError::InvalidOption {
                field: "step",
                reason: "the sparse KKT step has no gaps (WarmStart::Gap); use the Riccati \
                         sweep"
                    .into(),
            });
        }
        self.warm = warm;
        Ok(())
    }

    /// Whether a solve that converges checks its gradient against finite differences first
    /// ([`Stopping::check_gradient`](crate::options::Stopping::check_gradient), `6 T nu`
    /// rollouts at most, usually `2 T nu`): worth it once, not every control tick.
    pub fn set_gradient_check(&mut self, check: bool) {
        self.opts.stopping.check_gradient = check;
    }

    /// Replaces the controls (`T*nu`, clamped into the control limits) and rolls them out
    /// from the current initial state: a cold start on a reused solver. Does not allocate.
    pub fn set_controls(&mut self, controls: &[f64]) -> Result<(), SolverError> {
        self.problem.check_controls(controls)?;
        self.cur.us.copy_from_slice(controls);
        if let Some(b) = self.bounds.as_ref() {
            for t in 0..self.horizon {
                b.clamp(t, &mut self.cur.us[t * self.nu..(t + 1) * self.nu]);
            }
        }
        self.reroll()
    }

    /// Restarts the solver as [`Solver::new`] would start it from the current controls, with
    /// `options`: the Levenberg-Marquardt state, the step memory of the line search, the
    /// switch to Gauss-Newton, the gains and the Newton-SQP multipliers at their initial
    /// values, and the iterate rolled out again, or re-evaluated as it is while it has gaps
    /// (the model's cost may have changed since the
    /// last solve: the augmented Lagrangian's outer loop updates its multipliers and reuses
    /// one solver). `options` may differ from the solver's in the stopping rules, the line
    /// search and the regularization's constants; a change of what the buffers were sized for
    /// (the curvature, the fallback, the step solver, the square-root or fixed-size stages,
    /// the threads) is an error naming the option. Does not allocate.
    pub fn restart(&mut self, options: Options) -> Result<(), SolverError> {
        options.validate()?;
        let o = &self.opts;
        let sized = [
            ("curvature", options.curvature == o.curvature),
            (
                "gauss_newton_fallback",
                options.gauss_newton_fallback == o.gauss_newton_fallback,
            ),
            ("step", options.step == o.step),
            ("square_root", options.square_root == o.square_root),
            (
                "fixed_size_kernels",
                options.fixed_size_kernels == o.fixed_size_kernels,
            ),
            ("threads", options.threads == o.threads),
        ];
        if let Some((field, _)) = sized.iter().find(|(_, same)| !same) {
            return Err(SolverError::InvalidOption {
                field,
                reason: "restart keeps the buffers the solver was built for; build a new \
                         Solver to change it"
                    .into(),
            });
        }
        self.opts = options;
        self.lm = LmState::initial(options.regularization);
        self.lm_fallback = self.lm;
        self.alpha_last = 1.0;
        self.gauss_newton_now = options.curvature == Curvature::GaussNewton;
        self.fallback_now = false;
        self.multipliers.fill(0.0);
        self.have_multipliers = false;
        self.k.fill(0.0);
        self.gains.clear();
        self.quu_profile = None;
        self.sweeps = 0;
        // a multiple-shooting iterate keeps its states (their gaps re-evaluated)
        self.model_changed()
    }

    /// The iterations of the last solve.
    pub fn iterations(&self) -> usize {
        self.iteration
    }

    /// Shifts the horizon by one stage: drops `u_0`, moves `u_1..u_{T-1}` and the states (and
    /// the gains, feedforward terms and multipliers of the last sweep) one stage earlier, fills
    /// the last stage by `tail`, takes the old `x̄_1` as the new initial state and makes the
    /// iterate by the [`WarmStart`] rule. Call
    /// [`set_initial_state`](Self::set_initial_state) with the measured state next. Does not
    /// allocate.
    pub fn shift(&mut self, tail: ShiftTail) -> Result<(), SolverError> {
        let (nx, nu, t_end) = (self.nx, self.nu, self.horizon);
        let last_gain = tail == ShiftTail::LastGain;
        if last_gain {
            // the new last control, from the old last stage's gain at the old x̄_T
            let gain = self.gains.get(t_end - 1);
            for i in 0..nu {
                let mut v = self.cur.us[(t_end - 1) * nu + i];
                for j in 0..nx {
                    v += gain[(i, j)]
                        * (self.cur.xs[t_end * nx + j] - self.cur.xs[(t_end - 1) * nx + j]);
                }
                self.du[i] = v;
            }
        }
        self.cur.us.copy_within(nu.., 0);
        self.k.copy_within(nu.., 0);
        if last_gain {
            self.cur.us[(t_end - 1) * nu..].copy_from_slice(&self.du);
        }
        // K_t <- K_{t+1}
        self.gains.shift_down(t_end);
        self.multipliers.copy_within(nx.., 0);
        self.lin.costate.copy_within(nx.., 0);
        self.x0.copy_from_slice(&self.cur.xs[nx..2 * nx]);
        if let Some(b) = self.bounds.as_ref() {
            for t in 0..t_end {
                b.clamp(t, &mut self.cur.us[t * nu..(t + 1) * nu]);
            }
        }
        {
            // the states move with the controls (the reference of the feedback rule, the
            // trajectory of the gap rule); the new last state is the step of the new last
            // control from the old terminal state
            self.cur.xs.copy_within(nx.., 0);
            let (head, tail) = self.cur.xs.split_at_mut(t_end * nx);
            self.problem.model().step(
                t_end - 1,
                &head[(t_end - 1) * nx..],
                &self.cur.us[(t_end - 1) * nu..],
                tail,
                &mut self.ws,
            );
        }
        self.reinit()
    }

    /// The budget of the next solves: an iteration limit and a wall-clock limit in seconds
    /// (`None`: none); the status says which one ended a solve.
    pub fn set_budget(
        &mut self,
        max_iterations: Option<usize>,
        time_limit: Option<f64>,
    ) -> Result<(), SolverError> {
        let mut o = self.opts;
        o.stopping.max_iterations = max_iterations.unwrap_or(usize::MAX);
        o.stopping.time_limit = time_limit;
        o.validate()?;
        self.opts = o;
        Ok(())
    }

    /// Replaces the control limits of stage `t` for the next solves (time-varying limits);
    /// the current controls of that stage are clamped into them and the iterate rolled out
    /// again if they moved. The problem must have been built with limits
    /// ([`Problem::with_control_bounds`](crate::Problem::with_control_bounds), infinite ones
    /// allowed), which allocates the box QP. Does not allocate.
    pub fn set_control_bounds(
        &mut self,
        t: usize,
        lo: &[f64],
        hi: &[f64],
    ) -> Result<(), SolverError> {
        let nu = self.nu;
        let Some(b) = self.bounds.as_mut() else {
            return Err(SolverError::InvalidOption {
                field: "bounds",
                reason: "the problem has no control limits; build it with \
                         Problem::with_control_bounds (infinite limits allowed) to change them \
                         between solves"
                    .into(),
            });
        };
        b.set_stage(t, lo, hi)?;
        let u = &mut self.cur.us[t * nu..(t + 1) * nu];
        self.du.copy_from_slice(u);
        b.clamp(t, u);
        if *u != *self.du {
            return self.reroll();
        }
        Ok(())
    }

    /// One real-time iteration (the scheme of acados' SQP-RTI): derivatives and one backward
    /// sweep at the current iterate, one forward pass with `step`, and nothing more, so that
    /// the tick's time is one iteration's. It starts its own trace (one record) and returns
    /// [`Status::Converged`] when the iterate is already first-order optimal (no step taken;
    /// the finite-difference check of a full solve is skipped), else
    /// [`Status::MaxIterations`] (its budget of one iteration) with the stepped iterate, or
    /// the status of a numerical failure with the iterate unchanged. The gains
    /// ([`feedback`](Self::feedback)) are those of the sweep the step came from; the
    /// derivatives at the new iterate are not evaluated (the next tick does that after
    /// [`shift`](Self::shift) and [`set_initial_state`](Self::set_initial_state)). Does not
    /// allocate.
    pub fn solve_rti(
        &mut self,
        step: RtiStep,
        observer: &mut dyn Observer,
    ) -> Result<Status, SolverError> {
        if let RtiStep::Fixed(a) = step {
            if !(a > 0.0 && a <= 1.0) {
                return Err(SolverError::InvalidOption {
                    field: "rti step",
                    reason: format!("a fixed step size must be in (0, 1], got {a}"),
                });
            }
        }
        self.begin();
        let mut rec = self.new_record();
        let status = if let Some(failed) = self.linearize(&mut rec) {
            failed
        } else if self.first_order_optimal() {
            Status::Converged
        } else {
            let t2 = Instant::now();
            let accepted = match step {
                RtiStep::LineSearch => match self.line_search(&mut rec) {
                    Ok(a) => a.ok_or(Status::LineSearchFailed),
                    Err(()) => Err(Status::Diverged),
                },
                RtiStep::Fixed(a) => {
                    rec.line_search_trials = 1;
                    let j = self.try_step(a);
                    if j.is_finite() {
                        let gap = a * self.gap_penalty();
                        Ok((a, j - self.cur.cost - gap, self.expected_change(a)))
                    } else {
                        Err(Status::Diverged)
                    }
                }
            };
            rec.timings.forward = t2.elapsed().as_secs_f64();
            match accepted {
                Ok(step) => {
                    self.take_step(step, &mut rec);
                    self.iteration = 1;
                    // the derivatives describe the iterate the step left
                    self.lin.gradient_norm = f64::NAN;
                    Status::MaxIterations
                }
                Err(status) => {
                    self.increase_mu();
                    status
                }
            }
        };
        let _ = self.record(rec, observer);
        self.status = Some(status);
        Ok(status)
    }

    /// The iterate from the warm start and `x0` by the [`WarmStart`] rule.
    fn reinit(&mut self) -> Result<(), SolverError> {
        let rolled = match self.warm {
            WarmStart::OpenLoop => self.reroll(),
            WarmStart::Feedback => self.feedback_rollout(),
            WarmStart::Gap => return self.reevaluate(),
        };
        match rolled {
            // a rollout that left the finite numbers: the states are kept (the gap rule)
            Err(SolverError::Model(ModelError::NonFinite { .. })) => self.reevaluate(),
            r => r,
        }
    }

    /// `u_t = ū_t + K_t (x_t - x̄_t)` from `x0`, into the iterate (no allocation); an error
    /// leaves the iterate as it was.
    fn feedback_rollout(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let model = self.problem.model();
        self.cand.xs[..nx].copy_from_slice(&self.x0);
        let mut total = 0.0;
        for t in 0..self.horizon {
            for i in 0..nx {
                self.dx[i] = self.cand.xs[t * nx + i] - self.cur.xs[t * nx + i];
            }
            let u = &mut self.cand.us[t * nu..(t + 1) * nu];
            u.copy_from_slice(&self.cur.us[t * nu..(t + 1) * nu]);
            let gain = self.gains.get(t);
            for (i, u) in u.iter_mut().enumerate() {
                for j in 0..nx {
                    *u += gain[(i, j)] * self.dx[j];
                }
            }
            if let Some(b) = self.bounds.as_ref() {
                b.clamp(t, u);
            }
            let (head, tail) = self.cand.xs.split_at_mut((t + 1) * nx);
            let c = model.step(t, &head[t * nx..], u, &mut tail[..nx], &mut self.ws);
            if !c.is_finite() || tail[..nx].iter().any(|v| !v.is_finite()) {
                return Err(ModelError::NonFinite {
                    what: "feedback rollout of the warm start",
                    stage: t,
                }
                .into());
            }
            self.cand.stage_costs[t] = c;
            total += c;
        }
        let ct = model.terminal_cost(&self.cand.xs[self.horizon * nx..], &mut self.ws);
        if !ct.is_finite() {
            return Err(ModelError::NonFinite {
                what: "terminal cost",
                stage: self.horizon,
            }
            .into());
        }
        self.cand.stage_costs[self.horizon] = ct;
        std::mem::swap(&mut self.cur.xs, &mut self.cand.xs);
        std::mem::swap(&mut self.cur.us, &mut self.cand.us);
        std::mem::swap(&mut self.cur.stage_costs, &mut self.cand.stage_costs);
        self.cur.cost = total + ct;
        self.cur.gaps.clear();
        self.lin.fresh = false;
        self.linearized_here = false;
        self.qp_fresh = false;
        Ok(())
    }

    /// Rolls the current controls out from `x0` into the iterate (no allocation).
    pub(super) fn reroll(&mut self) -> Result<(), SolverError> {
        // into the candidate's buffers: an error leaves the iterate as it was
        self.cur.cost = self.problem.rollout_from(
            &self.x0,
            &self.cur.us,
            &mut self.cand.xs,
            &mut self.cand.stage_costs,
            &mut self.ws,
        )?;
        std::mem::swap(&mut self.cur.xs, &mut self.cand.xs);
        std::mem::swap(&mut self.cur.stage_costs, &mut self.cand.stage_costs);
        self.cur.gaps.clear();
        self.lin.fresh = false;
        self.linearized_here = false;
        self.qp_fresh = false;
        Ok(())
    }
}
