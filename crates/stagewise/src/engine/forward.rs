//! Phase 3: the forward pass of [`Propagation`] for a step size `a`, and accepting a step.

use super::linalg::mm;
use super::{col, col_mut, Solver};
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
        self.xs_new[..nx].copy_from_slice(&self.x0);
        let mut total = 0.0;
        // the Gauss-Newton fallback step is iLQR's: nonlinear propagation
        let propagation = if self.fallback_now {
            Propagation::Nonlinear
        } else {
            self.opts.propagation
        };
        // multiple shooting: the step closes each gap by the step size, (1 - a) d is left
        let gapped = !self.gaps.is_zero();
        let open = 1.0 - alpha;
        if gapped {
            for i in 0..nx {
                self.xs_new[i] -= open * self.gaps.d[i];
                self.dx[i] = alpha * self.gaps.d[i];
            }
        } else {
            self.dx.fill(0.0);
        }
        for t in 0..self.horizon {
            if propagation == Propagation::Nonlinear {
                for i in 0..nx {
                    self.dx[i] = self.xs_new[t * nx + i] - self.xs[t * nx + i];
                }
            }
            // δu = a k + K δx
            for i in 0..nu {
                self.du[i] = alpha * self.k[t * nu + i];
            }
            mm(
                col_mut(&mut self.du),
                Accum::Add,
                self.gains.get(t),
                col(&self.dx),
                1.0,
            );
            for i in 0..nu {
                self.us_new[t * nu + i] = self.us[t * nu + i] + self.du[i];
            }
            if let Some(b) = self.bounds.as_ref() {
                // control limits: the candidate is clamped into the box, and the linear
                // propagation follows the clamped step (only where it clamped, so that an
                // inactive limit changes no bit)
                let (lo, hi) = (b.lo(t), b.hi(t));
                for i in 0..nu {
                    let u = &mut self.us_new[t * nu + i];
                    if *u < lo[i] || *u > hi[i] {
                        *u = u.clamp(lo[i], hi[i]);
                        self.du[i] = *u - self.us[t * nu + i];
                    }
                }
            }
            if propagation == Propagation::Linear {
                linear_step(&self.derivs[t], &mut self.dx, &self.du, &mut self.dxn);
                if gapped {
                    for (x, g) in self.dx.iter_mut().zip(self.gaps.stage(t)) {
                        *x += alpha * g;
                    }
                }
            }
            let (head, tail) = self.xs_new.split_at_mut((t + 1) * nx);
            let c = model.step(
                t,
                &head[t * nx..],
                &self.us_new[t * nu..(t + 1) * nu],
                &mut tail[..nx],
                &mut self.ws,
            );
            if gapped {
                for (x, g) in tail[..nx].iter_mut().zip(self.gaps.stage(t)) {
                    *x -= open * g;
                }
            }
            self.stage_costs_new[t] = c;
            total += c;
            if !total.is_finite() || tail[..nx].iter().any(|v| !v.is_finite()) {
                self.cost_new = f64::INFINITY;
                return self.cost_new;
            }
        }
        let ct = model.terminal_cost(&self.xs_new[self.horizon * nx..], &mut self.ws);
        self.stage_costs_new[self.horizon] = ct;
        total += ct;
        self.cost_new = if total.is_finite() {
            total
        } else {
            f64::INFINITY
        };
        self.cost_new
    }

    /// Whether the iterate is better than the best one: smaller gaps, or equal gaps (zero in
    /// single shooting) and a cost within the rounding of the best.
    pub(super) fn better_than_best(&self) -> bool {
        self.gaps.sum < self.gaps_best.sum
            || (self.gaps.sum == self.gaps_best.sum
                && self.cost <= self.cost_best + self.rounding(self.cost_best))
    }

    /// Makes the candidate of the last [`try_step`](Self::try_step) (taken with step `alpha`)
    /// the iterate; carries the QP multipliers for Newton-SQP (`λ ← λ + a (λ^QP - λ)`).
    pub fn accept_step(&mut self, alpha: f64) {
        if self.opts.curvature == Curvature::Multipliers && self.fallback_now {
            // a Gauss-Newton step carries no QP multipliers: back to the costate
            self.have_multipliers = false;
        } else if self.opts.curvature == Curvature::Multipliers {
            if !self.have_multipliers {
                self.multipliers.copy_from_slice(&self.costate);
                self.have_multipliers = true;
            }
            for (m, q) in self.multipliers.iter_mut().zip(&self.qp_multipliers) {
                *m += alpha * (q - *m);
            }
        }
        let gapped = !self.gaps.is_zero();
        if gapped {
            // the gaps the forward pass left, (1 - a) d (the same products it subtracted;
            // formed here so that whichever candidate is accepted has its own)
            let open = 1.0 - alpha;
            for (n, g) in self.gaps_new.d.iter_mut().zip(&self.gaps.d) {
                *n = open * g;
            }
            self.gaps_new.refresh();
            std::mem::swap(&mut self.gaps, &mut self.gaps_new);
        }
        std::mem::swap(&mut self.xs, &mut self.xs_new);
        std::mem::swap(&mut self.us, &mut self.us_new);
        std::mem::swap(&mut self.stage_costs, &mut self.stage_costs_new);
        self.cost = self.cost_new;
        // a later iterate within the cost's rounding of the best is preferred (it has the
        // smaller gradient when the steps are below what the cost resolves); with gaps open,
        // the one with the smaller gaps
        if self.better_than_best() {
            self.cost_best = self.cost;
            self.xs_best.copy_from_slice(&self.xs);
            self.us_best.copy_from_slice(&self.us);
            if gapped || !self.gaps_best.is_zero() {
                self.gaps_best.copy_from(&self.gaps);
            }
        }
        self.derivatives_fresh = false;
        self.linearized_here = false;
    }
}
