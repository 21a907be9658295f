//! Two-sided inequality rows `lo <= g <= hi` ([`Constraints::ineq_bounds`]) and state bounds
//! ([`Problem::with_state_bounds`]), checked against IPOPT (`tools/double_integrator_reference.py`,
//! tol 1e-12 and bounds not relaxed, the problem written there from its definition) and, for the assembled rows
//! themselves, against values worked out by hand.
//!
//! The double integrator `x = (p, v)`, `x+ = (p + dt v + dt²/2 u, v + dt u)`, dt = 0.05,
//! T = 100, `J = Σ 0.5 u² dt`, `x_0 = (0, 0)`, `x_T = (1, 0)`:
//! - "doc": `|u| <= 2` (control limits), `p_t <= 1.05` (a state bound): J* = 0.048004800480048;
//! - "active": `-0.3 <= u <= 0.2` (a two-sided general row), `|v_t| <= 0.28` (two-sided state
//!   bounds), with 14 control rows and 19 velocity rows active: J* = 0.0493327092398461.

use stagewise::constrained::ipm;
use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::model::{AdConstraints, At, ConstraintDims, ConstraintJacobians};
use stagewise::{BoundsTreatment, Method, ModelError, NoObserver, Problem, Status};

const DT: f64 = 0.05;
const T: usize = 100;
const J_DOC: f64 = 0.048004800480048;
const J_ACTIVE: f64 = 0.0493327092398461;

#[derive(Debug, Clone)]
struct DoubleIntegrator;
impl AdModel for DoubleIntegrator {
    fn nx(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + x[1] * DT + u[0] * (0.5 * DT * DT);
        next[1] = x[1] + u[0] * DT;
        u[0] * u[0] * (0.5 * DT)
    }
    fn terminal<D: Scalar>(&self, _x: &[D]) -> D {
        D::from(0.0)
    }
}

/// `x_T = (1, 0)`, and with `range` the row `lo <= u_t <= hi` at every stage.
struct Reach {
    range: Option<(f64, f64)>,
}
impl AdConstraints for Reach {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Stage(_) => ConstraintDims {
                eq: 0,
                ineq: usize::from(self.range.is_some()),
            },
            At::Terminal => ConstraintDims { eq: 2, ineq: 0 },
        }
    }
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], u: &[D], eq: &mut [D], ineq: &mut [D]) {
        match at {
            At::Stage(_) => {
                if self.range.is_some() {
                    ineq[0] = u[0];
                }
            }
            At::Terminal => {
                eq[0] = x[0] - 1.0;
                eq[1] = x[1];
            }
        }
    }
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        if let (Some((l, h)), At::Stage(_)) = (self.range, at) {
            (lo[0], hi[0]) = (l, h);
        }
    }
}

fn doc_problem() -> Problem<AutoDiff<DoubleIntegrator>> {
    Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], T)
        .unwrap()
        .with_control_bounds(&[-2.0], &[2.0])
        .unwrap()
        .with_state_bounds(&[f64::NEG_INFINITY; 2], &[1.05, f64::INFINITY])
        .unwrap()
        .with_constraints(AutoDiff(Reach { range: None }))
        .unwrap()
}

fn active_problem() -> Problem<AutoDiff<DoubleIntegrator>> {
    // state bounds after the constraints: either order keeps both
    Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], T)
        .unwrap()
        .with_constraints(AutoDiff(Reach {
            range: Some((-0.3, 0.2)),
        }))
        .unwrap()
        .with_state_bounds(&[f64::NEG_INFINITY, -0.28], &[f64::INFINITY, 0.28])
        .unwrap()
}

#[test]
fn two_sided_rows_and_state_bounds_reach_ipopts_optimum_with_the_interior_point_method() {
    for (name, p, j_star) in [
        ("doc", doc_problem(), J_DOC),
        ("active", active_problem(), J_ACTIVE),
    ] {
        for method in [
            Method::Ilqr,
            Method::Ddp,
            Method::StagewiseNewton,
            Method::Sqp,
        ] {
            let mut o = method.options();
            o.constraints.bounds = BoundsTreatment::InteriorPoint;
            // at the default tol 1e-8 the barrier ends at mu ~ 1e-9, and the cost of this
            // small problem (J* = 0.05, 400 rows) sits 3.6e-8 above J* (7e-7 relative): within
            // the duality gap s'z, as it must for a convex problem, but not within 1e-8
            o.constraints.ipm.tol = 1e-10;
            let sol = ipm::solve(&p, &o, &[0.0; T], &mut NoObserver).unwrap();
            let r = &sol.result;
            let who = format!("{name}, {}", method.name());
            let gap: f64 = sol
                .point
                .slacks
                .iter()
                .zip(&sol.point.ineq)
                .map(|(s, z)| s * z)
                .sum();
            assert_eq!(r.status, Status::Converged, "{who}");
            assert!(r.max_violation() <= 1e-8, "{who}: {}", r.max_violation());
            let rel = (r.cost - j_star).abs() / j_star;
            assert!(
                rel <= 1e-8,
                "{who}: J = {} against IPOPT's {j_star}",
                r.cost
            );
            // weak duality: a feasible point's cost exceeds J* by at most the gap s'z
            assert!(r.cost - j_star <= gap + 1e-12, "{who}: gap {gap}");
            // the bounds hold at the returned states (within the tolerance)
            let v_max = r.states.chunks(2).map(|x| x[1].abs()).fold(0.0, f64::max);
            let limit = if name == "active" {
                0.28
            } else {
                f64::INFINITY
            };
            assert!(v_max <= limit + 1e-8, "{who}: |v| up to {v_max}");
        }
    }
}

#[test]
fn two_sided_rows_and_state_bounds_reach_ipopts_optimum_with_the_augmented_lagrangian() {
    for (name, p, j_star) in [
        ("doc", doc_problem(), J_DOC),
        ("active", active_problem(), J_ACTIVE),
    ] {
        let r = stagewise::solve(&p, Method::Ddp.options(), &[0.0; T], &mut NoObserver).unwrap();
        assert!(r.status.converged(), "{name}: {}", r.status);
        // the augmented Lagrangian stops at violation 1e-6: its cost is that close
        let rel = (r.cost - j_star).abs() / j_star;
        assert!(
            rel <= 1e-4,
            "{name}: J = {} against IPOPT's {j_star}",
            r.cost
        );
        assert!(r.max_violation() <= 1e-6, "{name}: {}", r.max_violation());
    }
}

/// `g = (u² + x_0, x_1)` with ranges `[-1, 2]` and `(-inf, 3]` at stage 0, and the state bound
/// `x_0 >= -0.5` (stages 1..T): the rows the solvers read, worked out by hand.
struct Curved;
impl AdConstraints for Curved {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Stage(_) => ConstraintDims { eq: 0, ineq: 2 },
            At::Terminal => ConstraintDims::default(),
        }
    }
    fn evaluate<D: Scalar>(&self, _at: At, x: &[D], u: &[D], _eq: &mut [D], ineq: &mut [D]) {
        ineq[0] = u[0] * u[0] + x[0];
        ineq[1] = x[1];
    }
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        if at != At::Terminal {
            (lo[0], hi[0]) = (-1.0, 2.0);
            hi[1] = 3.0;
        }
    }
}

#[test]
fn the_assembled_rows_are_the_finite_sides_of_each_range_then_the_state_bounds() {
    let p = Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], 3)
        .unwrap()
        .with_state_bounds(&[-0.5, f64::NEG_INFINITY], &[f64::INFINITY; 2])
        .unwrap()
        .with_constraints(AutoDiff(Curved))
        .unwrap();
    let set = p.constraints().unwrap();
    // stage 0: u² + x_0 - 2, -1 - (u² + x_0), x_1 - 3; stages 1, 2 add -0.5 - x_0
    assert_eq!(set.dims(0), ConstraintDims { eq: 0, ineq: 3 });
    assert_eq!(set.dims(1), ConstraintDims { eq: 0, ineq: 4 });
    assert_eq!(set.dims(3), ConstraintDims { eq: 0, ineq: 1 });
    let c = set.constraints();
    let (x, u) = ([0.25, -1.5], [2.0]);
    let mut g = [0.0; 4];
    c.evaluate(At::Stage(1), &x, &u, &mut [], &mut g);
    assert_eq!(g, [2.25, -5.25, -4.5, -0.75]);
    let names: Vec<String> = (0..4).map(|i| c.name(At::Stage(1), false, i)).collect();
    assert_eq!(
        names,
        ["g[0] <= 2", "g[0] >= -1", "g[1] <= 3", "x[0] >= -0.5"]
    );
    let mut jac = ConstraintJacobians::new(2, 1, set.max_dims());
    jac.reset(set.dims(1));
    c.jacobians(At::Stage(1), &x, &u, &mut jac);
    let gx: Vec<[f64; 2]> = (0..4)
        .map(|i| [jac.ineq_x()[(i, 0)], jac.ineq_x()[(i, 1)]])
        .collect();
    let gu: Vec<f64> = (0..4).map(|i| jac.ineq_u()[(i, 0)]).collect();
    assert_eq!(gx, [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]);
    assert_eq!(gu, [4.0, -4.0, 0.0, 0.0]);
    // curvature: only g[0]'s 2 at (u, u), weighted by the upper side's minus the lower's
    c.hessian(At::Stage(1), &x, &u, (&[], &[0.7, 0.2, 5.0, 9.0]), &mut jac);
    let h = jac.hessian();
    assert!(
        (h[(2, 2)] - 2.0 * (0.7 - 0.2)).abs() < 1e-12,
        "{:?}",
        h[(2, 2)]
    );
    assert_eq!((h[(0, 0)], h[(1, 1)], h[(0, 2)]), (0.0, 0.0, 0.0));
}

/// One row whose range `ineq_bounds` sets to `(lo, hi)` at stage 2.
struct Ranged(f64, f64);
impl AdConstraints for Ranged {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Stage(_) => ConstraintDims { eq: 0, ineq: 1 },
            At::Terminal => ConstraintDims::default(),
        }
    }
    fn evaluate<D: Scalar>(&self, _at: At, _x: &[D], u: &[D], _eq: &mut [D], ineq: &mut [D]) {
        ineq[0] = u[0];
    }
    fn ineq_bounds(&self, at: At, lo: &mut [f64], hi: &mut [f64]) {
        if at == At::Stage(2) {
            (lo[0], hi[0]) = (self.0, self.1);
        }
    }
}

#[test]
fn a_bad_range_is_an_error_naming_the_row_and_the_stage() {
    let p = Problem::new(AutoDiff(DoubleIntegrator), vec![0.0, 0.0], 5).unwrap();
    let inf = f64::INFINITY;
    for (lo, hi, reason) in [
        (1.0, 1.0, "equal"),
        (-inf, inf, "no finite side"),
        (2.0, 1.0, "above"),
        (f64::NAN, 1.0, "NaN"),
        (inf, inf, "empty"),
    ] {
        let e = p
            .clone()
            .with_constraints(AutoDiff(Ranged(lo, hi)))
            .unwrap_err();
        let text = e.to_string();
        assert!(matches!(e, ModelError::InvalidRange { .. }), "{text}");
        assert!(
            text.contains("g[0] at stage 2") && text.contains(reason),
            "{text}"
        );
    }
    let e = p
        .clone()
        .with_state_bounds(&[0.0, 1.0], &[1.0, 1.0])
        .unwrap_err();
    assert!(e.to_string().contains("x_1[1]"), "{e}");
    let e = p.with_state_bounds(&[0.0; 3], &[1.0; 3]).unwrap_err();
    assert!(e.to_string().contains("3 entries"), "{e}");
}
