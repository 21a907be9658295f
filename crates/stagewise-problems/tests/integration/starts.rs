//! Issue 26, item 4 and 6: starts from states (multiple shooting) and from multipliers, for
//! the augmented Lagrangian, the interior-point method and the engine, through the front
//! door [`stagewise::solve_from`].
//!
//! References, independent of the start: IPOPT's optima of `tools/reference_ipopt.py` (the
//! constants of `constrained.rs`, repeated here), and the same solver from its default
//! single-shooting start.

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::{
    BoundsTreatment, Differentiable, Method, ModelError, Multipliers, NoObserver, Options, Problem,
    SolveResult, Solver, SolverError, Start, Status,
};
use stagewise_problems::{Builtin, Visitor};

use super::constrained::{IPOPT_PENDULUM_REACH, IPOPT_UNICYCLE};

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1.0)
}

/// The straight line of states from `x_0` to `target` (`T+1` stages).
fn line(x0: &[f64], target: &[f64], horizon: usize) -> Vec<f64> {
    (0..=horizon)
        .flat_map(|t| {
            let s = t as f64 / horizon as f64;
            x0.iter()
                .zip(target)
                .map(move |(a, b)| a + s * (b - a))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// A solve through `solve_from` of a built-in: from `controls`, with `states` and
/// `multipliers` when given.
struct From<'a> {
    options: Options,
    controls: &'a [f64],
    states: Option<&'a [f64]>,
    multipliers: Option<&'a Multipliers>,
}
impl Visitor for From<'_> {
    type Output = Result<SolveResult, SolverError>;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let mut start = Start::controls(self.controls);
        if let Some(x) = self.states {
            start = start.with_states(x);
        }
        if let Some(m) = self.multipliers {
            start = start.with_multipliers(m);
        }
        stagewise::solve_from(p, self.options, start, &mut NoObserver)
    }
}

fn solve_from(
    b: &Builtin,
    options: Options,
    controls: &[f64],
    states: Option<&[f64]>,
    multipliers: Option<&Multipliers>,
) -> Result<SolveResult, SolverError> {
    b.visit(From {
        options,
        controls,
        states,
        multipliers,
    })
}

/// The problems with terminal equalities, their targets, and IPOPT's optima.
fn reach_problems() -> [(Builtin, Vec<f64>, f64); 2] {
    let pi = std::f64::consts::PI;
    [
        (
            Builtin::build("pendulum-reach", &[]).unwrap(),
            vec![pi, 0.0],
            IPOPT_PENDULUM_REACH,
        ),
        (
            Builtin::build("unicycle-obstacles", &[]).unwrap(),
            vec![3.0, 0.0, 0.0],
            IPOPT_UNICYCLE,
        ),
    ]
}

/// The returned states are the rollout of the returned controls (every gap closed), to
/// `tol` relative: an independent check of a multiple-shooting solution.
fn closed(b: &Builtin, r: &SolveResult, tol: f64) {
    struct Roll<'a>(&'a [f64]);
    impl Visitor for Roll<'_> {
        type Output = Vec<f64>;
        fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Vec<f64> {
            p.rollout(self.0).unwrap().states
        }
    }
    let xs = b.visit(Roll(&r.controls));
    let worst = xs
        .iter()
        .zip(&r.states)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs() / a.abs().max(1.0)));
    assert!(
        worst <= tol,
        "{}: states off the rollout by {worst:e}",
        b.name()
    );
}

/// From the straight line of states to the terminal target and zero controls (gaps at every
/// stage), every method reaches IPOPT's optimum with the augmented Lagrangian (violation
/// tolerance 1e-9: cost within 1e-6 relative, as from controls in `constrained.rs`) and with
/// the interior-point method (1e-8, or 1e-7 at the acceptable level the Gauss-Newton methods
/// may end at), and the returned states are the rollout of the returned controls.
#[test]
fn from_states_every_method_reaches_ipopts_optimum_with_both_treatments() {
    for (b, target, optimum) in reach_problems() {
        let horizon = b.horizon();
        let xs = line(&vec![0.0; target.len()], &target, horizon);
        let u0 = b.start(1).unwrap();
        for m in Method::ALL {
            for c in [BoundsTreatment::StageQp, BoundsTreatment::InteriorPoint] {
                let mut o = m.options();
                o.constraints.bounds = c;
                o.constraints.violation_tol = 1e-9;
                let r = solve_from(&b, o, &u0, Some(&xs), None).unwrap();
                let name = b.name();
                let (ok, tol) = match (c, r.status) {
                    (_, Status::Converged) if c == BoundsTreatment::StageQp => (true, 1e-6),
                    (_, Status::Converged) => (true, 1e-8),
                    (BoundsTreatment::InteriorPoint, Status::Acceptable) => {
                        (matches!(m, Method::Ilqr | Method::Hybrid), 1e-7)
                    }
                    _ => (false, 0.0),
                };
                assert!(ok, "{name} {m:?} {c:?}: {}", r.status);
                let e = rel(r.cost, optimum);
                assert!(e < tol, "{name} {m:?} {c:?}: J = {} ({e:e})", r.cost);
                assert!(r.max_violation() <= 1e-8, "{name} {m:?} {c:?}");
                closed(&b, &r, 1e-8);
            }
        }
    }
}

/// Warm starts from a solution's controls and multipliers: the augmented Lagrangian is at a
/// first-order point at once (one outer iteration, no inner step, the same cost), and the
/// interior-point method needs fewer iterations than from its cold start to the same optimum
/// (measured here: 9-28 against 38-192; DDP, SN, SQP).
#[test]
fn from_a_solutions_multipliers_both_treatments_restart_where_they_ended() {
    for (b, _, optimum) in reach_problems() {
        let u0 = b.start(1).unwrap();
        for m in [Method::Ddp, Method::StagewiseNewton, Method::Sqp] {
            let name = b.name();
            let mut o = m.options();
            o.constraints.bounds = BoundsTreatment::StageQp;
            let cold = solve_from(&b, o, &u0, None, None).unwrap();
            let mult = cold.multipliers().unwrap();
            let warm = solve_from(&b, o, &cold.controls, None, Some(mult)).unwrap();
            assert_eq!(warm.status, Status::Converged, "{name} {m:?}");
            assert_eq!(
                (warm.outer_iterations(), warm.iterations),
                (1, 0),
                "{name} {m:?}"
            );
            assert!(rel(warm.cost, cold.cost) < 1e-12, "{name} {m:?}");

            let mut o = m.options();
            o.constraints.bounds = BoundsTreatment::InteriorPoint;
            let cold = solve_from(&b, o, &u0, None, None).unwrap();
            let mult = cold.multipliers().unwrap();
            let warm = solve_from(&b, o, &cold.controls, None, Some(mult)).unwrap();
            assert_eq!(warm.status, Status::Converged, "{name} {m:?} ipm");
            assert!(
                rel(warm.cost, optimum) < 1e-8,
                "{name} {m:?} ipm: {}",
                warm.cost
            );
            assert!(
                warm.iterations < cold.iterations,
                "{name} {m:?} ipm: warm {} against cold {}",
                warm.iterations,
                cold.iterations
            );
        }
    }
}

/// A multiple-shooting start the augmented Lagrangian could not close (no inner iteration
/// allowed) is never `converged`: its gaps count in the violation it reports.
#[test]
fn open_gaps_are_violations_of_the_augmented_lagrangian() {
    let [(b, target, _), _] = reach_problems();
    let xs = line(&[0.0, 0.0], &target, b.horizon());
    let u0 = b.start(1).unwrap();
    let mut o = Method::Ddp.options();
    o.constraints.bounds = BoundsTreatment::StageQp;
    o.stopping.max_iterations = 0;
    o.constraints.max_outer_iterations = 1;
    let r = solve_from(&b, o, &u0, Some(&xs), None).unwrap();
    assert_ne!(r.status, Status::Converged);
    // the first gap: x_1 = f(0, 0) = 0 against the line's π/T
    let first_gap = target[0] / b.horizon() as f64;
    assert!(
        r.max_violation() >= first_gap * (1.0 - 1e-12),
        "{}",
        r.max_violation()
    );
    assert!(r.max_gap > 0.0);
}

/// Multipliers that do not fit the problem are refused, naming what is wrong.
#[test]
fn multipliers_of_the_wrong_shape_or_sign_are_typed_errors() {
    let [(b, _, _), (unicycle, _, _)] = reach_problems();
    let u0 = b.start(1).unwrap();
    let o = Method::Ddp.options();
    let cold = solve_from(&b, o, &u0, None, None).unwrap();
    let good = cold.multipliers().unwrap().clone();
    let check = |m: &Multipliers, needle: &str| {
        for c in [BoundsTreatment::StageQp, BoundsTreatment::InteriorPoint] {
            let mut o = Method::Ddp.options();
            o.constraints.bounds = c;
            match solve_from(&b, o, &u0, None, Some(m)) {
                Err(SolverError::Model(e @ ModelError::InvalidMultipliers { .. })) => {
                    let text = e.to_string();
                    assert!(text.contains(needle), "{text}");
                }
                other => panic!("{c:?}: {other:?}"),
            }
        }
    };
    let mut m = good.clone();
    m.eq.pop();
    check(&m, "eq: 1 entries, the problem has 2");
    let mut m = good.clone();
    m.bounds[7] = -1.0;
    check(
        &m,
        "μ of the upper limit of u_3[0]: -1 is not a finite value >= 0",
    );
    let mut m = good.clone();
    m.eq[1] = f64::NAN;
    check(&m, "at the terminal stage: NaN is not finite");
    // another problem's multipliers
    let other = solve_from(&unicycle, o, &unicycle.start(1).unwrap(), None, None).unwrap();
    check(other.multipliers().unwrap(), "entries, the problem has");
}

/// States of the wrong length or with a non-finite entry are refused, naming the stage, by
/// every treatment.
#[test]
fn bad_states_are_typed_errors() {
    let [(b, target, _), _] = reach_problems();
    let u0 = b.start(1).unwrap();
    let mut xs = line(&[0.0, 0.0], &target, b.horizon());
    xs[7] = f64::NAN; // x_3[1]
    for c in [BoundsTreatment::StageQp, BoundsTreatment::InteriorPoint] {
        let mut o = Method::Ddp.options();
        o.constraints.bounds = c;
        let e = solve_from(&b, o, &u0, Some(&xs), None).unwrap_err();
        assert!(
            matches!(
                e,
                SolverError::Model(ModelError::NonFiniteState {
                    stage: 3,
                    index: 1,
                    ..
                })
            ),
            "{c:?}: {e}"
        );
        let e = solve_from(&b, o, &u0, Some(&xs[1..]), None).unwrap_err();
        assert!(
            matches!(e, SolverError::Model(ModelError::StatesLength { .. })),
            "{c:?}: {e}"
        );
    }
}

/// `x_{t+1} = x_t² + u_t`, cost `sum x_t² + u_t²` (+ `x_T²`), `x_0 = 2`, `T = 20`: the
/// rollout of zero controls overflows (`2^(2^20)`), so single shooting cannot start there;
/// from states (zero after `x_0`) the engine converges, to the optimum that single shooting
/// reaches from a start that does not overflow (`u_0 = -4`: `x_1 = 0`, and zero after).
#[test]
fn the_engine_starts_from_states_where_the_rollout_overflows() {
    #[derive(Clone)]
    struct Squaring;
    impl AdModel for Squaring {
        fn nx(&self) -> usize {
            1
        }
        fn nu(&self) -> usize {
            1
        }
        fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
            next[0] = x[0] * x[0] + u[0];
            x[0] * x[0] + u[0] * u[0]
        }
        fn terminal<D: Scalar>(&self, x: &[D]) -> D {
            x[0] * x[0]
        }
    }
    let horizon = 20;
    let p = Problem::new(AutoDiff(Squaring), vec![2.0], horizon).unwrap();
    let u0 = vec![0.0; horizon];
    assert!(Solver::new(&p, Method::Ddp.options(), &u0).is_err());
    let mut feasible = u0.clone();
    feasible[0] = -4.0;
    let xs = vec![0.0; horizon + 1];
    for m in Method::ALL {
        let start = Start::controls(&u0).with_states(&xs);
        let r = stagewise::solve_from(&p, m.options(), start, &mut NoObserver).unwrap();
        assert_eq!(r.status, Status::Converged, "{m:?}");
        let single = stagewise::solve(&p, m.options(), &feasible, &mut NoObserver).unwrap();
        assert_eq!(single.status, Status::Converged, "{m:?}");
        assert!(
            rel(r.cost, single.cost) < 1e-10,
            "{m:?}: {} {}",
            r.cost,
            single.cost
        );
        assert!(r.max_gap <= 1e-9);
    }
}
