//! The scalar models are written over.

use num_dual::DualNum;

/// The scalar a generic model is written over: `f64` for values, dual numbers for derivatives.
///
/// Use `D::from(c)` for a constant, the methods of [`DualNum`](num_dual::DualNum) (`sin`, `cos`, `tanh`, `powi`,
/// `sqrt`, ...) for functions, and ordinary arithmetic, including `D * f64`.
pub trait Scalar: DualNum<Primitive = f64> + Copy + Send + Sync {}
impl<T: DualNum<Primitive = f64> + Copy + Send + Sync> Scalar for T {}
