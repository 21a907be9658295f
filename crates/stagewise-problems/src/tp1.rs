//! Test Problem 1 (hypersensitive, Rao 2000): `ẋ = -x³ + u`.
//!
//! Paper: T = 2500, Δt = 0.01, dt = 1e-5, Q = 2, R = 2, Q_f = 1e10, x_0 = 1, x_f = 1.5.

use crate::params::{ParamKind, ParamSpec};
use faer::MatMut;
use stagewise::derivatives::Scalar;
use stagewise::model::ContinuousDynamics;

/// The parameters and their defaults.
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec {
        key: "T",
        default: "2500",
        kind: ParamKind::Int,
        doc: "number of control stages",
    },
    ParamSpec {
        key: "Dt",
        default: "0.01",
        kind: ParamKind::Real,
        doc: "control interval [s]",
    },
    ParamSpec {
        key: "dt",
        default: "1e-5",
        kind: ParamKind::Real,
        doc: "integration substep [s]",
    },
    ParamSpec {
        key: "Q",
        default: "2",
        kind: ParamKind::Real,
        doc: "running state weight",
    },
    ParamSpec {
        key: "R",
        default: "2",
        kind: ParamKind::Real,
        doc: "control weight",
    },
    ParamSpec {
        key: "Qf",
        default: "1e10",
        kind: ParamKind::Real,
        doc: "terminal weight",
    },
    ParamSpec {
        key: "x0",
        default: "1",
        kind: ParamKind::Real,
        doc: "initial state",
    },
    ParamSpec {
        key: "xf",
        default: "1.5",
        kind: ParamKind::Real,
        doc: "target state",
    },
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
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        out[0] = u[0] - x[0] * x[0] * x[0];
    }
    fn jacobians(&self, x: &[f64], _u: &[f64], mut gx: MatMut<'_, f64>, mut gu: MatMut<'_, f64>) {
        gx[(0, 0)] = -3.0 * x[0] * x[0];
        gu[(0, 0)] = 1.0;
    }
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
