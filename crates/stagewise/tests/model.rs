//! The problem model: validation errors, rollouts, and the discretization's values against
//! closed forms.

use faer::{Mat, MatMut};
use stagewise::derivatives::{AdModel, AutoDiff, Scalar};
use stagewise::model::{ContinuousDynamics, CostRule, Discretized, QuadraticCost, Scheme};
use stagewise::{Model, ModelError, Problem};

/// x' = a x + u, c = x² + u² (dimensions configurable to test validation).
#[derive(Clone, Debug)]
struct Linear {
    nx: usize,
    nu: usize,
    a: f64,
}

impl AdModel for Linear {
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn stage<D: Scalar>(&self, _t: usize, x: &[D], u: &[D], next: &mut [D]) -> D {
        for i in 0..self.nx {
            next[i] = x[i] * self.a + u[i % self.nu];
        }
        x.iter().chain(u).fold(D::from(0.0), |s, v| s + *v * *v)
    }
    fn terminal<D: Scalar>(&self, x: &[D]) -> D {
        x.iter().fold(D::from(0.0), |s, v| s + *v * *v)
    }
}

#[test]
fn construction_errors_are_typed() {
    let m = |nx, nu| AutoDiff(Linear { nx, nu, a: 1.0 });
    assert_eq!(
        Problem::new(m(2, 1), vec![0.0; 2], 0).unwrap_err(),
        ModelError::ZeroHorizon
    );
    assert_eq!(
        Problem::new(m(2, 1), vec![0.0; 3], 4).unwrap_err(),
        ModelError::X0Length {
            expected: 2,
            got: 3
        }
    );
    assert!(matches!(
        Problem::new(m(2, 1), vec![0.0, f64::NAN], 4).unwrap_err(),
        ModelError::NonFiniteX0 { index: 1, .. }
    ));
    assert_eq!(
        Problem::new(m(0, 1), vec![], 4).unwrap_err(),
        ModelError::ZeroStateDim
    );
    assert_eq!(
        Problem::new(m(1, 0), vec![0.0], 4).unwrap_err(),
        ModelError::ZeroControlDim
    );
    // the message names what is wrong
    let e = Problem::new(m(2, 1), vec![0.0; 3], 4).unwrap_err();
    assert_eq!(
        e.to_string(),
        "x0 has 3 entries, the model's state dimension is 2"
    );
}

#[test]
fn rollout_validates_controls_and_reports_non_finite_stage() {
    let p = Problem::new(
        AutoDiff(Linear {
            nx: 1,
            nu: 1,
            a: 2.0,
        }),
        vec![1.0],
        3,
    )
    .unwrap();
    assert_eq!(
        p.rollout(&[0.0; 2]).unwrap_err(),
        ModelError::ControlsLength {
            expected: 3,
            got: 2
        }
    );
    assert!(matches!(
        p.rollout(&[0.0, f64::INFINITY, 0.0]).unwrap_err(),
        ModelError::NonFiniteControl {
            stage: 1,
            index: 0,
            ..
        }
    ));
    // x: 1, 2+1 = 3, 6, 12 ; cost 1+1 + 9 + 36 + 144 (hand computed)
    let r = p.rollout(&[1.0, 0.0, 0.0]).unwrap();
    assert_eq!(r.states, vec![1.0, 3.0, 6.0, 12.0]);
    assert_eq!(r.stage_costs, vec![2.0, 9.0, 36.0, 144.0]);
    assert_eq!(r.cost, 191.0);
    // a = 1e300: x_1 = 1e300 is finite, c_1 = x_1² overflows to inf at stage 1
    let p = Problem::new(
        AutoDiff(Linear {
            nx: 1,
            nu: 1,
            a: 1e300,
        }),
        vec![1.0],
        3,
    )
    .unwrap();
    assert_eq!(
        p.rollout(&[0.0; 3]).unwrap_err(),
        ModelError::NonFinite {
            what: "stage cost",
            stage: 1
        }
    );
}

/// xdot = -x (scalar), for closed-form checks of the integrators.
#[derive(Debug)]
struct Decay;
impl ContinuousDynamics for Decay {
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    fn xdot<D: Scalar>(&self, x: &[D], u: &[D], out: &mut [D]) {
        out[0] = -x[0] + u[0];
    }
    fn jacobians(&self, _x: &[f64], _u: &[f64], mut gx: MatMut<'_, f64>, mut gu: MatMut<'_, f64>) {
        gx[(0, 0)] = -1.0;
        gu[(0, 0)] = 1.0;
    }
    fn weighted_hessian(
        &self,
        _x: &[f64],
        _u: &[f64],
        _w: &[f64],
        _hxx: MatMut<'_, f64>,
        _hux: MatMut<'_, f64>,
        _huu: MatMut<'_, f64>,
    ) {
    }
}

fn decay(scheme: Scheme, rule: CostRule, substeps: usize) -> Discretized<Decay> {
    let cost = QuadraticCost::scaled_identity(1, 2.0, 4.0, 10.0, vec![0.5]).unwrap();
    Discretized::new(Decay, cost, 0.5, substeps, scheme, rule).unwrap()
}

#[test]
fn euler_substeps_and_integrated_cost_match_closed_form() {
    let m = decay(Scheme::Euler, CostRule::Substeps, 10);
    let mut ws = m.workspace();
    let mut next = [0.0];
    let c = m.step(0, &[1.0], &[0.3], &mut next, &mut ws);
    // x_k follows x_{k+1} = (1-h) x_k + h u; cost sum h (1/2 2 (x_k - 0.5)^2 + 1/2 4 u^2)
    let h = 0.05;
    let (mut x, mut cost) = (1.0f64, 0.0);
    for _ in 0..10 {
        cost += h * ((x - 0.5).powi(2) + 2.0 * 0.09);
        x = (1.0 - h) * x + h * 0.3;
    }
    assert!((next[0] - x).abs() < 1e-15);
    assert!((c - cost).abs() < 1e-15);
    // the coarse rule: Dt * l(x0, u)
    let m = decay(Scheme::Euler, CostRule::ControlStep, 10);
    let c = m.step(0, &[1.0], &[0.3], &mut next, &mut m.workspace());
    assert!((c - 0.5 * (0.25 + 2.0 * 0.09)).abs() < 1e-15);
    // terminal 1/2 Qf (x - xf)^2
    assert!((m.terminal_cost(&[1.5], &mut m.workspace()) - 5.0).abs() < 1e-15);
}

#[test]
fn rk4_is_fourth_order_accurate() {
    // exact: x(0.5) = 0.3 + (1 - 0.3) e^{-0.5}; halving h divides the RK4 error by 2^4
    let exact = 0.3 + 0.7 * (-0.5f64).exp();
    let err = |n: usize| {
        let m = decay(Scheme::Rk4, CostRule::Substeps, n);
        let mut next = [0.0];
        m.step(0, &[1.0], &[0.3], &mut next, &mut m.workspace());
        (next[0] - exact).abs()
    };
    assert!(err(10) < 2e-8, "{}", err(10));
    let ratio = err(5) / err(10);
    assert!((14.0..18.0).contains(&ratio), "order ratio {ratio}");
    let mut next = [0.0];
    let e = decay(Scheme::Euler, CostRule::Substeps, 10);
    e.step(0, &[1.0], &[0.3], &mut next, &mut e.workspace());
    assert!((next[0] - exact).abs() > 1e-3);
}

#[test]
fn discretization_rejects_bad_settings() {
    let cost = || QuadraticCost::scaled_identity(1, 1.0, 1.0, 1.0, vec![0.0]).unwrap();
    assert!(matches!(
        Discretized::new(Decay, cost(), 0.0, 10, Scheme::Euler, CostRule::Substeps).unwrap_err(),
        ModelError::InvalidParameter { name, .. } if name == "Dt"
    ));
    assert!(matches!(
        Discretized::new(Decay, cost(), 0.1, 0, Scheme::Euler, CostRule::Substeps).unwrap_err(),
        ModelError::InvalidParameter { name, .. } if name == "substeps"
    ));
    let bad = QuadraticCost::new(
        Mat::zeros(2, 2),
        Mat::zeros(1, 1),
        Mat::zeros(1, 1),
        vec![0.0],
    );
    assert!(matches!(
        bad.unwrap_err(),
        ModelError::Shape { what: "Q", .. }
    ));
}

// Every block, every kind of non-finite value (NaN, ±inf), at the last entry of the block
// (beyond the vectorized part of a column); the extreme finite values (f64::MAX, the
// smallest subnormal, -0) are finite.
#[test]
fn first_non_finite_names_the_block_for_nan_and_both_infinities() {
    use stagewise::StageDerivatives;
    let names = ["f_x", "f_u", "c_x", "c_u", "c_xx", "c_ux", "c_uu"];
    let (nx, nu) = (11, 3);
    let mut d = StageDerivatives::zeros(nx, nu);
    fn last<'a>(m: &'a mut faer::MatMut<'_, f64>) -> &'a mut f64 {
        let (r, c) = (m.nrows() - 1, m.ncols() - 1);
        &mut m[(r, c)]
    }
    fn set_last(d: &mut StageDerivatives, b: usize, v: f64) {
        let mut d = d.blocks_mut();
        *match b {
            0 => last(&mut d.fx),
            1 => last(&mut d.fu),
            2 => d.cx.last_mut().unwrap(),
            3 => d.cu.last_mut().unwrap(),
            4 => last(&mut d.cxx),
            5 => last(&mut d.cux),
            _ => last(&mut d.cuu),
        } = v;
    }
    for (b, name) in names.iter().enumerate() {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            d.clear();
            set_last(&mut d, b, bad);
            assert_eq!(d.first_non_finite(), Some(*name), "{bad} in {name}");
        }
        for fine in [f64::MAX, -f64::MAX, f64::from_bits(1), -0.0] {
            d.clear();
            set_last(&mut d, b, fine);
            assert_eq!(d.first_non_finite(), None, "{fine} in {name}");
        }
    }
    // two bad blocks: the first in the documented order
    d.clear();
    d.blocks_mut().cuu[(0, 0)] = f64::NAN;
    d.blocks_mut().cx[0] = f64::INFINITY;
    assert_eq!(d.first_non_finite(), Some("c_x"));
}

/// The padding of a column-major matrix: rows `nrows..col_stride` of every column.
fn column_padding(m: faer::MatRef<'_, f64>) -> Vec<f64> {
    let stride = m.col_stride() as usize;
    let mut out = Vec::new();
    for j in 0..m.ncols() {
        for i in m.nrows()..stride {
            // SAFETY: faer allocates `col_stride` rows for every column of an owned matrix, so
            // the read stays inside the allocation; the matrices checked here had their padding
            // written by `stagewise::model::zeros` (if it had not, this would read the
            // allocator's leftovers, which is what the tests below are there to catch).
            out.push(unsafe { *m.as_ptr().add(j * stride + i) });
        }
    }
    out
}

/// Leaves freed blocks full of subnormals (the bit pattern of a small integer) for the next
/// allocations of about this size to pick up.
fn poison_heap(nrows: usize, ncols: usize) {
    let bad = f64::from_bits(1);
    let blocks: Vec<Mat<f64>> = (0..4)
        .map(|k| Mat::from_fn(nrows + 16 * (k % 2), ncols, |_, _| bad))
        .collect();
    drop(blocks);
}

/// Reference: the definition (zero entries, zero padding); the heap is first filled with
/// subnormals so that a constructor that leaves the padding alone shows them.
#[test]
fn zeros_and_from_fn_zero_the_column_padding() {
    let mut padded = 0;
    for (r, c) in [
        (50, 25),
        (25, 50),
        (3, 1),
        (1, 4),
        (100, 50),
        (7, 7),
        (8, 3),
        (0, 3),
        (3, 0),
    ] {
        poison_heap(r, c);
        let z = stagewise::model::zeros(r, c);
        assert_eq!((z.nrows(), z.ncols()), (r, c));
        assert!((0..c).all(|j| z.col_as_slice(j).iter().all(|&x| x == 0.0)));
        let pad = column_padding(z.as_ref());
        assert!(pad.iter().all(|&x| x.to_bits() == 0), "{r}x{c}: {pad:?}");
        padded += pad.len();
        poison_heap(r, c);
        let f = stagewise::model::from_fn(r, c, |i, j| (i * 10 + j) as f64 + 0.5);
        for j in 0..c {
            for i in 0..r {
                assert_eq!(f[(i, j)], (i * 10 + j) as f64 + 0.5);
            }
        }
        assert!(column_padding(f.as_ref()).iter().all(|&x| x.to_bits() == 0));
    }
    // the shapes above do have padding to check (faer pads columns to the SIMD width)
    assert!(padded > 0);
}

/// The solver's per-stage matrices (derivatives, value Hessians, gains) keep zero padding
/// through an iteration: faer's products never write it, so zeroing it once at construction
/// holds.
#[test]
fn solver_matrices_keep_zero_padding() {
    for method in [stagewise::Method::Ilqr, stagewise::Method::Ddp] {
        // 9 states: the blocks with 9 rows have padding (7 entries per column)
        poison_heap(9, 9);
        let p = Problem::new(
            AutoDiff(Linear {
                nx: 9,
                nu: 3,
                a: 1.1,
            }),
            vec![1.0; 9],
            6,
        )
        .unwrap();
        let mut s = stagewise::Solver::new(&p, method.options(), &[0.3; 18]).unwrap();
        for _ in 0..2 {
            s.compute_derivatives().unwrap();
            s.backward_pass().unwrap();
            s.try_step(1.0);
            s.accept_step(1.0);
        }
        let mut checked = 0;
        for t in 0..6 {
            let d = s.stage_derivatives(t);
            for m in [d.fx(), d.fu(), d.cxx(), d.cux(), d.cuu()] {
                let pad = column_padding(m);
                assert!(pad.iter().all(|&x| x.to_bits() == 0), "stage {t}: {pad:?}");
                checked += pad.len();
            }
            for pad in [
                column_padding(s.value_hessian(t)),
                column_padding(s.feedback(t)),
            ] {
                assert!(pad.iter().all(|&x| x.to_bits() == 0), "stage {t}: {pad:?}");
                checked += pad.len();
            }
        }
        assert!(checked > 0);
    }
}

/// The one-buffer layout of `StageDerivatives`: every entry of every block written through
/// `blocks_mut` reads back through the accessors (reference: a distinct value per entry, so
/// overlapping blocks or a wrong stride show), `clear` zeroes all of it, and clones compare
/// equal. Blocks of 8 rows or more start their columns on 64-byte boundaries.
#[test]
fn stage_derivative_blocks_are_disjoint_and_aligned() {
    use stagewise::StageDerivatives;
    for (nx, nu) in [
        (1, 1),
        (4, 1),
        (3, 2),
        (7, 9),
        (8, 8),
        (12, 4),
        (50, 25),
        (17, 1),
    ] {
        let mut d = StageDerivatives::zeros(nx, nu);
        let value = |b: usize, i: usize, j: usize| (1 + b * 1_000_000 + i * 1000 + j) as f64;
        {
            let mut w = d.blocks_mut();
            for (b, m) in [&mut w.fx, &mut w.fu, &mut w.cxx, &mut w.cux, &mut w.cuu]
                .into_iter()
                .enumerate()
            {
                for j in 0..m.ncols() {
                    for i in 0..m.nrows() {
                        m[(i, j)] = value(b, i, j);
                    }
                }
            }
            for (i, x) in w.cx.iter_mut().enumerate() {
                *x = value(5, i, 0);
            }
            for (i, x) in w.cu.iter_mut().enumerate() {
                *x = value(6, i, 0);
            }
        }
        let blocks = [d.fx(), d.fu(), d.cxx(), d.cux(), d.cuu()];
        let shapes = [(nx, nx), (nx, nu), (nx, nx), (nu, nx), (nu, nu)];
        for (b, (m, shape)) in blocks.into_iter().zip(shapes).enumerate() {
            assert_eq!((m.nrows(), m.ncols()), shape, "{nx}x{nu} block {b}");
            for j in 0..m.ncols() {
                for i in 0..m.nrows() {
                    assert_eq!(m[(i, j)], value(b, i, j), "{nx}x{nu} block {b} ({i}, {j})");
                }
            }
            if m.nrows() >= 8 {
                assert_eq!(m.as_ptr() as usize % 64, 0, "{nx}x{nu} block {b}");
                assert_eq!(m.col_stride() % 8, 0, "{nx}x{nu} block {b}");
            }
        }
        assert!((0..nx).all(|i| d.cx()[i] == value(5, i, 0)));
        assert!((0..nu).all(|i| d.cu()[i] == value(6, i, 0)));
        let copy = d.clone();
        assert_eq!(copy, d);
        assert_eq!(copy.fx()[(nx - 1, nx - 1)], value(0, nx - 1, nx - 1));
        d.clear();
        assert_ne!(copy, d);
        assert_eq!(d, StageDerivatives::zeros(nx, nu));
        assert!(d.cx().iter().chain(d.cu()).all(|&x| x == 0.0));
        assert!((0..nx).all(|j| (0..nx).all(|i| d.fx()[(i, j)] == 0.0 && d.cxx()[(i, j)] == 0.0)));

        // the dynamics Hessian and the terminal derivatives share the storage
        let mut h = stagewise::DynamicsHessian::zeros(nx, nu);
        let mut term = stagewise::TerminalDerivatives::zeros(nx);
        {
            let mut w = h.blocks_mut();
            for (b, m) in [&mut w.xx, &mut w.ux, &mut w.uu].into_iter().enumerate() {
                for j in 0..m.ncols() {
                    for i in 0..m.nrows() {
                        m[(i, j)] = value(b, i, j);
                    }
                }
            }
            let mut w = term.blocks_mut();
            for (i, x) in w.x.iter_mut().enumerate() {
                *x = value(3, i, 0);
            }
            for j in 0..nx {
                for i in 0..nx {
                    w.xx[(i, j)] = value(4, i, j);
                }
            }
        }
        let blocks = [h.xx(), h.ux(), h.uu(), term.xx()];
        let shapes = [(nx, nx), (nu, nx), (nu, nu), (nx, nx)];
        for (b, (m, shape)) in blocks.into_iter().zip(shapes).enumerate() {
            let b = if b == 3 { 4 } else { b };
            assert_eq!((m.nrows(), m.ncols()), shape);
            assert!((0..m.ncols()).all(|j| (0..m.nrows()).all(|i| m[(i, j)] == value(b, i, j))));
        }
        assert!((0..nx).all(|i| term.x()[i] == value(3, i, 0)));
        assert_eq!(h.first_non_finite(), None);
        h.blocks_mut().uu[(nu - 1, nu - 1)] = f64::NAN;
        assert_eq!(h.first_non_finite(), Some("w·f_uu"));
        h.clear();
        assert_eq!(h, stagewise::DynamicsHessian::zeros(nx, nu));
    }
}
