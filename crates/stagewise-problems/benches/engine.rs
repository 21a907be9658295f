//! criterion benches: the backward pass at the `stagewise bench` LQR sizes, and one full
//! iteration (derivatives, backward sweep, forward pass) of every method on the cart-pole.
//! Run with `cargo bench -p stagewise-problems`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use stagewise::{Method, Solver};
use stagewise_problems::{Builtin, Instance};

fn backward(c: &mut Criterion) {
    let mut g = c.benchmark_group("backward_pass");
    for (nx, nu) in [(4, 1), (12, 4), (50, 25), (100, 50)] {
        let set = vec![
            ("nx".to_string(), nx.to_string()),
            ("nu".to_string(), nu.to_string()),
        ];
        let b = Builtin::build("lqr", &set).unwrap();
        let Instance::Lqr(p) = b.instance() else {
            unreachable!()
        };
        let mut o = Method::Ilqr.options();
        o.threads = Some(1);
        let mut s = Solver::new(p, o, &vec![0.0; 100 * nu]).unwrap();
        s.compute_derivatives().unwrap();
        g.bench_with_input(
            BenchmarkId::from_parameter(format!("{nx}x{nu}x100")),
            &(),
            |bch, _| bch.iter(|| s.backward_pass().unwrap()),
        );
    }
    g.finish();
}

fn iteration(c: &mut Criterion) {
    let mut g = c.benchmark_group("iteration_cartpole");
    let b = Builtin::build("cartpole", &[]).unwrap();
    let Instance::CartPole(p) = b.instance() else {
        unreachable!()
    };
    for m in Method::ALL {
        let o = m.options();
        let mut s = Solver::new(p, o, &b.random_start(1)).unwrap();
        g.bench_function(m.name(), |bch| {
            bch.iter(|| {
                s.compute_derivatives().unwrap();
                s.backward_pass().unwrap();
                s.try_step(0.5)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, backward, iteration);
criterion_main!(benches);
