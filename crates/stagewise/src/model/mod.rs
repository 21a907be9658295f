//! The problem model: a discrete-time, finite-horizon optimal control problem
//!
//! ```text
//!     min_U  J(U) = sum_{t=0}^{T-1} c_t(x_t, u_t) + C_T(x_T)
//!     s.t.   x_{t+1} = f_t(x_t, u_t),  t = 0..T-1,   x_0 given.
//! ```
//!
//! A [`Model`] evaluates one stage (`f_t` and `c_t` together, since a discretized continuous-time
//! model computes both on the same substeps) and the terminal cost `C_T`. A [`Differentiable`]
//! model also gives the derivatives the Riccati engine needs:
//!
//! * the Jacobians `f_x`, `f_u` and the cost blocks `c_x`, `c_u`, `c_xx`, `c_ux`, `c_uu`
//!   ([`StageDerivatives`]);
//! * the second-order dynamics term only as the contraction with a weight vector `w`, i.e. the
//!   Hessian of `w' f_t(x, u)`: `w·f_xx`, `w·f_ux`, `w·f_uu` ([`DynamicsHessian`]), never the
//!   n-by-n-by-n tensor;
//! * the terminal gradient and Hessian ([`TerminalDerivatives`]).
//!
//! Models are immutable and `Send + Sync`; every scratch buffer a model needs lives in its
//! [`Model::Workspace`], created once, so that all stages can be evaluated in parallel without
//! allocating.
//!
//! There are three sources of derivatives behind the same [`Differentiable`] contract:
//! hand-written (implement the trait), automatic ([`crate::derivatives::AutoDiff`]) and central
//! finite differences ([`crate::derivatives::FiniteDiff`]).

pub mod continuous;
mod problem;
pub(crate) mod small;

pub use continuous::{ContinuousDynamics, CostRule, Discretized, QuadraticCost, Scheme};
pub use problem::{Problem, Rollout};

use faer::Mat;

/// First-order dynamics and second-order cost derivatives of one stage at `(x_t, u_t)`.
///
/// Layout: `fx` is nx×nx, `fu` nx×nu, `cxx` nx×nx, `cux` nu×nx, `cuu` nu×nu. Every buffer is
/// zeroed before [`Differentiable::derivatives`] is called, so a model writes its nonzero
/// entries only.
#[derive(Debug, Clone, PartialEq)]
pub struct StageDerivatives {
    /// `f_x = ∂f/∂x`
    pub fx: Mat<f64>,
    /// `f_u = ∂f/∂u`
    pub fu: Mat<f64>,
    /// `c_x = ∂c/∂x`
    pub cx: Vec<f64>,
    /// `c_u = ∂c/∂u`
    pub cu: Vec<f64>,
    /// `c_xx = ∂²c/∂x²`
    pub cxx: Mat<f64>,
    /// `c_ux = ∂²c/∂u∂x` (nu×nx)
    pub cux: Mat<f64>,
    /// `c_uu = ∂²c/∂u²`
    pub cuu: Mat<f64>,
}

impl StageDerivatives {
    /// Zeroed buffers for a stage with `nx` states and `nu` controls.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            fx: zeros(nx, nx),
            fu: zeros(nx, nu),
            cx: vec![0.0; nx],
            cu: vec![0.0; nu],
            cxx: zeros(nx, nx),
            cux: zeros(nu, nx),
            cuu: zeros(nu, nu),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.fx.as_mut().fill(0.0);
        self.fu.as_mut().fill(0.0);
        self.cx.fill(0.0);
        self.cu.fill(0.0);
        self.cxx.as_mut().fill(0.0);
        self.cux.as_mut().fill(0.0);
        self.cuu.as_mut().fill(0.0);
    }

    /// The name of the first non-finite block, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        first_flagged([
            ("f_x", mat_bits(&self.fx)),
            ("f_u", mat_bits(&self.fu)),
            ("c_x", slice_bits(&self.cx)),
            ("c_u", slice_bits(&self.cu)),
            ("c_xx", mat_bits(&self.cxx)),
            ("c_ux", mat_bits(&self.cux)),
            ("c_uu", mat_bits(&self.cuu)),
        ])
    }
}

/// The Hessian of `w' f_t(x, u)` for a weight vector `w`:
/// `xx = sum_i w_i ∂²f_i/∂x²` (nx×nx), `ux = sum_i w_i ∂²f_i/∂u∂x` (nu×nx),
/// `uu = sum_i w_i ∂²f_i/∂u²` (nu×nu).
///
/// Zeroed before [`Differentiable::dynamics_hessian`] is called.
#[derive(Debug, Clone, PartialEq)]
pub struct DynamicsHessian {
    /// `w·f_xx`
    pub xx: Mat<f64>,
    /// `w·f_ux`
    pub ux: Mat<f64>,
    /// `w·f_uu`
    pub uu: Mat<f64>,
}

impl DynamicsHessian {
    /// Zeroed buffers.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            xx: zeros(nx, nx),
            ux: zeros(nu, nx),
            uu: zeros(nu, nu),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.xx.as_mut().fill(0.0);
        self.ux.as_mut().fill(0.0);
        self.uu.as_mut().fill(0.0);
    }

    /// The name of the first non-finite block, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        first_flagged([
            ("w·f_xx", mat_bits(&self.xx)),
            ("w·f_ux", mat_bits(&self.ux)),
            ("w·f_uu", mat_bits(&self.uu)),
        ])
    }
}

/// Gradient `C_T,x` and Hessian `C_T,xx` of the terminal cost. Zeroed before each call.
#[derive(Debug, Clone, PartialEq)]
pub struct TerminalDerivatives {
    /// `C_T,x`
    pub x: Vec<f64>,
    /// `C_T,xx`
    pub xx: Mat<f64>,
}

impl TerminalDerivatives {
    /// Zeroed buffers.
    pub fn zeros(nx: usize) -> Self {
        Self {
            x: vec![0.0; nx],
            xx: zeros(nx, nx),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.x.fill(0.0);
        self.xx.as_mut().fill(0.0);
    }

    /// The name of the first non-finite block, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        first_flagged([
            ("C_T,x", slice_bits(&self.x)),
            ("C_T,xx", mat_bits(&self.xx)),
        ])
    }
}

/// The exponent bits of an IEEE double: all ones exactly for ±inf and NaN.
const EXPONENT: u64 = 0x7ff0_0000_0000_0000;

/// An `nrows`×`ncols` zero matrix whose column padding is zero as well.
///
/// faer allocates each column with room up to a multiple of the SIMD width and leaves that
/// padding uninitialized (`Mat::zeros` and `Clone` write the `nrows` entries only). Its
/// matrix-product kernels load whole registers of a column, padding included, and discard
/// the extra lanes; when the padding holds leftovers of earlier allocations that read as
/// subnormal doubles (pointers and small integers do), every such lane costs a
/// floating-point assist. Measured on the backward pass of the benchmark LQR 50x25 (one
/// stage in cache): 28 us per stage with zero padding, 62-123 us after other solvers had
/// used and freed the memory. Every matrix the solver and [`StageDerivatives`] allocate is
/// made here; a model that multiplies its own matrices with faer should make them here too
/// (or with [`from_fn`]).
///
/// Written here because faer has no constructor that initializes the padding: the matrix is
/// allocated with the padded row count, zeroed whole, and truncated to `nrows` rows
/// (truncation keeps the allocation and its contents).
pub fn zeros(nrows: usize, ncols: usize) -> Mat<f64> {
    let m = Mat::<f64>::zeros(nrows, ncols);
    let stride = m.col_stride().unsigned_abs();
    if ncols == 0 || stride <= nrows {
        return m;
    }
    let mut padded = Mat::<f64>::zeros(stride, ncols);
    padded.truncate(nrows, ncols);
    padded
}

/// [`zeros`] with entry `(i, j)` set to `f(i, j)`: faer's `Mat::from_fn` with zero padding.
pub fn from_fn(nrows: usize, ncols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Mat<f64> {
    let mut m = zeros(nrows, ncols);
    for j in 0..ncols {
        for (i, x) in m.col_as_slice_mut(j).iter_mut().enumerate() {
            *x = f(i, j);
        }
    }
    m
}

/// The sign bit of an IEEE double.
const SIGN: u64 = 1 << 63;

/// An OR over the entries of `v` whose sign bit is set iff some entry is not finite: for each
/// entry the exponent field plus one unit carries into the sign bit only when the field is
/// all ones. Integer masks and additions only (no floating-point arithmetic, which subnormal
/// entries would slow down), and no branch until all blocks are done. Measured per stage
/// against a max over the exponent fields with a check after each block: 48 -> 29 ns at
/// 4x1, 214 -> 145 ns at 12x4, 5.4 -> 4.6 us at 100x50 (a hand four-lane version was slower).
fn slice_bits(v: &[f64]) -> u64 {
    v.iter()
        .fold(0, |acc, x| acc | ((x.to_bits() & EXPONENT) + (1 << 52)))
}

/// [`slice_bits`] over every column of `m`.
fn mat_bits(m: &Mat<f64>) -> u64 {
    (0..m.ncols()).fold(0, |acc, j| acc | slice_bits(m.col_as_slice(j)))
}

/// Whether every entry of `v` is finite.
pub(crate) fn all_finite_slice(v: &[f64]) -> bool {
    slice_bits(v) & SIGN == 0
}

/// Whether every entry of `m` is finite.
pub(crate) fn all_finite(m: &Mat<f64>) -> bool {
    mat_bits(m) & SIGN == 0
}

/// The first name whose [`slice_bits`] flag a non-finite entry. Every block's bits are
/// computed before the one search (no branch per block: on small systems a check with a
/// branch after each of the seven blocks cost as much as the model's derivatives).
fn first_flagged<const N: usize>(blocks: [(&'static str, u64); N]) -> Option<&'static str> {
    blocks
        .into_iter()
        .find_map(|(name, bits)| (bits & SIGN != 0).then_some(name))
}

/// Values of one stage and of the terminal cost: the zeroth-order part of the model contract.
///
/// `x`, `u`, `next` are plain slices of length `nx`, `nu`, `nx`. The stage index `t` is passed
/// to every call, so time-varying dynamics and costs are natural.
pub trait Model: Send + Sync {
    /// Scratch memory for one evaluation at a time (one per thread). Created once by
    /// [`Model::workspace`]; evaluations must not allocate.
    type Workspace: Send;

    /// State dimension `nx`.
    fn nx(&self) -> usize;
    /// Control dimension `nu`.
    fn nu(&self) -> usize;
    /// A fresh workspace.
    fn workspace(&self) -> Self::Workspace;

    /// Writes `x_{t+1} = f_t(x, u)` into `next` and returns the stage cost `c_t(x, u)`.
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) -> f64;

    /// The terminal cost `C_T(x)`.
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64;
}

/// The derivatives of a [`Model`] that the Riccati engine needs.
///
/// All output buffers arrive zeroed; a model writes its nonzero entries.
pub trait Differentiable: Model {
    /// `f_x, f_u, c_x, c_u, c_xx, c_ux, c_uu` at `(x, u)` of stage `t`.
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Self::Workspace,
    );

    /// The Hessian of `w' f_t(x, u)` with respect to `(x, u)` (the contraction `w·f_zz`).
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut Self::Workspace,
    );

    /// `C_T,x` and `C_T,xx` at `x`.
    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut Self::Workspace,
    );
}

impl<M: Model> Model for &M {
    type Workspace = M::Workspace;
    fn nx(&self) -> usize {
        (**self).nx()
    }
    fn nu(&self) -> usize {
        (**self).nu()
    }
    fn workspace(&self) -> Self::Workspace {
        (**self).workspace()
    }
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) -> f64 {
        (**self).step(t, x, u, next, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64 {
        (**self).terminal_cost(x, ws)
    }
}

impl<M: Differentiable> Differentiable for &M {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Self::Workspace,
    ) {
        (**self).derivatives(t, x, u, out, ws)
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut Self::Workspace,
    ) {
        (**self).dynamics_hessian(t, x, u, w, out, ws)
    }
    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut Self::Workspace,
    ) {
        (**self).terminal_derivatives(x, out, ws)
    }
}
