//! Solver behaviour on the paper's problems: Hybrid's switch, observers, the Q_uu profile, the
//! unregularized indefinite case, stopping rules.

use stagewise::{
    solve, AlphaStart, IterationRecord, LineSearch, Method, NoObserver, Regularization, Solver,
    Status, VerbosePrinter,
};
use stagewise_problems::{Builtin, Instance};
use std::ops::ControlFlow;

fn pendulum() -> (Builtin, Vec<f64>) {
    let b = Builtin::build("pendulum", &[]).unwrap();
    let u0 = b.random_start(1);
    (b, u0)
}

fn paper_ddp() -> stagewise::Options {
    let mut o = Method::Ddp.options();
    o.regularization = Regularization::None;
    o.line_search = LineSearch::paper();
    o.line_search.start = AlphaStart::Last;
    o.stopping.max_iterations = 40;
    o
}

#[test]
fn hybrid_switches_to_gauss_newton_once_the_step_size_cools() {
    let (b, u0) = pendulum();
    let Instance::Pendulum(p) = b.instance() else {
        unreachable!()
    };
    let mut o = paper_ddp();
    o.switch_to_gauss_newton_below = Some(0.6);
    let r = solve(p, o, &u0, &mut NoObserver).unwrap();
    let first = r
        .trace
        .iter()
        .position(|t| t.alpha > 0.0 && t.alpha < 0.6)
        .expect("DDP cools");
    assert!(r.trace[..=first].iter().all(|t| !t.gauss_newton));
    assert!(r.trace[first + 1..].iter().all(|t| t.gauss_newton));
    // plain DDP with the same settings never switches
    let r = solve(p, paper_ddp(), &u0, &mut NoObserver).unwrap();
    assert!(r.trace.iter().all(|t| !t.gauss_newton));
}

#[test]
fn unregularized_ddp_meets_indefinite_quu_and_still_steps() {
    // cart-pole from a random start: the paper's fig:Quu_pd shows DDP's Q_uu negative at some
    // stages of the first iteration; unregularized, the step is still computed
    let b = Builtin::build("cartpole", &[]).unwrap();
    let Instance::CartPole(p) = b.instance() else {
        unreachable!()
    };
    let mut o = paper_ddp();
    o.stopping.max_iterations = 1;
    o.quu_profile_iteration = Some(0);
    let r = solve(p, o, &b.random_start(1), &mut NoObserver).unwrap();
    let first = &r.trace[0];
    assert!(first.quu_not_pd > 0, "{first:?}");
    assert!(first.min_quu_eigenvalue < 0.0);
    assert_eq!(first.regularization, 0.0);
    let profile = r.quu_profile.expect("profile recorded");
    assert_eq!(profile.len(), 30);
    let min = profile.iter().cloned().fold(f64::INFINITY, f64::min);
    assert_eq!(min, first.min_quu_eigenvalue);
    assert_eq!(
        profile.iter().filter(|v| **v <= 0.0).count(),
        first.quu_not_pd
    );
    // iLQR at the same start: Q_uu positive definite everywhere (Proposition 1)
    let mut o = Method::Ilqr.options();
    o.regularization = Regularization::None;
    o.stopping.max_iterations = 1;
    o.quu_eigenvalues = true;
    let r = solve(p, o, &b.random_start(1), &mut NoObserver).unwrap();
    assert_eq!(r.trace[0].quu_not_pd, 0);
    assert!(r.trace[0].min_quu_eigenvalue > 0.0);
}

#[test]
fn observers_see_every_record_and_can_stop_the_solve() {
    let (b, u0) = pendulum();
    let Instance::Pendulum(p) = b.instance() else {
        unreachable!()
    };
    let mut seen = Vec::new();
    let mut stop_at_3 = |r: &IterationRecord| {
        seen.push(r.iteration);
        if r.iteration == 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    };
    let mut s = Solver::new(p, Method::Ilqr.options(), &u0).unwrap();
    assert_eq!(s.solve(&mut stop_at_3).unwrap(), Status::StoppedByObserver);
    assert_eq!(seen, vec![0, 1, 2, 3]);
    let r = s.result();
    // one more record, not shown to the observer that stopped: the returned iterate's
    // derivatives and sweep, so that its gradient and gains describe it
    assert_eq!(r.trace.len(), 5);
    assert_eq!(r.cost, r.trace[3].new_cost);
    assert_eq!((r.trace[4].cost, r.trace[4].alpha), (r.cost, 0.0));
    assert_eq!(r.gradient_norm, r.trace[4].gradient_norm);
    // the verbose printer writes a header, one row per iteration and the returned iterate's
    let mut o = Method::Ilqr.options();
    o.stopping.max_iterations = 5;
    let mut printer = VerbosePrinter::new(Vec::new());
    solve(p, o, &u0, &mut printer).unwrap();
    let text = String::from_utf8(printer.into_inner()).unwrap();
    assert_eq!(text.lines().count(), 7, "{text}");
    assert!(text.starts_with(" iter"));
}

#[test]
fn the_best_iterate_is_returned_when_the_paper_line_search_accepts_an_increase() {
    let (b, u0) = pendulum();
    let Instance::Pendulum(p) = b.instance() else {
        unreachable!()
    };
    let r = solve(p, paper_ddp(), &u0, &mut NoObserver).unwrap();
    let lowest = r
        .trace
        .iter()
        .map(|t| t.new_cost)
        .fold(r.trace[0].cost, f64::min);
    assert_eq!(r.cost, lowest);
    assert_eq!(p.rollout(&r.controls).unwrap().cost, r.cost);
}

#[test]
fn iteration_and_time_limits_are_statuses() {
    let (b, u0) = pendulum();
    let Instance::Pendulum(p) = b.instance() else {
        unreachable!()
    };
    let mut o = Method::Ilqr.options();
    o.stopping.max_iterations = 2;
    let r = solve(p, o, &u0, &mut NoObserver).unwrap();
    assert_eq!((r.status, r.iterations), (Status::MaxIterations, 2));
    assert!(r.cost < p.rollout(&u0).unwrap().cost);
    let mut o = Method::Ilqr.options();
    o.stopping.time_limit = Some(1e-9);
    let r = solve(p, o, &u0, &mut NoObserver).unwrap();
    assert_eq!(r.status, Status::TimeLimit);
}

#[test]
fn results_are_bit_identical_for_1_and_n_threads() {
    // one thread evaluates the derivatives in blocks of about 256 KB of stages, from the last
    // block back, with the costate step fused (`compute_derivatives`); several threads in
    // chunks, with the costate pass after. Test Problem 4 at n = 20, T = 30 (13.8 KB per
    // stage) takes two blocks, one of them partial; the cart-pole one.
    for (name, set) in [
        ("cartpole", vec![]),
        (
            "tp4",
            vec![
                ("n".to_string(), "20".to_string()),
                ("T".to_string(), "30".to_string()),
            ],
        ),
    ] {
        let b = Builtin::build(name, &set).unwrap();
        for method in [
            Method::Ilqr,
            Method::Ddp,
            Method::StagewiseNewton,
            Method::Sqp,
        ] {
            let run = |threads: usize| {
                let mut o = method.options();
                o.threads = Some(threads);
                o.stopping.max_iterations = 25;
                let u0 = b.random_start(3);
                match b.instance() {
                    Instance::CartPole(p) => solve(p, o, &u0, &mut NoObserver).unwrap(),
                    Instance::Tp4(p) => solve(p, o, &u0, &mut NoObserver).unwrap(),
                    _ => unreachable!(),
                }
            };
            let one = run(1);
            for n in [2, 3, 7] {
                let many = run(n);
                assert_eq!(one.controls, many.controls, "{name} {method:?} {n} threads");
                assert_eq!(one.feedback, many.feedback, "{name} {method:?} {n} threads");
                let c1: Vec<f64> = one.trace.iter().map(|t| t.cost).collect();
                let cn: Vec<f64> = many.trace.iter().map(|t| t.cost).collect();
                assert_eq!(c1, cn, "{name} {method:?} {n} threads");
            }
        }
    }
}

// `Options::threads = None`: the first evaluation runs serially and is timed, and the stages
// go to all cores only if it took at least 500 us and 1 us per KB of derivatives
// (`engine/parallel.rs`). Test Problem 1 at T = 100 (1000 substeps per stage, 56 bytes of
// derivatives) takes about 10 ms, the 4x1 LQR about 6 us: margins of 20x and 80x on either
// side of the time limit. The solve is bit-identical to the one-thread solve across the switch.
#[test]
fn default_threads_go_parallel_only_for_models_expensive_per_byte() {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let tp1 = Builtin::build("tp1", &[("T".to_string(), "100".to_string())]).unwrap();
    let Instance::Tp1(p) = tp1.instance() else {
        unreachable!()
    };
    let u0 = vec![0.0; p.horizon()];
    let o = Method::Ilqr.options();
    assert_eq!(o.threads, None);
    let mut s = Solver::new(p, o, &u0).unwrap();
    assert!(
        !s.parallel_derivatives(),
        "serial until the first evaluation"
    );
    s.compute_derivatives().unwrap();
    assert_eq!(s.parallel_derivatives(), cores > 1, "tp1, {cores} cores");
    let mut o = Method::Ilqr.options();
    o.stopping.max_iterations = 6;
    let auto = solve(p, o, &u0, &mut NoObserver).unwrap();
    o.threads = Some(1);
    let one = solve(p, o, &u0, &mut NoObserver).unwrap();
    assert_eq!(auto.controls, one.controls);
    let costs = |r: &stagewise::SolveResult| r.trace.iter().map(|t| t.cost).collect::<Vec<_>>();
    assert_eq!(costs(&auto), costs(&one));
    assert!(auto.iterations >= 2);

    let lqr = Builtin::build(
        "lqr",
        &[("nx", "4"), ("nu", "1"), ("T", "100")].map(|(k, v)| (k.to_string(), v.to_string())),
    )
    .unwrap();
    let Instance::Lqr(p) = lqr.instance() else {
        unreachable!()
    };
    let mut s = Solver::new(p, Method::Ilqr.options(), &vec![0.0; 100]).unwrap();
    s.compute_derivatives().unwrap();
    assert!(!s.parallel_derivatives(), "lqr 4x1");
}
