//! What a solve reports: a status, the result and one record per iteration.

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
    /// backward sweeps (all retries)
    pub backward: f64,
    /// forward passes (all line-search trials)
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
    /// the step taken was the Gauss-Newton fallback's ([`Options::gauss_newton_fallback`](crate::Options::gauss_newton_fallback))
    pub gauss_newton_fallback: bool,
    /// timings
    pub timings: Timings,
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
        }
    }
}

/// The outcome of a solve: the returned iterate (the last one if converged, else the best
/// accepted), its gradient and gains, and the trace.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveResult {
    /// how it ended
    pub status: Status,
    /// iterations run
    pub iterations: usize,
    /// `J` of the returned iterate
    pub cost: f64,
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
    /// one record per iteration
    pub trace: Vec<IterationRecord>,
    /// per-stage `Q_uu` eigenvalues (`T*nu`, ascending per stage) at the requested iteration
    pub quu_profile: Option<Vec<f64>>,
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
