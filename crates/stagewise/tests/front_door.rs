//! Issue 25, item 1: one front door. `stagewise::solve` honours every constraint a problem
//! states, for every method; `Solver` (the step-level engine) refuses what it cannot honour
//! with a typed error instead of dropping it.
//!
//! Reference, independent of the solver: the double integrator's optimum with the limits
//! slack is the minimum-norm control that reaches `x_T`, `u = G' (G G')^{-1} x_T` with
//! `G = [A^{T-1} B, ..., B]`, solved densely below (faer's LU of the 2x2 Gram matrix).

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::model::{AdConstraints, At, ConstraintDims};
use stagewise::{solve, BoundsTreatment, Method, NoObserver, Problem, Solver, SolverError, Status};

const DT: f64 = 0.05;
const T: usize = 100;

/// x = (position, velocity), x' = (p + dt v, v + dt u), c = 0.5 u² dt.
struct DoubleIntegrator;
impl AdModel for DoubleIntegrator {
    fn nx(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + x[1] * DT;
        next[1] = x[1] + u[0] * DT;
        u[0] * u[0] * (0.5 * DT)
    }
    fn terminal<D: Scalar>(&self, _x: &[D]) -> D {
        D::from(0.0)
    }
}

/// x_T = (1, 0); position <= 1.05 at every stage.
struct Reach;
impl AdConstraints for Reach {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Terminal => ConstraintDims { eq: 2, ineq: 1 },
            At::Stage(_) => ConstraintDims { eq: 0, ineq: 1 },
        }
    }
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], ineq: &mut [D]) {
        if at == At::Terminal {
            eq[0] = x[0] - 1.0;
            eq[1] = x[1];
        }
        ineq[0] = x[0] - 1.05;
    }
}

fn problem() -> Problem<AutoDiff<DoubleIntegrator>> {
    Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], T)
        .unwrap()
        .with_control_bounds(&[-2.0], &[2.0])
        .unwrap()
        .with_constraints(AutoDiff(Reach))
        .unwrap()
}

/// The minimum-norm control reaching x_T = (1, 0) from 0, its cost and `y = (G G')^{-1} x_T`,
/// by a dense solve.
fn reference() -> (Vec<f64>, f64, [f64; 2]) {
    // column t of G: A^{T-1-t} B with A = [1 dt; 0 1], B = [0; dt]:
    // A^k B = (k dt², dt)
    let g: Vec<[f64; 2]> = (0..T).map(|t| [(T - 1 - t) as f64 * DT * DT, DT]).collect();
    let gram = faer::Mat::from_fn(2, 2, |i, j| g.iter().map(|c| c[i] * c[j]).sum::<f64>());
    let rhs = faer::Mat::from_fn(2, 1, |i, _| [1.0, 0.0][i]);
    let y = faer::linalg::solvers::Solve::solve(&gram.partial_piv_lu(), &rhs);
    let u: Vec<f64> = g
        .iter()
        .map(|c| c[0] * y[(0, 0)] + c[1] * y[(1, 0)])
        .collect();
    let cost = 0.5 * DT * u.iter().map(|v| v * v).sum::<f64>();
    (u, cost, [y[(0, 0)], y[(1, 0)]])
}

/// `max_i |a_i - b_i|`.
fn max_difference(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

#[test]
fn the_reference_is_the_continuous_transfer_to_discretization_error() {
    let (u, cost, _) = reference();
    // the continuous minimum-energy transfer costs 6/125; the limits are slack
    assert!((cost - 6.0 / 125.0).abs() < 2e-3, "{cost}");
    assert!(u.iter().all(|v| v.abs() < 2.0));
}

#[test]
fn general_constraints_through_solve_reach_the_dense_optimum_with_every_method() {
    let p = problem();
    let (u_ref, j_ref, y_ref) = reference();
    for m in Method::ALL {
        for treatment in [
            BoundsTreatment::StageQp,
            BoundsTreatment::AugmentedLagrangian,
        ] {
            let mut o = m.options();
            o.constraints.bounds = treatment;
            let r = solve(&p, o, &[0.0; T], &mut NoObserver).unwrap();
            let what = format!("{m} {}", treatment.name());
            assert_eq!(r.status, Status::Converged, "{what}: {}", r.status);
            let c = r.constraints.as_ref().expect("a constrained result");
            assert!(c.max_violation <= 1e-6, "{what}: {}", c.max_violation);
            assert_eq!(c.treatment, treatment);
            assert!(!c.outer.is_empty());
            // the AL's optimum sits off the constraint by at most the violation: its cost
            // within |λ|_1 · violation of the true optimum's (to first order; twice that)
            let m = r.multipliers().unwrap();
            let lam1: f64 = m.eq.iter().chain(&m.ineq).map(|v| v.abs()).sum();
            let bound = 2.0 * lam1 * c.max_violation + 1e-12;
            assert!(
                (r.cost - j_ref).abs() <= bound,
                "{what}: {} vs {j_ref} (bound {bound:e})",
                r.cost
            );
            let du = max_difference(&r.controls, &u_ref);
            assert!(du < 1e-3, "{what}: controls off by {du}");
            let x_t = &r.states[2 * T..2 * T + 2];
            assert!(
                (x_t[0] - 1.0).abs() <= 1e-6 && x_t[1].abs() <= 1e-6,
                "{what}: {x_t:?}"
            );
            // total iterations are the inner ones of every outer iteration
            let inner: usize = c.outer.iter().map(|o| o.inner_iterations).sum();
            assert_eq!(r.iterations, inner, "{what}");
            // the terminal equalities' multipliers are -dJ*/dx_T: with J* = dt/2 |u|² and
            // u = G' y, G G' y = x_T, dJ*/dx_T = dt y (the dense solve's y)
            let lam = m.eq(T);
            for (l, y) in lam.iter().zip(&y_ref) {
                assert!(
                    (l + DT * y).abs() <= 1e-3 * (DT * y).abs(),
                    "{what}: {lam:?} vs {y_ref:?}"
                );
            }
        }
    }
}

/// The default treatment (`BoundsTreatment::Automatic`): the interior point for the
/// exact-curvature methods, to the dense optimum at its tolerance (controls to 1e-6, cost to
/// 1e-9 relative), the augmented Lagrangian for iLQR and Hybrid; the stage QP for a problem
/// with limits only (the same problem without its general constraints).
#[test]
fn the_default_treatment_is_the_interior_point_for_exact_curvature_methods() {
    let p = problem();
    let limits_only = Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], T)
        .unwrap()
        .with_control_bounds(&[-2.0], &[2.0])
        .unwrap();
    let (u_ref, j_ref, _) = reference();
    for m in Method::ALL {
        let gauss_newton = matches!(m, Method::Ilqr | Method::Hybrid);
        let r = solve(&p, m.options(), &[0.0; T], &mut NoObserver).unwrap();
        assert_eq!(r.status, Status::Converged, "{m}: {}", r.status);
        let c = r.constraints.as_ref().unwrap();
        let expected = if gauss_newton {
            BoundsTreatment::StageQp
        } else {
            BoundsTreatment::InteriorPoint
        };
        assert_eq!(c.treatment, expected, "{m}");
        if !gauss_newton {
            assert!(c.max_violation <= 1e-8, "{m}");
            assert!(
                (r.cost - j_ref).abs() <= 1e-9 * j_ref,
                "{m}: {} vs {j_ref}",
                r.cost
            );
            let du = max_difference(&r.controls, &u_ref);
            assert!(du < 1e-6, "{m}: controls off by {du}");
        }
        let r = solve(&limits_only, m.options(), &[0.0; T], &mut NoObserver).unwrap();
        assert_eq!(
            r.constraints.unwrap().treatment,
            BoundsTreatment::StageQp,
            "{m}"
        );
    }
    // "auto" names it
    assert_eq!(
        "auto".parse::<BoundsTreatment>(),
        Ok(BoundsTreatment::Automatic)
    );
}

#[test]
fn the_engine_solver_refuses_general_constraints_for_every_method() {
    let p = problem();
    for m in Method::ALL {
        let e = Solver::new(&p, m.options(), &[0.0; T])
            .err()
            .expect("refused");
        assert!(
            matches!(
                e,
                SolverError::Unsupported {
                    what: "general constraints",
                    ..
                }
            ),
            "{m}: {e}"
        );
        assert!(e.to_string().contains("stagewise::solve"), "{e}");
    }
    // control limits only, asked for in the augmented Lagrangian: the engine cannot
    let limited = Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], T)
        .unwrap()
        .with_control_bounds(&[-2.0], &[2.0])
        .unwrap();
    let mut o = Method::Ddp.options();
    o.constraints.bounds = BoundsTreatment::AugmentedLagrangian;
    assert!(matches!(
        Solver::new(&limited, o, &[0.0; T]),
        Err(SolverError::Unsupported { .. })
    ));
    // while the front door honours it
    let r = solve(&limited, o, &[0.0; T], &mut NoObserver).unwrap();
    assert!(r.status.converged(), "{}", r.status);
    assert_eq!(
        r.constraints.unwrap().treatment,
        BoundsTreatment::AugmentedLagrangian
    );
}

#[test]
fn names_parse_in_one_place() {
    for m in Method::ALL {
        assert_eq!(m.name().parse::<Method>().unwrap(), m);
        assert_eq!(m.to_string(), m.name());
    }
    let e = "newton".parse::<Method>().unwrap_err();
    assert_eq!(
        e.to_string(),
        "unknown method `newton`; choose ilqr, ddp, sn, mixed, sqp or hybrid"
    );
    assert_eq!(
        "al".parse::<BoundsTreatment>().unwrap(),
        BoundsTreatment::AugmentedLagrangian
    );
    assert!("lm".parse::<stagewise::Regularization>().is_ok());
    assert!("kkt".parse::<stagewise::StepSolver>().is_ok());
    assert_eq!(
        Status::NonFiniteDerivatives { stage: 3 }.to_string(),
        "non-finite derivatives at stage 3"
    );
}
