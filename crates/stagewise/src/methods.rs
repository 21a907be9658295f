//! The paper's methods as named presets of the engine's [`Options`].
//!
//! | method | curvature `w` | forward pass |
//! |---|---|---|
//! | `ilqr` | 0 (Gauss-Newton) | nonlinear |
//! | `ddp` | `v_{t+1}` | nonlinear |
//! | `sn` (Stagewise Newton, Pantoja) | costate `λ_{t+1}` | linear |
//! | `mixed` (Liao & Shoemaker) | costate `λ_{t+1}` | nonlinear |
//! | `sqp` (Newton-SQP) | previous QP multipliers | linear |
//! | `hybrid` | DDP, then 0 once the accepted `a` < 0.1 | nonlinear |
//!
//! Every preset uses the robust defaults: adaptive Levenberg-Marquardt regularization, the
//! Armijo-type line search (`actual/predicted >= 1e-4` with a cost decrease) from `a = 1`, and
//! the default stopping rules. The paper's unregularized settings are
//! `regularization = Regularization::None` (`--regularization none`) with
//! [`LineSearch::paper`](crate::LineSearch::paper).

use crate::options::{
    ConstraintOptions, Curvature, LineSearch, Options, ParseNameError, Propagation, Regularization,
    StepSolver, Stopping,
};

/// A method of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// iterative LQR: Gauss-Newton Hessian
    Ilqr,
    /// differential dynamic programming
    Ddp,
    /// Stagewise Newton (Pantoja)
    StagewiseNewton,
    /// Liao & Shoemaker's Mixed: SN backward, nonlinear forward
    Mixed,
    /// Newton-SQP: multipliers carried from the previous QP
    Sqp,
    /// DDP until the accepted step size falls below a threshold, then iLQR
    Hybrid,
}

impl Method {
    /// All methods, in the paper's order.
    pub const ALL: [Method; 6] = [
        Method::Ilqr,
        Method::Ddp,
        Method::StagewiseNewton,
        Method::Mixed,
        Method::Sqp,
        Method::Hybrid,
    ];

    /// The CLI name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Ilqr => "ilqr",
            Method::Ddp => "ddp",
            Method::StagewiseNewton => "sn",
            Method::Mixed => "mixed",
            Method::Sqp => "sqp",
            Method::Hybrid => "hybrid",
        }
    }

    /// Parses a CLI name (as [`FromStr`](std::str::FromStr)).
    pub fn from_name(name: &str) -> Option<Self> {
        name.parse().ok()
    }

    /// The preset.
    pub fn options(self) -> Options {
        let (curvature, propagation) = match self {
            Method::Ilqr => (Curvature::GaussNewton, Propagation::Nonlinear),
            Method::Ddp | Method::Hybrid => (Curvature::ValueGradient, Propagation::Nonlinear),
            Method::StagewiseNewton => (Curvature::Costate, Propagation::Linear),
            Method::Mixed => (Curvature::Costate, Propagation::Nonlinear),
            Method::Sqp => (Curvature::Multipliers, Propagation::Linear),
        };
        Options {
            curvature,
            propagation,
            regularization: Regularization::levenberg_marquardt(),
            line_search: LineSearch::default(),
            stopping: Stopping::default(),
            switch_to_gauss_newton_below: (self == Method::Hybrid).then_some(0.1),
            step: StepSolver::Riccati,
            gauss_newton_fallback: true,
            quu_eigenvalues: false,
            quu_profile_iteration: None,
            fixed_size_kernels: true,
            square_root: true,
            threads: None,
            constraints: ConstraintOptions::default(),
        }
    }
}

/// The default options are iLQR's preset.
impl Default for Options {
    fn default() -> Self {
        Method::Ilqr.options()
    }
}

impl std::str::FromStr for Method {
    type Err = ParseNameError;
    /// The CLI names: `ilqr`, `ddp`, `sn`, `mixed`, `sqp`, `hybrid`.
    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| {
                ParseNameError::new("method", name, "ilqr, ddp, sn, mixed, sqp or hybrid")
            })
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}
