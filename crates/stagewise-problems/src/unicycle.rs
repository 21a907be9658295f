//! `unicycle-obstacles`: a unicycle driven to a goal between two circular obstacles (not from
//! the paper; the constrained problem of issue 14, defined exactly).
//!
//! State `x = (p_x, p_y, θ)`, control `u = (v, ω)`,
//! `x_{t+1} = x_t + Δt (v cos θ, v sin θ, ω)`, Δt = 0.1, T = 50, `x_0 = 0`, running cost
//! `Δt/2 (v² + ω²)`, no terminal cost; constraints: the terminal equality `x_T = (3, 0, 0)`,
//! `|v| <= 1.5`, `|ω| <= 3`, and at every stage t = 1..T (the terminal one included)
//! `(p_x - 1)² + (p_y - 0.2)² >= 0.4²` and `(p_x - 2)² + (p_y + 0.2)² >= 0.4²`, written as
//! `g = r² - |p - c|² <= 0`.

use crate::params::ParamSpec;
use stagewise::derivatives::{AdModel, Scalar};
use stagewise::model::{AdConstraints, At, ConstraintDims};
use stagewise::{Differentiable, DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};

/// Parameters and defaults.
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::int("T", "50", "number of control stages"),
    ParamSpec::real("Dt", "0.1", "control interval [s]"),
    ParamSpec::real("v_max", "1.5", "speed limit |v| <= v_max"),
    ParamSpec::real("w_max", "3", "turn-rate limit |omega| <= w_max"),
];

/// The obstacles `(c_x, c_y, r)`.
pub const OBSTACLES: [(f64, f64, f64); 2] = [(1.0, 0.2, 0.4), (2.0, -0.2, 0.4)];
/// The goal `x_T`.
pub const GOAL: [f64; 3] = [3.0, 0.0, 0.0];

/// Unicycle kinematics with the running cost `Δt/2 (v² + ω²)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unicycle {
    /// control interval Δt
    pub dt: f64,
}

impl AdModel for Unicycle {
    fn nx(&self) -> usize {
        3
    }
    fn nu(&self) -> usize {
        2
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0] * x[2].cos() * self.dt;
        next[1] = x[1] + u[0] * x[2].sin() * self.dt;
        next[2] = x[2] + u[1] * self.dt;
        (u[0] * u[0] + u[1] * u[1]) * (0.5 * self.dt)
    }
    fn terminal<D: Scalar>(&self, _x: &[D]) -> D {
        D::from(0.0)
    }
}

impl Model for Unicycle {
    type Workspace = ();
    fn nx(&self) -> usize {
        3
    }
    fn nu(&self) -> usize {
        2
    }
    fn workspace(&self) {}
    fn step(&self, t: usize, x: &[f64], u: &[f64], next: &mut [f64], _ws: &mut ()) -> f64 {
        self.stage(t, x, u, next)
    }
    fn terminal_cost(&self, _x: &[f64], _ws: &mut ()) -> f64 {
        0.0
    }
}

impl Differentiable for Unicycle {
    fn derivatives(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        _ws: &mut (),
    ) {
        let (s, c, h) = (x[2].sin(), x[2].cos(), self.dt);
        let mut o = out.blocks_mut();
        for i in 0..3 {
            o.fx[(i, i)] = 1.0;
        }
        o.fx[(0, 2)] = -h * u[0] * s;
        o.fx[(1, 2)] = h * u[0] * c;
        o.fu[(0, 0)] = h * c;
        o.fu[(1, 0)] = h * s;
        o.fu[(2, 1)] = h;
        o.cu[0] = h * u[0];
        o.cu[1] = h * u[1];
        o.cuu[(0, 0)] = h;
        o.cuu[(1, 1)] = h;
    }
    fn dynamics_hessian(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        _ws: &mut (),
    ) {
        let (s, c, h) = (x[2].sin(), x[2].cos(), self.dt);
        let mut o = out.blocks_mut();
        // w'f = ... + h v (w_0 cos θ + w_1 sin θ) + h w_2 ω
        o.xx[(2, 2)] = -h * u[0] * (w[0] * c + w[1] * s);
        o.ux[(0, 2)] = h * (-w[0] * s + w[1] * c);
    }
    fn terminal_derivatives(&self, _x: &[f64], _out: &mut TerminalDerivatives, _ws: &mut ()) {}
}

/// The two obstacles at stages 1..T and the terminal equality `x_T = (3, 0, 0)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Obstacles;

impl AdConstraints for Obstacles {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            // x_0 is given: nothing to constrain at stage 0
            At::Stage(0) => ConstraintDims::default(),
            At::Stage(_) => ConstraintDims { eq: 0, ineq: 2 },
            At::Terminal => ConstraintDims { eq: 3, ineq: 2 },
        }
    }
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], ineq: &mut [D]) {
        if at == At::Stage(0) {
            return;
        }
        for (g, (cx, cy, r)) in ineq.iter_mut().zip(OBSTACLES) {
            let (dx, dy) = (x[0] - cx, x[1] - cy);
            *g = -(dx * dx) - dy * dy + r * r;
        }
        if at == At::Terminal {
            for (e, (xi, gi)) in eq.iter_mut().zip(x.iter().zip(GOAL)) {
                *e = *xi - gi;
            }
        }
    }
    fn name(&self, at: At, eq: bool, index: usize) -> String {
        match (at, eq) {
            (_, false) => format!("obstacle {}", index + 1),
            (_, true) => format!("x_T[{index}] = {}", GOAL[index]),
        }
    }
}
