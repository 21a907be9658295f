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
//! 3. multiplies `ρ` by [`AlOptions::penalty_factor`] when the largest violation did not fall
//!    below [`AlOptions::violation_decrease`] times the previous one.
//!
//! The inner solves are loose while the violation is large: their gradient tolerance is
//! `min(1e-3, 0.1 v)` relative (`v` the last largest violation), but never looser than the
//! inner options' own and [`AlOptions::stationarity_tol`], which the last solves meet.
//!
//! With the updated multipliers the gradient of the augmented cost the inner solve made small
//! is exactly the gradient of the Lagrangian `∇_U J + Σ (∂h/∂U)' λ + Σ (∂g/∂U)' μ` (along the
//! dynamics, by the costate): the **stationarity** reported is its largest |entry|
//! (projected onto the control limits of the stage QP). A solve has
//! [`ConstrainedStatus::Converged`] when the largest violation is at most
//! [`AlOptions::violation_tol`] and the stationarity at most
//! `stationarity_tol · max(1, |J|)` at the returned iterate. A problem with control limits
//! only (in the stage QP) is one engine solve, with the inner options' own tolerance, and its
//! status is the engine's (`converged` by the projected gradient).

pub mod augmented;

use crate::engine::trace::{IterationRecord, SolveResult, Status};
use crate::error::{ModelError, SolverError};
use crate::model::{ConstraintJacobians, ConstraintSet, ControlBounds, Problem};
use crate::observer::Observer;
use crate::{Differentiable, Options, Solver};
use augmented::{weight, Augmented};

/// How control limits are handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoundsTreatment {
    /// in the stage QP of every backward sweep (projected Newton, control-limited DDP); every
    /// iterate is feasible
    #[default]
    StageQp,
    /// as the inequalities `u_lo - u <= 0`, `u - u_hi <= 0` of the augmented Lagrangian
    AugmentedLagrangian,
}

/// Options of the augmented-Lagrangian outer loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlOptions {
    /// the inner solver (any method)
    pub inner: Options,
    /// control limits in the stage QP or in the augmented Lagrangian
    pub bounds: BoundsTreatment,
    /// converged when the largest violation `max(|h|, max(g, 0))` is at most this (1e-6)
    pub violation_tol: f64,
    /// and `||∇_U L||_∞ <= stationarity_tol · max(1, |J|)` (1e-6), with general constraints
    /// (control limits alone in the stage QP are one engine solve with `inner`'s tolerance)
    pub stationarity_tol: f64,
    /// the first penalty ρ (1)
    pub initial_penalty: f64,
    /// ρ ← factor ρ when the violation does not fall fast enough (10)
    pub penalty_factor: f64,
    /// the largest ρ (1e8): a violation above the tolerance at this ρ ends the solve with
    /// [`ConstrainedStatus::PenaltyLimit`]
    pub penalty_max: f64,
    /// "fast enough": the violation fell below this fraction of the previous one (0.25)
    pub violation_decrease: f64,
    /// the outer-iteration limit (50)
    pub max_outer_iterations: usize,
}

impl AlOptions {
    /// The defaults around the inner solver's options.
    pub fn new(inner: Options) -> Self {
        Self {
            inner,
            bounds: BoundsTreatment::StageQp,
            violation_tol: 1e-6,
            stationarity_tol: 1e-6,
            initial_penalty: 1.0,
            penalty_factor: 10.0,
            penalty_max: 1e8,
            violation_decrease: 0.25,
            max_outer_iterations: 50,
        }
    }

    /// Checks every field's domain.
    pub fn validate(&self) -> Result<(), SolverError> {
        let bad = |field: &'static str, reason: &str| {
            Err(SolverError::InvalidOption {
                field,
                reason: reason.into(),
            })
        };
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if !positive(self.violation_tol) {
            return bad("violation_tol", "must be finite and > 0");
        }
        if !positive(self.stationarity_tol) {
            return bad("stationarity_tol", "must be finite and > 0");
        }
        if !positive(self.initial_penalty) {
            return bad("initial_penalty", "must be finite and > 0");
        }
        if !(self.penalty_factor > 1.0 && self.penalty_factor.is_finite()) {
            return bad("penalty_factor", "must be finite and > 1");
        }
        if !(self.penalty_max >= self.initial_penalty && self.penalty_max.is_finite()) {
            return bad("penalty_max", "must be finite and >= initial_penalty");
        }
        if !(self.violation_decrease > 0.0 && self.violation_decrease < 1.0) {
            return bad("violation_decrease", "must be in (0, 1)");
        }
        if self.max_outer_iterations == 0 {
            return bad("max_outer_iterations", "must be at least 1");
        }
        self.inner.validate()
    }
}

/// How a constrained solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConstrainedStatus {
    /// violation and stationarity within their tolerances at the returned iterate
    Converged,
    /// ρ reached [`AlOptions::penalty_max`] with the violation above its tolerance: the
    /// constraints may be infeasible
    PenaltyLimit,
    /// [`AlOptions::max_outer_iterations`] outer iterations ran
    OuterIterationLimit,
    /// an inner solve ended with a numerical failure (divergence, regularization limit,
    /// derivatives, time limit or an observer)
    Inner(Status),
}

impl ConstrainedStatus {
    /// `true` for [`ConstrainedStatus::Converged`].
    pub fn converged(self) -> bool {
        self == ConstrainedStatus::Converged
    }
    /// A short name.
    pub fn name(self) -> &'static str {
        match self {
            ConstrainedStatus::Converged => "converged",
            ConstrainedStatus::PenaltyLimit => "penalty limit (infeasible?)",
            ConstrainedStatus::OuterIterationLimit => "outer iteration limit",
            ConstrainedStatus::Inner(s) => s.name(),
        }
    }
}

/// One outer iteration, after its inner solve and multiplier update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OuterRecord {
    /// j = 0, 1, ...
    pub outer: usize,
    /// the penalty ρ of the inner solve
    pub penalty: f64,
    /// inner iterations and how the inner solve ended
    pub inner_iterations: usize,
    /// the inner solve's status
    pub inner_status: Status,
    /// `J` (without the penalty terms) at the inner solution
    pub cost: f64,
    /// `max(|h|, max(g, 0))` over every constraint, the limits included
    pub max_violation: f64,
    /// `||∇_U L||_∞` with the updated multipliers (projected onto the stage-QP limits)
    pub stationarity: f64,
    /// inequalities (limits of the augmented Lagrangian included) with a positive multiplier
    pub active_inequalities: usize,
    /// controls at a limit of the stage QP
    pub clamped_controls: usize,
}

/// The multipliers of every constraint, flat per kind and stage-major: equalities `λ`,
/// inequalities `μ >= 0`, and control limits (`[μ_lo, μ_hi]` per control, `2*T*nu`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Multipliers {
    eq_off: Vec<usize>,
    ineq_off: Vec<usize>,
    nu: usize,
    /// `λ` of the equalities, stage by stage (terminal last)
    pub eq: Vec<f64>,
    /// `μ` of the inequalities, stage by stage (terminal last)
    pub ineq: Vec<f64>,
    /// `[μ_lo, μ_hi]` of each control limit, `2*T*nu`
    pub bounds: Vec<f64>,
}

impl Multipliers {
    /// Zero multipliers for every constraint and control limit of `problem`.
    pub fn for_problem<M: crate::Model>(problem: &Problem<M>) -> Self {
        Self::zeros(problem.constraints(), problem.nu(), problem.horizon())
    }
    fn zeros(set: Option<&ConstraintSet>, nu: usize, horizon: usize) -> Self {
        let (mut eq_off, mut ineq_off) = (vec![0], vec![0]);
        for t in 0..=horizon {
            let d = set.map(|s| s.dims(t)).unwrap_or_default();
            eq_off.push(eq_off[t] + d.eq);
            ineq_off.push(ineq_off[t] + d.ineq);
        }
        Self {
            eq: vec![0.0; eq_off[horizon + 1]],
            ineq: vec![0.0; ineq_off[horizon + 1]],
            bounds: vec![0.0; 2 * nu * horizon],
            eq_off,
            ineq_off,
            nu,
        }
    }
    /// `λ` at stage `t` (T: terminal).
    pub fn eq(&self, t: usize) -> &[f64] {
        &self.eq[self.eq_off[t]..self.eq_off[t + 1]]
    }
    /// `μ` at stage `t` (T: terminal).
    pub fn ineq(&self, t: usize) -> &[f64] {
        &self.ineq[self.ineq_off[t]..self.ineq_off[t + 1]]
    }
    /// `[μ_lo, μ_hi]` per control of stage `t`.
    pub fn bounds(&self, t: usize) -> &[f64] {
        &self.bounds[2 * self.nu * t..2 * self.nu * (t + 1)]
    }
}

/// The outcome of [`solve`]: the returned iterate with its multipliers, and the records.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstrainedResult {
    /// how it ended
    pub status: ConstrainedStatus,
    /// `J` (the problem's own cost) at the returned iterate
    pub cost: f64,
    /// `max(|h|, max(g, 0))` at the returned iterate, control limits included
    pub max_violation: f64,
    /// `||∇_U L||_∞` at the returned iterate with its multipliers
    pub stationarity: f64,
    /// the multipliers at the returned iterate
    pub multipliers: Multipliers,
    /// the inner solve that produced the returned iterate (its controls, states, gains)
    pub inner: SolveResult,
    /// every inner iteration of every outer iteration, in order
    pub trace: Vec<IterationRecord>,
    /// one record per outer iteration
    pub outer: Vec<OuterRecord>,
}

impl ConstrainedResult {
    /// The returned controls (`T*nu`).
    pub fn controls(&self) -> &[f64] {
        &self.inner.controls
    }
    /// The returned states (`(T+1)*nx`).
    pub fn states(&self) -> &[f64] {
        &self.inner.states
    }
    /// Inner iterations over all outer iterations.
    pub fn inner_iterations(&self) -> usize {
        self.trace.len()
    }
}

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

/// Solves a problem with control limits and general constraints (either or both; without
/// any it is one engine solve): the stage QP handles the limits, the augmented-Lagrangian
/// outer loop the rest. Returns the best iterate (the last converged one, or the one with
/// the smallest `max(violation / violation_tol, stationarity / stationarity_tol)`), with its
/// multipliers.
///
/// ```
/// use stagewise::constrained::{self, AlOptions};
/// use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
/// use stagewise::model::{AdConstraints, At, ConstraintDims};
/// use stagewise::{Method, NoObserver, Problem};
///
/// /// x' = x + 0.1 u, c = u², terminal equality x_T = 1, |u| <= 1.
/// struct M;
/// impl AdModel for M {
///     fn nx(&self) -> usize { 1 }
///     fn nu(&self) -> usize { 1 }
///     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
///         next[0] = x[0] + u[0] * 0.1;
///         u[0] * u[0]
///     }
///     fn terminal<D: Scalar>(&self, _x: &[D]) -> D { D::from(0.0) }
/// }
/// struct Reach;
/// impl AdConstraints for Reach {
///     fn dims(&self, at: At) -> ConstraintDims {
///         ConstraintDims { eq: usize::from(at == At::Terminal), ineq: 0 }
///     }
///     fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], _g: &mut [D]) {
///         if at == At::Terminal {
///             eq[0] = x[0] - 1.0;
///         }
///     }
/// }
/// let problem = Problem::new(AutoDiff(M), vec![0.0], 20).unwrap()
///     .with_control_bounds(&[-1.0], &[1.0]).unwrap()
///     .with_constraints(AutoDiff(Reach)).unwrap();
/// let r = constrained::solve(&problem, AlOptions::new(Method::Ddp.options()), &[0.0; 20],
///     &mut NoObserver).unwrap();
/// assert!(r.status.converged());
/// // 20 steps of 0.1 u reach 1 with u = 0.5 everywhere: J = 20 * 0.25, λ = -dJ/dx_T = -10
/// // (J is within |λ| times the violation of 5)
/// assert!(r.max_violation < 1e-6 && (r.cost - 5.0).abs() < 1e-5);
/// assert!((r.multipliers.eq(20)[0] + 10.0).abs() < 1e-4);
/// ```
pub fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: AlOptions,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<ConstrainedResult, SolverError> {
    options.validate()?;
    problem.check_controls(initial_controls)?;
    let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon());
    let dims = (nx, nu, horizon);
    let set = problem.constraints();
    let (qp_bounds, al_bounds) = match options.bounds {
        BoundsTreatment::StageQp => (problem.bounds(), None),
        BoundsTreatment::AugmentedLagrangian => (None, problem.bounds()),
    };
    let mut mult = Multipliers::zeros(set, nu, horizon);
    let mut values = mult.clone();
    let mut rho = options.initial_penalty;
    let mut controls = initial_controls.to_vec();
    let mut trace = Vec::new();
    let mut outer = Vec::new();
    let mut best: Option<(f64, ConstrainedResult)> = None;
    let mut prev_violation = f64::INFINITY;
    let constrained = set.is_some() || al_bounds.is_some();
    // the violation at the start: a non-finite constraint is an error before any solve
    let start = problem.rollout(&controls)?;
    evaluate_all(
        set,
        al_bounds,
        dims,
        (&start.states, &controls),
        &mut values,
    )?;
    let mut status = ConstrainedStatus::OuterIterationLimit;
    for j in 0..options.max_outer_iterations {
        let model = Augmented {
            inner: problem.model(),
            set,
            bounds: al_bounds,
            mult: &mult,
            rho,
            horizon,
        };
        let mut inner_problem = Problem::new(model, problem.x0().to_vec(), horizon)?;
        if let Some(b) = qp_bounds {
            inner_problem = inner_problem.with_control_bounds(b.all_lo(), b.all_hi())?;
        }
        let mut inner_opts = options.inner;
        // inner solves as loose as the violation allows: gradient tolerance
        // min(1e-3, 0.1 × the last violation), at least the final one (as ALTRO tightens its
        // inner tolerances); measured on the al treatment, iLQR/DDP/SN inner iterations
        // unicycle-obstacles 829/656/662 -> 313/275/277, pendulum-reach 377/69/289 ->
        // 202/60/216, pendulum |u| <= 4 533/54/336 -> 230/44/216
        let final_tol = inner_opts
            .stopping
            .gradient_tol
            .min(options.stationarity_tol);
        // (with control limits only, the one engine solve keeps its own tolerance and its
        // status is the result's)
        inner_opts.stopping.gradient_tol = if constrained {
            final_tol.max((0.1 * prev_violation).min(1e-3))
        } else {
            options.inner.stopping.gradient_tol
        };
        let mut solver = Solver::new(&inner_problem, inner_opts, &controls)?;
        let inner_status = match solver.solve(observer) {
            Ok(s) => s,
            Err(e) => {
                if let (SolverError::NonFiniteDerivative { .. }, Some(set)) = (&e, set) {
                    check_jacobians(set, dims, (solver.states(), solver.controls()))?;
                }
                return Err(e);
            }
        };
        let inner = solver.result();
        if let (Status::NonFiniteDerivatives { .. }, Some(set)) = (inner_status, set) {
            check_jacobians(set, dims, (solver.states(), solver.controls()))?;
        }
        drop(solver);
        trace.extend_from_slice(&inner.trace);
        controls.copy_from_slice(&inner.controls);
        let violation = evaluate_all(
            set,
            al_bounds,
            dims,
            (&inner.states, &controls),
            &mut values,
        )?;
        // multiplier updates: λ ← λ + ρ h, μ ← max(0, μ + ρ g)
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
        let cost = problem.rollout(&controls)?.cost;
        // ∇_U L with the updated multipliers is the inner gradient (exactly, see the module)
        let stationarity = inner.gradient_norm;
        let mut report = ConstrainedResult {
            status: ConstrainedStatus::OuterIterationLimit,
            cost,
            max_violation: violation,
            stationarity,
            multipliers: mult.clone(),
            inner,
            trace: Vec::new(),
            outer: Vec::new(),
        };
        if let Some(b) = qp_bounds {
            stage_qp_multipliers(nu, &mut report, b);
        }
        let active = mult
            .ineq
            .iter()
            .chain(&mult.bounds)
            .filter(|m| **m > 0.0)
            .count();
        let clamped = qp_bounds.map_or(0, |b| b.active(&controls, 0.0));
        outer.push(OuterRecord {
            outer: j,
            penalty: rho,
            inner_iterations: report.inner.iterations,
            inner_status,
            cost,
            max_violation: violation,
            stationarity,
            active_inequalities: active,
            clamped_controls: clamped,
        });
        let stationary = stationarity <= options.stationarity_tol * cost.abs().max(1.0);
        let feasible = violation <= options.violation_tol;
        let merit = (violation / options.violation_tol)
            .max(stationarity / (options.stationarity_tol * cost.abs().max(1.0)));
        let merit = if merit.is_nan() { f64::INFINITY } else { merit };
        if best.as_ref().is_none_or(|(m, _)| merit <= *m) {
            best = Some((merit, report));
        }
        let failure = !matches!(
            inner_status,
            Status::Converged | Status::Stalled | Status::MaxIterations | Status::LineSearchFailed
        );
        if failure {
            status = ConstrainedStatus::Inner(inner_status);
            break;
        }
        if !constrained {
            // only stage-QP limits: one engine solve is the whole solve, and its status
            // (first-order optimality by its own rule, the projected gradient) is the result's
            status = if inner_status.converged() {
                ConstrainedStatus::Converged
            } else {
                ConstrainedStatus::Inner(inner_status)
            };
            break;
        }
        if feasible && stationary {
            status = ConstrainedStatus::Converged;
            break;
        }
        if !feasible && violation > options.violation_decrease * prev_violation {
            if rho >= options.penalty_max {
                status = ConstrainedStatus::PenaltyLimit;
                break;
            }
            rho = (rho * options.penalty_factor).min(options.penalty_max);
        }
        prev_violation = violation;
    }
    let (_, mut result) = best.expect("at least one outer iteration ran");
    result.status = status;
    if status == ConstrainedStatus::Converged {
        // the converged iterate is the last one, which `best` holds unless an earlier one
        // had a smaller merit; either meets both tolerances
        debug_assert!(result.max_violation <= options.violation_tol);
    } else if constrained
        && result.max_violation <= options.violation_tol
        && result.stationarity <= options.stationarity_tol * result.cost.abs().max(1.0)
    {
        // the best iterate met both tolerances although the last one did not
        result.status = ConstrainedStatus::Converged;
    }
    result.trace = trace;
    result.outer = outer;
    Ok(result)
}

/// The multipliers of the stage-QP limits at the returned iterate: at a control on its lower
/// limit `μ_lo = max(0, g)`, on its upper limit `μ_hi = max(0, -g)`, `g` the gradient of the
/// augmented cost (so that `g - μ_lo + μ_hi = 0` there).
fn stage_qp_multipliers(nu: usize, report: &mut ConstrainedResult, b: &ControlBounds) {
    let g = &report.inner.gradient;
    for (i, u) in report.inner.controls.iter().enumerate() {
        let (t, j) = (i / nu, i % nu);
        let (lo, hi) = (b.lo(t)[j], b.hi(t)[j]);
        report.multipliers.bounds[2 * i] = if *u <= lo { g[i].max(0.0) } else { 0.0 };
        report.multipliers.bounds[2 * i + 1] = if *u >= hi { (-g[i]).max(0.0) } else { 0.0 };
    }
}
