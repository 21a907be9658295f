//! The engine's configuration: a method is a choice of curvature source, forward propagation,
//! regularization, line search and stopping rules.

use crate::error::SolverError;

/// Which second-order dynamics term enters the Q-function: the weight vector `w_{t+1}` of
/// `w·f_xx`, `w·f_ux`, `w·f_uu` in
/// `Q_xx = c_xx + f_x' S f_x + w·f_xx` (likewise `Q_ux`, `Q_uu`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Curvature {
    /// `w = 0`: Gauss-Newton (iLQR).
    GaussNewton,
    /// `w = v_{t+1}`, the value gradient of this backward sweep (DDP).
    ValueGradient,
    /// `w = λ_{t+1}`, the costate of the nominal trajectory:
    /// `λ_T = C_T,x`, `λ_t = c_x + f_x' λ_{t+1}` (Stagewise Newton, Mixed).
    Costate,
    /// `w` = the multipliers of the previous QP solution, `λ_t = v_t + S_t δx_t`; the costate on
    /// the first iteration (Newton-SQP).
    Multipliers,
}

/// How the forward pass propagates the state perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Propagation {
    /// `u_t = ū_t + a k_t + K_t (x_t - x̄_t)`, `x_{t+1} = f(x_t, u_t)` (iLQR, DDP, Mixed).
    Nonlinear,
    /// `δu_t = a k_t + K_t δx̂_t`, `δx̂_{t+1} = f_x δx̂_t + f_u δu_t`; then the new controls
    /// are rolled out through the true dynamics (Stagewise Newton, Newton-SQP).
    Linear,
}

/// How `Q_uu` is made invertible (and the step a descent direction).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Regularization {
    /// None (the paper's unregularized runs). If `Q_uu` is indefinite but invertible the step is
    /// still computed (through its eigendecomposition) and the trace records it; a singular
    /// `Q_uu` is an error naming stage and iteration.
    None,
    /// `Q_uu + β I` only where `Q_uu` is not positive definite, `β = -λ_min(Q_uu) + f` with
    /// `f = max(margin, 1e-3 max|λ(Q_uu)|)` (the paper's iLQR setting for Test Problem 4; the
    /// relative floor keeps `Q̃_uu^{-1}` bounded).
    ShiftIfIndefinite {
        /// added to `-λ_min`
        margin: f64,
    },
    /// Eigenvalue modification for DDP: `Q_uu = V diag(λ) V'` is replaced by
    /// `V diag(max(|λ_i|, f)) V'`, `f = max(δ, 1e-3 max|λ|)`, where `Q_uu` is not positive
    /// definite (a per-stage shift of the offending eigenvalues in the spirit of Liao &
    /// Shoemaker's shift schemes, whose exact schedule the paper does not give).
    EigenShift {
        /// smallest eigenvalue kept
        delta: f64,
    },
    /// Adaptive Levenberg-Marquardt on the value Hessian (Tassa, Erez & Todorov 2012), with
    /// the same μ on the controls: `Q̃_uu = Q_uu + μ (f_u'f_u + I)`, `Q̃_ux = Q_ux + μ f_u'f_x`
    /// in the gains (the value-Hessian shift `S + μI` alone cannot make `Q_uu` positive
    /// definite when `f_u` is rank deficient, as in Test Problem 4 whose F has rank 2); μ grows by a factor
    /// that itself grows (`Δ ← max(Δ0, Δ Δ0)`, `μ ← max(μ_min, μ Δ)`) when a backward sweep
    /// meets a non-positive-definite `Q̃_uu` or the line search fails, and shrinks
    /// (`Δ ← min(1/Δ0, Δ/Δ0)`, `μ ← μ Δ`, 0 below μ_min) after an accepted step.
    LevenbergMarquardt {
        /// μ at the start
        initial: f64,
        /// below this μ is 0
        min: f64,
        /// above this the iteration fails (status `RegularizationLimit`)
        max: f64,
        /// Δ0 > 1
        factor: f64,
    },
}

impl Regularization {
    /// The robust default: Levenberg-Marquardt starting at 0 (so a problem that needs none
    /// gets none), `μ_min = 1e-6`, `μ_max = 1e10`, `Δ0 = 1.6`.
    pub const fn levenberg_marquardt() -> Self {
        Regularization::LevenbergMarquardt {
            initial: 0.0,
            min: 1e-6,
            max: 1e10,
            factor: 1.6,
        }
    }

    /// Parses the CLI names `none`, `shift`, `eigen-shift`, `lm` (as [`FromStr`](std::str::FromStr)).
    pub fn from_name(name: &str) -> Option<Self> {
        name.parse().ok()
    }
}

impl std::str::FromStr for Regularization {
    type Err = ParseNameError;
    /// `none`, `shift` (`shift-if-indefinite`), `eigen-shift`, `lm` (`levenberg-marquardt`).
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Ok(match name {
            "none" => Regularization::None,
            "shift" | "shift-if-indefinite" => Regularization::ShiftIfIndefinite { margin: 1e-6 },
            "eigen-shift" => Regularization::EigenShift { delta: 1e-6 },
            "lm" | "levenberg-marquardt" => Self::levenberg_marquardt(),
            _ => {
                return Err(ParseNameError::new(
                    "regularization",
                    name,
                    "none, shift, eigen-shift or lm",
                ))
            }
        })
    }
}

/// Where each iteration's backtracking starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlphaStart {
    /// At `a = 1` every iteration.
    One,
    /// At the step size accepted last (the "cooling" the paper plots).
    Last,
}

/// Backtracking on the step size `a`: `a = a0, a0 ρ, a0 ρ², ...` while `a >= min_alpha`, at
/// most `max_trials` forward passes, accepting the first `a` with
/// `(J(a) - J) / dJ(a) >= accept_ratio` where `dJ(a) = a d1 + a²/2 d2` is the predicted change,
/// and, if `require_decrease`, `J(a) < J`.
///
/// Where the full step's predicted change is within rounding of the cost, `|dJ(1)| <=
/// predicted_tol · max(1, |J|)` ([`Stopping::predicted_tol`]), the cost cannot judge the step:
/// it is accepted if `J(a) - J` is within the same bound (the gradient then decides whether it
/// was progress, see [`Stopping::stall_iterations`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineSearch {
    /// ρ in (0, 1), default 1/2
    pub factor: f64,
    /// smallest step tried, default 1e-8
    pub min_alpha: f64,
    /// threshold on actual/predicted, default 1e-4; the paper's rule is 0
    pub accept_ratio: f64,
    /// also require a cost decrease (default true; the paper's unregularized runs: false)
    pub require_decrease: bool,
    /// start each iteration at 1 (default) or at the last accepted `a`
    pub start: AlphaStart,
    /// forward passes per line search at most (default 40; 1 to 1000)
    pub max_trials: usize,
}

impl Default for LineSearch {
    fn default() -> Self {
        Self {
            factor: 0.5,
            min_alpha: 1e-8,
            accept_ratio: 1e-4,
            require_decrease: true,
            start: AlphaStart::One,
            max_trials: 40,
        }
    }
}

impl LineSearch {
    /// The paper's rule: reduce `a` while the ratio of actual to predicted change is below 0.
    pub fn paper() -> Self {
        Self {
            accept_ratio: 0.0,
            require_decrease: false,
            ..Self::default()
        }
    }
}

/// Stopping rules; every one is checked each iteration and the status says which fired.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stopping {
    /// iteration limit (default 1000: iLQR needs 471 iterations on the cart-pole, the Gauss-Newton
    /// fallback of SN and SQP 501 and 540); the trace grows as the iterations run
    pub max_iterations: usize,
    /// converged (the only way to [`Status::Converged`](crate::Status::Converged)) when
    /// `max_t ||c_u + f_u' λ_{t+1}||_∞ <= gradient_tol · max(1, min(|J|, |J_0|))` at the
    /// iterate, `J_0` the cost the solve started from (default 1e-7): first-order optimality
    /// relative to the cost's scale, which a cost running off to minus infinity cannot loosen
    pub gradient_tol: f64,
    /// the rounding level of the cost: a predicted change `|dJ(a)| <= predicted_tol · max(1, |J|)`
    /// is below what the cost can resolve (default 1e-12; see [`LineSearch`])
    pub predicted_tol: f64,
    /// an accepted step that changes J by at most `cost_change_tol · max(1, |J|)` made no
    /// measurable progress in the cost (default 1e-12)
    pub cost_change_tol: f64,
    /// [`Status::Stalled`](crate::Status::Stalled) after this many iterations in a row without
    /// progress: no measurable cost change and no gradient below 0.999 times the smallest seen
    /// (default 10)
    pub stall_iterations: usize,
    /// [`Status::Diverged`](crate::Status::Diverged) when a candidate's cost falls below this
    /// (default -1e30)
    pub min_cost: f64,
    /// [`Status::Diverged`](crate::Status::Diverged) when a candidate's state or control has an
    /// entry larger than this in absolute value (default 1e15)
    pub max_magnitude: f64,
    /// optional wall-clock limit in seconds
    pub time_limit: Option<f64>,
    /// before declaring convergence, check the gradient against central finite differences
    /// of the cost (the model's own values; steps `h = 1e-4, 1e-5, 1e-6` times `max(1, |u_i|)`
    /// and the Richardson extrapolations of the three): every component when `T*nu <= 256`
    /// (bound `|D_i J| <= 2 gradient_tol max(1, |J|)`), else the directional derivatives along
    /// the gradient and two seeded random directions (bound `|D_d J - g'd| <= gradient_tol
    /// max(1, |J|)`, `|d| = 1`). A mismatch is declared only where all three differences
    /// exceed the bound and so does the extrapolation by more than three times its estimated
    /// error (the spread of the two extrapolations and the rounding seen in the second
    /// differences): [`Status::DerivativeMismatch`](crate::Status::DerivativeMismatch). On
    /// an ill-conditioned cost (the cart-pole's second derivative along one control is 4.7e9
    /// at its optimum) that error is large and the check can only see large mismatches.
    /// Default true; it costs 2 rollouts a direction where the gradient is right (the middle
    /// step first; the other two only where it exceeds the bound), at most `6 T nu` (at most
    /// 1536) or 18, once per solve.
    pub check_gradient: bool,
    /// multiple shooting: converged only when also every gap `|d_t|` (and the initial gap
    /// `x_0 - x̄_0`) is at most this, entry by entry (default 1e-9; a full step `a = 1`
    /// closes every gap exactly, see [`Solver::set_trajectory`](crate::Solver::set_trajectory))
    pub gap_tol: f64,
}

impl Default for Stopping {
    fn default() -> Self {
        Self {
            max_iterations: 1000,
            gradient_tol: 1e-7,
            predicted_tol: 1e-12,
            cost_change_tol: 1e-12,
            stall_iterations: 10,
            min_cost: -1e30,
            max_magnitude: 1e15,
            time_limit: None,
            check_gradient: true,
            gap_tol: 1e-9,
        }
    }
}

/// How the QP step is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepSolver {
    /// The backward Riccati sweep, O(T).
    Riccati,
    /// The direct sparse KKT solve of the same QP, the (m+2n)T system (only with
    /// [`Propagation::Linear`] and [`Regularization::None`]: it has no counterpart of the
    /// regularizations, which act on the Riccati sweep's `Q_uu`).
    Kkt,
}

impl std::str::FromStr for StepSolver {
    type Err = ParseNameError;
    /// `riccati` or `kkt`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "riccati" => Ok(StepSolver::Riccati),
            "kkt" => Ok(StepSolver::Kkt),
            _ => Err(ParseNameError::new("step", s, "riccati or kkt")),
        }
    }
}

/// Everything the engine is configured by. Methods are presets of this
/// ([`crate::Method::options`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    /// the second-order dynamics term
    pub curvature: Curvature,
    /// the forward pass
    pub propagation: Propagation,
    /// regularization of `Q_uu`
    pub regularization: Regularization,
    /// the line search
    pub line_search: LineSearch,
    /// the stopping rules
    pub stopping: Stopping,
    /// Hybrid: switch to Gauss-Newton curvature for good once an accepted step size is below
    /// this threshold
    pub switch_to_gauss_newton_below: Option<f64>,
    /// Riccati sweep or sparse KKT solve
    pub step: StepSolver,
    /// With an exact curvature (DDP, SN, Mixed, SQP): after the exact step's line search, also
    /// compute the Gauss-Newton step (iLQR's sweep and nonlinear forward pass) at the same
    /// iterate and take whichever gives the lower cost (default true; the trace counts the
    /// iterations that took it, [`IterationRecord::gauss_newton_fallback`](crate::IterationRecord::gauss_newton_fallback)).
    /// Far from the optimum the exact curvature can be indefinite or make the model too stiff
    /// for its step to get anywhere; near it the exact step wins and converges quadratically.
    /// Only with the Riccati step.
    pub gauss_newton_fallback: bool,
    /// record the minimum eigenvalue of `Q_uu` over stages every iteration (a diagnostic: it
    /// costs an eigenvalue decomposition of each `Q_uu` and takes the stages off the
    /// fixed-size kernels; default false, when the trace records NaN; `stagewise solve`
    /// turns it on)
    pub quu_eigenvalues: bool,
    /// record every stage's `Q_uu` eigenvalues at this iteration (the paper's Q_uu profile)
    pub quu_profile_iteration: Option<usize>,
    /// run the stages of small systems (`nx <= 16`, `nu <= 8`) in the fixed-size kernels of
    /// the engine, and the interior-point sweep's stages without equality rows (`nx <= 6`,
    /// `nu <= 3`) in its fixed-size stage (default true). Same equations, same results to
    /// rounding; `false` forces the general dynamic-size stage, e.g. to measure the kernels
    /// against it.
    pub fixed_size_kernels: bool,
    /// run the backward sweep's stages in square-root form where the value Hessian is
    /// positive definite (default true): `S_{t+1} = L L'`, one rank-n update and one Cholesky
    /// factorization of the stacked `[Q_uu Q_ux; Q_xu Q_xx]` (HPIPM's recursion, about 1.65x
    /// fewer flops at nu = nx/2). The classical stage runs, per stage, where `Q_uu` or
    /// `S_{t+1}` is not positive definite, under a Levenberg-Marquardt shift and on the sizes
    /// the fixed-size kernels cover; the trace counts the square-root stages. Same QP
    /// solution to rounding.
    pub square_root: bool,
    /// threads for the per-stage derivatives: `Some(n)` = n (`Some(1)` = serial); `None`
    /// (default) = all available cores when that pays for the whole iteration, else one. The
    /// choice is made once, from the first evaluation, which runs serially and is timed: all
    /// cores if it took at least 500 us and at least 1 us per KB of derivatives it wrote
    /// ([`Solver::parallel_derivatives`](crate::Solver::parallel_derivatives) tells). Models
    /// cheap per byte of output (LQRs, Test Problems 3 and 4) ran slower on two threads,
    /// derivatives evaluated on another core being read from that core's cache by the sweep;
    /// models integrated over many substeps (the pendulum, the cart-pole, Test Problem 1) ran
    /// 1.3-2x faster. Rayon's scheduler may
    /// allocate, the serial path never does. Results are bit-identical for any number of
    /// threads, so the choice changes only the time.
    pub threads: Option<usize>,
    /// how the problem's constraints are treated: control limits in the stage QP or in the
    /// augmented Lagrangian, and the outer loop's tolerances and penalty schedule (ignored by
    /// a problem without constraints)
    pub constraints: ConstraintOptions,
}

/// How control limits and general constraints are handled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoundsTreatment {
    /// the default, chosen per problem and method by [`resolve`](Self::resolve): control
    /// limits alone in the stage QP; general constraints by the interior-point method for
    /// the exact-curvature methods (DDP, SN, Mixed, SQP) and by the augmented Lagrangian for
    /// the Gauss-Newton ones (iLQR, Hybrid), whose interior-point iterations converge only
    /// linearly (docs/constraints.md, "The default treatment", has the measurements)
    #[default]
    Automatic,
    /// control limits in the stage QP of every backward sweep (projected Newton,
    /// control-limited DDP; every iterate is feasible), general constraints by the
    /// augmented Lagrangian
    StageQp,
    /// as the inequalities `u_lo - u <= 0`, `u - u_hi <= 0` of the augmented Lagrangian
    AugmentedLagrangian,
    /// as inequality rows of the interior-point method, which then treats the general
    /// constraints too ([`crate::constrained::ipm`])
    InteriorPoint,
}

impl BoundsTreatment {
    /// The treatment a solve uses: itself, or for [`Automatic`](Self::Automatic) the stage
    /// QP without general constraints and, with them, the interior-point method unless the
    /// method's curvature is Gauss-Newton at any point of the solve (`gauss_newton`: iLQR,
    /// and Hybrid, which switches to it), which get the augmented Lagrangian.
    pub fn resolve(self, general_constraints: bool, gauss_newton: bool) -> Self {
        match self {
            BoundsTreatment::Automatic if general_constraints && !gauss_newton => {
                BoundsTreatment::InteriorPoint
            }
            BoundsTreatment::Automatic => BoundsTreatment::StageQp,
            t => t,
        }
    }
    /// The CLI name: `auto`, `box`, `al` or `ipm`.
    pub fn name(self) -> &'static str {
        match self {
            BoundsTreatment::Automatic => "auto",
            BoundsTreatment::StageQp => "box",
            BoundsTreatment::AugmentedLagrangian => "al",
            BoundsTreatment::InteriorPoint => "ipm",
        }
    }
}

impl std::str::FromStr for BoundsTreatment {
    type Err = ParseNameError;
    /// `auto` (the default, [`BoundsTreatment::resolve`]), `box` (the stage QP), `al` (the
    /// augmented Lagrangian) or `ipm` (the interior-point method).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(BoundsTreatment::Automatic),
            "box" => Ok(BoundsTreatment::StageQp),
            "al" => Ok(BoundsTreatment::AugmentedLagrangian),
            "ipm" => Ok(BoundsTreatment::InteriorPoint),
            _ => Err(ParseNameError::new(
                "constraint treatment",
                s,
                "auto, box, al or ipm",
            )),
        }
    }
}

/// A name that [`FromStr`](std::str::FromStr) of a method or an option does not know: what
/// it names, the name given and the names it takes.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{got}`; choose {choices}")]
pub struct ParseNameError {
    /// what the name is of (`"method"`, `"regularization"`, ...)
    pub what: &'static str,
    /// the name given
    pub got: String,
    /// the names it takes, comma-separated
    pub choices: &'static str,
}

impl ParseNameError {
    pub(crate) fn new(what: &'static str, got: &str, choices: &'static str) -> Self {
        Self {
            what,
            got: got.to_string(),
            choices,
        }
    }
}

/// The augmented-Lagrangian outer loop around the engine for problems with general
/// constraints (see [`crate::constrained`]), and where control limits go.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConstraintOptions {
    /// where control limits and general constraints go ([`BoundsTreatment::Automatic`] by
    /// default)
    pub bounds: BoundsTreatment,
    /// converged when the largest violation `max(|h|, max(g, 0))` is at most this (1e-6)
    pub violation_tol: f64,
    /// and `||∇_U L||_∞ <= stationarity_tol · max(1, |J|)` (1e-6), with general constraints
    /// (control limits alone in the stage QP are one engine solve with the engine's own
    /// gradient tolerance)
    pub stationarity_tol: f64,
    /// the first penalty ρ (1)
    pub initial_penalty: f64,
    /// ρ ← factor ρ when the violation does not fall fast enough (10)
    pub penalty_factor: f64,
    /// the largest ρ (1e8): a violation above the tolerance at this ρ ends the solve with
    /// [`Status::PenaltyLimit`](crate::Status::PenaltyLimit)
    pub penalty_max: f64,
    /// "fast enough": the violation fell below this fraction of the previous one (0.25)
    pub violation_decrease: f64,
    /// the outer-iteration limit (50)
    pub max_outer_iterations: usize,
    /// the interior-point method's settings ([`BoundsTreatment::InteriorPoint`])
    pub ipm: IpmOptions,
}

impl Default for ConstraintOptions {
    fn default() -> Self {
        Self {
            bounds: BoundsTreatment::Automatic,
            violation_tol: 1e-6,
            stationarity_tol: 1e-6,
            initial_penalty: 1.0,
            penalty_factor: 10.0,
            penalty_max: 1e8,
            violation_decrease: 0.25,
            max_outer_iterations: 50,
            ipm: IpmOptions::default(),
        }
    }
}

impl ConstraintOptions {
    /// Checks every field's domain; the error names the field.
    pub fn validate(&self) -> Result<(), SolverError> {
        let bad = |field: &'static str, reason: &str| {
            Err(SolverError::InvalidOption {
                field,
                reason: reason.into(),
            })
        };
        let positive = |v: f64| v > 0.0 && v.is_finite();
        if !positive(self.violation_tol) {
            return bad("constraints.violation_tol", "must be finite and > 0");
        }
        if !positive(self.stationarity_tol) {
            return bad("constraints.stationarity_tol", "must be finite and > 0");
        }
        if !positive(self.initial_penalty) {
            return bad("constraints.initial_penalty", "must be finite and > 0");
        }
        if !(self.penalty_factor > 1.0 && self.penalty_factor.is_finite()) {
            return bad("constraints.penalty_factor", "must be finite and > 1");
        }
        if !(self.penalty_max >= self.initial_penalty && self.penalty_max.is_finite()) {
            return bad(
                "constraints.penalty_max",
                "must be finite and >= initial_penalty",
            );
        }
        if !(self.violation_decrease > 0.0 && self.violation_decrease < 1.0) {
            return bad("constraints.violation_decrease", "must be in (0, 1)");
        }
        if self.max_outer_iterations == 0 {
            return bad("constraints.max_outer_iterations", "must be at least 1");
        }
        self.ipm.validate()
    }
}

/// How the barrier parameter `μ` falls.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BarrierUpdate {
    /// Fiacco-McCormick: `μ` is kept until the barrier problem's KKT error is at most `10 μ`,
    /// then `μ ← max(tol/10, min(0.2 μ, μ^1.5))` (IPOPT's default)
    Monotone,
    /// adaptive, each iteration: `μ = σ s'z/m`, `σ = 0.1 min(0.05 (1-ξ)/ξ, 2)³`,
    /// `ξ = min_i s_i z_i / (s'z/m)` (the LOQO rule, IPOPT's `mu_oracle loqo`)
    Adaptive,
}

/// The interior-point method's settings (IPOPT's names and defaults where it has them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IpmOptions {
    /// the scaled KKT error to reach (IPOPT's `tol`, here 1e-8)
    pub tol: f64,
    /// the looser level of [`Status::Acceptable`](crate::Status::Acceptable) (IPOPT's `acceptable_tol`, 1e-6)
    pub acceptable_tol: f64,
    /// iterations in a row at the acceptable level before stopping there (IPOPT: 15)
    pub acceptable_iter: usize,
    /// iteration limit
    pub max_iterations: usize,
    /// the initial barrier parameter (IPOPT's `mu_init`, 0.1)
    pub mu_init: f64,
    /// how `μ` falls
    pub barrier: BarrierUpdate,
    /// the least slack of the initial point (IPOPT's `bound_push`, 1e-2)
    pub bound_push: f64,
    /// the initial inequality multipliers (IPOPT's `bound_mult_init_val`, 1)
    pub mult_init: f64,
}

impl Default for IpmOptions {
    fn default() -> Self {
        Self {
            tol: 1e-8,
            acceptable_tol: 1e-6,
            acceptable_iter: 15,
            max_iterations: 500,
            mu_init: 0.1,
            barrier: BarrierUpdate::Monotone,
            bound_push: 1e-2,
            mult_init: 1.0,
        }
    }
}

impl IpmOptions {
    /// `Err` naming the first setting out of its domain.
    pub fn validate(&self) -> Result<(), SolverError> {
        let bad = |field, reason: &str| {
            Err(SolverError::InvalidOption {
                field,
                reason: reason.to_string(),
            })
        };
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(self.tol) {
            return bad("constraints.ipm.tol", "must be positive and finite");
        }
        if !positive(self.acceptable_tol) || self.acceptable_tol < self.tol {
            return bad(
                "constraints.ipm.acceptable_tol",
                "must be finite and at least tol",
            );
        }
        if !positive(self.mu_init) {
            return bad("constraints.ipm.mu_init", "must be positive and finite");
        }
        if !positive(self.bound_push) {
            return bad("constraints.ipm.bound_push", "must be positive and finite");
        }
        if !positive(self.mult_init) {
            return bad("constraints.ipm.mult_init", "must be positive and finite");
        }
        Ok(())
    }
}

/// The error of a setting out of its domain, naming the field.
fn invalid(field: &'static str, reason: String) -> Result<(), SolverError> {
    Err(SolverError::InvalidOption { field, reason })
}

impl LineSearch {
    /// Checks each parameter's domain; the error names the field.
    pub fn validate(&self) -> Result<(), SolverError> {
        let (ls, bad) = (self, invalid);
        if !(ls.factor > 0.0 && ls.factor < 1.0) {
            return bad(
                "line_search.factor",
                format!("must be in (0, 1), got {}", ls.factor),
            );
        }
        if !(ls.min_alpha > 0.0 && ls.min_alpha <= 1.0) {
            return bad(
                "line_search.min_alpha",
                format!("must be in (0, 1], got {}", ls.min_alpha),
            );
        }
        if !(ls.accept_ratio >= 0.0 && ls.accept_ratio < 1.0) {
            return bad(
                "line_search.accept_ratio",
                format!("must be in [0, 1), got {}", ls.accept_ratio),
            );
        }
        if !(1..=1000).contains(&ls.max_trials) {
            return bad(
                "line_search.max_trials",
                format!("must be in 1..=1000, got {}", ls.max_trials),
            );
        }
        Ok(())
    }
}

impl Stopping {
    /// Checks each rule's domain; the error names the field.
    pub fn validate(&self) -> Result<(), SolverError> {
        let (st, bad) = (self, invalid);
        for (field, v) in [
            ("stopping.gradient_tol", st.gradient_tol),
            ("stopping.predicted_tol", st.predicted_tol),
            ("stopping.cost_change_tol", st.cost_change_tol),
            ("stopping.gap_tol", st.gap_tol),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(field, format!("must be finite and >= 0, got {v}"));
            }
        }
        if st.stall_iterations == 0 {
            return bad("stopping.stall_iterations", "must be at least 1".into());
        }
        if !(st.min_cost < 0.0) {
            return bad(
                "stopping.min_cost",
                format!("must be negative (-inf allowed), got {}", st.min_cost),
            );
        }
        if !(st.max_magnitude > 0.0) {
            return bad(
                "stopping.max_magnitude",
                format!("must be positive (inf allowed), got {}", st.max_magnitude),
            );
        }
        if let Some(t) = st.time_limit {
            if !(t > 0.0) {
                return bad("stopping.time_limit", format!("must be > 0, got {t}"));
            }
        }
        Ok(())
    }
}

impl Regularization {
    /// Checks the rule's parameters; the error names the field.
    pub fn validate(&self) -> Result<(), SolverError> {
        let bad = invalid;
        match *self {
            Regularization::ShiftIfIndefinite { margin }
                if !(margin > 0.0 && margin.is_finite()) =>
            {
                return bad(
                    "regularization.margin",
                    format!("must be > 0, got {margin}"),
                );
            }
            Regularization::EigenShift { delta } if !(delta > 0.0 && delta.is_finite()) => {
                return bad("regularization.delta", format!("must be > 0, got {delta}"));
            }
            Regularization::LevenbergMarquardt {
                initial,
                min,
                max,
                factor,
            } => {
                if !(factor > 1.0 && factor.is_finite()) {
                    return bad(
                        "regularization.factor",
                        format!("must be > 1, got {factor}"),
                    );
                }
                if !(min > 0.0 && max > min && max.is_finite() && initial >= 0.0 && initial <= max)
                {
                    return bad(
                        "regularization",
                        format!("need 0 < min < max < inf and 0 <= initial <= max, got initial={initial}, min={min}, max={max}"),
                    );
                }
            }
            _ => {}
        }
        Ok(())
    }
}

impl Options {
    /// Checks every setting; the error names the field.
    pub fn validate(&self) -> Result<(), SolverError> {
        let bad = invalid;
        self.line_search.validate()?;
        self.stopping.validate()?;
        self.regularization.validate()?;
        if self.step == StepSolver::Kkt && self.propagation != Propagation::Linear {
            return bad(
                "step",
                "the sparse KKT step (the CLI's --step kkt) computes the step of the methods \
                 with linear propagation only, sn and sqp; use the Riccati step (--step \
                 riccati) with ilqr, ddp, mixed and hybrid"
                    .into(),
            );
        }
        if self.step == StepSolver::Kkt && self.regularization != Regularization::None {
            return bad(
                "step",
                "the KKT step is unregularized (it solves the QP as it is): set regularization = None".into(),
            );
        }
        if self.threads == Some(0) {
            return bad("threads", "must be at least 1".into());
        }
        self.constraints.validate()?;
        if let Some(a) = self.switch_to_gauss_newton_below {
            if !(a > 0.0 && a <= 1.0) {
                return bad(
                    "switch_to_gauss_newton_below",
                    format!("must be in (0, 1], got {a}"),
                );
            }
        }
        Ok(())
    }
}
