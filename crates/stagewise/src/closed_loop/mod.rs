//! Closed-loop simulation of a feedback policy under additive state noise.
//!
//! The policy is the neighbouring-extremal feedback around a nominal optimum `(x*, u*)`:
//! `u_t = u*_t + K_t (x_t - x*_t)`, and the plant is `x_{t+1} = f_t(x_t, u_t) + w_t` with the
//! noise `w_t` supplied by the caller (so that the library needs no random number generator
//! and the caller controls seeding). Success, as in the paper's `fig:feedback_comp`, is
//! `||x_T - x_target||_2 < tolerance`.

use crate::error::ModelError;
use crate::model::{Model, Problem};

/// `u_t = u*_t + K_t (x_t - x*_t)`; slices stage-major, `K_t` nu×nx column-major
/// (as in [`crate::SolveResult::feedback`]).
#[derive(Debug, Clone, Copy)]
pub struct FeedbackPolicy<'a> {
    /// `x*_0..x*_T`, `(T+1)*nx`
    pub states: &'a [f64],
    /// `u*_0..u*_{T-1}`, `T*nu`
    pub controls: &'a [f64],
    /// `K_0..K_{T-1}`, `T*nu*nx`
    pub gains: &'a [f64],
}

/// One simulated run.
#[derive(Debug, Clone, PartialEq)]
pub struct ClosedLoopRun {
    /// `(T+1)*nx` states
    pub states: Vec<f64>,
    /// `T*nu` applied controls
    pub controls: Vec<f64>,
    /// the cost of the run, `sum c_t(x_t, u_t) + C_T(x_T)`
    pub cost: f64,
}

/// `||x_last - target||_2` of a state trajectory (stage-major, the last `target.len()`
/// entries are the final state): the paper's success measure.
pub(crate) fn final_error(states: &[f64], target: &[f64]) -> f64 {
    let last = &states[states.len() - target.len()..];
    last.iter()
        .zip(target)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt()
}

impl ClosedLoopRun {
    /// `||x_T - target||_2`.
    pub fn final_error(&self, target: &[f64]) -> f64 {
        final_error(&self.states, target)
    }

    /// `||x_T - target||_2 < tolerance`.
    pub fn succeeded(&self, target: &[f64], tolerance: f64) -> bool {
        self.final_error(target) < tolerance
    }
}

/// One plant transition `x_{t+1} = f_t(x, u) + w_t` into `next` (`noise(t, w)` fills `w`,
/// zeroed first); returns the stage cost, or an error naming the stage if the state leaves
/// the finite numbers.
pub(crate) fn plant_step<P: Model>(
    plant: &P,
    t: usize,
    x: &[f64],
    u: &[f64],
    next: &mut [f64],
    w: &mut [f64],
    noise: &mut impl FnMut(usize, &mut [f64]),
    ws: &mut P::Workspace,
) -> Result<f64, ModelError> {
    let cost = plant.step(t, x, u, next, ws);
    add_noise(t, next, w, noise)?;
    Ok(cost)
}

/// `next += w_t` (`noise(t, w)` fills `w`, zeroed before); `Err` when the state left the
/// finite numbers.
fn add_noise(
    t: usize,
    next: &mut [f64],
    w: &mut [f64],
    noise: &mut impl FnMut(usize, &mut [f64]),
) -> Result<(), ModelError> {
    w.fill(0.0);
    noise(t, w);
    for (n, wi) in next.iter_mut().zip(w.iter()) {
        *n += wi;
    }
    if next.iter().any(|v| !v.is_finite()) {
        return Err(ModelError::NonFinite {
            what: "closed-loop state",
            stage: t,
        });
    }
    Ok(())
}

/// Simulates `policy` on `problem` from its `x_0`; `noise(t, w)` fills `w_t` (nx entries)
/// before each transition. Checks the policy's dimensions; a non-finite state is an error
/// naming the stage.
pub fn simulate<M: Model>(
    problem: &Problem<M>,
    policy: FeedbackPolicy<'_>,
    noise: impl FnMut(usize, &mut [f64]),
    ws: &mut M::Workspace,
) -> Result<ClosedLoopRun, ModelError> {
    run_policy(problem, policy, noise, ws, true)
}

/// As [`simulate`] without the cost ([`Model::next_state`]; the run's `cost` is NaN): the
/// same states and controls to the bit, for experiments that judge the states alone (the
/// report's success rates and state bands).
pub fn simulate_states<M: Model>(
    problem: &Problem<M>,
    policy: FeedbackPolicy<'_>,
    noise: impl FnMut(usize, &mut [f64]),
    ws: &mut M::Workspace,
) -> Result<ClosedLoopRun, ModelError> {
    run_policy(problem, policy, noise, ws, false)
}

fn check_policy(
    policy: &FeedbackPolicy<'_>,
    (nx, nu, horizon): (usize, usize, usize),
) -> Result<(), ModelError> {
    let checks = [
        ("policy states", policy.states.len(), (horizon + 1) * nx),
        ("policy controls", policy.controls.len(), horizon * nu),
        ("policy gains", policy.gains.len(), horizon * nu * nx),
    ];
    for (what, got, expected) in checks {
        if got != expected {
            return Err(ModelError::Shape {
                what,
                expected: expected.to_string(),
                got: got.to_string(),
            });
        }
    }
    Ok(())
}

fn run_policy<M: Model>(
    problem: &Problem<M>,
    policy: FeedbackPolicy<'_>,
    mut noise: impl FnMut(usize, &mut [f64]),
    ws: &mut M::Workspace,
    with_cost: bool,
) -> Result<ClosedLoopRun, ModelError> {
    let (nx, nu, horizon) = (problem.nx(), problem.nu(), problem.horizon());
    check_policy(&policy, (nx, nu, horizon))?;
    let mut states = vec![0.0; (horizon + 1) * nx];
    let mut controls = vec![0.0; horizon * nu];
    let mut w = vec![0.0; nx];
    states[..nx].copy_from_slice(problem.x0());
    let mut cost = 0.0;
    for t in 0..horizon {
        let (head, tail) = states.split_at_mut((t + 1) * nx);
        let x = &head[t * nx..];
        let u = &mut controls[t * nu..(t + 1) * nu];
        let k = &policy.gains[t * nu * nx..(t + 1) * nu * nx];
        for i in 0..nu {
            let mut v = policy.controls[t * nu + i];
            for j in 0..nx {
                v += k[j * nu + i] * (x[j] - policy.states[t * nx + j]);
            }
            u[i] = v;
        }
        let next = &mut tail[..nx];
        if with_cost {
            cost += plant_step(problem.model(), t, x, u, next, &mut w, &mut noise, ws)?;
        } else {
            problem.model().next_state(t, x, u, next, ws);
            add_noise(t, next, &mut w, &mut noise)?;
        }
    }
    cost = match with_cost {
        true => cost + problem.model().terminal_cost(&states[horizon * nx..], ws),
        false => f64::NAN,
    };
    Ok(ClosedLoopRun {
        states,
        controls,
        cost,
    })
}

mod interior;
pub mod mpc;
pub use mpc::{simulate_mpc, MpcHorizon, MpcMode, MpcRun, MpcSettings, MpcTick, SolveTimes};
