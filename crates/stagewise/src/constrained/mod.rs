//! Constrained problems: control limits in the stage QP and general constraints by an
//! augmented Lagrangian around the engine (the scheme of ALTRO: Howell, Jackson and
//! Manchester, "ALTRO: a fast solver for constrained trajectory optimization", IROS 2019).
//!
//! For the problem `min J(U)` subject to `h(x_t, u_t) = 0`, `g(x_t, u_t) <= 0` (and
//! `u_lo <= u_t <= u_hi`), each outer iteration `j`:
//!
//! 1. solves the unconstrained problem with the augmented cost ([`augmented`]'s
//!    `c + λ'h + ρ/2 |h|² + sum ψ(g, μ)`) by any method of the engine, warm-started from the
//!    previous controls (control limits stay in the stage QP unless
//!    [`BoundsTreatment::AugmentedLagrangian`] is asked for);
//! 2. updates the multipliers, `λ ← λ + ρ h`, `μ ← max(0, μ + ρ g)`;
//! 3. multiplies `ρ` by [`ConstraintOptions::penalty_factor`] when the largest violation did not fall
//!    below [`ConstraintOptions::violation_decrease`] times the previous one.
//!
//! The inner solves are loose while the violation is large: their gradient tolerance is
//! `min(1e-3, 0.1 v)` relative (`v` the last largest violation), but never looser than the
//! inner options' own and [`ConstraintOptions::stationarity_tol`], which the last solves meet.
//!
//! With the updated multipliers the gradient of the augmented cost the inner solve made small
//! is exactly the gradient of the Lagrangian `∇_U J + Σ (∂h/∂U)' λ + Σ (∂g/∂U)' μ` (along the
//! dynamics, by the costate): the **stationarity** reported is its largest |entry|
//! (projected onto the control limits of the stage QP). A solve has
//! [`Status::Converged`] when the largest violation is at most
//! [`ConstraintOptions::violation_tol`] and the stationarity at most
//! `stationarity_tol · max(1, |J|)` at the returned iterate. A problem with control limits
//! only (in the stage QP) is one engine solve, with the inner options' own tolerance, and its
//! status is the engine's (`converged` by the projected gradient).

pub mod augmented;

pub use crate::options::{BoundsTreatment, ConstraintOptions};
pub use crate::result::{ConstraintReport, Multipliers, OuterRecord};

use crate::error::{ModelError, SolverError};
use crate::model::{ConstraintJacobians, ConstraintSet, ControlBounds, Problem};
use crate::observer::Observer;
use crate::result::{SolveResult, Status};
use crate::{Differentiable, Options, Solver};
use augmented::{weight, Augmented};

/// Evaluates every constraint at `(states, controls)` into `eq`/`ineq` of `values` (the
/// multiplier layout) and returns the largest violation; a non-finite value is a typed error
/// naming the constraint and the stage.
fn evaluate_all(
    set: Option<&ConstraintSet>,
    al_bounds: Option<&ControlBounds>,
    (nx, nu, horizon): (usize, usize, usize),
    (states, controls): (&[f64], &[f64]),
    values: &mut Multipliers,
) -> Result<f64, ModelError> {
    let mut viol = 0.0f64;
    if let Some(set) = set {
        for t in 0..=horizon {
            let at = set.at(t);
            let x = &states[t * nx..(t + 1) * nx];
            let u = if t < horizon {
                &controls[t * nu..(t + 1) * nu]
            } else {
                &[][..]
            };
            let (e0, e1) = (values.eq_off[t], values.eq_off[t + 1]);
            let (i0, i1) = (values.ineq_off[t], values.ineq_off[t + 1]);
            set.constraints()
                .evaluate(at, x, u, &mut values.eq[e0..e1], &mut values.ineq[i0..i1]);
            for (r, h) in values.eq[e0..e1].iter().enumerate() {
                if !h.is_finite() {
                    return Err(ModelError::NonFiniteConstraint {
                        name: set.constraints().name(at, true, r),
                        what: "value",
                        at: at.to_string(),
                    });
                }
                viol = viol.max(h.abs());
            }
            for (r, g) in values.ineq[i0..i1].iter().enumerate() {
                if !g.is_finite() {
                    return Err(ModelError::NonFiniteConstraint {
                        name: set.constraints().name(at, false, r),
                        what: "value",
                        at: at.to_string(),
                    });
                }
                viol = viol.max(*g);
            }
        }
    }
    if let Some(b) = al_bounds {
        for t in 0..horizon {
            for i in 0..nu {
                let u = controls[t * nu + i];
                values.bounds[2 * (t * nu + i)] = b.lo(t)[i] - u;
                values.bounds[2 * (t * nu + i) + 1] = u - b.hi(t)[i];
                viol = viol.max(b.lo(t)[i] - u).max(u - b.hi(t)[i]);
            }
        }
    }
    Ok(viol)
}

/// Checks the constraint Jacobians along a trajectory for non-finite entries (run when an
/// inner solve met non-finite derivatives, to name the constraint).
fn check_jacobians(
    set: &ConstraintSet,
    (nx, nu, horizon): (usize, usize, usize),
    (states, controls): (&[f64], &[f64]),
) -> Result<(), ModelError> {
    let mut jac = ConstraintJacobians::new(nx, nu, set.max_dims());
    for t in 0..=horizon {
        let at = set.at(t);
        let x = &states[t * nx..(t + 1) * nx];
        let u = if t < horizon {
            &controls[t * nu..(t + 1) * nu]
        } else {
            &[][..]
        };
        jac.reset(set.dims(t));
        set.constraints().jacobians(at, x, u, &mut jac);
        if let Some(what) = jac.first_non_finite() {
            let d = set.dims(t);
            // the row: the first constraint whose Jacobian row is not finite
            let (eq, blocks) = if what.starts_with('h') {
                (true, [jac.eq_x(), jac.eq_u()])
            } else {
                (false, [jac.ineq_x(), jac.ineq_u()])
            };
            let rows = if eq { d.eq } else { d.ineq };
            let r = (0..rows)
                .find(|&r| {
                    blocks
                        .iter()
                        .any(|b| (0..b.ncols()).any(|j| !b[(r, j)].is_finite()))
                })
                .unwrap_or(0);
            return Err(ModelError::NonFiniteConstraint {
                name: set.constraints().name(at, eq, r),
                what,
                at: at.to_string(),
            });
        }
    }
    Ok(())
}

/// Solves a problem with control limits, general constraints or both (through
/// [`crate::solve`], the front door): a problem whose only constraints are control limits in
/// the stage QP is one engine solve; otherwise the augmented-Lagrangian outer loop runs the
/// engine on the augmented cost. Returns the best iterate (the last converged one, or the one
/// with the smallest `max(violation / violation_tol, stationarity / stationarity_tol)`), with
/// its multipliers in [`SolveResult::constraints`].
pub(crate) fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    options.validate()?;
    problem.check_controls(initial_controls)?;
    let c = options.constraints;
    let (qp_bounds, al_bounds) = match c.bounds {
        BoundsTreatment::StageQp => (problem.bounds(), None),
        BoundsTreatment::AugmentedLagrangian => (None, problem.bounds()),
    };
    if problem.constraints().is_none() && al_bounds.is_none() {
        return limits_in_stage_qp(problem, options, initial_controls, observer);
    }
    let mut outer = OuterLoop::new(problem, options, al_bounds, initial_controls)?;
    let mut best: Option<(f64, SolveResult)> = None;
    let mut status = Status::OuterIterationLimit;
    for j in 0..c.max_outer_iterations {
        let (inner, inner_status) = outer.inner_solve(qp_bounds, observer)?;
        let (report, merit, record) = outer.update(j, inner, inner_status, qp_bounds)?;
        if best.as_ref().is_none_or(|(m, _)| merit <= *m) {
            best = Some((merit, report));
        }
        if let Some(s) = outer.stop(&record) {
            status = s;
            break;
        }
    }
    let (_, result) = best.expect("at least one outer iteration ran");
    Ok(outer.finish(result, status))
}

/// Control limits alone, in the stage QP: one engine solve, whose status (first-order
/// optimality by the projected gradient) is the result's, reported with the limits'
/// multipliers and one outer record.
fn limits_in_stage_qp<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    let mut solver = Solver::new(problem, options, initial_controls)?;
    let status = solver.solve(observer)?;
    let mut r = solver.result();
    drop(solver);
    let Some(b) = problem.bounds() else {
        return Ok(r);
    };
    // the engine's cost is the problem's own here (no penalty terms): no second rollout
    let cost = r.cost;
    let clamped = b.active(&r.controls, 0.0);
    let mut multipliers = Multipliers::zeros(None, problem.nu(), problem.horizon());
    stage_qp_multipliers(problem.nu(), &r, &mut multipliers, b);
    r.constraints = Some(ConstraintReport {
        treatment: BoundsTreatment::StageQp,
        max_violation: 0.0,
        stationarity: r.gradient_norm,
        multipliers,
        outer: vec![OuterRecord {
            outer: 0,
            penalty: options.constraints.initial_penalty,
            inner_iterations: r.iterations,
            inner_status: status,
            cost,
            max_violation: 0.0,
            stationarity: r.gradient_norm,
            active_inequalities: 0,
            clamped_controls: clamped,
        }],
    });
    Ok(r)
}

/// The state of the augmented-Lagrangian outer loop between inner solves: the multipliers,
/// the penalty, the controls of the last inner solution and the records so far.
struct OuterLoop<'a, M> {
    problem: &'a Problem<M>,
    options: Options,
    al_bounds: Option<&'a ControlBounds>,
    mult: Multipliers,
    /// the constraint values at the last inner solution (the multipliers' layout)
    values: Multipliers,
    rho: f64,
    controls: Vec<f64>,
    prev_violation: f64,
    trace: Vec<crate::IterationRecord>,
    outer: Vec<OuterRecord>,
}

impl<'a, M: Differentiable> OuterLoop<'a, M> {
    /// The loop at zero multipliers and the first penalty; a constraint that is not finite
    /// at the initial controls is an error before any solve.
    fn new(
        problem: &'a Problem<M>,
        options: Options,
        al_bounds: Option<&'a ControlBounds>,
        initial_controls: &[f64],
    ) -> Result<Self, SolverError> {
        let set = problem.constraints();
        let mult = Multipliers::zeros(set, problem.nu(), problem.horizon());
        let mut values = mult.clone();
        let start = problem.rollout(initial_controls)?;
        evaluate_all(
            set,
            al_bounds,
            dims(problem),
            (&start.states, initial_controls),
            &mut values,
        )?;
        Ok(Self {
            problem,
            options,
            al_bounds,
            mult,
            values,
            rho: options.constraints.initial_penalty,
            controls: initial_controls.to_vec(),
            prev_violation: f64::INFINITY,
            trace: Vec::new(),
            outer: Vec::new(),
        })
    }

    /// One inner solve of the augmented cost at the current multipliers and penalty, warm
    /// started from the last controls. Its gradient tolerance is as loose as the violation
    /// allows: `min(1e-3, 0.1 × the last violation)`, at least the final one (as ALTRO
    /// tightens its inner tolerances).
    fn inner_solve(
        &mut self,
        qp_bounds: Option<&ControlBounds>,
        observer: &mut dyn Observer,
    ) -> Result<(SolveResult, Status), SolverError> {
        let problem = self.problem;
        let set = problem.constraints();
        let model = Augmented {
            inner: problem.model(),
            set,
            bounds: self.al_bounds,
            mult: &self.mult,
            rho: self.rho,
            horizon: problem.horizon(),
        };
        let mut inner_problem = Problem::new(model, problem.x0().to_vec(), problem.horizon())?;
        if let Some(b) = qp_bounds {
            inner_problem = inner_problem.with_control_bounds(b.all_lo(), b.all_hi())?;
        }
        let mut inner_opts = self.options;
        let final_tol = inner_opts
            .stopping
            .gradient_tol
            .min(self.options.constraints.stationarity_tol);
        inner_opts.stopping.gradient_tol = final_tol.max((0.1 * self.prev_violation).min(1e-3));
        let mut solver = Solver::new(&inner_problem, inner_opts, &self.controls)?;
        let named = |solver: &Solver<'_, _>| match set {
            Some(set) => check_jacobians(set, dims(problem), (solver.states(), solver.controls())),
            None => Ok(()),
        };
        let inner_status = match solver.solve(observer) {
            Ok(s) => s,
            Err(e) => {
                if let SolverError::NonFiniteDerivative { .. } = &e {
                    named(&solver)?;
                }
                return Err(e);
            }
        };
        if let Status::NonFiniteDerivatives { .. } = inner_status {
            named(&solver)?;
        }
        Ok((solver.result(), inner_status))
    }

    /// After inner solve `j`: the multiplier update `λ ← λ + ρ h`, `μ ← max(0, μ + ρ g)`, the
    /// outer record (kept, and returned for the stopping test), and the report of this iterate
    /// with its merit
    /// `max(violation / violation_tol, stationarity / (stationarity_tol max(1, |J|)))`.
    fn update(
        &mut self,
        j: usize,
        inner: SolveResult,
        inner_status: Status,
        qp_bounds: Option<&ControlBounds>,
    ) -> Result<(SolveResult, f64, OuterRecord), SolverError> {
        let c = self.options.constraints;
        let (problem, rho) = (self.problem, self.rho);
        self.trace.extend_from_slice(&inner.trace);
        self.controls.copy_from_slice(&inner.controls);
        let violation = evaluate_all(
            problem.constraints(),
            self.al_bounds,
            dims(problem),
            (&inner.states, &self.controls),
            &mut self.values,
        )?;
        for (l, h) in self.mult.eq.iter_mut().zip(&self.values.eq) {
            *l += rho * h;
        }
        for (m, g) in self.mult.ineq.iter_mut().zip(&self.values.ineq) {
            *m = weight(*g, *m, rho);
        }
        if self.al_bounds.is_some() {
            for (m, g) in self.mult.bounds.iter_mut().zip(&self.values.bounds) {
                *m = weight(*g, *m, rho);
            }
        }
        let cost = problem.rollout(&self.controls)?.cost;
        // ∇_U L with the updated multipliers is the inner gradient (exactly, see the module)
        let stationarity = inner.gradient_norm;
        let mut multipliers = self.mult.clone();
        if let Some(b) = qp_bounds {
            stage_qp_multipliers(problem.nu(), &inner, &mut multipliers, b);
        }
        let active = self
            .mult
            .ineq
            .iter()
            .chain(&self.mult.bounds)
            .filter(|m| **m > 0.0)
            .count();
        let record = OuterRecord {
            outer: j,
            penalty: rho,
            inner_iterations: inner.iterations,
            inner_status,
            cost,
            max_violation: violation,
            stationarity,
            active_inequalities: active,
            clamped_controls: qp_bounds.map_or(0, |b| b.active(&self.controls, 0.0)),
        };
        self.outer.push(record);
        let merit = (violation / c.violation_tol)
            .max(stationarity / (c.stationarity_tol * cost.abs().max(1.0)));
        let mut report = inner;
        report.cost = cost;
        report.constraints = Some(ConstraintReport {
            treatment: c.bounds,
            max_violation: violation,
            stationarity,
            multipliers,
            outer: Vec::new(),
        });
        let merit = if merit.is_nan() { f64::INFINITY } else { merit };
        Ok((report, merit, record))
    }

    /// The stopping test after an update: `Some(status)` to stop, else the penalty update
    /// (`ρ ← factor ρ` when the violation did not fall fast enough) and `None`.
    fn stop(&mut self, record: &OuterRecord) -> Option<Status> {
        let c = self.options.constraints;
        let (violation, stationarity, cost) =
            (record.max_violation, record.stationarity, record.cost);
        let inner_status = record.inner_status;
        let failure = !matches!(
            inner_status,
            Status::Converged | Status::Stalled | Status::MaxIterations | Status::LineSearchFailed
        );
        if failure {
            return Some(inner_status);
        }
        let stationary = stationarity <= c.stationarity_tol * cost.abs().max(1.0);
        let feasible = violation <= c.violation_tol;
        if feasible && stationary {
            return Some(Status::Converged);
        }
        if !feasible && violation > c.violation_decrease * self.prev_violation {
            if self.rho >= c.penalty_max {
                return Some(Status::PenaltyLimit);
            }
            self.rho = (self.rho * c.penalty_factor).min(c.penalty_max);
        }
        self.prev_violation = violation;
        None
    }

    /// The returned result: the best report with the final status (converged also when the
    /// best iterate met both tolerances though the last did not), every inner iteration's
    /// record and every outer record.
    fn finish(self, mut result: SolveResult, status: Status) -> SolveResult {
        let c = self.options.constraints;
        let report = result
            .constraints
            .as_mut()
            .expect("every outer report has constraints");
        let met = report.max_violation <= c.violation_tol
            && report.stationarity <= c.stationarity_tol * result.cost.abs().max(1.0);
        result.status = if status == Status::Converged || met {
            Status::Converged
        } else {
            status
        };
        report.outer = self.outer;
        result.iterations = report.outer.iter().map(|o| o.inner_iterations).sum();
        result.trace = self.trace;
        result
    }
}

/// `(nx, nu, T)` of a problem.
fn dims<M: crate::Model>(problem: &Problem<M>) -> (usize, usize, usize) {
    (problem.nx(), problem.nu(), problem.horizon())
}

/// The multipliers of the stage-QP limits at the returned iterate: at a control on its lower
/// limit `μ_lo = max(0, g)`, on its upper limit `μ_hi = max(0, -g)`, `g` the gradient of the
/// augmented cost (so that `g - μ_lo + μ_hi = 0` there).
fn stage_qp_multipliers(
    nu: usize,
    inner: &SolveResult,
    multipliers: &mut Multipliers,
    b: &ControlBounds,
) {
    let g = &inner.gradient;
    for (i, u) in inner.controls.iter().enumerate() {
        let (t, j) = (i / nu, i % nu);
        let (lo, hi) = (b.lo(t)[j], b.hi(t)[j]);
        multipliers.bounds[2 * i] = if *u <= lo { g[i].max(0.0) } else { 0.0 };
        multipliers.bounds[2 * i + 1] = if *u >= hi { (-g[i]).max(0.0) } else { 0.0 };
    }
}
