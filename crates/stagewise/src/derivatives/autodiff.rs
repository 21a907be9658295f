//! Automatic differentiation with num-dual's forward-mode (hyper-)dual numbers.
//!
//! For a stage written once as a generic function `stage::<D>(t, x, u, next) -> c`, every
//! derivative is exact to rounding: the Hessian entry `(i, j)` of any output comes from one
//! evaluation over [`HyperDual64`] seeded with `ε₁ = e_i`, `ε₂ = e_j` (its `ε₁ε₂` part), and the
//! first derivatives from the `ε₁` parts of the diagonal evaluations. That is `p(p+1)/2`
//! evaluations for `p = nx + nu` inputs: meant for small and medium models and as a reference;
//! built-in models use hand-written derivatives.

use crate::model::stage_data::set_sym;
pub use crate::model::Scalar;
use crate::model::{DynamicsHessian, Model, StageDerivatives, TerminalDerivatives};
use crate::Differentiable;
use faer::reborrow::ReborrowMut;
use num_dual::HyperDual64;

/// A model written once, generically, from which [`AutoDiff`] derives all derivatives.
pub trait AdModel: Send + Sync {
    /// State dimension.
    fn nx(&self) -> usize;
    /// Control dimension.
    fn nu(&self) -> usize;
    /// Writes `x_{t+1} = f_t(x, u)` into `next` and returns the stage cost `c_t(x, u)`.
    fn stage<D: Scalar>(&self, t: usize, x: &[D], u: &[D], next: &mut [D]) -> D;
    /// The terminal cost `C_T(x)`.
    fn terminal<D: Scalar>(&self, x: &[D]) -> D;
}

/// The automatic source of derivatives: wraps an [`AdModel`] into a
/// [`Differentiable`] model.
///
/// ```
/// use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
/// use stagewise::{Differentiable, Model, StageDerivatives};
///
/// /// x' = x + 0.1 sin(u), c = x² + u²
/// struct Toy;
/// impl AdModel for Toy {
///     fn nx(&self) -> usize { 1 }
///     fn nu(&self) -> usize { 1 }
///     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
///         next[0] = x[0] + u[0].sin() * 0.1;
///         x[0] * x[0] + u[0] * u[0]
///     }
///     fn terminal<D: Scalar>(&self, x: &[D]) -> D { x[0] * x[0] }
/// }
/// let m = AutoDiff(Toy);
/// let mut ws = m.workspace();
/// let mut d = StageDerivatives::zeros(1, 1);
/// m.derivatives(0, &[2.0], &[0.5], &mut d, &mut ws);
/// assert!((d.fu()[(0, 0)] - 0.1 * 0.5f64.cos()).abs() < 1e-15);
/// assert!((d.cx()[0] - 4.0).abs() < 1e-15);
/// ```
#[derive(Debug, Clone, Copy, Default)]
pub struct AutoDiff<M>(pub M);

/// Scratch of [`AutoDiff`]: the hyper-dual inputs and outputs.
#[derive(Debug, Clone)]
pub struct AdWorkspace {
    z: Vec<HyperDual64>,
    next: Vec<HyperDual64>,
}

impl<M: AdModel> AutoDiff<M> {
    /// Seeds `z = (x, u)` with `ε₁ = e_i`, `ε₂ = e_j` and evaluates the stage.
    fn eval_pair(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        i: usize,
        j: usize,
        ws: &mut AdWorkspace,
    ) -> HyperDual64 {
        let n = x.len();
        for (k, zk) in ws.z.iter_mut().enumerate() {
            let re = if k < n { x[k] } else { u[k - n] };
            *zk = HyperDual64::new(
                re,
                if k == i { 1.0 } else { 0.0 },
                if k == j { 1.0 } else { 0.0 },
                0.0,
            );
        }
        let (zx, zu) = ws.z.split_at(n);
        self.0.stage(t, zx, zu, &mut ws.next)
    }

    fn eval_terminal_pair(
        &self,
        x: &[f64],
        i: usize,
        j: usize,
        ws: &mut AdWorkspace,
    ) -> HyperDual64 {
        let n = x.len();
        for (k, zk) in ws.z[..n].iter_mut().enumerate() {
            *zk = HyperDual64::new(
                x[k],
                if k == i { 1.0 } else { 0.0 },
                if k == j { 1.0 } else { 0.0 },
                0.0,
            );
        }
        self.0.terminal(&ws.z[..n])
    }
}

impl<M: AdModel> Model for AutoDiff<M> {
    type Workspace = AdWorkspace;
    fn nx(&self) -> usize {
        self.0.nx()
    }
    fn nu(&self) -> usize {
        self.0.nu()
    }
    fn workspace(&self) -> AdWorkspace {
        let p = self.0.nx() + self.0.nu();
        AdWorkspace {
            z: vec![HyperDual64::from(0.0); p],
            next: vec![HyperDual64::from(0.0); self.0.nx()],
        }
    }
    fn step(&self, t: usize, x: &[f64], u: &[f64], next: &mut [f64], _ws: &mut AdWorkspace) -> f64 {
        self.0.stage(t, x, u, next)
    }
    fn terminal_cost(&self, x: &[f64], _ws: &mut AdWorkspace) -> f64 {
        self.0.terminal(x)
    }
}

impl<M: AdModel> Differentiable for AutoDiff<M> {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut AdWorkspace,
    ) {
        let n = x.len();
        let p = n + u.len();
        let mut out = out.blocks_mut();
        for i in 0..p {
            for j in i..p {
                let c = self.eval_pair(t, x, u, i, j, ws);
                if i == j {
                    // first derivatives from the ε₁ parts
                    for r in 0..n {
                        let v = ws.next[r].eps1;
                        if i < n {
                            out.fx[(r, i)] = v;
                        } else {
                            out.fu[(r, i - n)] = v;
                        }
                    }
                    if i < n {
                        out.cx[i] = c.eps1;
                    } else {
                        out.cu[i - n] = c.eps1;
                    }
                }
                set_sym(
                    (out.cxx.rb_mut(), out.cux.rb_mut(), out.cuu.rb_mut()),
                    n,
                    i,
                    j,
                    c.eps1eps2,
                );
            }
        }
    }

    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut AdWorkspace,
    ) {
        let mut out = out.blocks_mut();
        let n = x.len();
        let p = n + u.len();
        for i in 0..p {
            for j in i..p {
                self.eval_pair(t, x, u, i, j, ws);
                let v: f64 = ws.next.iter().zip(w).map(|(f, wi)| f.eps1eps2 * wi).sum();
                set_sym(
                    (out.xx.rb_mut(), out.ux.rb_mut(), out.uu.rb_mut()),
                    n,
                    i,
                    j,
                    v,
                );
            }
        }
    }

    fn terminal_derivatives(&self, x: &[f64], out: &mut TerminalDerivatives, ws: &mut AdWorkspace) {
        let mut out = out.blocks_mut();
        let n = x.len();
        for i in 0..n {
            for j in i..n {
                let c = self.eval_terminal_pair(x, i, j, ws);
                if i == j {
                    out.x[i] = c.eps1;
                }
                out.xx[(i, j)] = c.eps1eps2;
                out.xx[(j, i)] = c.eps1eps2;
            }
        }
    }
}
