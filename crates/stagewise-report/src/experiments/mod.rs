//! The experiments, grouped by the computations they share.

mod constrained;
mod convergence;
mod cooling;
pub(crate) mod feedback;
mod forward_pass;
pub(crate) mod mpc;
mod near_optimum;
mod quu;
mod tables;

use crate::{Item, Progress, ReportError};
use stagewise::{
    AlphaStart, Differentiable, LineSearch, Method, NoObserver, Options, Problem, Regularization,
    SolveResult,
};

/// What every experiment gets.
pub(crate) struct Context<'a> {
    pub quick: bool,
    pub progress: &'a dyn Progress,
    /// the groups one after another (else in parallel on rayon's pool)
    pub serial: bool,
}

/// Runs the experiment groups that produce any of `wanted`, returns the wanted items in order.
pub(crate) fn run(ctx: &Context<'_>, wanted: &[&'static str]) -> Result<Vec<Item>, ReportError> {
    /// the items, the experiment, its progress steps, and whether it reports wall-clock
    /// times (then it runs alone, after the others)
    type Group = (
        &'static [&'static str],
        fn(&Context<'_>) -> Result<Vec<Item>, ReportError>,
        u64,
        bool,
    );
    // contiguous ranges of ITEMS (the paper's order), so that every id is written once; the
    // longest group first
    let ids = &crate::ITEMS;
    let groups: [Group; 9] = [
        (&ids[13..16], feedback::run, 2, false),
        (&ids[0..3], tables::run, 3, false),
        (&ids[3..4], quu::run, 1, false),
        (&ids[4..11], cooling::run, 4, false),
        (&ids[11..12], near_optimum::run, 1, false),
        (&ids[12..13], forward_pass::run, 1, false),
        (&ids[16..17], convergence::run, 2, false),
        (&ids[17..19], constrained::run, 2, true),
        (&ids[19..21], mpc::run, 1, true),
    ];
    let needed: Vec<&Group> = groups
        .iter()
        .filter(|g| g.0.iter().any(|id| wanted.contains(id)))
        .collect();
    ctx.progress.start(needed.iter().map(|g| g.2).sum());
    // the groups are independent (each its own problems, seeds and files), and the solves'
    // results do not depend on the threads they run on: the untimed ones in parallel, the
    // same items; the timed ones alone, one after another, after them
    let (timed, untimed): (Vec<&Group>, Vec<&Group>) = needed.iter().partition(|g| g.3);
    let run_group = |g: &&Group| {
        let items = g.1(ctx)?;
        for i in &items {
            ctx.progress.item_done(i.id);
        }
        Ok(items)
    };
    let mut runs: Vec<Result<Vec<Item>, ReportError>> = if ctx.serial {
        untimed.iter().map(run_group).collect()
    } else {
        use rayon::prelude::*;
        untimed.par_iter().map(run_group).collect()
    };
    runs.extend(timed.iter().map(run_group));
    let mut items = Vec::new();
    for r in runs {
        items.extend(r?);
    }
    let mut out = Vec::new();
    for id in crate::ITEMS {
        if wanted.contains(&id) {
            if let Some(pos) = items.iter().position(|i| i.id == id) {
                out.push(items.swap_remove(pos));
            }
        }
    }
    Ok(out)
}

/// The paper's unregularized setting: no regularization, reduce `a` while actual/predicted < 0,
/// each line search starting at the last accepted `a`.
pub(crate) fn paper(method: Method, max_iterations: usize) -> Options {
    let mut o = method.options();
    // the paper's algorithms have no Gauss-Newton fallback step
    o.gauss_newton_fallback = false;
    o.regularization = Regularization::None;
    o.line_search = LineSearch::paper();
    o.line_search.start = AlphaStart::Last;
    o.stopping.max_iterations = max_iterations;
    o
}

/// The robust defaults of a method, without the per-iteration eigenvalue trace and without
/// the Gauss-Newton fallback step, which the paper's algorithms do not have (the items that
/// reproduce the paper compare the methods as the paper defines them).
pub(crate) fn robust(method: Method) -> Options {
    let mut o = defaults(method);
    o.gauss_newton_fallback = false;
    o
}

/// A method's default options as the library ships them, without the eigenvalue trace.
pub(crate) fn defaults(method: Method) -> Options {
    let mut o = method.options();
    o.quu_eigenvalues = false;
    o
}

/// One line describing the options.
pub(crate) fn describe(o: &Options) -> String {
    let reg = match o.regularization {
        Regularization::None => "none".to_string(),
        Regularization::ShiftIfIndefinite { margin } => {
            format!("shift-if-indefinite (margin {margin:e})")
        }
        Regularization::EigenShift { delta } => format!("eigen-shift (delta {delta:e})"),
        Regularization::LevenbergMarquardt { .. } => "Levenberg-Marquardt (adaptive)".to_string(),
    };
    let ls = &o.line_search;
    let st = &o.stopping;
    format!(
        "curvature {:?}, forward {:?}{}, regularization {reg}, line search: a halved down to {:e}, accept actual/predicted >= {}{}, start at {}; converged at gradient <= {:e} max(1,|J|), stalled after {} iterations without progress, max {} iterations",
        o.curvature,
        o.propagation,
        if o.gauss_newton_fallback && o.curvature != stagewise::Curvature::GaussNewton {
            " (with the Gauss-Newton fallback step)"
        } else {
            ""
        },
        ls.min_alpha,
        ls.accept_ratio,
        if ls.require_decrease { " with a decrease" } else { "" },
        match ls.start {
            AlphaStart::One => "1",
            AlphaStart::Last => "the last accepted a",
        },
        st.gradient_tol,
        st.stall_iterations,
        st.max_iterations
    )
}

/// Solves, naming the experiment in an error.
pub(crate) fn solve<M: Differentiable>(
    what: &str,
    p: &Problem<M>,
    o: Options,
    u0: &[f64],
) -> Result<SolveResult, ReportError> {
    stagewise::solve(p, o, u0, &mut NoObserver)
        .map_err(|e| ReportError::Solver(what.to_string(), e))
}

/// `(iteration, cost)` points: the cost at each iterate of the trace and the final one.
pub(crate) fn cost_curve(r: &SolveResult) -> Vec<(f64, f64)> {
    let mut v: Vec<(f64, f64)> = r
        .trace
        .iter()
        .map(|t| (t.iteration as f64, t.cost))
        .collect();
    if r.trace.last().is_some_and(|t| t.alpha > 0.0) {
        v.push((
            r.trace.len() as f64,
            r.trace.last().map_or(r.cost, |t| t.new_cost),
        ));
    }
    v
}
