//! Every built-in problem: the hand-written derivatives agree with automatic differentiation
//! of the same model (num-dual, exact to rounding; tolerance 1e-6) and with central finite
//! differences of its values (tolerance 1e-4), at the nominal rollout of start 1 and at random
//! points, for a random weight vector w in the contraction w·f_zz.

use rand::{Rng, SeedableRng};
use stagewise::derivatives::{
    check_derivatives, compare_derivatives, AdModel, AutoDiff, DerivativeReport,
};
use stagewise::{Differentiable, Problem};
use stagewise_problems::{Builtin, Visitor};

struct Check {
    ad: DerivativeReport,
    fd: DerivativeReport,
    points: usize,
}

struct RunChecks {
    seed: u64,
    stages: usize,
}

impl Visitor for RunChecks {
    type Output = Check;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Check {
        let (nx, nu, horizon) = (p.nx(), p.nu(), p.horizon());
        let rollout = p.rollout(&vec![0.0; horizon * nu]).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let mut points = Vec::new();
        let picks: Vec<usize> = (0..self.stages)
            .map(|k| k * (horizon - 1) / (self.stages.max(2) - 1))
            .collect();
        for &t in &picks {
            let x = rollout.states[t * nx..(t + 1) * nx].to_vec();
            points.push((t, x, vec![0.0; nu]));
        }
        for _ in 0..2 {
            let t = rng.random_range(0..horizon);
            let x: Vec<f64> = (0..nx).map(|_| rng.random_range(-1.0..1.0)).collect();
            let u: Vec<f64> = (0..nu).map(|_| rng.random_range(-1.0..1.0)).collect();
            points.push((t, x, u));
        }
        let ad_model = AutoDiff(p.model().clone());
        let mut ad = DerivativeReport::default();
        let mut fd = DerivativeReport::default();
        for (t, x, u) in &points {
            let w: Vec<f64> = (0..nx).map(|_| rng.random_range(-2.0..2.0)).collect();
            ad = ad.worst(&compare_derivatives(p.model(), &ad_model, *t, x, u, &w));
            fd = fd.worst(&check_derivatives(p.model(), *t, x, u, &w).unwrap());
        }
        Check {
            ad,
            fd,
            points: points.len(),
        }
    }
}

fn assert_problem(name: &str, set: &[(&str, &str)], stages: usize) {
    let overrides: Vec<(String, String)> = set
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let p = Builtin::build(name, &overrides).unwrap();
    let c = p.visit(RunChecks { seed: 7, stages });
    assert!(c.points >= 4);
    for ((block, ad), (_, fd)) in c.ad.blocks().iter().zip(c.fd.blocks().iter()) {
        assert!(
            *ad < 1e-6,
            "{name} {set:?}: block {block} differs from AD by {ad:e}"
        );
        assert!(
            *fd < 1e-4,
            "{name} {set:?}: block {block} differs from FD by {fd:e}"
        );
    }
}

#[test]
fn pendulum_derivatives() {
    assert_problem("pendulum", &[], 3);
}

#[test]
fn cartpole_derivatives() {
    assert_problem("cartpole", &[], 3);
}

#[test]
fn tp1_derivatives() {
    // default T = 2500, 1000 substeps per stage
    assert_problem("tp1", &[], 3);
}

#[test]
fn tp2_derivatives() {
    assert_problem("tp2", &[], 3);
}

#[test]
fn tp3_derivatives_small_and_default() {
    assert_problem(
        "tp3",
        &[("n", "7"), ("m", "4"), ("T", "6"), ("mu", "0.3")],
        3,
    );
    assert_problem("tp3-t20", &[], 2);
}

#[test]
fn tp4_derivatives_small_and_default() {
    assert_problem("tp4", &[("n", "6"), ("m", "3"), ("T", "8")], 3);
    assert_problem("tp4", &[], 2);
}

#[test]
fn lqr_derivatives_and_values() {
    assert_problem("lqr", &[("nx", "5"), ("nu", "3"), ("T", "6")], 3);
    assert_problem("lqr", &[("nx", "12"), ("nu", "4")], 2);
    // the hand-written `Model::step` against the generic `AdModel::stage` evaluated in f64
    // (the model as the issue defines it; finite differences would not see a constant offset).
    // The dynamics are written twice (by columns in `step`, by rows in `stage`); the cost is
    // one function, so its comparison guards the wiring only
    use stagewise::Model;
    use stagewise_problems::lqr::Lqr;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for (nx, nu) in [(1, 1), (5, 3), (12, 4), (50, 25)] {
        let m = Lqr::new(nx, nu);
        let x: Vec<f64> = (0..nx).map(|_| rng.random_range(-2.0..2.0)).collect();
        let u: Vec<f64> = (0..nu).map(|_| rng.random_range(-2.0..2.0)).collect();
        let (mut a, mut b) = (vec![0.0; nx], vec![0.0; nx]);
        let ca = m.step(0, &x, &u, &mut a, &mut ());
        let cb = AdModel::stage(&m, 0, &x, &u, &mut b);
        assert!(
            (ca - cb).abs() <= 1e-14 * cb.abs(),
            "{nx}x{nu}: cost {ca} vs {cb}"
        );
        let scale = b.iter().fold(1.0f64, |s, v| s.max(v.abs()));
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            assert!(
                (p - q).abs() <= 1e-14 * scale,
                "{nx}x{nu}: x'[{i}] {p} vs {q}"
            );
        }
    }
}

#[test]
fn rk4_and_control_step_rule_derivatives() {
    for name in ["pendulum", "cartpole", "tp1", "tp2"] {
        assert_problem(name, &[("scheme", "rk4"), ("T", "5"), ("dt", "0.01")], 2);
        assert_problem(name, &[("cost_rule", "control"), ("T", "5")], 2);
    }
    // a coarse grid makes the composition's second-order terms large
    assert_problem(
        "cartpole",
        &[("scheme", "rk4"), ("dt", "0.05"), ("T", "4")],
        2,
    );
}
