//! A solver reused every control tick (issue 16, first part): a new initial state, a shift of
//! the horizon, a budget, each solve with its own trace. References: a fresh solver on a
//! problem with the new initial state, and the rollout of the shifted controls.

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::engine::mpc::ShiftTail;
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
