//! `fig:cool_*`, `fig:correction_lr`, `tab:cost_pred_DDP_pen`, `tab:cost_pred_DDP`: the step
//! size and cost of iLQR, unregularized DDP and Hybrid from seeded random starts.

use super::{cost_curve, describe, paper, Context};
use crate::item::num;
use crate::plot::{Figure, Panel, Series};
use crate::{Item, ReportError, Table};
use stagewise::{Differentiable, Method, NoObserver, Options, Problem, SolveResult, Solver};
use stagewise_problems::with_problem;
use stagewise_problems::Builtin;

/// Solves and keeps the iterations run even if the solve stops with an error (possible without
/// regularization: a singular Q_uu); the error is returned as a note.
pub(crate) fn solve_keep<M: Differentiable>(
    p: &Problem<M>,
    o: Options,
    u0: &[f64],
) -> Result<(SolveResult, Option<String>), ReportError> {
    let mut s = Solver::new(p, o, u0).map_err(|e| ReportError::Solver("cooling".into(), e))?;
    let note = s.solve(&mut NoObserver).err().map(|e| e.to_string());
    Ok((s.result(), note))
}

const HYBRID_SWITCH: f64 = 0.3;

struct Runs {
    ilqr: SolveResult,
    ddp: SolveResult,
    hybrid: SolveResult,
    notes: Vec<String>,
}

/// The accepted step size per iteration; the last row of a converged solve, which only
/// checked convergence (no forward pass tried), is left out: its `a = 0` read as a collapse.
fn alpha_curve(r: &SolveResult) -> Vec<(f64, f64)> {
    r.trace
        .iter()
        .filter(|t| t.line_search_trials > 0)
        .map(|t| (t.iteration as f64, t.alpha))
        .collect()
}

fn cost_table(r: &SolveResult) -> (Table, usize) {
    let mut t = Table::new(
        "",
        &[
            "iteration",
            "J",
            "dJ (predicted, a = 1)",
            "J + dJ",
            "J + dJ below the lower bound 0",
        ],
    );
    let mut below = 0;
    for rec in &r.trace {
        let pred = rec.cost + rec.predicted_reduction;
        let flag = pred < 0.0;
        if flag {
            below += 1;
        }
        t.row(vec![
            rec.iteration.to_string(),
            num(rec.cost),
            num(rec.predicted_reduction),
            num(pred),
            if flag { "yes" } else { "" }.into(),
        ]);
    }
    (t, below)
}

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    let seed = 1;
    let cases = [
        ("pendulum", "fig:cool_pendulum", "Pendulum swing-up", "for the pendulum the learning rate stays at 1 for iLQR while DDP's drops after iteration 4; iLQR reaches lower costs, and DDP's cost rises from iteration 9 to 10."),
        ("cartpole", "fig:cool_cartpole", "Cart-pole swing-up", "DDP's learning rate drops to nearly zero after a few iterations while iLQR keeps about 0.1 and reduces the cost more."),
        ("tp1", "fig:cool_TP1", "Test Problem-1", "iLQR converges in 24 iterations."),
        ("tp2", "fig:cool_TP2", "Test Problem-2", "DDP chooses bigger steps at iterations 4 and 5 but cools below iLQR eventually."),
    ];
    let mut items = Vec::new();
    let mut lr_panels = Vec::new();
    let mut pend_ddp = None;
    let mut cart_ddp = None;
    for (name, id, title, paper_text) in cases {
        ctx.progress.step(id);
        let b = Builtin::build(name, &[])?;
        let iters = match (name, ctx.quick) {
            ("tp1", true) => 2,
            ("tp1", false) => 30,
            (_, true) => 15,
            _ => 50,
        };
        let u0 = b.random_start(seed);
        let o_ilqr = paper(Method::Ilqr, iters);
        let o_ddp = paper(Method::Ddp, iters);
        let mut o_hyb = paper(Method::Hybrid, iters);
        o_hyb.switch_to_gauss_newton_below = Some(HYBRID_SWITCH);
        let mut notes = Vec::new();
        let mut go = |o: Options, label: &str| -> Result<SolveResult, ReportError> {
            let (r, note) = with_problem!(b, p => solve_keep(p, o, &u0))?;
            if let Some(n) = note {
                notes.push(format!("{label}: stopped with: {n}"));
            }
            Ok(r)
        };
        let runs = Runs {
            ilqr: go(o_ilqr, "iLQR")?,
            ddp: go(o_ddp, "DDP")?,
            hybrid: go(o_hyb, "Hybrid")?,
            notes,
        };
        let mut alpha = Panel::new(format!("{title}: step size"), "iteration", "a", true)
            .with(Series::marked("iLQR", alpha_curve(&runs.ilqr)))
            .with(Series::marked("DDP", alpha_curve(&runs.ddp)));
        let mut cost = Panel::new(format!("{title}: cost"), "iteration", "J", true)
            .with(Series::marked("iLQR", cost_curve(&runs.ilqr)))
            .with(Series::marked("DDP", cost_curve(&runs.ddp)));
        // the iterations the paper names for these figures
        match name {
            "pendulum" => {
                alpha = alpha.with_paper_mark("DDP a drops after 4", 4.0);
                cost = cost.with_paper_mark("DDP J rises 9 to 10", 9.5);
            }
            "tp1" => cost = cost.with_paper_mark("iLQR done in 24", 24.0),
            "tp2" => alpha = alpha.with_paper_mark("DDP bigger a at 4, 5", 4.5),
            _ => {}
        }
        let mean_alpha = |r: &SolveResult| {
            let a: Vec<f64> = r
                .trace
                .iter()
                .map(|t| t.alpha)
                .filter(|a| *a > 0.0)
                .collect();
            a.iter().sum::<f64>() / a.len().max(1) as f64
        };
        let mut summary = Table::new(
            "",
            &[
                "method",
                "iterations",
                "final J",
                "mean accepted a",
                "smallest accepted a",
                "status",
            ],
        );
        for (m, r) in [("iLQR", &runs.ilqr), ("DDP", &runs.ddp)] {
            let amin = r
                .trace
                .iter()
                .map(|t| t.alpha)
                .filter(|a| *a > 0.0)
                .fold(f64::INFINITY, f64::min);
            summary.row(vec![
                m.into(),
                r.iterations.to_string(),
                num(r.cost),
                num(mean_alpha(r)),
                num(amin),
                r.status.name().into(),
            ]);
        }
        let ilqr_lower = runs.ilqr.cost < runs.ddp.cost;
        let mut settings = vec![
            format!("start: N(0,1) controls, seed {seed}; at most {iters} iterations"),
            format!("iLQR: {}", describe(&o_ilqr)),
            format!("DDP: {}", describe(&o_ddp)),
        ];
        settings.extend(runs.notes.iter().cloned());
        items.push(Item {
            id,
            title: format!("{title}: step size a and cost against iteration, iLQR vs unregularized DDP"),
            settings: settings.clone(),
            tables: vec![summary],
            figures: vec![Figure { suffix: String::new(), panels: vec![alpha, cost], cols: 2 }],
            paper: paper_text.into(),
            agreement: format!(
                "mean accepted step: iLQR {} vs DDP {}; after {} iterations iLQR's cost {} DDP's ({} vs {}); the paper's random start is not published, so the curves are comparable in shape, not value.",
                num(mean_alpha(&runs.ilqr)),
                num(mean_alpha(&runs.ddp)),
                iters,
                if ilqr_lower { "is below" } else { "is not below" },
                num(runs.ilqr.cost),
                num(runs.ddp.cost)
            ),
        });
        lr_panels.push(
            // Hybrid is DDP until its switch: drawn first, DDP over it, so that both show
            Panel::new(title, "iteration", "J", true)
                .with(Series::marked("Hybrid", cost_curve(&runs.hybrid)))
                .with(Series::marked("iLQR", cost_curve(&runs.ilqr)))
                .with(Series::marked("DDP", cost_curve(&runs.ddp))),
        );
        match name {
            "pendulum" => pend_ddp = Some((runs.ddp, settings)),
            "cartpole" => cart_ddp = Some((runs.ddp, settings)),
            _ => {}
        }
    }
    items.push(Item {
        id: "fig:correction_lr",
        title: "iLQR, DDP and Hybrid (DDP, then iLQR once DDP's step size falls below 0.3): cost against iteration".into(),
        settings: vec![
            format!("the runs of fig:cool_*; Hybrid: unregularized DDP with the paper's line search, switching to iLQR for good once an accepted a < {HYBRID_SWITCH}"),
        ],
        tables: vec![],
        figures: vec![Figure { suffix: String::new(), panels: lr_panels, cols: 2 }],
        paper: "switching to iLQR where DDP cools down improves convergence for the cart-pole, the pendulum and TP-2, and matches DDP on TP-1.".into(),
        agreement: "see the figure: Hybrid follows DDP until the switch and iLQR's behaviour after it.".into(),
    });
    for (id, run, paper_rows, title) in [
        ("tab:cost_pred_DDP_pen", pend_ddp, "iteration 0: J = 701.4661, dJ = -377.7732, J + dJ = 323.6929; 2: 149.8840, -51.4378, 98.4462; 5: 2.872408e5, -3.3685e5, -4.9609e4 (below 0).", "pendulum swing-up"),
        ("tab:cost_pred_DDP", cart_ddp, "iteration 0: J = 8.897408e5, dJ = -8.1926e5, J + dJ = 7.0481e4; 3: 6.011446e5, -9.3269e4, 5.0788e5; 5: 4.998068e5, -3.6467e7, -3.5968e7 (below 0).", "cart-pole swing-up"),
    ] {
        let Some((r, settings)) = run else { continue };
        let (t, below) = cost_table(&r);
        items.push(Item {
            id,
            title: format!("J, predicted dJ and J + dJ over unregularized DDP iterations ({title}); the cost is quadratic, so J + dJ < 0 is an impossible prediction"),
            settings,
            tables: vec![t],
            figures: vec![],
            paper: paper_rows.into(),
            agreement: format!(
                "DDP predicts J + dJ below the lower bound 0 at {below} of {} iterations here; the paper shows it at iteration 5 from its (unpublished) random start.",
                r.trace.len()
            ),
        });
    }
    Ok(items)
}
