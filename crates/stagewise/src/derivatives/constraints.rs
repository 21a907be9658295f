//! [`Constraints`] of constraints written once over a [`Scalar`] ([`AdConstraints`]):
//! their Jacobians by forward-mode duals, one evaluation per input.

use super::autodiff::AutoDiff;
use crate::model::{AdConstraints, At, ConstraintDims, ConstraintJacobians, Constraints};
use num_dual::{Dual64, HyperDual64};

impl<C: AdConstraints> Constraints for AutoDiff<C> {
    fn dims(&self, at: At) -> ConstraintDims {
        self.0.dims(at)
    }
    fn evaluate(&self, at: At, x: &[f64], u: &[f64], eq: &mut [f64], ineq: &mut [f64]) {
        self.0.evaluate(at, x, u, eq, ineq)
    }
    fn jacobians(&self, at: At, x: &[f64], u: &[f64], out: &mut ConstraintJacobians) {
        let (n, m) = (x.len(), u.len());
        let (ne, ni) = (out.dims.eq, out.dims.ineq);
        let ad = &mut out.ad;
        let (z, rest) = ad.split_at_mut(n + m);
        let (eq, rest) = rest.split_at_mut(ne);
        let ineq = &mut rest[..ni];
        for (k, zk) in z.iter_mut().enumerate() {
            *zk = Dual64::from(if k < n { x[k] } else { u[k - n] });
        }
        for i in 0..n + m {
            z[i].eps = 1.0;
            let (zx, zu) = z.split_at(n);
            self.0.evaluate(at, zx, zu, eq, ineq);
            z[i].eps = 0.0;
            for r in 0..ne {
                if i < n {
                    out.eq_x[(r, i)] = eq[r].eps;
                } else {
                    out.eq_u[(r, i - n)] = eq[r].eps;
                }
            }
            for r in 0..ni {
                if i < n {
                    out.ineq_x[(r, i)] = ineq[r].eps;
                } else {
                    out.ineq_u[(r, i - n)] = ineq[r].eps;
                }
            }
        }
    }
    /// Exactly: `φ = w_eq'h + w_ineq'g` over [`HyperDual64`] seeded with `ε₁ = e_i`,
    /// `ε₂ = e_j` (its `ε₁ε₂` part), `p(p+1)/2` evaluations for `p` inputs.
    fn hessian(
        &self,
        at: At,
        x: &[f64],
        u: &[f64],
        (w_eq, w_ineq): (&[f64], &[f64]),
        out: &mut ConstraintJacobians,
    ) {
        let (n, m) = (x.len(), u.len());
        let (ne, ni) = (out.dims.eq, out.dims.ineq);
        let mut hd = std::mem::take(&mut out.hd);
        let mut h = out.hessian_mut(n + m);
        let (z, rest) = hd.split_at_mut(n + m);
        let (eq, rest) = rest.split_at_mut(ne);
        let ineq = &mut rest[..ni];
        for i in 0..n + m {
            for j in 0..=i {
                for (k, zk) in z.iter_mut().enumerate() {
                    let re = if k < n { x[k] } else { u[k - n] };
                    *zk = HyperDual64::new(re, f64::from(k == i), f64::from(k == j), 0.0);
                }
                let (zx, zu) = z.split_at(n);
                self.0.evaluate(at, zx, zu, eq, ineq);
                let v: f64 = eq
                    .iter()
                    .zip(w_eq)
                    .map(|(e, w)| e.eps1eps2 * w)
                    .sum::<f64>()
                    + ineq
                        .iter()
                        .zip(w_ineq)
                        .map(|(g, w)| g.eps1eps2 * w)
                        .sum::<f64>();
                h[(i, j)] = v;
                h[(j, i)] = v;
            }
        }
        out.hd = hd;
    }
    fn name(&self, at: At, eq: bool, index: usize) -> String {
        self.0.name(at, eq, index)
    }
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        self.0.ineq_bounds(at, lo, hi)
    }
}
