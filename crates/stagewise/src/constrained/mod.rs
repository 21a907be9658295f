//! Constrained problems: control limits in the stage QP and general constraints by an
//! augmented Lagrangian around the engine (the scheme of ALTRO: Howell, Jackson and
//! Manchester, "ALTRO: a fast solver for constrained trajectory optimization", IROS 2019),
//! or by the interior-point method of [`ipm`]; which one a solve takes is
//! [`BoundsTreatment::resolve`]'s decision (by default the interior point for the
//! exact-curvature methods, this module's loop for the Gauss-Newton ones).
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
pub mod ipm;

pub use crate::options::{BoundsTreatment, ConstraintOptions};
pub use crate::result::{ConstraintReport, Multipliers, OuterRecord};

use crate::error::{ModelError, SolverError};
use crate::model::{ConstraintJacobians, ConstraintSet, ControlBounds, Problem, Rollout};
use crate::observer::Observer;
use crate::result::{SolveResult, Start, Status};
use crate::{Differentiable, Options, Solver};
use augmented::{weight, AlParams, AlTerms, Augmented};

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
pub(crate) fn check_jacobians(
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
///
/// One [`Solver`] on one augmented model serves every outer iteration: the multipliers and
/// the penalty change in the model's [`AlParams`](augmented::AlParams) and
/// [`Solver::restart`] starts each inner solve. After the first outer iteration nothing is
/// allocated while the trace fits its reservation (`min(outer × (inner + 2), 4096)`
/// records, as the engine's own trace).
pub(crate) fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    start: Start<'_>,
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    options.validate()?;
    problem.check_controls(start.controls)?;
    let mut options = options;
    options.constraints.bounds = treatment(problem, &options);
    let c = options.constraints;
    let (qp_bounds, al_bounds) = match c.bounds {
        BoundsTreatment::StageQp => (problem.bounds(), None),
        BoundsTreatment::AugmentedLagrangian => (None, problem.bounds()),
        BoundsTreatment::InteriorPoint => {
            return ipm::solve_start(problem, &options, start, observer).map(|s| s.result)
        }
        BoundsTreatment::Automatic => unreachable!("resolved above"),
    };
    if problem.constraints().is_none() && al_bounds.is_none() {
        return limits_in_stage_qp(problem, options, start, observer);
    }
    let set = problem.constraints();
    let first = match start.multipliers {
        Some(m) => m.clone(),
        None => Multipliers::zeros(set, problem.nu(), problem.horizon()),
    };
    let params = AlParams::new(first, c.initial_penalty);
    let model = Augmented::new(problem, &params, c.bounds);
    let mut inner_problem = Problem::new(model, problem.x0().to_vec(), problem.horizon())?;
    if let Some(b) = qp_bounds {
        inner_problem = inner_problem.with_control_bounds(b.all_lo(), b.all_hi())?;
    }
    let mut outer = OuterLoop::new(problem, &inner_problem, &params, options, start)?;
    let mut status = Status::OuterIterationLimit;
    for j in 0..c.max_outer_iterations {
        let inner_status = outer.inner_solve(j, observer)?;
        let record = outer.update(j, inner_status, qp_bounds)?;
        if let Some(s) = outer.stop(&record) {
            status = s;
            break;
        }
    }
    Ok(outer.finish(status))
}

/// The treatment `options` give `problem` ([`BoundsTreatment::resolve`]): Gauss-Newton
/// at some point of the solve for iLQR's curvature and for Hybrid's switch.
pub(crate) fn treatment<M: crate::Model>(
    problem: &Problem<M>,
    options: &Options,
) -> BoundsTreatment {
    let gauss_newton = options.curvature == crate::Curvature::GaussNewton
        || options.switch_to_gauss_newton_below.is_some();
    let general = problem.constraints().is_some();
    options.constraints.bounds.resolve(general, gauss_newton)
}

/// Control limits alone, in the stage QP: one engine solve, whose status (first-order
/// optimality by the projected gradient) is the result's, reported with the limits'
/// multipliers and one outer record.
fn limits_in_stage_qp<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    start: Start<'_>,
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    let mut solver = Solver::from_start(problem, options, start)?;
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
        complementarity: 0.0,
        multipliers,
        slacks: Vec::new(),
        outer: vec![OuterRecord {
            outer: 0,
            penalty: options.constraints.initial_penalty,
            inner_iterations: r.iterations,
            inner_status: status,
            cost,
            max_violation: 0.0,
            stationarity: r.gradient_norm,
            complementarity: 0.0,
            active_inequalities: 0,
            clamped_controls: clamped,
        }],
    });
    Ok(r)
}

/// The state of the augmented-Lagrangian outer loop between inner solves: the solver on
/// the augmented model (whose multipliers and penalty are in `params`), the constraint
/// values, the best report so far, a rollout's buffers for the problem's own cost, and the
/// records so far.
struct OuterLoop<'a, 'q, M: Differentiable> {
    problem: &'a Problem<M>,
    params: &'a AlParams,
    solver: Solver<'q, Augmented<'a, M>>,
    options: Options,
    al_bounds: Option<&'a ControlBounds>,
    /// the constraint values at the last inner solution (the multipliers' layout)
    values: Multipliers,
    /// the multipliers and penalty of the last inner solve (before its update): the model
    /// the final gradient check runs on
    last_terms: AlTerms,
    prev_violation: f64,
    /// the best report and its merit (`INFINITY` before the first)
    best: SolveResult,
    best_merit: f64,
    /// the problem's own rollout of the inner solution (its cost without the penalty terms)
    /// and the workspace it runs in
    own: Rollout,
    own_ws: M::Workspace,
    /// the model's next state, scratch of the cost at a multiple-shooting iterate
    own_next: Vec<f64>,
    trace: Vec<crate::IterationRecord>,
    outer: Vec<OuterRecord>,
}

impl<'a, 'q, M: Differentiable> OuterLoop<'a, 'q, M> {
    /// The loop at zero multipliers and the first penalty, with the solver built (its first
    /// inner tolerance); a constraint that is not finite at the initial controls is an error
    /// before any solve.
    fn new(
        problem: &'a Problem<M>,
        inner_problem: &'q Problem<Augmented<'a, M>>,
        params: &'a AlParams,
        options: Options,
        start: Start<'_>,
    ) -> Result<Self, SolverError> {
        let set = problem.constraints();
        let al_bounds = inner_problem.model().bounds;
        let mut values = params.read().multipliers.clone();
        let own = match start.states {
            None => problem.rollout(start.controls)?,
            // the start's states, and the buffers of the problem's own cost
            Some(states) => {
                problem.check_states(states)?;
                Rollout {
                    states: states.to_vec(),
                    stage_costs: vec![0.0; problem.horizon() + 1],
                    cost: f64::NAN,
                }
            }
        };
        // a constraint that is not finite at the start: named, before the augmented model
        // meets it
        evaluate_all(
            set,
            al_bounds,
            dims(problem),
            (&own.states, start.controls),
            &mut values,
        )?;
        let solver =
            Solver::from_start(inner_problem, inner_options(options, f64::INFINITY), start)?;
        let last_terms = params.read().clone();
        let mut best = solver.result();
        // the costate is there once derivatives were taken: its room, so that no update
        // allocates
        best.costate.reserve((problem.horizon() + 1) * problem.nx());
        best.constraints = Some(ConstraintReport {
            treatment: options.constraints.bounds,
            max_violation: f64::NAN,
            stationarity: f64::NAN,
            complementarity: f64::NAN,
            multipliers: values.clone(),
            slacks: Vec::new(),
            outer: Vec::new(),
        });
        let c = options.constraints;
        let records = c
            .max_outer_iterations
            .saturating_mul(options.stopping.max_iterations.saturating_add(2))
            .min(4096);
        Ok(Self {
            problem,
            params,
            solver,
            options,
            al_bounds,
            values,
            last_terms,
            prev_violation: f64::INFINITY,
            best,
            best_merit: f64::INFINITY,
            own,
            own_ws: problem.model().workspace(),
            own_next: vec![0.0; problem.nx()],
            trace: Vec::with_capacity(records),
            outer: Vec::with_capacity(c.max_outer_iterations),
        })
    }

    /// Inner solve `j` of the augmented cost at the current multipliers and penalty, warm
    /// started from the last controls (the solver restarted for `j > 0`), with the gradient
    /// tolerance of [`inner_options`]. A non-finite derivative is named by its constraint.
    fn inner_solve(
        &mut self,
        j: usize,
        observer: &mut dyn Observer,
    ) -> Result<Status, SolverError> {
        if j > 0 {
            self.solver
                .restart(inner_options(self.options, self.prev_violation))?;
        }
        let solved = self.solver.solve(observer);
        let non_finite = matches!(solved, Err(SolverError::NonFiniteDerivative { .. }))
            || matches!(solved, Ok(Status::NonFiniteDerivatives { .. }));
        if let (true, Some(set)) = (non_finite, self.problem.constraints()) {
            let at = (self.solver.states(), self.solver.controls());
            check_jacobians(set, dims(self.problem), at)?;
        }
        solved
    }
    /// After inner solve `j`: the multiplier update `λ ← λ + ρ h`, `μ ← max(0, μ + ρ g)`, the
    /// outer record (kept, and returned for the stopping test), and the report of this
    /// iterate kept as the best if its merit
    /// `max(violation / violation_tol, stationarity / (stationarity_tol max(1, |J|)))` is
    /// the smallest so far.
    fn update(
        &mut self,
        j: usize,
        inner_status: Status,
        qp_bounds: Option<&ControlBounds>,
    ) -> Result<OuterRecord, SolverError> {
        let c = self.options.constraints;
        let problem = self.problem;
        self.trace.extend_from_slice(self.solver.trace());
        let (states, controls) = (self.solver.states(), self.solver.controls());
        // the dynamics' gaps count as violated constraints (multiple shooting)
        let violation = evaluate_all(
            problem.constraints(),
            self.al_bounds,
            dims(problem),
            (states, controls),
            &mut self.values,
        )?
        .max(self.solver.max_gap());
        let rho = {
            let mut terms = self.params.write();
            self.last_terms.multipliers.copy_from(&terms.multipliers);
            self.last_terms.penalty = terms.penalty;
            update_multipliers(&mut terms, &self.values, self.al_bounds)
        };
        let own = &mut self.own;
        own.cost = if self.solver.max_gap() == 0.0 {
            let (xs, costs) = (&mut own.states, &mut own.stage_costs);
            problem.rollout_into(controls, xs, costs, &mut self.own_ws)?
        } else {
            // the iterate's states as they are (their gaps open)
            let next = &mut self.own_next;
            problem.cost_along(
                (states, controls),
                &mut own.stage_costs,
                next,
                &mut self.own_ws,
            )?
        };
        let cost = own.cost;
        // ∇_U L with the updated multipliers is the inner gradient (exactly, see the module)
        let stationarity = self.solver.gradient_norm();
        let terms = self.params.read();
        let mult = &terms.multipliers;
        let complementarity = complementarity(mult, &self.values, self.al_bounds.is_some());
        let active = mult.ineq.iter().chain(&mult.bounds);
        let record = OuterRecord {
            outer: j,
            penalty: rho,
            inner_iterations: self.solver.iterations(),
            inner_status,
            cost,
            max_violation: violation,
            stationarity,
            complementarity,
            active_inequalities: active.filter(|m| **m > 0.0).count(),
            clamped_controls: qp_bounds.map_or(0, |b| b.active(controls, 0.0)),
        };
        self.outer.push(record);
        let merit = (violation.max(complementarity) / c.violation_tol)
            .max(stationarity / (c.stationarity_tol * cost.abs().max(1.0)));
        let merit = if merit.is_nan() { f64::INFINITY } else { merit };
        if j == 0 || merit <= self.best_merit {
            self.best_merit = merit;
            let best = &mut self.best;
            self.solver.result_into(best);
            best.cost = cost;
            let mut report = best.constraints.take().expect("made with constraints");
            report.max_violation = violation;
            report.stationarity = stationarity;
            report.complementarity = complementarity;
            report.multipliers.copy_from(mult);
            if let Some(b) = qp_bounds {
                stage_qp_multipliers(problem.nu(), best, &mut report.multipliers, b);
            }
            best.constraints = Some(report);
        }
        Ok(record)
    }

    /// The stopping test after an update: `Some(status)` to stop, else the penalty update
    /// (`ρ ← factor ρ` when the violation did not fall fast enough) and `None`.
    fn stop(&mut self, record: &OuterRecord) -> Option<Status> {
        let c = self.options.constraints;
        let violation = record.max_violation;
        let inner_status = record.inner_status;
        let failure = !matches!(
            inner_status,
            Status::Converged | Status::Stalled | Status::MaxIterations | Status::LineSearchFailed
        );
        if failure {
            return Some(inner_status);
        }
        let measures = [
            record.max_violation,
            record.stationarity,
            record.complementarity,
        ];
        if first_order_point(&c, record.cost, measures) {
            return Some(Status::Converged);
        }
        let feasible = violation <= c.violation_tol;
        if !feasible && violation > c.violation_decrease * self.prev_violation {
            let mut terms = self.params.write();
            if terms.penalty >= c.penalty_max {
                return Some(Status::PenaltyLimit);
            }
            terms.penalty = (terms.penalty * c.penalty_factor).min(c.penalty_max);
        }
        self.prev_violation = violation;
        None
    }

    /// The returned result: the best report with the final status (converged also when the
    /// best iterate met both tolerances though the last did not), every inner iteration's
    /// record and every outer record.
    fn finish(self, status: Status) -> SolveResult {
        let c = self.options.constraints;
        let mut result = self.best;
        let report = result
            .constraints
            .as_mut()
            .expect("every outer report has constraints");
        let met = first_order_point(
            &c,
            result.cost,
            [
                report.max_violation,
                report.stationarity,
                report.complementarity,
            ],
        );
        result.status = if status == Status::Converged || met {
            Status::Converged
        } else {
            status
        };
        // the finite-difference check of the inner solves, once: at the last inner solution,
        // on the model it was solved with, if that solve converged
        let last_converged = self.outer.last().map(|o| o.inner_status) == Some(Status::Converged);
        if result.status == Status::Converged
            && self.options.stopping.check_gradient
            && last_converged
        {
            {
                let mut terms = self.params.write();
                terms.multipliers.copy_from(&self.last_terms.multipliers);
                terms.penalty = self.last_terms.penalty;
            }
            let mut solver = self.solver;
            if solver.check_gradient() == Some(false) {
                result.status = Status::DerivativeMismatch;
            }
        }
        report.outer = self.outer;
        result.iterations = report.outer.iter().map(|o| o.inner_iterations).sum();
        result.trace = self.trace;
        result
    }
}

/// Whether an iterate of cost `cost` with `[violation, stationarity, complementarity]` is a
/// first-order point of the constrained problem, the test of [`Status::Converged`]: feasible
/// (`violation <= violation_tol`), stationary (`stationarity <= stationarity_tol · max(1,
/// |J|)`) and complementary (`complementarity <= violation_tol`: no inequality slack by more
/// than the violation tolerance, relative to the multipliers' scale, while its multiplier is
/// positive).
fn first_order_point(
    c: &ConstraintOptions,
    cost: f64,
    [violation, stationarity, complementarity]: [f64; 3],
) -> bool {
    violation <= c.violation_tol
        && stationarity <= c.stationarity_tol * cost.abs().max(1.0)
        && complementarity <= c.violation_tol
}

/// `max_j μ_j max(0, -g_j) / max(1, max_j μ_j)` over the inequalities (and the limits the
/// augmented Lagrangian treats, `with_limits`) at the constraint values `values`: how far an
/// inequality with a positive multiplier is slack, relative to the multipliers' scale (a
/// slack of `s` under the largest multiplier counts `s`).
fn complementarity(mult: &Multipliers, values: &Multipliers, with_limits: bool) -> f64 {
    let limits = if with_limits { &mult.bounds[..] } else { &[] };
    let limit_values = if with_limits { &values.bounds[..] } else { &[] };
    let pairs = mult
        .ineq
        .iter()
        .zip(&values.ineq)
        .chain(limits.iter().zip(limit_values));
    let (product, scale) = pairs.fold((0.0f64, 1.0f64), |(p, s), (m, g)| {
        (p.max(m * (-g).max(0.0)), s.max(*m))
    });
    product / scale
}

/// The inner solve's options: the gradient tolerance as loose as the last violation `v`
/// allows, `min(1e-3, 0.1 v)`, but at least the final one (the inner options' own and
/// [`ConstraintOptions::stationarity_tol`], the smaller), as ALTRO tightens its inner
/// tolerances.
fn inner_options(options: Options, last_violation: f64) -> Options {
    let mut inner = options;
    let final_tol = inner
        .stopping
        .gradient_tol
        .min(options.constraints.stationarity_tol);
    inner.stopping.gradient_tol = final_tol.max((0.1 * last_violation).min(1e-3));
    // the finite-difference check runs once, at the end (`finish`)
    inner.stopping.check_gradient = false;
    inner
}

/// The multiplier update at the constraint values `values`, `λ ← λ + ρ h`,
/// `μ ← max(0, μ + ρ g)` (and the limits' when the augmented Lagrangian treats them);
/// returns the penalty `ρ` it used.
fn update_multipliers(
    terms: &mut AlTerms,
    values: &Multipliers,
    al_bounds: Option<&ControlBounds>,
) -> f64 {
    let rho = terms.penalty;
    let mult = &mut terms.multipliers;
    for (l, h) in mult.eq.iter_mut().zip(&values.eq) {
        *l += rho * h;
    }
    for (m, g) in mult.ineq.iter_mut().zip(&values.ineq) {
        *m = weight(*g, *m, rho);
    }
    if al_bounds.is_some() {
        for (m, g) in mult.bounds.iter_mut().zip(&values.bounds) {
            *m = weight(*g, *m, rho);
        }
    }
    rho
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The iterate the issue found on a rocket problem: feasible and stationary, with an
    /// inequality slack by 1.4e-5 under a positive multiplier (μ s = 2e-4, scaled by the
    /// largest multiplier 14): not a first-order point. Each of the three conditions alone
    /// fails it; all three within their tolerances pass it.
    #[test]
    fn a_slack_inequality_under_a_positive_multiplier_is_not_a_first_order_point() {
        let c = ConstraintOptions::default();
        let cost = 2.0;
        assert!(!first_order_point(&c, cost, [0.0, 0.0, 2e-4 / 14.0]));
        assert!(!first_order_point(&c, cost, [2e-6, 0.0, 0.0]));
        assert!(!first_order_point(&c, cost, [0.0, 1e-5, 0.0]));
        assert!(first_order_point(&c, cost, [1e-7, 1e-7, 1e-7]));
    }

    /// `complementarity` on hand-made values: `μ = (0.5, 14)` on inequalities slack by
    /// `(0.1, 1.4e-5)` gives `max(0.05, 1.96e-4) / 14`; a violated inequality (g > 0) and a
    /// zero multiplier count nothing; the control limits count only when the augmented
    /// Lagrangian treats them.
    #[test]
    fn complementarity_is_the_largest_slack_times_its_multiplier_over_their_scale() {
        let mut mult = Multipliers::zeros(None, 1, 1);
        let mut values = mult.clone();
        mult.ineq = vec![0.5, 14.0, 3.0, 0.0];
        values.ineq = vec![-0.1, -1.4e-5, 0.2, -5.0];
        mult.bounds = vec![1.0, 0.0];
        values.bounds = vec![-1.0, 0.0];
        let c = complementarity(&mult, &values, false);
        assert!((c - 0.05 / 14.0).abs() < 1e-15, "{c}");
        let c = complementarity(&mult, &values, true);
        assert!((c - 1.0 / 14.0).abs() < 1e-15, "{c}");
    }
}
