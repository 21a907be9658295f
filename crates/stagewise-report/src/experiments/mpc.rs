//! Closed-loop model predictive control on the built-in problems: the runner of `stagewise
//! mpc` and of the report's MPC items (`tab:mpc`, `fig:mpc`). The controller is the problem
//! with horizon `N` (its parameter `T`), re-solved every control step from the measured state
//! ([`stagewise::closed_loop::simulate_mpc`]); the plant is the same problem, or a copy with
//! other parameters (a model mismatch), plus seeded Gaussian state noise as in the paper's
//! feedback experiments.

use crate::ReportError;
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use stagewise::closed_loop::{simulate_mpc, MpcHorizon, MpcMode, MpcRun, MpcSettings, MpcTick};
use stagewise::engine::reuse::WarmStart;
use stagewise::{BoundsTreatment, Differentiable, Method, Problem};
use stagewise_problems::{with_problem, Builtin};

/// One closed loop on a built-in problem.
#[derive(Debug, Clone)]
pub struct MpcCase {
    /// the problem's name
    pub problem: String,
    /// parameter overrides of controller and plant
    pub overrides: Vec<(String, String)>,
    /// overrides of the plant alone (a model mismatch, e.g. `m = 1.1`)
    pub plant_overrides: Vec<(String, String)>,
    /// the controller's horizon `N` (default: the problem's `T`)
    pub horizon: Option<usize>,
    /// control steps simulated (default: the problem's `T`, the paper's task length)
    pub steps: Option<usize>,
    /// the method of every solve
    pub method: Method,
    /// iterations per tick or real-time iterations
    pub mode: MpcMode,
    /// wall-clock budget per tick in seconds
    pub budget: Option<f64>,
    /// standard deviation of the state noise added after every step
    pub sigma: f64,
    /// the noise's seed
    pub seed: u64,
    /// warm start (shift) or cold start (the initial controls) every tick
    pub warm_start: bool,
    /// how the warm start meets the measured state
    pub warm: WarmStart,
    /// receding (`N` stages ahead) or shrinking (to the task's end) horizon
    pub horizon_rule: MpcHorizon,
    /// the controls the solve before the first tick starts from (default: start 1)
    pub initial_controls: Option<Vec<f64>>,
    /// where the constraints go: the stage QP (control limits only) or the interior-point
    /// method (every constraint)
    pub constraints: BoundsTreatment,
}

impl MpcCase {
    /// `problem` with its defaults: horizon and steps `T`, DDP, at most 10 iterations per tick,
    /// no noise, warm start.
    pub fn new(problem: &str) -> Self {
        Self {
            problem: problem.into(),
            overrides: Vec::new(),
            plant_overrides: Vec::new(),
            horizon: None,
            steps: None,
            method: Method::Ddp,
            mode: MpcMode::Iterations(10),
            budget: None,
            sigma: 0.0,
            seed: 1,
            warm_start: true,
            warm: WarmStart::Gap,
            horizon_rule: MpcHorizon::Receding,
            initial_controls: None,
            constraints: BoundsTreatment::StageQp,
        }
    }
}

/// A closed loop's result with the success criterion of the paper's feedback experiments.
#[derive(Debug, Clone)]
pub struct MpcOutcome {
    /// the run
    pub run: MpcRun,
    /// the horizon `N` and the steps simulated
    pub horizon: usize,
    /// control steps simulated
    pub steps: usize,
    /// states and controls per stage
    pub nx: usize,
    /// controls per stage
    pub nu: usize,
    /// the swing-up target (pendulum upright, cart-pole upright at the origin), if the problem
    /// has one
    pub target: Option<Vec<f64>>,
    /// `||x_K - target||_2`
    pub final_error: Option<f64>,
    /// `||x_K - target||_2 < 0.1`, the paper's criterion
    pub success: Option<bool>,
}

/// The target state of the swing-up problems (the success criterion `||x_T - target|| <
/// 0.1` of the paper's feedback experiments); `None` for the others.
pub fn swing_up_target(problem: &str) -> Option<Vec<f64>> {
    match problem {
        "pendulum" => Some(vec![std::f64::consts::PI, 0.0]),
        "cartpole" => Some(vec![0.0; 4]),
        _ => None,
    }
}

fn with(base: &[(String, String)], more: &[(&str, String)]) -> Vec<(String, String)> {
    let mut v = base.to_vec();
    for (k, val) in more {
        v.retain(|(key, _)| key != k);
        v.push((k.to_string(), val.clone()));
    }
    v
}

/// Runs `case`; `on_tick` sees every tick (a progress bar).
pub fn run_case(
    case: &MpcCase,
    on_tick: impl FnMut(usize, &MpcTick),
) -> Result<MpcOutcome, ReportError> {
    let base = Builtin::build(&case.problem, &case.overrides)?;
    let horizon = case.horizon.unwrap_or(base.horizon());
    // a shrinking horizon runs the task: as many steps as the controller has stages
    let steps = match case.horizon_rule {
        MpcHorizon::Shrinking => horizon,
        MpcHorizon::Receding => case.steps.unwrap_or(base.horizon()),
    };
    let controller = Builtin::build(
        &case.problem,
        &with(&case.overrides, &[("T", horizon.to_string())]),
    )?;
    // the plant's stage k is the control step k: its horizon covers the run
    let mut plant_set = with(&case.overrides, &[("T", steps.max(1).to_string())]);
    for (k, v) in &case.plant_overrides {
        plant_set = with(&plant_set, &[(k.as_str(), v.clone())]);
    }
    let plant = Builtin::build(&case.problem, &plant_set)?;
    let u0 = match &case.initial_controls {
        Some(u) => u.clone(),
        None => controller.start(1)?,
    };
    let mut settings = MpcSettings::new(case.mode);
    settings.steps = steps;
    settings.time_budget = case.budget;
    settings.warm_start = case.warm_start;
    settings.warm = case.warm;
    settings.horizon = case.horizon_rule;
    let run = with_problem!(controller, p => typed(p, &plant, case, &u0, &settings, on_tick))?;
    let target = swing_up_target(&case.problem);
    let final_error = target.as_ref().map(|t| run.final_error(t));
    Ok(MpcOutcome {
        run,
        horizon,
        steps,
        nx: base.nx(),
        nu: base.nu(),
        success: final_error.map(|e| e < 0.1),
        target,
        final_error,
    })
}

fn typed<M: Differentiable + 'static>(
    p: &Problem<M>,
    plant: &Builtin,
    case: &MpcCase,
    u0: &[f64],
    settings: &MpcSettings,
    on_tick: impl FnMut(usize, &MpcTick),
) -> Result<MpcRun, ReportError> {
    let plant = plant
        .problem::<M>()
        .expect("the plant is the same problem, so the same model type");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(case.seed);
    let normal = Normal::new(0.0, case.sigma.max(0.0)).map_err(|e| {
        ReportError::Model(
            "mpc noise".into(),
            stagewise::ModelError::InvalidParameter {
                name: "noise".into(),
                reason: e.to_string(),
            },
        )
    })?;
    let sigma = case.sigma;
    let mut options = case.method.options();
    options.constraints.bounds = case.constraints;
    simulate_mpc(
        p,
        options,
        u0,
        plant.model(),
        settings,
        |_, w| {
            if sigma > 0.0 {
                for wi in w.iter_mut() {
                    *wi = normal.sample(&mut rng);
                }
            }
        },
        on_tick,
    )
    .map_err(|e| ReportError::Solver("mpc".into(), e))
}

/// Success rates of shrinking-horizon MPC with one real-time iteration per tick, `runs`
/// seeded closed loops per noise level (the seeds of `fig:feedback_comp`'s runs), in
/// parallel: the MPC curve of `fig:feedback_comp`.
pub(crate) fn success_rates(
    name: &str,
    optimum: &[f64],
    sigmas: &[f64],
    runs: usize,
    seed: impl Fn(usize, usize) -> u64 + Sync,
) -> Result<Vec<f64>, ReportError> {
    use rayon::prelude::*;
    let mut rates = Vec::new();
    for (l, &sigma) in sigmas.iter().enumerate() {
        let ok: Result<Vec<bool>, ReportError> = (0..runs)
            .into_par_iter()
            .map(|i| {
                let case = MpcCase {
                    mode: MpcMode::RealTime(stagewise::engine::reuse::RtiStep::LineSearch),
                    horizon_rule: MpcHorizon::Shrinking,
                    sigma,
                    seed: seed(l, i),
                    // the solve before the first tick is the same in every run: from the
                    // optimum it only confirms it
                    initial_controls: Some(optimum.to_vec()),
                    ..MpcCase::new(name)
                };
                match run_case(&case, |_, _| {}) {
                    Ok(o) => Ok(o.success == Some(true)),
                    // a plant that left the finite numbers has failed
                    Err(ReportError::Solver(_, stagewise::SolverError::Model(_))) => Ok(false),
                    Err(e) => Err(e),
                }
            })
            .collect();
        let ok = ok?;
        rates.push(ok.iter().filter(|s| **s).count() as f64 / runs as f64);
    }
    Ok(rates)
}

/// `tab:mpc` and `fig:mpc_times`: the closed loop's time per tick, receding horizon, 100
/// steps at sigma = 0.01, for the pendulum and the cart-pole at N = 30 and 50: at most 10
/// iterations per tick from the warm start, one real-time iteration, and cold starts.
pub(crate) fn run(ctx: &super::Context<'_>) -> Result<Vec<crate::Item>, ReportError> {
    use crate::item::num;
    use crate::plot::{Figure, Panel, Series};
    use crate::{Item, Table};
    ctx.progress.step("tab:mpc (closed loops, timed serially)");
    let steps = 100;
    // the quick report runs the shorter horizon only
    let horizons: &[usize] = if ctx.quick { &[30] } else { &[30, 50] };
    let shown = *horizons.last().expect("a horizon");
    let mut t = Table::new(
        "",
        &[
            "problem",
            "N",
            "tick solve",
            "success",
            "iterations per tick",
        ],
    );
    // wall-clock times are not reproducible: their own table (not compared across runs)
    let mut times_table = Table::new(
        "times",
        &[
            "problem",
            "N",
            "tick solve",
            "median [ms]",
            "p99 [ms]",
            "max [ms]",
        ],
    );
    let mut panels = Vec::new();
    let mut rti_speedup = Vec::new();
    for (name, title) in [("pendulum", "Pendulum"), ("cartpole", "Cart-pole")] {
        let mut panel = Panel::new(
            format!("{title}, N = {shown}, sigma = 0.01"),
            "tick",
            "solve time [ms]",
            true,
        );
        for &n in horizons {
            let mut medians = Vec::new();
            for (label, mode, warm) in [
                ("warm, <= 10 iterations", MpcMode::Iterations(10), true),
                (
                    "warm, one RTI",
                    MpcMode::RealTime(stagewise::engine::reuse::RtiStep::LineSearch),
                    true,
                ),
                ("cold, <= 10 iterations", MpcMode::Iterations(10), false),
            ] {
                let case = MpcCase {
                    horizon: Some(n),
                    steps: Some(steps),
                    mode,
                    warm_start: warm,
                    sigma: 0.01,
                    seed: 1,
                    ..MpcCase::new(name)
                };
                let o = run_case(&case, |_, _| {})?;
                let times = o.run.solve_times();
                let iters: usize = o.run.ticks.iter().map(|k| k.iterations).sum();
                t.row(vec![
                    name.into(),
                    n.to_string(),
                    label.into(),
                    match o.success {
                        Some(true) => "yes".into(),
                        _ => format!("no ({})", num(o.final_error.unwrap_or(f64::NAN))),
                    },
                    num(iters as f64 / steps as f64),
                ]);
                times_table.row(vec![
                    name.into(),
                    n.to_string(),
                    label.into(),
                    num(times.median * 1e3),
                    num(times.p99 * 1e3),
                    num(times.max * 1e3),
                ]);
                medians.push(times.median);
                if n == shown {
                    let pts = o
                        .run
                        .ticks
                        .iter()
                        .enumerate()
                        .map(|(k, tk)| (k as f64, tk.solve_time * 1e3))
                        .collect();
                    panel = panel.with(Series::line(label, pts));
                }
            }
            rti_speedup.push(format!(
                "{name} N = {n}: {}x",
                num((medians[0] / medians[1] * 10.0).round() / 10.0)
            ));
        }
        panels.push(panel);
    }
    let tab = Item {
        id: "tab:mpc",
        title: "Model predictive control in closed loop: iterations and solve time per tick".into(),
        settings: vec![
            format!("receding horizon of N stages, {steps} control steps, plant = the problem itself plus w_t ~ N(0, 0.01^2 I) after every step (seed 1), DDP"),
            "warm start: the last solution shifted (tail by the last gain) with the measured state as the initial gap (multiple shooting, WarmStart::Gap); cold: the zero controls rolled out from the measured state".into(),
            "a solve before the first tick (untimed, to convergence); per tick at most 10 iterations or one real-time iteration (one sweep, one line search), no finite-difference gradient check; times on this machine, serially".into(),
        ],
        tables: vec![t, times_table],
        figures: vec![],
        paper: "beyond the paper (its feedback experiments apply the gains of one solve; issue 16 asks for the MPC the paper's methods are used for).".into(),
        agreement: format!(
            "the success column applies the paper's criterion ||x_K - x_f|| < 0.1 at the last step; a real-time iteration is faster than a warm solve by (median) {}.",
            rti_speedup.join(", ")
        ),
    };
    let fig = Item {
        id: "fig:mpc_times",
        title: format!("Solve time of every tick, N = {shown}, sigma = 0.01"),
        settings: vec!["as tab:mpc".into()],
        tables: vec![],
        figures: vec![Figure {
            suffix: String::new(),
            panels,
            cols: 2,
        }],
        paper: "beyond the paper.".into(),
        agreement: "a warm start needs a few iterations in the swing-up and about one once the system is upright; a cold start pays the whole solve every tick.".into(),
    };
    Ok(vec![tab, fig])
}
