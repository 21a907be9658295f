//! `fig:feedback_comp`, `fig:cartpole_feedback_states`, `fig:pendulum_feedback_states`: the
//! neighbouring-extremal feedback `u = u* + K (x - x*)` under Gaussian state noise.

use super::{describe, robust, solve, Context};
use crate::item::num;
use crate::plot::{Figure, Panel, Series};
use crate::{Item, ReportError, Table};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;
use stagewise::closed_loop::{simulate_states, ClosedLoopRun, FeedbackPolicy};
use stagewise::{Differentiable, Method, Model, Problem, Solver};
use stagewise_problems::with_problem;
use stagewise_problems::Builtin;

/// The optimum and its gains: DDP's (the neighbouring-extremal feedback) and iLQR's.
pub struct Optimum {
    /// x*
    pub states: Vec<f64>,
    /// u*
    pub controls: Vec<f64>,
    /// DDP's K at the optimum
    pub ddp_gains: Vec<f64>,
    /// iLQR's K at the optimum
    pub ilqr_gains: Vec<f64>,
    /// J*
    pub cost: f64,
    /// the target state x_f
    pub target: Vec<f64>,
}

fn gains_at<M: Differentiable>(
    p: &Problem<M>,
    method: Method,
    u: &[f64],
) -> Result<Vec<f64>, ReportError> {
    let mut o = robust(method);
    o.regularization = stagewise::Regularization::None;
    let what = |e| ReportError::Solver("feedback gains".into(), e);
    let mut s = Solver::new(p, o, u).map_err(what)?;
    s.compute_derivatives().map_err(what)?;
    s.backward_pass().map_err(what)?;
    Ok(s.result().feedback)
}

/// Solves `name` by DDP from start 1 (gradient <= 1e-10) and computes both gains there.
pub fn optimum(name: &str) -> Result<Optimum, ReportError> {
    let b = Builtin::build(name, &[])?;
    let mut o = robust(Method::Ddp);
    o.stopping.gradient_tol = 1e-10;
    let u0 = b.start(1)?;
    let star = with_problem!(b, p => solve("feedback optimum", p, o, &u0))?;
    let ddp_gains = with_problem!(b, p => gains_at(p, Method::Ddp, &star.controls))?;
    let ilqr_gains = with_problem!(b, p => gains_at(p, Method::Ilqr, &star.controls))?;
    let target = match name {
        "pendulum" => vec![std::f64::consts::PI, 0.0],
        _ => vec![0.0; b.nx()],
    };
    Ok(Optimum {
        states: star.states,
        controls: star.controls,
        ddp_gains,
        ilqr_gains,
        cost: star.cost,
        target,
    })
}

fn run_one<M: Model>(
    p: &Problem<M>,
    policy: FeedbackPolicy<'_>,
    sigma: f64,
    seed: u64,
) -> Result<ClosedLoopRun, ReportError> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma.max(0.0)).map_err(|e| ReportError::Plot(e.to_string()))?;
    let mut ws = p.model().workspace();
    simulate_states(
        p,
        policy,
        |_, w| {
            if sigma > 0.0 {
                for wi in w.iter_mut() {
                    *wi = normal.sample(&mut rng);
                }
            }
        },
        &mut ws,
    )
    .map_err(|e| ReportError::Model("closed loop".into(), e))
}

/// Seed of run `i` at noise level `l`.
fn seed(base: u64, l: usize, i: usize) -> u64 {
    base.wrapping_mul(1_000_003)
        .wrapping_add((l as u64) << 32)
        .wrapping_add(i as u64)
}

/// Success rates (final-state error below 0.1) of `gains` at each noise level, `runs` seeded
/// simulations per level, in parallel across cores (deterministic: each run has its own seed).
pub fn success_rates(
    name: &str,
    opt: &Optimum,
    gains: &[f64],
    sigmas: &[f64],
    runs: usize,
    base_seed: u64,
) -> Result<Vec<f64>, ReportError> {
    let b = Builtin::build(name, &[])?;
    let policy = FeedbackPolicy {
        states: &opt.states,
        controls: &opt.controls,
        gains,
    };
    let mut rates = Vec::new();
    for (l, &sigma) in sigmas.iter().enumerate() {
        let ok: Result<Vec<bool>, ReportError> = (0..runs)
            .into_par_iter()
            .map(|i| {
                // a run whose state leaves the finite numbers has failed
                match with_problem!(b, p => run_one(p, policy, sigma, seed(base_seed, l, i))) {
                    Ok(r) => Ok(r.succeeded(&opt.target, 0.1)),
                    Err(ReportError::Model(..)) => Ok(false),
                    Err(e) => Err(e),
                }
            })
            .collect();
        let ok = ok?;
        rates.push(ok.iter().filter(|s| **s).count() as f64 / runs as f64);
    }
    Ok(rates)
}

fn state_bands(
    name: &str,
    opt: &Optimum,
    sigma: f64,
    runs: usize,
    base_seed: u64,
) -> Result<(Vec<f64>, Vec<f64>, usize, usize), ReportError> {
    let b = Builtin::build(name, &[])?;
    let policy = FeedbackPolicy {
        states: &opt.states,
        controls: &opt.controls,
        gains: &opt.ddp_gains,
    };
    let all: Result<Vec<Vec<f64>>, ReportError> = (0..runs)
        .into_par_iter()
        .map(|i| {
            Ok(with_problem!(b, p => run_one(p, policy, sigma, seed(base_seed, 99, i)))?.states)
        })
        .collect();
    let all = all?;
    let len = all[0].len();
    let mean: Vec<f64> = (0..len)
        .map(|k| all.iter().map(|s| s[k]).sum::<f64>() / runs as f64)
        .collect();
    let std: Vec<f64> = (0..len)
        .map(|k| {
            (all.iter().map(|s| (s[k] - mean[k]).powi(2)).sum::<f64>() / (runs.max(2) - 1) as f64)
                .sqrt()
        })
        .collect();
    Ok((mean, std, b.nx(), b.horizon()))
}

pub(crate) fn run(ctx: &Context<'_>) -> Result<Vec<Item>, ReportError> {
    ctx.progress.step("fig:feedback_comp (Monte Carlo)");
    let sigmas = [0.0, 0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.075, 0.1];
    let runs = if ctx.quick { 100 } else { 1000 };
    let band_runs = if ctx.quick { 20 } else { 100 };
    // a closed loop of MPC solves at every step, beyond the paper's figure: fewer runs. 40
    // (2.5% resolution; 100 before) took this item from 249 to about 130 s of the full run
    // (2 cores), where the RTI loops were four fifths of it (perf)
    let mpc_runs = if ctx.quick { 20 } else { 40 };
    let base = 2026;
    let mut panels = Vec::new();
    let mut t = Table::new(
        "",
        &[
            "problem",
            "sigma",
            "DDP feedback",
            "iLQR feedback",
            "open loop",
            "MPC (RTI)",
        ],
    );
    let mut optima = Vec::new();
    let mut perfect_to = Vec::new();
    for (name, title) in [
        ("pendulum", "Pendulum swing-up"),
        ("cartpole", "Cart-pole swing-up"),
    ] {
        let opt = optimum(name)?;
        let zero = vec![0.0; opt.ddp_gains.len()];
        let ddp = success_rates(name, &opt, &opt.ddp_gains, &sigmas, runs, base)?;
        let ilqr = success_rates(name, &opt, &opt.ilqr_gains, &sigmas, runs, base)?;
        let open = success_rates(name, &opt, &zero, &sigmas, runs, base)?;
        let mpc = super::mpc::success_rates(name, &opt.controls, &sigmas, mpc_runs, |l, i| {
            seed(base, l, i)
        })?;
        for (k, s) in sigmas.iter().enumerate() {
            t.row(vec![
                name.into(),
                num(*s),
                num(ddp[k]),
                num(ilqr[k]),
                num(open[k]),
                num(mpc[k]),
            ]);
        }
        let last_perfect = sigmas
            .iter()
            .zip(&ddp)
            .filter(|(_, r)| **r >= 1.0)
            .map(|(s, _)| *s)
            .fold(0.0, f64::max);
        perfect_to.push((name, last_perfect));
        let pts = |r: &[f64]| {
            sigmas
                .iter()
                .copied()
                .zip(r.iter().copied())
                .collect::<Vec<_>>()
        };
        panels.push(
            Panel::new(title, "noise standard deviation", "success rate", false)
                .with(Series::marked("DDP feedback", pts(&ddp)))
                .with(Series::marked("iLQR feedback", pts(&ilqr)))
                .with(Series::marked("open loop", pts(&open)))
                .with(Series::marked("MPC (RTI)", pts(&mpc)))
                .with_paper_mark("perfect to 0.01", 0.01),
        );
        optima.push((name, opt));
    }
    let mut items = vec![Item {
        id: "fig:feedback_comp",
        title: "Success rate (||x_T - x_f|| < 0.1) of the feedback u = u* + K (x - x*) under Gaussian state noise".into(),
        settings: vec![
            format!("optimum: DDP from start 1 ({}), gradient <= 1e-10; K of a DDP (and an iLQR) backward sweep at the optimum, unregularized", describe(&robust(Method::Ddp))),
            format!("plant x_(t+1) = f(x_t, u_t) + w_t, w_t ~ N(0, sigma^2 I) each control step; {runs} simulations per level, seeds derived from {base}"),
            format!("beyond the paper, MPC (RTI): DDP re-solved at every step over the stages left (shrinking horizon), one real-time iteration per tick from the last solution shifted, the measured state as its initial gap; {mpc_runs} simulations per level, the first {mpc_runs} seeds of each level"),
        ],
        tables: vec![t],
        figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
        paper: "the first-order optimal feedback stabilizes both systems perfectly up to a noise standard deviation of 0.01, then the success rate decays (1000 simulations per level).".into(),
        agreement: format!(
            "DDP feedback succeeds in every run up to sigma = {} (pendulum) and {} (cart-pole).",
            num(perfect_to[0].1),
            num(perfect_to[1].1)
        ),
    }];
    ctx.progress.step("fig:*_feedback_states (state bands)");
    for (name, opt) in &optima {
        let (mean, std, nx, horizon) = state_bands(name, opt, 0.02, band_runs, base)?;
        let labels: &[&str] = if *name == "pendulum" {
            &["theta", "theta dot"]
        } else {
            &[
                "x (cart position)",
                "x dot",
                "theta (pole angle)",
                "theta dot",
            ]
        };
        let mut panels = Vec::new();
        for (i, label) in labels.iter().enumerate().take(nx) {
            let x: Vec<f64> = (0..=horizon).map(|k| k as f64).collect();
            let m: Vec<f64> = (0..=horizon).map(|k| mean[k * nx + i]).collect();
            let lo: Vec<f64> = (0..=horizon)
                .map(|k| mean[k * nx + i] - 3.0 * std[k * nx + i])
                .collect();
            let hi: Vec<f64> = (0..=horizon)
                .map(|k| mean[k * nx + i] + 3.0 * std[k * nx + i])
                .collect();
            let nominal: Vec<(f64, f64)> = (0..=horizon)
                .map(|k| (k as f64, opt.states[k * nx + i]))
                .collect();
            panels.push(
                Panel::new(*label, "stage t", label, false)
                    .with(Series::band("mean +- 3 sigma", &x, &lo, &hi))
                    .with(Series::line("mean", x.iter().copied().zip(m).collect()))
                    .with(Series::line("optimal x*", nominal)),
            );
        }
        let final_spread: Vec<String> = (0..nx).map(|i| num(3.0 * std[horizon * nx + i])).collect();
        let mut tab = Table::new("", &["state", "3 sigma at T"]);
        for (i, label) in labels.iter().enumerate().take(nx) {
            tab.row(vec![label.to_string(), final_spread[i].clone()]);
        }
        let (id, title, paper) = if *name == "pendulum" {
            ("fig:pendulum_feedback_states", "Pendulum", "mean and 3-sigma bound of theta and theta dot over 100 trajectories at sigma = 0.02.")
        } else {
            (
                "fig:cartpole_feedback_states",
                "Cart-pole",
                "mean and 3-sigma bound of the four states over 100 trajectories at sigma = 0.02.",
            )
        };
        items.push(Item {
            id,
            title: format!("{title}: states under the DDP feedback with noise sigma = 0.02, mean and 3-sigma band over {band_runs} runs"),
            settings: vec![format!("as fig:feedback_comp; {band_runs} runs at sigma = 0.02, seeds derived from {base}")],
            tables: vec![tab],
            figures: vec![Figure { suffix: String::new(), panels, cols: 2 }],
            paper: paper.into(),
            agreement: format!("the band stays around the optimal trajectory x* (J* = {}) and ends with the 3-sigma spreads in the table.", num(opt.cost)),
        });
    }
    Ok(items)
}
