//! A solver reused every control tick (issue 16, first part): a new initial state, a shift of
//! the horizon, a budget, each solve with its own trace. References: a fresh solver on a
//! problem with the new initial state, and the rollout of the shifted controls.

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::engine::reuse::ShiftTail;
use stagewise::{Method, NoObserver, Problem, Solver, SolverError, Status};

/// A damped pendulum, Euler, with a quadratic cost to upright.
#[derive(Clone, Debug)]
struct Pend;
impl AdModel for Pend {
    fn nx(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        let h = 0.05;
        next[0] = x[0] + x[1] * h;
        next[1] = x[1] + (u[0] - x[0].sin() * 9.81 - x[1] * 0.1) * h;
        let e = x[0] - std::f64::consts::PI;
        (e * e + x[1] * x[1] * 0.1 + u[0] * u[0] * 0.01) * h
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        let e = x[0] - std::f64::consts::PI;
        (e * e + x[1] * x[1]) * 10.0
    }
}

#[test]
fn a_new_initial_state_equals_a_fresh_solver_from_it() {
    let (a, b) = (vec![0.0, 0.0], vec![0.3, -0.2]);
    let pa = Problem::new(AutoDiff(Pend), a, 40).unwrap();
    let pb = Problem::new(AutoDiff(Pend), b.clone(), 40).unwrap();
    let u0 = vec![0.5; 40];
    for m in Method::ALL {
        let mut reused = Solver::new(&pa, m.options(), &u0).unwrap();
        reused.set_initial_state(&b).unwrap();
        assert_eq!(reused.initial_state(), &b[..]);
        assert_eq!(reused.cost(), pb.rollout(&u0).unwrap().cost);
        reused.solve(&mut NoObserver).unwrap();
        let mut fresh = Solver::new(&pb, m.options(), &u0).unwrap();
        fresh.solve(&mut NoObserver).unwrap();
        let (r, f) = (reused.result(), fresh.result());
        assert_eq!(r.status, f.status, "{m:?}");
        assert_eq!(r.iterations, f.iterations, "{m:?}");
        assert_eq!(r.cost.to_bits(), f.cost.to_bits(), "{m:?}");
        assert_eq!(r.controls, f.controls, "{m:?}");
    }
    // bad states are typed errors
    let mut s = Solver::new(&pa, Method::Ddp.options(), &u0).unwrap();
    assert!(matches!(
        s.set_initial_state(&[1.0]),
        Err(SolverError::Model(stagewise::ModelError::X0Length {
            expected: 2,
            got: 1
        }))
    ));
    assert!(matches!(
        s.set_initial_state(&[1.0, f64::NAN]),
        Err(SolverError::Model(stagewise::ModelError::NonFiniteX0 {
            index: 1,
            ..
        }))
    ));
}

#[test]
fn shifting_moves_the_horizon_one_stage_and_fills_the_tail() {
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 30).unwrap();
    let mut s = Solver::new(&p, Method::Ilqr.options(), &[0.0; 30]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    let (u, x) = (s.controls().to_vec(), s.states().to_vec());
    let gain_last: Vec<f64> = (0..2).map(|j| s.feedback(29)[(0, j)]).collect();
    let gain_1: Vec<f64> = (0..2).map(|j| s.feedback(1)[(0, j)]).collect();
    s.shift(ShiftTail::RepeatLast).unwrap();
    assert_eq!(&s.controls()[..29], &u[1..]);
    assert_eq!(s.controls()[29], u[29]);
    assert_eq!(s.initial_state(), &x[2..4], "the old x_1 is the new x_0");
    // the iterate is the rollout of the shifted controls from there
    let q = Problem::new(AutoDiff(Pend), x[2..4].to_vec(), 30).unwrap();
    let roll = q.rollout(s.controls()).unwrap();
    assert_eq!(s.states(), &roll.states[..]);
    assert_eq!(s.cost(), roll.cost);
    // the gains moved with their stages
    assert_eq!(
        (0..2).map(|j| s.feedback(0)[(0, j)]).collect::<Vec<_>>(),
        gain_1
    );
    // and K_29 to stage 28
    assert_eq!(
        (0..2).map(|j| s.feedback(28)[(0, j)]).collect::<Vec<_>>(),
        gain_last
    );
    // the last gain applied at the old terminal state
    let mut t = Solver::new(&p, Method::Ilqr.options(), &u).unwrap();
    t.compute_derivatives().unwrap();
    t.backward_pass().unwrap();
    let gain_last_t: Vec<f64> = (0..2).map(|j| t.feedback(29)[(0, j)]).collect();
    let want = u[29]
        + (0..2)
            .map(|j| gain_last_t[j] * (x[60 + j] - x[58 + j]))
            .sum::<f64>();
    t.shift(ShiftTail::LastGain).unwrap();
    assert!(
        (t.controls()[29] - want).abs() < 1e-12,
        "{} vs {want}",
        t.controls()[29]
    );
}

#[test]
fn each_solve_has_its_own_trace_and_budget() {
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 30).unwrap();
    let mut s = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    let first = s.trace().len();
    assert!(first > 3);
    // a tick: measured state slightly off the prediction, two iterations at most
    let x1: Vec<f64> = s.states()[2..4].iter().map(|v| v + 1e-3).collect();
    s.shift(ShiftTail::LastGain).unwrap();
    s.set_initial_state(&x1).unwrap();
    s.set_budget(Some(2), None).unwrap();
    let status = s.solve(&mut NoObserver).unwrap();
    let r = s.result();
    assert!(r.iterations <= 2, "{}", r.iterations);
    assert!(
        s.trace().len() <= 3,
        "the trace restarted: {}",
        s.trace().len()
    );
    assert!(
        status == Status::MaxIterations || status.converged(),
        "{status:?}"
    );
    assert_eq!(s.trace()[0].iteration, 0);
    // the warm start is close: one tick's solve improves on its start
    assert!(r.cost <= s.trace()[0].cost);
    assert!(matches!(
        s.set_budget(Some(5), Some(f64::NAN)),
        Err(SolverError::InvalidOption { .. })
    ));
}

/// `x' = A x + B u`, cost `x'Qx + u'Ru` per stage and `10 x'x` at the end: an LQ problem
/// (time-invariant, so the shifted problem is the same problem from the new state).
#[derive(Clone, Debug)]
struct Lq;
impl AdModel for Lq {
    fn nx(&self) -> usize {
        3
    }
    fn nu(&self) -> usize {
        2
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + x[1] * 0.1 + u[0] * 0.01;
        next[1] = x[1] * 0.98 + x[2] * 0.05 + u[0] * 0.1;
        next[2] = x[0] * -0.02 + x[2] + u[1] * 0.1 - u[0] * 0.03;
        x[0] * x[0]
            + x[1] * x[1] * 0.5
            + x[2] * x[2] * 0.2
            + x[0] * x[2] * 0.1
            + u[0] * u[0] * 0.01
            + u[1] * u[1] * 0.02
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]) * 10.0
    }
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

// Reference: a fresh solver on the problem from the new state (the shifted LQ problem).
#[test]
fn shifting_and_resolving_an_lq_problem_equals_a_fresh_solve_of_the_shifted_problem() {
    use stagewise::engine::reuse::WarmStart;
    let p = Problem::new(AutoDiff(Lq), vec![1.0, -0.5, 0.3], 25).unwrap();
    for m in Method::ALL {
        for warm in [WarmStart::OpenLoop, WarmStart::Feedback, WarmStart::Gap] {
            for tail in [ShiftTail::RepeatLast, ShiftTail::LastGain] {
                let mut s = Solver::new(&p, m.options(), &[0.0; 50]).unwrap();
                s.set_warm_start(warm).unwrap();
                s.solve(&mut NoObserver).unwrap();
                for tick in 0..3 {
                    // the measured state: the prediction plus a disturbance
                    let x: Vec<f64> = s.states()[3..6]
                        .iter()
                        .enumerate()
                        .map(|(i, v)| v + 0.05 * (i as f64 + 1.0) * (tick as f64 - 1.0))
                        .collect();
                    s.shift(tail).unwrap();
                    s.set_initial_state(&x).unwrap();
                    assert_eq!(s.solve(&mut NoObserver).unwrap(), Status::Converged);
                    let q = Problem::new(AutoDiff(Lq), x, 25).unwrap();
                    let mut fresh = Solver::new(&q, m.options(), &[0.0; 50]).unwrap();
                    fresh.solve(&mut NoObserver).unwrap();
                    let d = max_diff(s.controls(), fresh.controls());
                    assert!(d < 1e-10, "{m:?} {warm:?} {tail:?} tick {tick}: {d:e}");
                    assert_eq!(s.max_gap(), 0.0, "{m:?} {warm:?}: gaps closed");
                }
            }
        }
    }
}

// Counted, not timed: after a small change of the measured state, the warm-started solve
// needs fewer iterations than a cold one from zero controls.
#[test]
fn a_warm_started_tick_needs_fewer_iterations_than_a_cold_solve() {
    use stagewise::engine::reuse::WarmStart;
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 40).unwrap();
    for m in Method::ALL {
        for warm in [WarmStart::OpenLoop, WarmStart::Feedback, WarmStart::Gap] {
            let mut s = Solver::new(&p, m.options(), &[0.0; 40]).unwrap();
            s.set_warm_start(warm).unwrap();
            s.solve(&mut NoObserver).unwrap();
            let x: Vec<f64> = s.states()[2..4].iter().map(|v| v + 1e-2).collect();
            s.shift(ShiftTail::LastGain).unwrap();
            s.set_initial_state(&x).unwrap();
            assert!(s.solve(&mut NoObserver).unwrap().converged());
            let q = Problem::new(AutoDiff(Pend), x, 40).unwrap();
            let mut cold = Solver::new(&q, m.options(), &[0.0; 40]).unwrap();
            assert!(cold.solve(&mut NoObserver).unwrap().converged());
            assert!(
                s.iterations() < cold.iterations(),
                "{m:?} {warm:?}: warm {} against cold {}",
                s.iterations(),
                cold.iterations()
            );
        }
    }
}

// The wall-clock budget ends a solve at the first iteration that starts past it: it returns
// by the budget plus that iteration and the evaluation of the returned iterate, each at most
// the slowest iteration of its own trace (measured in the same run), with TimeLimit.
#[test]
fn a_time_budget_returns_by_the_budget_plus_one_iteration() {
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 400).unwrap();
    let mut o = Method::Ilqr.options();
    o.stopping.check_gradient = false;
    // nothing but the budget ends it
    o.stopping.gradient_tol = 0.0;
    o.stopping.stall_iterations = usize::MAX;
    let mut s = Solver::new(&p, o, &[0.0; 400]).unwrap();
    let budget = 0.005;
    s.set_budget(None, Some(budget)).unwrap();
    let start = std::time::Instant::now();
    let status = s.solve(&mut NoObserver).unwrap();
    let elapsed = start.elapsed().as_secs_f64();
    assert_eq!(status, Status::TimeLimit);
    let slowest = s
        .trace()
        .iter()
        .map(|r| r.timings.derivatives + r.timings.backward + r.timings.forward)
        .fold(0.0, f64::max);
    assert!(s.trace().len() >= 2);
    assert!(
        elapsed <= budget + 2.0 * slowest + 2e-3,
        "{elapsed} s for a budget of {budget} s, slowest iteration {slowest} s"
    );
    // the returned iterate is the best, with its status
    let r = s.result();
    assert_eq!(r.status, Status::TimeLimit);
    assert!(r.cost <= s.trace()[0].cost);
}

#[test]
fn a_real_time_iteration_is_one_sweep_and_one_step() {
    use stagewise::engine::reuse::RtiStep;
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 30).unwrap();
    for step in [
        RtiStep::LineSearch,
        RtiStep::Fixed(1.0),
        RtiStep::Fixed(0.5),
    ] {
        let mut s = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
        let j0 = s.cost();
        assert_eq!(
            s.solve_rti(step, &mut NoObserver).unwrap(),
            Status::MaxIterations
        );
        assert_eq!(s.trace().len(), 1);
        assert_eq!(s.iterations(), 1);
        let rec = s.trace()[0];
        assert_eq!(rec.backward_sweeps, 1);
        if let RtiStep::Fixed(a) = step {
            assert_eq!(rec.alpha, a);
            assert_eq!(rec.line_search_trials, 1);
        }
        assert!(
            s.gradient_norm().is_nan(),
            "the new iterate is not linearized"
        );
        // the step is the sweep's: u = ū + a k at stage 0 (x_0 fixed)
        let mut fresh = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
        fresh.compute_derivatives().unwrap();
        fresh.backward_pass().unwrap();
        let want = rec.alpha * fresh.feedforward(0)[0];
        assert!((s.controls()[0] - want).abs() < 1e-12, "{step:?}");
        assert!(s.cost() < j0, "{step:?}");
    }
    // at an optimum: converged, no step
    let mut s = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    let u = s.controls().to_vec();
    assert_eq!(
        s.solve_rti(RtiStep::LineSearch, &mut NoObserver).unwrap(),
        Status::Converged
    );
    assert_eq!(s.controls(), &u[..]);
    assert!(matches!(
        s.solve_rti(RtiStep::Fixed(1.5), &mut NoObserver),
        Err(SolverError::InvalidOption { .. })
    ));
}

// Time-varying limits through the solver: tightened limits give the optimum of a problem
// built with them (a fresh solver, to 1e-8).
#[test]
fn control_limits_change_between_solves() {
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 40)
        .unwrap()
        .with_control_bounds(&[f64::NEG_INFINITY], &[f64::INFINITY])
        .unwrap();
    let q = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 40)
        .unwrap()
        .with_control_bounds(&[-4.0], &[4.0])
        .unwrap();
    let mut s = Solver::new(&p, Method::Ddp.options(), &[0.0; 40]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    assert!(s.controls().iter().any(|u| u.abs() > 4.0));
    for t in 0..40 {
        s.set_control_bounds(t, &[-4.0], &[4.0]).unwrap();
    }
    assert!(s.controls().iter().all(|u| u.abs() <= 4.0), "clamped");
    assert!(s.solve(&mut NoObserver).unwrap().converged());
    let mut fresh = Solver::new(&q, Method::Ddp.options(), &[0.0; 40]).unwrap();
    assert!(fresh.solve(&mut NoObserver).unwrap().converged());
    assert!((s.cost() - fresh.cost()).abs() < 1e-8 * fresh.cost());
    assert!(max_diff(s.controls(), fresh.controls()) < 1e-5);
    // typed errors: stage, length, an empty box, a problem without limits
    assert!(matches!(
        s.set_control_bounds(40, &[-1.0], &[1.0]),
        Err(SolverError::Model(stagewise::ModelError::StageOutOfRange {
            stage: 40,
            horizon: 40
        }))
    ));
    assert!(matches!(
        s.set_control_bounds(3, &[2.0], &[1.0]),
        Err(SolverError::Model(stagewise::ModelError::InvalidBound {
            stage: 3,
            ..
        }))
    ));
    assert!(s.set_control_bounds(3, &[1.0, 2.0], &[3.0, 4.0]).is_err());
    let unlimited = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 40).unwrap();
    let mut u = Solver::new(&unlimited, Method::Ddp.options(), &[0.0; 40]).unwrap();
    assert!(matches!(
        u.set_control_bounds(0, &[-1.0], &[1.0]),
        Err(SolverError::InvalidOption {
            field: "bounds",
            ..
        })
    ));
}

/// `x' = x + 0.1 u`, tracking `x_ref,t` from a shared table.
struct Track(std::sync::Arc<stagewise::model::StageData>);
impl AdModel for Track {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0] * 0.1;
        let e = x[0] - self.0.get(t, 0);
        e * e + u[0] * u[0] * 0.1
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        let e = x[0] - self.0.get(self.0.stages() - 1, 0);
        e * e * 10.0
    }
}

// A reference changed between solves gives the optimum of a problem built with it.
#[test]
fn a_reference_trajectory_changes_between_solves() {
    use stagewise::model::StageData;
    use std::sync::Arc;
    let r: Vec<f64> = (0..21).map(|t| (t as f64 * 0.3).sin()).collect();
    let shared = Arc::new(StageData::new(21, 1, 0.0));
    let p = Problem::new(AutoDiff(Track(shared.clone())), vec![0.0], 20).unwrap();
    let mut s = Solver::new(&p, Method::Sqp.options(), &[0.0; 20]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    for (t, v) in r.iter().enumerate() {
        shared.set_row(t, &[*v]).unwrap();
    }
    s.model_changed().unwrap();
    assert!(s.solve(&mut NoObserver).unwrap().converged());
    let baked = Arc::new(StageData::from_rows(1, &r).unwrap());
    let q = Problem::new(AutoDiff(Track(baked)), vec![0.0], 20).unwrap();
    let mut fresh = Solver::new(&q, Method::Sqp.options(), &[0.0; 20]).unwrap();
    fresh.solve(&mut NoObserver).unwrap();
    assert!(max_diff(s.controls(), fresh.controls()) < 1e-10);
    // the shift moves the rows with the horizon
    shared.shift();
    assert_eq!(shared.get(0, 0), r[1]);
    assert_eq!(shared.get(20, 0), r[20]);
    assert!(shared.set_row(21, &[0.0]).is_err());
    assert!(shared.set_row(0, &[f64::NAN]).is_err());
    assert!(StageData::from_rows(2, &[1.0, 2.0, 3.0]).is_err());
}

// Bellman's principle of optimality as the reference: the window k..T of a problem, started
// at the optimum's x*_k, has the tail u*_k.. of the optimum as its own optimum.
#[test]
fn a_window_of_a_problem_keeps_the_tail_of_its_optimum() {
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 40).unwrap();
    let mut o = Method::Ddp.options();
    o.stopping.gradient_tol = 1e-10;
    let mut s = Solver::new(&p, o, &[0.0; 40]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    for k in [1, 17, 39] {
        let w = p.window(k, &s.states()[2 * k..2 * k + 2]).unwrap();
        assert_eq!(w.horizon(), 40 - k);
        let mut ws = Solver::new(&w, o, &s.controls()[k..]).unwrap();
        assert!(ws.solve(&mut NoObserver).unwrap().converged());
        let d = max_diff(ws.controls(), &s.controls()[k..]);
        assert!(d < 1e-6, "window {k}: {d:e}");
    }
    assert!(p.window(40, &[0.0, 0.0]).is_err());
}

#[test]
fn an_infeasible_start_is_checked() {
    use stagewise::ModelError;
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 10).unwrap();
    let mut s = Solver::new(&p, Method::Sqp.options(), &[0.0; 10]).unwrap();
    assert!(matches!(
        s.set_trajectory(&[0.0; 21], &[0.0; 10]),
        Err(SolverError::Model(ModelError::StatesLength {
            expected: 22,
            got: 21
        }))
    ));
    let mut xs = vec![0.0; 22];
    xs[7] = f64::INFINITY;
    assert!(matches!(
        s.set_trajectory(&xs, &[0.0; 10]),
        Err(SolverError::Model(ModelError::NonFiniteState {
            stage: 3,
            index: 1,
            ..
        }))
    ));
    // the iterate is unchanged by a rejected start
    assert_eq!(s.max_gap(), 0.0);
    assert_eq!(s.states(), &p.rollout(&[0.0; 10]).unwrap().states[..]);
    // a start with gaps and the sparse KKT step, which has none
    let mut o = Method::Sqp.options();
    o.step = stagewise::StepSolver::Kkt;
    o.regularization = stagewise::Regularization::None;
    let mut k = Solver::new(&p, o, &[0.0; 10]).unwrap();
    xs[7] = 0.5;
    assert!(matches!(
        k.set_trajectory(&xs, &[0.0; 10]),
        Err(SolverError::InvalidOption { field: "step", .. })
    ));
    // a feasible trajectory has no gaps
    s.set_trajectory(&p.rollout(&[0.3; 10]).unwrap().states, &[0.3; 10])
        .unwrap();
    assert_eq!(s.max_gap(), 0.0);
    s.set_trajectory(&xs, &[0.3; 10]).unwrap();
    assert!(s.max_gap() >= 0.5);
    assert_eq!(s.gaps().len(), 22);
}

// The warm-start rules against each other when the measurement is the prediction: the
// feedback rule applies K (x - x̄) = 0, so it rolls out the shifted controls exactly as the
// open-loop rule does; the gap rule keeps the shifted states, which are that rollout too (no
// gap but the last stage's, which the shift evaluates). With a disturbed measurement the
// feedback rule's controls are u_t = ū_t + K_t (x_t - x̄_t) along its own rollout.
#[test]
fn the_warm_start_rules_agree_on_the_predicted_state() {
    use stagewise::engine::reuse::WarmStart;
    let p = Problem::new(AutoDiff(Pend), vec![0.0, 0.0], 30).unwrap();
    let mut base = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
    base.solve(&mut NoObserver).unwrap();
    let mut iterates = Vec::new();
    for warm in [WarmStart::OpenLoop, WarmStart::Feedback, WarmStart::Gap] {
        let mut s = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
        s.solve(&mut NoObserver).unwrap();
        s.set_warm_start(warm).unwrap();
        let x1 = s.states()[2..4].to_vec();
        s.shift(ShiftTail::RepeatLast).unwrap();
        s.set_initial_state(&x1).unwrap();
        iterates.push((s.states().to_vec(), s.controls().to_vec(), s.max_gap()));
    }
    assert_eq!(iterates[0].1, iterates[1].1);
    assert_eq!(iterates[0].0, iterates[1].0);
    assert!(max_diff(&iterates[0].0, &iterates[2].0) < 1e-12);
    assert!(iterates[2].2 < 1e-12, "gap {:e}", iterates[2].2);
    // disturbed: the feedback law along the new rollout
    let mut s = Solver::new(&p, Method::Ddp.options(), &[0.0; 30]).unwrap();
    s.solve(&mut NoObserver).unwrap();
    s.set_warm_start(WarmStart::Feedback).unwrap();
    let (xbar, ubar) = (s.states().to_vec(), s.controls().to_vec());
    let gains: Vec<[f64; 2]> = (0..30)
        .map(|t| [s.feedback(t)[(0, 0)], s.feedback(t)[(0, 1)]])
        .collect();
    s.set_initial_state(&[0.05, -0.1]).unwrap();
    for t in 0..30 {
        let x = &s.states()[2 * t..2 * t + 2];
        let want =
            ubar[t] + gains[t][0] * (x[0] - xbar[2 * t]) + gains[t][1] * (x[1] - xbar[2 * t + 1]);
        assert!((s.controls()[t] - want).abs() < 1e-12, "stage {t}");
    }
}
