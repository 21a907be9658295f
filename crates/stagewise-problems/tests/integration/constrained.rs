//! Issue 14, constraints: control limits in the stage QP and general constraints by the
//! augmented Lagrangian, for every method.
//!
//! References, independent of the solver:
//! * IPOPT through CasADi on the same discrete problems, run once by
//!   `tools/reference_ipopt.py` (its printed optima are the constants below);
//! * the KKT conditions at the returned solution by central finite differences of the true
//!   objective and constraints with the returned multipliers (the solver's own residuals are
//!   not used).

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::model::{AdConstraints, At, ConstraintDims, Constraints};
use stagewise::{BoundsTreatment, Options, SolveResult, Status};
use stagewise::{
    Differentiable, IterationRecord, Method, ModelError, NoObserver, Observer, Problem,
    SolverError, StepSolver,
};
use stagewise_problems::{Builtin, Visitor};
use std::ops::ControlFlow;

/// `tools/reference_ipopt.py` (IPOPT 3.14 through CasADi 3.8.2, tol 1e-12, from u = 0).
const IPOPT_PENDULUM_UMAX4: f64 = 108.510723713911;
pub(crate) const IPOPT_PENDULUM_REACH: f64 = 106.336985356120;
pub(crate) const IPOPT_UNICYCLE: f64 = 1.641774511789;
/// `tools/ipm_reference.py` (IPOPT through CasADi 3.8.2, tol 1e-12, from each problem's
/// start 1).
const IPOPT_CARTPOLE_UMAX20: f64 = 134.869787713782;
const IPOPT_CARTPOLE_SWINGUP: f64 = 134.872926418053;
const IPOPT_UNICYCLE_MIN_TIME: f64 = 2.147656101512;

fn build(name: &str, kv: &[(&str, &str)]) -> Builtin {
    let set: Vec<(String, String)> = kv
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    Builtin::build(name, &set).unwrap()
}

/// Checks every iterate against the control limits (exactly: the forward pass clamps).
struct Feasible<'a> {
    lo: &'a [f64],
    hi: &'a [f64],
    worst: f64,
    iterates: usize,
}
impl Observer for Feasible<'_> {
    fn on_iteration(&mut self, _r: &IterationRecord) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
    fn on_iterate(&mut self, _x: &[f64], u: &[f64]) {
        self.iterates += 1;
        for ((u, l), h) in u.iter().zip(self.lo).zip(self.hi) {
            self.worst = self.worst.max(l - u).max(u - h);
        }
    }
}

struct Solve {
    options: Options,
    check_feasible: bool,
}
impl Visitor for Solve {
    type Output = (SolveResult, f64, usize);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let u0 = vec![0.0; p.horizon() * p.nu()];
        let (lo, hi) = p
            .bounds()
            .map(|b| (b.all_lo().to_vec(), b.all_hi().to_vec()))
            .unwrap_or_default();
        let mut obs = Feasible {
            lo: &lo,
            hi: &hi,
            worst: 0.0,
            iterates: 0,
        };
        let r = if self.check_feasible {
            stagewise::solve(p, self.options, &u0, &mut obs)
        } else {
            stagewise::solve(p, self.options, &u0, &mut NoObserver)
        }
        .unwrap();
        (r, obs.worst, obs.iterates)
    }
}

fn solve(b: &Builtin, options: Options, check_feasible: bool) -> (SolveResult, f64, usize) {
    b.visit(Solve {
        options,
        check_feasible,
    })
}

/// The options of method `m` with the interior-point method for the constraints.
fn ipm_options(m: Method) -> Options {
    let mut o = m.options();
    o.constraints.bounds = BoundsTreatment::InteriorPoint;
    o
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1.0)
}

#[test]
fn box_limited_swing_ups_every_method_feasible_iterates_same_optimum() {
    for (name, umax, reference) in [
        ("pendulum", "4", Some(IPOPT_PENDULUM_UMAX4)),
        ("cartpole", "20", None),
    ] {
        let b = build(name, &[("u_max", umax)]);
        let mut costs = Vec::new();
        for m in Method::ALL {
            let (r, worst, iterates) = solve(&b, m.options(), true);
            assert_eq!(r.status, Status::Converged, "{name} {m:?}");
            assert!(iterates >= 10, "{name} {m:?}: {iterates} iterates observed");
            assert_eq!(
                worst, 0.0,
                "{name} {m:?}: an iterate left the box by {worst}"
            );
            // the limit is active (the unconstrained peaks are 5.8 and 43.6)
            let v: f64 = umax.parse().unwrap();
            let peak = r.controls.iter().fold(0.0f64, |a, u| a.max(u.abs()));
            assert_eq!(peak, v, "{name} {m:?}");
            assert!(r.constraints.as_ref().unwrap().outer[0].clamped_controls > 0);
            costs.push(r.cost);
        }
        let first = costs[0];
        for (m, c) in Method::ALL.iter().zip(&costs) {
            assert!(rel(*c, first) < 1e-9, "{name} {m:?}: {c} against {first}");
            if let Some(j) = reference {
                assert!(rel(*c, j) < 1e-9, "{name} {m:?}: {c} against IPOPT {j}");
            }
        }
    }
}

#[test]
fn limits_by_augmented_lagrangian_reach_the_stage_qp_optimum() {
    let b = build("pendulum", &[("u_max", "4")]);
    for m in [Method::Ilqr, Method::Ddp, Method::StagewiseNewton] {
        let mut o = m.options();
        o.constraints.bounds = BoundsTreatment::AugmentedLagrangian;
        o.constraints.violation_tol = 1e-9;
        let (r, _, _) = solve(&b, o, false);
        assert_eq!(r.status, Status::Converged, "{m:?}");
        assert!(r.max_violation() <= 1e-9);
        assert!(
            r.outer_iterations() > 1,
            "the limits were not active for {m:?}"
        );
        assert!(
            rel(r.cost, IPOPT_PENDULUM_UMAX4) < 1e-8,
            "{m:?}: {}",
            r.cost
        );
    }
}

#[test]
fn equality_and_obstacle_problems_match_ipopt_for_every_method() {
    for (name, reference) in [
        ("pendulum-reach", IPOPT_PENDULUM_REACH),
        ("unicycle-obstacles", IPOPT_UNICYCLE),
    ] {
        let b = build(name, &[]);
        for m in Method::ALL {
            for treatment in [
                BoundsTreatment::StageQp,
                BoundsTreatment::AugmentedLagrangian,
            ] {
                let mut o = m.options();
                o.constraints.bounds = treatment;
                o.constraints.violation_tol = 1e-9;
                let (r, _, _) = solve(&b, o, false);
                assert_eq!(r.status, Status::Converged, "{name} {m:?} {treatment:?}");
                assert!(r.max_violation() <= 1e-9);
                assert!(
                    rel(r.cost, reference) < 1e-6,
                    "{name} {m:?} {treatment:?}: {} against IPOPT {reference}",
                    r.cost
                );
            }
        }
    }
}

/// The KKT conditions of the returned solution, by finite differences of the single-shooting
/// Lagrangian `L(U) = J(U) + λ'h(U) + μ'g(U) + μ_lo'(u_lo - U) + μ_hi'(U - u_hi)`, with the
/// constraints evaluated along the rollout: (stationarity, violation, complementarity,
/// smallest inequality multiplier).
struct Kkt<'a>(&'a SolveResult);
impl Visitor for Kkt<'_> {
    type Output = (f64, f64, f64, f64);
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        let r = self.0;
        let (nx, nu, horizon) = (p.nx(), p.nu(), p.horizon());
        let m = r.multipliers().unwrap();
        // (violation, complementarity, L) at controls u
        let eval = |u: &[f64]| -> (f64, f64, f64) {
            let roll = p.rollout(u).unwrap();
            let (mut viol, mut comp, mut l) = (0.0f64, 0.0f64, roll.cost);
            if let Some(set) = p.constraints() {
                let (mut ie, mut ii) = (0, 0);
                for t in 0..=horizon {
                    let d = set.dims(t);
                    let (mut eq, mut ineq) = (vec![0.0; d.eq], vec![0.0; d.ineq]);
                    let ut = if t < horizon {
                        &u[t * nu..(t + 1) * nu]
                    } else {
                        &[][..]
                    };
                    set.constraints().evaluate(
                        set.at(t),
                        &roll.states[t * nx..(t + 1) * nx],
                        ut,
                        &mut eq,
                        &mut ineq,
                    );
                    for h in eq {
                        viol = viol.max(h.abs());
                        l += m.eq[ie] * h;
                        ie += 1;
                    }
                    for g in ineq {
                        viol = viol.max(g);
                        comp = comp.max((m.ineq[ii] * g).abs());
                        l += m.ineq[ii] * g;
                        ii += 1;
                    }
                }
            }
            if let Some(b) = p.bounds() {
                for (i, ui) in u.iter().enumerate() {
                    let (lo, hi) = (b.all_lo()[i], b.all_hi()[i]);
                    for (mu, g) in [(m.bounds[2 * i], lo - ui), (m.bounds[2 * i + 1], ui - hi)] {
                        if g.is_finite() {
                            viol = viol.max(g);
                            comp = comp.max((mu * g).abs());
                            l += mu * g;
                        }
                    }
                }
            }
            (viol, comp, l)
        };
        let u = r.controls.to_vec();
        let (viol, comp, _) = eval(&u);
        // central differences at h and h/10 combined by Richardson extrapolation (the h²
        // term cancels): the swing-ups' third derivatives (about 3e5 along one pendulum
        // control) make a plain difference at h = 1e-5 wrong by 1e-5
        let mut grad = 0.0f64;
        let central = |i: usize, h: f64| {
            let (mut a, mut b) = (u.clone(), u.clone());
            a[i] += h;
            b[i] -= h;
            (eval(&a).2 - eval(&b).2) / (2.0 * h)
        };
        for i in 0..u.len() {
            let h = 1e-4 * u[i].abs().max(1.0);
            let d = (100.0 * central(i, h / 10.0) - central(i, h)) / 99.0;
            grad = grad.max(d.abs());
        }
        let min_mu = m
            .ineq
            .iter()
            .chain(&m.bounds)
            .fold(0.0f64, |a, v| a.min(*v));
        (grad, viol, comp, min_mu)
    }
}

#[test]
fn kkt_conditions_hold_by_finite_differences_at_the_returned_solutions() {
    // (the limited cart-pole is left to the agreement of the six methods above: its cost's
    // second derivative along one control reaches 4.7e9, and no difference step resolves
    // its gradient to 1e-5)
    let cases: [(&str, &[(&str, &str)]); 3] = [
        ("pendulum", &[("u_max", "4")]),
        ("pendulum-reach", &[]),
        ("unicycle-obstacles", &[]),
    ];
    for (name, kv) in cases {
        let b = build(name, kv);
        for treatment in [
            BoundsTreatment::StageQp,
            BoundsTreatment::AugmentedLagrangian,
        ] {
            let mut o = Method::Ddp.options();
            o.constraints.bounds = treatment;
            o.constraints.stationarity_tol = 1e-8;
            o.constraints.violation_tol = 1e-8;
            // (limits alone in the stage QP are one engine solve with its own tolerance)
            o.stopping.gradient_tol = 1e-8;
            let (r, _, _) = solve(&b, o, false);
            assert!(r.status.converged(), "{name} {treatment:?}: {:?}", r.status);
            let (grad, viol, comp, min_mu) = b.visit(Kkt(&r));
            assert!(grad <= 1e-5, "{name} {treatment:?}: |dL/dU| = {grad:e}");
            assert!(viol <= 1e-5, "{name} {treatment:?}: violation {viol:e}");
            assert!(
                comp <= 1e-5,
                "{name} {treatment:?}: complementarity {comp:e}"
            );
            assert!(min_mu >= 0.0, "{name} {treatment:?}: multiplier {min_mu}");
            // the solver's own stationarity agrees with the independent one
            assert!(r.constraints.as_ref().unwrap().stationarity <= 1e-8 * r.cost.abs().max(1.0));
        }
    }
}

#[test]
fn infinite_limits_change_nothing() {
    // the box code with no finite limit reproduces the unconstrained solve bit for bit
    let b = build("pendulum", &[]);
    struct Both;
    impl Visitor for Both {
        type Output = ();
        fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) {
            let inf = p
                .clone()
                .with_control_bounds(&[f64::NEG_INFINITY], &[f64::INFINITY])
                .unwrap();
            let u0 = vec![0.0; p.horizon()];
            for m in Method::ALL {
                let a = stagewise::solve(p, m.options(), &u0, &mut NoObserver).unwrap();
                let b = stagewise::solve(&inf, m.options(), &u0, &mut NoObserver).unwrap();
                assert_eq!(a.iterations, b.iterations, "{m:?}");
                assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "{m:?}");
                assert_eq!(a.controls, b.controls, "{m:?}");
                assert_eq!(a.feedback, b.feedback, "{m:?}");
            }
        }
    }
    b.visit(Both);
}

/// `x' = x + 0.1 u`, `c = u²` (the tests of bad input).
#[derive(Clone, Debug)]
struct Line;
impl AdModel for Line {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0] * 0.1;
        u[0] * u[0]
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x[0] * x[0]
    }
}

/// `g = x - 1 <= 0` at every stage; NaN (value or Jacobian) at stage 3 when asked.
struct Poisoned {
    value: bool,
}
impl Constraints for Poisoned {
    fn dims(&self, _at: At) -> ConstraintDims {
        ConstraintDims { eq: 0, ineq: 1 }
    }
    fn evaluate(&self, at: At, x: &[f64], _u: &[f64], _eq: &mut [f64], ineq: &mut [f64]) {
        ineq[0] = if self.value && at == At::Stage(3) {
            f64::NAN
        } else {
            x[0] - 1.0
        };
    }
    fn jacobians(
        &self,
        at: At,
        _x: &[f64],
        _u: &[f64],
        out: &mut stagewise::model::ConstraintJacobians,
    ) {
        out.blocks_mut().ineq_x[(0, 0)] = if at == At::Stage(3) { f64::NAN } else { 1.0 };
    }
    fn name(&self, _at: At, _eq: bool, _index: usize) -> String {
        "x <= 1".into()
    }
}

#[test]
fn bad_input_is_a_typed_error_naming_the_stage_and_the_constraint() {
    let p = Problem::new(AutoDiff(Line), vec![0.0], 10).unwrap();
    // bounds
    assert!(matches!(
        p.clone().with_control_bounds(&[1.0], &[-1.0]),
        Err(ModelError::InvalidBound {
            stage: 0,
            index: 0,
            ..
        })
    ));
    let mut lo = vec![-1.0; 10];
    lo[7] = f64::NAN;
    let e = p.clone().with_control_bounds(&lo, &[1.0; 10]).unwrap_err();
    assert!(
        matches!(e, ModelError::InvalidBound { stage: 7, .. }),
        "{e}"
    );
    assert!(
        e.to_string().contains("u_7[0]") && e.to_string().contains("NaN"),
        "{e}"
    );
    let e = p
        .clone()
        .with_control_bounds(&[-1.0; 3], &[1.0; 3])
        .unwrap_err();
    assert!(matches!(e, ModelError::BoundsLength { got: 3, .. }), "{e}");
    // too many terminal equalities for one state
    struct Two;
    impl AdConstraints for Two {
        fn dims(&self, at: At) -> ConstraintDims {
            ConstraintDims {
                eq: if at == At::Terminal { 2 } else { 0 },
                ineq: 0,
            }
        }
        fn evaluate<D: Scalar>(&self, _: At, x: &[D], _: &[D], eq: &mut [D], _: &mut [D]) {
            if !eq.is_empty() {
                eq[0] = x[0];
                eq[1] = x[0] - 1.0;
            }
        }
    }
    let e = p.clone().with_constraints(AutoDiff(Two)).unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::TooManyEqualities {
                count: 2,
                limit: 1,
                ..
            }
        ),
        "{e}"
    );
    // a constraint returning NaN: an error naming it and its stage, before any iteration
    let bad = p
        .clone()
        .with_constraints(Poisoned { value: true })
        .unwrap();
    // (both treatments of general constraints)
    for treatment in [BoundsTreatment::StageQp, BoundsTreatment::InteriorPoint] {
        let mut o = Method::Ddp.options();
        o.constraints.bounds = treatment;
        let e = stagewise::solve(&bad, o, &[0.0; 10], &mut NoObserver).unwrap_err();
        assert!(
            matches!(&e, SolverError::Model(ModelError::NonFiniteConstraint { name, what: "value", at }) if name == "x <= 1" && at == "stage 3"),
            "{treatment:?}: {e}"
        );
        // a NaN Jacobian: named too
        let bad = p
            .clone()
            .with_constraints(Poisoned { value: false })
            .unwrap();
        let e = stagewise::solve(&bad, o, &[0.0; 10], &mut NoObserver).unwrap_err();
        assert!(
            matches!(&e, SolverError::Model(ModelError::NonFiniteConstraint { what: "g_x", at, .. }) if at == "stage 3"),
            "{treatment:?}: {e}"
        );
    }
    // options
    let limited = p.clone().with_control_bounds(&[-1.0], &[1.0]).unwrap();
    let mut kkt = Method::StagewiseNewton.options();
    kkt.step = StepSolver::Kkt;
    kkt.regularization = stagewise::Regularization::None;
    assert!(matches!(
        stagewise::Solver::new(&limited, kkt, &[0.0; 10]),
        Err(SolverError::Unsupported {
            by: "the sparse KKT step",
            ..
        })
    ));
    for (field, change) in [
        (
            "constraints.violation_tol",
            (|o: &mut Options| o.constraints.violation_tol = f64::NAN) as fn(&mut Options),
        ),
        ("constraints.penalty_factor", |o: &mut Options| {
            o.constraints.penalty_factor = 1.0
        }),
        ("constraints.penalty_max", |o: &mut Options| {
            o.constraints.penalty_max = 0.5
        }),
        ("constraints.max_outer_iterations", |o: &mut Options| {
            o.constraints.max_outer_iterations = 0
        }),
    ] {
        let mut o = Method::Ddp.options();
        change(&mut o);
        let e = stagewise::solve(&limited, o, &[0.0; 10], &mut NoObserver).unwrap_err();
        assert!(
            matches!(e, SolverError::InvalidOption { field: f, .. } if f == field),
            "{field}: {e}"
        );
    }
}

#[test]
fn infeasible_constraints_end_at_the_penalty_limit_with_the_best_iterate() {
    // x_T = 1 is out of reach with |u| <= 1 over 5 steps of 0.1 u (|x_T| <= 0.5)
    struct Reach;
    impl AdConstraints for Reach {
        fn dims(&self, at: At) -> ConstraintDims {
            ConstraintDims {
                eq: usize::from(at == At::Terminal),
                ineq: 0,
            }
        }
        fn evaluate<D: Scalar>(&self, at: At, x: &[D], _: &[D], eq: &mut [D], _: &mut [D]) {
            if at == At::Terminal {
                eq[0] = x[0] - 1.0;
            }
        }
    }
    let p = Problem::new(AutoDiff(Line), vec![0.0], 5)
        .unwrap()
        .with_control_bounds(&[-1.0], &[1.0])
        .unwrap()
        .with_constraints(AutoDiff(Reach))
        .unwrap();
    // the augmented Lagrangian's (the interior point's locally infeasible status is ipm.rs's)
    let mut o = Method::Ddp.options();
    o.constraints.bounds = BoundsTreatment::StageQp;
    let r = stagewise::solve(&p, o, &[0.0; 5], &mut NoObserver).unwrap();
    assert_eq!(r.status, Status::PenaltyLimit);
    // the best iterate: as close as the limits allow, u = 1 throughout, violation 0.5
    assert!(
        (r.max_violation() - 0.5).abs() < 1e-9,
        "{}",
        r.max_violation()
    );
    assert!(r.controls.iter().all(|u| *u == 1.0));
}

/// `x' = x + u`, `c = -u²`: concave in the control, bounded only by `|u| <= 1`.
#[derive(Clone, Debug)]
struct Concave;
impl AdModel for Concave {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0];
        -(u[0] * u[0])
    }
    fn terminal<D: Scalar>(&self, _x: &[D]) -> D {
        D::from(0.0)
    }
}

#[test]
fn every_regularization_reaches_the_limits_of_a_concave_stage() {
    // Q_uu = -2 at every stage: the regularizations convexify it (Levenberg-Marquardt by μ,
    // the shift by β, eigen-shift by |λ|, the box QP then on V|Λ|V'), and the minimum over the
    // box is |u| = 1 everywhere, J = -T
    use stagewise::Regularization;
    let p = Problem::new(AutoDiff(Concave), vec![0.0], 10)
        .unwrap()
        .with_control_bounds(&[-1.0], &[1.0])
        .unwrap();
    for reg in [
        Regularization::LevenbergMarquardt {
            initial: 0.0,
            min: 1e-6,
            max: 1e10,
            factor: 1.6,
        },
        Regularization::ShiftIfIndefinite { margin: 1e-6 },
        Regularization::EigenShift { delta: 1e-6 },
    ] {
        for m in Method::ALL {
            for fixed in [true, false] {
                let mut o = m.options();
                o.regularization = reg;
                o.fixed_size_kernels = fixed;
                let r = stagewise::solve(&p, o, &[0.1; 10], &mut NoObserver).unwrap();
                assert!(r.status.converged(), "{reg:?} {m:?}: {:?}", r.status);
                assert_eq!(
                    r.cost,
                    -10.0,
                    "{reg:?} {m:?}: {:?} {:?}",
                    r.controls,
                    r.trace.len()
                );
                assert!(r.controls.iter().all(|u| u.abs() == 1.0), "{reg:?} {m:?}");
                // every control clamped: no feedback
                assert!(r.feedback.iter().all(|k| *k == 0.0), "{reg:?} {m:?}");
            }
        }
    }
}

/// Issue 26: the interior-point method on every constrained built-in, every method, from
/// start 1, against IPOPT's optimum (`tools/ipm_reference.py`, tol 1e-12): converged, the
/// violation at most 1e-8 and the cost within 1e-8 (relative) of IPOPT's. `unicycle-min-time`
/// has many local optima (IPOPT finds ten from twenty random starts, 2.1477 to 2.859, and
/// FATROP another one, 2.14923, from start 1): there the methods' costs are within 1e-3 of
/// IPOPT's 2.147656 and the KKT test below checks that their points are stationary. The
/// Gauss-Newton methods (iLQR, and Hybrid once it switched) converge linearly: they may end
/// at IPOPT's "acceptable" level (1e-6) instead, and on unicycle-min-time they reach neither
/// in 500 iterations (the note lists it); they are checked on the other five.
#[test]
fn the_interior_point_method_reaches_ipopts_optimum_with_every_method() {
    type Case = (
        &'static str,
        &'static [(&'static str, &'static str)],
        f64,
        f64,
    );
    let cases: [Case; 6] = [
        ("pendulum", &[("u_max", "4")], IPOPT_PENDULUM_UMAX4, 1e-8),
        ("cartpole", &[("u_max", "20")], IPOPT_CARTPOLE_UMAX20, 1e-8),
        ("pendulum-reach", &[], IPOPT_PENDULUM_REACH, 1e-8),
        ("unicycle-obstacles", &[], IPOPT_UNICYCLE, 1e-8),
        ("cartpole-swingup", &[], IPOPT_CARTPOLE_SWINGUP, 1e-8),
        ("unicycle-min-time", &[], IPOPT_UNICYCLE_MIN_TIME, 1e-3),
    ];
    for (name, kv, optimum, tol) in cases {
        let b = build(name, kv);
        let u0 = b.start(1).unwrap();
        for m in Method::ALL {
            let gauss_newton = matches!(m, Method::Ilqr | Method::Hybrid);
            if gauss_newton && name == "unicycle-min-time" {
                continue;
            }
            let r = b.solve(ipm_options(m), &u0, &mut NoObserver).unwrap();
            let ok =
                r.status == Status::Converged || (gauss_newton && r.status == Status::Acceptable);
            assert!(
                ok,
                "{name} {m:?}: {} after {} iterations",
                r.status, r.iterations
            );
            let v = r.max_violation();
            assert!(v <= 1e-8, "{name} {m:?}: violation {v:e}");
            let tol = if r.status == Status::Converged {
                tol
            } else {
                tol.max(1e-7)
            };
            let e = rel(r.cost, optimum);
            assert!(
                e < tol,
                "{name} {m:?}: J = {} against IPOPT {optimum} ({e:e})",
                r.cost
            );
            assert!(r.trace.iter().all(|t| t.barrier.is_some()));
        }
    }
}

/// Issue 26: the KKT conditions at the interior-point method's solutions, by the finite
/// differences of [`Kkt`] (the true objective and constraints along the rollout of the
/// returned controls, with the returned multipliers), for the exact-curvature methods.
#[test]
fn kkt_conditions_hold_by_finite_differences_at_the_interior_point_solutions() {
    let cases: [(&str, &[(&str, &str)]); 4] = [
        ("pendulum", &[("u_max", "4")]),
        ("pendulum-reach", &[]),
        ("unicycle-obstacles", &[]),
        ("unicycle-min-time", &[]),
    ];
    for (name, kv) in cases {
        let b = build(name, kv);
        let u0 = b.start(1).unwrap();
        for m in [
            Method::Ddp,
            Method::StagewiseNewton,
            Method::Mixed,
            Method::Sqp,
        ] {
            let r = b.solve(ipm_options(m), &u0, &mut NoObserver).unwrap();
            assert_eq!(r.status, Status::Converged, "{name} {m:?}");
            // the gaps are closed to the convergence test's primal tolerance (1e-8, the gaps
            // among its rows: SN and SQP close them by the linear step): the rollout of the
            // controls is the returned trajectory to that tolerance
            assert!(r.max_gap <= 1e-8, "{name} {m:?}: gap {:e}", r.max_gap);
            let (grad, viol, comp, min_mu) = b.visit(Kkt(&r));
            assert!(grad <= 1e-5, "{name} {m:?}: |dL/dU| = {grad:e}");
            assert!(viol <= 1e-7, "{name} {m:?}: violation {viol:e}");
            assert!(comp <= 1e-6, "{name} {m:?}: complementarity {comp:e}");
            assert!(min_mu >= 0.0, "{name} {m:?}: multiplier {min_mu}");
        }
    }
}

/// Issue 26: SQP's interior-point iterates are IPOPT's. IPOPT's objective, primal and dual
/// infeasibility at every fourth iteration (`python3 tools/ipm_reference.py --trace`, IPOPT
/// 3.14 through CasADi 3.8.2, tol 1e-8, zero initial constraint multipliers as stagewise
/// starts) against SQP's trace from the same start, as long as the two agree before rounding
/// separates them (cartpole-swingup: both take 109 iterations; unicycle-min-time, whose steps
/// carry regularizations of 1e2 to 1e5, drifts apart at iteration 18). The inequality rows'
/// multipliers `y` (stepped with the primal step, zero at the start) apart from the slacks'
/// bound multipliers `z` and the regularization of the slacks make these agree: with one
/// multiplier for both, unicycle-min-time's dual infeasibility at the start was 10.0 against
/// IPOPT's 1.01.
#[test]
fn sqp_takes_ipopts_interior_point_iterates() {
    type Row = (usize, f64, f64, f64);
    let swingup: &[Row] = &[
        (0, 1.4804406602e+02, 3.141593e+00, 3.061959e+00),
        (4, 1.8328489298e+02, 1.852671e+00, 5.767352e+00),
        (8, 1.9733911618e+02, 1.397154e+00, 4.755459e+00),
        (12, 2.0420573904e+02, 1.020530e+00, 6.744263e+00),
        (16, 2.0471539842e+02, 7.809945e-01, 1.359462e+01),
        (20, 2.0553618849e+02, 6.710813e-01, 2.253798e+01),
        (24, 2.0370071405e+02, 5.027603e-01, 9.109603e+00),
        (28, 2.0383942105e+02, 4.889108e-01, 3.535491e+01),
        (32, 1.9853567902e+02, 4.195449e-01, 1.684330e+01),
        (36, 1.8329316076e+02, 1.191373e+00, 4.415322e+00),
    ];
    let min_time: &[Row] = &[
        (0, 4.0400000000e+00, 1.000000e+00, 1.010000e+00),
        (4, 3.8208911283e+00, 6.584984e-01, 1.541563e+03),
        (8, 3.7761082317e+00, 5.389667e-01, 6.299073e+04),
        (12, 3.7683261836e+00, 4.361255e-01, 5.340298e+04),
        (16, 3.7736107979e+00, 3.908830e-01, 5.246334e+04),
    ];
    for (name, rows) in [
        ("cartpole-swingup", swingup),
        ("unicycle-min-time", min_time),
    ] {
        let b = build(name, &[]);
        let o = ipm_options(Method::Sqp);
        let r = b.solve(o, &b.start(1).unwrap(), &mut NoObserver).unwrap();
        for &(k, obj, inf_pr, inf_du) in rows {
            let t = &r.trace[k];
            let bar = t.barrier.as_ref().expect("an interior-point record");
            assert!(
                rel(t.cost, obj) < 1e-6,
                "{name} iteration {k}: J {} against IPOPT's {obj}",
                t.cost
            );
            assert!(
                rel(bar.inf_pr, inf_pr) < 1e-4,
                "{name} iteration {k}: inf_pr {} against IPOPT's {inf_pr}",
                bar.inf_pr
            );
            assert!(
                rel(bar.inf_du, inf_du) < 1e-3,
                "{name} iteration {k}: inf_du {} against IPOPT's {inf_du}",
                bar.inf_du
            );
        }
    }
}

/// Issue 26: DDP's interior-point iterations within 1.5x of FATROP's on every constrained
/// built-in from start 1 (FATROP's counts: `tools/ipm_reference.py`, FATROP through CasADi
/// 3.8.2, tol 1e-8), and DDP converging from random starts on `unicycle-min-time`. Where
/// DDP's own term fails the inertia test its retries take the dynamics multipliers'
/// curvature (Newton's Lagrangian Hessian at the point, SQP's); with Gauss-Newton retries
/// DDP took 346 iterations here and converged from 1 of the 10 random starts.
#[test]
fn ddp_takes_at_most_one_and_a_half_times_fatrops_iterations() {
    type Case = (&'static str, &'static [(&'static str, &'static str)], usize);
    let cases: [Case; 6] = [
        ("pendulum", &[("u_max", "4")], 48),
        ("cartpole", &[("u_max", "20")], 104),
        ("pendulum-reach", &[], 33),
        ("unicycle-obstacles", &[], 185),
        ("cartpole-swingup", &[], 110),
        ("unicycle-min-time", &[], 111),
    ];
    let ipm = || ipm_options(Method::Ddp);
    for (name, kv, fatrop) in cases {
        let b = build(name, kv);
        let r = b
            .solve(ipm(), &b.start(1).unwrap(), &mut NoObserver)
            .unwrap();
        assert_eq!(r.status, Status::Converged, "{name}");
        assert!(
            2 * r.iterations <= 3 * fatrop,
            "{name}: {} iterations against FATROP's {fatrop}",
            r.iterations
        );
    }
    let b = build("unicycle-min-time", &[]);
    let converged = (1..=10)
        .filter(|&seed| {
            let r = b.solve(ipm(), &b.random_start(seed), &mut NoObserver);
            r.unwrap().status == Status::Converged
        })
        .count();
    assert!(converged >= 9, "{converged} of 10 random starts converged");
}
