//! Test Problem 3 (Liao & Shoemaker 1992): bilinear dynamics with quartic costs.
//!
//! ```text
//!   x_{t+1} = A x_t + B u_t + (x_t' C u_t) γ,     x_1 = 0,
//!   J = sum_{t=1}^{T-1} [ sum_i (x_{t,i} + 1/4)^4 + sum_j (u_{t,j} + o)^4 ] + sum_i (x_{T,i} + 1/4)^4
//! ```
//!
//! with `A` tridiagonal (0.5 on the diagonal, 0.25 above, -0.25 below), `B_ij = (i-j)/(m+n)`,
//! `C_ij = μ (i+j)/(m+n)` (1-based i, j) and `γ = 1`. The paper's T counts the states
//! `x_1..x_T`, so there are **T-1 control stages**; stage s = 0..T-2 here is the paper's
//! t = s+1, and its running cost includes the state term (so `x_1 = 0` contributes).
//!
//! **Control offset `o`.** The paper prints `(u_j + 1/4)^4`; with it the optimum for
//! (n=100, m=50, T=20, μ=1/20) is J* = 4.08325, not the paper's 58.32139, while
//! `(u_j + 1/2)^4` reproduces 58.32139 (58.32138114). The printed formula has a typo; the offset
//! is the parameter `offset`, default 1/2.

use crate::params::ParamSpec;
use faer::Mat;
use stagewise::derivatives::{AdModel, Scalar};
use stagewise::{Differentiable, DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};

/// The parameters with the defaults of a preset: only the horizon and μ differ.
const fn preset(horizon: &'static str, mu: &'static str) -> [ParamSpec; 5] {
    [
        ParamSpec::int("n", "100", "state dimension"),
        ParamSpec::int("m", "50", "control dimension"),
        ParamSpec::int(
            "T",
            horizon,
            "the paper's T: states x_1..x_T, T-1 control stages",
        ),
        ParamSpec::real("mu", mu, "bilinear coupling mu"),
        ParamSpec::real(
            "offset",
            "1/2",
            "control offset o in (u_j + o)^4 (paper prints 1/4: a typo)",
        ),
    ]
}

/// Parameters of the `tp3` preset (table `tab:iterations`: n=100, m=50, T=100, μ=1/200).
pub const PARAMS: &[ParamSpec] = &preset("100", "1/200");

/// Parameters of the `tp3-t20` preset (table `tab:test_problem_3_results_alt`:
/// n=100, m=50, T=20, μ=1/20).
pub const PARAMS_T20: &[ParamSpec] = &preset("20", "1/20");

/// Test Problem 3.
#[derive(Debug, Clone)]
pub struct Tp3 {
    n: usize,
    m: usize,
    offset: f64,
    b: Mat<f64>,
    c: Mat<f64>,
}

impl Tp3 {
    /// The model for given `n`, `m`, `μ` and control offset.
    pub fn new(n: usize, m: usize, mu: f64, offset: f64) -> Self {
        let s = (m + n) as f64;
        Self {
            n,
            m,
            offset,
            b: Mat::from_fn(n, m, |i, j| (i as f64 - j as f64) / s),
            c: Mat::from_fn(n, m, |i, j| mu * ((i + 1) + (j + 1)) as f64 / s),
        }
    }

    /// `A_ij`.
    pub fn a(i: usize, j: usize) -> f64 {
        if i == j {
            0.5
        } else if j == i + 1 {
            0.25
        } else if i == j + 1 {
            -0.25
        } else {
            0.0
        }
    }
}

/// Scratch of [`Tp3`]: `C u` and `C' x`.
#[derive(Debug, Clone)]
pub struct Tp3Workspace {
    cu: Vec<f64>,
    ctx: Vec<f64>,
}

impl AdModel for Tp3 {
    fn nx(&self) -> usize {
        self.n
    }
    fn nu(&self) -> usize {
        self.m
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        let (n, m) = (self.n, self.m);
        let mut xcu = D::from(0.0);
        for i in 0..n {
            let mut ci = D::from(0.0);
            let mut bi = D::from(0.0);
            for j in 0..m {
                ci += u[j] * self.c[(i, j)];
                bi += u[j] * self.b[(i, j)];
            }
            xcu += x[i] * ci;
            let mut ax = x[i] * 0.5;
            if i + 1 < n {
                ax += x[i + 1] * 0.25;
            }
            if i > 0 {
                ax -= x[i - 1] * 0.25;
            }
            next[i] = ax + bi;
        }
        for v in next.iter_mut() {
            *v += xcu; // γ = 1
        }
        let mut cost = D::from(0.0);
        for xi in x {
            cost += (*xi + 0.25).powi(4);
        }
        for uj in u {
            cost += (*uj + self.offset).powi(4);
        }
        cost
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x.iter()
            .fold(D::from(0.0), |acc, xi| acc + (*xi + 0.25).powi(4))
    }
}

impl Model for Tp3 {
    type Workspace = Tp3Workspace;
    fn nx(&self) -> usize {
        self.n
    }
    fn nu(&self) -> usize {
        self.m
    }
    fn workspace(&self) -> Tp3Workspace {
        Tp3Workspace {
            cu: vec![0.0; self.n],
            ctx: vec![0.0; self.m],
        }
    }
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        _ws: &mut Tp3Workspace,
    ) -> f64 {
        self.stage(t, x, u, next)
    }
    fn terminal_cost(&self, x: &[f64], _ws: &mut Tp3Workspace) -> f64 {
        self.terminal(x)
    }
}

impl Differentiable for Tp3 {
    fn derivatives(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Tp3Workspace,
    ) {
        let mut out = out.blocks_mut();
        let (n, m) = (self.n, self.m);
        for i in 0..n {
            ws.cu[i] = (0..m).map(|j| self.c[(i, j)] * u[j]).sum();
        }
        for j in 0..m {
            ws.ctx[j] = (0..n).map(|i| self.c[(i, j)] * x[i]).sum();
        }
        // f_x = A + γ (C u)',  f_u = B + γ (C' x)'
        for k in 0..n {
            for i in 0..n {
                out.fx[(i, k)] = Self::a(i, k) + ws.cu[k];
            }
        }
        for j in 0..m {
            for i in 0..n {
                out.fu[(i, j)] = self.b[(i, j)] + ws.ctx[j];
            }
        }
        for i in 0..n {
            let y = x[i] + 0.25;
            out.cx[i] = 4.0 * y * y * y;
            out.cxx[(i, i)] = 12.0 * y * y;
        }
        for j in 0..m {
            let y = u[j] + self.offset;
            out.cu[j] = 4.0 * y * y * y;
            out.cuu[(j, j)] = 12.0 * y * y;
        }
    }

    fn dynamics_hessian(
        &self,
        _t: usize,
        _x: &[f64],
        _u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        _ws: &mut Tp3Workspace,
    ) {
        let mut out = out.blocks_mut();
        // w'f = ... + (w'γ) x'Cu : only the mixed block, (w'γ) C'
        let wg: f64 = w.iter().sum();
        for i in 0..self.n {
            for j in 0..self.m {
                out.ux[(j, i)] = wg * self.c[(i, j)];
            }
        }
    }

    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        _ws: &mut Tp3Workspace,
    ) {
        let mut out = out.blocks_mut();
        for (i, xi) in x.iter().enumerate() {
            let y = xi + 0.25;
            out.x[i] = 4.0 * y * y * y;
            out.xx[(i, i)] = 12.0 * y * y;
        }
    }
}
