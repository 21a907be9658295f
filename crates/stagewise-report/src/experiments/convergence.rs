//! `tab:convergence` (beyond the paper): every method on every built-in problem from start 1
//! with the default options: status, iterations, the Gauss-Newton fallback steps, and the
//! final cost against DDP's.

use super::{defaults, describe, solve, Context};
use crate::item::num;
use crate::{Item, ReportError, Table};
use stagewise::{Method, Status};
use stagewise_problems::{with_problem, Builtin};

/// Crocoddyl's Gauss-Newton solver on the swing-ups with these constants (quoted in issue 13).
const CROCODDYL_GN: [(&str, usize); 2] = [("pendulum", 261), ("cartpole", 385)];

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress
        .step("tab:convergence (every method on every problem)");
    // Test Problem 1 at its full size takes about 2 minutes for the six methods, the
    // cart-poles 12 s: the quick run keeps the fast half of the table
    let all: [(&str, &[(&str, &str)]); 10] = [
        ("pendulum", &[]),
        ("pendulum", &[("cost_rule", "control")]),
        ("cartpole", &[]),
        ("cartpole", &[("cost_rule", "control")]),
        ("tp1", &[]),
        ("tp2", &[]),
        ("tp2", &[("cost_rule", "control")]),
        ("tp3", &[]),
        ("tp3-t20", &[]),
        ("tp4", &[]),
    ];
    let quick = ["pendulum", "tp2", "tp3-t20", "tp4"];
    let cases = all
        .into_iter()
        .filter(|(name, kv)| !ctx.quick || (quick.contains(name) && kv.is_empty()));
    let mut columns = vec!["problem", "J* (DDP)"];
    let names: Vec<String> = Method::ALL
        .iter()
        .map(|m| format!("{} iterations (GN steps)", m.name()))
        .collect();
    columns.extend(names.iter().map(|s| s.as_str()));
    columns.push("largest |J - J*| / J*");
    let mut t = Table::new("", &columns);
    let (mut runs, mut converged, mut worst) = (0, 0, 0.0f64);
    let mut failures = Vec::new();
    for (name, kv) in cases {
        let set: Vec<(String, String)> = kv
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        let b = Builtin::build(name, &set)?;
        let u0 = b.start(1)?;
        let label = if kv.is_empty() {
            name.to_string()
        } else {
            let s: Vec<String> = kv.iter().map(|(k, v)| format!("{k}={v}")).collect();
            format!("{name} ({})", s.join(", "))
        };
        let mut results = Vec::new();
        for m in Method::ALL {
            let what = format!("tab:convergence {label} {}", m.name());
            results.push(with_problem!(b, p => solve(&what, p, defaults(m), &u0))?);
        }
        let jstar = results[1].cost;
        let mut row = vec![label.clone(), num(jstar)];
        let mut dev = 0.0f64;
        for (m, r) in Method::ALL.iter().zip(&results) {
            runs += 1;
            let fallback = r.trace.iter().filter(|t| t.gauss_newton_fallback).count();
            if r.status == Status::Converged {
                converged += 1;
                row.push(format!("{} ({fallback})", r.iterations));
            } else {
                failures.push(format!("{label} {}: {}", m.name(), r.status.name()));
                row.push(format!("{}: {}", r.status.name(), r.iterations));
            }
            dev = dev.max((r.cost - jstar).abs() / jstar.abs());
        }
        worst = worst.max(dev);
        row.push(format!("{dev:.1e}"));
        t.row(row);
    }
    let crocoddyl: Vec<String> = CROCODDYL_GN
        .iter()
        .map(|(p, n)| format!("{p} {n}"))
        .collect();
    Ok(vec![Item {
        id: "tab:convergence",
        title: "Beyond the paper: every method on every built-in problem, default options, start 1".into(),
        settings: vec![
            format!("every method: {}", describe(&defaults(Method::Ddp))),
            "cells: iterations to convergence, in parentheses the iterations that took the Gauss-Newton fallback step (the better of the exact-curvature and the iLQR candidate); J* is DDP's cost".into(),
            format!("Crocoddyl's Gauss-Newton solver with these constants (quoted in issue 13): {}", crocoddyl.join(", ")),
        ],
        tables: vec![t],
        figures: vec![],
        paper: "not in the paper: it runs each method on the problems of its tables and figures only, with its own settings.".into(),
        agreement: if failures.is_empty() {
            format!("{converged} of {runs} runs converge (gradient under its tolerance) to the same optimum: the costs agree with DDP's to {worst:.1e} relative.")
        } else {
            format!("{converged} of {runs} runs converge; not converged: {}; the costs agree with DDP's to {worst:.1e} relative.", failures.join("; "))
        },
    }])
}
