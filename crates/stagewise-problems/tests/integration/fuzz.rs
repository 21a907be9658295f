//! Property-based fuzzing (issue 13, item 6): random small problems, including ones that
//! return NaN or overflow at some states, costs unbounded below and wrong derivatives, under
//! every method and regularization; random `--set` strings and random option values. Never
//! a panic, never a hang (every solve is bounded by its iteration limit and trial cap), never
//! `converged` at a point whose gradient, by central finite differences of the true cost
//! (computed here, independently of the solver), exceeds the tolerance.
//!
//! Cases per run: 3000 random problems (one method and regularization each), 1000 `--set`
//! strings, 1000 option sets (about 3 s). Run once with 30000 problems and 5000 of each of the
//! others in the release profile, and with 20000 / 10000 / 10000 in the test profile (overflow
//! checks on: that run found the memory estimate overflowing for sizes near usize::MAX).

use proptest::prelude::*;
use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::{
    solve, DynamicsHessian, Method, Model, NoObserver, Options, Problem, Regularization,
    StageDerivatives, TerminalDerivatives,
};
use stagewise_problems::{params::parse_overrides, Builtin};

/// What can go wrong in a random model.
#[derive(Debug, Clone, Copy)]
enum Trouble {
    None,
    /// the next state is NaN where |x_0| exceeds the bound
    NanBeyond(f64),
    /// a term exp(3 x_0) in the dynamics: overflows for large states
    Overflow,
    /// a cost term -k u_0^4: unbounded below
    Unbounded(f64),
}

/// `x' = A x + B u + eps sin(x)` (plus the trouble), `c = 1/2 q |x|^2 + 1/2 r |u|^2 + l'u`,
/// `C_T = 1/2 qf |x|^2`.
#[derive(Debug, Clone)]
struct Random {
    nx: usize,
    nu: usize,
    a: Vec<f64>,
    b: Vec<f64>,
    eps: f64,
    q: f64,
    r: f64,
    l: Vec<f64>,
    qf: f64,
    trouble: Trouble,
}

impl AdModel for Random {
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        let (n, m) = (self.nx, self.nu);
        for i in 0..n {
            let mut v = x[i].sin() * self.eps;
            for j in 0..n {
                v += x[j] * self.a[i * n + j];
            }
            for j in 0..m {
                v += u[j] * self.b[i * m + j];
            }
            next[i] = v;
        }
        match self.trouble {
            Trouble::NanBeyond(bound) if x[0].re().abs() > bound => {
                next[0] *= f64::NAN;
            }
            Trouble::Overflow => next[0] += (x[0] * 3.0).exp() * 1e-3,
            _ => {}
        }
        let mut c = D::from(0.0);
        for v in x {
            c += *v * *v * (0.5 * self.q);
        }
        for (j, v) in u.iter().enumerate() {
            c += *v * *v * (0.5 * self.r) + *v * self.l[j];
        }
        if let Trouble::Unbounded(k) = self.trouble {
            c -= u[0].powi(4) * k;
        }
        c
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        let mut c = D::from(0.0);
        for v in x {
            c += *v * *v * (0.5 * self.qf);
        }
        c
    }
}

/// AD derivatives with `c_u` scaled by `cu_scale` (1 = right; anything else is a wrong
/// hand-written derivative).
struct Model1 {
    inner: AutoDiff<Random>,
    cu_scale: f64,
}

impl Model for Model1 {
    type Workspace = <AutoDiff<Random> as Model>::Workspace;
    fn nx(&self) -> usize {
        self.inner.nx()
    }
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    fn workspace(&self) -> Self::Workspace {
        self.inner.workspace()
    }
    fn step(&self, t: usize, x: &[f64], u: &[f64], n: &mut [f64], ws: &mut Self::Workspace) -> f64 {
        self.inner.step(t, x, u, n, ws)
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64 {
        self.inner.terminal_cost(x, ws)
    }
}

impl stagewise::Differentiable for Model1 {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut StageDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.inner.derivatives(t, x, u, out, ws);
        if self.cu_scale != 1.0 {
            for c in out.blocks_mut().cu.iter_mut() {
                *c *= self.cu_scale;
            }
        }
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut DynamicsHessian,
        ws: &mut Self::Workspace,
    ) {
        self.inner.dynamics_hessian(t, x, u, w, out, ws)
    }
    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut TerminalDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.inner.terminal_derivatives(x, out, ws)
    }
}

/// `max_i (|dJ/du_i| - 3 err_i)` by central differences of the true cost: Richardson
/// extrapolations (the h² error cancels) from h = 1e-5, 1e-6 and from 1e-4, 1e-5, whose
/// difference is the estimate `err_i` of their error (random unstable dynamics with an
/// exponential term make the cost's third derivative reach 1e6 and more, where a plain
/// difference at 1e-6 is off by 6e-7); `None` if a perturbed rollout is not finite.
fn fd_gradient<M: Model>(p: &Problem<M>, u: &[f64]) -> Option<f64> {
    let central = |i: usize, h: f64| -> Option<f64> {
        let (mut a, mut b) = (u.to_vec(), u.to_vec());
        a[i] += h;
        b[i] -= h;
        Some((p.rollout(&a).ok()?.cost - p.rollout(&b).ok()?.cost) / (2.0 * h))
    };
    let mut g = 0.0f64;
    for i in 0..u.len() {
        let (d4, d5, d6) = (central(i, 1e-4)?, central(i, 1e-5)?, central(i, 1e-6)?);
        let fine = (100.0 * d6 - d5) / 99.0;
        let coarse = (100.0 * d5 - d4) / 99.0;
        g = g.max(fine.abs() - 3.0 * (fine - coarse).abs());
    }
    Some(g)
}

fn trouble() -> impl Strategy<Value = Trouble> {
    prop_oneof![
        3 => Just(Trouble::None),
        1 => (0.5f64..3.0).prop_map(Trouble::NanBeyond),
        1 => Just(Trouble::Overflow),
        1 => (1e-3f64..1.0).prop_map(Trouble::Unbounded),
    ]
}

fn regularization() -> impl Strategy<Value = Regularization> {
    prop_oneof![
        Just(Regularization::None),
        Just(Regularization::ShiftIfIndefinite { margin: 1e-6 }),
        Just(Regularization::EigenShift { delta: 1e-6 }),
        Just(Regularization::levenberg_marquardt()),
    ]
}

prop_compose! {
    fn random_model()(nx in 1usize..4, nu in 1usize..3)(
        a in prop::collection::vec(-1.2f64..1.2, nx * nx),
        b in prop::collection::vec(-1.0f64..1.0, nx * nu),
        l in prop::collection::vec(-1.0f64..1.0, nu),
        eps in 0.0f64..0.5,
        q in 0.0f64..2.0,
        r in 0.05f64..2.0,
        qf in 0.0f64..10.0,
        trouble in trouble(),
        nx in Just(nx),
        nu in Just(nu),
    ) -> Random {
        Random { nx, nu, a, b, eps, q, r, l, qf, trouble }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn random_problems_never_panic_and_never_converge_falsely(
        model in random_model(),
        horizon in 1usize..12,
        method in 0usize..6,
        reg in regularization(),
        wrong in prop_oneof![3 => Just(1.0), 1 => -1.0f64..2.0],
        x0 in prop::collection::vec(-2.0f64..2.0, 3),
        u0 in -1.0f64..1.0,
    ) {
        let nx = model.nx;
        let nu = model.nu;
        let m = Model1 { inner: AutoDiff(model), cu_scale: wrong };
        let p = Problem::new(m, x0[..nx].to_vec(), horizon).unwrap();
        let method = Method::ALL[method];
        let mut o = method.options();
        o.regularization = reg;
        o.stopping.max_iterations = 200;
        let controls = vec![u0; horizon * nu];
        match solve(&p, o, &controls, &mut NoObserver) {
            // the start itself is not finite: a caller mistake, reported as an error
            Err(stagewise::SolverError::Model(_)) => {}
            Err(e) => prop_assert!(false, "{method:?} {reg:?}: unexpected error {e}"),
            Ok(r) => {
                prop_assert!(r.iterations <= 200);
                prop_assert_eq!(r.trace.last().map(|t| t.cost), Some(r.cost));
                if r.status.converged() {
                    let tol = o.stopping.gradient_tol * r.cost.abs().max(1.0);
                    prop_assert!(r.gradient_norm <= tol);
                    if let Some(g) = fd_gradient(&p, &r.controls) {
                        prop_assert!(
                            g <= 2.0 * tol + 1e-8 * r.cost.abs().max(1.0),
                            "{method:?} {reg:?} c_u x{wrong}: converged where the FD gradient is {g:e} (tolerance {tol:e})"
                        );
                    }
                }
            }
        }
    }
}

fn set_string() -> impl Strategy<Value = String> {
    let key = prop_oneof![
        Just("T".to_string()),
        Just("n".to_string()),
        Just("m".to_string()),
        Just("nx".to_string()),
        Just("dt".to_string()),
        Just("Dt".to_string()),
        Just("R".to_string()),
        Just("Q".to_string()),
        Just("Qf".to_string()),
        Just("mu".to_string()),
        Just("scheme".to_string()),
        Just("cost_rule".to_string()),
        "[a-z]{1,4}",
    ];
    let value = prop_oneof![
        Just("nan".to_string()),
        Just("inf".to_string()),
        Just("-1".to_string()),
        Just("0".to_string()),
        Just("1/0".to_string()),
        Just("1e300".to_string()),
        Just("18446744073709551615".to_string()),
        Just("rk4".to_string()),
        (0u64..100_000_000).prop_map(|v| v.to_string()),
        (-1e6f64..1e6).prop_map(|v| v.to_string()),
        "[ -~]{0,6}",
    ];
    (key, value, any::<bool>()).prop_map(|(k, v, eq)| if eq { format!("{k}={v}") } else { k })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    // `--set` strings for every problem: an error or a problem, never a panic; a problem that
    // builds has checked sizes (its solver fits in memory)
    #[test]
    fn random_set_strings_never_panic(
        name in prop::sample::select(vec!["pendulum", "cartpole", "tp1", "tp2", "tp3", "tp3-t20", "tp4", "lqr"]),
        sets in prop::collection::vec(set_string(), 0..4),
    ) {
        if let Ok(kv) = parse_overrides(&sets) {
            if let Ok(b) = Builtin::build(name, &kv) {
                let (nx, nu, t) = (b.nx(), b.nu(), b.horizon());
                prop_assert!(nx >= 1 && nu >= 1 && t >= 1);
            }
        }
    }
}

fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(f64::NEG_INFINITY),
        Just(0.0),
        Just(-1.0),
        Just(1.0),
        Just(2.0),
        Just(0.9999999),
        Just(1e-300),
        -10.0f64..10.0,
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

    // option values in and out of their domains: `validate` names a field or the solve runs
    // and ends (a small problem, bounded iterations), never a panic or a hang
    #[test]
    fn random_options_are_rejected_or_run(
        method in 0usize..6,
        v in prop::collection::vec(number(), 10),
        iters in prop_oneof![Just(0usize), Just(1), Just(5), Just(usize::MAX)],
        trials in prop_oneof![Just(0usize), Just(1), Just(40), Just(2000)],
    ) {
        let b = Builtin::build("pendulum", &[("T".into(), "4".into())]).unwrap();
        let stagewise_problems::Instance::Pendulum(p) = b.instance() else { unreachable!() };
        let mut o: Options = Method::ALL[method].options();
        o.line_search.factor = v[0];
        o.line_search.min_alpha = v[1];
        o.line_search.accept_ratio = v[2];
        o.line_search.max_trials = trials;
        o.stopping.gradient_tol = v[3].abs();
        o.stopping.predicted_tol = v[4];
        o.stopping.cost_change_tol = v[5];
        o.stopping.min_cost = -v[6].abs() * 1e30;
        o.stopping.max_magnitude = v[7];
        o.stopping.max_iterations = iters.min(60);
        if v[8] > 0.0 {
            o.regularization = Regularization::ShiftIfIndefinite { margin: v[9] };
        }
        match o.validate() {
            Err(stagewise::SolverError::InvalidOption { field, .. }) => prop_assert!(!field.is_empty()),
            Err(e) => prop_assert!(false, "{e}"),
            Ok(()) => {
                let r = solve(p, o, &b.start(1).unwrap(), &mut NoObserver).unwrap();
                prop_assert!(r.iterations <= 60);
            }
        }
    }
}
