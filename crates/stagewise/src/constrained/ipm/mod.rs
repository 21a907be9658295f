//! A primal-dual interior-point method whose every step is one Riccati recursion: the
//! algorithm of IPOPT (A. Wächter and L. T. Biegler, "On the implementation of an
//! interior-point filter line-search algorithm for large-scale nonlinear programming",
//! Math. Program. 106, 2006), with the step computed as FATROP and HPIPM compute it.
//!
//! For `min J` subject to the dynamics, `h_t(x_t, u_t) = 0`, `g_t(x_t, u_t) <= 0` and the
//! control limits, every inequality row gets a slack, `g + s = 0`, `s > 0`, with the row's
//! multiplier `y` and the bound's `z > 0` (IPOPT's `y_d` and `v`; see [`point`]), and the
//! barrier problem `min J - μ Σ ln s` is solved for a decreasing sequence of `μ`. Each
//! iteration:
//!
//! 1. linearizes at the point ([`linearize`]): the Lagrangian's Hessian of the method's
//!    curvature (iLQR: Gauss-Newton; DDP, SN, Mixed, SQP, Hybrid: their dynamics term and the
//!    constraints' multiplier-weighted second derivatives);
//! 2. computes the Newton step of the barrier KKT system by one backward and one forward
//!    recursion ([`riccati`]: slacks and inequality multipliers eliminated stage by stage,
//!    the equalities exact in a generalized Riccati recursion), with inertia correction:
//!    `δ_w I` added to the Hessian and the general rows' slacks (IPOPT's rule: first `1e-4`,
//!    then ×100, ×8; later iterations start from a third of the last) until every stage's
//!    reduced Hessian is positive definite (DDP's retries take the dynamics multipliers'
//!    curvature in place of its own term);
//! 3. a filter line search ([`filter`]) on `(θ, φ)`, `θ = ||(gaps, h, g + s)||_1`,
//!    `φ = J - μ Σ ln s`, from the largest step the fraction-to-the-boundary rule
//!    `s + α ds >= (1 - τ) s`, `τ = max(0.99, 1 - μ)`, allows (the bound multipliers `z` by
//!    their own step size, the others with the primal one); SN and SQP take the linear step
//!    (multiple shooting: the gaps close by the step), iLQR, DDP, Mixed and Hybrid roll the
//!    dynamics out with the step's feedback;
//! 4. a barrier update ([`BarrierUpdate`]): monotone (Fiacco-McCormick, IPOPT's default) or
//!    adaptive (the LOQO rule on the complementarity's spread).
//!
//! Termination on IPOPT's scaled KKT error at `μ = 0`: the primal infeasibility
//! `max(|gaps|, |h|, |g + s|)`, the dual infeasibility `||∇L||_∞ / s_d` and the
//! complementarity `max s_i z_i / s_c` each at most [`IpmOptions::tol`]
//! ([`Status::Converged`](crate::Status::Converged)), or at most
//! [`IpmOptions::acceptable_tol`] for [`IpmOptions::acceptable_iter`] iterations in a row
//! ([`Status::Acceptable`](crate::Status::Acceptable)).

mod check;
mod driver;
pub mod filter;
mod fixed;
pub mod linearize;
pub mod point;
pub mod residual;
mod restoration;
pub mod riccati;
mod rows;
mod ticks;

pub use driver::{newton_step, solve, solve_from, solve_start, WARM_PUSH};
pub use point::Point;
pub use riccati::Step;
pub use ticks::IpmSolver;

pub use crate::options::{BarrierUpdate, IpmOptions};

use crate::result::SolveResult;

/// The result of an interior-point solve: the front door's [`SolveResult`] and the whole
/// primal-dual point it describes (slacks and multipliers in the method's own layout).
#[derive(Debug, Clone, PartialEq)]
pub struct IpmSolution {
    /// the result as every solver reports it (status, cost, iterate, trace, multipliers)
    pub result: SolveResult,
    /// the returned primal-dual point
    pub point: Point,
}
