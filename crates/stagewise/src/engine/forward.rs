//! Phase 3: the forward pass of [`Propagation`] for a step size `a`, and accepting a step.

use super::{col, col_mut, Solver};
use crate::linalg::factor::mm;
use crate::model::StageDerivatives;
use crate::options::{Curvature, Propagation};
use crate::Differentiable;
use faer::Accum;

/// `δx ← f_x δx + f_u δu`, the linearized dynamics of stage `d` (`scratch`: nx).
pub(super) fn linear_step(
    d: &StageDerivatives,
    dx: &mut Vec<f64>,
    du: &[f64],
    scratch: &mut Vec<f64>,
) {
    mm(col_mut(scratch), Accum::Replace, d.fx(), col(dx), 1.0);
    mm(col_mut(scratch), Accum::Add, d.fu(), col(du), 1.0);
    std::mem::swap(dx, scratch);
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// The forward pass for step size `a` into the candidate; returns its cost (`+inf` if the
    /// rollout left the finite numbers).
    pub fn try_step(&mut self, alpha: f64) -> f64 {
        let (nx, nu) = (self.nx, self.nu);
        let model = self.problem.model();
        self.cand.xs[..nx].copy_from_slice(&self.x0);
        let mut total = 0.0;
        let propagation = self.propagation_now();
        // multiple shooting: the step closes each gap by the step size, (1 - a) d is left
        let gapped = !self.cur.gaps.is_zero();
        let open = 1.0 - alpha;
        if gapped {
            for i in 0..nx {
                self.cand.xs[i] -= open * self.cur.gaps.d[i];
                self.dx[i] = alpha * self.cur.gaps.d[i];
            }
        } else {
            self.dx.fill(0.0);
        }
        for t in 0..self.horizon {
            if propagation == Propagation::Nonlinear {
                for i in 0..nx {
                    self.dx[i] = self.cand.xs[t * nx + i] - self.cur.xs[t * nx + i];
                }
            }
            // δu = a k + K δx
            for i in 0..nu {
                self.du[i] = alpha * self.k[t * nu + i];
            }
            self.gains.apply(t, &self.dx, &mut self.du);
            for i in 0..nu {
                self.cand.us[t * nu + i] = self.cur.us[t * nu + i] + self.du[i];
            }
            if let Some(b) = self.bounds.as_ref() {
                // control limits: the candidate is clamped into the box, and the linear
                // propagation follows the clamped step (only where it clamped, so that an
                // inactive limit changes no bit)
                let (lo, hi) = (b.lo(t), b.hi(t));
                for i in 0..nu {
                    let u = &mut self.cand.us[t * nu + i];
                    if *u < lo[i] || *u > hi[i] {
                        *u = u.clamp(lo[i], hi[i]);
                        self.du[i] = *u - self.cur.us[t * nu + i];
                    }
                }
            }
            if propagation == Propagation::Linear {
                linear_step(&self.lin.derivs[t], &mut self.dx, &self.du, &mut self.dxn);
                if gapped {
                    for (x, g) in self.dx.iter_mut().zip(self.cur.gaps.stage(t)) {
                        *x += alpha * g;
                    }
                }
            }
            let (head, tail) = self.cand.xs.split_at_mut((t + 1) * nx);
            let c = model.step(
                t,
                &head[t * nx..],
                &self.cand.us[t * nu..(t + 1) * nu],
                &mut tail[..nx],
                &mut self.ws,
            );
            if gapped {
                for (x, g) in tail[..nx].iter_mut().zip(self.cur.gaps.stage(t)) {
                    *x -= open * g;
                }
            }
            self.cand.stage_costs[t] = c;
            total += c;
            if !total.is_finite() || tail[..nx].iter().any(|v| !v.is_finite()) {
                self.cand.cost = f64::INFINITY;
                return self.cand.cost;
            }
        }
        let ct = model.terminal_cost(&self.cand.xs[self.horizon * nx..], &mut self.ws);
        self.cand.stage_costs[self.horizon] = ct;
        total += ct;
        self.cand.cost = if total.is_finite() {
            total
        } else {
            f64::INFINITY
        };
        self.cand.cost
    }

    /// Whether the iterate is better than the best one: smaller gaps, or equal gaps (zero in
    /// single shooting) and a cost within the rounding of the best.
    pub(super) fn better_than_best(&self) -> bool {
        self.cur.gaps.sum < self.best.gaps.sum
            || (self.cur.gaps.sum == self.best.gaps.sum
                && self.cur.cost <= self.best.cost + self.rounding(self.best.cost))
    }

    /// Makes the candidate of the last [`try_step`](Self::try_step) (taken with step `alpha`)
    /// the iterate; carries the QP multipliers for Newton-SQP (`λ ← λ + a (λ^QP - λ)`).
    pub fn accept_step(&mut self, alpha: f64) {
        if self.opts.curvature == Curvature::Multipliers && self.fallback_now {
            // a Gauss-Newton step carries no QP multipliers: back to the costate
            self.have_multipliers = false;
        } else if self.opts.curvature == Curvature::Multipliers {
            if !self.have_multipliers {
                self.multipliers.copy_from_slice(&self.lin.costate);
                self.have_multipliers = true;
            }
            for (m, q) in self.multipliers.iter_mut().zip(&self.qp_multipliers) {
                *m += alpha * (q - *m);
            }
        }
        let gapped = !self.cur.gaps.is_zero();
        if gapped {
            // the gaps the forward pass left, (1 - a) d (the same products it subtracted;
            // formed here so that whichever candidate is accepted has its own)
            let open = 1.0 - alpha;
            for (n, g) in self.cand.gaps.d.iter_mut().zip(&self.cur.gaps.d) {
                *n = open * g;
            }
            self.cand.gaps.refresh();
        } else if !self.cand.gaps.is_zero() {
            self.cand.gaps.clear();
        }
        std::mem::swap(&mut self.cur, &mut self.cand);
        // a later iterate within the cost's rounding of the best is preferred (it has the
        // smaller gradient when the steps are below what the cost resolves); with gaps open,
        // the one with the smaller gaps
        if self.better_than_best() {
            self.best.copy_from(&self.cur);
        }
        self.lin.fresh = false;
        self.linearized_here = false;
    }
}
