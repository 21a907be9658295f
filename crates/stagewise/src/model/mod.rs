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

pub(crate) mod blocks;
pub mod constraints;
pub mod continuous;
mod problem;
mod scalar;
pub(crate) mod small;
pub mod stage_data;
pub mod window;

pub use constraints::{
    AdConstraints, At, ConstraintDims, ConstraintJacobians, ConstraintJacobiansMut, ConstraintSet,
    Constraints, ControlBounds,
};
pub use continuous::{
    ContinuousDynamics, CostRule, Discretized, QuadraticCost, RunningCost, Scheme,
};
pub use problem::{Problem, Rollout};
pub use scalar::Scalar;
pub use stage_data::StageData;
pub use window::Window;

use blocks::BlockBuffer;
use faer::{Mat, MatMut, MatRef};

/// Positions of the blocks of a [`StageDerivatives`] in its buffer (the order of
/// [`StageDerivatives::first_non_finite`]), for the accessors and the fixed-size kernels.
pub(crate) const FX: usize = 0;
pub(crate) const FU: usize = 1;
pub(crate) const CX: usize = 2;
pub(crate) const CU: usize = 3;
pub(crate) const CXX: usize = 4;
pub(crate) const CUX: usize = 5;
pub(crate) const CUU: usize = 6;
/// Positions of the blocks of a [`DynamicsHessian`] in its buffer.
pub(crate) const XX: usize = 0;
pub(crate) const UX: usize = 1;
pub(crate) const UU: usize = 2;

/// First-order dynamics and second-order cost derivatives of one stage at `(x_t, u_t)`.
///
/// Blocks: `f_x = ∂f/∂x` (nx×nx), `f_u = ∂f/∂u` (nx×nu), `c_x = ∂c/∂x` (nx), `c_u = ∂c/∂u`
/// (nu), `c_xx = ∂²c/∂x²` (nx×nx), `c_ux = ∂²c/∂u∂x` (nu×nx), `c_uu = ∂²c/∂u²` (nu×nu). They
/// are read with [`fx`](Self::fx) and the like and written through
/// [`blocks_mut`](Self::blocks_mut). Every entry is zeroed before
/// [`Differentiable::derivatives`] is called, so a model writes its nonzero entries only.
///
/// All seven blocks live in one buffer per stage, column-major (columns of fewer than 8 rows
/// packed tightly, larger ones padded to 64 bytes and aligned, as faer does): one allocation
/// instead of seven faer matrices, cleared by one fill and checked by one pass (the benchmark
/// LQR at 4x1: derivatives 100 -> 70 ns and 1.5 -> 0.44 KB per stage).
///
/// ```
/// use stagewise::model::StageDerivatives;
/// let mut d = StageDerivatives::zeros(3, 2);
/// let mut b = d.blocks_mut();
/// b.fx[(0, 1)] = 2.0;
/// b.cu[1] = -1.0;
/// assert_eq!(d.fx()[(0, 1)], 2.0);
/// assert_eq!(d.cu(), &[0.0, -1.0]);
/// assert_eq!((d.fu().nrows(), d.fu().ncols()), (3, 2));
/// assert_eq!(d.first_non_finite(), None);
/// ```
#[derive(Clone, PartialEq)]
pub struct StageDerivatives {
    nx: usize,
    nu: usize,
    /// f_x, f_u, c_x, c_u, c_xx, c_ux, c_uu
    blocks: BlockBuffer<7>,
}

/// Mutable views of all blocks of a [`StageDerivatives`] at once.
pub struct StageDerivativesMut<'a> {
    /// `f_x` (nx×nx)
    pub fx: MatMut<'a, f64>,
    /// `f_u` (nx×nu)
    pub fu: MatMut<'a, f64>,
    /// `c_x` (nx)
    pub cx: &'a mut [f64],
    /// `c_u` (nu)
    pub cu: &'a mut [f64],
    /// `c_xx` (nx×nx)
    pub cxx: MatMut<'a, f64>,
    /// `c_ux` (nu×nx)
    pub cux: MatMut<'a, f64>,
    /// `c_uu` (nu×nu)
    pub cuu: MatMut<'a, f64>,
}

impl StageDerivatives {
    /// Zeroed buffers for a stage with `nx` states and `nu` controls.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            nx,
            nu,
            blocks: BlockBuffer::zeros([
                (nx, nx),
                (nx, nu),
                (nx, 1),
                (nu, 1),
                (nx, nx),
                (nu, nx),
                (nu, nu),
            ]),
        }
    }

    /// State dimension.
    pub fn nx(&self) -> usize {
        self.nx
    }
    /// Control dimension.
    pub fn nu(&self) -> usize {
        self.nu
    }
    /// Bytes of the stage's buffer (the blocks and their padding).
    pub(crate) fn bytes(&self) -> usize {
        8 * self.blocks.data().len()
    }
    /// `f_x` (nx×nx).
    #[inline]
    pub fn fx(&self) -> MatRef<'_, f64> {
        self.blocks.mat(FX)
    }
    /// `f_u` (nx×nu).
    #[inline]
    pub fn fu(&self) -> MatRef<'_, f64> {
        self.blocks.mat(FU)
    }
    /// `c_x` (nx).
    #[inline]
    pub fn cx(&self) -> &[f64] {
        self.blocks.vec(CX)
    }
    /// `c_u` (nu).
    #[inline]
    pub fn cu(&self) -> &[f64] {
        self.blocks.vec(CU)
    }
    /// `c_xx` (nx×nx).
    #[inline]
    pub fn cxx(&self) -> MatRef<'_, f64> {
        self.blocks.mat(CXX)
    }
    /// `c_ux` (nu×nx).
    #[inline]
    pub fn cux(&self) -> MatRef<'_, f64> {
        self.blocks.mat(CUX)
    }
    /// `c_uu` (nu×nu).
    #[inline]
    pub fn cuu(&self) -> MatRef<'_, f64> {
        self.blocks.mat(CUU)
    }

    /// Block `i` ([`FX`], [`FU`], [`CX`], [`CU`], [`CXX`], [`CUX`], [`CUU`]) as its storage.
    #[inline]
    pub(crate) fn cols(&self, i: usize) -> blocks::ColsRef<'_> {
        self.blocks.cols(i)
    }

    /// Mutable views of every block at once.
    #[inline]
    pub fn blocks_mut(&mut self) -> StageDerivativesMut<'_> {
        let [fx, fu, cx, cu, cxx, cux, cuu] = self.blocks.parts_mut();
        StageDerivativesMut {
            fx: fx.mat(),
            fu: fu.mat(),
            cx: cx.vec(),
            cu: cu.vec(),
            cxx: cxx.mat(),
            cux: cux.mat(),
            cuu: cuu.mat(),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.blocks.clear();
    }

    /// The name of the first non-finite block (in the order f_x, f_u, c_x, c_u, c_xx, c_ux,
    /// c_uu), if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        self.blocks
            .first_non_finite(["f_x", "f_u", "c_x", "c_u", "c_xx", "c_ux", "c_uu"])
    }
}

impl core::fmt::Debug for StageDerivatives {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("StageDerivatives")
            .field("fx", &self.fx())
            .field("fu", &self.fu())
            .field("cx", &self.cx())
            .field("cu", &self.cu())
            .field("cxx", &self.cxx())
            .field("cux", &self.cux())
            .field("cuu", &self.cuu())
            .finish()
    }
}

/// The Hessian of `w' f_t(x, u)` for a weight vector `w`:
/// `w·f_xx = sum_i w_i ∂²f_i/∂x²` (nx×nx), `w·f_ux = sum_i w_i ∂²f_i/∂u∂x` (nu×nx),
/// `w·f_uu = sum_i w_i ∂²f_i/∂u²` (nu×nu).
///
/// Read with [`xx`](Self::xx), [`ux`](Self::ux), [`uu`](Self::uu) and written through
/// [`blocks_mut`](Self::blocks_mut); one buffer, as [`StageDerivatives`]. Zeroed before
/// [`Differentiable::dynamics_hessian`] is called.
#[derive(Clone, PartialEq)]
pub struct DynamicsHessian {
    blocks: BlockBuffer<3>,
}

/// Mutable views of the blocks of a [`DynamicsHessian`].
pub struct DynamicsHessianMut<'a> {
    /// `w·f_xx` (nx×nx)
    pub xx: MatMut<'a, f64>,
    /// `w·f_ux` (nu×nx)
    pub ux: MatMut<'a, f64>,
    /// `w·f_uu` (nu×nu)
    pub uu: MatMut<'a, f64>,
}

impl DynamicsHessian {
    /// Zeroed buffers.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            blocks: BlockBuffer::zeros([(nx, nx), (nu, nx), (nu, nu)]),
        }
    }
    /// `w·f_xx` (nx×nx).
    #[inline]
    pub fn xx(&self) -> MatRef<'_, f64> {
        self.blocks.mat(XX)
    }
    /// `w·f_ux` (nu×nx).
    #[inline]
    pub fn ux(&self) -> MatRef<'_, f64> {
        self.blocks.mat(UX)
    }
    /// `w·f_uu` (nu×nu).
    #[inline]
    pub fn uu(&self) -> MatRef<'_, f64> {
        self.blocks.mat(UU)
    }

    /// Block `i` ([`XX`], [`UX`], [`UU`]) as its storage.
    #[inline]
    pub(crate) fn cols(&self, i: usize) -> blocks::ColsRef<'_> {
        self.blocks.cols(i)
    }

    /// Mutable views of every block at once.
    #[inline]
    pub fn blocks_mut(&mut self) -> DynamicsHessianMut<'_> {
        let [xx, ux, uu] = self.blocks.parts_mut();
        DynamicsHessianMut {
            xx: xx.mat(),
            ux: ux.mat(),
            uu: uu.mat(),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.blocks.clear();
    }

    /// The name of the first non-finite block, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        self.blocks.first_non_finite(["w·f_xx", "w·f_ux", "w·f_uu"])
    }
}

impl core::fmt::Debug for DynamicsHessian {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("DynamicsHessian")
            .field("xx", &self.xx())
            .field("ux", &self.ux())
            .field("uu", &self.uu())
            .finish()
    }
}

/// Gradient `C_T,x` and Hessian `C_T,xx` of the terminal cost, read with [`x`](Self::x) and
/// [`xx`](Self::xx) and written through [`blocks_mut`](Self::blocks_mut). Zeroed before each
/// call.
#[derive(Clone, PartialEq)]
pub struct TerminalDerivatives {
    blocks: BlockBuffer<2>,
}

/// Mutable views of the blocks of a [`TerminalDerivatives`].
pub struct TerminalDerivativesMut<'a> {
    /// `C_T,x` (nx)
    pub x: &'a mut [f64],
    /// `C_T,xx` (nx×nx)
    pub xx: MatMut<'a, f64>,
}

impl TerminalDerivatives {
    /// Zeroed buffers.
    pub fn zeros(nx: usize) -> Self {
        Self {
            blocks: BlockBuffer::zeros([(nx, 1), (nx, nx)]),
        }
    }
    /// `C_T,x` (nx).
    #[inline]
    pub fn x(&self) -> &[f64] {
        self.blocks.vec(0)
    }
    /// `C_T,xx` (nx×nx).
    #[inline]
    pub fn xx(&self) -> MatRef<'_, f64> {
        self.blocks.mat(1)
    }

    /// Mutable views of both blocks.
    #[inline]
    pub fn blocks_mut(&mut self) -> TerminalDerivativesMut<'_> {
        let [x, xx] = self.blocks.parts_mut();
        TerminalDerivativesMut {
            x: x.vec(),
            xx: xx.mat(),
        }
    }

    /// Sets every entry to zero.
    pub fn clear(&mut self) {
        self.blocks.clear();
    }

    /// The name of the first non-finite block, if any.
    pub fn first_non_finite(&self) -> Option<&'static str> {
        self.blocks.first_non_finite(["C_T,x", "C_T,xx"])
    }
}

impl core::fmt::Debug for TerminalDerivatives {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TerminalDerivatives")
            .field("x", &self.x())
            .field("xx", &self.xx())
            .finish()
    }
}

/// The exponent bits of an IEEE double: all ones exactly for ±inf and NaN.
const EXPONENT: u64 = 0x7ff0_0000_0000_0000;

/// An `nrows`×`ncols` zero matrix whose column padding is zero as well.
///
/// faer allocates each column with room up to a multiple of the SIMD width and leaves that
/// padding uninitialized (`Mat::zeros` and `Clone` write the `nrows` entries only). Its
/// matrix-product kernels load whole registers of each column of the left operand, padding
/// included, and discard the extra lanes; when the padding holds leftovers of earlier
/// allocations that read as subnormal doubles (pointers and small integers do), every such lane
/// costs a floating-point assist. Measured: a 50x50 product whose left operand has subnormals
/// in its padding, 85 against 3.8 us (the right operand and the destination are not affected);
/// the backward pass of the benchmark LQR 50x25 (one stage in cache), 28 us per stage with zero
/// padding, 62-123 us after other solvers had used and freed the memory. Every faer matrix the
/// solver allocates is made here (the per-stage blocks live in zeroed buffers of their own,
/// whose padding is never written); a model that multiplies its own matrices with faer should
/// make them here too (or with [`from_fn`]).
///
/// Written here because faer has no constructor that initializes the padding: the matrix is
/// allocated with the padded row count, zeroed whole, and truncated to `nrows` rows (truncation
/// keeps the allocation and its contents).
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

/// Column `j` of a view with unit row stride (every matrix and block of this crate) as a
/// slice; the read-only twin of [`col_slice_mut`].
#[inline]
pub(crate) fn col_slice(m: MatRef<'_, f64>, j: usize) -> &[f64] {
    m.col(j)
        .try_as_col_major()
        .expect("a column-major view")
        .as_slice()
}

/// Column `j` of a mutable view with unit row stride (every matrix and block of this crate,
/// e.g. those of [`StageDerivativesMut`]) as a slice, for models that write whole columns.
///
/// # Panics
/// If the view's rows are not contiguous (a transposed view).
#[inline]
pub fn col_slice_mut<'a>(m: &'a mut MatMut<'_, f64>, j: usize) -> &'a mut [f64] {
    use faer::reborrow::ReborrowMut;
    m.rb_mut()
        .col_mut(j)
        .try_as_col_major_mut()
        .expect("a column-major view")
        .as_slice_mut()
}

/// The sign bit of an IEEE double.
const SIGN: u64 = 1 << 63;

/// An OR over the entries of `v` whose sign bit is set iff some entry is not finite: for each
/// entry the exponent field plus one unit carries into the sign bit only when the field is
/// all ones. Integer masks and additions only (no floating-point arithmetic, which subnormal
/// entries would slow down) and no branch. Measured per stage against a max over the
/// exponent fields with a check after each block: 48 -> 29 ns at 4x1, 214 -> 145 ns at 12x4,
/// 5.4 -> 4.6 us at 100x50 (a hand four-lane version was slower).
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
/// All output buffers arrive zeroed; a model writes its nonzero entries through the
/// output's `blocks_mut()` (e.g. `out.blocks_mut().fx[(i, j)] = a`).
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

    /// Called by the solver right before it evaluates [`derivatives`](Self::derivatives) at
    /// every stage of the trajectory `xs` (`(T+1)*nx`), `us` (`T*nu`): a model that evaluates
    /// all stages at once (a vectorized model in another language, a batch on an accelerator)
    /// does it here and answers the per-stage calls from it. The default does nothing.
    fn prepare_derivatives(&self, xs: &[f64], us: &[f64]) {
        let _ = (xs, us);
    }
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
    fn prepare_derivatives(&self, xs: &[f64], us: &[f64]) {
        (**self).prepare_derivatives(xs, us)
    }
}
