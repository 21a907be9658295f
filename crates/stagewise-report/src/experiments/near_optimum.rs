//! `fig:DDP_fast`: iLQR vs DDP started near the optimum.

use super::{describe, robust, solve, Context};
use crate::item::num;
use crate::plot::{Figure, Panel, Series};
use crate::{Item, ReportError, Table};
use stagewise::{Method, SolveResult};
use stagewise_problems::with_problem;
use stagewise_problems::Builtin;

fn gap_curve(r: &SolveResult, jstar: f64) -> Vec<(f64, f64)> {
    super::cost_curve(r)
        .into_iter()
        .map(|(k, j)| (k, (j - jstar).max(1e-16)))
        .collect()
}

/// The first iterate whose cost agrees with `jstar` to 7 significant digits, as text; "never"
/// if none does.
fn to_7_digits(r: &SolveResult, jstar: f64) -> String {
    super::cost_curve(r)
        .iter()
        .position(|(_, j)| (j - jstar).abs() <= 5e-7 * jstar.abs())
        .map_or("never".into(), |k| k.to_string())
}

/// The relative cost gap of the start: `J(u0) - J* = GAP J*`.
const GAP: f64 = 0.1;

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress.step("fig:DDP_fast (near the optimum)");
    let seed = 2;
    let mut tight = robust(Method::Ddp);
    tight.stopping.gradient_tol = 1e-9;
    let mut o_ilqr = robust(Method::Ilqr);
    o_ilqr.stopping.max_iterations = if ctx.quick { 20 } else { 100 };
    let mut o_ddp = robust(Method::Ddp);
    o_ddp.stopping.max_iterations = o_ilqr.stopping.max_iterations;
    let mut t = Table::new(
        "",
        &[
            "problem",
            "J*",
            "iLQR (7 digits / solver)",
            "DDP (7 digits / solver)",
            "paper iLQR",
            "paper DDP",
        ],
    );
    let mut panels = Vec::new();
    let mut scales = Vec::new();
    let mut never = Vec::new();
    let mut faster = 0;
    let mut faster_solver = 0;
    for (name, title, p_ilqr, p_ddp) in [
        ("pendulum", "Pendulum swing-up", 8, 5),
        ("cartpole", "Cart-pole swing-up", 17, 5),
    ] {
        let b = Builtin::build(name, &[])?;
        let star = with_problem!(b, p => solve("fig:DDP_fast optimum", p, tight, &b.start(1)?))?;
        let umax = star.controls.iter().fold(0.0f64, |a, u| a.max(u.abs()));
        let noise = b.random_start(seed);
        let start = |s: f64| -> Vec<f64> {
            star.controls
                .iter()
                .zip(&noise)
                .map(|(u, n)| u + s * umax * n)
                .collect()
        };
        let gap = |s: f64| -> Result<f64, ReportError> {
            let j = with_problem!(b, p => p.rollout(&start(s)).map(|r| r.cost))
                .map_err(|e| ReportError::Model("fig:DDP_fast start".into(), e))?;
            Ok((j - star.cost) / star.cost.abs())
        };
        // the scale of the perturbation whose cost gap is GAP, by bisection on a log scale
        let (mut lo, mut hi) = (1e-8f64, 1.0f64);
        for _ in 0..60 {
            let mid = (lo * hi).sqrt();
            if gap(mid)? < GAP {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let scale = lo;
        let u0 = start(scale);
        scales.push(format!("{name} {scale:.3e}, gap {:.2e}", gap(scale)?));
        let ri = with_problem!(b, p => solve("fig:DDP_fast iLQR", p, o_ilqr, &u0))?;
        let rd = with_problem!(b, p => solve("fig:DDP_fast DDP", p, o_ddp, &u0))?;
        let (di, dd) = (to_7_digits(&ri, star.cost), to_7_digits(&rd, star.cost));
        for (m, d) in [("iLQR", &di), ("DDP", &dd)] {
            if d == "never" {
                never.push(format!("{m} on the {name}"));
            }
        }
        let count = |d: &str| d.parse::<usize>().unwrap_or(usize::MAX);
        if count(&dd) < count(&di) {
            faster += 1;
        }
        if rd.iterations < ri.iterations {
            faster_solver += 1;
        }
        t.row(vec![
            name.into(),
            num(star.cost),
            format!("{di} / {}", ri.iterations),
            format!("{dd} / {}", rd.iterations),
            p_ilqr.to_string(),
            p_ddp.to_string(),
        ]);
        panels.push(
            Panel::new(title, "iteration", "J - J*", true)
                .with(Series::marked("iLQR", gap_curve(&ri, star.cost)))
                .with(Series::marked("DDP", gap_curve(&rd, star.cost)))
                .with_paper_mark(&format!("DDP done at {p_ddp}"), p_ddp as f64)
                .with_paper_mark(&format!("iLQR at {p_ilqr}"), p_ilqr as f64),
        );
    }
    Ok(vec![Item {
        id: "fig:DDP_fast",
        title: "iLQR vs DDP started near the optimum: cost gap against iteration".into(),
        settings: vec![
            format!("optimum: DDP from start 1, gradient <= 1e-9 max(1,|J|); start: u* + s max|u*| N(0,1), seed {seed}, with s chosen so that J(u0) - J* = {GAP} J* ({})", scales.join("; ")),
            "cells: the first iterate within 7 digits of J* ('never' if none within the iteration limit) / iterations run".into(),
            format!("iLQR: {}", describe(&o_ilqr)),
            format!("DDP: {}", describe(&o_ddp)),
        ],
        tables: vec![t],
        figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
        paper: "near the optimum DDP converges in 5 iterations vs 8 for iLQR (pendulum) and 5 vs 17 (cart-pole).".into(),
        agreement: format!(
            "to 7 digits DDP needs fewer iterations than iLQR on {faster} of 2 problems, to the solver's tolerance on {faster_solver} of 2 (paper: DDP fewer on both); {}.",
            if never.is_empty() {
                "every run reaches 7 digits".to_string()
            } else {
                format!("never within 7 digits in the iteration limit: {}", never.join(", "))
            }
        ),
    }])
}
