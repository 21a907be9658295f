//! The interior-point sweep's stage without equality rows (most stages) with the sizes as
//! constants, `nx = N <= 6`, `nu = M <= 3`: `Q`, the Cholesky factor of `Q_uu`, the gains and
//! the value function of [`riccati`](super::riccati) in stack arrays.
//!
//! ```text
//!   Q_xx = H̃_xx + A'S A,  Q_ux = H̃_ux + B'S A,  Q_uu = H̃_uu + B'S B,
//!   q_x = q̃_x + A'(s + S d),  q_u = q̃_u + B'(s + S d),
//!   K = -Q_uu⁻¹ Q_ux,  k = -Q_uu⁻¹ q_u,
//!   S_t = Q_xx + K'Q_uu K + K'Q_ux + Q_ux'K  (symmetrized),
//!   s_t = q_x + K'(Q_uu k + q_u) + Q_ux'k.
//! ```
//!
//! Written by hand for the reason the engine's fixed-size kernels are
//! (`engine/stage/fixed_size.rs`): on runtime sizes the general stage's dozen small products,
//! each a call that dispatches on its shape, cost far more than their arithmetic at these
//! sizes. The general stage took about 20,000 instructions a stage on `unicycle-obstacles`
//! (3 states, 2 controls; callgrind, SQP, a main-phase iteration: 1.02 M for the backward
//! sweep's 51 stages). The equations are the general stage's, some of the sums taken in
//! another order, so the two agree to rounding: the dense-KKT test of one step
//! (`tests/ipm.rs`) checks both against the same solve to 1e-10.

use super::riccati::{StageFactor, SweepError};
use super::rows::resize;
use crate::linalg::all_finite_slice;
use crate::linalg::fixed::{add_tn, cholesky, dot, mul, solve_neg, Cols};
use faer::Mat;

/// What the free stage reads: the stage's `H̃` blocks and `q̃` (with the inequality rows'
/// terms and the dynamics term), the dynamics `A`, `B`, the gap `d` and stage `t + 1`'s value
/// function `S`, `s`.
pub(super) struct FreeStage<'a> {
    pub hxx: &'a Mat<f64>,
    pub hux: &'a Mat<f64>,
    pub huu: &'a Mat<f64>,
    pub qx: &'a [f64],
    pub qu: &'a [f64],
    pub a: &'a Mat<f64>,
    pub b: &'a Mat<f64>,
    pub gap: &'a [f64],
    pub s_next: &'a Mat<f64>,
    pub v_next: &'a [f64],
}

/// The stage's factor into `f` by the fixed-size code, if `(nx, nu)` is one of its sizes
/// (`None`: the caller runs the general stage).
pub(super) fn free_stage(
    inp: &FreeStage<'_>,
    f: &mut StageFactor,
    t: usize,
) -> Option<Result<(), SweepError>> {
    let (nx, nu) = (inp.a.nrows(), inp.b.ncols());
    macro_rules! sizes {
        ($(($n:literal, $m:literal)),*) => {
            match (nx, nu) {
                $(($n, $m) => Some(stage::<$n, $m>(inp, f, t)),)*
                _ => None,
            }
        };
    }
    sizes!(
        (1, 1),
        (2, 1),
        (2, 2),
        (3, 1),
        (3, 2),
        (3, 3),
        (4, 1),
        (4, 2),
        (4, 3),
        (5, 1),
        (5, 2),
        (5, 3),
        (6, 1),
        (6, 2),
        (6, 3)
    )
}

#[inline(always)]
fn load<const R: usize, const C: usize>(m: &Mat<f64>) -> Cols<R, C> {
    debug_assert_eq!((m.nrows(), m.ncols()), (R, C));
    let mut out = [[0.0; R]; C];
    for (j, o) in out.iter_mut().enumerate() {
        o.copy_from_slice(m.col_as_slice(j));
    }
    out
}

#[inline(always)]
fn store<const R: usize, const C: usize>(a: &Cols<R, C>, m: &mut Mat<f64>) {
    resize(m, R, C);
    for (j, aj) in a.iter().enumerate() {
        m.col_as_slice_mut(j).copy_from_slice(aj);
    }
}

#[inline(always)]
fn stage<const N: usize, const M: usize>(
    inp: &FreeStage<'_>,
    f: &mut StageFactor,
    t: usize,
) -> Result<(), SweepError> {
    let (a, b) = (load::<N, N>(inp.a), load::<N, M>(inp.b));
    let s_next = load::<N, N>(inp.s_next);
    // the value function's gradient at the gap, s + S d
    let mut grad: [f64; N] = std::array::from_fn(|i| inp.v_next[i]);
    for (p, dp) in inp.gap.iter().enumerate() {
        for i in 0..N {
            grad[i] += s_next[p][i] * dp;
        }
    }
    let (sa, sb) = (mul(&s_next, &a), mul(&s_next, &b));
    let mut qxx = load::<N, N>(inp.hxx);
    add_tn(&mut qxx, &a, &sa, 1.0);
    let mut qux = load::<M, N>(inp.hux);
    add_tn(&mut qux, &b, &sa, 1.0);
    let mut quu = load::<M, M>(inp.huu);
    add_tn(&mut quu, &b, &sb, 1.0);
    let mut qx: [f64; N] = std::array::from_fn(|i| dot(&a[i], &grad));
    let mut qu: [f64; M] = std::array::from_fn(|i| dot(&b[i], &grad));
    for i in 0..N {
        qx[i] += inp.qx[i];
    }
    for i in 0..M {
        qu[i] += inp.qu[i];
    }
    if !all_finite_slice(quu.as_flattened()) {
        return Err(SweepError::NonFinite { stage: t });
    }
    let Some(l) = cholesky(&quu) else {
        return Err(SweepError::NotPositiveDefinite { stage: t });
    };
    let gain: Cols<M, N> = std::array::from_fn(|j| solve_neg(&l, &qux[j]));
    let k = solve_neg(&l, &qu);
    // S = Q_xx + K'(Q_uu K) + K'Q_ux + (K'Q_ux)', s = q_x + K'(Q_uu k + q_u) + Q_ux'k
    let mut s = qxx;
    let quu_k = mul(&quu, &gain);
    add_tn(&mut s, &gain, &quu_k, 1.0);
    let mut cross = [[0.0; N]; N];
    add_tn(&mut cross, &gain, &qux, 1.0);
    for j in 0..N {
        for i in 0..N {
            s[j][i] += cross[j][i];
        }
    }
    for j in 0..N {
        for i in 0..N {
            s[j][i] += cross[i][j];
        }
    }
    let mut h = qu;
    for p in 0..M {
        for i in 0..M {
            h[i] += quu[p][i] * k[p];
        }
    }
    let mut v = qx;
    for i in 0..N {
        v[i] += dot(&gain[i], &h) + dot(&qux[i], &k);
    }
    for j in 0..N {
        for i in 0..j {
            let m = 0.5 * (s[j][i] + s[i][j]);
            s[j][i] = m;
            s[i][j] = m;
        }
    }
    if !all_finite_slice(s.as_flattened()) || !all_finite_slice(&v) {
        return Err(SweepError::NonFinite { stage: t });
    }
    store(&gain, &mut f.gain);
    f.ff.clear();
    f.ff.extend_from_slice(&k);
    store(&quu, &mut f.quu);
    store(&qux, &mut f.qux);
    f.qu.clear();
    f.qu.extend_from_slice(&qu);
    store(&s, &mut f.s_mat);
    f.s_vec.clear();
    f.s_vec.extend_from_slice(&v);
    resize(&mut f.ur_inv, 0, 0);
    resize(&mut f.vr, M, 0);
    resize(&mut f.carry, 0, 0);
    resize(&mut f.c_mat, 0, N);
    f.c_vec.clear();
    Ok(())
}
