//! Issue 26: the interior-point method on a convex, linear-quadratic problem with every kind of
//! constraint (stage and terminal equalities, state and control inequalities, control limits),
//! checked against computations independent of the Riccati recursion:
//!
//! - one step at a primal-dual point with gaps (multiple shooting) equals the solution of the
//!   dense, unreduced Newton system of the barrier KKT conditions, `[H C' G' 0; C 0 0 0;
//!   G 0 0 I; 0 0 S Z] Δ = -r`, assembled here from the problem's matrices and solved by
//!   faer's LU (1e-10);
//! - the whole solve reaches the QP's optimum: the solution of the dense KKT system of the
//!   active set the solve reports, whose multipliers are non-negative and whose inactive rows
//!   are feasible (the optimality conditions of the QP, checked on the dense system).

use faer::linalg::solvers::Solve;
use faer::Mat;
use stagewise::constrained::ipm::{self, Point};
use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::model::{AdConstraints, At, ConstraintDims};
use stagewise::{BoundsTreatment, Method, NoObserver, Options, Problem, Status};

const NX: usize = 2;
const NU: usize = 2;
const T: usize = 6;
const A: [[f64; 2]; 2] = [[1.0, 0.5], [0.0, 1.0]];
const B: [[f64; 2]; 2] = [[0.1, 0.05], [0.5, -0.3]];
const Q: [f64; 2] = [1.0, 0.5];
const R: [f64; 2] = [0.1, 0.2];
/// `u' N x` cross term
const N: [[f64; 2]; 2] = [[0.05, 0.0], [0.0, -0.02]];
const QF: [f64; 2] = [10.0, 10.0];
const QF_LIN: [f64; 2] = [-1.0, 0.3];
const X0: [f64; 2] = [0.3, -0.2];
const TARGET: [f64; 2] = [1.0, 0.0];
/// limits of `u_1`
const U1_MAX: f64 = 2.0;

struct Lq;
impl AdModel for Lq {
    fn nx(&self) -> usize {
        NX
    }
    fn nu(&self) -> usize {
        NU
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        let mut c = D::from(0.0);
        for i in 0..2 {
            next[i] = x[0] * A[i][0] + x[1] * A[i][1] + u[0] * B[i][0] + u[1] * B[i][1];
            c += x[i] * x[i] * (0.5 * Q[i]) + u[i] * u[i] * (0.5 * R[i]);
            c += u[i] * (x[0] * N[i][0] + x[1] * N[i][1]);
        }
        c
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        (0..2).fold(D::from(0.0), |c, i| {
            c + x[i] * x[i] * (0.5 * QF[i]) + x[i] * QF_LIN[i]
        })
    }
}

/// Stage rows `g`: `u_0 - 0.3 <= 0`, `-x_1 - 0.5 <= 0`, `x_0 + u_1 - 1 <= 0`; the equality
/// `x_0 + u_0 - 0.2 = 0` at stage 2; terminal `x_T = TARGET` and `x_0 + x_1 - 2 <= 0`.
struct Rows;
impl AdConstraints for Rows {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Stage(2) => ConstraintDims { eq: 1, ineq: 3 },
            At::Stage(_) => ConstraintDims { eq: 0, ineq: 3 },
            At::Terminal => ConstraintDims { eq: 2, ineq: 1 },
        }
    }
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], u: &[D], eq: &mut [D], ineq: &mut [D]) {
        match at {
            At::Stage(t) => {
                ineq[0] = u[0] - 0.3;
                ineq[1] = -x[1] - 0.5;
                ineq[2] = x[0] + u[1] - 1.0;
                if t == 2 {
                    eq[0] = x[0] + u[0] - 0.2;
                }
            }
            At::Terminal => {
                eq[0] = x[0] - TARGET[0];
                eq[1] = x[1] - TARGET[1];
                ineq[0] = x[0] + x[1] - 2.0;
            }
        }
    }
}

fn problem() -> Problem<AutoDiff<Lq>> {
    Problem::new(AutoDiff(Lq), X0.to_vec(), T)
        .unwrap()
        .with_control_bounds(&[f64::NEG_INFINITY, -U1_MAX], &[f64::INFINITY, U1_MAX])
        .unwrap()
        .with_constraints(AutoDiff(Rows))
        .unwrap()
}

/// The QP in the stacked variable `y = (x_1..x_T, u_0..u_{T-1})`: `1/2 y'Hy + q'y`,
/// `C y = d` (dynamics rows `A x_t + B u_t - x_{t+1}` first, multiplier `λ_{t+1}`; then the
/// equalities in stage order), `G y <= b` (the inequality rows in the solver's order: each
/// stage's `g`, then its limit rows `u_1 - hi`, `lo - u_1`).
struct Dense {
    h: Mat<f64>,
    q: Vec<f64>,
    c: Mat<f64>,
    d: Vec<f64>,
    g: Mat<f64>,
    b: Vec<f64>,
}

fn xi(t: usize, i: usize) -> Option<usize> {
    (t >= 1).then(|| (t - 1) * NX + i)
}
fn ui(t: usize, i: usize) -> usize {
    T * NX + t * NU + i
}

fn dense() -> Dense {
    let n = T * (NX + NU);
    let mut h = Mat::zeros(n, n);
    let mut q = vec![0.0; n];
    for t in 0..T {
        for i in 0..2 {
            h[(ui(t, i), ui(t, i))] = R[i];
            for j in 0..2 {
                match xi(t, j) {
                    Some(x) => {
                        h[(ui(t, i), x)] = N[i][j];
                        h[(x, ui(t, i))] = N[i][j];
                    }
                    None => q[ui(t, i)] += N[i][j] * X0[j],
                }
            }
            if let Some(x) = xi(t, i) {
                h[(x, x)] = Q[i];
            }
        }
    }
    for i in 0..2 {
        let x = xi(T, i).unwrap();
        h[(x, x)] = QF[i];
        q[x] = QF_LIN[i];
    }
    let (mut crow, mut d) = (Vec::new(), Vec::new());
    for t in 0..T {
        for i in 0..2 {
            let mut r = vec![0.0; n];
            let mut rhs = 0.0;
            for j in 0..2 {
                match xi(t, j) {
                    Some(x) => r[x] = A[i][j],
                    None => rhs -= A[i][j] * X0[j],
                }
                r[ui(t, j)] = B[i][j];
            }
            r[xi(t + 1, i).unwrap()] = -1.0;
            crow.push(r);
            d.push(rhs);
        }
    }
    let mut r = vec![0.0; n];
    r[xi(2, 0).unwrap()] = 1.0;
    r[ui(2, 0)] = 1.0;
    crow.push(r);
    d.push(0.2);
    for i in 0..2 {
        let mut r = vec![0.0; n];
        r[xi(T, i).unwrap()] = 1.0;
        crow.push(r);
        d.push(TARGET[i]);
    }
    let (mut grow, mut b) = (Vec::new(), Vec::new());
    let mut push = |entries: &[(Option<usize>, f64)], rhs: f64, x0: f64| {
        let mut r = vec![0.0; n];
        for (k, v) in entries {
            if let Some(k) = k {
                r[*k] = *v;
            }
        }
        grow.push(r);
        b.push(rhs - x0);
    };
    for t in 0..T {
        let x0 = |j: usize| if t == 0 { X0[j] } else { 0.0 };
        push(&[(Some(ui(t, 0)), 1.0)], 0.3, 0.0);
        push(&[(xi(t, 1), -1.0)], 0.5, -x0(1));
        push(&[(xi(t, 0), 1.0), (Some(ui(t, 1)), 1.0)], 1.0, x0(0));
        push(&[(Some(ui(t, 1)), 1.0)], U1_MAX, 0.0);
        push(&[(Some(ui(t, 1)), -1.0)], U1_MAX, 0.0);
    }
    push(&[(xi(T, 0), 1.0), (xi(T, 1), 1.0)], 2.0, 0.0);
    let rows = |v: &Vec<Vec<f64>>| Mat::from_fn(v.len(), n, |i, j| v[i][j]);
    Dense {
        h,
        q,
        c: rows(&crow),
        d,
        g: rows(&grow),
        b,
    }
}

fn y_of(p: &Point) -> Vec<f64> {
    let mut y = p.states[NX..].to_vec();
    y.extend_from_slice(&p.controls);
    y
}

fn mat_vec(m: &Mat<f64>, v: &[f64]) -> Vec<f64> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)] * v[j]).sum())
        .collect()
}
fn mat_t_vec(m: &Mat<f64>, v: &[f64]) -> Vec<f64> {
    (0..m.ncols())
        .map(|j| (0..m.nrows()).map(|i| m[(i, j)] * v[i]).sum())
        .collect()
}

/// A point with gaps, positive slacks and multipliers, and arbitrary λ and ν.
fn a_point(p: &Problem<AutoDiff<Lq>>) -> Point {
    let mut pt = Point::for_problem(p);
    let wave = |k: usize, a: f64| a * ((k as f64) * 0.7 + 0.3).sin();
    for (k, u) in pt.controls.iter_mut().enumerate() {
        *u = wave(k, 0.4);
    }
    for (k, x) in pt.states.iter_mut().enumerate() {
        *x = if k < NX { X0[k] } else { wave(k + 3, 0.8) };
    }
    for (k, l) in pt.dynamics.iter_mut().enumerate() {
        *l = wave(k + 7, 1.5);
    }
    for (k, v) in pt.eq.iter_mut().enumerate() {
        *v = wave(k + 11, 2.0);
    }
    for (k, s) in pt.slacks.iter_mut().enumerate() {
        *s = 0.05 + wave(k + 13, 0.5).abs();
    }
    for (k, z) in pt.ineq.iter_mut().enumerate() {
        *z = 0.1 + wave(k + 17, 1.0).abs();
    }
    // the rows' multipliers `y` apart from `z` (free in sign; on the limits' rows the solver
    // keeps them equal to `z`, here they are not: the step must not depend on them)
    for (k, y) in pt.rows.iter_mut().enumerate() {
        *y = wave(k + 19, 1.0);
    }
    pt
}

fn ipm_options(m: Method) -> Options {
    let mut o = m.options();
    o.constraints.bounds = BoundsTreatment::InteriorPoint;
    o
}

#[test]
fn one_step_equals_the_dense_kkt_solve_of_the_barrier_system() {
    let p = problem();
    let pt = a_point(&p);
    let mu = 0.03;
    let dn = dense();
    let (n, mc, mg) = (dn.h.nrows(), dn.c.nrows(), dn.g.nrows());
    assert_eq!((mc, mg), (T * NX + 3, pt.slacks.len()));
    let y = y_of(&pt);
    let mut yeq = pt.dynamics[NX..].to_vec();
    yeq.extend_from_slice(&pt.eq);
    // residuals of the barrier KKT conditions
    let mut r1: Vec<f64> = mat_vec(&dn.h, &y)
        .iter()
        .zip(&dn.q)
        .map(|(a, b)| a + b)
        .collect();
    for (r, v) in r1.iter_mut().zip(mat_t_vec(&dn.c, &yeq)) {
        *r += v;
    }
    for (r, v) in r1.iter_mut().zip(mat_t_vec(&dn.g, &pt.ineq)) {
        *r += v;
    }
    let r2: Vec<f64> = mat_vec(&dn.c, &y)
        .iter()
        .zip(&dn.d)
        .map(|(a, b)| a - b)
        .collect();
    let r3: Vec<f64> = (0..mg)
        .map(|i| mat_vec(&dn.g, &y)[i] - dn.b[i] + pt.slacks[i])
        .collect();
    let r4: Vec<f64> = (0..mg).map(|i| pt.slacks[i] * pt.ineq[i] - mu).collect();
    // [H C' G' 0; C 0 0 0; G 0 0 I; 0 0 S Z] (dy, dyeq, dz, ds) = -(r1, r2, r3, r4)
    let size = n + mc + 2 * mg;
    let mut k = Mat::zeros(size, size);
    let (oc, og, os) = (n, n + mc, n + mc + mg);
    for i in 0..n {
        for j in 0..n {
            k[(i, j)] = dn.h[(i, j)];
        }
        for j in 0..mc {
            k[(i, oc + j)] = dn.c[(j, i)];
            k[(oc + j, i)] = dn.c[(j, i)];
        }
        for j in 0..mg {
            k[(i, og + j)] = dn.g[(j, i)];
            k[(og + j, i)] = dn.g[(j, i)];
        }
    }
    for i in 0..mg {
        k[(og + i, os + i)] = 1.0;
        k[(os + i, og + i)] = pt.slacks[i];
        k[(os + i, os + i)] = pt.ineq[i];
    }
    let rhs: Vec<f64> = r1
        .iter()
        .chain(&r2)
        .chain(&r3)
        .chain(&r4)
        .map(|v| -v)
        .collect();
    let sol = k
        .partial_piv_lu()
        .solve(Mat::from_fn(size, 1, |i, _| rhs[i]));
    let sol: Vec<f64> = (0..size).map(|i| sol[(i, 0)]).collect();

    // both stage codes: the fixed-size stage (the stages without rows; this problem's 2x2 is
    // one of its sizes) and the general one for every stage
    for (method, fixed) in [
        Method::Ilqr,
        Method::Sqp,
        Method::StagewiseNewton,
        Method::Ddp,
    ]
    .into_iter()
    .flat_map(|m| [(m, true), (m, false)])
    {
        let mut options = ipm_options(method);
        options.fixed_size_kernels = fixed;
        let step = ipm::newton_step(&p, &options, &pt, mu).unwrap();
        let mut ours = step.dx[NX..].to_vec();
        ours.extend_from_slice(&step.du);
        ours.extend_from_slice(&step.dlam[NX..]);
        ours.extend_from_slice(&step.deq);
        ours.extend_from_slice(&step.dz);
        ours.extend_from_slice(&step.ds);
        let scale = sol.iter().fold(1.0f64, |m, v| m.max(v.abs()));
        for (i, (a, b)) in ours.iter().zip(&sol).enumerate() {
            assert!(
                (a - b).abs() <= 1e-10 * scale,
                "{} (fixed size {fixed}): entry {i}: Riccati {a} against dense {b}",
                method.name()
            );
        }
        assert!(step.dx[..NX].iter().all(|d| *d == 0.0));
        // the rows' multipliers: Newton's `y + dy` is the merged system's `z + dz` (the slack's
        // stationarity `y = z`, linearized, without regularization), whatever `y` was
        let dz = &sol[og..og + mg];
        for i in 0..mg {
            let (a, b) = (pt.rows[i] + step.dy[i], pt.ineq[i] + dz[i]);
            assert!(
                (a - b).abs() <= 1e-10 * scale,
                "{} (fixed size {fixed}): row {i}: y + dy = {a} against z + dz = {b}",
                method.name()
            );
        }
    }
}

#[test]
fn the_solve_reaches_the_optimum_of_the_dense_qp() {
    let p = problem();
    let dn = dense();
    for method in [
        Method::Ilqr,
        Method::Ddp,
        Method::StagewiseNewton,
        Method::Sqp,
    ] {
        let sol = ipm::solve(&p, &ipm_options(method), &[0.0; T * NU], &mut NoObserver).unwrap();
        let r = &sol.result;
        assert_eq!(r.status, Status::Converged, "{}", method.name());
        let v = r.max_violation();
        assert!(v <= 1e-8, "{}: {v}", method.name());
        // the active set of the solve: rows with z > s
        let y = y_of(&sol.point);
        let pt = &sol.point;
        let active: Vec<usize> = (0..dn.g.nrows())
            .filter(|&i| pt.ineq[i] > pt.slacks[i])
            .collect();
        // the dense KKT system of that active set: [H C' Ga'; C 0 0; Ga 0 0] = [-q; d; b_a]
        let (n, mc, ma) = (dn.h.nrows(), dn.c.nrows(), active.len());
        let size = n + mc + ma;
        let mut k = Mat::zeros(size, size);
        let mut rhs = vec![0.0; size];
        for i in 0..n {
            rhs[i] = -dn.q[i];
            for j in 0..n {
                k[(i, j)] = dn.h[(i, j)];
            }
            for j in 0..mc {
                k[(i, n + j)] = dn.c[(j, i)];
                k[(n + j, i)] = dn.c[(j, i)];
            }
            for (a, &row) in active.iter().enumerate() {
                k[(i, n + mc + a)] = dn.g[(row, i)];
                k[(n + mc + a, i)] = dn.g[(row, i)];
            }
        }
        rhs[n..n + mc].copy_from_slice(&dn.d);
        for (a, &row) in active.iter().enumerate() {
            rhs[n + mc + a] = dn.b[row];
        }
        let sol = k
            .partial_piv_lu()
            .solve(Mat::from_fn(size, 1, |i, _| rhs[i]));
        let y_star: Vec<f64> = (0..n).map(|i| sol[(i, 0)]).collect();
        // the QP's optimality conditions at that solution
        for a in 0..ma {
            assert!(
                sol[(n + mc + a, 0)] >= -1e-10,
                "{}: negative multiplier",
                method.name()
            );
        }
        let gy = mat_vec(&dn.g, &y_star);
        for i in 0..dn.g.nrows() {
            assert!(
                gy[i] - dn.b[i] <= 1e-10,
                "{}: row {i} infeasible",
                method.name()
            );
        }
        // at tol 1e-8 the complementarity s z <= 1e-8 leaves an active row's slack at about
        // 1e-8 / z: the point is within 1e-6, its cost within 1e-8 relative
        let dy: Vec<f64> = y.iter().zip(&y_star).map(|(a, b)| a - b).collect();
        for (i, d) in dy.iter().enumerate() {
            assert!(
                d.abs() <= 1e-6,
                "{}: y[{i}] off the QP's by {d}",
                method.name()
            );
        }
        let grad: Vec<f64> = mat_vec(&dn.h, &y_star)
            .iter()
            .zip(&dn.q)
            .map(|(a, b)| a + b)
            .collect();
        let hd = mat_vec(&dn.h, &dy);
        let dj: f64 = (0..n).map(|i| grad[i] * dy[i] + 0.5 * dy[i] * hd[i]).sum();
        assert!(
            dj.abs() <= 1e-8 * r.cost.abs().max(1.0),
            "{}: J - J* = {dj}",
            method.name()
        );
        assert!(
            !active.is_empty(),
            "the test's problem has active inequalities"
        );
    }
}

/// `x_{t+1} = (x_t,0 + u_t, x_t,1)`, `J = Σ u²`, `x_0 = 0`, T = 3, with `|u| <= 1` and the
/// terminal equality `x_T,0 = target` (listed `copies` times).
struct Integrator;
impl AdModel for Integrator {
    fn nx(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        1
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        next[0] = x[0] + u[0];
        next[1] = x[1];
        u[0] * u[0]
    }
    fn terminal<D: Scalar>(&self, _x: &[D]) -> D {
        D::from(0.0)
    }
}
struct Target {
    target: f64,
    copies: usize,
}
impl AdConstraints for Target {
    fn dims(&self, at: At) -> ConstraintDims {
        match at {
            At::Terminal => ConstraintDims {
                eq: self.copies,
                ineq: 0,
            },
            At::Stage(_) => ConstraintDims::default(),
        }
    }
    fn evaluate<D: Scalar>(&self, at: At, x: &[D], _u: &[D], eq: &mut [D], _ineq: &mut [D]) {
        if at == At::Terminal {
            eq.iter_mut().for_each(|e| *e = x[0] - self.target);
        }
    }
}
fn integrator(target: f64, copies: usize) -> Problem<AutoDiff<Integrator>> {
    Problem::new(AutoDiff(Integrator), vec![0.0, 0.0], 3)
        .unwrap()
        .with_control_bounds(&[-1.0], &[1.0])
        .unwrap()
        .with_constraints(AutoDiff(Target { target, copies }))
        .unwrap()
}

/// `x_3 = 10` is out of reach with `|u| <= 1` (at most 3): the solve ends locally infeasible
/// at its closest point, by the restoration phase: the ℓ1 violation of the limits,
/// `Σ max(0, u_t - 1) = 10 - 3 = 7` (the equality is kept exactly), the least any point
/// on the equality has (how it is split among the stages is the proximal term's choice).
#[test]
fn a_locally_infeasible_problem_ends_with_its_status_at_the_closest_point() {
    let p = integrator(10.0, 1);
    for m in [
        Method::Ilqr,
        Method::Ddp,
        Method::StagewiseNewton,
        Method::Sqp,
    ] {
        let r = stagewise::solve(&p, ipm_options(m), &[0.0; 3], &mut NoObserver).unwrap();
        assert_eq!(r.status, Status::LocallyInfeasible, "{}", m.name());
        let excess: f64 = r.controls.iter().map(|u| (u - 1.0).max(0.0)).sum();
        assert!(
            (excess - 7.0).abs() < 1e-6,
            "{}: Σ max(0, u - 1) = {excess}",
            m.name()
        );
        assert!(
            (r.states[6] - 10.0).abs() < 1e-8,
            "{}: x_3 = {}",
            m.name(),
            r.states[6]
        );
        assert!(r.trace.iter().any(|t| t.barrier.unwrap().restoration));
    }
}

/// The equality listed twice (rank-deficient rows): the recursion drops the dependent row,
/// and the solve reaches the optimum of the problem with one row, `u = (0.5, 0.5, 0.5)`,
/// `J = 0.75` (by hand: equal controls minimize Σ u² on Σ u = 1.5), the multipliers of the
/// two rows summing to the single row's. More rows than states at the terminal stage cannot
/// be independent: refused with a typed error when the problem is built.
#[test]
fn duplicated_equality_rows_are_handled_by_the_recursion() {
    let once = stagewise::solve(
        &integrator(1.5, 1),
        ipm_options(Method::Sqp),
        &[0.0; 3],
        &mut NoObserver,
    )
    .unwrap();
    let twice = stagewise::solve(
        &integrator(1.5, 2),
        ipm_options(Method::Sqp),
        &[0.0; 3],
        &mut NoObserver,
    )
    .unwrap();
    for r in [&once, &twice] {
        assert_eq!(r.status, Status::Converged);
        assert!((r.cost - 0.75).abs() < 1e-8, "J = {}", r.cost);
        for u in &r.controls {
            assert!((u - 0.5).abs() < 1e-8, "u = {u}");
        }
    }
    let (m1, m2) = (once.multipliers().unwrap(), twice.multipliers().unwrap());
    assert!(
        (m2.eq[0] + m2.eq[1] - m1.eq[0]).abs() < 1e-8,
        "{:?} against {:?}",
        m2.eq,
        m1.eq
    );
    // ∂J/∂u_t = 2 u_t = 1 = -ν (the multiplier of x_3 - 1.5 = 0 along x_3 = Σ u)
    assert!((m1.eq[0] + 1.0).abs() < 1e-8, "ν = {}", m1.eq[0]);
    let three = Problem::new(AutoDiff(Integrator), vec![0.0, 0.0], 3)
        .unwrap()
        .with_constraints(AutoDiff(Target {
            target: 1.5,
            copies: 3,
        }));
    assert!(matches!(
        three,
        Err(stagewise::ModelError::TooManyEqualities {
            count: 3,
            limit: 2,
            ..
        })
    ));
}

/// Controls far outside the limits: the start is pushed inside (the slacks of the violated
/// rows start at `bound_push`), never an error; the solve converges to the optimum.
#[test]
fn a_start_outside_the_limits_is_pushed_inside() {
    let p = integrator(1.5, 1);
    let r = stagewise::solve(
        &p,
        ipm_options(Method::Ddp),
        &[5.0, -7.0, 30.0],
        &mut NoObserver,
    )
    .unwrap();
    assert_eq!(r.status, Status::Converged);
    assert!((r.cost - 0.75).abs() < 1e-8, "J = {}", r.cost);
}

/// The four-point difference default of `Constraints::hessian` against the exact one of
/// `AutoDiff` (hyper-dual numbers) on a nonlinear constraint pair.
#[test]
fn the_constraint_hessians_by_differences_and_by_hyper_duals_agree() {
    use stagewise::model::{ConstraintJacobians, Constraints};
    struct Curved;
    impl AdConstraints for Curved {
        fn dims(&self, _at: At) -> ConstraintDims {
            ConstraintDims { eq: 1, ineq: 1 }
        }
        fn evaluate<D: Scalar>(&self, _at: At, x: &[D], u: &[D], eq: &mut [D], ineq: &mut [D]) {
            eq[0] = x[0].sin() * u[0] + x[1] * x[1] * x[0];
            ineq[0] = (x[1] * u[1]).exp() - u[0] * u[0] * x[0];
        }
    }
    struct ByDifferences;
    impl Constraints for ByDifferences {
        fn dims(&self, at: At) -> ConstraintDims {
            Curved.dims(at)
        }
        fn evaluate(&self, at: At, x: &[f64], u: &[f64], eq: &mut [f64], ineq: &mut [f64]) {
            Curved.evaluate(at, x, u, eq, ineq)
        }
    }
    let (x, u, w) = ([0.3, -0.7], [1.2, 0.4], ([1.5], [-0.8]));
    let dims = ConstraintDims { eq: 1, ineq: 1 };
    let mut exact = ConstraintJacobians::new(2, 2, dims);
    let mut fd = ConstraintJacobians::new(2, 2, dims);
    AutoDiff(Curved).hessian(At::Stage(0), &x, &u, (&w.0, &w.1), &mut exact);
    ByDifferences.hessian(At::Stage(0), &x, &u, (&w.0, &w.1), &mut fd);
    let (a, b) = (exact.hessian(), fd.hessian());
    assert_eq!((a.nrows(), a.ncols()), (4, 4));
    for i in 0..4 {
        for j in 0..4 {
            assert!(
                (a[(i, j)] - b[(i, j)]).abs() < 1e-6,
                "({i}, {j}): {} against {}",
                a[(i, j)],
                b[(i, j)]
            );
        }
    }
    // one entry by hand: ∂²/∂x_0∂u_0 of 1.5 (sin x_0 u_0 + ...) - 0.8 (... - u_0² x_0)
    let by_hand = 1.5 * x[0].cos() + 0.8 * 2.0 * u[0];
    assert!((a[(0, 2)] - by_hand).abs() < 1e-12);
}
