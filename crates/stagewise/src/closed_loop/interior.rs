//! The closed loop of [`simulate_mpc`](super::mpc::simulate_mpc) with the interior-point
//! method ([`BoundsTreatment::InteriorPoint`](crate::BoundsTreatment::InteriorPoint)): one
//! [`IpmSolver`] for every tick, shifted, moved to the measured state and warm-started
//! (multipliers and slacks included, the barrier restarted at the shifted point's
//! complementarity); after the initial solve a tick allocates nothing. The receding horizon
//! with an iteration budget per tick only (the real-time iteration, the shrinking horizon,
//! cold starts and time budgets are the engine's).

use super::mpc::{drive, MpcHorizon, MpcMode, MpcRun, MpcSettings, MpcTick};
use crate::constrained::ipm::IpmSolver;
use crate::error::{ModelError, SolverError};
use crate::model::Problem;
use crate::observer::NoObserver;
use crate::result::Status;
use crate::{Differentiable, Model, Options};
use std::time::Instant;

/// `Err` naming the setting the interior-point closed loop does not take.
fn check(settings: &MpcSettings) -> Result<usize, SolverError> {
    let refuse = |reason: &str| {
        Err(SolverError::InvalidOption {
            field: "mpc with the interior-point method",
            reason: format!("{reason}; the receding horizon with warm-started solves of a budget of iterations is supported"),
        })
    };
    match settings {
        MpcSettings {
            mode: MpcMode::RealTime(_),
            ..
        } => refuse("no real-time iteration"),
        MpcSettings {
            horizon: MpcHorizon::Shrinking,
            ..
        } => refuse("no shrinking horizon"),
        MpcSettings {
            time_budget: Some(_),
            ..
        } => refuse("no time budget"),
        MpcSettings {
            warm_start: false, ..
        } => refuse("no cold starts"),
        MpcSettings {
            mode: MpcMode::Iterations(i),
            ..
        } => Ok(*i),
    }
}

fn tick_of<M: Differentiable>(s: &mut IpmSolver<'_, M>, status: Status, time: f64) -> MpcTick {
    MpcTick {
        status,
        iterations: s.last_solve().1,
        solve_time: time,
        cost: s.cost(),
        gradient_norm: s.dual_infeasibility(),
    }
}

/// [`simulate_mpc`](super::mpc::simulate_mpc) with the interior-point method (the arguments
/// are its; `settings` as the [module](self) says).
pub(super) fn simulate_ipm<M: Differentiable, P: Model>(
    controller: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    (plant, settings): (&P, &MpcSettings),
    noise: impl FnMut(usize, &mut [f64]),
    on_tick: impl FnMut(usize, &MpcTick),
) -> Result<MpcRun, SolverError> {
    let budget = check(settings)?;
    let nu = controller.nu();
    let mut solver = IpmSolver::new(controller, &options, initial_controls)?;
    solver.set_budget(settings.initial_iterations);
    let t0 = Instant::now();
    let status = solver.solve(&mut NoObserver)?;
    let initial = tick_of(&mut solver, status, t0.elapsed().as_secs_f64());
    solver.set_budget(budget);
    let (states, controls, cost, ticks) = drive(
        plant,
        controller.x0(),
        nu,
        settings.steps,
        noise,
        on_tick,
        |k, x, u| {
            let start = Instant::now();
            if k > 0 {
                match solver.shift().and_then(|()| solver.set_initial_state(x)) {
                    Ok(()) => {}
                    // the model left the finite numbers at the new start: the plan's next
                    // control, and the tick says so
                    Err(SolverError::Model(ModelError::NonFinite { .. })) => {
                        u.copy_from_slice(&solver.controls()[..nu]);
                        return Ok(super::mpc::diverged_tick(start));
                    }
                    Err(e) => return Err(e),
                }
            }
            let status = solver.solve(&mut NoObserver)?;
            u.copy_from_slice(&solver.controls()[..nu]);
            Ok(tick_of(&mut solver, status, start.elapsed().as_secs_f64()))
        },
    )?;
    Ok(MpcRun {
        states,
        controls,
        cost,
        initial,
        ticks,
    })
}
