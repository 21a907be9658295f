//! # stagewise
//!
//! Trajectory optimization of discrete-time optimal control problems
//!
//! ```text
//!     min_U  sum_{t=0}^{T-1} c_t(x_t, u_t) + C_T(x_T)    s.t.  x_{t+1} = f_t(x_t, u_t),  x_0 given,
//! ```
//!
//! after *A Sequential Quadratic Programming Perspective on Optimal Control* by Abhijeet and
//! Suman Chakravorty: iLQR, DDP, Stagewise Newton and Newton's method as configurations of one
//! Riccati engine.
//!
//! * [`model`]: the problem model ([`Model`], [`Differentiable`], [`Problem`]) and
//!   continuous-time models with their exact discretization ([`model::Discretized`]);
//! * [`derivatives`]: the automatic ([`derivatives::AutoDiff`]) and finite-difference
//!   ([`derivatives::FiniteDiff`]) sources of derivatives and the checker
//!   [`derivatives::check_derivatives`];
//! * [`solve`]: the front door, for every problem (unconstrained, control limits, general
//!   constraints by the augmented Lagrangian of [`constrained`]);
//! * [`engine`]: the Riccati engine ([`Solver`]) and its [`Options`];
//! * [`result`]: what a solve reports ([`SolveResult`], [`Status`], the trace and, with
//!   constraints, the multipliers), and its one serialization (feature `serde`);
//! * [`methods`]: iLQR, DDP, Stagewise Newton, Mixed, Newton-SQP and Hybrid as presets
//!   ([`Method`]);
//! * [`observer`]: per-iteration records for printing, plotting and early stops;
//! * [`closed_loop`]: simulation of the feedback policy `u = u* + K (x - x*)` under noise.
//!
//! ```
//! use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
//! use stagewise::{solve, Method, NoObserver, Problem};
//!
//! /// x' = x + 0.1 (u - x³), c = x² + u², C_T = 10 (x - 1)²
//! struct Cubic;
//! impl AdModel for Cubic {
//!     fn nx(&self) -> usize { 1 }
//!     fn nu(&self) -> usize { 1 }
//!     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
//!         next[0] = x[0] + (u[0] - x[0] * x[0] * x[0]) * 0.1;
//!         x[0] * x[0] + u[0] * u[0]
//!     }
//!     fn terminal<D: Scalar>(&self, x: &[D]) -> D { (x[0] - 1.0) * (x[0] - 1.0) * 10.0 }
//! }
//! let problem = Problem::new(AutoDiff(Cubic), vec![0.5], 20).unwrap();
//! let result = solve(&problem, Method::Ddp.options(), &[0.0; 20], &mut NoObserver).unwrap();
//! assert!(result.status.converged());
//! assert!(result.trace.last().unwrap().gradient_norm < 1e-8);
//! ```

#![warn(missing_docs)]

pub mod closed_loop;
pub mod constrained;
pub mod derivatives;
pub mod engine;
pub mod error;
mod front_door;
pub mod linalg;
pub mod methods;
pub mod model;
pub mod observer;
pub mod options;
pub mod result;

pub use engine::Solver;
pub use error::{ModelError, SolverError};
pub use front_door::{solve, solve_from};
pub use methods::Method;
pub use model::{
    Differentiable, DynamicsHessian, Model, Problem, Rollout, StageDerivatives, TerminalDerivatives,
};
pub use observer::{NoObserver, Observer, VerbosePrinter};
pub use options::{
    AlphaStart, Curvature, LineSearch, Options, Propagation, Regularization, StepSolver, Stopping,
};
pub use options::{BarrierUpdate, BoundsTreatment, ConstraintOptions, IpmOptions, ParseNameError};
pub use result::{BarrierRecord, IterationRecord, SolveResult, Status, Timings};
pub use result::{ConstraintReport, Multipliers, OuterRecord, Start};

/// The README's Rust example, compiled and run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../../../README.md")]
pub struct ReadmeDoctests;

/// The example that opens `docs/constraints.md`, compiled and run as a doc test.
#[cfg(doctest)]
#[doc = include_str!("../../../docs/constraints.md")]
pub struct ConstraintsDoctests;
