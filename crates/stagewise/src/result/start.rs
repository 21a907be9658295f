//! Where a solve starts ([`Start`]): controls, and states and multipliers where given; a
//! result gives the start of a warm solve ([`SolveResult::warm_start`]).

use super::{Multipliers, SolveResult};

/// Where a solve starts: the controls `ū` (`T*nu`, stage-major), and optionally
///
/// * the states `x̄` (`(T+1)*nx`): a multiple-shooting start, whose gaps
///   `d_t = f(x̄_t, ū_t) - x̄_{t+1}` (and `x_0 - x̄_0`) the steps close
///   ([`Solver::from_trajectory`](crate::Solver::from_trajectory) for the engine: no
///   rollout of `ū` is computed, [`crate::constrained::ipm::solve_from`] for
///   the interior-point method); without them the states are the rollout of `ū` from `x_0`;
/// * the multipliers of the constraints (the layout of [`Multipliers::for_problem`], as a
///   result's [`ConstraintReport::multipliers`](crate::ConstraintReport::multipliers)
///   returns them): the augmented Lagrangian's first estimate `λ, μ` instead of zero, the
///   interior-point method's first `ν` and `z` (each `z` and slack at least
///   [`WARM_PUSH`](crate::constrained::ipm::WARM_PUSH), the barrier then restarted at the
///   point's average complementarity, as the warm-started ticks of model predictive control
///   do: [`crate::constrained::ipm::solve_start`]). Control limits in the stage QP need none (each stage QP computes them):
///   there the limits' entries are checked and not used.
#[derive(Debug, Clone, Copy)]
pub struct Start<'a> {
    /// `ū`, `T*nu`
    pub controls: &'a [f64],
    /// `x̄`, `(T+1)*nx`, or `None` for the rollout of the controls
    pub states: Option<&'a [f64]>,
    /// the constraints' multipliers, or `None` for the method's own first values
    pub multipliers: Option<&'a Multipliers>,
}

impl<'a> Start<'a> {
    /// A single-shooting start from `controls`, the multipliers the method's own.
    pub fn controls(controls: &'a [f64]) -> Self {
        Self {
            controls,
            states: None,
            multipliers: None,
        }
    }
    /// The same start with the states `x̄` (multiple shooting).
    pub fn with_states(self, states: &'a [f64]) -> Self {
        Self {
            states: Some(states),
            ..self
        }
    }
    /// The same start with the constraints' multipliers.
    pub fn with_multipliers(self, multipliers: &'a Multipliers) -> Self {
        Self {
            multipliers: Some(multipliers),
            ..self
        }
    }
}

impl SolveResult {
    /// The start at this result's iterate: its controls and states, and its multipliers if
    /// it has constraints (a warm start for the same problem, [`crate::solve_from`]).
    pub fn warm_start(&self) -> Start<'_> {
        Start {
            controls: &self.controls,
            states: Some(&self.states),
            multipliers: self.multipliers(),
        }
    }
}
