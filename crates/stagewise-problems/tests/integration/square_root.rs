//! The square-root Riccati stage (HPIPM's recursion, `Options::square_root`) against the
//! classical stage, which forms `S_{t+1} f_x` and `f_x' S_{t+1} f_x` (an independent
//! computation of the same QP solution): one backward sweep at the same iterate gives the same
//! `k_t`, `K_t`, `v_t`, `S_t`, predicted change and step (the linear rollout, the forward
//! pass: the square-root stage's gains applied from its factor) to 1e-12 relative on well-conditioned
//! problems (the LQR sizes of the bench and Test Problems 3 and 4); and where DDP's curvature
//! makes a stage indefinite (Test Problem 4, start 2) the classical stage takes over per stage
//! and the whole solve matches the classical one; where `S_t` cannot be factored (a state
//! nothing reads or weighs) the stage keeps it as the matrix and the sweep matches the
//! classical one.

use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::{solve, Differentiable, Method, NoObserver, Options, Problem, Solver};
use stagewise_problems::{Builtin, Visitor};

/// Every output of one sweep: the linear rollout's `δu` (through the gains), per stage `k`,
/// `K`, `v`, `S`; then `(d1, d2)`, the number of square-root stages and the cost of the
/// forward pass at a = 0.5 (through the gains).
struct Sweep {
    opts: Options,
    start: Vec<f64>,
}

impl Visitor for Sweep {
    type Output = SweepOutput;
    fn visit<M: Differentiable + AdModel + Clone + 'static>(self, p: &Problem<M>) -> Self::Output {
        self.run(p)
    }
}

/// What [`Sweep`] returns: the outputs in a row, `(d1, d2)`, the square-root stage count and
/// the forward pass's cost.
type SweepOutput = (Vec<f64>, (f64, f64), usize, f64);

impl Sweep {
    fn run<M: Differentiable>(self, p: &Problem<M>) -> SweepOutput {
        let mut s = Solver::new(p, self.opts, &self.start).unwrap();
        s.compute_derivatives().unwrap();
        assert!(s.backward_pass().unwrap().is_none());
        // the step through the gains before any is read as a matrix: the square-root stage's
        // are applied from its factor columns, `K δx = -L_uu^{-T} (L_xu' δx)`
        let mut out = s.qp_step().to_vec();
        let cost = s.try_step(0.5);
        for t in 0..p.horizon() {
            out.extend_from_slice(s.feedforward(t));
            let g = s.feedback(t);
            for j in 0..p.nx() {
                for i in 0..p.nu() {
                    out.push(g[(i, j)]);
                }
            }
            out.extend_from_slice(s.value_gradient(t));
            let h = s.value_hessian(t);
            for j in 0..p.nx() {
                for i in 0..p.nx() {
                    out.push(h[(i, j)]);
                }
            }
        }
        (out, s.expected_change_terms(), s.square_root_stages(), cost)
    }
}

/// The largest entry-wise difference of `a` and `b` over the largest magnitude in `b` (at
/// least 1).
fn max_relative_difference(a: &[f64], b: &[f64]) -> f64 {
    let scale = b.iter().fold(1.0f64, |s, v| s.max(v.abs()));
    a.iter()
        .zip(b)
        .fold(0.0f64, |d, (x, y)| d.max((x - y).abs()))
        / scale
}

fn compare(name: &str, set: &[(&str, &str)], method: Method, start: usize) {
    let over: Vec<(String, String)> = set
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
    let b = Builtin::build(name, &over).unwrap();
    let u0 = b.start(start).unwrap();
    let mut o = method.options();
    // the general stage (the fixed-size kernels would take the small sizes)
    o.fixed_size_kernels = false;
    let (sq, dsq, nsq, jsq) = b.visit(Sweep {
        opts: o,
        start: u0.clone(),
    });
    o.square_root = false;
    let (cl, dcl, ncl, jcl) = b.visit(Sweep { opts: o, start: u0 });
    assert_eq!(nsq, b.horizon(), "{name}: every stage in square-root form");
    assert_eq!(ncl, 0);
    let err = max_relative_difference(&sq, &cl);
    assert!(
        err < 1e-12,
        "{name} {set:?}: step, k, K, v, S differ by {err:e}"
    );
    assert!(
        (jsq - jcl).abs() <= 1e-12 * jcl.abs().max(1.0),
        "{name}: the forward pass's cost {jsq} vs {jcl}"
    );
    for (a, b) in [(dsq.0, dcl.0), (dsq.1, dcl.1)] {
        assert!(
            (a - b).abs() <= 1e-12 * b.abs().max(1.0),
            "{name}: predicted change {dsq:?} vs {dcl:?}"
        );
    }
}

#[test]
fn square_root_sweep_equals_the_classical_one_on_the_lqr_sizes() {
    for (nx, nu) in [("4", "1"), ("12", "4"), ("50", "25"), ("100", "50")] {
        compare("lqr", &[("nx", nx), ("nu", nu)], Method::Ilqr, 1);
    }
}

#[test]
fn square_root_sweep_equals_the_classical_one_on_test_problems_3_and_4() {
    compare("tp3", &[], Method::Ilqr, 1);
    compare("tp4", &[], Method::Ilqr, 1);
    compare("tp4", &[], Method::Ilqr, 2);
}

/// DDP on Test Problem 4 from start 2: the value-gradient curvature makes `Q_uu` or `S_t`
/// indefinite at some stages of some sweeps; those stages run the classical stage (counted in
/// the trace), the others the square-root stage, and the solve takes the same steps as the
/// classical sweep throughout.
#[test]
fn indefinite_ddp_stages_fall_back_to_the_classical_stage_per_stage() {
    let b = Builtin::build("tp4", &[]).unwrap();
    let u0 = b.start(2).unwrap();
    struct Solve(Options, Vec<f64>);
    impl Visitor for Solve {
        type Output = stagewise::SolveResult;
        fn visit<M: Differentiable + AdModel + Clone + 'static>(
            self,
            p: &Problem<M>,
        ) -> Self::Output {
            solve(p, self.0, &self.1, &mut NoObserver).unwrap()
        }
    }
    let mut o = Method::Ddp.options();
    o.regularization = stagewise::Regularization::None;
    let sq = b.visit(Solve(o, u0.clone()));
    o.square_root = false;
    let cl = b.visit(Solve(o, u0));
    let t = b.horizon();
    let mixed = sq
        .trace
        .iter()
        .filter(|r| r.square_root_stages > 0 && r.square_root_stages < t)
        .count();
    let fell_back: usize = sq
        .trace
        .iter()
        .map(|r| t - r.square_root_stages.min(t))
        .sum();
    assert!(
        mixed > 0 && sq.trace.iter().any(|r| r.quu_not_pd > 0),
        "no sweep mixed the two stages: {:?}",
        sq.trace
            .iter()
            .map(|r| (r.square_root_stages, r.quu_not_pd))
            .collect::<Vec<_>>()
    );
    assert!(fell_back > 0);
    assert!(cl.trace.iter().all(|r| r.square_root_stages == 0));
    assert_eq!(sq.status, cl.status);
    assert_eq!(sq.iterations, cl.iterations);
    assert!((sq.cost - cl.cost).abs() <= 1e-10 * cl.cost.abs().max(1.0));
    let du = sq
        .controls
        .iter()
        .zip(&cl.controls)
        .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()));
    assert!(du < 1e-8, "controls differ by {du:e}");
}

/// After one sweep, model predictive control's shift with the last-gain tail: the
/// square-root stages' gains move as factor columns (unformed) and the tail applies the old
/// last one; against the classical stage's matrices shifted (an independent computation of
/// the same gains), every shifted gain, the new last control and the shifted rollout agree
/// to 1e-12 relative (LQR 20x6, T = 12, the general stage).
#[test]
fn shifted_square_root_gains_equal_the_classical_ones() {
    struct Shifted(Options);
    impl Visitor for Shifted {
        type Output = (Vec<f64>, usize);
        fn visit<M: Differentiable + AdModel + Clone + 'static>(
            self,
            p: &Problem<M>,
        ) -> (Vec<f64>, usize) {
            let u0 = vec![0.3; p.horizon() * p.nu()];
            let mut s = Solver::new(p, self.0, &u0).unwrap();
            s.compute_derivatives().unwrap();
            assert!(s.backward_pass().unwrap().is_none());
            let square_root_stages = s.square_root_stages();
            s.shift(stagewise::engine::reuse::ShiftTail::LastGain)
                .unwrap();
            let mut out = s.controls().to_vec();
            let mut k = vec![0.0; p.nu() * p.nx()];
            for t in 0..p.horizon() {
                s.feedback_into(t, &mut k);
                out.extend_from_slice(&k);
            }
            // and the matrices formed from the shifted factors
            for t in 0..p.horizon() {
                let g = s.feedback(t);
                for j in 0..p.nx() {
                    for i in 0..p.nu() {
                        out.push(g[(i, j)]);
                    }
                }
            }
            (out, square_root_stages)
        }
    }
    let b = Builtin::build(
        "lqr",
        &[
            ("nx".into(), "20".into()),
            ("nu".into(), "6".into()),
            ("T".into(), "12".into()),
        ],
    )
    .unwrap();
    let mut o = Method::Ilqr.options();
    o.fixed_size_kernels = false;
    let (sq, nsq) = b.visit(Shifted(o));
    o.square_root = false;
    let (cl, ncl) = b.visit(Shifted(o));
    assert_eq!(
        (nsq, ncl),
        (b.horizon(), 0),
        "every stage square-root, then none"
    );
    assert_eq!(sq.len(), cl.len());
    let err = max_relative_difference(&sq, &cl);
    assert!(err < 1e-12, "shifted gains and controls differ by {err:e}");
}

/// `x' = A x + B u` (6 states, 2 controls) whose last state is read by nothing (`A`'s last
/// column is zero) and weighted only at the end: `1/2 sum_{i<5} x_i² + 0.05 u'u` a stage,
/// `1/2 x'x` at the end.
#[derive(Clone, Debug)]
struct IdleState;
impl AdModel for IdleState {
    fn nx(&self) -> usize {
        6
    }
    fn nu(&self) -> usize {
        2
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        for (i, v) in next.iter_mut().enumerate() {
            let mut s = D::from(0.0);
            for (j, xj) in x.iter().enumerate().take(5) {
                let a =
                    f64::from(u8::from(i == j)) + 0.1 * (0.37 * ((i + 1) * (j + 1)) as f64).sin();
                s += *xj * a;
            }
            for (j, uj) in u.iter().enumerate() {
                s += *uj * (0.1 * (0.53 * (i + 1) as f64 + 1.31 * (j + 1) as f64).cos());
            }
            *v = s;
        }
        let xx = x[..5].iter().fold(D::from(0.0), |s, v| s + *v * *v);
        let uu = u.iter().fold(D::from(0.0), |s, v| s + *v * *v);
        xx * 0.5 + uu * 0.05
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x.iter().fold(D::from(0.0), |s, v| s + *v * *v) * 0.5
    }
}

/// A value function the square-root stage cannot factor: with `IdleState`, `S_{T-1}` has a
/// zero row and column (its last state's), so at stage `T-1` `Q_uu` factors and `S_t` does
/// not; that stage keeps its step and gains and writes `S_{T-1}` as the matrix (the Schur
/// complement `Q_xx - L_xu L_xu'`, rebuilt), and the classical stages before it read it.
/// Against the classical sweep throughout (an independent computation): 1e-12 relative.
#[test]
fn an_unfactorable_value_function_is_kept_as_the_matrix() {
    let p = Problem::new(AutoDiff(IdleState), vec![1.0; 6], 8).unwrap();
    let mut o = Method::Ilqr.options();
    o.fixed_size_kernels = false;
    let start = vec![0.0; 16];
    let (sq, dsq, nsq, jsq) = Sweep {
        opts: o,
        start: start.clone(),
    }
    .run(&p);
    o.square_root = false;
    let (cl, dcl, ncl, jcl) = Sweep { opts: o, start }.run(&p);
    // only stage T-1 runs square-root: S_{T-1} is a matrix, and singular, for the others
    assert_eq!((nsq, ncl), (1, 0));
    let err = max_relative_difference(&sq, &cl);
    assert!(err < 1e-12, "step, k, K, v, S differ by {err:e}");
    assert!((jsq - jcl).abs() <= 1e-12 * jcl.abs().max(1.0));
    assert!((dsq.0 - dcl.0).abs() <= 1e-12 * dcl.0.abs().max(1.0));
    assert!((dsq.1 - dcl.1).abs() <= 1e-12 * dcl.1.abs().max(1.0));
}
