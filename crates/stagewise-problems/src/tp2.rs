//! Test Problem 2 (Jacobson & Mayne 1970): `ẋ = -0.2 x + 10 tanh(u)`.
//!
//! Paper: T = 50, Δt = 0.01, dt = 1e-4, Q = 20, R = 2, Q_f = 20, x_0 = 5, x_f = 0.

use crate::params::ParamSpec;
use faer::MatMut;
use stagewise::derivatives::Scalar;
use stagewise::model::ContinuousDynamics;

/// The parameters and their defaults.
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::int("T", "50", "number of control stages"),
    ParamSpec::real("Dt", "0.01", "control interval [s]"),
    ParamSpec::real("dt", "1e-4", "integration substep [s]"),
    ParamSpec::real("Q", "20", "running state weight"),
    ParamSpec::real("R", "2", "control weight"),
    ParamSpec::real("Qf", "20", "terminal weight"),
    ParamSpec::real("x0", "5", "initial state"),
    ParamSpec::real("xf", "0", "target state"),
    crate::common::SCHEME,
    crate::common::COST_RULE,
];

/// `ẋ = -0.2 x + 10 tanh(u)`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Tanh;

impl ContinuousDynamics for Tanh {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    #[inline]
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        out[0] = x[0] * (-0.2) + u[0].tanh() * 10.0;
    }
    #[inline]
    fn jacobians(&self, _x: &[f64], u: &[f64], mut gx: MatMut<'_, f64>, mut gu: MatMut<'_, f64>) {
        let th = u[0].tanh();
        gx[(0, 0)] = -0.2;
        gu[(0, 0)] = 10.0 * (1.0 - th * th);
    }
    #[inline]
    fn weighted_hessian(
        &self,
        _x: &[f64],
        u: &[f64],
        w: &[f64],
        _hxx: MatMut<'_, f64>,
        _hux: MatMut<'_, f64>,
        mut huu: MatMut<'_, f64>,
    ) {
        let th = u[0].tanh();
        huu[(0, 0)] = -20.0 * th * (1.0 - th * th) * w[0];
    }
}
