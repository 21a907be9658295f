//! Phase 4: the iteration loop, the line search and the stopping rules, and the result.

use super::Solver;
use crate::error::SolverError;
use crate::observer::Observer;
use crate::options::{AlphaStart, Curvature, Regularization, StepSolver};
use crate::result::{IterationRecord, SolveResult, Status};
use crate::Differentiable;
use std::time::Instant;

/// The status of a numerical failure that the step-level API reports as an error (the
/// derivatives and the backward pass): the solve loop ends with it instead.
fn numerical_status(e: SolverError) -> Status {
    match e {
        SolverError::SingularQuu { stage, .. } => Status::SingularQuu { stage },
        SolverError::NonFiniteDerivative { stage, .. } => Status::NonFiniteDerivatives { stage },
        SolverError::SingularKkt { .. } => Status::SingularKkt,
        // not produced by the derivatives or the sweep
        _ => Status::Diverged,
    }
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// Records the iteration and tells the observer; `Some(status)` if the observer stops.
    pub(super) fn record(
        &mut self,
        rec: IterationRecord,
        observer: &mut dyn Observer,
    ) -> Option<Status> {
        self.trace.push(rec);
        let stop = observer.on_iteration(&rec).is_break();
        observer.on_iterate(&self.cur.xs, &self.cur.us);
        stop.then_some(Status::StoppedByObserver)
    }

    /// A solve that starts with the Levenberg-Marquardt μ beyond its limit (the last solve
    /// ended at [`Status::RegularizationLimit`]) starts from the initial μ instead: a μ below
    /// the limit is kept as a warm start.
    pub(super) fn restart_regularization(&mut self) {
        if let Regularization::LevenbergMarquardt { initial, max, .. } = self.opts.regularization {
            if !(self.lm.mu <= max) {
                self.lm.mu = initial;
                self.lm.delta = 1.0;
            }
        }
    }

    /// The set-up of every solve ([`solve`](Self::solve), [`solve_rti`](Self::solve_rti)):
    /// its own trace, iteration count and best iterate, the scale of the gradient tolerance
    /// and a merit weight from zero. A reused solver (model predictive control, the outer
    /// loop of the augmented Lagrangian) starts from its current iterate; the
    /// regularization state, the gains and the multipliers are kept as warm starts
    /// ([`restart`](Self::restart) resets them).
    pub(super) fn begin(&mut self) {
        self.start_cost = self.cur.cost;
        self.trace.clear();
        self.iteration = 0;
        self.status = None;
        self.best.copy_from(&self.cur);
        self.merit_weight = 0.0;
        self.restart_regularization();
    }

    /// The record of the iteration about to run at the current iterate.
    pub(super) fn new_record(&self) -> IterationRecord {
        let mut rec = IterationRecord::new(self.iteration, self.cur.cost);
        rec.gauss_newton = self.curvature_now() == Curvature::GaussNewton;
        rec.max_gap = self.cur.gaps.max;
        rec
    }

    /// The stopping test of first-order optimality at the current (linearized) iterate:
    /// the gradient's largest |entry| within [`gradient_tolerance`](Self::gradient_tolerance)
    /// and the gaps within [`Stopping::gap_tol`](crate::options::Stopping::gap_tol).
    pub(super) fn first_order_optimal(&self) -> bool {
        self.lin.gradient_norm <= self.gradient_tolerance()
            && self.cur.gaps.max <= self.opts.stopping.gap_tol
    }

    /// Accepts the step the line search chose, `(a, actual change, predicted change)`: the
    /// candidate becomes the iterate, the regularization relaxes, the step size is kept as
    /// the next search's start, and the record says so.
    pub(super) fn take_step(
        &mut self,
        (alpha, actual, pred): (f64, f64, f64),
        rec: &mut IterationRecord,
    ) {
        self.accept_step(alpha);
        self.decrease_mu();
        self.alpha_last = alpha;
        rec.alpha = alpha;
        rec.actual_reduction = actual;
        rec.predicted_reduction_accepted = pred;
        rec.new_cost = self.cur.cost;
    }

    /// `ν ||d||_1`: the merit's gap term at the iterate (0 in single shooting); a step `a`
    /// leaves `(1 - a)` of it.
    pub(super) fn gap_penalty(&self) -> f64 {
        if self.cur.gaps.is_zero() {
            0.0
        } else {
            self.merit_weight * self.cur.gaps.sum
        }
    }

    /// The convergence bound on the gradient's largest |entry|: `gradient_tol · max(1,
    /// min(|J|, |J_0|))`, relative to the cost's scale, which is taken as at most the
    /// scale of the solve's starting cost `J_0` (a cost running off to -1e14 would otherwise
    /// loosen the bound with it).
    pub fn gradient_tolerance(&self) -> f64 {
        self.opts.stopping.gradient_tol * self.cur.cost.abs().min(self.start_cost.abs()).max(1.0)
    }

    /// The cost's rounding level at `j`: `predicted_tol · max(1, |J|)`.
    pub(super) fn rounding(&self, j: f64) -> f64 {
        self.opts.stopping.predicted_tol * j.abs().max(1.0)
    }

    /// The line search along the step of the last sweep: `Some((a, J(a) - J, dJ(a)))` for the
    /// accepted step, `None` if no trial was accepted. A candidate beyond the divergence
    /// bounds ends it with `Err(())`.
    pub(super) fn line_search(
        &mut self,
        rec: &mut IterationRecord,
    ) -> Result<Option<(f64, f64, f64)>, ()> {
        let ls = self.opts.line_search;
        let stop = self.opts.stopping;
        let mut alpha = match ls.start {
            AlphaStart::One => 1.0,
            AlphaStart::Last => self.alpha_last,
        };
        let rounding = self.rounding(self.cur.cost);
        // only a full step whose predicted change is below the cost's rounding is judged by
        // the rounding (a short step of a resolvable one is judged by the cost as usual)
        let unresolvable = self.expected_change(1.0).abs() <= rounding;
        let mut trials = 0;
        while alpha >= ls.min_alpha && trials < ls.max_trials {
            trials += 1;
            rec.line_search_trials += 1;
            let j = self.try_step(alpha);
            if j.is_finite()
                && (j < stop.min_cost || self.candidate_magnitude() > stop.max_magnitude)
            {
                return Err(());
            }
            // with gaps, the change of the merit J + ν ||d||_1, whose gap part is exact
            let actual = if self.cur.gaps.is_zero() {
                j - self.cur.cost
            } else {
                j - self.cur.cost - alpha * self.gap_penalty()
            };
            let pred = self.expected_change(alpha);
            let ok = if unresolvable {
                // the cost cannot judge a step this small: anything within its rounding
                j.is_finite() && actual <= rounding
            } else {
                j.is_finite()
                    && actual / pred >= ls.accept_ratio
                    && (!ls.require_decrease || actual < 0.0)
            };
            if ok {
                return Ok(Some((alpha, actual, pred)));
            }
            alpha *= ls.factor;
        }
        Ok(None)
    }

    /// With [`Options::gauss_newton_fallback`] and an exact curvature: the Gauss-Newton step at
    /// the same iterate, and whichever of the two candidates has the lower cost. Leaves that
    /// candidate as the one [`accept_step`](Self::accept_step) takes, with `fallback_now` set
    /// if it is the Gauss-Newton one.
    fn try_fallback(
        &mut self,
        exact: Option<(f64, f64, f64)>,
        rec: &mut IterationRecord,
    ) -> Option<(f64, f64, f64)> {
        if !self.opts.gauss_newton_fallback
            || self.curvature_now() == Curvature::GaussNewton
            || self.opts.step != StepSolver::Riccati
        {
            return exact;
        }
        if exact.is_some() {
            self.alt.copy_trajectory_from(&self.cand);
            self.qp_multipliers_alt
                .copy_from_slice(&self.qp_multipliers);
        }
        let exact_cost = self.cand.cost;
        let sweeps = self.sweeps;
        self.fallback_now = true;
        // the Gauss-Newton step keeps its own Levenberg-Marquardt state: the shift an
        // indefinite exact curvature needs would otherwise damp it too
        std::mem::swap(&mut self.lm, &mut self.lm_fallback);
        // its sweep and its line search count in the iteration's timings
        let t0 = Instant::now();
        let swept = self.backward_pass();
        let t1 = Instant::now();
        rec.timings.backward += (t1 - t0).as_secs_f64();
        let gn = match swept {
            Ok(None) => self.line_search(rec).unwrap_or(None),
            _ => None,
        };
        rec.timings.forward += t1.elapsed().as_secs_f64();
        if gn.is_some() {
            self.decrease_mu();
        } else {
            self.increase_mu();
        }
        std::mem::swap(&mut self.lm, &mut self.lm_fallback);
        rec.backward_sweeps += sweeps;
        match (exact, gn) {
            // with gaps, by the merit J + ν ||d||_1 after each step (ν of the last sweep)
            (_, Some(g))
                if exact.is_none_or(|e| {
                    self.cand.cost - g.0 * self.gap_penalty()
                        < exact_cost - e.0 * self.gap_penalty()
                }) =>
            {
                rec.gauss_newton_fallback = true;
                Some(g)
            }
            _ => {
                self.fallback_now = false;
                if exact.is_some() {
                    // the exact candidate back (its gaps are formed when it is accepted)
                    std::mem::swap(&mut self.alt.xs, &mut self.cand.xs);
                    std::mem::swap(&mut self.alt.us, &mut self.cand.us);
                    std::mem::swap(&mut self.alt.stage_costs, &mut self.cand.stage_costs);
                    std::mem::swap(&mut self.qp_multipliers_alt, &mut self.qp_multipliers);
                    self.cand.cost = exact_cost;
                }
                exact
            }
        }
    }

    /// The cost at `u + s d` (`d` = `fd_direction`), through the candidate's buffers; `None` if
    /// the rollout is not finite.
    fn cost_along(&mut self, s: f64) -> Option<f64> {
        for ((n, u), d) in self
            .cand
            .us
            .iter_mut()
            .zip(&self.cur.us)
            .zip(&self.fd_direction)
        {
            *n = u + s * d;
        }
        self.problem
            .rollout_from(
                &self.x0,
                &self.cand.us,
                &mut self.cand.xs,
                &mut self.cand.stage_costs,
                &mut self.ws,
            )
            .ok()
    }

    /// The finite-difference check a converged solve runs
    /// ([`Stopping::check_gradient`](crate::options::Stopping::check_gradient)), at the
    /// current iterate on demand: `None` when the derivatives do not describe the iterate.
    /// The augmented Lagrangian's outer loop runs it once, at its end, instead of in every
    /// inner solve.
    pub fn check_gradient(&mut self) -> Option<bool> {
        self.lin
            .fresh
            .then(|| self.gradient_agrees_with_finite_differences())
    }

    /// [`Stopping::check_gradient`](crate::options::Stopping::check_gradient) at the current
    /// iterate (its derivatives fresh). Leaves the candidate buffers overwritten.
    fn gradient_agrees_with_finite_differences(&mut self) -> bool {
        const FULL_CHECK_MAX: usize = 256;
        // the bound of the component check in units of the gradient tolerance: the model's
        // gradient is within the tolerance, finite differences within twice that
        const FD_BOUND: f64 = 2.0;
        let tol = self.gradient_tolerance();
        let mut g = std::mem::take(&mut self.fd_gradient);
        self.gradient(&mut g);
        let n = g.len();
        // Central differences at h = 1e-4, 1e-5, 1e-6 (times `scale`) and their Richardson
        // extrapolations (the h² term cancels): a mismatch is declared only where every
        // difference exceeds the bound and so does the extrapolation by more than its own
        // spread and its rounding, the latter estimated from how far the second differences
        // at consecutive steps disagree. The swing-ups' costs are so curved along single
        // controls (the cart-pole's second derivative is 4.7e9 at its optimum, and its
        // unstable rollout amplifies rounding) that plain differences at any one step are all
        // truncation error or all rounding.
        // Any difference within the bound, or a non-finite one, is no mismatch: the steps are
        // taken lazily, the middle one first, and the first such difference ends the test (the
        // verdict is the one all three steps give; where the model's gradient is right, 2
        // rollouts a direction instead of 6).
        let mismatch = |solver: &mut Self, scale: f64, model: f64, bound: f64| -> bool {
            const STEPS: [f64; 3] = [1e-4, 1e-5, 1e-6];
            let (mut d, mut s, mut hs) = ([f64::NAN; 3], [f64::NAN; 3], [0.0; 3]);
            for k in [1, 0, 2] {
                let h = STEPS[k] * scale;
                hs[k] = h;
                let (Some(p), Some(m)) = (solver.cost_along(h), solver.cost_along(-h)) else {
                    return false;
                };
                d[k] = (p - m) / (2.0 * h) - model;
                s[k] = p + m - 2.0 * solver.cur.cost;
                if !d[k].is_finite() || !s[k].is_finite() || d[k].abs() <= bound {
                    return false;
                }
            }
            let r12 = (100.0 * d[1] - d[0]) / 99.0;
            let r23 = (100.0 * d[2] - d[1]) / 99.0;
            // s_k/h_k² estimate J'' at each step; their disagreement, times h², bounds the
            // cost's rounding at that step
            let noise = |k: usize| (s[k] - s[k - 1] / 100.0).abs() / (2.0 * hs[k]);
            // three times the estimated error: conservative, so that a mismatch is certain
            let spread = 3.0 * ((r23 - r12).abs() + (100.0 * noise(2) + noise(1)) / 99.0);
            r23.abs() > bound + spread
        };
        let mut ok = true;
        if n <= FULL_CHECK_MAX {
            for i in 0..n {
                self.fd_direction.fill(0.0);
                self.fd_direction[i] = 1.0;
                // |D_i J| itself, whatever the model's g_i (at most the tolerance); at a
                // control limit, where the projected gradient is zero but g_i is not, the
                // difference D_i J - g_i
                let nu = self.nu;
                let at_limit = self
                    .bounds
                    .as_ref()
                    .is_some_and(|b| b.at_limit(i / nu, i % nu, self.cur.us[i]));
                let model = if at_limit { g[i] } else { 0.0 };
                if mismatch(self, self.cur.us[i].abs().max(1.0), model, FD_BOUND * tol) {
                    ok = false;
                    break;
                }
            }
        } else {
            let gn = g.iter().map(|v| v * v).sum::<f64>().sqrt();
            let scale = self.cur.us.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            let mut state = 0x9e37_79b9_7f4a_7c15u64;
            for k in 0..3 {
                if k == 0 {
                    if !(gn > 0.0) {
                        continue;
                    }
                    for (d, v) in self.fd_direction.iter_mut().zip(&g) {
                        *d = v / gn;
                    }
                } else {
                    // seeded ±1/sqrt(n) (xorshift)
                    let a = 1.0 / (n as f64).sqrt();
                    for d in self.fd_direction.iter_mut() {
                        state ^= state << 13;
                        state ^= state >> 7;
                        state ^= state << 17;
                        *d = if state & 1 == 0 { a } else { -a };
                    }
                }
                let model: f64 = g.iter().zip(&self.fd_direction).map(|(a, b)| a * b).sum();
                if mismatch(self, scale, model, tol) {
                    ok = false;
                    break;
                }
            }
        }
        self.fd_gradient = g;
        ok
    }

    /// The largest |entry| of the candidate's states and controls.
    fn candidate_magnitude(&self) -> f64 {
        self.cand
            .xs
            .iter()
            .chain(&self.cand.us)
            .fold(0.0f64, |m, v| m.max(v.abs()))
    }

    /// Derivatives and sweep at the current iterate, as a status on failure.
    pub(super) fn linearize(&mut self, rec: &mut IterationRecord) -> Option<Status> {
        self.linearized_here = true;
        let t0 = Instant::now();
        if !self.lin.fresh {
            if let Err(e) = self.compute_derivatives() {
                self.lin.gradient_norm = f64::NAN;
                return Some(numerical_status(e));
            }
        }
        rec.gradient_norm = self.lin.gradient_norm;
        let t1 = Instant::now();
        rec.timings.derivatives = (t1 - t0).as_secs_f64();
        let swept = self.backward_pass();
        rec.timings.backward = t1.elapsed().as_secs_f64();
        rec.backward_sweeps = self.sweeps;
        rec.regularization = self.qp_stats.reg_used;
        rec.min_quu_eigenvalue = self.qp_stats.min_eig;
        rec.quu_not_pd = self.qp_stats.not_pd;
        rec.clamped_controls = self.qp_stats.clamped;
        rec.square_root_stages = self.square_root_stages;
        match swept {
            Ok(None) => {
                rec.predicted_reduction = self.expected_change(1.0);
                None
            }
            Ok(Some(status)) => {
                rec.regularization = self.lm.mu;
                Some(status)
            }
            Err(e) => Some(numerical_status(e)),
        }
    }

    /// Runs iterations until a stopping rule fires and leaves the returned iterate (the last
    /// one if converged, else the best accepted) as the solver's iterate, with its
    /// derivatives, gradient and sweep. Every numerical outcome is a [`Status`]; the error is
    /// kept for the API's callers and never returned by the loop itself.
    pub fn solve(&mut self, observer: &mut dyn Observer) -> Result<Status, SolverError> {
        let start = Instant::now();
        let stop = self.opts.stopping;
        self.begin();
        // progress: the smallest gradient seen and whether the last step changed the cost
        let mut best_gradient = f64::INFINITY;
        let mut measurable = true;
        let mut stalled = 0usize;
        let status = loop {
            if self.iteration >= stop.max_iterations {
                break Status::MaxIterations;
            }
            if let Some(limit) = stop.time_limit {
                if start.elapsed().as_secs_f64() >= limit {
                    break Status::TimeLimit;
                }
            }
            let mut rec = self.new_record();
            if let Some(status) = self.linearize(&mut rec) {
                if let Some(s) = self.record(rec, observer) {
                    break s;
                }
                break status;
            }
            if self.first_order_optimal() {
                let _ = self.record(rec, observer);
                if stop.check_gradient && !self.gradient_agrees_with_finite_differences() {
                    break Status::DerivativeMismatch;
                }
                break Status::Converged;
            }
            if measurable || self.lin.gradient_norm < 0.999 * best_gradient {
                stalled = 0;
            } else {
                stalled += 1;
            }
            best_gradient = best_gradient.min(self.lin.gradient_norm);
            if stalled >= stop.stall_iterations {
                let _ = self.record(rec, observer);
                break Status::Stalled;
            }
            let t2 = Instant::now();
            let searched = self.line_search(&mut rec);
            rec.timings.forward = t2.elapsed().as_secs_f64();
            let accepted = match searched {
                Ok(a) => a,
                Err(()) => {
                    let _ = self.record(rec, observer);
                    break Status::Diverged;
                }
            };
            let accepted = self.try_fallback(accepted, &mut rec);
            let Some((alpha, actual, pred)) = accepted else {
                // Levenberg-Marquardt: more regularization and another sweep at this iterate
                // (the KKT step has no regularization to increase)
                let lm = matches!(
                    self.opts.regularization,
                    Regularization::LevenbergMarquardt { .. }
                ) && self.opts.step == StepSolver::Riccati;
                if lm && self.increase_mu() {
                    self.iteration += 1;
                    if let Some(s) = self.record(rec, observer) {
                        break s;
                    }
                    continue;
                }
                let _ = self.record(rec, observer);
                break if lm {
                    Status::RegularizationLimit
                } else {
                    Status::LineSearchFailed
                };
            };
            let old = self.cur.cost;
            self.take_step((alpha, actual, pred), &mut rec);
            measurable = (old - self.cur.cost).abs() > stop.cost_change_tol * old.abs().max(1.0);
            if let Some(threshold) = self.opts.switch_to_gauss_newton_below {
                if alpha < threshold {
                    self.gauss_newton_now = true;
                }
            }
            self.fallback_now = false;
            self.iteration += 1;
            if let Some(s) = self.record(rec, observer) {
                break s;
            }
        };
        if !status.converged() {
            // an observer that asked to stop is not called again
            let mut quiet = crate::observer::NoObserver;
            let tell: &mut dyn Observer = if status == Status::StoppedByObserver {
                &mut quiet
            } else {
                observer
            };
            self.return_best(tell);
        }
        self.status = Some(status);
        Ok(status)
    }

    /// Makes the best accepted iterate the current one, if it is not, and evaluates its
    /// derivatives and sweep (recorded as one more trace row without a step) so that the
    /// gradient, the gains and the trace's last record describe it.
    fn return_best(&mut self, observer: &mut dyn Observer) {
        let best_is_better = self.best.gaps.sum < self.cur.gaps.sum
            || (self.best.gaps.sum == self.cur.gaps.sum && self.best.cost < self.cur.cost);
        if best_is_better {
            std::mem::swap(&mut self.cur, &mut self.best);
            self.best.copy_from(&self.cur);
            self.lin.fresh = false;
            self.linearized_here = false;
            self.have_multipliers = false;
        }
        if self.linearized_here {
            return;
        }
        let mut rec = self.new_record();
        let _ = self.linearize(&mut rec);
        let _ = self.record(rec, observer);
    }

    /// The trace so far.
    pub fn trace(&self) -> &[IterationRecord] {
        &self.trace
    }

    /// The result: the returned iterate (after [`solve`](Self::solve): the last iterate if
    /// converged, else the best accepted one), its gradient and the gains of the sweep at it,
    /// and the trace. Allocates.
    pub fn result(&self) -> SolveResult {
        let mut r = SolveResult {
            status: Status::MaxIterations,
            iterations: 0,
            cost: f64::NAN,
            nx: 0,
            nu: 0,
            horizon: 0,
            max_gap: 0.0,
            gradient_norm: f64::NAN,
            gradient: Vec::new(),
            quu_not_pd: 0,
            states: Vec::new(),
            controls: Vec::new(),
            feedback: Vec::new(),
            feedforward: Vec::new(),
            costate: Vec::new(),
            trace: Vec::new(),
            quu_profile: None,
            constraints: None,
        };
        self.result_into(&mut r);
        r.trace = self.trace.clone();
        r
    }

    /// [`result`](Self::result) into `out` but for the trace (left as it is) and
    /// [`SolveResult::constraints`] (left as it is): the iterate, its gradient, costate and
    /// gains, the status and counts. Allocates nothing once `out` has held a result of this
    /// solver (`Vec::clone_from` keeps the capacity).
    pub fn result_into(&self, out: &mut SolveResult) {
        let (nx, nu, horizon) = (self.nx, self.nu, self.horizon);
        out.status = self.status.unwrap_or(Status::MaxIterations);
        out.iterations = self.iteration;
        out.cost = self.cur.cost;
        (out.nx, out.nu, out.horizon) = (nx, nu, horizon);
        out.max_gap = self.cur.gaps.max;
        out.gradient_norm = self.lin.gradient_norm;
        out.gradient.resize(horizon * nu, 0.0);
        if self.lin.fresh {
            self.gradient(&mut out.gradient);
        } else {
            out.gradient.fill(f64::NAN);
        }
        out.quu_not_pd = self.qp_stats.not_pd;
        out.states.clone_from(&self.cur.xs);
        out.controls.clone_from(&self.cur.us);
        out.feedback.resize(horizon * nu * nx, 0.0);
        for (t, k) in out.feedback.chunks_exact_mut(nu * nx).enumerate() {
            self.gains.write_into(t, k);
        }
        out.feedforward.clone_from(&self.k);
        out.costate.clear();
        if self.lin.fresh {
            out.costate.extend_from_slice(&self.lin.costate);
        }
        out.quu_profile.clone_from(&self.quu_profile);
    }
}
