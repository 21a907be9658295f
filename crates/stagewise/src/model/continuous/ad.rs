//! Automatic derivatives of continuous-time models: the defaults of
//! [`ContinuousDynamics::jacobians`], [`ContinuousDynamics::weighted_hessian`] and of the
//! [`RunningCost`] derivatives, from the functions written once over a [`Scalar`](crate::model::Scalar).
//!
//! First derivatives by forward-mode duals (one evaluation per input, the `ε` parts), second
//! derivatives by hyper-duals (`ε₁ = e_i`, `ε₂ = e_j`, the `ε₁ε₂` part; `p(p+1)/2`
//! evaluations for `p = nx + nu` inputs). The dual inputs and outputs live on the stack up to
//! [`STACK`] entries each, so a substep allocates nothing for `nx + nu <= 32`; larger models
//! use a heap buffer per call.

use super::{ContinuousDynamics, RunningCost};
use crate::model::stage_data::set_sym;
use faer::reborrow::ReborrowMut;
use faer::MatMut;
use num_dual::{Dual64, HyperDual64};

/// Entries of the stack buffers.
pub const STACK: usize = 32;

/// Runs `f` on `n` copies of `zero`: a stack array when `n <= STACK`, else a vector.
fn with_buf<T: Copy, R>(n: usize, zero: T, f: impl FnOnce(&mut [T]) -> R) -> R {
    if n <= STACK {
        let mut a = [zero; STACK];
        f(&mut a[..n])
    } else {
        let mut v = vec![zero; n];
        f(&mut v)
    }
}

/// `z = (x, u)` as duals, seeded with `ε = e_i`.
fn seed_dual(z: &mut [Dual64], x: &[f64], u: &[f64], i: usize) {
    let n = x.len();
    for (k, zk) in z.iter_mut().enumerate() {
        let re = if k < n { x[k] } else { u[k - n] };
        *zk = Dual64::new(re, if k == i { 1.0 } else { 0.0 });
    }
}

/// `z = (x, u)` as hyper-duals, seeded with `ε₁ = e_i`, `ε₂ = e_j`.
fn seed_hyper(z: &mut [HyperDual64], x: &[f64], u: &[f64], i: usize, j: usize) {
    let n = x.len();
    for (k, zk) in z.iter_mut().enumerate() {
        let re = if k < n { x[k] } else { u[k - n] };
        *zk = HyperDual64::new(
            re,
            if k == i { 1.0 } else { 0.0 },
            if k == j { 1.0 } else { 0.0 },
            0.0,
        );
    }
}

/// `g_x`, `g_u` of `xdot` at `(x, u)`.
pub(crate) fn jacobians<C: ContinuousDynamics + ?Sized>(
    c: &C,
    x: &[f64],
    u: &[f64],
    mut gx: MatMut<'_, f64>,
    mut gu: MatMut<'_, f64>,
) {
    let (n, m) = (x.len(), u.len());
    with_buf(2 * n + m, Dual64::from(0.0), |buf| {
        let (z, out) = buf.split_at_mut(n + m);
        for i in 0..n + m {
            seed_dual(z, x, u, i);
            let (zx, zu) = z.split_at(n);
            c.xdot(zx, zu, out);
            for r in 0..n {
                if i < n {
                    gx[(r, i)] = out[r].eps;
                } else {
                    gu[(r, i - n)] = out[r].eps;
                }
            }
        }
    })
}

/// The Hessian of `w' xdot(x, u)` into its blocks.
pub(crate) fn weighted_hessian<C: ContinuousDynamics + ?Sized>(
    c: &C,
    x: &[f64],
    u: &[f64],
    w: &[f64],
    (mut hxx, mut hux, mut huu): (MatMut<'_, f64>, MatMut<'_, f64>, MatMut<'_, f64>),
) {
    let (n, m) = (x.len(), u.len());
    with_buf(2 * n + m, HyperDual64::from(0.0), |buf| {
        let (z, out) = buf.split_at_mut(n + m);
        for i in 0..n + m {
            for j in i..n + m {
                seed_hyper(z, x, u, i, j);
                let (zx, zu) = z.split_at(n);
                c.xdot(zx, zu, out);
                let v: f64 = out.iter().zip(w).map(|(f, wi)| f.eps1eps2 * wi).sum();
                set_sym((hxx.rb_mut(), hux.rb_mut(), huu.rb_mut()), n, i, j, v);
            }
        }
    })
}

/// `gx += scale ℓ_x`, `gu += scale ℓ_u`.
pub(crate) fn cost_gradient<L: RunningCost + ?Sized>(
    l: &L,
    time: f64,
    x: &[f64],
    u: &[f64],
    scale: f64,
    gx: &mut [f64],
    gu: &mut [f64],
) {
    let (n, m) = (x.len(), u.len());
    with_buf(n + m, Dual64::from(0.0), |z| {
        for i in 0..n + m {
            seed_dual(z, x, u, i);
            let (zx, zu) = z.split_at(n);
            let d = l.running(time, zx, zu).eps * scale;
            if i < n {
                gx[i] += d;
            } else {
                gu[i - n] += d;
            }
        }
    })
}

/// `h += scale ℓ_zz` (column-major `(n+m)²`).
pub(crate) fn cost_hessian<L: RunningCost + ?Sized>(
    l: &L,
    time: f64,
    x: &[f64],
    u: &[f64],
    scale: f64,
    h: &mut [f64],
) {
    let (n, m) = (x.len(), u.len());
    let p = n + m;
    with_buf(p, HyperDual64::from(0.0), |z| {
        for i in 0..p {
            for j in i..p {
                seed_hyper(z, x, u, i, j);
                let (zx, zu) = z.split_at(n);
                let v = l.running(time, zx, zu).eps1eps2 * scale;
                h[j * p + i] += v;
                if i != j {
                    h[i * p + j] += v;
                }
            }
        }
    })
}

/// `gx = C_T,x`, `hxx = C_T,xx`.
pub(crate) fn terminal<L: RunningCost + ?Sized>(
    l: &L,
    x: &[f64],
    gx: &mut [f64],
    mut hxx: MatMut<'_, f64>,
) {
    let n = x.len();
    with_buf(n, HyperDual64::from(0.0), |z| {
        for i in 0..n {
            for j in i..n {
                seed_hyper(z, x, &[], i, j);
                let c = l.terminal(z);
                if i == j {
                    gx[i] = c.eps1;
                }
                hxx[(i, j)] = c.eps1eps2;
                hxx[(j, i)] = c.eps1eps2;
            }
        }
    })
}
