//! What a solve reports: a status, the result and one record per iteration.

/// Which stopping rule declared convergence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConvergedBy {
    /// `||c_u + f_u' λ_{t+1}||_∞ <= gradient_tol`
    Gradient,
    /// `|dJ(1)| <= predicted_tol · max(1, |J|)`
    PredictedReduction,
    /// an accepted step changed J by at most `cost_change_tol · max(1, |J|)`
    CostChange,
}

/// How a solve ended. Every outcome still leaves the best iterate in the result.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// converged by a stopping rule
    Converged(ConvergedBy),
    /// the iteration limit was reached
    MaxIterations,
    /// no step size on the schedule was accepted
    LineSearchFailed,
    /// the Levenberg-Marquardt μ exceeded its maximum
    RegularizationLimit,
    /// the wall-clock limit was reached
    TimeLimit,
    /// `Q_uu` became non-finite: the iterates diverged (possible without regularization)
    Diverged,
    /// an observer asked to stop
    StoppedByObserver,
}

impl Status {
    /// `true` for [`Status::Converged`].
    pub fn converged(self) -> bool {
        matches!(self, Status::Converged(_))
    }

    /// A short name: `converged (gradient)`, `max iterations`, ...
    pub fn name(self) -> &'static str {
        match self {
            Status::Converged(ConvergedBy::Gradient) => "converged (gradient)",
            Status::Converged(ConvergedBy::PredictedReduction) => "converged (predicted reduction)",
            Status::Converged(ConvergedBy::CostChange) => "converged (cost change)",
            Status::MaxIterations => "max iterations",
            Status::LineSearchFailed => "line search failed",
            Status::RegularizationLimit => "regularization limit",
            Status::TimeLimit => "time limit",
            Status::Diverged => "diverged",
            Status::StoppedByObserver => "stopped by observer",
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
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞` at iterate k
    pub gradient_norm: f64,
    /// the curvature in force (Hybrid switches)
    pub gauss_newton: bool,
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
            gradient_norm: f64::NAN,
            gauss_newton: true,
            timings: Timings::default(),
        }
    }
}

/// The outcome of a solve: the best iterate found, its gains and the trace.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveResult {
    /// how it ended
    pub status: Status,
    /// iterations run
    pub iterations: usize,
    /// `J` of the returned iterate
    pub cost: f64,
    /// `(T+1)*nx` states, stage-major
    pub states: Vec<f64>,
    /// `T*nu` controls, stage-major
    pub controls: Vec<f64>,
    /// feedback gains `K_t` (nu×nx, column-major), `T*nu*nx`, from the last backward sweep
    pub feedback: Vec<f64>,
    /// feedforward terms `k_t`, `T*nu`, from the last backward sweep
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
