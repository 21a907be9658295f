//! `stagewise solve`: one problem, one method, a table or one JSON object.

use crate::cli::SolveArgs;
use crate::error::CliError;
use serde::Serialize;
use stagewise::constrained::{self, AlOptions, BoundsTreatment, ConstrainedResult, OuterRecord};
use stagewise::derivatives::AdModel;
use stagewise::{
    AlphaStart, Differentiable, IterationRecord, LineSearch, Method, Observer, Problem,
    Regularization, SolveResult, Solver, StepSolver, VerbosePrinter,
};
use stagewise_problems::{params::parse_overrides, Builtin, Visitor};
use std::io::Write;
use std::ops::ControlFlow;

#[derive(Serialize)]
struct Record {
    iteration: usize,
    cost: f64,
    new_cost: f64,
    alpha: f64,
    predicted_reduction: f64,
    predicted_reduction_accepted: f64,
    actual_reduction: f64,
    line_search_trials: usize,
    regularization: f64,
    min_quu_eigenvalue: f64,
    quu_not_pd: usize,
    /// stages of the sweep done in square-root form
    square_root_stages: usize,
    gradient_norm: f64,
    gauss_newton: bool,
    gauss_newton_fallback: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    time_derivatives: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    time_backward: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    time_forward: Option<f64>,
}

impl Record {
    /// The record, with its timings unless `timings` is false.
    fn new(r: &IterationRecord, timings: bool) -> Self {
        Self {
            iteration: r.iteration,
            cost: r.cost,
            new_cost: r.new_cost,
            alpha: r.alpha,
            predicted_reduction: r.predicted_reduction,
            predicted_reduction_accepted: r.predicted_reduction_accepted,
            actual_reduction: r.actual_reduction,
            line_search_trials: r.line_search_trials,
            regularization: r.regularization,
            min_quu_eigenvalue: r.min_quu_eigenvalue,
            quu_not_pd: r.quu_not_pd,
            square_root_stages: r.square_root_stages,
            gradient_norm: r.gradient_norm,
            gauss_newton: r.gauss_newton,
            gauss_newton_fallback: r.gauss_newton_fallback,
            time_derivatives: timings.then_some(r.timings.derivatives),
            time_backward: timings.then_some(r.timings.backward),
            time_forward: timings.then_some(r.timings.forward),
        }
    }
}

#[derive(Serialize)]
struct Output<'a> {
    problem: &'a str,
    method: &'a str,
    status: &'a str,
    converged: bool,
    iterations: usize,
    cost: f64,
    gradient_norm: f64,
    quu_not_pd: usize,
    nx: usize,
    nu: usize,
    horizon: usize,
    trace: Vec<Record>,
    controls: &'a [f64],
    states: &'a [f64],
    /// `k_t`, `T*nu`, of the sweep at the returned iterate
    feedforward: &'a [f64],
    /// `K_t` (nu x nx, column-major), `T*nu*nx`, of the same sweep
    feedback: &'a [f64],
    /// `λ_0..λ_T`, `(T+1)*nx`, at the returned iterate
    costate: &'a [f64],
    /// constrained problems only: the violation, stationarity, multipliers and outer records
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    constrained: Option<Constrained<'a>>,
}

#[derive(Serialize)]
struct Outer {
    outer: usize,
    penalty: f64,
    inner_iterations: usize,
    inner_status: &'static str,
    cost: f64,
    max_violation: f64,
    stationarity: f64,
    active_inequalities: usize,
    clamped_controls: usize,
}

impl From<&OuterRecord> for Outer {
    fn from(o: &OuterRecord) -> Self {
        Self {
            outer: o.outer,
            penalty: o.penalty,
            inner_iterations: o.inner_iterations,
            inner_status: o.inner_status.name(),
            cost: o.cost,
            max_violation: o.max_violation,
            stationarity: o.stationarity,
            active_inequalities: o.active_inequalities,
            clamped_controls: o.clamped_controls,
        }
    }
}

#[derive(Serialize)]
struct Multipliers<'a> {
    /// equalities, stage by stage (terminal last)
    eq: &'a [f64],
    /// inequalities, stage by stage (terminal last)
    ineq: &'a [f64],
    /// `[lo, hi]` per control limit, `2*T*nu`
    bounds: &'a [f64],
}

#[derive(Serialize)]
struct Constrained<'a> {
    treatment: &'static str,
    max_violation: f64,
    stationarity: f64,
    outer_iterations: usize,
    multipliers: Multipliers<'a>,
    outer: Vec<Outer>,
}

/// A progress line on stderr, rewritten in place at most every 0.2 s, for solves that run
/// longer than a second, when stderr is a terminal; erased at the end.
struct Progress {
    start: std::time::Instant,
    last: Option<std::time::Instant>,
    terminal: bool,
}

impl Progress {
    fn new() -> Self {
        use std::io::IsTerminal;
        Self {
            start: std::time::Instant::now(),
            last: None,
            terminal: std::io::stderr().is_terminal(),
        }
    }
}

impl Observer for Progress {
    fn on_iteration(&mut self, r: &IterationRecord) -> ControlFlow<()> {
        let now = std::time::Instant::now();
        let due = self.last.is_none_or(|t| (now - t).as_secs_f64() >= 0.2);
        if self.terminal && due && (now - self.start).as_secs_f64() >= 1.0 {
            self.last = Some(now);
            // a failed write to stderr only loses the progress line
            let _ = write!(
                std::io::stderr(),
                "\r  iteration {:>5}  cost {:.10e}  |grad| {:.2e}  {:.1} s ",
                r.iteration,
                r.cost,
                r.gradient_norm,
                (now - self.start).as_secs_f64()
            );
        }
        ControlFlow::Continue(())
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        if self.last.is_some() {
            let _ = write!(std::io::stderr(), "\r{:79}\r", "");
        }
    }
}

struct Run {
    options: stagewise::Options,
    al: AlOptions,
    controls: Vec<f64>,
}

/// An unconstrained solve and its costate, or a constrained one.
enum Outcome {
    Plain(Box<SolveResult>, Vec<f64>),
    Constrained(Box<ConstrainedResult>),
}

impl Visitor for Run {
    type Output = Result<Outcome, CliError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut printer = Progress::new();
        if p.bounds().is_some() || p.constraints().is_some() {
            let r = constrained::solve(p, self.al, &self.controls, &mut printer)?;
            return Ok(Outcome::Constrained(Box::new(r)));
        }
        let mut solver = Solver::new(p, self.options, &self.controls)?;
        solver.solve(&mut printer)?;
        Ok(Outcome::Plain(
            Box::new(solver.result()),
            solver.costate().to_vec(),
        ))
    }
}

pub fn run(out: &mut dyn Write, a: &SolveArgs) -> Result<(), CliError> {
    let method = Method::from_name(&a.method).ok_or_else(|| {
        CliError::Usage(format!(
            "unknown method `{}`; methods: ilqr, ddp, sn, mixed, sqp, hybrid",
            a.method
        ))
    })?;
    let b = Builtin::build(&a.problem, &parse_overrides(&a.set)?)?;
    let mut options = method.options();
    if let Some(r) = &a.regularization {
        options.regularization = Regularization::from_name(r).ok_or_else(|| {
            CliError::Usage(format!(
                "unknown regularization `{r}`; choose none, shift, eigen-shift or lm"
            ))
        })?;
    }
    if a.paper_line_search {
        options.line_search = LineSearch::paper();
    }
    if a.keep_alpha {
        options.line_search.start = AlphaStart::Last;
    }
    options.threads = a.threads;
    // the table shows the minimum eigenvalue of Q_uu per iteration
    options.quu_eigenvalues = true;
    if let Some(n) = a.max_iter {
        options.stopping.max_iterations = n;
    }
    if let Some(g) = a.grad_tol {
        options.stopping.gradient_tol = g;
    }
    if let Some(t) = a.tol {
        options.stopping.predicted_tol = t;
        options.stopping.cost_change_tol = t;
    }
    options.stopping.time_limit = a.time_limit;
    options.step = match a.step.as_str() {
        "riccati" => StepSolver::Riccati,
        // unregularized unless a regularization is asked for (then the solver rejects it)
        "kkt" if a.regularization.is_none() => {
            options.regularization = Regularization::None;
            StepSolver::Kkt
        }
        "kkt" => StepSolver::Kkt,
        s => {
            return Err(CliError::Usage(format!(
                "unknown step `{s}`; choose riccati or kkt"
            )))
        }
    };
    let controls = match (a.start, a.random_start) {
        (_, Some(seed)) => b.random_start(seed),
        (k, None) => b.start(k.unwrap_or(1))?,
    };
    let mut al = AlOptions::new(options);
    al.bounds = match a.constraints.as_str() {
        "box" => BoundsTreatment::StageQp,
        "al" => BoundsTreatment::AugmentedLagrangian,
        s => {
            return Err(CliError::Usage(format!(
                "unknown constraint treatment `{s}`; choose box or al"
            )))
        }
    };
    if let Some(v) = a.violation_tol {
        al.violation_tol = v;
    }
    if let Some(v) = a.stationarity_tol {
        al.stationarity_tol = v;
    }
    if let Some(n) = a.max_outer {
        al.max_outer_iterations = n;
    }
    let clock = std::time::Instant::now();
    let outcome = b.visit(Run {
        options,
        al,
        controls,
    })?;
    let seconds = clock.elapsed().as_secs_f64();
    let (r, costate, cr) = match outcome {
        Outcome::Plain(r, costate) => (*r, costate, None),
        Outcome::Constrained(c) => {
            let mut r = c.inner.clone();
            r.trace = c.trace.clone();
            (r, Vec::new(), Some(c))
        }
    };
    let converged = cr
        .as_ref()
        .map_or(r.status.converged(), |c| c.status.converged());
    let status_name = cr.as_ref().map_or(r.status.name(), |c| c.status.name());
    if a.json {
        let o = Output {
            problem: b.name(),
            method: method.name(),
            status: status_name,
            converged,
            iterations: cr.as_ref().map_or(r.iterations, |c| {
                c.outer.iter().map(|o| o.inner_iterations).sum()
            }),
            cost: cr.as_ref().map_or(r.cost, |c| c.cost),
            gradient_norm: r.gradient_norm,
            quu_not_pd: r.quu_not_pd,
            nx: b.nx(),
            nu: b.nu(),
            horizon: b.horizon(),
            trace: r
                .trace
                .iter()
                .map(|t| Record::new(t, !a.no_timings))
                .collect(),
            controls: &r.controls,
            states: &r.states,
            feedforward: &r.feedforward,
            feedback: &r.feedback,
            costate: &costate,
            constrained: cr.as_deref().map(|c| Constrained {
                treatment: a.constraints_name(),
                max_violation: c.max_violation,
                stationarity: c.stationarity,
                outer_iterations: c.outer.len(),
                multipliers: Multipliers {
                    eq: &c.multipliers.eq,
                    ineq: &c.multipliers.ineq,
                    bounds: &c.multipliers.bounds,
                },
                outer: c.outer.iter().map(Outer::from).collect(),
            }),
        };
        serde_json::to_writer(&mut *out, &o).map_err(std::io::Error::from)?;
        writeln!(out)?;
        return finished(converged, status_name, r.status.stage());
    }
    // the answer first: status, cost, iterations, gradient, time
    let inner_iterations = cr.as_ref().map_or(r.iterations, |c| {
        c.outer.iter().map(|o| o.inner_iterations).sum()
    });
    writeln!(out, "{} with {}: {status_name}", b.name(), method.name())?;
    writeln!(
        out,
        "  converged       {}",
        if converged { "yes" } else { "no" }
    )?;
    writeln!(
        out,
        "  cost J          {:.10}",
        cr.as_ref().map_or(r.cost, |c| c.cost)
    )?;
    writeln!(out, "  iterations      {inner_iterations}")?;
    writeln!(out, "  gradient norm   {:.3e}", r.gradient_norm)?;
    if r.quu_not_pd > 0 {
        writeln!(
            out,
            "  Q_uu            not positive definite at {} stages (a saddle, if stationary)",
            r.quu_not_pd
        )?;
    }
    writeln!(out, "  time            {seconds:.3} s")?;
    if let Some(c) = &cr {
        constrained_summary(out, a, c)?;
    }
    if a.verbose {
        writeln!(out)?;
        writeln!(out, "{}", VerbosePrinter::<Vec<u8>>::HEADER)?;
        let mut table = VerbosePrinter::new(Vec::new());
        for rec in &r.trace {
            let _ = table.on_iteration(rec);
        }
        let text = String::from_utf8_lossy(&table.into_inner()).into_owned();
        for line in text.lines().filter(|l| !l.starts_with(" iter")) {
            writeln!(out, "{line}")?;
        }
        writeln!(
            out,
            "(a row whose alpha is 0 took no step; the last row checks the returned iterate: its gradient decides the status)"
        )?;
    }
    finished(converged, status_name, r.status.stage())
}

/// The text report of a constrained solve: one line per outer iteration and the totals.
fn constrained_summary(
    out: &mut dyn Write,
    a: &SolveArgs,
    c: &ConstrainedResult,
) -> Result<(), CliError> {
    {
        writeln!(
            out,
            "  constraints     {} (limits), max violation {:.3e}, stationarity {:.3e}, {} outer iterations",
            a.constraints_name(),
            c.max_violation,
            c.stationarity,
            c.outer.len(),
        )?;
        writeln!(
            out,
            " outer   penalty  inner  inner status          cost   max viol   stationarity  active  clamped"
        )?;
        for o in &c.outer {
            writeln!(
                out,
                "{:>6} {:>9.1e} {:>6}  {:<18} {:>11.6e} {:>10.2e} {:>14.2e} {:>7} {:>8}",
                o.outer,
                o.penalty,
                o.inner_iterations,
                o.inner_status.name(),
                o.cost,
                o.max_violation,
                o.stationarity,
                o.active_inequalities,
                o.clamped_controls
            )?;
        }
        let m = &c.multipliers;
        let largest = |v: &[f64]| v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
        writeln!(
            out,
            "  multipliers     {} equalities (largest |λ| {:.3e}), {} inequalities (largest μ {:.3e}), control limits (largest μ {:.3e}); all in --json",
            m.eq.len(),
            largest(&m.eq),
            m.ineq.len(),
            largest(&m.ineq),
            largest(&m.bounds)
        )?;
    }
    Ok(())
}

/// `Ok` when converged, else the status as [`CliError::NotConverged`] (exit code 1).
fn finished(converged: bool, name: &str, stage: Option<usize>) -> Result<(), CliError> {
    if converged {
        Ok(())
    } else {
        Err(CliError::NotConverged(match stage {
            Some(t) => format!("{name} at stage {t}"),
            None => name.to_string(),
        }))
    }
}

impl SolveArgs {
    /// `box` or `al`, as validated.
    fn constraints_name(&self) -> &'static str {
        if self.constraints == "al" {
            "al"
        } else {
            "box"
        }
    }
}
