//! Phase 4: the iteration loop, the line search and the stopping rules, and the result.

use super::options::{AlphaStart, Curvature, Options, Regularization, StepSolver};
use super::trace::{ConvergedBy, IterationRecord, SolveResult, Status};
use super::Solver;
use crate::error::SolverError;
use crate::model::Problem;
use crate::observer::Observer;
use crate::Differentiable;
use std::time::Instant;

impl<'p, M: Differentiable> Solver<'p, M> {
    fn finish(
        &mut self,
        status: Status,
        record: IterationRecord,
        observer: &mut dyn Observer,
    ) -> Status {
        self.trace.push(record);
        let _ = observer.on_iteration(&record);
        self.status = Some(status);
        status
    }

    /// Runs iterations until a stopping rule fires. Errors only for model failures and, with
    /// [`Regularization::None`], a singular `Q_uu`; every numerical outcome is the status.
    pub fn solve(&mut self, observer: &mut dyn Observer) -> Result<Status, SolverError> {
        let start = Instant::now();
        let stop = self.opts.stopping;
        let ls = self.opts.line_search;
        loop {
            if self.iteration >= stop.max_iterations {
                self.status = Some(Status::MaxIterations);
                return Ok(Status::MaxIterations);
            }
            if let Some(limit) = stop.time_limit {
                if start.elapsed().as_secs_f64() >= limit {
                    self.status = Some(Status::TimeLimit);
                    return Ok(Status::TimeLimit);
                }
            }
            let mut rec = IterationRecord::new(self.iteration, self.cost);
            rec.gauss_newton = self.curvature_now() == Curvature::GaussNewton;
            let t0 = Instant::now();
            if !self.derivatives_fresh {
                self.compute_derivatives()?;
            }
            rec.gradient_norm = self.gradient_norm;
            let t1 = Instant::now();
            rec.timings.derivatives = (t1 - t0).as_secs_f64();
            let failed = self.backward_pass()?;
            rec.timings.backward = t1.elapsed().as_secs_f64();
            rec.backward_sweeps = self.sweeps;
            if let Some(status) = failed {
                rec.regularization = self.mu;
                return Ok(self.finish(status, rec, observer));
            }
            rec.regularization = self.reg_used;
            rec.min_quu_eigenvalue = self.min_eig;
            rec.quu_not_pd = self.not_pd;
            rec.predicted_reduction = self.expected_change(1.0);
            let scale = self.cost.abs().max(1.0);
            if self.gradient_norm <= stop.gradient_tol {
                return Ok(self.finish(Status::Converged(ConvergedBy::Gradient), rec, observer));
            }
            if rec.predicted_reduction.abs() <= stop.predicted_tol * scale {
                return Ok(self.finish(
                    Status::Converged(ConvergedBy::PredictedReduction),
                    rec,
                    observer,
                ));
            }
            // line search
            let t2 = Instant::now();
            let mut alpha = match ls.start {
                AlphaStart::One => 1.0,
                AlphaStart::Last => self.alpha_last,
            };
            let mut accepted = None;
            while alpha >= ls.min_alpha {
                rec.line_search_trials += 1;
                let j = self.try_step(alpha);
                let actual = j - self.cost;
                let pred = self.expected_change(alpha);
                let ratio = actual / pred;
                let ok = j.is_finite()
                    && ratio >= ls.accept_ratio
                    && (!ls.require_decrease || actual < 0.0);
                if ok {
                    accepted = Some((alpha, actual, pred));
                    break;
                }
                alpha *= ls.factor;
            }
            rec.timings.forward = t2.elapsed().as_secs_f64();
            let Some((alpha, actual, pred)) = accepted else {
                // Levenberg-Marquardt: more regularization and another sweep at this iterate
                // (the KKT step has no regularization to increase)
                if matches!(
                    self.opts.regularization,
                    Regularization::LevenbergMarquardt { .. }
                ) && self.opts.step == StepSolver::Riccati
                {
                    if self.increase_mu() {
                        self.trace.push(rec);
                        self.iteration += 1;
                        if observer.on_iteration(&rec).is_break() {
                            self.status = Some(Status::StoppedByObserver);
                            return Ok(Status::StoppedByObserver);
                        }
                        continue;
                    }
                    return Ok(self.finish(Status::RegularizationLimit, rec, observer));
                }
                return Ok(self.finish(Status::LineSearchFailed, rec, observer));
            };
            let old = self.cost;
            self.accept_step(alpha);
            self.decrease_mu();
            self.alpha_last = alpha;
            rec.alpha = alpha;
            rec.actual_reduction = actual;
            rec.predicted_reduction_accepted = pred;
            rec.new_cost = self.cost;
            if let Some(threshold) = self.opts.switch_to_gauss_newton_below {
                if alpha < threshold {
                    self.gauss_newton_now = true;
                }
            }
            self.trace.push(rec);
            self.iteration += 1;
            if observer.on_iteration(&rec).is_break() {
                self.status = Some(Status::StoppedByObserver);
                return Ok(Status::StoppedByObserver);
            }
            if (old - self.cost).abs() <= stop.cost_change_tol * old.abs().max(1.0) {
                self.status = Some(Status::Converged(ConvergedBy::CostChange));
                return Ok(Status::Converged(ConvergedBy::CostChange));
            }
        }
    }

    /// The trace so far.
    pub fn trace(&self) -> &[IterationRecord] {
        &self.trace
    }

    /// The result: the best iterate (lowest cost seen on the accepted trajectory), the gains
    /// of the last backward sweep and the trace. Allocates.
    pub fn result(&self) -> SolveResult {
        let (nx, nu) = (self.nx, self.nu);
        let mut feedback = Vec::with_capacity(self.horizon * nu * nx);
        for t in 0..self.horizon {
            for j in 0..nx {
                feedback.extend_from_slice(self.gains.col(t, j));
            }
        }
        SolveResult {
            status: self.status.unwrap_or(Status::MaxIterations),
            iterations: self.iteration,
            cost: self.cost_best,
            states: self.xs_best.clone(),
            controls: self.us_best.clone(),
            feedback,
            feedforward: self.k.clone(),
            trace: self.trace.clone(),
            quu_profile: self.quu_profile.clone(),
        }
    }
}

/// Solves `problem` from `initial_controls` with `options`: [`Solver::new`], then
/// [`Solver::solve`], then [`Solver::result`].
pub fn solve<M: Differentiable>(
    problem: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    observer: &mut dyn Observer,
) -> Result<SolveResult, SolverError> {
    let mut solver = Solver::new(problem, options, initial_controls)?;
    solver.solve(observer)?;
    Ok(solver.result())
}
