//! Values the paper publishes, reproduced by the engine.

use stagewise::{solve, Method, NoObserver, Regularization, Status};
use stagewise_problems::{Builtin, Instance};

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
    // iterations until |J_k - J*| <= 5e-7 |J*| (7 significant digits, as the paper prints)
    assert_eq!(r.iterations_to_digits(7), 6);
    let k = r.trace[6].cost;
    assert!(
        (k - r.cost).abs() <= 5e-7 * r.cost && (r.trace[5].cost - r.cost).abs() > 5e-7 * r.cost
    );
}

#[test]
fn every_method_reaches_the_same_test_problem_3_optimum_with_its_default_regularization() {
    let b = Builtin::build("tp3-t20", &[]).unwrap();
    let Instance::Tp3(p) = b.instance() else {
        unreachable!()
    };
    for m in Method::ALL {
        let r = solve(p, m.options(), &b.start(1).unwrap(), &mut NoObserver).unwrap();
        assert!(r.status == Status::Converged, "{m:?}: {:?}", r.status);
        assert!((r.cost - 58.32138114).abs() < 1e-7, "{m:?}: {}", r.cost);
    }
}
