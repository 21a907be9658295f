//! What a solve reports: a status, the result and one record per iteration (with general
//! constraints, also the multipliers and one record per outer iteration).
//!
//! These types sit below the engine: the engine, the constrained outer loop, the observers
//! and every front end (the CLI's `--json`, Python) use them, and `SolveResult::to_json`
//! (feature `serde`) is the one serialization.

use crate::error::ModelError;
use crate::model::{ConstraintSet, Model, Problem};
use crate::options::BoundsTreatment;

/// How a solve ended. Every outcome leaves the returned iterate (the best one accepted) in the
/// result, and the result's gradient, gains and last trace record describe that iterate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// First-order optimality at the returned iterate: `max_t ||c_u + f_u' λ_{t+1}||_∞ <=
    /// gradient_tol · max(1, min(|J|, |J_0|))` ([`Stopping::gradient_tol`](crate::Stopping::gradient_tol)).
    Converged,
    /// No progress: [`Stopping::stall_iterations`](crate::Stopping::stall_iterations)
    /// iterations in a row changed the cost by at most `cost_change_tol · max(1, |J|)` without
    /// a gradient below 0.999 times the smallest so far, which is still above its tolerance (see the result's
    /// `gradient_norm`).
    Stalled,
    /// the iteration limit was reached
    MaxIterations,
    /// no step size on the schedule was accepted
    LineSearchFailed,
    /// the Levenberg-Marquardt μ exceeded its maximum
    RegularizationLimit,
    /// the wall-clock limit was reached
    TimeLimit,
    /// the iterates diverged: a candidate's cost fell below
    /// [`Stopping::min_cost`](crate::Stopping::min_cost), a state or control exceeded
    /// [`Stopping::max_magnitude`](crate::Stopping::max_magnitude) in absolute value, or
    /// `Q_uu` became non-finite; the last iterate within the bounds is returned
    Diverged,
    /// unregularized ([`Regularization::None`](crate::Regularization::None)): `Q_uu` is
    /// singular to rounding at this stage, no step exists
    SingularQuu {
        /// stage t
        stage: usize,
    },
    /// the model returned a non-finite derivative at the iterate, at this stage (T for the
    /// terminal cost); the iterate itself had a finite cost
    NonFiniteDerivatives {
        /// stage t
        stage: usize,
    },
    /// the sparse KKT system ([`StepSolver::Kkt`](crate::StepSolver::Kkt)) is singular
    SingularKkt,
    /// the model's gradient met the tolerance but central finite differences of its own cost
    /// disagree ([`Stopping::check_gradient`](crate::Stopping::check_gradient)): its
    /// derivatives are wrong, the iterate is not stationary
    DerivativeMismatch,
    /// an observer asked to stop
    StoppedByObserver,
    /// general constraints: the penalty ρ reached
    /// [`ConstraintOptions::penalty_max`](crate::options::ConstraintOptions::penalty_max)
    /// with the violation above its tolerance: the constraints may be infeasible
    PenaltyLimit,
    /// general constraints: [`ConstraintOptions::max_outer_iterations`](crate::options::ConstraintOptions::max_outer_iterations)
    /// outer iterations ran
    OuterIterationLimit,
    /// the interior-point method: primal infeasibility, scaled dual infeasibility and scaled
    /// complementarity each at most [`IpmOptions::acceptable_tol`](crate::options::IpmOptions::acceptable_tol)
    /// for [`IpmOptions::acceptable_iter`](crate::options::IpmOptions::acceptable_iter)
    /// iterations in a row (or at the iteration limit), not at `tol`: IPOPT's "solved to
    /// acceptable level"
    Acceptable,
    /// the interior-point method: the infeasibility `θ` is stationary at a positive value (no
    /// step of the linearized constraints reduces it): the problem is locally infeasible; the
    /// point returned is the least infeasible one found
    LocallyInfeasible,
    /// the interior-point method: no step size down to the filter's smallest is acceptable,
    /// and the restoration phase found no point the filter accepts
    RestorationFailed,
}

impl std::fmt::Display for Status {
    /// The short name, with the stage of a numerical failure: `singular Q_uu at stage 3`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.stage() {
            Some(t) => write!(f, "{} at stage {t}", self.name()),
            None => f.write_str(self.name()),
        }
    }
}

impl Status {
    /// `true` for [`Status::Converged`].
    pub fn converged(self) -> bool {
        matches!(self, Status::Converged)
    }

    /// A short name: `converged`, `stalled`, `max iterations`, ...
    pub fn name(self) -> &'static str {
        match self {
            Status::Converged => "converged",
            Status::Stalled => "stalled",
            Status::MaxIterations => "max iterations",
            Status::LineSearchFailed => "line search failed",
            Status::RegularizationLimit => "regularization limit",
            Status::TimeLimit => "time limit",
            Status::Diverged => "diverged",
            Status::SingularQuu { .. } => "singular Q_uu",
            Status::NonFiniteDerivatives { .. } => "non-finite derivatives",
            Status::SingularKkt => "singular KKT system",
            Status::DerivativeMismatch => "derivatives disagree with finite differences",
            Status::StoppedByObserver => "stopped by observer",
            Status::PenaltyLimit => "penalty limit (infeasible?)",
            Status::OuterIterationLimit => "outer iteration limit",
            Status::Acceptable => "acceptable",
            Status::LocallyInfeasible => "locally infeasible",
            Status::RestorationFailed => "restoration failed",
        }
    }

    /// The stage a numerical failure happened at ([`Status::SingularQuu`],
    /// [`Status::NonFiniteDerivatives`]).
    pub fn stage(self) -> Option<usize> {
        match self {
            Status::SingularQuu { stage } | Status::NonFiniteDerivatives { stage } => Some(stage),
            _ => None,
        }
    }
}

/// Wall-clock seconds of one iteration's phases.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timings {
    /// derivatives along the nominal trajectory (and the costate)
    pub derivatives: f64,
    /// backward sweeps (all retries, and the Gauss-Newton fallback's sweep)
    pub backward: f64,
    /// forward passes (all line-search trials, and the Gauss-Newton fallback's)
    pub forward: f64,
}

/// One iteration, taken at iterate `k` (where the derivatives were evaluated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationRecord {
    /// k = 0, 1, ...
    pub iteration: usize,
    /// `J` at iterate k
    pub cost: f64,
    /// `J` after the iteration (= `cost` if no step was accepted)
    pub new_cost: f64,
    /// `dJ(1) = d1 + d2/2`
    pub predicted_reduction: f64,
    /// `dJ(a)` at the accepted `a` (NaN if none)
    pub predicted_reduction_accepted: f64,
    /// `J(a) - J` at the accepted `a` (NaN if none)
    pub actual_reduction: f64,
    /// the accepted step size (0 if none)
    pub alpha: f64,
    /// forward passes tried
    pub line_search_trials: usize,
    /// the regularization in the accepted sweep: μ for Levenberg-Marquardt, the largest
    /// shift β over stages for the shift schemes, 0 for none
    pub regularization: f64,
    /// backward sweeps run (more than 1 when Levenberg-Marquardt retried)
    pub backward_sweeps: usize,
    /// smallest eigenvalue of the unregularized `Q_uu` over stages (NaN if not recorded)
    pub min_quu_eigenvalue: f64,
    /// stages where the unregularized `Q_uu` is not positive definite
    pub quu_not_pd: usize,
    /// controls the box QP clamped to a limit in the accepted sweep (0 without control limits)
    pub clamped_controls: usize,
    /// stages of the accepted sweep done in square-root form
    /// ([`Options::square_root`](crate::Options::square_root)); the others ran the classical stage
    pub square_root_stages: usize,
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞` at iterate k (projected onto the control limits, if any)
    pub gradient_norm: f64,
    /// multiple shooting: the largest |gap| of iterate k (0 in single shooting; see
    /// [`Solver::set_trajectory`](crate::Solver::set_trajectory))
    pub max_gap: f64,
    /// the curvature in force (Hybrid switches)
    pub gauss_newton: bool,
    /// the step taken was the Gauss-Newton fallback's ([`Options::gauss_newton_fallback`](crate::Options::gauss_newton_fallback));
    /// in the interior-point method: DDP's term failed the inertia test and the step took the
    /// dynamics multipliers' curvature instead (Hybrid: Gauss-Newton's)
    pub gauss_newton_fallback: bool,
    /// timings
    pub timings: Timings,
    /// the interior-point method's columns (`None` for the other solvers)
    pub barrier: Option<BarrierRecord>,
}

/// The interior-point method's part of an [`IterationRecord`] (IPOPT's columns; the step
/// size is the record's `alpha`, the inertia correction `δ_w` its `regularization`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BarrierRecord {
    /// primal infeasibility `max(|gaps|, |h|, |g + s|)` at iterate k
    pub inf_pr: f64,
    /// dual infeasibility `||∇L||_∞` at iterate k (unscaled)
    pub inf_du: f64,
    /// `max_i s_i z_i` at iterate k
    pub complementarity: f64,
    /// the barrier parameter of the step
    pub mu: f64,
    /// the step size of the inequality multipliers
    pub alpha_du: f64,
    /// whether the step was the restoration phase's
    pub restoration: bool,
}

impl IterationRecord {
    pub(crate) fn new(iteration: usize, cost: f64) -> Self {
        Self {
            iteration,
            cost,
            new_cost: cost,
            predicted_reduction: f64::NAN,
            predicted_reduction_accepted: f64::NAN,
            actual_reduction: f64::NAN,
            alpha: 0.0,
            line_search_trials: 0,
            regularization: 0.0,
            backward_sweeps: 0,
            min_quu_eigenvalue: f64::NAN,
            quu_not_pd: 0,
            clamped_controls: 0,
            square_root_stages: 0,
            gradient_norm: f64::NAN,
            max_gap: 0.0,
            gauss_newton: true,
            gauss_newton_fallback: false,
            timings: Timings::default(),
            barrier: None,
        }
    }
}

/// The outcome of a solve: the returned iterate (the last one if converged, else the best
/// accepted), its gradient and gains, and the trace; with constraints, their violation,
/// the Lagrangian's stationarity and the multipliers ([`SolveResult::constraints`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SolveResult {
    /// how it ended
    pub status: Status,
    /// iterations run (with general constraints: the engine iterations of every outer
    /// iteration together, the length of the trace but for the rows that check a returned
    /// iterate)
    pub iterations: usize,
    /// `J` of the returned iterate (the problem's own cost, without penalty terms)
    pub cost: f64,
    /// states per stage
    pub nx: usize,
    /// controls per stage
    pub nu: usize,
    /// control stages T
    pub horizon: usize,
    /// the largest |gap| of the returned iterate (multiple shooting; 0 in single shooting)
    pub max_gap: f64,
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞` at the returned iterate (NaN if its derivatives could
    /// not be evaluated)
    pub gradient_norm: f64,
    /// `dJ/du_t = c_u + f_u' λ_{t+1}` at the returned iterate (`T*nu`, not projected onto
    /// control limits; NaN if its derivatives could not be evaluated)
    pub gradient: Vec<f64>,
    /// stages where `Q_uu` of the last backward sweep at the returned iterate (before
    /// regularization) is not positive definite: with the exact curvatures at a stationary
    /// point, more than zero means a saddle, not a minimum
    pub quu_not_pd: usize,
    /// `(T+1)*nx` states, stage-major
    pub states: Vec<f64>,
    /// `T*nu` controls, stage-major
    pub controls: Vec<f64>,
    /// feedback gains `K_t` (nu×nx, column-major), `T*nu*nx`, of the backward sweep at the
    /// returned iterate
    pub feedback: Vec<f64>,
    /// feedforward terms `k_t`, `T*nu`, of the backward sweep at the returned iterate
    pub feedforward: Vec<f64>,
    /// the costate `λ_0..λ_T` (`(T+1)*nx`, `λ_T = C_T,x`, `λ_t = c_x + f_x' λ_{t+1}`) at the
    /// returned iterate (of the augmented cost with general constraints; empty if its
    /// derivatives could not be evaluated)
    pub costate: Vec<f64>,
    /// one record per iteration (every outer iteration's, in order)
    pub trace: Vec<IterationRecord>,
    /// per-stage `Q_uu` eigenvalues (`T*nu`, ascending per stage) at the requested iteration
    pub quu_profile: Option<Vec<f64>>,
    /// problems with control limits or general constraints: how they were treated, the
    /// violation, stationarity and multipliers at the returned iterate and the outer
    /// records (`None` without constraints)
    pub constraints: Option<ConstraintReport>,
}

/// What a solve with constraints reports beside the iterate.
#[derive(Debug, Clone, PartialEq)]
pub struct ConstraintReport {
    /// where the control limits went
    pub treatment: BoundsTreatment,
    /// `max(|h|, max(g, 0))` at the returned iterate, control limits included, and the
    /// largest |gap| of the dynamics where the iterate has gaps (a multiple-shooting start)
    pub max_violation: f64,
    /// `||∇_U L||_∞` at the returned iterate with its multipliers (projected onto the
    /// stage-QP limits)
    pub stationarity: f64,
    /// `max_j μ_j max(0, -g_j)` over the inequalities (and the limits the augmented
    /// Lagrangian treats) at the returned iterate: a slack inequality with a positive
    /// multiplier (0 for limits in the stage QP, whose multipliers are zero off the limits)
    pub complementarity: f64,
    /// the multipliers at the returned iterate
    pub multipliers: Multipliers,
    /// the interior-point method: the slacks `s = -g` of the inequality rows, stage by
    /// stage, each stage's general inequalities and then its limit rows (upper before lower
    /// where both are finite); empty for the other treatments
    pub slacks: Vec<f64>,
    /// one record per outer iteration
    pub outer: Vec<OuterRecord>,
}

impl SolveResult {
    /// Outer iterations of the augmented Lagrangian (1 for a problem whose only constraints
    /// are control limits in the stage QP, 0 without constraints).
    pub fn outer_iterations(&self) -> usize {
        self.constraints.as_ref().map_or(0, |c| c.outer.len())
    }
    /// The largest constraint violation at the returned iterate (0 without constraints).
    pub fn max_violation(&self) -> f64 {
        self.constraints.as_ref().map_or(0.0, |c| c.max_violation)
    }
    /// The multipliers, if the problem has constraints.
    pub fn multipliers(&self) -> Option<&Multipliers> {
        self.constraints.as_ref().map(|c| &c.multipliers)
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
    /// `max(|h|, max(g, 0))` over every constraint, the limits included, and the dynamics'
    /// largest |gap| (multiple shooting)
    pub max_violation: f64,
    /// `||∇_U L||_∞` with the updated multipliers (projected onto the stage-QP limits)
    pub stationarity: f64,
    /// `max_j μ_j max(0, -g_j)` with the updated multipliers
    pub complementarity: f64,
    /// inequalities (limits of the augmented Lagrangian included) with a positive multiplier
    pub active_inequalities: usize,
    /// controls at a limit of the stage QP
    pub clamped_controls: usize,
}

/// The multipliers of every constraint, flat per kind and stage-major: equalities `λ`,
/// inequalities `μ >= 0`, and control limits (`[μ_lo, μ_hi]` per control, `2*T*nu`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Multipliers {
    pub(crate) eq_off: Vec<usize>,
    pub(crate) ineq_off: Vec<usize>,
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
    pub fn for_problem<M: Model>(problem: &Problem<M>) -> Self {
        Self::zeros(problem.constraints(), problem.nu(), problem.horizon())
    }
    pub(crate) fn zeros(set: Option<&ConstraintSet>, nu: usize, horizon: usize) -> Self {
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
    /// Takes the values of `other`, of the same layout, without allocating.
    ///
    /// # Panics
    /// If the layouts differ.
    pub fn copy_from(&mut self, other: &Multipliers) {
        self.eq.copy_from_slice(&other.eq);
        self.ineq.copy_from_slice(&other.ineq);
        self.bounds.copy_from_slice(&other.bounds);
    }
    /// Checks that these multipliers can start a solve of `problem`: the layout of
    /// [`for_problem`](Self::for_problem) (the lists' lengths and the rows of each stage),
    /// finite entries, and `μ >= 0` for every inequality and limit. The error names the list
    /// or the entry (its constraint and stage).
    pub fn check_for<M: Model>(&self, problem: &Problem<M>) -> Result<(), ModelError> {
        let want = Self::for_problem(problem);
        let lists = [
            ("eq", self.eq.len(), want.eq.len()),
            ("ineq", self.ineq.len(), want.ineq.len()),
            ("bounds", self.bounds.len(), want.bounds.len()),
        ];
        for (what, got, expected) in lists {
            if got != expected {
                let reason = format!("{got} entries, the problem has {expected}");
                return Err(invalid_multipliers(what.into(), reason));
            }
        }
        if self.eq_off != want.eq_off || self.ineq_off != want.ineq_off || self.nu != want.nu {
            let reason = "made for a problem with other rows per stage (start from \
                          Multipliers::for_problem)";
            return Err(invalid_multipliers("the layout".into(), reason.into()));
        }
        let set = problem.constraints();
        let name = |eq: bool, i: usize| -> String {
            let off = if eq { &self.eq_off } else { &self.ineq_off };
            let t = off.partition_point(|&o| o <= i) - 1;
            let (sym, row) = (if eq { "λ" } else { "μ" }, i - off[t]);
            match set {
                Some(s) => format!(
                    "{sym} of {} at {}",
                    s.constraints().name(s.at(t), eq, row),
                    s.at(t)
                ),
                None => format!("{sym}[{row}] at stage {t}"),
            }
        };
        if let Some(i) = self.eq.iter().position(|v| !v.is_finite()) {
            return Err(invalid_multipliers(
                name(true, i),
                format!("{} is not finite", self.eq[i]),
            ));
        }
        if let Some(i) = self.ineq.iter().position(|v| !(*v >= 0.0 && v.is_finite())) {
            let reason = format!("{} is not a finite value >= 0", self.ineq[i]);
            return Err(invalid_multipliers(name(false, i), reason));
        }
        if let Some(i) = self
            .bounds
            .iter()
            .position(|v| !(*v >= 0.0 && v.is_finite()))
        {
            let side = if i % 2 == 0 { "lower" } else { "upper" };
            let (t, j) = (i / 2 / self.nu, i / 2 % self.nu);
            let what = format!("μ of the {side} limit of u_{t}[{j}]");
            let reason = format!("{} is not a finite value >= 0", self.bounds[i]);
            return Err(invalid_multipliers(what, reason));
        }
        Ok(())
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

fn invalid_multipliers(what: String, reason: String) -> ModelError {
    ModelError::InvalidMultipliers { what, reason }
}

impl SolveResult {
    /// The first iterate `k` whose cost agrees with the returned cost to `digits` significant
    /// digits, `|J_k - J| <= 5·10^{-digits} |J|` (the paper's tables print 7 digits). `J_k` is
    /// the cost at iteration k of the trace; the iterate after the last record counts as
    /// `trace.len()`.
    pub fn iterations_to_digits(&self, digits: i32) -> usize {
        let tol = 5.0 * 10f64.powi(-digits) * self.cost.abs();
        self.trace
            .iter()
            .map(|r| r.cost)
            .chain(std::iter::once(self.cost))
            .position(|c| (c - self.cost).abs() <= tol)
            .unwrap_or(self.trace.len())
    }
}

mod start;
pub use start::Start;

#[cfg(feature = "serde")]
mod json;
#[cfg(feature = "serde")]
pub use json::{ResultJson, TraceRecordJson};
