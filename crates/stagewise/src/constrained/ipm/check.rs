//! The finite-difference check of a converged interior-point solve
//! ([`Stopping::check_gradient`](crate::options::Stopping::check_gradient), on by default),
//! so that derivatives that do not describe the model end in
//! [`Status::DerivativeMismatch`] as they do for the engine and the augmented Lagrangian.
//!
//! At a first-order point `(U, λ, μ)` the gradient of the augmented Lagrangian
//! `L_A(U) = J(U) + λ'h + ρ/2 |h|² + Σ ψ(g, μ)` along the rollout of `U` is the gradient of
//! the Lagrangian `∇J + Σ λ ∇h + Σ max(0, μ + ρ g) ∇g`, zero for any `ρ` (`h = 0`, and
//! `max(0, μ + ρ g) = μ` on the active rows, `0` on the slack ones, up to the barrier's
//! `O(μ_barrier)`). So the engine's own check ([`Solver::solve`] with its
//! `check_gradient`) on [`Augmented`] at the returned multipliers (`ρ = 1`, the limits among
//! its rows) tests the model's derivatives at the returned point: central differences of the
//! true `L_A` against its gradient from the derivatives, component by component with
//! Richardson extrapolation. Where the engine finds `L_A`'s gradient above its tolerance
//! (the interior point converged on its scaled error only) the check is inconclusive and
//! the status stays.

use super::super::augmented::{AlParams, Augmented};
use crate::error::SolverError;
use crate::model::Problem;
use crate::observer::NoObserver;
use crate::options::{BoundsTreatment, Curvature, Options};
use crate::result::{SolveResult, Status};
use crate::{Differentiable, Solver};

/// `Some(true)` when the derivatives agree with finite differences at `result`'s point,
/// `Some(false)` when they do not, `None` when the check cannot tell (see the module).
pub(super) fn derivatives_agree<M: Differentiable>(
    problem: &Problem<M>,
    options: &Options,
    result: &SolveResult,
) -> Result<Option<bool>, SolverError> {
    let Some(multipliers) = result.multipliers() else {
        return Ok(None);
    };
    let params = AlParams::new(multipliers.clone(), 1.0);
    let model = Augmented::new(problem, &params, BoundsTreatment::AugmentedLagrangian);
    let inner = Problem::new(model, problem.x0().to_vec(), problem.horizon())?;
    // Gauss-Newton: the check needs the gradient only; one iteration at most (the first
    // linearization decides)
    let mut o = *options;
    o.curvature = Curvature::GaussNewton;
    o.switch_to_gauss_newton_below = None;
    o.gauss_newton_fallback = false;
    o.constraints.bounds = BoundsTreatment::AugmentedLagrangian;
    o.stopping.max_iterations = 1;
    o.stopping.check_gradient = true;
    o.stopping.time_limit = None;
    let mut solver = Solver::new(&inner, o, &result.controls)?;
    Ok(match solver.solve(&mut NoObserver)? {
        Status::Converged => Some(true),
        Status::DerivativeMismatch => Some(false),
        _ => None,
    })
}
