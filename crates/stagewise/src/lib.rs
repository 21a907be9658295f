//! # stagewise
//!
//! Trajectory optimization of discrete-time optimal control problems
//!
//! ```text
//!     min_U  sum_{t=0}^{T-1} c_t(x_t, u_t) + C_T(x_T)    s.t.  x_{t+1} = f_t(x_t, u_t),  x_0 given,
//! ```
//!
//! after *An SQP perspective on optimal control* (iLQR, DDP, Stagewise Newton and Newton's
//! method as configurations of one Riccati engine).
//!
//! * [`model`]: the problem model ([`Model`], [`Differentiable`], [`Problem`]) and
//!   continuous-time models with their exact discretization ([`model::Discretized`]);
//! * [`derivatives`]: the automatic ([`derivatives::AutoDiff`]) and finite-difference
//!   ([`derivatives::FiniteDiff`]) sources of derivatives and the checker
//!   [`derivatives::check_derivatives`].

#![warn(missing_docs)]

pub mod derivatives;
pub mod error;
pub mod model;

pub use error::ModelError;
pub use model::{
    Differentiable, DynamicsHessian, Model, Problem, Rollout, StageDerivatives, TerminalDerivatives,
};
