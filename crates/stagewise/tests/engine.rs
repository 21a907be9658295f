//! The Riccati engine against independent computations: a dense KKT solve of an LQ problem,
//! the sparse KKT step of the same QP, the exact gradient, and convergence rates.

use faer::linalg::solvers::Solve;
use faer::Mat;
use proptest::prelude::*;
use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::{
    solve, BoundsTreatment, Curvature, Method, Model, NoObserver, Options, Problem, Propagation,
    Regularization, Solver, Status, StepSolver,
};

/// Deterministic pseudo-random numbers in [-1, 1] (a hash of the index), for test data.
fn rnd(seed: u64, i: u64) -> f64 {
    let mut z = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(i.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// `x' = A x + B u + ε (sin(x_{i+1}) u_j + cos x_i)`, `c = 1/2 x'Qx + 1/2 u'Ru + x'N u + q'x + r'u`,
/// `C_T = 1/2 x'Q_f x + q_f'x`. With ε = 0 this is a linear-quadratic problem.
#[derive(Clone, Debug)]
struct Test {
    nx: usize,
    nu: usize,
    a: Mat<f64>,
    b: Mat<f64>,
    q: Mat<f64>,
    r: Mat<f64>,
    n: Mat<f64>,
    lin_x: Vec<f64>,
    lin_u: Vec<f64>,
    eps: f64,
}

impl Test {
    fn new(nx: usize, nu: usize, seed: u64, eps: f64) -> Self {
        let mut k = 0u64;
        let mut next = || {
            k += 1;
            rnd(seed, k)
        };
        let a = Mat::from_fn(nx, nx, |i, j| if i == j { 0.8 } else { 0.0 } + 0.2 * next());
        let b = Mat::from_fn(nx, nu, |_, _| next());
        // Q = G'G + I/10 (positive definite), R = H'H + I, N small so the stage Hessian is PD
        let g = Mat::from_fn(nx, nx, |_, _| next());
        let h = Mat::from_fn(nu, nu, |_, _| next());
        let q = Mat::from_fn(nx, nx, |i, j| {
            (0..nx).map(|k| g[(k, i)] * g[(k, j)]).sum::<f64>() + if i == j { 0.1 } else { 0.0 }
        });
        let r = Mat::from_fn(nu, nu, |i, j| {
            (0..nu).map(|k| h[(k, i)] * h[(k, j)]).sum::<f64>() + if i == j { 1.0 } else { 0.0 }
        });
        let n = Mat::from_fn(nx, nu, |_, _| 0.05 * next());
        let lin_x = (0..nx).map(|_| next()).collect();
        let lin_u = (0..nu).map(|_| next()).collect();
        Self {
            nx,
            nu,
            a,
            b,
            q,
            r,
            n,
            lin_x,
            lin_u,
            eps,
        }
    }

    fn quad<D: Scalar>(m: &Mat<f64>, v: &[D]) -> D {
        let mut s = D::from(0.0);
        for i in 0..v.len() {
            for j in 0..v.len() {
                s += v[i] * v[j] * m[(i, j)];
            }
        }
        s * 0.5
    }
}

impl AdModel for Test {
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        for i in 0..self.nx {
            let mut v = D::from(0.0);
            for j in 0..self.nx {
                v += x[j] * self.a[(i, j)];
            }
            for j in 0..self.nu {
                v += u[j] * self.b[(i, j)];
            }
            // curvature: ε (sin(x_{i+1}) u_{i mod nu} + cos(x_i))
            let xi1 = x[(i + 1) % self.nx];
            v += (xi1.sin() * u[i % self.nu] + x[i].cos()) * self.eps;
            next[i] = v;
        }
        let mut c = Self::quad(&self.q, x) + Self::quad(&self.r, u);
        for i in 0..self.nx {
            c += x[i] * self.lin_x[i];
            for j in 0..self.nu {
                c += x[i] * u[j] * self.n[(i, j)];
            }
        }
        for j in 0..self.nu {
            c += u[j] * self.lin_u[j];
        }
        c
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        let mut c = Self::quad(&self.q, x) * 3.0;
        for i in 0..self.nx {
            c += x[i] * self.lin_x[i];
        }
        c
    }
}

fn problem(nx: usize, nu: usize, horizon: usize, seed: u64, eps: f64) -> Problem<AutoDiff<Test>> {
    let x0 = (0..nx).map(|i| rnd(seed + 99, i as u64)).collect();
    Problem::new(AutoDiff(Test::new(nx, nu, seed, eps)), x0, horizon).unwrap()
}

/// The LQ optimum by a direct dense solve of its KKT system (unknowns u_0..u_{T-1},
/// x_1..x_T, λ_1..λ_T), independent of the engine.
fn dense_kkt_lq(m: &Test, x0: &[f64], horizon: usize) -> Vec<f64> {
    let (n, mu) = (m.nx, m.nu);
    let nz = horizon * (n + mu);
    let dim = nz + horizon * n;
    let ui = |t: usize| t * mu;
    let xi = |t: usize| horizon * mu + (t - 1) * n; // t >= 1
    let li = |t: usize| nz + t * n; // constraint of stage t
    let mut k = Mat::<f64>::zeros(dim, dim);
    let mut rhs = Mat::<f64>::zeros(dim, 1);
    for t in 0..horizon {
        for i in 0..mu {
            for j in 0..mu {
                k[(ui(t) + i, ui(t) + j)] = m.r[(i, j)];
            }
            rhs[(ui(t) + i, 0)] = -m.lin_u[i];
        }
        if t == 0 {
            // x_0 is fixed: its cross term N'x_0 is linear in u_0
            for j in 0..mu {
                rhs[(ui(0) + j, 0)] -= (0..n).map(|i| m.n[(i, j)] * x0[i]).sum::<f64>();
            }
        } else {
            for i in 0..n {
                for j in 0..n {
                    k[(xi(t) + i, xi(t) + j)] = m.q[(i, j)];
                }
                for j in 0..mu {
                    k[(xi(t) + i, ui(t) + j)] = m.n[(i, j)];
                    k[(ui(t) + j, xi(t) + i)] = m.n[(i, j)];
                }
                rhs[(xi(t) + i, 0)] = -m.lin_x[i];
            }
        }
        // x_{t+1} - A x_t - B u_t = (A x_0 for t = 0)
        for i in 0..n {
            let row = li(t) + i;
            k[(row, xi(t + 1) + i)] = 1.0;
            k[(xi(t + 1) + i, row)] = 1.0;
            for j in 0..mu {
                k[(row, ui(t) + j)] = -m.b[(i, j)];
                k[(ui(t) + j, row)] = -m.b[(i, j)];
            }
            if t == 0 {
                rhs[(row, 0)] = (0..n).map(|j| m.a[(i, j)] * x0[j]).sum();
            } else {
                for j in 0..n {
                    k[(row, xi(t) + j)] = -m.a[(i, j)];
                    k[(xi(t) + j, row)] = -m.a[(i, j)];
                }
            }
        }
    }
    for i in 0..n {
        for j in 0..n {
            k[(xi(horizon) + i, xi(horizon) + j)] += 3.0 * m.q[(i, j)];
        }
        rhs[(xi(horizon) + i, 0)] = -m.lin_x[i];
    }
    let sol = k.partial_piv_lu().solve(&rhs);
    (0..horizon * mu).map(|i| sol[(i, 0)]).collect()
}

#[test]
fn lq_every_method_converges_in_one_iteration_to_the_dense_kkt_solution() {
    let (nx, nu, horizon) = (4, 2, 12);
    let p = problem(nx, nu, horizon, 3, 0.0);
    let reference = dense_kkt_lq(&p.model().0, p.x0(), horizon);
    let u0 = vec![0.3; horizon * nu];
    let mut solutions = Vec::new();
    for method in Method::ALL {
        for reg in [Regularization::None, Regularization::levenberg_marquardt()] {
            let mut o = method.options();
            o.regularization = reg;
            let r = solve(&p, o, &u0, &mut NoObserver).unwrap();
            assert_eq!(r.status, Status::Converged, "{method:?}");
            assert_eq!(r.iterations, 1, "{method:?} {reg:?}");
            assert_eq!(r.trace[0].alpha, 1.0);
            let err = max_diff(&r.controls, &reference);
            assert!(err < 1e-9, "{method:?} {reg:?}: {err:e}");
            solutions.push(r.controls);
        }
    }
    // DDP = SN = SQP = iLQR there
    for s in &solutions[1..] {
        let d = max_diff(s, &solutions[0]);
        assert!(d < 1e-11, "{d:e}");
    }
    // the sparse KKT step of sqp lands on the same point
    let mut o = Method::Sqp.options();
    o.step = StepSolver::Kkt;
    // the KKT step takes no regularization: rejected, not ignored
    let e = solve(&p, o, &u0, &mut NoObserver).err().unwrap();
    assert!(e.to_string().contains("unregularized"), "{e}");
    o.regularization = Regularization::None;
    let r = solve(&p, o, &u0, &mut NoObserver).unwrap();
    let err = max_diff(&r.controls, &reference);
    assert!(err < 1e-9, "kkt: {err:e}");
}

fn sqp_step(
    p: &Problem<AutoDiff<Test>>,
    u0: &[f64],
    step: StepSolver,
    fixed_size_kernels: bool,
) -> (Vec<f64>, Vec<f64>) {
    let mut o = Method::Sqp.options();
    o.regularization = Regularization::None;
    o.step = step;
    o.fixed_size_kernels = fixed_size_kernels;
    let mut s = Solver::new(p, o, u0).unwrap();
    s.compute_derivatives().unwrap();
    assert!(s.backward_pass().unwrap().is_none());
    (s.qp_step().to_vec(), s.qp_multipliers().to_vec())
}

// Sizes cover every capacity of the fixed-size kernels, with and without padding, and one
// size beyond them; each Riccati step is computed by the kernels and by the general stage.
#[test]
fn newton_sqp_riccati_step_equals_sparse_kkt_step() {
    let sizes = [
        (3, 2),
        (4, 2),
        (1, 1),
        (5, 3),
        (8, 8),
        (11, 4),
        (16, 5),
        (17, 3),
    ];
    for (seed, (nx, nu)) in (0u64..).zip(sizes) {
        let horizon = 7 + seed as usize;
        let p = problem(nx, nu, horizon, 10 + seed, 0.4);
        let u0: Vec<f64> = (0..horizon * nu)
            .map(|i| 0.5 * rnd(seed, 1000 + i as u64))
            .collect();
        let (du_k, lam_k) = sqp_step(&p, &u0, StepSolver::Kkt, true);
        for fixed in [true, false] {
            let (du_r, lam_r) = sqp_step(&p, &u0, StepSolver::Riccati, fixed);
            let scale = du_k.iter().fold(1.0f64, |a, v| a.max(v.abs()));
            let err = max_diff(&du_r, &du_k) / scale;
            assert!(
                err < 1e-8,
                "{nx}x{nu} fixed {fixed}: step differs by {err:e}"
            );
            let lscale = lam_k.iter().fold(1.0f64, |a, v| a.max(v.abs()));
            let err = max_diff(&lam_r, &lam_k) / lscale;
            assert!(
                err < 1e-8,
                "{nx}x{nu} fixed {fixed}: multipliers differ by {err:e}"
            );
        }
    }
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Everything one backward sweep produces: `k_t`, `K_t`, `v_t`, `S_t` of every stage and the
/// predicted-change terms `(d1, d2)`.
fn sweep_outputs(p: &Problem<AutoDiff<Test>>, u0: &[f64], o: Options) -> (Vec<f64>, (f64, f64)) {
    let mut s = Solver::new(p, o, u0).unwrap();
    s.compute_derivatives().unwrap();
    assert!(s.backward_pass().unwrap().is_none());
    let (nx, nu) = (p.nx(), p.nu());
    let mut out = Vec::new();
    for t in 0..p.horizon() {
        out.extend_from_slice(s.feedforward(t));
        let h = s.value_hessian(t);
        let hv: Vec<f64> = (0..nx)
            .flat_map(|j| (0..nx).map(move |i| h[(i, j)]))
            .collect();
        let g = s.feedback(t);
        let gv: Vec<f64> = (0..nx)
            .flat_map(|j| (0..nu).map(move |i| g[(i, j)]))
            .collect();
        // the slice accessors give the same entries, column-major
        let (mut gs, mut hs) = (vec![0.0; nu * nx], vec![0.0; nx * nx]);
        s.feedback_into(t, &mut gs);
        s.value_hessian_into(t, &mut hs);
        assert_eq!((&gs, &hs), (&gv, &hv));
        assert_eq!(s.feedback_column(t, nx - 1), &gv[(nx - 1) * nu..]);
        out.extend(gv);
        out.extend(hv);
        out.extend_from_slice(s.value_gradient(t));
    }
    (out, s.expected_change_terms())
}

// Sizes of the kernel tests: the exact sizes (2x1, 2x2, 3x1, 3x2, 4x1, 4x4, 6x2, 8x8, 12x4,
// 16x8) run the kernels' unpadded path, the others the padded one (1x1 in 2x1, 5x3 in 6x4,
// 7x2 in 8x2, 10x6 in 12x8).
const KERNEL_SIZES: [(usize, usize); 14] = [
    (1, 1),
    (2, 1),
    (2, 2),
    (3, 1),
    (3, 2),
    (4, 1),
    (4, 4),
    (6, 2),
    (5, 3),
    (7, 2),
    (8, 8),
    (10, 6),
    (12, 4),
    (16, 8),
];

/// The options of `method` with a Levenberg-Marquardt shift `mu` in force from the start (0:
/// none).
fn with_initial_mu(method: Method, mu: f64) -> Options {
    let mut o = method.options();
    o.regularization = match o.regularization {
        Regularization::LevenbergMarquardt {
            min, max, factor, ..
        } => Regularization::LevenbergMarquardt {
            initial: mu,
            min,
            max,
            factor,
        },
        r => r,
    };
    o
}

/// The methods and shifts the kernel tests run: iLQR, DDP and SN (Gauss-Newton,
/// value-gradient and costate curvature), without and with a Levenberg-Marquardt μ.
fn kernel_runs() -> impl Iterator<Item = Options> {
    [Method::Ilqr, Method::Ddp, Method::StagewiseNewton]
        .into_iter()
        .flat_map(|m| [0.0, 0.7].map(|mu| with_initial_mu(m, mu)))
}

/// Every output of one sweep by the fixed-size kernels against the general stage's (within
/// 1e-12 of the largest entry); returns the kernels' outputs.
fn kernels_match_the_general_stage(
    p: &Problem<AutoDiff<Test>>,
    u0: &[f64],
    o: Options,
) -> Vec<f64> {
    let (nx, nu) = (p.nx(), p.nu());
    let general_options = Options {
        fixed_size_kernels: false,
        ..o
    };
    let (general, dg) = sweep_outputs(p, u0, general_options);
    let (fixed, df) = sweep_outputs(p, u0, o);
    let scale = general.iter().fold(1.0f64, |a, v| a.max(v.abs()));
    let err = max_diff(&fixed, &general) / scale;
    let run = format!("{nx}x{nu} {:?} {:?}", o.curvature, o.regularization);
    assert!(err < 1e-12, "{run}: {err:e}");
    assert!(
        (df.0 - dg.0).abs() <= 1e-12 * dg.0.abs().max(1.0)
            && (df.1 - dg.1).abs() <= 1e-12 * dg.1.abs().max(1.0),
        "{run}: {df:?} vs {dg:?}"
    );
    fixed
}

/// `|ū_t + k_t|` entry by entry, `k_t` from [`sweep_outputs`]'s vector.
fn reach(out: &[f64], u: &[f64], (nx, nu): (usize, usize)) -> Vec<f64> {
    let per_stage = nu + nu * nx + nx * nx + nx;
    (0..u.len() / nu)
        .flat_map(|t| {
            let k = &out[t * per_stage..t * per_stage + nu];
            (0..nu).map(move |i| (u[t * nu + i] + k[i]).abs())
        })
        .collect()
}

// The fixed-size kernels against the general stage (the reference: the path checked against
// the dense and sparse KKT solves above when the kernels are off): every output of the sweep,
// for every kernel capacity, padded and not, Gauss-Newton, value-gradient and costate
// curvature, with and without a Levenberg-Marquardt shift μ.
#[test]
fn fixed_size_kernels_match_the_general_stage() {
    for (seed, (nx, nu)) in (40u64..).zip(KERNEL_SIZES) {
        let horizon = 9;
        let p = problem(nx, nu, horizon, seed, 0.3);
        let u0: Vec<f64> = (0..horizon * nu)
            .map(|i| 0.5 * rnd(seed, 2000 + i as u64))
            .collect();
        for o in kernel_runs() {
            kernels_match_the_general_stage(&p, &u0, o);
        }
    }
}

// The same with control limits |u| <= b that bind (b the median of |ū + k| over the run's
// unlimited step, so that about half the controls leave the box): both stages solve the box
// QP (the kernels on views of their fixed-size blocks, the general stage on its matrices),
// and the kernels' step has controls at the limits and controls inside in every run.
#[test]
fn fixed_size_kernels_with_control_limits_match_the_general_stage() {
    for (seed, (nx, nu)) in (60u64..).zip(KERNEL_SIZES) {
        let horizon = 9;
        let u0: Vec<f64> = (0..horizon * nu)
            .map(|i| 0.5 * rnd(seed, 2000 + i as u64))
            .collect();
        for o in kernel_runs() {
            let free = problem(nx, nu, horizon, seed, 0.3);
            let (out, _) = sweep_outputs(&free, &u0, o);
            let mut r = reach(&out, &u0, (nx, nu));
            r.sort_by(f64::total_cmp);
            let b = r[r.len() / 2];
            let p = free
                .with_control_bounds(&vec![-b; nu], &vec![b; nu])
                .unwrap();
            let u = u0.iter().map(|u| u.clamp(-b, b)).collect::<Vec<_>>();
            let fixed = kernels_match_the_general_stage(&p, &u, o);
            let at_limit = reach(&fixed, &u, (nx, nu))
                .iter()
                .filter(|&&r| (r - b).abs() <= 1e-12 * b)
                .count();
            assert!(
                at_limit > 0 && at_limit < horizon * nu,
                "{nx}x{nu} {:?}: {at_limit} of {} controls at the limits",
                o.curvature,
                horizon * nu
            );
        }
    }
}

#[test]
fn ilqr_step_is_a_descent_direction_under_assumptions_2_to_4() {
    // convex quadratic costs (c_uu ≻ 0, C_T,xx ⪰ 0, stage Hessian ⪰ 0), nonlinear dynamics
    for seed in 0..8 {
        let (nx, nu, horizon) = (3, 2, 10);
        let p = problem(nx, nu, horizon, 40 + seed, 0.5);
        let u0: Vec<f64> = (0..horizon * nu).map(|i| rnd(seed, 7 + i as u64)).collect();
        let mut o = Method::Ilqr.options();
        o.regularization = Regularization::None;
        let mut s = Solver::new(&p, o, &u0).unwrap();
        s.compute_derivatives().unwrap();
        assert!(s.backward_pass().unwrap().is_none());
        let mut g = vec![0.0; horizon * nu];
        s.gradient(&mut g);
        let dir: f64 = g.iter().zip(s.qp_step()).map(|(a, b)| a * b).sum();
        assert!(dir < 0.0, "seed {seed}: gradient'step = {dir:e}");
        // Q_uu positive definite at every stage (Proposition 1) makes dJ(1) = d1 + d2/2 < 0
        // with d1 = -d2 < 0
        let (d1, d2) = s.expected_change_terms();
        assert!(d1 < 0.0 && d2 > 0.0);
        assert!(
            (d1 + d2).abs() <= 1e-10 * d2,
            "unregularized: d1 = -d2 ({d1}, {d2})"
        );
    }
}

#[test]
fn exact_gradient_matches_finite_differences_of_the_cost() {
    let (nx, nu, horizon) = (3, 2, 6);
    let p = problem(nx, nu, horizon, 5, 0.5);
    let u0: Vec<f64> = (0..horizon * nu).map(|i| rnd(1, i as u64)).collect();
    let mut s = Solver::new(&p, Method::Ilqr.options(), &u0).unwrap();
    s.compute_derivatives().unwrap();
    let mut g = vec![0.0; horizon * nu];
    s.gradient(&mut g);
    for i in 0..u0.len() {
        let h = 1e-6;
        let mut up = u0.clone();
        up[i] += h;
        let mut um = u0.clone();
        um[i] -= h;
        let fd = (p.rollout(&up).unwrap().cost - p.rollout(&um).unwrap().cost) / (2.0 * h);
        assert!(
            (fd - g[i]).abs() < 1e-6 * fd.abs().max(1.0),
            "{i}: {fd} vs {}",
            g[i]
        );
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    // beyond the cost's rounding level (`Stopping::predicted_tol`), where steps below it are
    // accepted for the gradient's sake
    fn accepted_ilqr_steps_never_increase_the_cost(seed in 0u64..10_000, eps in 0.0f64..1.0, scale in 0.1f64..3.0) {
        let (nx, nu, horizon) = (3, 2, 8);
        let p = problem(nx, nu, horizon, seed, eps);
        let u0: Vec<f64> = (0..horizon * nu).map(|i| scale * rnd(seed, i as u64)).collect();
        let mut o = Method::Ilqr.options();
        o.stopping.max_iterations = 30;
        let r = solve(&p, o, &u0, &mut NoObserver).unwrap();
        for rec in &r.trace {
            let rounding = o.stopping.predicted_tol * rec.cost.abs().max(1.0);
            prop_assert!(rec.new_cost <= rec.cost + rounding, "iteration {}: {} -> {}", rec.iteration, rec.cost, rec.new_cost);
        }
        prop_assert!(r.cost <= p.rollout(&u0).unwrap().cost);
    }
}

/// `||u_k - u*||` for full steps (a = 1) of a method from `u0`, `u*` from a tight DDP solve.
fn errors(
    p: &Problem<AutoDiff<Test>>,
    o: Options,
    u0: &[f64],
    ustar: &[f64],
    n: usize,
) -> Vec<f64> {
    let mut s = Solver::new(p, o, u0).unwrap();
    let mut e = Vec::new();
    for _ in 0..n {
        let d: f64 = s
            .controls()
            .iter()
            .zip(ustar)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        e.push(d);
        if d < 1e-8 {
            break;
        }
        s.compute_derivatives().unwrap();
        assert!(s.backward_pass().unwrap().is_none());
        s.try_step(1.0);
        s.accept_step(1.0);
    }
    e
}

#[test]
fn convergence_rates_quadratic_for_ddp_and_sn_linear_for_ilqr() {
    let (nx, nu, horizon) = (3, 2, 10);
    let p = problem(nx, nu, horizon, 77, 0.6);
    let mut tight = Method::Ddp.options();
    tight.stopping.gradient_tol = 1e-11;
    let star = solve(&p, tight, &vec![0.0; horizon * nu], &mut NoObserver).unwrap();
    assert!(
        star.status.converged(),
        "{:?} {:?}",
        star.status,
        star.trace.last()
    );
    let u0: Vec<f64> = star
        .controls
        .iter()
        .enumerate()
        .map(|(i, u)| u + 0.05 * rnd(3, i as u64))
        .collect();
    for (name, curvature, propagation) in [
        ("ddp", Curvature::ValueGradient, Propagation::Nonlinear),
        ("sn", Curvature::Costate, Propagation::Linear),
    ] {
        let mut o = Method::Ddp.options();
        o.curvature = curvature;
        o.propagation = propagation;
        o.regularization = Regularization::None;
        let e = errors(&p, o, &u0, &star.controls, 8);
        eprintln!("{name}: {e:?}");
        assert!(*e.last().unwrap() < 1e-8, "{name}: {e:?}");
        // e_{k+1} / e_k² bounded (u* is accurate to about 1e-10)
        let ratios: Vec<f64> = e.windows(2).map(|w| w[1] / (w[0] * w[0])).collect();
        assert!(!ratios.is_empty());
        assert!(ratios.iter().all(|r| *r < 50.0), "{name}: e = {e:?}");
    }
    let mut o = Method::Ilqr.options();
    o.regularization = Regularization::None;
    let e = errors(&p, o, &u0, &star.controls, 12);
    eprintln!("ilqr: {e:?}");
    // linear: e_{k+1}/e_k stays bounded away from 0 and below 1 (here it oscillates in 0.35..0.7),
    // so e_{k+1}/e_k² grows without bound
    let lin: Vec<f64> = e.windows(2).map(|w| w[1] / w[0]).collect();
    let tail = &lin[lin.len().saturating_sub(6)..];
    assert!(
        tail.iter().all(|r| *r > 0.1 && *r < 0.95),
        "not linear: {lin:?}"
    );
    let quad_last = e[e.len() - 1] / (e[e.len() - 2] * e[e.len() - 2]);
    assert!(quad_last > 1e2, "iLQR looks quadratic: {e:?}");
}

#[test]
fn bad_options_and_controls_are_typed_errors() {
    let p = problem(2, 1, 5, 1, 0.1);
    let mut o = Method::Ilqr.options();
    o.line_search.factor = 1.5;
    let e = Solver::new(&p, o, &[0.0; 5]).err().unwrap();
    assert!(e.to_string().contains("line_search.factor"), "{e}");
    let e = Solver::new(&p, Method::Ilqr.options(), &[0.0; 4])
        .err()
        .unwrap();
    assert!(e.to_string().contains("expected T*nu = 5"), "{e}");
    let mut o = Method::Ddp.options();
    o.step = StepSolver::Kkt;
    assert!(Solver::new(&p, o, &[0.0; 5]).is_err());
}

/// The test model with chosen derivative blocks poisoned: `f_u[0,0] = NaN` at the stages in
/// `bad_fu`, `(w·f_xx)[0,0] = inf` at the stages in `bad_hess`.
struct Poisoned {
    inner: AutoDiff<Test>,
    bad_fu: &'static [usize],
    bad_hess: &'static [usize],
    /// `c_u` at half its value at every stage (a wrong hand-written derivative)
    half_cu: bool,
    /// a term `hidden · u_0[0]` in the cost of stage 0 that the derivatives leave out
    hidden: f64,
}

impl Poisoned {
    /// The 3-state, 2-control test model (seed 5) with nothing poisoned.
    fn clean(eps: f64) -> Self {
        Self {
            inner: AutoDiff(Test::new(3, 2, 5, eps)),
            bad_fu: &[],
            bad_hess: &[],
            half_cu: false,
            hidden: 0.0,
        }
    }
}

impl stagewise::Model for Poisoned {
    type Workspace = <AutoDiff<Test> as stagewise::Model>::Workspace;
    fn nx(&self) -> usize {
        self.inner.nx()
    }
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    fn workspace(&self) -> Self::Workspace {
        self.inner.workspace()
    }
    fn step(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        next: &mut [f64],
        ws: &mut Self::Workspace,
    ) -> f64 {
        let c = self.inner.step(t, x, u, next, ws);
        if t == 0 {
            c + self.hidden * u[0]
        } else {
            c
        }
    }
    fn terminal_cost(&self, x: &[f64], ws: &mut Self::Workspace) -> f64 {
        self.inner.terminal_cost(x, ws)
    }
}

impl stagewise::Differentiable for Poisoned {
    fn derivatives(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        out: &mut stagewise::StageDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.inner.derivatives(t, x, u, out, ws);
        if self.half_cu {
            for c in out.blocks_mut().cu.iter_mut() {
                *c *= 0.5;
            }
        }
        if self.bad_fu.contains(&t) {
            out.blocks_mut().fu[(0, 0)] = f64::NAN;
        }
    }
    fn dynamics_hessian(
        &self,
        t: usize,
        x: &[f64],
        u: &[f64],
        w: &[f64],
        out: &mut stagewise::DynamicsHessian,
        ws: &mut Self::Workspace,
    ) {
        self.inner.dynamics_hessian(t, x, u, w, out, ws);
        if self.bad_hess.contains(&t) {
            out.blocks_mut().xx[(0, 0)] = f64::INFINITY;
        }
    }
    fn terminal_derivatives(
        &self,
        x: &[f64],
        out: &mut stagewise::TerminalDerivatives,
        ws: &mut Self::Workspace,
    ) {
        self.inner.terminal_derivatives(x, out, ws)
    }
}

// The error names the first poisoned stage (in stage order, whichever thread evaluated it)
// and the block, for the stage derivatives and for the w·f_zz contraction of Stagewise Newton
// (evaluated before the sweep), with 1 and 3 threads.
#[test]
fn non_finite_derivatives_name_the_first_bad_stage_and_block() {
    let (nx, nu, horizon) = (3, 2, 12);
    let x0: Vec<f64> = (0..nx).map(|i| rnd(5, i as u64)).collect();
    for threads in [1, 3] {
        for (method, bad_fu, bad_hess, stage, what) in [
            (Method::Ilqr, &[9, 4, 10][..], &[][..], 4, "f_u"),
            (Method::StagewiseNewton, &[][..], &[11, 6][..], 6, "w·f_xx"),
        ] {
            let model = Poisoned {
                bad_fu,
                bad_hess,
                ..Poisoned::clean(0.3)
            };
            let p = Problem::new(model, x0.clone(), horizon).unwrap();
            let mut o = method.options();
            o.threads = Some(threads);
            let mut s = Solver::new(&p, o, &vec![0.1; horizon * nu]).unwrap();
            match s.compute_derivatives() {
                Err(stagewise::SolverError::NonFiniteDerivative {
                    what: w,
                    stage: t,
                    iteration: 0,
                }) => assert_eq!((w, t), (what, stage), "{method:?}, {threads} threads"),
                other => panic!("{method:?}, {threads} threads: {other:?}"),
            }
        }
    }
}

/// Central finite differences of the true cost at `u` (step 1e-6), independent of the solver.
fn fd_gradient<M: stagewise::Model>(p: &Problem<M>, u: &[f64]) -> Vec<f64> {
    (0..u.len())
        .map(|i| {
            let (mut a, mut b) = (u.to_vec(), u.to_vec());
            a[i] += 1e-6;
            b[i] -= 1e-6;
            (p.rollout(&a).unwrap().cost - p.rollout(&b).unwrap().cost) / 2e-6
        })
        .collect()
}

// Issue 13: a hand-written c_u at half its value once gave "converged" 1.5% above the optimum
// (the cost-change rule). Now no method converges (independent check: central differences of
// the true cost at the returned controls show its gradient far from 0).
#[test]
fn a_wrong_gradient_never_ends_converged() {
    let (nx, nu, horizon) = (3, 2, 12);
    let x0: Vec<f64> = (0..nx).map(|i| rnd(5, i as u64)).collect();
    let model = Poisoned {
        half_cu: true,
        ..Poisoned::clean(0.0)
    };
    let p = Problem::new(model, x0, horizon).unwrap();
    for method in Method::ALL {
        let r = solve(
            &p,
            method.options(),
            &vec![0.1; horizon * nu],
            &mut NoObserver,
        )
        .unwrap();
        let g = fd_gradient(&p, &r.controls);
        let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(
            gmax > 1e-3,
            "{method:?}: the true gradient {gmax:e} should be far from 0"
        );
        assert!(
            !r.status.converged(),
            "{method:?}: {:?}, true gradient {gmax:e}",
            r.status
        );
        // the cost-change rule ended it as converged before; the statuses now: regularization
        // limit (the line search finds no descent along the wrong direction) or stalled
        assert!(
            matches!(r.status, Status::RegularizationLimit | Status::Stalled),
            "{method:?}: {:?}",
            r.status
        );
    }
}

// Issue 13: a derivative that turns NaN at an iterate ended the solve with an error and lost
// the iterate. Now it is a status naming the stage, and the result holds the best iterate.
#[test]
fn non_finite_derivatives_are_a_status_with_the_best_iterate() {
    let (nx, nu, horizon) = (3, 2, 12);
    let x0: Vec<f64> = (0..nx).map(|i| rnd(5, i as u64)).collect();
    let model = Poisoned {
        bad_fu: &[7],
        ..Poisoned::clean(0.3)
    };
    let p = Problem::new(model, x0, horizon).unwrap();
    let u0 = vec![0.1; horizon * nu];
    for method in Method::ALL {
        let r = solve(&p, method.options(), &u0, &mut NoObserver).unwrap();
        assert_eq!(
            r.status,
            Status::NonFiniteDerivatives { stage: 7 },
            "{method:?}"
        );
        assert_eq!(r.controls, u0);
        assert_eq!(r.cost, p.rollout(&u0).unwrap().cost);
        assert!(r.gradient_norm.is_nan());
    }
}

// A cost term the derivatives leave out, too small for the line search to notice near the
// model's stationary point: the model's gradient meets the tolerance, the finite-difference
// check at convergence does not (Stopping::check_gradient), and without the check the solve
// would claim convergence where the true gradient is 1e-3 (independent check: central
// differences of the true cost).
#[test]
fn the_finite_difference_check_catches_a_gradient_the_model_gets_wrong() {
    // T*nu = 24 (every component checked) and 300 (directional checks)
    for (nx, nu, horizon) in [(3, 2, 12), (3, 2, 150)] {
        let x0: Vec<f64> = (0..nx).map(|i| rnd(5, i as u64)).collect();
        let model = Poisoned {
            hidden: 1e-3,
            ..Poisoned::clean(0.0)
        };
        let p = Problem::new(model, x0, horizon).unwrap();
        let u0 = vec![0.1; horizon * nu];
        for method in Method::ALL {
            let r = solve(&p, method.options(), &u0, &mut NoObserver).unwrap();
            assert_eq!(
                r.status,
                Status::DerivativeMismatch,
                "{method:?}, T = {horizon}"
            );
            let mut o = method.options();
            o.stopping.check_gradient = false;
            let unchecked = solve(&p, o, &u0, &mut NoObserver).unwrap();
            assert_eq!(
                unchecked.status,
                Status::Converged,
                "{method:?}, T = {horizon}"
            );
            let g = fd_gradient(&p, &unchecked.controls);
            assert!((g[0] - 1e-3).abs() < 1e-6, "{method:?}: {:e}", g[0]);
        }
    }
}

/// `x_T[0] <= 0.05`: one terminal inequality on the test model, active at its optimum.
struct TerminalCap;
impl stagewise::model::AdConstraints for TerminalCap {
    fn dims(&self, at: stagewise::model::At) -> stagewise::model::ConstraintDims {
        let ineq = usize::from(at == stagewise::model::At::Terminal);
        stagewise::model::ConstraintDims { eq: 0, ineq }
    }
    fn evaluate<D: Scalar>(
        &self,
        _at: stagewise::model::At,
        x: &[D],
        _u: &[D],
        _eq: &mut [D],
        ineq: &mut [D],
    ) {
        if let Some(g) = ineq.first_mut() {
            *g = x[0] - 0.05;
        }
    }
}

// Issue 26, item 6: the augmented Lagrangian checks the gradient by finite differences once,
// at its end, instead of in every inner solve. The check still catches the cost term the
// derivatives leave out (the test above), for every method; and the inner solves run no
// check of their own: with the check on, the solve takes the same outer iterations and
// inner iterations as with it off (the check adds rollouts, not iterations), and its status
// alone differs. The interior-point method checks its converged solves too
// (`constrained/ipm/check.rs`): the same cost term ends in a mismatch there, the clean model
// passes.
#[test]
fn both_treatments_check_the_gradient_once_at_their_end() {
    let (nx, nu, horizon) = (3, 2, 12);
    let x0: Vec<f64> = (0..nx).map(|i| rnd(5, i as u64)).collect();
    let model = Poisoned {
        hidden: 1e-3,
        ..Poisoned::clean(0.0)
    };
    let p = Problem::new(model, x0.clone(), horizon)
        .unwrap()
        .with_constraints(AutoDiff(TerminalCap))
        .unwrap();
    let clean = Problem::new(Poisoned::clean(0.0), x0, horizon)
        .unwrap()
        .with_constraints(AutoDiff(TerminalCap))
        .unwrap();
    let u0 = vec![0.1; horizon * nu];
    for method in Method::ALL {
        for treatment in [BoundsTreatment::StageQp, BoundsTreatment::InteriorPoint] {
            let mut o = method.options();
            o.constraints.bounds = treatment;
            let checked = solve(&p, o, &u0, &mut NoObserver).unwrap();
            o.stopping.check_gradient = false;
            let unchecked = solve(&p, o, &u0, &mut NoObserver).unwrap();
            let case = format!("{method:?} {treatment:?}");
            if treatment == BoundsTreatment::StageQp {
                assert_eq!(unchecked.status, Status::Converged, "{case}");
                assert!(unchecked.outer_iterations() >= 2, "{case}");
                assert_eq!(checked.outer_iterations(), unchecked.outer_iterations());
            } else {
                // the interior point's Gauss-Newton methods may end at the acceptable level,
                // which is not checked
                let s = unchecked.status;
                assert!(
                    matches!(s, Status::Converged | Status::Acceptable),
                    "{case}: {s}"
                );
                if !matches!(method, Method::Ilqr | Method::Hybrid) {
                    assert_eq!(s, Status::Converged, "{case}");
                }
            }
            if unchecked.status == Status::Converged {
                assert_eq!(checked.status, Status::DerivativeMismatch, "{case}");
            }
            assert_eq!(checked.iterations, unchecked.iterations, "{case}");
            // with correct derivatives the check passes
            o.stopping.check_gradient = true;
            let r = solve(&clean, o, &u0, &mut NoObserver).unwrap();
            let s = r.status;
            assert!(
                matches!(s, Status::Converged | Status::Acceptable),
                "{case}: {s}"
            );
            if treatment == BoundsTreatment::StageQp {
                assert_eq!(s, Status::Converged, "{case}");
            }
        }
    }
}

/// `x' = x + u`, `c = x² - u²`: unbounded below in `u`.
struct Unbounded;
impl AdModel for Unbounded {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0];
        x[0] * x[0] - u[0] * u[0]
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x[0] * x[0]
    }
}

// Issue 13: a cost unbounded below once ended "converged (cost change)" at J = -1e307 with
// |u| = 1e153. Now the iterates are stopped at the divergence bounds (a candidate's cost below
// -1e30 or an entry beyond 1e15) with status Diverged and the last iterate within them.
#[test]
fn a_cost_unbounded_below_ends_diverged_within_the_bounds() {
    let p = Problem::new(AutoDiff(Unbounded), vec![0.5], 5).unwrap();
    for method in Method::ALL {
        for reg in [
            Regularization::levenberg_marquardt(),
            Regularization::ShiftIfIndefinite { margin: 1e-6 },
            Regularization::EigenShift { delta: 1e-6 },
        ] {
            let mut o = method.options();
            o.regularization = reg;
            let r = solve(&p, o, &[0.1; 5], &mut NoObserver).unwrap();
            assert_eq!(r.status, Status::Diverged, "{method:?} {reg:?}");
            assert!(r.cost >= -1e30, "{method:?} {reg:?}: {}", r.cost);
            let big = r
                .controls
                .iter()
                .chain(&r.states)
                .fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(big <= 1e15, "{method:?} {reg:?}: {big:e}");
        }
    }
}

// Multiple shooting (issue 16): from states that are not the rollout (gaps at every stage and
// at x_0), one full step of every method closes every gap and lands on the LQ optimum of the
// dense KKT solve above (the gapped QP's solution is that optimum: the QP is the problem),
// and the merit's predicted change at a = 1 equals its actual change (exact for LQ).
#[test]
fn lq_with_gaps_one_full_step_closes_them_on_the_dense_kkt_solution() {
    let (nx, nu, horizon) = (4, 2, 12);
    let p = problem(nx, nu, horizon, 3, 0.0);
    let reference = dense_kkt_lq(&p.model().0, p.x0(), horizon);
    let u0 = vec![0.3; horizon * nu];
    let rollout = p.rollout(&u0).unwrap().states;
    let states: Vec<f64> = rollout
        .iter()
        .enumerate()
        .map(|(k, x)| x + 0.3 * (1.3 * k as f64).cos())
        .collect();
    for method in Method::ALL {
        for reg in [Regularization::None, Regularization::levenberg_marquardt()] {
            let mut o = method.options();
            o.regularization = reg;
            let mut s = Solver::new(&p, o, &u0).unwrap();
            s.set_trajectory(&states, &u0).unwrap();
            assert!(s.max_gap() > 0.1);
            // J at the gapped trajectory: the stage costs at the given states
            let mut ws = p.model().workspace();
            let direct: f64 = (0..horizon)
                .map(|t| {
                    let mut next = vec![0.0; nx];
                    p.model().step(
                        t,
                        &states[t * nx..(t + 1) * nx],
                        &u0[t * nu..(t + 1) * nu],
                        &mut next,
                        &mut ws,
                    )
                })
                .sum::<f64>()
                + p.model().terminal_cost(&states[horizon * nx..], &mut ws);
            assert_eq!(s.cost(), direct);
            s.set_budget(Some(1), None).unwrap();
            assert_eq!(s.solve(&mut NoObserver).unwrap(), Status::MaxIterations);
            let rec = s.trace()[0];
            let what = format!("{method:?} {reg:?}");
            assert_eq!(rec.alpha, 1.0, "{what}");
            assert!(rec.max_gap > 0.1, "{what}");
            assert_eq!(s.max_gap(), 0.0, "{what}: a = 1 closes every gap");
            let err = max_diff(s.controls(), &reference);
            assert!(err < 1e-9, "{what}: {err:e}");
            let rel = (rec.actual_reduction - rec.predicted_reduction_accepted).abs()
                / rec.actual_reduction.abs();
            assert!(rel < 1e-9, "{what}: merit change {rec:?}");
            // the iterate is the rollout of its controls now
            let roll = p.rollout(s.controls()).unwrap();
            assert!(max_diff(&roll.states, s.states()) < 1e-12, "{what}");
            s.set_budget(Some(10), None).unwrap();
            assert_eq!(s.solve(&mut NoObserver).unwrap(), Status::Converged);
        }
    }
}
