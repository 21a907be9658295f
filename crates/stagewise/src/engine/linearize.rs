//! Phase 1 of an iteration: every stage's derivatives at the nominal trajectory, the costate
//! `λ_T = C_T,x`, `λ_t = c_x + f_x' λ_{t+1}` and the exact gradient `dJ/du_t = c_u + f_u' λ_{t+1}`;
//! for the costate and multiplier curvatures also the contractions `w·f_zz`.

use super::{finite, first_bad_stage, first_order, Solver};
use crate::error::SolverError;
use crate::model::{ControlBounds, DynamicsHessian, StageDerivatives};
use crate::options::Curvature;
use crate::Differentiable;
use std::time::Instant;

/// Bytes of stage-derivative buffers that one thread evaluates before running the costate step
/// over them, from the last block of stages back: about an eighth of the 2 MiB L2.
const DERIVATIVE_BLOCK_BYTES: usize = 256 * 1024;

/// The costate recursion `λ_t = c_x + f_x' λ_{t+1}` and the gradient
/// `∂J/∂u_t = c_u + f_u' λ_{t+1}` (in `du`, one stage at a time) for `t` from `hi - 1` down
/// to `lo`; returns `gmax` updated with the gradient's largest |entry|. `λ_hi` must be there.
///
/// With control limits the gradient is the projected one: a component at its lower limit
/// with `g > 0`, or at its upper limit with `g < 0`, counts as zero (the first-order
/// condition of the box-constrained problem).
fn costate_pass(
    costate: &mut [f64],
    du: &mut [f64],
    derivs: &[StageDerivatives],
    (nx, bounds, us): (usize, Option<&ControlBounds>, &[f64]),
    (lo, hi): (usize, usize),
    mut gmax: f64,
) -> f64 {
    let nu = du.len();
    for t in (lo..hi).rev() {
        let (head, tail) = costate.split_at_mut((t + 1) * nx);
        let lam_next = &tail[..nx];
        let d = &derivs[t];
        first_order(&mut head[t * nx..], d.cx(), d.fx(), lam_next);
        first_order(du, d.cu(), d.fu(), lam_next);
        if let Some(b) = bounds {
            b.project_gradient(t, &us[t * nu..(t + 1) * nu], du);
        }
        gmax = du.iter().fold(gmax, |a, g| a.max(g.abs()));
    }
    gmax
}

impl<'p, M: Differentiable> Solver<'p, M> {
    /// Evaluates every stage's derivatives at the current iterate, the terminal derivatives,
    /// the costate and the gradient; and, for the costate and multiplier curvatures, the
    /// contractions `w·f_zz`.
    pub fn compute_derivatives(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let model = self.problem.model();
        let it = self.iteration;
        let t_end = self.horizon;
        model.prepare_derivatives(&self.cur.xs, &self.cur.us);
        self.lin.term.clear();
        model.terminal_derivatives(&self.cur.xs[t_end * nx..], &mut self.lin.term, &mut self.ws);
        self.lin.costate[t_end * nx..].copy_from_slice(self.lin.term.x());
        let mut gmax = 0.0f64;
        let (xs, us) = (&self.cur.xs, &self.cur.us);
        let eval = |t: usize, d: &mut StageDerivatives, ws: &mut M::Workspace| {
            d.clear();
            model.derivatives(
                t,
                &xs[t * nx..(t + 1) * nx],
                &us[t * nu..(t + 1) * nu],
                d,
                ws,
            );
        };
        // with the thread count left to the solver, the first evaluation runs serially and
        // is timed to choose between one thread and all cores
        let timed = self.stages.undecided().then(Instant::now);
        let stage_bytes = self.lin.derivs[0].bytes();
        if self.stages.is_serial() {
            // blocks of stages from the last block back, each evaluated in stage order and
            // then swept by the costate step while its derivatives are still in cache (a
            // separate pass over all stages cost 35-40% of the derivatives of the 4x1 LQR at
            // T = 10^4)
            let block = (DERIVATIVE_BLOCK_BYTES / stage_bytes).max(1);
            let mut hi = t_end;
            while hi > 0 {
                let lo = hi.saturating_sub(block);
                for t in lo..hi {
                    eval(t, &mut self.lin.derivs[t], &mut self.ws);
                }
                // checked after the whole block: read right after the model's stores, the
                // check waited on them (4x1 LQR derivatives: 8.2 against 7.6 us at T = 100)
                for t in lo..hi {
                    self.lin.non_finite[t] = self.lin.derivs[t].first_non_finite();
                }
                gmax = costate_pass(
                    &mut self.lin.costate,
                    &mut self.du,
                    &self.lin.derivs,
                    (nx, self.bounds.as_ref(), &self.cur.us),
                    (lo, hi),
                    gmax,
                );
                hi = lo;
            }
        } else {
            self.stages.for_each(
                &mut self.lin.derivs,
                &mut self.lin.non_finite,
                &mut self.ws,
                |t, d, ws| {
                    eval(t, d, ws);
                    d.first_non_finite()
                },
            );
            gmax = costate_pass(
                &mut self.lin.costate,
                &mut self.du,
                &self.lin.derivs,
                (nx, self.bounds.as_ref(), &self.cur.us),
                (0, t_end),
                gmax,
            );
        }
        if let Some(start) = timed {
            let seconds = start.elapsed().as_secs_f64();
            self.stages.decide(seconds, t_end, stage_bytes);
        }
        // the stages' errors first (in stage order, whatever the evaluation order), then the
        // terminal one
        first_bad_stage(&self.lin.non_finite, it)?;
        finite(self.lin.term.first_non_finite(), t_end, it)?;
        self.lin.gradient_norm = gmax;
        self.costate_contractions()?;
        self.lin.fresh = true;
        Ok(())
    }

    /// For the costate and multiplier curvatures, the contractions `w·f_zz` known before the
    /// sweep (`w = λ_{t+1}`, or the dynamics multipliers), each stage's in the workspace that
    /// evaluated its derivatives (a model may keep what the contraction at the same point
    /// reuses: a discretized model's substep memo).
    fn costate_contractions(&mut self) -> Result<(), SolverError> {
        let (nx, nu) = (self.nx, self.nu);
        let model = self.problem.model();
        let it = self.iteration;
        if matches!(
            self.curvature_now(),
            Curvature::Costate | Curvature::Multipliers
        ) {
            let src = if self.curvature_now() == Curvature::Multipliers && self.have_multipliers {
                &self.multipliers
            } else {
                &self.lin.costate
            };
            let (xs, us) = (&self.cur.xs, &self.cur.us);
            let eval = |t: usize, h: &mut DynamicsHessian, ws: &mut M::Workspace| {
                h.clear();
                model.dynamics_hessian(
                    t,
                    &xs[t * nx..(t + 1) * nx],
                    &us[t * nu..(t + 1) * nu],
                    &src[(t + 1) * nx..(t + 2) * nx],
                    h,
                    ws,
                );
                h.first_non_finite()
            };
            self.stages.for_each(
                &mut self.lin.hess,
                &mut self.lin.non_finite,
                &mut self.ws,
                eval,
            );
            first_bad_stage(&self.lin.non_finite, it)?;
        }
        Ok(())
    }
}
