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

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress.step("fig:DDP_fast (near the optimum)");
    let seed = 2;
    let scale = 0.002;
    let mut tight = robust(Method::Ddp);
    tight.stopping.gradient_tol = 1e-10;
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
    let mut faster = 0;
    let mut faster_solver = 0;
    for (name, title, p_ilqr, p_ddp) in [
        ("pendulum", "Pendulum swing-up", 8, 5),
        ("cartpole", "Cart-pole swing-up", 17, 5),
    ] {
        let b = Builtin::build(name, &[])?;
        let star = with_problem!(b, p => solve("fig:DDP_fast optimum", p, tight, &b.start(1)?))?;
        let umax = star.controls.iter().fold(0.0f64, |a, u| a.max(u.abs()));
        let u0: Vec<f64> = star
            .controls
            .iter()
            .zip(b.random_start(seed))
            .map(|(u, n)| u + scale * umax * n)
            .collect();
        let ri = with_problem!(b, p => solve("fig:DDP_fast iLQR", p, o_ilqr, &u0))?;
        let rd = with_problem!(b, p => solve("fig:DDP_fast DDP", p, o_ddp, &u0))?;
        if rd.iterations_to_digits(7) < ri.iterations_to_digits(7) {
            faster += 1;
        }
        if rd.iterations < ri.iterations {
            faster_solver += 1;
        }
        t.row(vec![
            name.into(),
            num(star.cost),
            format!("{} / {}", ri.iterations_to_digits(7), ri.iterations),
            format!("{} / {}", rd.iterations_to_digits(7), rd.iterations),
            p_ilqr.to_string(),
            p_ddp.to_string(),
        ]);
        panels.push(
            Panel::new(title, "iteration", "J - J*", true)
                .with(Series::marked("iLQR", gap_curve(&ri, star.cost)))
                .with(Series::marked("DDP", gap_curve(&rd, star.cost))),
        );
    }
    Ok(vec![Item {
        id: "fig:DDP_fast",
        title: "iLQR vs DDP started near the optimum: cost gap against iteration".into(),
        settings: vec![
            format!("optimum: DDP from start 1, gradient <= 1e-10; start: u* + {scale} max|u*| N(0,1), seed {seed}"),
            format!("iLQR: {}", describe(&o_ilqr)),
            format!("DDP: {}", describe(&o_ddp)),
        ],
        tables: vec![t],
        figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
        paper: "near the optimum DDP converges in 5 iterations vs 8 for iLQR (pendulum) and 5 vs 17 (cart-pole).".into(),
        agreement: format!(
            "to 7 digits DDP needs fewer iterations than iLQR on {faster} of 2 problems, to the solver's tolerance on {faster_solver} of 2 (paper: DDP fewer on both): iLQR gets close fast and then converges linearly, DDP quadratically once close; see the table."
        ),
    }])
}
