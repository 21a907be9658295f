//! The three sources of derivatives, all behind the [`Differentiable`](crate::Differentiable)
//! contract:
//!
//! * hand-written: implement [`Differentiable`](crate::Differentiable) (what the built-in
//!   problems do, for speed);
//! * automatic: write the stage once as a generic function over a [`Scalar`] ([`AdModel`]) and
//!   wrap it in [`AutoDiff`]; first and second derivatives, the `w`-contraction included, are
//!   exact (forward-mode hyper-dual numbers from num-dual);
//! * central finite differences: [`FiniteDiff`] wraps any [`Model`](crate::Model), and
//!   [`check_derivatives`] compares a model's derivatives against it.

mod autodiff;
mod constraints;
mod discretized;
mod finite_diff;

/// The automatic derivatives of continuous-time models (they live beside the models, in
/// [`crate::model::continuous::ad`]).
pub use crate::model::continuous::ad as continuous;

pub use autodiff::{AdModel, AdWorkspace, AutoDiff, Scalar};
pub use finite_diff::{
    check_constraint_jacobians, check_derivatives, compare_derivatives, DerivativeReport,
    FdWorkspace, FiniteDiff,
};
