//! `stagewise reproduce --quick` end to end, its determinism, and the closed-loop simulator.

use stagewise::closed_loop::{simulate, simulate_states, FeedbackPolicy};
use stagewise::Model;
use stagewise_problems::{Builtin, Instance};
use stagewise_report::{optimum, reproduce, success_rates, ReproduceOptions, Silent, ITEMS};
use std::path::{Path, PathBuf};

fn run_quick(dir: &Path, serial: bool) {
    let _ = std::fs::remove_dir_all(dir);
    let opts = ReproduceOptions {
        out: dir.to_path_buf(),
        only: None,
        quick: true,
        serial,
    };
    let items = reproduce(&opts, &Silent).expect("reproduce --quick");
    assert_eq!(items.len(), ITEMS.len());
}

fn csv_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "csv"))
        .collect();
    v.sort();
    v
}

#[test]
fn quick_run_writes_every_item_and_is_deterministic() {
    let base = std::env::temp_dir().join(format!("stagewise-reproduce-{}", std::process::id()));
    let (a, b) = (base.join("a"), base.join("b"));
    run_quick(&a, false);
    // every id produced its files
    for id in ITEMS {
        let slug = id.replace(':', "_");
        assert!(a.join(format!("{slug}.json")).is_file(), "{id}: no JSON");
        if id.starts_with("fig:") {
            for ext in ["svg", "png"] {
                let f = a.join(format!("{slug}.{ext}"));
                assert!(
                    std::fs::metadata(&f)
                        .map(|m| m.len() > 1000)
                        .unwrap_or(false),
                    "{id}: no {ext}"
                );
            }
            assert!(
                a.join(format!("{slug}-data.csv")).is_file(),
                "{id}: no figure data"
            );
        } else {
            assert!(a.join(format!("{slug}.csv")).is_file(), "{id}: no CSV");
        }
    }
    let md = std::fs::read_to_string(a.join("report.md")).unwrap();
    let html = std::fs::read_to_string(a.join("report.html")).unwrap();
    for id in ITEMS {
        assert!(md.contains(&format!("`{id}`")), "report.md lacks {id}");
        assert!(
            html.contains(&format!("<code>{id}</code>")),
            "report.html lacks {id}"
        );
    }
    assert!(html.matches("<svg").count() >= 10, "figures are inlined");
    // report.html is rendered from the Markdown: inline code and tables become HTML
    assert!(
        html.contains("<code>tab:iterations</code>"),
        "inline code rendered"
    );
    assert!(!html.contains("`tab:iterations`"), "no literal backticks");
    assert!(html.contains("<table>"));
    // long settings shared by several items are printed once and referred to
    assert!(md.contains("## Settings shared by several items"));
    assert!(md.contains("- S1 (above)"));
    // the paper's J* = 58.32139 for unregularized iLQR on Test Problem 3 (T=20)
    let tp3 = std::fs::read_to_string(a.join("tab_test_problem_3_results_alt.csv")).unwrap();
    let ilqr = tp3
        .lines()
        .find(|l| l.starts_with("iLQR,"))
        .expect("iLQR row");
    let cols: Vec<&str> = ilqr.split(',').collect();
    let j: f64 = cols[2].parse().unwrap();
    assert!((j - 58.32139).abs() < 1e-5, "J* = {j}");
    assert_eq!(cols[1], "6 / 10", "iterations to 7 digits / solver");
    assert_eq!(cols[3], "no", "no regularization needed");
    // same seeds, same bytes: the parallel run above against a serial one
    run_quick(&b, true);
    let fa = csv_files(&a);
    let fb = csv_files(&b);
    assert_eq!(fa.len(), fb.len());
    assert!(fa.len() >= 20);
    for (x, y) in fa.iter().zip(&fb) {
        // wall-clock times (tab_constrained-times.csv, tab_mpc-times.csv and the solve
        // times per tick of fig_mpc_times-data.csv) are the only non-reproducible output
        let name = x.file_name().unwrap().to_string_lossy().into_owned();
        if name.ends_with("-times.csv") || name == "fig_mpc_times-data.csv" {
            continue;
        }
        assert_eq!(
            std::fs::read(x).unwrap(),
            std::fs::read(y).unwrap(),
            "{} differs",
            x.display()
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn closed_loop_without_noise_reproduces_the_optimal_trajectory_exactly() {
    let opt = optimum("pendulum").unwrap();
    let b = Builtin::build("pendulum", &[]).unwrap();
    let Instance::Pendulum(p) = b.instance() else {
        unreachable!()
    };
    let policy = FeedbackPolicy {
        states: &opt.states,
        controls: &opt.controls,
        gains: &opt.ddp_gains,
    };
    let run = simulate(p, policy, |_, _| {}, &mut p.model().workspace()).unwrap();
    assert_eq!(run.states, opt.states);
    assert_eq!(run.controls, opt.controls);
    assert_eq!(run.cost, opt.cost);
    // a bad policy is an error naming what is wrong
    let short = FeedbackPolicy {
        gains: &opt.ddp_gains[1..],
        ..policy
    };
    let e = simulate(p, short, |_, _| {}, &mut p.model().workspace()).unwrap_err();
    assert!(e.to_string().contains("policy gains"), "{e}");
    // without the cost (the report's Monte Carlo runs): the same states to the bit, with
    // noise, on the pendulum and the cart-pole (substepped models, their own next_state)
    let noise = |t: usize, w: &mut [f64]| w[0] = 1e-3 * (t as f64).sin();
    let run = simulate(p, policy, noise, &mut p.model().workspace()).unwrap();
    let states = simulate_states(p, policy, noise, &mut p.model().workspace()).unwrap();
    assert_eq!((states.states, states.controls), (run.states, run.controls));
    assert!(states.cost.is_nan());
    let opt = optimum("cartpole").unwrap();
    let b = Builtin::build("cartpole", &[]).unwrap();
    let Instance::CartPole(p) = b.instance() else {
        unreachable!()
    };
    let policy = FeedbackPolicy {
        states: &opt.states,
        controls: &opt.controls,
        gains: &opt.ddp_gains,
    };
    let run = simulate(p, policy, noise, &mut p.model().workspace()).unwrap();
    let states = simulate_states(p, policy, noise, &mut p.model().workspace()).unwrap();
    assert_eq!(states.states, run.states);
}

#[test]
fn success_rate_does_not_increase_with_the_noise() {
    let opt = optimum("pendulum").unwrap();
    let sigmas = [0.0, 0.01, 0.03, 0.06, 0.1, 0.2];
    let rates = success_rates("pendulum", &opt, &opt.ddp_gains, &sigmas, 200, 7).unwrap();
    assert_eq!(rates[0], 1.0, "no noise: every run succeeds");
    for w in rates.windows(2) {
        assert!(w[1] <= w[0], "success rates {rates:?} increase");
    }
    assert!(
        rates[sigmas.len() - 1] < 0.5,
        "large noise fails: {rates:?}"
    );
    // the feedback beats the open loop
    let zero = vec![0.0; opt.ddp_gains.len()];
    let open = success_rates("pendulum", &opt, &zero, &sigmas[1..3], 200, 7).unwrap();
    assert!(
        open[0] < rates[1] || rates[1] == 1.0 && open[0] < 1.0,
        "{open:?} vs {rates:?}"
    );
}
