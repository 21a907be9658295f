//! Continuous-time models with automatic derivatives: a model that writes only `xdot` (and a
//! cost that writes only `ℓ` and `C_T`), both generic over the scalar, gets the same exact
//! Euler/RK4 discretization as the built-ins with hand-written derivatives. Reference: the
//! built-in pendulum and cart-pole (hand-written Jacobians and w-Hessians, hand-written
//! quadratic-cost derivatives), which `derivatives.rs` checks against AD of the composed
//! map and finite differences.

use stagewise::derivatives::{compare_derivatives, Scalar};
use stagewise::model::{
    ContinuousDynamics, CostRule, Discretized, QuadraticCost, RunningCost, Scheme,
};
use stagewise::{solve, Method, NoObserver, Problem};
use stagewise_problems::{cartpole::CartPole, pendulum::Pendulum};

/// The built-in dynamics with only `xdot`: the Jacobians and Hessians come from the
/// trait's automatic defaults.
struct AdOnly<C>(C);
impl<C: ContinuousDynamics> ContinuousDynamics for AdOnly<C> {
    fn nx(&self) -> usize {
        self.0.nx()
    }
    fn nu(&self) -> usize {
        self.0.nu()
    }
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        self.0.xdot(x, u, out)
    }
}

/// The quadratic cost with only its values: derivatives from the automatic defaults.
struct AdCost(QuadraticCost);
impl RunningCost for AdCost {
    fn running<D: Scalar>(&self, _time: f64, x: &[D], u: &[D]) -> D {
        self.0.running(x, u)
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        self.0.terminal(x)
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1.0)
}

fn check<C: ContinuousDynamics + Clone>(
    name: &str,
    ode: C,
    cost: QuadraticCost,
    (dt, substeps, horizon): (f64, usize, usize),
    x0: Vec<f64>,
) {
    for scheme in [Scheme::Euler, Scheme::Rk4] {
        let hand = Discretized::new(
            ode.clone(),
            cost.clone(),
            dt,
            substeps,
            scheme,
            CostRule::Substeps,
        )
        .unwrap();
        let auto = Discretized::new(
            AdOnly(ode.clone()),
            AdCost(cost.clone()),
            dt,
            substeps,
            scheme,
            CostRule::Substeps,
        )
        .unwrap();
        let (n, m) = (ode.nx(), ode.nu());
        // derivatives at curved points
        for k in 0..4 {
            let x: Vec<f64> = (0..n).map(|i| 0.3 * (i + k) as f64 - 0.4).collect();
            let u: Vec<f64> = (0..m).map(|i| 1.1 - 0.7 * (i + k) as f64).collect();
            let w: Vec<f64> = (0..n).map(|i| 0.5 - 0.25 * i as f64).collect();
            let r = compare_derivatives(&auto, &hand, 3, &x, &u, &w);
            assert!(r.max() < 1e-10, "{name} {scheme:?}: {:?}", r.blocks());
        }
        // solves
        let ph = Problem::new(hand, x0.clone(), horizon).unwrap();
        let pa = Problem::new(auto, x0.clone(), horizon).unwrap();
        let u0 = vec![0.0; horizon * m];
        for method in [Method::Ilqr, Method::Ddp] {
            let a = solve(&ph, method.options(), &u0, &mut NoObserver).unwrap();
            let b = solve(&pa, method.options(), &u0, &mut NoObserver).unwrap();
            assert!(
                a.status.converged() && b.status.converged(),
                "{name} {method:?}"
            );
            assert!(
                rel(a.cost, b.cost) < 1e-10,
                "{name} {scheme:?} {method:?}: {} vs {}",
                a.cost,
                b.cost
            );
        }
    }
}

#[test]
fn automatic_continuous_time_models_equal_the_hand_written_ones() {
    let pendulum = Pendulum {
        m: 1.0,
        l: 1.0,
        g: 9.81,
    };
    let cost =
        QuadraticCost::scaled_identity(1, 3.0, 3.0, 30.0, vec![std::f64::consts::PI, 0.0]).unwrap();
    check("pendulum", pendulum, cost, (0.1, 20, 50), vec![0.0, 0.0]);
    let cartpole = CartPole {
        mc: 1.0,
        mp: 0.1,
        l: 0.5,
        g: 9.81,
    };
    let cost = QuadraticCost::scaled_identity(1, 10.0, 0.001, 1e4, vec![0.0; 4]).unwrap();
    check(
        "cartpole",
        cartpole,
        cost,
        (0.1, 20, 30),
        vec![0.0, 0.0, std::f64::consts::PI, 0.0],
    );
}

/// A cost with a time-varying reference `x_ref(τ) = (sin τ, 0)`: the automatic gradient of the
/// discretized stage against central differences of its value.
struct Tracking;
impl RunningCost for Tracking {
    fn running<D: Scalar>(&self, time: f64, x: &[D], u: &[D]) -> D {
        let e = x[0] - time.sin();
        e * e + x[1] * x[1] * 0.1 + u[0] * u[0] * 0.01
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x[0] * x[0]
    }
}

#[test]
fn time_varying_references_enter_the_cost_at_the_substep_times() {
    use stagewise::{Differentiable, Model, StageDerivatives};
    let m = Discretized::new(
        AdOnly(Pendulum {
            m: 1.0,
            l: 1.0,
            g: 9.81,
        }),
        Tracking,
        0.1,
        10,
        Scheme::Rk4,
        CostRule::Substeps,
    )
    .unwrap();
    let mut ws = m.workspace();
    let (x, u) = ([0.2, -0.1], [0.5]);
    let mut d = StageDerivatives::zeros(2, 1);
    // stage 7: τ from 0.7 to 0.8; the cost differs from stage 0's
    m.derivatives(7, &x, &u, &mut d, &mut ws);
    let mut next = [0.0; 2];
    let c7 = m.step(7, &x, &u, &mut next, &mut ws);
    let c0 = m.step(0, &x, &u, &mut next, &mut ws);
    assert!((c7 - c0).abs() > 1e-3, "the reference moved: {c0} vs {c7}");
    // direct sum of h ℓ(τ_k, x_k, u) along a hand RK4 would repeat the model; central
    // differences of the stage cost check the gradient at τ = 0.7..0.8 instead
    let h = 1e-6;
    let mut fd = |i: usize| {
        let (mut a, mut b) = (x, x);
        a[i] += h;
        b[i] -= h;
        (m.step(7, &a, &u, &mut next, &mut ws) - m.step(7, &b, &u, &mut next, &mut ws)) / (2.0 * h)
    };
    for i in 0..2 {
        let g = fd(i);
        assert!(
            (d.cx()[i] - g).abs() < 1e-8 * g.abs().max(1.0),
            "c_x[{i}]: {} vs {g}",
            d.cx()[i]
        );
    }
}
