//! `stagewise mpc`: a closed loop of model predictive control on a built-in problem, per tick
//! and summarized, as a table or one JSON object. The loop itself is
//! `stagewise_report::run_case` (shared with the report's MPC items).

use crate::cli::MpcArgs;
use crate::error::CliError;
use serde::Serialize;
use stagewise::closed_loop::{MpcHorizon, MpcMode, MpcTick};
use stagewise::engine::reuse::RtiStep;
use stagewise::{BoundsTreatment, Method};
use stagewise_problems::params::parse_overrides;
use stagewise_problems::Builtin;
use stagewise_report::{run_case, MpcCase, MpcOutcome};
use std::io::Write;

#[derive(Serialize)]
struct Tick {
    tick: usize,
    status: &'static str,
    iterations: usize,
    cost: f64,
    solve_time: f64,
    gradient_norm: f64,
}

impl Tick {
    fn new(k: usize, t: &MpcTick) -> Self {
        Self {
            tick: k,
            status: t.status.name(),
            iterations: t.iterations,
            cost: t.cost,
            solve_time: t.solve_time,
            gradient_norm: t.gradient_norm,
        }
    }
}

#[derive(Serialize)]
struct Times {
    median: f64,
    p99: f64,
    max: f64,
}

#[derive(Serialize)]
struct Report<'a> {
    problem: &'a str,
    method: &'static str,
    horizon: usize,
    horizon_rule: &'static str,
    steps: usize,
    mode: &'static str,
    max_iterations: Option<usize>,
    budget_seconds: Option<f64>,
    sigma: f64,
    seed: u64,
    warm_start: bool,
    warm: &'a str,
    /// where the constraints went: box (the stage QP) or ipm
    constraints: &'static str,
    success: Option<bool>,
    final_error: Option<f64>,
    closed_loop_cost: f64,
    solve_time: Times,
    total_iterations: usize,
    initial: Tick,
    ticks: Vec<Tick>,
    states: &'a [f64],
    controls: &'a [f64],
}

/// A progress line on stderr for runs longer than a second, when stderr is a terminal.
struct ProgressLine {
    start: std::time::Instant,
    last: Option<std::time::Instant>,
    terminal: bool,
    steps: usize,
}

impl ProgressLine {
    fn tick(&mut self, k: usize) {
        let now = std::time::Instant::now();
        let due = self.last.is_none_or(|t| (now - t).as_secs_f64() >= 0.2);
        if self.terminal && due && (now - self.start).as_secs_f64() >= 1.0 {
            self.last = Some(now);
            let width = 30;
            let done = (k + 1) * width / self.steps.max(1);
            // a failed write to stderr only loses the progress line
            let _ = write!(
                std::io::stderr(),
                "\r  [{}{}] tick {}/{}  {:.1} s ",
                "#".repeat(done),
                " ".repeat(width - done),
                k + 1,
                self.steps,
                (now - self.start).as_secs_f64()
            );
        }
    }
}

impl Drop for ProgressLine {
    fn drop(&mut self) {
        if self.last.is_some() {
            let _ = write!(std::io::stderr(), "\r{:79}\r", "");
        }
    }
}

/// The ticks `case` will run (for the progress bar).
fn steps_of(case: &MpcCase) -> Result<usize, CliError> {
    let t = stagewise_problems::Builtin::build(&case.problem, &case.overrides)?.horizon();
    Ok(match case.horizon_rule {
        MpcHorizon::Shrinking => case.horizon.unwrap_or(t),
        MpcHorizon::Receding => case.steps.unwrap_or(t),
    })
}

/// The closed loop the arguments ask for (every argument checked, the errors naming the flag).
fn case(a: &MpcArgs) -> Result<MpcCase, CliError> {
    let usage = |e: stagewise::ParseNameError| CliError::Usage(e.to_string());
    let method: Method = a.method.parse().map_err(usage)?;
    let mode = match (a.rti, a.rti_step) {
        (true, None) => MpcMode::RealTime(RtiStep::LineSearch),
        (true, Some(s)) => MpcMode::RealTime(RtiStep::Fixed(s)),
        (false, Some(_)) => return Err(CliError::Usage("--rti-step needs --rti".into())),
        (false, None) => MpcMode::Iterations(a.max_iter),
    };
    if !(a.noise >= 0.0 && a.noise.is_finite()) {
        return Err(CliError::Usage(format!(
            "--noise must be finite and >= 0, got {}",
            a.noise
        )));
    }
    let budget = match a.budget_ms {
        Some(ms) if !(ms > 0.0 && ms.is_finite()) => {
            return Err(CliError::Usage(format!(
                "--budget-ms must be positive, got {ms}"
            )))
        }
        Some(_) if a.rti => {
            return Err(CliError::Usage(
                "--budget-ms limits iterated solves; --rti runs one iteration per tick".into(),
            ))
        }
        b => b.map(|ms| ms * 1e-3),
    };
    if a.shrinking && a.steps.is_some() {
        return Err(CliError::Usage(
            "--shrinking runs the task's T steps (set the horizon with --horizon); drop --steps"
                .into(),
        ));
    }
    for (what, v) in [("--horizon", a.horizon), ("--steps", a.steps)] {
        if v == Some(0) {
            return Err(CliError::Usage(format!("{what} must be at least 1")));
        }
    }
    let case = MpcCase {
        problem: a.problem.clone(),
        overrides: parse_overrides(&a.set)?,
        plant_overrides: parse_overrides(&a.plant_set)?,
        horizon: a.horizon,
        steps: a.steps,
        method,
        mode,
        budget,
        sigma: a.noise,
        seed: a.seed,
        warm_start: !a.cold,
        initial_controls: None,
        horizon_rule: if a.shrinking {
            MpcHorizon::Shrinking
        } else {
            MpcHorizon::Receding
        },
        warm: a.warm.parse().map_err(usage)?,
        constraints: treatment(a)?,
    };
    Ok(case)
}

/// `--constraints`: box or ipm; by default (auto) ipm where the problem has general
/// constraints (the engine's ticks take control limits only).
fn treatment(a: &MpcArgs) -> Result<BoundsTreatment, CliError> {
    let usage = |e: stagewise::ParseNameError| CliError::Usage(e.to_string());
    let b = Builtin::build(&a.problem, &parse_overrides(&a.set)?)
        .map_err(|e| CliError::Usage(e.to_string()))?;
    let general = stagewise_problems::with_problem!(b, p => p.constraints().is_some());
    let auto = BoundsTreatment::Automatic;
    match a.constraints.as_deref() {
        None => Ok(auto.resolve(general, false)),
        Some(c) => match c.parse().map_err(usage)? {
            BoundsTreatment::AugmentedLagrangian => Err(CliError::Usage(
                "--constraints al is not available in mpc: use box (control limits in the \
                 stage QP) or ipm (every constraint, interior point)"
                    .into(),
            )),
            BoundsTreatment::StageQp if general => Err(CliError::Usage(format!(
                "--constraints box takes control limits only, and {} has general \
                 constraints: use --constraints ipm",
                a.problem
            ))),
            t => Ok(t.resolve(general, false)),
        },
    }
}

pub fn run(out: &mut dyn Write, a: &MpcArgs) -> Result<(), CliError> {
    let case = case(a)?;
    let mut progress = ProgressLine {
        start: std::time::Instant::now(),
        last: None,
        terminal: {
            use std::io::IsTerminal;
            std::io::stderr().is_terminal()
        },
        steps: 0,
    };
    progress.steps = steps_of(&case)?;
    let o = run_case(&case, |k, _| progress.tick(k)).map_err(|e| CliError::Usage(e.to_string()))?;
    drop(progress);
    if a.json {
        json(out, a, &case, &o)?;
    } else {
        table(out, a, &case, &o)?;
    }
    if o.success == Some(false) {
        return Err(CliError::CheckFailed(format!(
            "the closed loop missed the target: final error {:.3e} >= 0.1",
            o.final_error.unwrap_or(f64::NAN)
        )));
    }
    Ok(())
}

/// The run as one JSON object.
fn json(out: &mut dyn Write, a: &MpcArgs, case: &MpcCase, o: &MpcOutcome) -> Result<(), CliError> {
    let (method, budget) = (case.method, case.budget);
    let times = o.run.solve_times();
    let total: usize = o.run.ticks.iter().map(|t| t.iterations).sum();
    let r = Report {
        problem: &a.problem,
        method: method.name(),
        horizon: o.horizon,
        horizon_rule: if a.shrinking { "shrinking" } else { "receding" },
        steps: o.steps,
        mode: if a.rti { "rti" } else { "iterations" },
        max_iterations: (!a.rti).then_some(a.max_iter),
        budget_seconds: budget,
        sigma: a.noise,
        seed: a.seed,
        warm_start: !a.cold,
        warm: &a.warm,
        constraints: case.constraints.name(),
        success: o.success,
        final_error: o.final_error,
        closed_loop_cost: o.run.cost,
        solve_time: Times {
            median: times.median,
            p99: times.p99,
            max: times.max,
        },
        total_iterations: total,
        initial: Tick::new(0, &o.run.initial),
        ticks: o
            .run
            .ticks
            .iter()
            .enumerate()
            .map(|(k, t)| Tick::new(k, t))
            .collect(),
        states: &o.run.states,
        controls: &o.run.controls,
    };
    serde_json::to_writer_pretty(&mut *out, &r).map_err(std::io::Error::from)?;
    writeln!(out)?;
    Ok(())
}

/// The run as a summary and one line per tick.
fn table(out: &mut dyn Write, a: &MpcArgs, case: &MpcCase, o: &MpcOutcome) -> Result<(), CliError> {
    let (method, mode) = (case.method, case.mode);
    let times = o.run.solve_times();
    let total: usize = o.run.ticks.iter().map(|t| t.iterations).sum();
    // the answer first
    let verdict = match o.success {
        Some(true) => "success",
        Some(false) => "failure",
        None => "done",
    };
    let mode = match mode {
        MpcMode::Iterations(i) => format!("at most {i} iterations per tick"),
        MpcMode::RealTime(RtiStep::LineSearch) => "one real-time iteration per tick".into(),
        MpcMode::RealTime(RtiStep::Fixed(s)) => {
            format!("one real-time iteration per tick, step {s}")
        }
    };
    writeln!(
        out,
        "{} MPC with {}{}: {verdict} ({} steps, {} horizon {}, {mode}, noise sigma {})",
        a.problem,
        method.name(),
        match case.constraints {
            BoundsTreatment::InteriorPoint => " (interior point)",
            _ => "",
        },
        o.steps,
        if a.shrinking { "shrinking" } else { "receding" },
        o.horizon,
        short(a.noise)
    )?;
    if let (Some(e), Some(t)) = (o.final_error, &o.target) {
        writeln!(
            out,
            "  final error      {e:.3e}  (||x_K - {t:?}||, success below 0.1)"
        )?;
    }
    writeln!(out, "  closed-loop cost {:.10e}", o.run.cost)?;
    writeln!(
        out,
        "  solve time       median {:.3} ms, p99 {:.3} ms, max {:.3} ms",
        times.median * 1e3,
        times.p99 * 1e3,
        times.max * 1e3
    )?;
    writeln!(
        out,
        "  iterations       {total} in {} ticks ({:.2} per tick); the initial solve {} ({})",
        o.steps,
        total as f64 / o.steps.max(1) as f64,
        o.run.initial.iterations,
        o.run.initial.status.name()
    )?;
    writeln!(out)?;
    writeln!(
        out,
        "{:>5}  {:<22} {:>5}  {:>18}  {:>10}",
        "tick", "status", "iter", "cost (horizon)", "time [ms]"
    )?;
    for (k, t) in o.run.ticks.iter().enumerate() {
        writeln!(
            out,
            "{k:>5}  {:<22} {:>5}  {:>18.10e}  {:>10.3}",
            t.status.name(),
            t.iterations,
            t.cost,
            t.solve_time * 1e3
        )?;
    }
    Ok(())
}

/// A number as it reads best: plain between 1e-4 and 1e6 (and 0), else in scientific
/// notation (`--noise 1e300` printed 301 digits).
fn short(x: f64) -> String {
    if x == 0.0 || (1e-4..1e6).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}
