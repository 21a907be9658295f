//! Closed-loop model predictive control: at every control step the plant's state is measured,
//! the controller's horizon moves one stage ([`Solver::shift`]), the solver runs from its warm
//! start within a budget ([`MpcMode`]), and the first control is applied to the plant
//!
//! ```text
//! x_{k+1} = f_plant,k(x_k, u_k) + w_k,    u_k = ū_0 of the solve at tick k (from x_k)
//! ```
//!
//! The plant is any [`Model`]: the controller's own model, or a copy built with other
//! parameters (a model mismatch). The noise `w_k` comes from the caller (seeded there). One
//! [`Solver`] serves every tick; after its first solve a tick allocates nothing.
//!
//! ```
//! # use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
//! # #[derive(Clone)]
//! # struct Cubic;
//! # impl AdModel for Cubic {
//! #     fn nx(&self) -> usize { 1 }
//! #     fn nu(&self) -> usize { 1 }
//! #     fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
//! #         next[0] = x[0] + (u[0] - x[0] * x[0] * x[0]) * 0.1;
//! #         (x[0] - 1.0) * (x[0] - 1.0) + u[0] * u[0] * 0.1
//! #     }
//! #     fn terminal<D: Scalar>(&self, x: &[D]) -> D { (x[0] - 1.0) * (x[0] - 1.0) * 10.0 }
//! # }
//! use stagewise::closed_loop::{simulate_mpc, MpcMode, MpcSettings};
//! use stagewise::{Method, NoObserver, Problem};
//! let controller = Problem::new(AutoDiff(Cubic), vec![0.0], 10).unwrap();
//! let settings = MpcSettings { steps: 30, ..MpcSettings::new(MpcMode::Iterations(5)) };
//! let run = simulate_mpc(&controller, Method::Ddp.options(), &[0.0; 10], &AutoDiff(Cubic),
//!                        &settings, |_, _| {}, |_, _| {}).unwrap();
//! assert_eq!(run.ticks.len(), 30);
//! // driven towards x = 1, held where the control's cost balances the state's (x ≈ 0.86)
//! assert!(run.states[30] > 0.8 && run.states[30] < 1.0, "{}", run.states[30]);
//! assert!(run.ticks.iter().all(|t| t.iterations <= 5));
//! ```

use crate::engine::reuse::{RtiStep, ShiftTail, WarmStart};
use crate::error::{ModelError, SolverError};
use crate::model::Problem;
use crate::observer::NoObserver;
use crate::options::BoundsTreatment;
use crate::result::Status;
use crate::{Differentiable, Model, Options, Solver};
use std::time::Instant;

/// How each tick solves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MpcMode {
    /// [`Solver::solve`] with at most this many iterations (converged earlier if it can)
    Iterations(usize),
    /// one real-time iteration ([`Solver::solve_rti`])
    RealTime(RtiStep),
}

/// The closed loop's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcSettings {
    /// control steps simulated (ticks; with [`MpcHorizon::Shrinking`] the controller's `T`)
    pub steps: usize,
    /// how each tick solves
    pub mode: MpcMode,
    /// a wall-clock budget per tick in seconds (with [`MpcMode::Iterations`]; `None`: none)
    pub time_budget: Option<f64>,
    /// how the shift fills the horizon's last stage
    pub tail: ShiftTail,
    /// `true`: each tick starts from the last tick's solution, shifted (warm start); `false`:
    /// from the initial controls (a cold start, for comparison)
    pub warm_start: bool,
    /// how the warm start meets the measured state ([`WarmStart`]; with
    /// [`MpcHorizon::Shrinking`] the gap rule or, for any other, an open-loop rollout)
    pub warm: WarmStart,
    /// receding or shrinking horizon
    pub horizon: MpcHorizon,
    /// the finite-difference check of the gradient at convergence
    /// ([`Stopping::check_gradient`](crate::Stopping::check_gradient)) in every tick, not
    /// only in the initial solve
    pub check_gradient_every_tick: bool,
    /// iterations of the solve before the first tick, from the initial controls at the plant's
    /// initial state (the controller's `x_0`), untimed (acados and Crocoddyl users run such a
    /// solve before the loop starts)
    pub initial_iterations: usize,
}

impl MpcSettings {
    /// 100 steps, warm start by the gap rule ([`WarmStart::Gap`]), the tail by the last gain,
    /// no time budget, 1000 initial iterations, the gradient check in the initial solve only.
    pub fn new(mode: MpcMode) -> Self {
        Self {
            steps: 100,
            mode,
            time_budget: None,
            tail: ShiftTail::LastGain,
            warm_start: true,
            warm: WarmStart::Gap,
            horizon: MpcHorizon::Receding,
            check_gradient_every_tick: false,
            initial_iterations: 1000,
        }
    }
}

/// One control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MpcTick {
    /// the solve's status
    pub status: Status,
    /// its iterations (0: already optimal at the warm start)
    pub iterations: usize,
    /// its wall-clock time (shift, new state and solve) in seconds
    pub solve_time: f64,
    /// its cost `J` over the horizon
    pub cost: f64,
    /// its gradient norm at the returned iterate (NaN after a real-time iteration)
    pub gradient_norm: f64,
}

/// Median, 99th percentile and maximum of the per-tick solve times, in seconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveTimes {
    /// median
    pub median: f64,
    /// 99th percentile (nearest rank)
    pub p99: f64,
    /// maximum
    pub max: f64,
}

/// A simulated closed loop.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcRun {
    /// the plant's states `x_0..x_K`, `(K+1)*nx`
    pub states: Vec<f64>,
    /// the applied controls, `K*nu`
    pub controls: Vec<f64>,
    /// the closed loop's cost on the plant, `sum_k ℓ_k(x_k, u_k) + C(x_K)`
    pub cost: f64,
    /// the solve before the first tick
    pub initial: MpcTick,
    /// one record per control step
    pub ticks: Vec<MpcTick>,
}

impl MpcRun {
    /// `||x_K - target||_2`.
    pub fn final_error(&self, target: &[f64]) -> f64 {
        super::final_error(&self.states, target)
    }
    /// `||x_K - target||_2 < tolerance` (the success criterion of the paper's feedback
    /// experiments, with tolerance 0.1).
    pub fn succeeded(&self, target: &[f64], tolerance: f64) -> bool {
        self.final_error(target) < tolerance
    }
    /// The distribution of the ticks' solve times.
    pub fn solve_times(&self) -> SolveTimes {
        let mut t: Vec<f64> = self.ticks.iter().map(|k| k.solve_time).collect();
        t.sort_by(f64::total_cmp);
        let rank = |q: f64| {
            if t.is_empty() {
                return f64::NAN;
            }
            // nearest rank: the smallest value with at least q of the samples at or below it
            let i = ((q * t.len() as f64).ceil() as usize).clamp(1, t.len()) - 1;
            t[i]
        };
        SolveTimes {
            median: rank(0.5),
            p99: rank(0.99),
            max: t.last().copied().unwrap_or(f64::NAN),
        }
    }
}

fn tick_of<M: Differentiable>(s: &Solver<'_, M>, status: Status, time: f64) -> MpcTick {
    MpcTick {
        status,
        iterations: s.iterations(),
        solve_time: time,
        cost: s.cost(),
        gradient_norm: s.gradient_norm(),
    }
}

/// The horizon of each tick's solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MpcHorizon {
    /// the controller's `N` stages from every tick on, `[k, k + N)`: the plan always ends `N`
    /// stages ahead ([`Solver::shift`]; one solver, no allocation per tick). The controller
    /// sees stages `0..N` at every tick: a time-varying model reads its time from
    /// [`StageData`](crate::model::StageData)
    #[default]
    Receding,
    /// the stages `[k, T)` left of the task at tick `k` (the controller's `T`; the steps are
    /// `T`): the plan ends where the task does, as the paper's feedback policies do. The
    /// window keeps the stages' time ([`Problem::window`]); each tick builds a solver for its
    /// window (it allocates)
    Shrinking,
}

/// Runs the closed loop (see the [module](self)): `controller` is the horizon-`N` problem the
/// solver optimizes at every tick (its `x_0` is the plant's initial state), `options` and
/// `initial_controls` (`N*nu`) as for [`Solver::new`], `plant` the simulated system (the
/// plant's stage `k` is the control step `k`), `noise(k, w)` fills `w_k` (nx entries, zeroed
/// before) and `on_tick(k, tick)` sees every tick as it ends (a progress bar).
///
/// With [`BoundsTreatment::InteriorPoint`] in `options`, or the default
/// [`BoundsTreatment::Automatic`] and general constraints (for every method: the augmented
/// Lagrangian has no ticks), the ticks run the interior-point method
/// ([`crate::constrained::ipm::IpmSolver`]).
///
/// A solve's numerical trouble is its tick's status (the best iterate's first control is
/// applied; a tick whose start the model cannot evaluate applies the last plan's next control,
/// with [`Status::Diverged`]); a plant state that leaves the finite numbers is [`ModelError::NonFinite`]
/// naming the step.
pub fn simulate_mpc<M: Differentiable, P: Model>(
    controller: &Problem<M>,
    options: Options,
    initial_controls: &[f64],
    plant: &P,
    settings: &MpcSettings,
    noise: impl FnMut(usize, &mut [f64]),
    on_tick: impl FnMut(usize, &MpcTick),
) -> Result<MpcRun, SolverError> {
    let (nx, nu) = (controller.nx(), controller.nu());
    if plant.nx() != nx || plant.nu() != nu {
        return Err(ModelError::Shape {
            what: "plant",
            expected: format!("nx = {nx}, nu = {nu} (the controller's)"),
            got: format!("nx = {}, nu = {}", plant.nx(), plant.nu()),
        }
        .into());
    }
    if let MpcMode::Iterations(0) = settings.mode {
        return Err(SolverError::InvalidOption {
            field: "mpc iterations",
            reason: "at least 1 iteration per tick".into(),
        });
    }
    // the augmented Lagrangian has no ticks: general constraints are the interior point's
    let general = controller.constraints().is_some();
    if options.constraints.bounds.resolve(general, false) == BoundsTreatment::InteriorPoint {
        return super::interior::simulate_ipm(
            controller,
            options,
            initial_controls,
            (plant, settings),
            noise,
            on_tick,
        );
    }
    let (max_iter, budget) = match settings.mode {
        MpcMode::Iterations(i) => (Some(i), settings.time_budget),
        MpcMode::RealTime(_) => (None, None),
    };
    let mut solver = Solver::new(controller, options, initial_controls)?;
    solver.set_budget(Some(settings.initial_iterations), None)?;
    let t0 = Instant::now();
    let status = solver.solve(&mut NoObserver)?;
    let initial = tick_of(&solver, status, t0.elapsed().as_secs_f64());
    let mut tick_options = options;
    tick_options.stopping.max_iterations = max_iter.unwrap_or(usize::MAX);
    tick_options.stopping.time_limit = budget;
    if !settings.check_gradient_every_tick {
        tick_options.stopping.check_gradient = false;
    }
    let (states, controls, cost, ticks) = match settings.horizon {
        MpcHorizon::Receding => receding(
            controller,
            solver,
            (tick_options, initial_controls),
            (plant, settings),
            noise,
            on_tick,
        )?,
        MpcHorizon::Shrinking => shrinking(
            controller,
            solver,
            (tick_options, initial_controls),
            (plant, settings),
            noise,
            on_tick,
        )?,
    };
    Ok(MpcRun {
        states,
        controls,
        cost,
        initial,
        ticks,
    })
}

/// A solver that served the initial solve, given each tick's budget and gradient check
/// (`tick`'s iteration and time limits and `check_gradient`).
fn for_ticks<M: Differentiable>(s: &mut Solver<'_, M>, tick: &Options) -> Result<(), SolverError> {
    s.set_budget(Some(tick.stopping.max_iterations), tick.stopping.time_limit)?;
    s.set_gradient_check(tick.stopping.check_gradient);
    Ok(())
}

/// The tick of a start the model cannot evaluate: no solve, the last plan's next control.
pub(super) fn diverged_tick(start: Instant) -> MpcTick {
    MpcTick {
        status: Status::Diverged,
        iterations: 0,
        solve_time: start.elapsed().as_secs_f64(),
        cost: f64::NAN,
        gradient_norm: f64::NAN,
    }
}

/// The receding horizon: one solver, shifted (or cold-started) and moved to the measured
/// state every tick.
fn receding<M: Differentiable, P: Model>(
    controller: &Problem<M>,
    mut solver: Solver<'_, M>,
    (tick_options, initial_controls): (Options, &[f64]),
    (plant, settings): (&P, &MpcSettings),
    noise: impl FnMut(usize, &mut [f64]),
    on_tick: impl FnMut(usize, &MpcTick),
) -> Result<Driven, SolverError> {
    let nu = controller.nu();
    for_ticks(&mut solver, &tick_options)?;
    solver.set_warm_start(settings.warm)?;
    drive(
        plant,
        controller.x0(),
        nu,
        settings.steps,
        noise,
        on_tick,
        |k, x, u| {
            let start = Instant::now();
            if k > 0 {
                let moved = if settings.warm_start {
                    solver.shift(settings.tail)
                } else {
                    solver.set_controls(initial_controls)
                }
                .and_then(|()| solver.set_initial_state(x));
                match moved {
                    Ok(()) => {}
                    // the model left the finite numbers at the new start: the plan's next
                    // control, and the tick says so
                    Err(SolverError::Model(ModelError::NonFinite { .. })) => {
                        u.copy_from_slice(&solver.controls()[..nu]);
                        return Ok(diverged_tick(start));
                    }
                    Err(e) => return Err(e),
                }
            }
            let status = solve_tick(&mut solver, settings.mode)?;
            u.copy_from_slice(&solver.controls()[..nu]);
            Ok(tick_of(&solver, status, start.elapsed().as_secs_f64()))
        },
    )
}

/// The shrinking horizon: tick 0 on the initial solve's solver, then one solver per tick
/// on the window `[k, T)` from the measured state, warm-started from the last plan.
fn shrinking<M: Differentiable, P: Model>(
    controller: &Problem<M>,
    solver: Solver<'_, M>,
    (tick_options, initial_controls): (Options, &[f64]),
    (plant, settings): (&P, &MpcSettings),
    noise: impl FnMut(usize, &mut [f64]),
    on_tick: impl FnMut(usize, &MpcTick),
) -> Result<Driven, SolverError> {
    let (nx, nu, task) = (controller.nx(), controller.nu(), controller.horizon());
    // the last solve's states and controls, its stage 0 being the last tick's
    let mut xs = solver.states().to_vec();
    let mut us = solver.controls().to_vec();
    let mut first = Some(solver);
    let x0 = controller.x0();
    drive(plant, x0, nu, task, noise, on_tick, |k, x, u| {
        let start = Instant::now();
        if let Some(mut s) = first.take() {
            // tick 0: the initial solve's solver, at the task's own x_0
            for_ticks(&mut s, &tick_options)?;
            let status = solve_tick(&mut s, settings.mode)?;
            u.copy_from_slice(&s.controls()[..nu]);
            xs = s.states().to_vec();
            us = s.controls().to_vec();
            return Ok(tick_of(&s, status, start.elapsed().as_secs_f64()));
        }
        let window = controller.window(k, x)?;
        let warm = if settings.warm_start {
            &us[nu..]
        } else {
            &initial_controls[k * nu..]
        };
        let mut s = match Solver::new(&window, tick_options, warm) {
            Ok(s) => s,
            // a start whose rollout leaves the finite numbers (a cold start on an unstable
            // system): the last plan's next control, and the tick says so
            Err(SolverError::Model(ModelError::NonFinite { .. })) => {
                u.copy_from_slice(&us[nu..2 * nu]);
                xs.drain(..nx);
                us.drain(..nu);
                return Ok(diverged_tick(start));
            }
            Err(e) => return Err(e),
        };
        if settings.warm_start && settings.warm == WarmStart::Gap {
            s.set_trajectory(&xs[nx..], &us[nu..])?;
        }
        let status = solve_tick(&mut s, settings.mode)?;
        u.copy_from_slice(&s.controls()[..nu]);
        xs = s.states().to_vec();
        us = s.controls().to_vec();
        Ok(tick_of(&s, status, start.elapsed().as_secs_f64()))
    })
}

fn solve_tick<M: Differentiable>(
    s: &mut Solver<'_, M>,
    mode: MpcMode,
) -> Result<Status, SolverError> {
    match mode {
        MpcMode::Iterations(_) => s.solve(&mut NoObserver),
        MpcMode::RealTime(step) => s.solve_rti(step, &mut NoObserver),
    }
}

pub(super) type Driven = (Vec<f64>, Vec<f64>, f64, Vec<MpcTick>);

/// The plant's side of the loop: `steps` ticks from `x0`, `tick(k, x_k, u_k)` choosing the
/// control, then `x_{k+1} = f_plant,k(x_k, u_k) + w_k`.
pub(super) fn drive<P: Model>(
    plant: &P,
    x0: &[f64],
    nu: usize,
    steps: usize,
    mut noise: impl FnMut(usize, &mut [f64]),
    mut on_tick: impl FnMut(usize, &MpcTick),
    mut tick: impl FnMut(usize, &[f64], &mut [f64]) -> Result<MpcTick, SolverError>,
) -> Result<Driven, SolverError> {
    let nx = x0.len();
    let mut states = vec![0.0; (steps + 1) * nx];
    let mut controls = vec![0.0; steps * nu];
    let mut ticks = Vec::with_capacity(steps);
    let mut w = vec![0.0; nx];
    let mut ws = plant.workspace();
    states[..nx].copy_from_slice(x0);
    let mut cost = 0.0;
    for k in 0..steps {
        let (head, tail) = states.split_at_mut((k + 1) * nx);
        let x = &head[k * nx..];
        let u = &mut controls[k * nu..(k + 1) * nu];
        let t = tick(k, x, u)?;
        on_tick(k, &t);
        ticks.push(t);
        cost += super::plant_step(plant, k, x, u, &mut tail[..nx], &mut w, &mut noise, &mut ws)?;
    }
    cost += plant.terminal_cost(&states[steps * nx..], &mut ws);
    Ok((states, controls, cost, ticks))
}
