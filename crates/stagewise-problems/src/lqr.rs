//! The benchmark LQR of `stagewise bench` (not from the paper), defined exactly so that
//! timings compare across implementations: with 0-based i, j,
//! `S_ij = sin(0.37 (i+1)(j+1)) / sqrt(nx)` for i < j, `S = -S'`, zero diagonal;
//! `A = I + 0.1 S`; `B_ij = 0.1 cos(0.53 (i+1) + 1.31 (j+1))`; running cost
//! `1/2 x'x + 1/2 u'(0.1 I)u`; terminal `1/2 x'x`; `x_0 = 1`; start `u = 0`.

use crate::params::ParamSpec;
use faer::Mat;
use stagewise::derivatives::{AdModel, Scalar};
use stagewise::model::col_slice_mut;
use stagewise::{Differentiable, DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};

/// Parameters and defaults.
pub const PARAMS: &[ParamSpec] = &[
    ParamSpec::int("nx", "4", "state dimension"),
    ParamSpec::int("nu", "1", "control dimension"),
    ParamSpec::int("T", "100", "number of control stages"),
];

/// The benchmark LQR.
#[derive(Debug, Clone)]
pub struct Lqr {
    a: Mat<f64>,
    b: Mat<f64>,
}

impl Lqr {
    /// The model for `nx` states and `nu` controls.
    pub fn new(nx: usize, nu: usize) -> Self {
        let s = |i: usize, j: usize| (0.37 * ((i + 1) * (j + 1)) as f64).sin() / (nx as f64).sqrt();
        let a = Mat::from_fn(nx, nx, |i, j| {
            let sij = match i.cmp(&j) {
                std::cmp::Ordering::Less => s(i, j),
                std::cmp::Ordering::Greater => -s(j, i),
                std::cmp::Ordering::Equal => 0.0,
            };
            (if i == j { 1.0 } else { 0.0 }) + 0.1 * sij
        });
        let b = Mat::from_fn(nx, nu, |i, j| {
            0.1 * (0.53 * (i + 1) as f64 + 1.31 * (j + 1) as f64).cos()
        });
        Self { a, b }
    }
}

/// `1/2 x'x + 1/2 u'(0.1 I)u`, for the generic stage and the hand-written `Model::step`.
fn running_cost<D: Scalar>(x: &[D], u: &[D]) -> D {
    let xx = x.iter().fold(D::from(0.0), |s, v| s + *v * *v);
    let uu = u.iter().fold(D::from(0.0), |s, v| s + *v * *v);
    xx * 0.5 + uu * 0.05
}

impl AdModel for Lqr {
    fn nx(&self) -> usize {
        self.a.nrows()
    }
    fn nu(&self) -> usize {
        self.b.ncols()
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        for (i, n) in next.iter_mut().enumerate() {
            let mut v = D::from(0.0);
            for (j, xj) in x.iter().enumerate() {
                v += *xj * self.a[(i, j)];
            }
            for (j, uj) in u.iter().enumerate() {
                v += *uj * self.b[(i, j)];
            }
            *n = v;
        }
        running_cost(x, u)
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x.iter().fold(D::from(0.0), |s, v| s + *v * *v) * 0.5
    }
}

impl Model for Lqr {
    type Workspace = ();
    fn nx(&self) -> usize {
        self.a.nrows()
    }
    fn nu(&self) -> usize {
        self.b.ncols()
    }
    fn workspace(&self) {}
    /// `A x + B u` as combinations of the columns of `A` and `B` (contiguous); the generic
    /// [`AdModel::stage`] walks their rows, which is several times slower at nx = 100. The
    /// cost is the stage's own.
    fn step(&self, _t: usize, x: &[f64], u: &[f64], next: &mut [f64], _ws: &mut ()) -> f64 {
        next.fill(0.0);
        for (m, v) in [(&self.a, x), (&self.b, u)] {
            for (j, vj) in v.iter().enumerate() {
                for (n, a) in next.iter_mut().zip(m.col_as_slice(j)) {
                    *n += a * vj;
                }
            }
        }
        running_cost(x, u)
    }
    fn terminal_cost(&self, x: &[f64], _ws: &mut ()) -> f64 {
        self.terminal(x)
    }
}

impl Differentiable for Lqr {
    fn derivatives(
        &self,
        _t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        _ws: &mut (),
    ) {
        // small blocks column by column: faer's `copy_from` costs more than the copy of a
        // 4x4 block (20 against 13 ns for A and B), but is the faster at nx = 100
        let mut out = out.blocks_mut();
        for (dst, src) in [(&mut out.fx, &self.a), (&mut out.fu, &self.b)] {
            if src.nrows() > 16 {
                dst.copy_from(src);
                continue;
            }
            for j in 0..src.ncols() {
                col_slice_mut(dst, j).copy_from_slice(src.col_as_slice(j));
            }
        }
        for (i, xi) in x.iter().enumerate() {
            out.cx[i] = *xi;
            out.cxx[(i, i)] = 1.0;
        }
        for (j, uj) in u.iter().enumerate() {
            out.cu[j] = 0.1 * uj;
            out.cuu[(j, j)] = 0.1;
        }
    }
    fn dynamics_hessian(
        &self,
        _t: usize,
        _x: &[f64],
        _u: &[f64],
        _w: &[f64],
        _out: &mut DynamicsHessian,
        _ws: &mut (),
    ) {
        // linear dynamics: w·f_zz = 0
    }
    fn terminal_derivatives(&self, x: &[f64], out: &mut TerminalDerivatives, _ws: &mut ()) {
        let mut out = out.blocks_mut();
        for (i, xi) in x.iter().enumerate() {
            out.x[i] = *xi;
            out.xx[(i, i)] = 1.0;
        }
    }
}
