//! `fig:alpha_comp_SN`: the state perturbation along the horizon for several step sizes: the
//! true nonlinear difference, one-step local linear and quadratic models, and the Stagewise
//! Newton linear propagation.

use super::{describe, Context};
use crate::item::num;
use crate::plot::{Figure, Panel, Series};
use crate::{Item, ReportError, Table};
use stagewise::{
    Differentiable, DynamicsHessian, Method, Problem, Regularization, Solver, StageDerivatives,
};
use stagewise_problems::{Builtin, Instance};

struct Curves {
    truth: Vec<f64>,
    linear: Vec<f64>,
    quadratic: Vec<f64>,
    sn: Vec<f64>,
}

/// For the SN step at `u0` scaled by `a`: δθ_t by the four models.
fn curves<M: Differentiable>(
    p: &Problem<M>,
    u0: &[f64],
    alpha: f64,
) -> Result<Curves, ReportError> {
    let (nx, nu, horizon) = (p.nx(), p.nu(), p.horizon());
    let mut o = Method::StagewiseNewton.options();
    o.regularization = Regularization::LevenbergMarquardt {
        initial: 0.0,
        min: 1e-6,
        max: 1e10,
        factor: 1.6,
    };
    let what = |e| ReportError::Solver("fig:alpha_comp_SN".into(), e);
    let mut s = Solver::new(p, o, u0).map_err(what)?;
    s.compute_derivatives().map_err(what)?;
    s.backward_pass().map_err(what)?;
    let xbar = s.states().to_vec();
    // SN forward pass: du = a k + K dx̂, dx̂' = f_x dx̂ + f_u du
    let mut dxh = vec![0.0; nx];
    let mut du_all = vec![0.0; horizon * nu];
    let mut sn = vec![0.0];
    let mut kk = vec![0.0; nu * nx];
    for t in 0..horizon {
        let d = s.stage_derivatives(t);
        let k = s.feedforward(t);
        s.feedback_into(t, &mut kk);
        let mut du = vec![0.0; nu];
        for i in 0..nu {
            du[i] = alpha * k[i] + (0..nx).map(|j| kk[i + j * nu] * dxh[j]).sum::<f64>();
        }
        let next: Vec<f64> = (0..nx)
            .map(|i| {
                (0..nx).map(|j| d.fx()[(i, j)] * dxh[j]).sum::<f64>()
                    + (0..nu).map(|j| d.fu()[(i, j)] * du[j]).sum::<f64>()
            })
            .collect();
        dxh = next;
        sn.push(dxh[0]);
        du_all[t * nu..(t + 1) * nu].copy_from_slice(&du);
    }
    // the true perturbation of those controls, and one-step models from the true perturbation
    let u_new: Vec<f64> = u0.iter().zip(&du_all).map(|(a, b)| a + b).collect();
    let roll = p
        .rollout(&u_new)
        .map_err(|e| ReportError::Model("fig:alpha_comp_SN".into(), e))?;
    let model = p.model();
    let mut ws = model.workspace();
    let mut truth = vec![0.0];
    let mut linear = vec![0.0];
    let mut quadratic = vec![0.0];
    let mut d = StageDerivatives::zeros(nx, nu);
    let mut h = DynamicsHessian::zeros(nx, nu);
    for t in 0..horizon {
        let x = &xbar[t * nx..(t + 1) * nx];
        let u = &u0[t * nu..(t + 1) * nu];
        let dx: Vec<f64> = (0..nx).map(|i| roll.states[t * nx + i] - x[i]).collect();
        let du = &du_all[t * nu..(t + 1) * nu];
        d.clear();
        model.derivatives(t, x, u, &mut d, &mut ws);
        let lin0: f64 = (0..nx).map(|j| d.fx()[(0, j)] * dx[j]).sum::<f64>()
            + (0..nu).map(|j| d.fu()[(0, j)] * du[j]).sum::<f64>();
        // second-order term of component 0: the Hessian of e_0' f
        h.clear();
        let mut e0 = vec![0.0; nx];
        e0[0] = 1.0;
        model.dynamics_hessian(t, x, u, &e0, &mut h, &mut ws);
        let mut q = 0.0;
        for i in 0..nx {
            for j in 0..nx {
                q += 0.5 * dx[i] * h.xx()[(i, j)] * dx[j];
            }
            for j in 0..nu {
                q += du[j] * h.ux()[(j, i)] * dx[i];
            }
        }
        for i in 0..nu {
            for j in 0..nu {
                q += 0.5 * du[i] * h.uu()[(i, j)] * du[j];
            }
        }
        truth.push(roll.states[(t + 1) * nx] - xbar[(t + 1) * nx]);
        linear.push(lin0);
        quadratic.push(lin0 + q);
    }
    Ok(Curves {
        truth,
        linear,
        quadratic,
        sn,
    })
}

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress
        .step("fig:alpha_comp_SN (pendulum forward-pass models)");
    let b = Builtin::build("pendulum", &[])?;
    let Instance::Pendulum(p) = b.instance() else {
        unreachable!("pendulum")
    };
    let seed = 1;
    let u0 = b.random_start(seed);
    let mut panels = Vec::new();
    let mut t = Table::new(
        "",
        &[
            "a",
            "max |true|",
            "max |true - linear|",
            "max |true - quadratic|",
            "max |true - SN|",
        ],
    );
    // per step size: the closest model, and the SN propagation's error
    let mut closest = Vec::new();
    let mut sn_err = Vec::new();
    for alpha in [1.0, 0.1, 0.05, 0.01] {
        let c = curves(p, &u0, alpha)?;
        let pts = |v: &[f64]| {
            v.iter()
                .enumerate()
                .map(|(k, y)| (k as f64, *y))
                .collect::<Vec<_>>()
        };
        let maxdiff = |v: &[f64]| {
            v.iter()
                .zip(&c.truth)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        let errs = [
            ("local linear", maxdiff(&c.linear)),
            ("local quadratic", maxdiff(&c.quadratic)),
            ("SN", maxdiff(&c.sn)),
        ];
        let best = errs
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or("none", |e| e.0);
        closest.push(format!("{best} at a = {alpha}"));
        sn_err.push((alpha, errs[2].1));
        t.row(vec![
            num(alpha),
            num(c.truth.iter().fold(0.0f64, |a, v| a.max(v.abs()))),
            num(errs[0].1),
            num(errs[1].1),
            num(errs[2].1),
        ]);
        panels.push(
            Panel::new(format!("a = {alpha}"), "stage t", "delta theta", false)
                .with(Series::line("true (nonlinear)", pts(&c.truth)))
                .with(Series::line("local linear", pts(&c.linear)))
                .with(Series::line("local quadratic", pts(&c.quadratic)))
                .with(Series::line("SN linear propagation", pts(&c.sn))),
        );
    }
    Ok(vec![Item {
        id: "fig:alpha_comp_SN",
        title: "Pendulum: the state perturbation delta theta of the Stagewise-Newton step for a = 1, 0.1, 0.05, 0.01".into(),
        settings: vec![
            format!("nominal: N(0,1) controls, seed {seed}; step: one SN backward sweep ({})", describe(&Method::StagewiseNewton.options())),
            "controls du_t = a k_t + K_t dx̂_t of the SN forward pass; true: x_t(u + du) - x̄_t; local linear: f_x dx_t + f_u du_t and local quadratic: the same plus 1/2 dz' f_zz dz, both from the true dx_t; SN: the accumulated linear propagation dx̂".into(),
        ],
        tables: vec![t],
        figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
        paper: "the linear propagation of SN departs from the true perturbation as a grows, which slows SN relative to DDP's full nonlinear forward pass (Liao & Shoemaker's Mixed method).".into(),
        agreement: {
            // sn_err is in decreasing a
            let grows = sn_err.windows(2).all(|w| w[0].1 >= w[1].1);
            format!(
                "the table gives the largest deviation of each model from the true perturbation per step size; the closest: {}; the SN propagation's error {} with a ({}).",
                closest.join(", "),
                if grows { "grows" } else { "does not grow monotonically" },
                sn_err
                    .iter()
                    .map(|(a, e)| format!("{} at a = {a}", num(*e)))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        },
    }])
}
