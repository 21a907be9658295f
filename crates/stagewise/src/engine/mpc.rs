//! Reusing one [`Solver`] every control tick, as model predictive control does, without
//! allocating: a new measured initial state, a shift of the horizon by one stage, and a
//! budget for the next [`Solver::solve`] (which starts its own trace each time).
//!
//! ```
//! # use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
//! # struct Cubic;
//! # impl AdModel for Cubic {
//! #     fn nx(&self) -> usize { 1 }
//! #     fn nu(&self) -> usize { 1 }
//! #     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
//! #         next[0] = x[0] + (u[0] - x[0] * x[0] * x[0]) * 0.1;
//! #         x[0] * x[0] + u[0] * u[0]
//! #     }
//! #     fn terminal<D: Scalar>(&self, x: &[D]) -> D { (x[0] - 1.0) * (x[0] - 1.0) * 10.0 }
//! # }
//! use stagewise::engine::mpc::ShiftTail;
//! use stagewise::{Method, NoObserver, Problem, Solver};
//! let problem = Problem::new(AutoDiff(Cubic), vec![0.5], 20).unwrap();
//! let mut solver = Solver::new(&problem, Method::Ddp.options(), &[0.0; 20]).unwrap();
//! solver.solve(&mut NoObserver).unwrap();
//! let mut x = 0.5;
//! for _tick in 0..5 {
//!     // apply the first control to the plant (here the model itself), measure, shift, resolve
//!     let u = solver.controls()[0];
//!     x = x + (u - x * x * x) * 0.1;
//!     solver.shift(ShiftTail::RepeatLast).unwrap();
//!     solver.set_initial_state(&[x]).unwrap();
//!     solver.set_budget(Some(10), None).unwrap();
//!     let status = solver.solve(&mut NoObserver).unwrap();
//!     assert!(status.converged());
//!     assert!(solver.trace().len() <= 11, "each solve keeps its own trace");
//! }
//! ```

use super::Solver;
use crate::error::{ModelError, SolverError};
use crate::Differentiable;

/// How [`Solver::shift`] fills the last stage's control after dropping the first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ShiftTail {
    /// `u_{T-1} ← u_{T-1}` of before (the old last control, repeated)
    RepeatLast,
    /// `u_{T-1} ← ū_{T-1} + K_{T-1} (x̄_T - x̄_{T-1})`: the last feedback gain of the last sweep
    /// applied at the old terminal state, the new last stage's predicted start
    LastGain,
}

impl<M: Differentiable> Solver<'_, M> {
    /// The initial state of the next solve (the problem's `x_0` until changed).
    pub fn initial_state(&self) -> &[f64] {
        &self.x0
    }

    /// Sets a new initial state `x_0` (a measured state) and rolls the current controls out
    /// from it; the controls, gains, multipliers and regularization state are kept as the
    /// warm start. Does not allocate.
    pub fn set_initial_state(&mut self, x0: &[f64]) -> Result<(), SolverError> {
        if x0.len() != self.nx {
            return Err(ModelError::X0Length {
                expected: self.nx,
                got: x0.len(),
            }
            .into());
        }
        if let Some((index, &value)) = x0.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(ModelError::NonFiniteX0 { index, value }.into());
        }
        self.x0.copy_from_slice(x0);
        self.reroll()
    }

    /// Shifts the horizon by one stage: drops `u_0`, moves `u_1..u_{T-1}` (and the gains,
    /// feedforward terms and multipliers of the last sweep) one stage earlier, fills the last
    /// stage by `tail`, takes the old `x̄_1` as the new initial state and rolls out. Call
    /// [`set_initial_state`](Self::set_initial_state) with the measured state next. Does not
    /// allocate.
    pub fn shift(&mut self, tail: ShiftTail) -> Result<(), SolverError> {
        let (nx, nu, t_end) = (self.nx, self.nu, self.horizon);
        let last_gain = tail == ShiftTail::LastGain;
        if last_gain {
            // the new last control, from the old last stage's gain at the old x̄_T
            let gain = self.gains.get(t_end - 1);
            for i in 0..nu {
                let mut v = self.us[(t_end - 1) * nu + i];
                for j in 0..nx {
                    v += gain[(i, j)] * (self.xs[t_end * nx + j] - self.xs[(t_end - 1) * nx + j]);
                }
                self.du[i] = v;
            }
        }
        self.us.copy_within(nu.., 0);
        self.k.copy_within(nu.., 0);
        if last_gain {
            self.us[(t_end - 1) * nu..].copy_from_slice(&self.du);
        }
        // K_t <- K_{t+1}
        self.gains.shift_down(t_end);
        self.multipliers.copy_within(nx.., 0);
        self.costate.copy_within(nx.., 0);
        self.x0.copy_from_slice(&self.xs[nx..2 * nx]);
        if let Some(b) = self.problem.bounds() {
            for t in 0..t_end {
                b.clamp(t, &mut self.us[t * nu..(t + 1) * nu]);
            }
        }
        self.reroll()
    }

    /// The budget of the next solves: an iteration limit and a wall-clock limit in seconds
    /// (`None`: none); the status says which one ended a solve.
    pub fn set_budget(
        &mut self,
        max_iterations: Option<usize>,
        time_limit: Option<f64>,
    ) -> Result<(), SolverError> {
        let mut o = self.opts;
        o.stopping.max_iterations = max_iterations.unwrap_or(usize::MAX);
        o.stopping.time_limit = time_limit;
        o.validate()?;
        self.opts = o;
        Ok(())
    }

    /// Rolls the current controls out from `x0` into the iterate (no allocation).
    fn reroll(&mut self) -> Result<(), SolverError> {
        self.cost = self.problem.rollout_from(
            &self.x0,
            &self.us,
            &mut self.xs,
            &mut self.stage_costs,
            &mut self.ws,
        )?;
        self.derivatives_fresh = false;
        self.linearized_here = false;
        self.qp_fresh = false;
        Ok(())
    }
}
