//! Test Problem 4 (Liao & Shoemaker 1992): the sine problem.
//!
//! ```text
//!   x_{t+1,i} = sin(x_{t,i}) + (F W(u_t))_i,   W(u) = (sin u_1, ..., sin u_m),  F_ij = (i+j)/(2n),
//!   J = sum_{t=1}^{T-1} ||x_t||² (sin(||u_t||²/m) + 1) + ||x_T||²,   x_{1,i} = i/(2n)
//! ```
//!
//! (1-based i, j). As for Test Problem 3, T counts the states, so there are T-1 control stages.

use crate::params::ParamSpec;
use faer::Mat;
use stagewise::derivatives::{AdModel, Scalar};
use stagewise::{Differentiable, DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};

/// Parameters and defaults (table `tab:iterations_to_optimal`: n=100, m=10, T=100).
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::int("n", "100", "state dimension"),
    ParamSpec::int("m", "10", "control dimension"),
    ParamSpec::int(
        "T",
        "100",
        "the paper's T: states x_1..x_T, T-1 control stages",
    ),
];

/// Test Problem 4.
#[derive(Debug, Clone)]
pub struct Tp4 {
    n: usize,
    m: usize,
    f: Mat<f64>,
}

impl Tp4 {
    /// The model for given `n`, `m`.
    pub fn new(n: usize, m: usize) -> Self {
        let s = (2 * n) as f64;
        Self {
            n,
            m,
            f: Mat::from_fn(n, m, |i, j| ((i + 1) + (j + 1)) as f64 / s),
        }
    }

    /// `x_1`: `x_{1,i} = i / (2n)`.
    pub fn x0(&self) -> Vec<f64> {
        (0..self.n)
            .map(|i| (i + 1) as f64 / (2 * self.n) as f64)
            .collect()
    }
}

/// Scratch of [`Tp4`]: `sin u`, `cos u`, `F' w`.
#[derive(Debug, Clone)]
pub struct Tp4Workspace {
    sin_u: Vec<f64>,
    cos_u: Vec<f64>,
    ftw: Vec<f64>,
}

impl AdModel for Tp4 {
    fn nx(&self) -> usize {
        self.n
    }
    fn nu(&self) -> usize {
        self.m
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        for (i, ni) in next.iter_mut().enumerate() {
            let mut v = x[i].sin();
            for (j, uj) in u.iter().enumerate() {
                v += uj.sin() * self.f[(i, j)];
            }
            *ni = v;
        }
        let xx = x.iter().fold(D::from(0.0), |a, v| a + *v * *v);
        let uu = u.iter().fold(D::from(0.0), |a, v| a + *v * *v);
        xx * ((uu * (1.0 / self.m as f64)).sin() + 1.0)
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x.iter().fold(D::from(0.0), |a, v| a + *v * *v)
    }
}

impl Model for Tp4 {
    type Workspace = Tp4Workspace;
    fn nx(&self) -> usize {
        self.n
    }
    fn nu(&self) -> usize {
        self.m
    }
    fn workspace(&self) -> Tp4Workspace {
        Tp4Workspace {
            sin_u: vec![0.0; self.m],
            cos_u: vec![0.0; self.m],
            ftw: vec![0.0; self.m],
        }
    }
    fn step(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Tp4Workspace,
    ) -> f64 {
        for (s, uj) in ws.sin_u.iter_mut().zip(u) {
            *s = uj.sin();
        }
        for (i, ni) in next.iter_mut().enumerate() {
            *ni = x[i].sin()
                + (0..self.m)
                    .map(|j| self.f[(i, j)] * ws.sin_u[j])
                    .sum::<f64>();
        }
        let xx: f64 = x.iter().map(|v| v * v).sum();
        let uu: f64 = u.iter().map(|v| v * v).sum();
        xx * ((uu / self.m as f64).sin() + 1.0)
    }
    fn terminal_cost(&self, x: &[f64], _ws: &mut Tp4Workspace) -> f64 {
        x.iter().map(|v| v * v).sum()
    }
}

impl Differentiable for Tp4 {
    fn derivatives(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Tp4Workspace,
    ) {
        let mut out = out.blocks_mut();
        let (n, m) = (self.n, self.m);
        let mf = m as f64;
        for j in 0..m {
            ws.cos_u[j] = u[j].cos();
        }
        for i in 0..n {
            out.fx[(i, i)] = x[i].cos();
        }
        for j in 0..m {
            for i in 0..n {
                out.fu[(i, j)] = self.f[(i, j)] * ws.cos_u[j];
            }
        }
        // c = s g, s = x'x, g = sin(q) + 1, q = u'u/m
        let s: f64 = x.iter().map(|v| v * v).sum();
        let q: f64 = u.iter().map(|v| v * v).sum::<f64>() / mf;
        let (sq, cq) = q.sin_cos();
        let g = sq + 1.0;
        for i in 0..n {
            out.cx[i] = 2.0 * x[i] * g;
            out.cxx[(i, i)] = 2.0 * g;
        }
        for j in 0..m {
            out.cu[j] = s * cq * 2.0 * u[j] / mf;
            for i in 0..n {
                out.cux[(j, i)] = cq * (2.0 * u[j] / mf) * 2.0 * x[i];
            }
            for k in 0..m {
                let d = if j == k { cq * 2.0 / mf } else { 0.0 };
                out.cuu[(j, k)] = s * (d - sq * (2.0 * u[j] / mf) * (2.0 * u[k] / mf));
            }
        }
    }

    fn dynamics_hessian(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut Tp4Workspace,
    ) {
        let mut out = out.blocks_mut();
        for i in 0..self.n {
            out.xx[(i, i)] = -w[i] * x[i].sin();
        }
        for j in 0..self.m {
            ws.ftw[j] = (0..self.n).map(|i| self.f[(i, j)] * w[i]).sum();
            out.uu[(j, j)] = -ws.ftw[j] * u[j].sin();
        }
    }

    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        _ws: &mut Tp4Workspace,
    ) {
        let mut out = out.blocks_mut();
        for (i, xi) in x.iter().enumerate() {
            out.x[i] = 2.0 * xi;
            out.xx[(i, i)] = 2.0;
        }
    }
}
