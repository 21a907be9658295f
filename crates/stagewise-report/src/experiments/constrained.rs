//! `tab:constrained` and `fig:constrained` (beyond the paper): the constrained problems of
//! issue 14 by every method, with the control limits in the stage QP (`box`) and in the
//! augmented Lagrangian (`al`); the limited against the unlimited swing-up controls, and the
//! unicycle's path between its obstacles.

use super::{defaults, describe, Context};
use crate::item::num;
use crate::plot::{Figure, Panel, Series};
use crate::{Item, ReportError, Table};
use stagewise::{BoundsTreatment, Method, NoObserver, SolveResult};
use stagewise_problems::{unicycle, Builtin};
use std::time::Instant;

fn build(name: &str, kv: &[(&str, &str)]) -> Result<Builtin, ReportError> {
    let set: Vec<(String, String)> = kv
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Ok(Builtin::build(name, &set)?)
}

/// A problem, its parameters and its label.
type Case = (
    &'static str,
    &'static [(&'static str, &'static str)],
    &'static str,
);

/// A constrained solve from start 1 with `method`'s defaults; and its wall time.
fn run_one(
    b: &Builtin,
    method: Method,
    treatment: BoundsTreatment,
) -> Result<(SolveResult, f64), ReportError> {
    let u0 = b.start(1)?;
    let mut o = defaults(method);
    o.constraints.bounds = treatment;
    let what = format!("tab:constrained {} {}", b.name(), method.name());
    let start = Instant::now();
    let r = b
        .solve(o, &u0, &mut NoObserver)
        .map_err(|e| ReportError::Solver(what, e))?;
    Ok((r, start.elapsed().as_secs_f64()))
}

/// `(t, u_t[i])` over the stages, as a step-like line at the stage starts.
fn control_curve(controls: &[f64], nu: usize, i: usize, dt: f64) -> Vec<(f64, f64)> {
    controls
        .chunks(nu)
        .enumerate()
        .map(|(t, u)| (t as f64 * dt, u[i]))
        .collect()
}

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress
        .step("tab:constrained (constrained problems, both treatments)");
    let all: [Case; 4] = [
        ("pendulum", &[("u_max", "4")], "pendulum, |u| <= 4"),
        ("cartpole", &[("u_max", "20")], "cartpole, |u| <= 20"),
        ("pendulum-reach", &[], "pendulum-reach"),
        ("unicycle-obstacles", &[], "unicycle-obstacles"),
    ];
    // the cart-pole's twelve solves take about 15 s: the quick run leaves them out
    let cases = all
        .into_iter()
        .filter(|(name, _, _)| !ctx.quick || *name != "cartpole");
    let mut t = Table::new(
        "",
        &[
            "problem",
            "limits",
            "method",
            "status",
            "inner iterations",
            "outer iterations",
            "J",
            "max violation",
        ],
    );
    // wall-clock times are not reproducible: their own table (not compared across runs)
    let mut times = Table::new("times", &["problem", "limits", "method", "time [s]"]);
    let (mut runs, mut converged, mut spread) = (0, 0, Vec::new());
    let mut unicycle_path = None;
    for (name, kv, label) in cases {
        let b = build(name, kv)?;
        let mut costs = Vec::new();
        for treatment in [
            BoundsTreatment::StageQp,
            BoundsTreatment::AugmentedLagrangian,
        ] {
            let limits = treatment.name();
            for m in Method::ALL {
                let (r, seconds) = run_one(&b, m, treatment)?;
                runs += 1;
                converged += usize::from(r.status.converged());
                costs.push(r.cost);
                t.row(vec![
                    label.into(),
                    limits.into(),
                    m.name().into(),
                    r.status.name().into(),
                    r.iterations.to_string(),
                    r.outer_iterations().to_string(),
                    format!("{:.10}", r.cost),
                    format!("{:.1e}", r.max_violation()),
                ]);
                times.row(vec![
                    label.into(),
                    limits.into(),
                    m.name().into(),
                    format!("{seconds:.3}"),
                ]);
                if name == "unicycle-obstacles" && m == Method::Ddp && limits == "box" {
                    unicycle_path = Some(r.states.clone());
                }
            }
        }
        let lo = costs.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = costs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        spread.push(format!("{label} {:.1e}", (hi - lo) / lo.abs()));
    }
    ctx.progress
        .step("fig:constrained (limited controls, unicycle path)");
    let mut panels = Vec::new();
    let mut peaks = Vec::new();
    for (name, umax, title) in [
        ("pendulum", "4", "Pendulum torque"),
        ("cartpole", "20", "Cart-pole force"),
    ] {
        let free = build(name, &[])?;
        let limited = build(name, &[("u_max", umax)])?;
        let (rf, _) = run_one(&free, Method::Ddp, BoundsTreatment::StageQp)?;
        let (rl, _) = run_one(&limited, Method::Ddp, BoundsTreatment::StageQp)?;
        let dt: f64 = free.params().real("Dt");
        let v: f64 = umax.parse().expect("a number");
        let horizon = free.horizon() as f64 * dt;
        let peak = |u: &[f64]| u.iter().fold(0.0f64, |a, v| a.max(v.abs()));
        peaks.push(format!(
            "{name}: peak |u| {} without the limit, {} with |u| <= {umax}",
            num(peak(&rf.controls)),
            num(peak(&rl.controls))
        ));
        // the limits first, so that the limited controls are drawn over them
        panels.push(
            Panel::new(title, "t [s]", "u", false)
                .with(Series::line(
                    format!("limit |u| = {umax}"),
                    vec![
                        (0.0, v),
                        (horizon, v),
                        (f64::NAN, 0.0),
                        (0.0, -v),
                        (horizon, -v),
                    ],
                ))
                .with(Series::line(
                    "no limit (DDP)",
                    control_curve(&rf.controls, 1, 0, dt),
                ))
                .with(Series::line(
                    format!("|u| <= {umax} (DDP, box QP)"),
                    control_curve(&rl.controls, 1, 0, dt),
                )),
        );
    }
    let path = match unicycle_path {
        Some(p) => p,
        None => {
            let b = build("unicycle-obstacles", &[])?;
            run_one(&b, Method::Ddp, BoundsTreatment::StageQp)?
                .0
                .states
                .to_vec()
        }
    };
    let mut panel = Panel::new("Unicycle between two obstacles", "p_x", "p_y", false)
        .with_equal_aspect()
        .with(Series::marked(
            "path (DDP)",
            path.chunks(3).map(|x| (x[0], x[1])).collect(),
        ));
    // on which side of each obstacle the path passes: p_y at the state nearest to c_x
    let mut sides = Vec::new();
    for (k, (cx, cy, _)) in unicycle::OBSTACLES.iter().enumerate() {
        let near = path
            .chunks(3)
            .min_by(|a, b| (a[0] - cx).abs().total_cmp(&(b[0] - cx).abs()))
            .expect("a path");
        sides.push(format!(
            "{} obstacle {} (p_y = {} at p_x = {})",
            if near[1] < *cy { "below" } else { "above" },
            k + 1,
            num(near[1]),
            num(near[0])
        ));
    }
    for (k, (cx, cy, r)) in unicycle::OBSTACLES.iter().enumerate() {
        let circle = (0..=96)
            .map(|i| {
                let a = i as f64 / 96.0 * std::f64::consts::TAU;
                (cx + r * a.cos(), cy + r * a.sin())
            })
            .collect();
        panel = panel.with(Series::line(format!("obstacle {}", k + 1), circle));
    }
    panels.push(panel);
    Ok(vec![Item {
        id: "tab:constrained",
        title: "Beyond the paper: constrained problems by every method, limits in the stage QP (box) or the augmented Lagrangian (al)".into(),
        settings: vec![
            format!("inner solves: {}", describe(&defaults(Method::Ddp))),
            "augmented Lagrangian (stagewise::solve): violation <= 1e-6, stationarity <= 1e-6 max(1, |J|), penalty 1, x10 when the violation falls by less than 4x, at most 1e8, at most 50 outer iterations; start u = 0".into(),
            "pendulum-reach: the pendulum's running cost, x_T = (pi, 0) as an equality, |u| <= 5; unicycle-obstacles: x_T = (3, 0, 0), |v| <= 1.5, |omega| <= 3, two circular obstacles of radius 0.4 at (1, 0.2) and (2, -0.2)".into(),
            "IPOPT (tools/reference_ipopt.py) on the same discrete problems: pendulum |u| <= 4 J* = 108.510723713911, pendulum-reach 106.336985356120, unicycle-obstacles 1.641774511789".into(),
        ],
        tables: vec![t, times],
        figures: vec![],
        paper: "not in the paper (its problems are unconstrained).".into(),
        agreement: format!(
            "{converged} of {runs} runs converge; largest relative spread of J over methods and treatments: {}.",
            spread.join(", ")
        ),
    },
    Item {
        id: "fig:constrained",
        title: "Beyond the paper: limited and unlimited swing-up controls, and the unicycle's path".into(),
        settings: vec!["DDP with the default options; limits in the stage QP".into()],
        tables: vec![],
        // two columns: three in a row made a figure 2280 px wide whose text a page shrinks
        figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
        paper: "not in the paper.".into(),
        agreement: format!(
            "{}; the unicycle's path passes {}.",
            peaks.join("; "),
            sides.join(" and ")
        ),
    }])
}
