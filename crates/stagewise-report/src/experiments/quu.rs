//! `fig:Quu_pd`: Q_uu along the horizon at the first iteration, iLQR vs DDP.

use super::{describe, paper, Context};
use crate::item::num;
use crate::plot::{Figure, Panel, Series};
use crate::{Item, ReportError, Table};
use stagewise::{Differentiable, Method, Options, Problem, Solver};
use stagewise_problems::with_problem;
use stagewise_problems::Builtin;

/// Q_uu (nu = 1) per stage and dJ(1) after the first backward sweep.
fn first_sweep<M: Differentiable>(
    p: &Problem<M>,
    o: Options,
    u0: &[f64],
) -> Result<(Vec<f64>, f64, usize), ReportError> {
    let mut o = o;
    o.quu_profile_iteration = Some(0);
    let what = |e| ReportError::Solver("fig:Quu_pd".into(), e);
    let mut s = Solver::new(p, o, u0).map_err(what)?;
    s.compute_derivatives().map_err(what)?;
    s.backward_pass().map_err(what)?;
    let r = s.result();
    let profile = r.quu_profile.unwrap_or_default();
    let not_pd = profile.iter().filter(|v| **v <= 0.0).count();
    Ok((profile, s.expected_change(1.0), not_pd))
}

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress
        .step("fig:Quu_pd (first-iteration Q_uu, four problems)");
    let seed = 1;
    let cases = [
        ("cartpole", "Cart-pole swing-up", "3.0172e7", "-5.5692e5"),
        ("pendulum", "Pendulum swing-up", "-224.0154", "-272.9982"),
        ("tp1", "Test Problem-1", "-4.2010e7", "-4.3949e7"),
        ("tp2", "Test Problem-2", "-120.19", "-403.24"),
    ];
    let mut t = Table::new(
        "",
        &[
            "problem",
            "dJ iLQR",
            "dJ DDP",
            "stages Q_uu <= 0 iLQR",
            "stages Q_uu <= 0 DDP",
            "paper dJ iLQR",
            "paper dJ DDP",
        ],
    );
    let mut panels = Vec::new();
    let mut scales = Vec::new();
    let mut ddp_indefinite = 0;
    let mut ilqr_pd = 0;
    let o_ilqr = paper(Method::Ilqr, 1);
    let o_ddp = paper(Method::Ddp, 1);
    for (name, title, paper_ddp, paper_ilqr) in cases {
        let b = Builtin::build(name, &[])?;
        let u0 = b.random_start(seed);
        let (qi, di, ni) = with_problem!(b, p => first_sweep(p, o_ilqr, &u0))?;
        let (qd, dd, nd) = with_problem!(b, p => first_sweep(p, o_ddp, &u0))?;
        if nd > 0 {
            ddp_indefinite += 1;
        }
        if ni == 0 {
            ilqr_pd += 1;
        }
        t.row(vec![
            name.into(),
            num(di),
            num(dd),
            ni.to_string(),
            nd.to_string(),
            paper_ilqr.into(),
            paper_ddp.into(),
        ]);
        // the last stage (where Q_f enters, 300 on the cart-pole and 1e6 on TP-1) is given
        // in the title, not drawn: it would flatten the sign changes the figure shows
        let last = qi.len() - 1;
        // sign(Q_uu) log10(1 + |Q_uu|/c), c the median |Q_uu| of the panel: the sign
        // changes stay visible next to values a thousand times larger (TP-1's last stages)
        let mut mags: Vec<f64> = qi[..last]
            .iter()
            .chain(&qd[..last])
            .map(|v| v.abs())
            .filter(|v| *v > 0.0)
            .collect();
        mags.sort_by(f64::total_cmp);
        let c = mags.get(mags.len() / 2).copied().unwrap_or(1.0);
        let symlog = |v: f64| v.signum() * (v.abs() / c).ln_1p() / std::f64::consts::LN_10;
        let pts = |q: &[f64]| {
            q[..last]
                .iter()
                .enumerate()
                .map(|(k, v)| (k as f64, symlog(*v)))
                .collect::<Vec<_>>()
        };
        scales.push(format!("{title}: c = {}", num(c)));
        panels.push(
            Panel::new(
                format!(
                    "{title} (Q_uu at T-1: iLQR {}, DDP {})",
                    num(qi[last]),
                    num(qd[last]),
                ),
                "stage t (T-1, where Q_f enters, in the title)",
                "Q_uu, signed log scale",
                false,
            )
            .with(Series::line("iLQR", pts(&qi)))
            .with(Series::line("DDP", pts(&qd)))
            .with(Series::line(
                "zero",
                vec![(0.0, 0.0), ((last.max(1) - 1) as f64, 0.0)],
            )),
        );
    }
    Ok(vec![Item {
        id: "fig:Quu_pd",
        title: "Q_uu along the horizon at the first iteration from a random start, iLQR vs DDP, with the predicted dJ".into(),
        settings: vec![
            format!("start: N(0,1) controls, seed {seed}; one backward sweep, unregularized"),
            format!(
                "the y axis is y = sign(Q_uu) log10(1 + |Q_uu| / c), c the median |Q_uu| of the panel: 0 at Q_uu = 0, about log10 of the magnitude above c, so the sign changes stay visible beside values a thousand times larger ({})",
                scales.join("; ")
            ),
            format!("iLQR: {}", describe(&o_ilqr)),
            format!("DDP: {}", describe(&o_ddp)),
        ],
        tables: vec![t],
        figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
        paper: "Q_uu stays positive for iLQR and turns negative at some stages for DDP; dJ_DDP = 3.0172e7 vs dJ_iLQR = -5.5692e5 (cart-pole), -224.0154 vs -272.9982 (pendulum), -4.2010e7 vs -4.3949e7 (TP-1), -120.19 vs -403.24 (TP-2).".into(),
        agreement: format!(
            "iLQR's Q_uu is positive at every stage of {ilqr_pd} of 4 problems and DDP's is not positive at some stages in {ddp_indefinite} of 4 (the paper: iLQR always positive, DDP negative at some stages). Where iLQR's Q_uu is not positive (TP-2), the cause is the cost integrated on the substeps: c_t(x_0, u) = sum h l(x_k(u), u) depends on u through the nonlinear substep states, so its c_uu carries dynamics curvature and Assumption 2 (c_uu > 0) fails; with --set cost_rule=control it holds. The dJ values differ because the paper's random starts are not published (ours are seeded)."
        ),
    }])
}
