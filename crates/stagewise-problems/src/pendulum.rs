//! Pendulum swing-up: `m l² θ̈ = u - m g l sin θ`, state `[θ, θ̇]`, `θ = 0` hanging down.
//!
//! Constants fixed for the project (not in the paper): m = 1, l = 1, g = 9.81, no damping.
//! Paper (Table `tab:sys_params`): T = 50, Δt = 0.1, dt = 1e-3, Q = 3I, R = 3, Q_f = 30I,
//! x_0 = [0, 0], x_f = [π, 0]. Angles are not wrapped.

use crate::params::ParamSpec;
use faer::MatMut;
use stagewise::derivatives::Scalar;
use stagewise::model::{AdConstraints, At, ConstraintDims, ContinuousDynamics};

/// The parameters and their defaults.
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::int("T", "50", "number of control stages"),
    ParamSpec::real("Dt", "0.1", "control interval [s]"),
    ParamSpec::real("dt", "1e-3", "integration substep [s]"),
    ParamSpec::real("m", "1", "mass [kg]"),
    ParamSpec::real("l", "1", "length [m]"),
    ParamSpec::real("g", "9.81", "gravity [m/s^2]"),
    ParamSpec::real("Q", "3", "running state weight (Q = q I)"),
    ParamSpec::real("R", "3", "control weight"),
    ParamSpec::real("Qf", "30", "terminal weight (Q_f = qf I)"),
    crate::common::SCHEME,
    crate::common::COST_RULE,
    ParamSpec::limit(
        "u_max",
        "control limit |u| <= u_max on the torque (none: unlimited)",
    ),
];

/// `pendulum-reach`: the pendulum's parameters without the terminal weight (its terminal cost
/// is replaced by the equality `x_T = x_f`), and the torque limit `|u| <= 5`.
pub const PARAMS_REACH: &[ParamSpec] = &[
    ParamSpec::int("T", "50", "number of control stages"),
    ParamSpec::real("Dt", "0.1", "control interval [s]"),
    ParamSpec::real("dt", "1e-3", "integration substep [s]"),
    ParamSpec::real("m", "1", "mass [kg]"),
    ParamSpec::real("l", "1", "length [m]"),
    ParamSpec::real("g", "9.81", "gravity [m/s^2]"),
    ParamSpec::real("Q", "3", "running state weight (Q = q I)"),
    ParamSpec::real("R", "3", "control weight"),
    crate::common::SCHEME,
    crate::common::COST_RULE,
    ParamSpec::real("u_max", "5", "torque limit |u| <= u_max"),
];

/// `θ̈ = (u - m g l sin θ) / (m l²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// mass
    pub m: f64,
    /// length
    pub l: f64,
    /// gravity
    pub g: f64,
}

impl ContinuousDynamics for Pendulum {
    fn nx(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        1
    }
    #[inline]
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        let ml2 = self.m * self.l * self.l;
        out[0] = x[1];
        out[1] = (u[0] - x[0].sin() * (self.m * self.g * self.l)) * (1.0 / ml2);
    }
    #[inline]
    fn jacobians(&self, x: &[f64], _u: &[f64], gx: MatMut<'_, f64>, gu: MatMut<'_, f64>) {
        self.write_jacobians(x[0].cos(), gx, gu);
    }
    #[inline]
    fn weighted_hessian(
        &self,
        x: &[f64],
        _u: &[f64],
        w: &[f64],
        hxx: MatMut<'_, f64>,
        _hux: MatMut<'_, f64>,
        _huu: MatMut<'_, f64>,
    ) {
        self.write_hessian(x[0].sin(), w, hxx);
    }
    /// One `sin_cos` for both.
    #[inline]
    fn jacobians_and_weighted_hessian(
        &self,
        x: &[f64],
        _u: &[f64],
        w: &[f64],
        (gx, gu): (MatMut<'_, f64>, MatMut<'_, f64>),
        (hxx, _, _): (MatMut<'_, f64>, MatMut<'_, f64>, MatMut<'_, f64>),
    ) {
        let (s, c) = x[0].sin_cos();
        self.write_jacobians(c, gx, gu);
        self.write_hessian(s, w, hxx);
    }
}

impl Pendulum {
    /// `g_x`, `g_u` given `cos θ`.
    #[inline]
    fn write_jacobians(&self, cos: f64, mut gx: MatMut<'_, f64>, mut gu: MatMut<'_, f64>) {
        gx[(0, 1)] = 1.0;
        gx[(1, 0)] = -self.g / self.l * cos;
        gu[(1, 0)] = 1.0 / (self.m * self.l * self.l);
    }
    /// `Hess(w' g)` (only `h_θθ` is not zero) given `sin θ`.
    #[inline]
    fn write_hessian(&self, sin: f64, w: &[f64], mut hxx: MatMut<'_, f64>) {
        hxx[(0, 0)] = w[1] * self.g / self.l * sin;
    }
}

/// `x_T = x_f`: the terminal equality of `pendulum-reach`
/// (written for any state dimension).
#[derive(Debug, Clone, PartialEq)]
pub struct Reach(pub Vec<f64>);

impl AdConstraints for Reach {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Stage(_) => ConstraintDims::default(),
            At::Terminal => ConstraintDims {
                eq: self.0.len(),
                ineq: 0,
            },
        }
    }
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], _ineq: &mut [D]) {
        if at == At::Terminal {
            for (e, (xi, gi)) in eq.iter_mut().zip(x.iter().zip(&self.0)) {
                *e = *xi - *gi;
            }
        }
    }
    fn name(&self, _at: At, _eq: bool, index: usize) -> String {
        format!("x_T[{index}] = {}", self.0[index])
    }
}
