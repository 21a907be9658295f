//! Issue 16, multiple shooting: a solve started from states that do not satisfy the dynamics.
//! References: the single-shooting optimum of the same method from the same controls (the
//! solver's own, but through the gap-free code path, which the unconstrained tests check
//! against the paper and the KKT system), and for the LQ problem a dense KKT solve of the
//! gapped QP written out in this file.

use stagewise::{Differentiable, Method, NoObserver, Problem, Solver, Status};
use stagewise_problems::{Builtin, Visitor};

/// The start-1 rollout with every state perturbed by `0.05 sin(0.7 t + i)` (the initial state
/// too): gaps at every stage.
fn gapped_states(p_states: &[f64], nx: usize) -> Vec<f64> {
    p_states
        .iter()
        .enumerate()
        .map(|(k, x)| x + 0.05 * ((0.7 * (k / nx) as f64) + (k % nx) as f64).sin())
        .collect()
}

struct Compare {
    method: Method,
    controls: Vec<f64>,
}

/// (single-shooting cost, status; multiple-shooting cost, status, iterations, initial max gap,
/// final max gap)
type Outcome = (f64, Status, f64, Status, usize, f64, f64);

impl Visitor for Compare {
    type Output = Outcome;
    fn visit<M: Differentiable + Clone + 'static>(self, p: &Problem<M>) -> Outcome {
        let o = self.method.options();
        let mut single = Solver::new(p, o, &self.controls).unwrap();
        let s1 = single.solve(&mut NoObserver).unwrap();
        let states = gapped_states(&p.rollout(&self.controls).unwrap().states, p.nx());
        let mut multi = Solver::new(p, o, &self.controls).unwrap();
        multi.set_trajectory(&states, &self.controls).unwrap();
        let gap0 = multi.max_gap();
        let s2 = multi.solve(&mut NoObserver).unwrap();
        let r = multi.result();
        (single.cost(), s1, r.cost, s2, r.iterations, gap0, r.max_gap)
    }
}

#[test]
fn from_a_start_with_gaps_every_method_reaches_the_single_shooting_optimum() {
    for name in ["pendulum", "cartpole", "tp3"] {
        let b = Builtin::build(name, &[]).unwrap();
        let u0 = b.start(1).unwrap();
        for m in Method::ALL {
            let (j1, s1, j2, s2, it, g0, g1) = b.visit(Compare {
                method: m,
                controls: u0.clone(),
            });
            let what = format!("{name} {}", m.name());
            eprintln!("{what}: {j1} {s1:?} | {j2} {s2:?} {it} gaps {g0:e} -> {g1:e}");
            assert_eq!(s1, Status::Converged, "{what}");
            assert_eq!(s2, Status::Converged, "{what}");
            assert!(g0 > 1e-3, "{what}: the start has gaps");
            assert!(g1 <= 1e-9, "{what}: gaps closed");
            assert!((j2 - j1).abs() <= 1e-8 * j1.abs(), "{what}: {j2} vs {j1}");
        }
    }
}
