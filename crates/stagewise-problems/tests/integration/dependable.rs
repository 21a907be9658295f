//! Issue 13, a dependable engine: every method converges on every built-in problem with the
//! default options, statuses tell the truth, numerical trouble is a status, bad input is a
//! typed error. Each failure the issue lists is a regression test here.

use stagewise::derivatives::{check_derivatives, AdModel};
use stagewise::{
    solve, Differentiable, LineSearch, Method, NoObserver, Options, Problem, Regularization,
    SolveResult, SolverError, Status, StepSolver,
};
use stagewise_problems::{Builtin, ParamError, Visitor};

fn set(kv: &[(&str, &str)]) -> Vec<(String, String)> {
    kv.iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

struct Run {
    options: Options,
    controls: Vec<f64>,
}

impl Visitor for Run {
    type Output = Result<SolveResult, SolverError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        solve(p, self.options, &self.controls, &mut NoObserver)
    }
}

fn run(b: &Builtin, options: Options, controls: Vec<f64>) -> SolveResult {
    b.visit(Run { options, controls })
        .expect("a solve returns a result")
}

/// `max_t |dJ/du_t|` by central differences of the true cost (step 1e-6), independent of
/// the solver.
struct FdGradient(Vec<f64>);
impl Visitor for FdGradient {
    type Output = f64;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> f64 {
        let u = self.0;
        (0..u.len())
            .map(|i| {
                let (mut a, mut b) = (u.clone(), u.clone());
                a[i] += 1e-6;
                b[i] -= 1e-6;
                (p.rollout(&a).unwrap().cost - p.rollout(&b).unwrap().cost) / 2e-6
            })
            .fold(0.0, |m: f64, g| m.max(g.abs()))
    }
}

/// The convergence table of the README and the report: (problem, overrides, the iteration
/// counts of ilqr, ddp, sn, mixed, sqp, hybrid measured with the default options from start
/// 1, asserted as upper bounds with 10% margin). Test Problem 1 runs with dt = 1e-4 (100
/// substeps instead of 1000) to keep the suite fast; its full-size counts are in the README.
type Row = (
    &'static str,
    &'static [(&'static str, &'static str)],
    [usize; 6],
);
const TABLE: &[Row] = &[
    ("pendulum", &[], [275, 37, 223, 50, 227, 37]),
    (
        "pendulum",
        &[("cost_rule", "control")],
        [265, 36, 217, 60, 220, 36],
    ),
    ("cartpole", &[], [471, 252, 501, 347, 540, 497]),
    (
        "cartpole",
        &[("cost_rule", "control")],
        [468, 210, 480, 234, 484, 484],
    ),
    ("tp1", &[("dt", "1e-4")], [26, 11, 67, 63, 53, 11]),
    ("tp2", &[], [17, 7, 7, 7, 7, 7]),
    ("tp2", &[("cost_rule", "control")], [21, 6, 7, 6, 7, 6]),
    ("tp3", &[], [8, 8, 8, 8, 8, 8]),
    ("tp3-t20", &[], [10, 8, 8, 8, 8, 8]),
    ("tp4", &[], [4, 4, 4, 4, 4, 4]),
];

// Every method converges from start 1 with the default options, to DDP's optimum within
// 1e-9 relative, with a gradient that central differences of the true cost confirm; for Test
// Problems 3 and 4 the optimum is also checked against Newton's method on the full KKT system
// (the sparse LU step, unregularized, no Riccati sweep), started from DDP's controls shifted by
// 1e-4 (1e-2 takes Test Problem 3 at T = 20 to J = 5e15): it must converge back to the same cost.
#[test]
fn every_method_converges_on_every_builtin_problem() {
    for (name, kv, bounds) in TABLE {
        let b = Builtin::build(name, &set(kv)).unwrap();
        let u0 = b.start(1).unwrap();
        let results: Vec<SolveResult> = Method::ALL
            .iter()
            .map(|m| run(&b, m.options(), u0.clone()))
            .collect();
        let ddp = &results[1];
        for ((m, r), bound) in Method::ALL.iter().zip(&results).zip(bounds) {
            let what = format!("{name} {kv:?} {}", m.name());
            assert_eq!(r.status, Status::Converged, "{what}");
            let tol = 1e-7 * r.cost.abs().max(1.0);
            assert!(r.gradient_norm <= tol, "{what}: {:e}", r.gradient_norm);
            let rel = (r.cost - ddp.cost).abs() / ddp.cost.abs();
            assert!(
                rel <= 1e-9,
                "{what}: J = {} against DDP's {}",
                r.cost,
                ddp.cost
            );
            let limit = bound + bound / 10 + 2;
            assert!(r.iterations <= limit, "{what}: {} > {limit}", r.iterations);
            assert_eq!(r.trace.last().unwrap().cost, r.cost, "{what}: trace end");
        }
        if matches!(*name, "tp3" | "tp3-t20" | "tp4") {
            let mut o = Method::Sqp.options();
            o.step = StepSolver::Kkt;
            o.regularization = Regularization::None;
            let near: Vec<f64> = ddp.controls.iter().map(|u| u + 1e-4).collect();
            let kkt = run(&b, o, near);

            assert_eq!(kkt.status, Status::Converged, "{name} KKT");
            let rel = (kkt.cost - ddp.cost).abs() / ddp.cost.abs();
            assert!(
                rel <= 1e-9,
                "{name}: KKT {} against DDP {}",
                kkt.cost,
                ddp.cost
            );
        }
        if matches!(*name, "pendulum" | "tp2") {
            for r in &results {
                let g = b.visit(FdGradient(r.controls.clone()));
                assert!(g <= 1e-5 * r.cost.abs(), "{name}: FD gradient {g:e}");
            }
        }
    }
}

// Issue 13: under the paper's unregularized settings, DDP on Test Problem 4 reported
// "converged" from starts 1-5 at non-stationary points, and the status was the last
// iterate's while the result held another. Now: every start returns a result (no error),
// "converged" only with the gradient under its tolerance, and the last trace record is the
// returned iterate.
#[test]
fn paper_settings_on_test_problem_4_report_the_truth() {
    let b = Builtin::build("tp4", &[]).unwrap();
    for method in Method::ALL {
        for start in 1..=5 {
            let mut o = method.options();
            o.regularization = Regularization::None;
            o.line_search = LineSearch::paper();
            o.stopping.max_iterations = 100;
            let r = run(&b, o, b.start(start).unwrap());
            let what = format!("{} start {start}: {:?}", method.name(), r.status);
            let last = r.trace.last().unwrap();
            assert_eq!(last.cost, r.cost, "{what}");
            if r.status.converged() {
                assert!(r.gradient_norm <= 1e-7 * r.cost.abs().max(1.0), "{what}");
            }
            if r.gradient_norm.is_finite() {
                assert_eq!(last.gradient_norm, r.gradient_norm, "{what}");
            }
        }
    }
}

// Issue 13: an indefinite or singular Q_uu without regularization ended 23 of 60 runs on
// Test Problems 3 and 4 with an error. Now every run returns a result with a status.
#[test]
fn unregularized_runs_on_test_problems_3_and_4_never_error() {
    for name in ["tp3-t20", "tp4"] {
        let b = Builtin::build(name, &[]).unwrap();
        for method in Method::ALL {
            for start in 1..=5 {
                let mut o = method.options();
                o.regularization = Regularization::None;
                o.stopping.max_iterations = 60;
                let r = b.visit(Run {
                    options: o,
                    controls: b.start(start).unwrap(),
                });
                assert!(r.is_ok(), "{name} {} start {start}: {r:?}", method.name());
            }
        }
    }
}

#[test]
fn out_of_domain_and_too_large_parameters_are_typed_errors() {
    let bad = |name: &str, kv: &[(&str, &str)], key: &str| match Builtin::build(name, &set(kv)) {
        Err(ParamError::BadValue { key: k, .. }) => assert_eq!(k, key, "{name} {kv:?}"),
        other => panic!("{name} {kv:?}: {other:?}"),
    };
    // `solve tp2 --set R=-100` once exited 0 "converged" at J = -1e307
    bad("tp2", &[("R", "-100")], "R");
    bad("pendulum", &[("R", "-1")], "R");
    bad("pendulum", &[("Q", "-3")], "Q");
    bad("cartpole", &[("Qf", "-1")], "Qf");
    // 1e11 substeps per control interval
    bad("pendulum", &[("dt", "1e-12")], "dt");
    // sizes checked before anything is allocated, the error names the bytes
    for (name, kv) in [
        ("pendulum", &[("T", "1000000000")][..]),
        ("lqr", &[("nx", "100000")][..]),
        ("tp3", &[("n", "1000000")][..]),
        // the estimate saturates instead of overflowing (found by the fuzz suite)
        (
            "lqr",
            &[
                ("nx", "18446744073709551615"),
                ("nu", "18446744073709551615"),
            ][..],
        ),
        ("pendulum", &[("T", "18446744073709551615")][..]),
    ] {
        match Builtin::build(name, &set(kv)) {
            Err(e @ ParamError::TooLarge { .. }) => {
                assert!(e.to_string().contains("bytes"), "{e}")
            }
            other => panic!("{name}: {other:?}"),
        }
    }
    match Builtin::build("pendulum", &set(&[("T", "10"), ("T", "20")])) {
        Err(ParamError::Repeated { key, .. }) => assert_eq!(key, "T"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn options_out_of_their_domain_are_errors_and_extreme_ones_end() {
    let b = Builtin::build("pendulum", &set(&[("T", "5")])).unwrap();
    let u0 = b.start(1).unwrap();
    // a line search that can never succeed once reported converged at the start
    let mut o = Method::Ilqr.options();
    o.line_search.accept_ratio = 2.0;
    match b.visit(Run {
        options: o,
        controls: u0.clone(),
    }) {
        Err(SolverError::InvalidOption { field, .. }) => {
            assert_eq!(field, "line_search.accept_ratio")
        }
        other => panic!("{other:?}"),
    }
    // usize::MAX iterations overflowed in a test build; 1e9 reserved 136 GB
    for n in [usize::MAX, 1_000_000_000] {
        let mut o = Method::Ddp.options();
        o.stopping.max_iterations = n;
        assert_eq!(run(&b, o, u0.clone()).status, Status::Converged);
    }
    // a factor of 0.9999999 hung (1.8e8 trials per line search); the trials are capped
    let mut o = Method::Ilqr.options();
    o.line_search.factor = 0.9999999;
    o.stopping.max_iterations = 20;
    let r = run(&b, o, u0.clone());
    assert!(r.trace.iter().all(|t| t.line_search_trials <= 40));
    // the KKT step rejects a regularization instead of ignoring it
    let mut o = Method::Sqp.options();
    o.step = StepSolver::Kkt;
    assert!(matches!(
        b.visit(Run {
            options: o,
            controls: u0
        }),
        Err(SolverError::InvalidOption { field: "step", .. })
    ));
}

#[test]
fn check_derivatives_checks_its_arguments() {
    let b = Builtin::build("pendulum", &[]).unwrap();
    let stagewise_problems::Instance::Pendulum(p) = b.instance() else {
        unreachable!()
    };
    // a short x panicked, an empty w passed silently
    assert!(check_derivatives(p.model(), 0, &[0.1], &[0.0], &[1.0, 1.0]).is_err());
    let e = check_derivatives(p.model(), 0, &[0.1, 0.2], &[0.0], &[]).unwrap_err();
    assert!(e.to_string().contains("w"), "{e}");
    assert!(check_derivatives(p.model(), 0, &[0.1, f64::NAN], &[0.0], &[1.0, 1.0]).is_err());
    assert!(check_derivatives(p.model(), 0, &[0.1, 0.2], &[0.0], &[1.0, 1.0]).is_ok());
}
