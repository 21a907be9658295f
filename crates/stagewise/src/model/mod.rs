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

pub mod constraint_set;
pub mod constraints;
pub mod continuous;
mod problem;
mod scalar;
pub mod stage_data;
pub mod window;

pub use constraint_set::{ConstraintSet, StateBounds};
pub use constraints::{
    AdConstraints, At, ConstraintDims, ConstraintJacobians, ConstraintJacobiansMut, Constraints,
    ControlBounds,
};
pub use continuous::{
    ContinuousDynamics, CostRule, Discretized, QuadraticCost, RunningCost, Scheme,
};
pub use problem::{Problem, Rollout};
pub use scalar::Scalar;
pub use stage_data::StageData;
pub use window::Window;

use crate::linalg::blocks::{self, BlockBuffer};
pub(crate) use crate::linalg::{all_finite, all_finite_slice, col_slice};
pub use crate::linalg::{col_slice_mut, from_fn, zeros};
use faer::{MatMut, MatRef};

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
            blocks: BlockBuffer::zeros(Self::shapes(nx, nu)),
        }
    }
    /// The blocks' shapes: `f_x, f_u, c_x, c_u, c_xx, c_ux, c_uu`.
    fn shapes(nx: usize, nu: usize) -> [(usize, usize); 7] {
        [
            (nx, nx),
            (nx, nu),
            (nx, 1),
            (nu, 1),
            (nx, nx),
            (nu, nx),
            (nu, nu),
        ]
    }
    /// Bytes [`zeros`](Self::zeros) allocates (the solver's memory estimate adds them up).
    pub(crate) fn allocated_bytes(nx: usize, nu: usize) -> u128 {
        blocks::buffer_bytes(Self::shapes(nx, nu))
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
    /// Bytes [`zeros`](Self::zeros) allocates.
    pub(crate) fn allocated_bytes(nx: usize, nu: usize) -> u128 {
        blocks::buffer_bytes([(nx, nx), (nu, nx), (nu, nu)])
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
    /// Bytes [`zeros`](Self::zeros) allocates.
    pub(crate) fn allocated_bytes(nx: usize) -> u128 {
        blocks::buffer_bytes([(nx, 1), (nx, nx)])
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

    /// Writes `x_{t+1} = f_t(x, u)` into `next` without the stage cost, for simulations that
    /// need the states alone ([`crate::closed_loop::simulate_states`]): [`step`](Self::step)'s
    /// state by default; a model whose cost is expensive overrides it (a discretized model
    /// skips its running cost at every substep), with the same state to the bit.
    fn next_state(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) {
        let _ = self.step(t, x, u, next, ws);
    }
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

    /// Called by the solver once for each workspace it makes, with the stages whose
    /// derivatives that workspace will evaluate (all of `0..T`, or one thread's chunk) and
    /// whether it will ask for [`dynamics_hessian`](Self::dynamics_hessian) there, so that a
    /// model can allocate what its evaluations keep between calls (a discretized model's
    /// substep memo): the iterations allocate nothing. The default does nothing.
    fn prepare_workspace(
        &self,
        ws: &mut Self::Workspace,
        stages: core::ops::Range<usize>,
        dynamics_hessians: bool,
    ) {
        let _ = (ws, stages, dynamics_hessians);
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
    fn prepare_workspace(
        &self,
        ws: &mut Self::Workspace,
        stages: core::ops::Range<usize>,
        dynamics_hessians: bool,
    ) {
        (**self).prepare_workspace(ws, stages, dynamics_hessians)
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
