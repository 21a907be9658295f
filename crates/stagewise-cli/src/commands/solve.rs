//! `stagewise solve`: one problem, one method, a table or one JSON object.

use crate::cli::SolveArgs;
use crate::error::CliError;
use serde::Serialize;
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
}

/// Prints through a `VerbosePrinter` to stderr when asked.
struct Printer(Option<VerbosePrinter<std::io::Stderr>>);
impl Observer for Printer {
    fn on_iteration(&mut self, r: &IterationRecord) -> ControlFlow<()> {
        match &mut self.0 {
            Some(p) => p.on_iteration(r),
            None => ControlFlow::Continue(()),
        }
    }
}

struct Run {
    options: stagewise::Options,
    controls: Vec<f64>,
    verbose: bool,
}

impl Visitor for Run {
    type Output = Result<(SolveResult, Vec<f64>), CliError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut solver = Solver::new(p, self.options, &self.controls)?;
        let mut printer = Printer(self.verbose.then(|| VerbosePrinter::new(std::io::stderr())));
        solver.solve(&mut printer)?;
        Ok((solver.result(), solver.costate().to_vec()))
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
    let (r, costate) = b.visit(Run {
        options,
        controls,
        verbose: a.verbose,
    })?;
    if a.json {
        let o = Output {
            problem: b.name(),
            method: method.name(),
            status: r.status.name(),
            converged: r.status.converged(),
            iterations: r.iterations,
            cost: r.cost,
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
        };
        serde_json::to_writer(&mut *out, &o).map_err(std::io::Error::from)?;
        writeln!(out)?;
        return finished(&r);
    }
    writeln!(
        out,
        "{} with {}: {}",
        b.name(),
        method.name(),
        r.status.name()
    )?;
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
        "iterations: {}, cost J = {:.10}, gradient norm {:.3e}{}",
        r.iterations,
        r.cost,
        r.gradient_norm,
        if r.quu_not_pd > 0 {
            format!(", Q_uu not positive definite at {} stages", r.quu_not_pd)
        } else {
            String::new()
        }
    )?;
    finished(&r)
}

/// `Ok` when converged, else the status as [`CliError::NotConverged`] (exit code 1).
fn finished(r: &SolveResult) -> Result<(), CliError> {
    if r.status.converged() {
        Ok(())
    } else {
        Err(CliError::NotConverged(match r.status.stage() {
            Some(t) => format!("{} at stage {t}", r.status.name()),
            None => r.status.name().to_string(),
        }))
    }
}
