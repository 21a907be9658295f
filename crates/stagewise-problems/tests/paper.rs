//! Values the paper publishes, reproduced by the engine.

use stagewise::{solve, Method, NoObserver, Regularization, Status};
use stagewise_problems::{Builtin, Instance};

/// Iterations until the cost agrees with `j_star` to 7 significant digits (the precision the
/// paper prints): `|J_k - J*| <= 5e-7 |J*|`.
fn iterations_to_7_digits(costs: &[f64], j_star: f64) -> usize {
    costs
        .iter()
        .position(|c| (c - j_star).abs() <= 5e-7 * j_star.abs())
        .expect("reaches J*")
}

#[test]
fn test_problem_3_ilqr_unregularized_reaches_the_papers_optimum() {
    // Table tab:test_problem_3_results_alt: n=100, m=50, T=20, mu=1/20, iLQR, no
    // regularization: J* = 58.32139 in 6 iterations, from start 1.
    let b = Builtin::build("tp3-t20", &[]).unwrap();
    let Instance::Tp3(p) = b.instance() else {
        unreachable!()
    };
    let mut o = Method::Ilqr.options();
    o.regularization = Regularization::None;
    let r = solve(p, o, &b.start(1).unwrap(), &mut NoObserver).unwrap();
    assert!(r.status.converged(), "{:?}", r.status);
    assert!((r.cost - 58.32139).abs() < 1e-5, "J* = {}", r.cost);
    // no regularization was applied and Q_uu stayed positive definite (Proposition 1)
    assert!(r
        .trace
        .iter()
        .all(|t| t.regularization == 0.0 && t.quu_not_pd == 0));
    let mut costs: Vec<f64> = r.trace.iter().map(|t| t.cost).collect();
    costs.push(r.cost);
    assert_eq!(iterations_to_7_digits(&costs, r.cost), 6);
}

#[test]
fn every_method_reaches_the_same_test_problem_3_optimum_with_its_default_regularization() {
    let b = Builtin::build("tp3-t20", &[]).unwrap();
    let Instance::Tp3(p) = b.instance() else {
        unreachable!()
    };
    for m in Method::ALL {
        let r = solve(p, m.options(), &b.start(1).unwrap(), &mut NoObserver).unwrap();
        assert!(
            matches!(r.status, Status::Converged(_)),
            "{m:?}: {:?}",
            r.status
        );
        assert!((r.cost - 58.32138114).abs() < 1e-7, "{m:?}: {}", r.cost);
    }
}
