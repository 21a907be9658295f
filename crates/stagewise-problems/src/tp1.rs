//! Test Problem 1 (hypersensitive, Rao 2000): `ẋ = -x³ + u`.
//!
//! Paper: T = 2500, Δt = 0.01, dt = 1e-5, Q = 2, R = 2, Q_f = 1e10, x_0 = 1, x_f = 1.5.

use crate::params::ParamSpec;
use faer::MatMut;
use stagewise::derivatives::Scalar;
use stagewise::model::ContinuousDynamics;

/// The parameters and their defaults.
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::int("T", "2500", "number of control stages"),
    ParamSpec::real("Dt", "0.01", "control interval [s]"),
    ParamSpec::real("dt", "1e-5", "integration substep [s]"),
    ParamSpec::real("Q", "2", "running state weight"),
    ParamSpec::real("R", "2", "control weight"),
    ParamSpec::real("Qf", "1e10", "terminal weight"),
    ParamSpec::real("x0", "1", "initial state"),
    ParamSpec::real("xf", "1.5", "target state"),
    crate::common::SCHEME,
    crate::common::COST_RULE,
];

/// `ẋ = -x³ + u`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Hypersensitive;

impl ContinuousDynamics for Hypersensitive {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    #[inline]
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        out[0] = u[0] - x[0] * x[0] * x[0];
    }
    #[inline]
    fn jacobians(&self, x: &[f64], _u: &[f64], mut gx: MatMut<'_, f64>, mut gu: MatMut<'_, f64>) {
        gx[(0, 0)] = -3.0 * x[0] * x[0];
        gu[(0, 0)] = 1.0;
    }
    #[inline]
    fn weighted_hessian(
        &self,
        x: &[f64],
        _u: &[f64],
        w: &[f64],
        mut hxx: MatMut<'_, f64>,
        _hux: MatMut<'_, f64>,
        _huu: MatMut<'_, f64>,
    ) {
        hxx[(0, 0)] = -6.0 * x[0] * w[0];
    }
}
