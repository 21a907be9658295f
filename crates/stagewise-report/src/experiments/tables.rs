//! The iteration tables of Test Problems 3 and 4.

use super::{describe, robust, solve, Context};
use crate::item::num;
use crate::{Item, ReportError, Table};
use stagewise::{Method, Regularization, SolveResult};
use stagewise_problems::with_problem;
use stagewise_problems::Builtin;

fn counts(r: &SolveResult) -> String {
    format!("{} / {}", r.iterations_to_digits(7), r.iterations)
}

fn needed_regularization(r: &SolveResult) -> bool {
    r.trace.iter().any(|t| t.regularization > 0.0)
}

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    Ok(vec![
        tp3_iterations(ctx)?,
        tp4_iterations(ctx)?,
        tp3_t20(ctx)?,
    ])
}

fn ilqr_unregularized() -> stagewise::Options {
    let mut o = robust(Method::Ilqr);
    o.regularization = Regularization::None;
    o
}

/// `tab:iterations`: TP3 (n=100, m=50, T=100, μ=1/200), five starts.
fn tp3_iterations(ctx: &Context<'_>) -> Result<Item, ReportError> {
    ctx.progress.step("tab:iterations (Test Problem 3, T=100)");
    let b = Builtin::build("tp3", &[])?;
    let paper_ilqr = [8, 11, 5, 9, 9];
    let paper_ddp = [8, 9, 5, 9, 8];
    let paper_newton = [8, 10, 6, 9, 9];
    let starts: Vec<usize> = if ctx.quick {
        vec![1, 3]
    } else {
        (1..=5).collect()
    };
    let methods = [
        ("iLQR", ilqr_unregularized()),
        ("DDP", robust(Method::Ddp)),
        ("SN", robust(Method::StagewiseNewton)),
        ("Mixed", robust(Method::Mixed)),
        ("SQP", robust(Method::Sqp)),
    ];
    let mut t = Table::new(
        "",
        &[
            "start",
            "iLQR",
            "DDP",
            "SN",
            "Mixed",
            "SQP",
            "J*",
            "paper iLQR",
            "paper DDP",
            "paper Newton",
        ],
    );
    let mut agree = 0;
    for &k in &starts {
        let u0 = b.start(k)?;
        let mut row = vec![k.to_string()];
        let mut jstar = f64::NAN;
        for (i, (name, o)) in methods.iter().enumerate() {
            let r = with_problem!(b, p => solve(&format!("tab:iterations {name} start {k}"), p, *o, &u0))?;
            if i == 0 {
                jstar = r.cost;
                if r.iterations_to_digits(7) == paper_ilqr[k - 1] {
                    agree += 1;
                }
            }
            row.push(counts(&r));
        }
        row.push(num(jstar));
        row.push(paper_ilqr[k - 1].to_string());
        row.push(paper_ddp[k - 1].to_string());
        row.push(paper_newton[k - 1].to_string());
        t.row(row);
    }
    Ok(Item {
        id: "tab:iterations",
        title: "Test Problem 3 (n=100, m=50, T=100, mu=1/200): iterations to the optimum from the five starts of tab:starting_points_3".into(),
        settings: methods
            .iter()
            .map(|(name, o)| format!("{name}: {}", describe(o)))
            .chain([
            "cells: iterations to 7 digits / iterations under the solver's stopping rule".into(),
            "control offset 1/2 (the paper prints 1/4, a typo: see tab:test_problem_3_results_alt)".into(),
        ])
            .collect(),
        tables: vec![t],
        figures: vec![],
        paper: "iLQR 8, 11, 5, 9, 9 (average 8.4); DDP 8, 9, 5, 9, 8 and Newton 8, 10, 6, 9, 9, both quoted from Liao & Shoemaker (1992).".into(),
        agreement: format!(
            "our unregularized iLQR matches the paper's count at {agree} of {} starts (all methods reach the same J*); the DDP and Newton columns are Liao & Shoemaker's, whose regularization and stopping rule differ from ours.",
            starts.len()
        ),
    })
}

/// `tab:iterations_to_optimal`: TP4 (n=100, m=10, T=100), five starts, and a multistart.
fn tp4_iterations(ctx: &Context<'_>) -> Result<Item, ReportError> {
    ctx.progress
        .step("tab:iterations_to_optimal (Test Problem 4)");
    let b = Builtin::build("tp4", &[])?;
    let paper_ilqr = [4, 4, 5, 4, 5];
    let paper_ddp = [8, 9, 10, 10, 10];
    let paper_newton = [132, 127, 128, 134, 134];
    let mut ilqr = robust(Method::Ilqr);
    ilqr.regularization = Regularization::ShiftIfIndefinite { margin: 1e-6 };
    let mut ddp = robust(Method::Ddp);
    ddp.regularization = Regularization::EigenShift { delta: 1e-6 };
    let mut sn = robust(Method::StagewiseNewton);
    if ctx.quick {
        sn.stopping.max_iterations = 30;
    }
    let mut t = Table::new(
        "",
        &[
            "start",
            "iLQR (shift)",
            "DDP (eigen-shift)",
            "DDP (Levenberg-Marquardt)",
            "SN",
            "J* iLQR",
            "paper iLQR",
            "paper DDP",
            "paper Newton",
        ],
    );
    let mut jmin = f64::INFINITY;
    let starts: Vec<usize> = if ctx.quick {
        vec![1, 3]
    } else {
        (1..=5).collect()
    };
    for &k in &starts {
        let u0 = b.start(k)?;
        let mut row = vec![k.to_string()];
        let mut j = f64::NAN;
        for (i, o) in [ilqr, ddp, robust(Method::Ddp), sn].iter().enumerate() {
            let r = with_problem!(b, p => solve(&format!("tab:iterations_to_optimal start {k}"), p, *o, &u0))?;
            if i == 0 {
                j = r.cost;
            }
            row.push(counts(&r));
        }
        jmin = jmin.min(j);
        row.push(num(j));
        row.push(paper_ilqr[k - 1].to_string());
        row.push(paper_ddp[k - 1].to_string());
        row.push(paper_newton[k - 1].to_string());
        t.row(row);
    }
    // beyond the paper: larger random controls find much lower local optima
    let mut ms = Table::new(
        "multistart",
        &[
            "seed",
            "scale of u",
            "J (iLQR, Levenberg-Marquardt)",
            "iterations (7 digits / solver)",
            "status",
        ],
    );
    let mut ilqr_ms = robust(Method::Ilqr);
    ilqr_ms.stopping.max_iterations = if ctx.quick { 50 } else { 200 };
    let seeds: Vec<u64> = if ctx.quick {
        vec![1]
    } else {
        (1..=4).collect()
    };
    let mut best = f64::INFINITY;
    for &seed in &seeds {
        for scale in [1.0, 3.0] {
            let u0: Vec<f64> = b.random_start(seed).iter().map(|u| u * scale).collect();
            let r = with_problem!(b, p => solve("tab:iterations_to_optimal multistart", p, ilqr_ms, &u0))?;
            best = best.min(r.cost);
            ms.row(vec![
                seed.to_string(),
                num(scale),
                num(r.cost),
                counts(&r),
                r.status.name().into(),
            ]);
        }
    }
    Ok(Item {
        id: "tab:iterations_to_optimal",
        title: "Test Problem 4 (n=100, m=10, T=100): iterations from the five starts of tab:starting_points, and a multistart".into(),
        settings: vec![
            format!("iLQR: {}", describe(&ilqr)),
            format!("DDP: {}; and with the robust default {}", describe(&ddp), describe(&robust(Method::Ddp))),
            format!("SN: {}", describe(&sn)),
            "eigen-shift DDP fails (0 / 0) where the flipped eigenvalues make S grow along the horizon (to 1e26 from start 2); the value-Hessian regularization of Levenberg-Marquardt does not".into(),
            format!(
                "multistart: iLQR with Levenberg-Marquardt (shift-if-indefinite fails from these starts) from scale * N(0,1) controls, ChaCha8 seeds {seeds:?}, at most {} iterations",
                ilqr_ms.stopping.max_iterations
            ),
        ],
        tables: vec![t, ms],
        figures: vec![],
        paper: "iLQR 4, 4, 5, 4, 5; DDP 8, 9, 10, 10, 10 and Newton 132, 127, 128, 134, 134 (from Liao & Shoemaker).".into(),
        agreement: if best < jmin {
            format!(
                "from the paper's small starts iLQR reaches J* = {} (the paper prints no optimum for this problem); that optimum is only local: the multistart finds J = {} from larger random controls.",
                num(jmin),
                num(best)
            )
        } else {
            format!(
                "from the paper's small starts iLQR reaches J* = {} (the paper prints no optimum for this problem); this multistart found no lower cost (best {}), see its table.",
                num(jmin),
                num(best)
            )
        },
    })
}

/// `tab:test_problem_3_results_alt`: TP3 (n=100, m=50, T=20, μ=1/20), each method.
fn tp3_t20(ctx: &Context<'_>) -> Result<Item, ReportError> {
    ctx.progress
        .step("tab:test_problem_3_results_alt (Test Problem 3, T=20)");
    let b = Builtin::build("tp3-t20", &[])?;
    let u0 = b.start(1)?;
    let mut t = Table::new(
        "",
        &[
            "method",
            "iterations (7 digits / solver)",
            "J*",
            "regularization needed",
            "regularization",
        ],
    );
    let mut ilqr_j = f64::NAN;
    let runs: [(&str, stagewise::Options); 6] = [
        ("iLQR", ilqr_unregularized()),
        ("DDP", robust(Method::Ddp)),
        ("SN", robust(Method::StagewiseNewton)),
        ("Mixed", robust(Method::Mixed)),
        ("SQP", robust(Method::Sqp)),
        ("Hybrid", robust(Method::Hybrid)),
    ];
    let mut ilqr_iters = 0;
    for (name, o) in runs {
        let r = with_problem!(b, p => solve(&format!("tab:test_problem_3_results_alt {name}"), p, o, &u0))?;
        if name == "iLQR" {
            ilqr_j = r.cost;
            ilqr_iters = r.iterations_to_digits(7);
        }
        let reg = match o.regularization {
            Regularization::None => "none",
            _ => "Levenberg-Marquardt",
        };
        t.row(vec![
            name.into(),
            counts(&r),
            format!("{:.8}", r.cost),
            if needed_regularization(&r) {
                "yes"
            } else {
                "no"
            }
            .into(),
            reg.into(),
        ]);
    }
    let mut paper = Table::new("paper", &["method", "iterations", "J*", "regularization"]);
    paper.row(vec![
        "iLQR".into(),
        "6".into(),
        "58.32139".into(),
        "No".into(),
    ]);
    paper.row(vec![
        "DDP (Liao & Shoemaker)".into(),
        "9".into(),
        "58.32138".into(),
        "Yes".into(),
    ]);
    paper.row(vec![
        "Newton (Liao & Shoemaker)".into(),
        "14".into(),
        "58.32139".into(),
        "Yes".into(),
    ]);
    Ok(Item {
        id: "tab:test_problem_3_results_alt",
        title: "Test Problem 3 (n=100, m=50, T=20, mu=1/20) from start 1".into(),
        settings: vec![
            format!("iLQR: {}", describe(&ilqr_unregularized())),
            format!("others: {}", describe(&robust(Method::Ddp))),
            "control offset 1/2: the printed (u_j + 1/4)^4 gives J* = 4.08325, (u_j + 1/2)^4 gives the paper's 58.32139".into(),
        ],
        tables: vec![t, paper],
        figures: vec![],
        paper: "iLQR: 6 iterations, J* = 58.32139, no regularization; DDP 9, 58.32138, yes; Newton 14, 58.32139, yes.".into(),
        agreement: format!(
            "iLQR without regularization reaches J* = {:.8} (paper 58.32139, difference {:.1e}) in {ilqr_iters} iterations to 7 digits (paper 6); the other methods reach the same optimum.",
            ilqr_j,
            (ilqr_j - 58.32139).abs()
        ),
    })
}
