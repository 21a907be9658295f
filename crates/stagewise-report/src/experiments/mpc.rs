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
use stagewise::engine::mpc::WarmStart;
use stagewise::{Differentiable, Method, Problem};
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
    let u0 = controller.start(1)?;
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
    simulate_mpc(
        p,
        case.method.options(),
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
