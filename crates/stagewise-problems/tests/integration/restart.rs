//! `Solver::restart` starts the next solve as `Solver::new` would from the current controls:
//! a solver stopped after a few iterations (its Levenberg-Marquardt state, step memory,
//! Newton-SQP multipliers and gains changed) and restarted gives, bit for bit, the solve of a
//! new solver built at the controls it stopped at. The augmented-Lagrangian outer loop relies
//! on it (one solver for every outer iteration, output byte-identical to building a solver
//! per outer iteration); this checks it on the engine alone, for every method.

use stagewise::derivatives::AdModel;
use stagewise::{Differentiable, Method, NoObserver, Problem, Solver};
use stagewise_problems::{Builtin, Visitor};

struct Compare(Method);

impl Visitor for Compare {
    type Output = ();
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) {
        let m = self.0;
        let mut first = m.options();
        first.stopping.max_iterations = 4;
        first.threads = Some(1);
        let mut then = first;
        then.stopping.max_iterations = 300;
        let u0 = vec![0.0; p.horizon() * p.nu()];
        let mut reused = Solver::new(p, first, &u0).unwrap();
        reused.solve(&mut NoObserver).unwrap();
        let stopped_at = reused.controls().to_vec();
        reused.restart(then).unwrap();
        let a_status = reused.solve(&mut NoObserver).unwrap();
        let a = reused.result();
        let mut fresh = Solver::new(p, then, &stopped_at).unwrap();
        let b_status = fresh.solve(&mut NoObserver).unwrap();
        let b = fresh.result();
        assert_eq!(a_status, b_status, "{m:?}");
        assert_eq!(a.iterations, b.iterations, "{m:?}");
        assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "{m:?}");
        assert_eq!(a.controls, b.controls, "{m:?}");
        assert_eq!(a.feedback, b.feedback, "{m:?}");
        let steps = |r: &stagewise::SolveResult| -> Vec<(u64, u64, f64)> {
            r.trace
                .iter()
                .map(|t| (t.cost.to_bits(), t.alpha.to_bits(), t.regularization))
                .collect()
        };
        assert_eq!(steps(&a), steps(&b), "{m:?}");
    }
}

#[test]
fn a_restarted_solver_solves_as_a_new_one() {
    for name in ["pendulum", "cartpole"] {
        let b = Builtin::build(name, &[]).unwrap();
        for m in Method::ALL {
            b.visit(Compare(m));
        }
    }
}
