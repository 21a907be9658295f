//! The direct sparse KKT solve of the same QP the Riccati sweep solves: the (m+2n)T system
//! the paper calls conventional SQP.
//!
//! Unknowns `z = (δu_0, δx_1, δu_1, δx_2, ..., δu_{T-1}, δx_T)` and the multipliers
//! `λ_1..λ_T` of the linearized dynamics `f_x δx_t + f_u δu_t - δx_{t+1} = 0` (`δx_0 = 0`).
//! With the Lagrangian `L = sum_t c_t + λ_{t+1}'(f_t - x_{t+1}) + C_T`, the Newton system is
//!
//! ```text
//!   [ H  A' ] [ δz ]   [ -g ]       H = blkdiag(c_zz + w_{t+1}·f_zz, C_T,xx),  g = (c_u, c_x, ..., C_T,x),
//!   [ A  0  ] [ λ  ] = [  0 ],      A = the linearized dynamics,
//! ```
//!
//! solved by faer's sparse LU. `λ_0 = c_x,0 + H_xu,0 δu_0 + f_x,0' λ_1` completes the
//! multipliers. It is the cross-check of the Riccati step and the baseline of the O(T) claim.

use crate::model::{DynamicsHessian, StageDerivatives, TerminalDerivatives};
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::Mat;

/// The KKT system's buffers and its last solution.
#[derive(Debug)]
pub struct KktSystem {
    nx: usize,
    nu: usize,
    horizon: usize,
    triplets: Vec<Triplet<usize, usize, f64>>,
    rhs: Mat<f64>,
    du: Vec<f64>,
    dx: Vec<f64>,
    lambda: Vec<f64>,
}

/// The KKT matrix was singular.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SingularKkt;

impl KktSystem {
    /// Buffers for a horizon of `T` stages.
    pub fn new(nx: usize, nu: usize, horizon: usize) -> Self {
        Self {
            nx,
            nu,
            horizon,
            triplets: Vec::new(),
            rhs: Mat::zeros(horizon * (nu + 2 * nx), 1),
            du: vec![0.0; horizon * nu],
            dx: vec![0.0; (horizon + 1) * nx],
            lambda: vec![0.0; (horizon + 1) * nx],
        }
    }

    /// The system's dimension `(m+2n)T`.
    pub fn dim(&self) -> usize {
        self.horizon * (self.nu + 2 * self.nx)
    }

    fn u_idx(&self, t: usize) -> usize {
        t * (self.nu + self.nx)
    }
    fn x_idx(&self, t: usize) -> usize {
        debug_assert!(t >= 1);
        (t - 1) * (self.nu + self.nx) + self.nu
    }
    fn c_idx(&self, t: usize) -> usize {
        self.horizon * (self.nu + self.nx) + t * self.nx
    }

    fn push_block(&mut self, r0: usize, c0: usize, m: faer::MatRef<'_, f64>, sym: bool) {
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                let v = m[(i, j)];
                if v != 0.0 {
                    self.triplets.push(Triplet::new(r0 + i, c0 + j, v));
                    if sym {
                        self.triplets.push(Triplet::new(c0 + j, r0 + i, v));
                    }
                }
            }
        }
    }

    /// Assembles and solves the QP at the given derivatives; `hess[t]` is `w_{t+1}·f_zz` (none
    /// for Gauss-Newton). Returns the model terms `(d1, d2) = (g'δz, δz'Hδz)`.
    pub fn solve(
        &mut self,
        derivs: &[StageDerivatives],
        hess: Option<&[DynamicsHessian]>,
        term: &TerminalDerivatives,
    ) -> Result<(f64, f64), SingularKkt> {
        let (nx, nu, tn) = (self.nx, self.nu, self.horizon);
        self.triplets.clear();
        self.rhs.as_mut().fill(0.0);
        let mut huu = Mat::<f64>::zeros(nu, nu);
        let mut hux = Mat::<f64>::zeros(nu, nx);
        let mut hxx = Mat::<f64>::zeros(nx, nx);
        for (t, d) in derivs.iter().enumerate() {
            huu.copy_from(d.cuu());
            hux.copy_from(d.cux());
            hxx.copy_from(d.cxx());
            if let Some(h) = hess {
                huu += h[t].uu();
                hux += h[t].ux();
                hxx += h[t].xx();
            }
            let (ui, ci) = (self.u_idx(t), self.c_idx(t));
            self.push_block(ui, ui, huu.as_ref(), false);
            for i in 0..nu {
                self.rhs[(ui + i, 0)] = -d.cu()[i];
            }
            if t >= 1 {
                let xi = self.x_idx(t);
                self.push_block(xi, xi, hxx.as_ref(), false);
                self.push_block(ui, xi, hux.as_ref(), true);
                self.push_block(ci, xi, d.fx(), true);
                for i in 0..nx {
                    self.rhs[(xi + i, 0)] = -d.cx()[i];
                }
            }
            self.push_block(ci, ui, d.fu(), true);
            let xn = self.x_idx(t + 1);
            for i in 0..nx {
                self.triplets.push(Triplet::new(ci + i, xn + i, -1.0));
                self.triplets.push(Triplet::new(xn + i, ci + i, -1.0));
            }
        }
        let xt = self.x_idx(tn);
        self.push_block(xt, xt, term.xx(), false);
        for i in 0..nx {
            self.rhs[(xt + i, 0)] = -term.x()[i];
        }
        let n = self.dim();
        let a = SparseColMat::<usize, f64>::try_new_from_triplets(n, n, &self.triplets)
            .map_err(|_| SingularKkt)?;
        let lu = a.sp_lu().map_err(|_| SingularKkt)?;
        let sol = lu.solve(&self.rhs);
        if (0..n).any(|i| !sol[(i, 0)].is_finite()) {
            return Err(SingularKkt);
        }
        // unpack, and the model terms g'δz, δz'Hδz = -g'δz (at the QP solution)
        let mut gz = 0.0;
        self.dx[..nx].fill(0.0);
        for t in 0..tn {
            let ui = self.u_idx(t);
            for i in 0..nu {
                self.du[t * nu + i] = sol[(ui + i, 0)];
                gz -= self.rhs[(ui + i, 0)] * sol[(ui + i, 0)];
            }
            let xi = self.x_idx(t + 1);
            for i in 0..nx {
                self.dx[(t + 1) * nx + i] = sol[(xi + i, 0)];
                gz -= self.rhs[(xi + i, 0)] * sol[(xi + i, 0)];
            }
            let ci = self.c_idx(t);
            for i in 0..nx {
                self.lambda[(t + 1) * nx + i] = sol[(ci + i, 0)];
            }
        }
        // λ_0 = c_x,0 + H_xu,0 δu_0 + f_x,0' λ_1
        let d0 = &derivs[0];
        for i in 0..nx {
            let mut v = d0.cx()[i];
            for j in 0..nu {
                let h = d0.cux()[(j, i)] + hess.map_or(0.0, |h| h[0].ux()[(j, i)]);
                v += h * self.du[j];
            }
            for r in 0..nx {
                v += d0.fx()[(r, i)] * self.lambda[nx + r];
            }
            self.lambda[i] = v;
        }
        // δz'Hδz from stationarity: H δz = -g - A'λ and A δz = 0 give δz'Hδz = -g'δz
        Ok((gz, -gz))
    }

    /// `δu_t` of the last solution.
    pub fn du(&self, t: usize) -> &[f64] {
        &self.du[t * self.nu..(t + 1) * self.nu]
    }
    /// `δx_t` of the last solution (`δx_0 = 0`).
    pub fn dx(&self, t: usize) -> &[f64] {
        &self.dx[t * self.nx..(t + 1) * self.nx]
    }
    /// `λ_t` of the last solution.
    pub fn lambda(&self, t: usize) -> &[f64] {
        &self.lambda[t * self.nx..(t + 1) * self.nx]
    }
}
