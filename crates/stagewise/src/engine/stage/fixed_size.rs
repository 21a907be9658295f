//! Fixed-size stage kernels: one stage of the backward sweep for small systems
//! (`nx <= 16`, `nu <= 8`), with the dimensions known at compile time.
//!
//! Written by hand because no crate does this job: faer's dynamic-size products cost about
//! 50 ns of dispatch a call, more than the arithmetic of a 4x4 block, and a general-size loop
//! over runtime dimensions runs in the scalar remainder of the vectorizer at these sizes. With
//! `N` and `M` constants the compiler unrolls and vectorizes every product of the stage.
//!
//! A stage of size `(nx, nu)` runs in the kernel of capacity `(N, M)`, the smallest
//! `N ∈ {2, 3, 4, 6, 8, 12, 16}` and `M ∈ {1, 2, 4, 8}` that hold it, in its exact-size variant
//! when `(nx, nu) = (N, M)`. The padding is exact: padded states have zero derivatives and
//! padded controls zero gradients, a unit diagonal in `Q̃_uu` and no coupling, so their gains
//! are zero and the real entries are computed by the same operations plus exact zeros. Padding
//! costs more than its share of arithmetic (see [`load`]), hence the capacities 3 and 6 beside
//! the powers of two (backward pass, 100 stages: 3x1 12.1 -> 4.3 us, 3x2 15.9 -> 8.4 us,
//! 6x2 41.3 -> 27.9 us, 6x1 35-36 -> 18.8 us, 5x2 40.8 -> 28.7 us; one more capacity
//! costs about 1.2 s of build time).
//!
//! The kernel computes what the general stage of [`super::Solver`] computes (the equations in
//! the [module documentation](super)): `Q`, the Levenberg-Marquardt blocks
//! `Q̃_uu = Q_uu + μ (f_u'f_u + I)`, `Q̃_ux = Q_ux + μ f_u'f_x`, the Cholesky factor of `Q̃_uu`,
//! the gains `k = -Q̃_uu^{-1} Q_u`, `K = -Q̃_uu^{-1} Q̃_ux` and the value function with the
//! unregularized blocks. It handles the common case only: when `Q̃_uu` is not positive definite
//! it reports so and writes nothing, and the general stage (with its eigenvalue-based
//! fallbacks) runs instead.
//!
//! With control limits, a step that leaves the box is replaced here by the box QP's
//! (`box_qp.rs`, the same solver and the same choices as the classical stage's when the
//! Cholesky factorization succeeds: `H = Q̃_uu`, `K_F = -H_FF^{-1} Q̃_ux,F`, the value function
//! in the long forms with `Q_uu`); the QP works on `nu`-sized views of the kernel's blocks.

use super::box_qp::BoxStep;
use super::{inside, StageOutcome, StepBox};
use crate::linalg::blocks::{ColsMut, ColsRef};
use crate::linalg::fixed::{
    add, add_tn, add_tn_lower, cholesky, dot, mul, solve_neg, symmetrize, Cols,
};
use crate::model::{CUU, CUX, CXX, FU, FX, UU, UX, XX};
use faer::{MatMut, MatRef};

/// The inputs of a fixed-size kernel: `S_{t+1}` as column storage (μ shifts `Q_uu`; the
/// regularization rule, the eigenvalue record and the position are the classical stage's).
pub(crate) type StageIn<'a> = super::StageIn<'a, ColsRef<'a>>;

/// The outputs of a fixed-size kernel: the gain and `S_t` as column storage.
pub(crate) type StageOut<'a> = super::StageOut<'a, ColsMut<'a>, ColsMut<'a>>;

/// A stage kernel of some capacity; with control limits, the stage's box.
pub(crate) type Kernel = fn(&StageIn<'_>, &mut StageOut<'_>, Option<StepBox<'_>>) -> StageOutcome;

/// The stage compiled for an instruction set (the compiler vectorizes the fixed-size loops
/// with its registers; no multiply-add is fused, so results equal the baseline's bit for bit),
/// as a plain function for the kernel table.
macro_rules! instance {
    ($name:ident, $feat:literal) => {
        #[cfg(target_arch = "x86_64")]
        fn $name<const N: usize, const M: usize, const E: bool, const B: bool>(
            inp: &StageIn<'_>,
            out: &mut StageOut<'_>,
            limits: Option<StepBox<'_>>,
        ) -> StageOutcome {
            #[target_feature(enable = $feat)]
            unsafe fn inner<const N: usize, const M: usize, const E: bool, const B: bool>(
                inp: &StageIn<'_>,
                out: &mut StageOut<'_>,
                limits: Option<StepBox<'_>>,
            ) -> StageOutcome {
                stage::<N, M, E, B>(inp, out, limits)
            }
            // SAFETY: `kernel` hands this out only when the CPU has the features
            unsafe { inner::<N, M, E, B>(inp, out, limits) }
        }
    };
}
instance!(stage_avx512, "avx512f,avx512vl,avx2,fma");
instance!(stage_avx2, "avx2,fma");

/// Which instance of the fixed-size kernels the CPU runs.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Level {
    Avx512,
    Avx2,
    Baseline,
}

fn level() -> Level {
    #[cfg(target_arch = "x86_64")]
    {
        use crate::linalg::kernels::Isa;
        if Isa::Avx512.runs() && std::arch::is_x86_feature_detected!("avx512vl") {
            return Level::Avx512;
        }
        if Isa::Avx2.runs() {
            return Level::Avx2;
        }
    }
    Level::Baseline
}

/// The kernel for a stage of `nx` states and `nu` controls, if one covers it, compiled for
/// the best instruction set the CPU has (chosen at run time, so that a crate built for the
/// x86-64 baseline gets the vectorized kernels; 12x4 backward pass, 100 stages, out of tree:
/// baseline 113 us, AVX2 95-98 us, AVX-512VL 78-82 us, the same as with `target-cpu=native`),
/// with the box QP for problems with control limits (`bounded`; without, an instance without
/// that code: its presence alone slows the kernel, 4x1 sweep 8.9 -> 9.5 us).
pub(crate) fn kernel(nx: usize, nu: usize, bounded: bool) -> Option<Kernel> {
    let n = [2, 3, 4, 6, 8, 12, 16].into_iter().find(|&c| nx <= c)?;
    let m = [1, 2, 4, 8].into_iter().find(|&c| nu <= c)?;
    let exact = (n, m) == (nx, nu);
    let lv = level();
    macro_rules! pick {
        ($f:ident, $a:literal, $b:literal, $e:literal) => {
            Some(if bounded {
                $f::<$a, $b, $e, true> as Kernel
            } else {
                $f::<$a, $b, $e, false> as Kernel
            })
        };
    }
    macro_rules! table {
        ($(($a:literal, $b:literal)),*) => {
            match (n, m, exact, lv) {
                $(#[cfg(target_arch = "x86_64")] ($a, $b, false, Level::Avx512) => pick!(stage_avx512, $a, $b, false),)*
                $(#[cfg(target_arch = "x86_64")] ($a, $b, true, Level::Avx512) => pick!(stage_avx512, $a, $b, true),)*
                $(#[cfg(target_arch = "x86_64")] ($a, $b, false, Level::Avx2) => pick!(stage_avx2, $a, $b, false),)*
                $(#[cfg(target_arch = "x86_64")] ($a, $b, true, Level::Avx2) => pick!(stage_avx2, $a, $b, true),)*
                $(($a, $b, false, _) => pick!(stage, $a, $b, false),)*
                $(($a, $b, true, _) => pick!(stage, $a, $b, true),)*
                _ => None,
            }
        };
    }
    table!(
        (2, 1),
        (2, 2),
        (2, 4),
        (2, 8),
        (3, 1),
        (3, 2),
        (3, 4),
        (3, 8),
        (4, 1),
        (4, 2),
        (4, 4),
        (4, 8),
        (6, 1),
        (6, 2),
        (6, 4),
        (6, 8),
        (8, 1),
        (8, 2),
        (8, 4),
        (8, 8),
        (12, 1),
        (12, 2),
        (12, 4),
        (12, 8),
        (16, 1),
        (16, 2),
        (16, 4),
        (16, 8)
    )
}

// `E` (exact): the block has the capacity's size, and each column is moved as one fixed-size
// array. The compiler then keeps the blocks in registers. Otherwise unpadded columns are copied
// with the length known at compile time (inlined as a few vector moves) and padded ones with a
// runtime length (a call to memmove per column); that call makes every block live in memory,
// and the copies of it that follow stall on store forwarding (4x1 sweep: 11.8 us against
// 5.8 us for the exact kernel). The exact columns are filled in place: built by
// `array::from_fn` they were an out-of-line call and one more copy (12x4: 88 against 81 us).
#[inline(always)]
fn load<const R: usize, const C: usize, const E: bool>(a: ColsRef<'_>) -> Cols<R, C> {
    let mut out = [[0.0; R]; C];
    if E {
        debug_assert!(a.rows == R && a.cols == C);
        for (j, o) in out.iter_mut().enumerate() {
            o.copy_from_slice(a.col(j));
        }
        return out;
    }
    let r = a.rows;
    for (j, o) in out.iter_mut().enumerate().take(a.cols) {
        let col = a.col(j);
        if r == R {
            o.copy_from_slice(&col[..R]);
        } else {
            o[..r].copy_from_slice(col);
        }
    }
    out
}

#[inline(always)]
fn store<const R: usize, const C: usize, const E: bool>(a: &Cols<R, C>, mut out: ColsMut<'_>) {
    if E {
        debug_assert!(out.rows == R && out.cols == C);
        for (j, aj) in a.iter().enumerate() {
            out.col_mut(j).copy_from_slice(aj);
        }
        return;
    }
    let r = out.rows;
    for (j, aj) in a.iter().enumerate().take(out.cols) {
        let col = out.col_mut(j);
        if r == R {
            col[..R].copy_from_slice(aj);
        } else {
            col.copy_from_slice(&aj[..r]);
        }
    }
}

#[inline(always)]
fn load_vec<const R: usize, const E: bool>(a: &[f64]) -> [f64; R] {
    if E {
        return a.try_into().expect("an exact vector has R entries");
    }
    let mut out = [0.0; R];
    if a.len() == R {
        out.copy_from_slice(&a[..R]);
    } else {
        out[..a.len()].copy_from_slice(a);
    }
    out
}

/// The stage in capacity `(N, M)`; `E`: the stage is of exactly that size (no padding); `B`:
/// with the box QP when `limits` are given and the step leaves them (without `B` the limits
/// are not looked at).
#[inline(always)]
fn stage<const N: usize, const M: usize, const E: bool, const B: bool>(
    inp: &StageIn<'_>,
    out: &mut StageOut<'_>,
    limits: Option<StepBox<'_>>,
) -> StageOutcome {
    let d = inp.d;
    let nu = d.nu();
    let fx: Cols<N, N> = load::<_, _, E>(d.cols(FX));
    let fu: Cols<N, M> = load::<_, _, E>(d.cols(FU));
    let s_next: Cols<N, N> = load::<_, _, E>(inp.s_next);
    let v_next: [f64; N] = load_vec::<_, E>(inp.v_next);
    // Q_x = c_x + f_x' v, Q_u = c_u + f_u' v
    let mut qx: [f64; N] = load_vec::<_, E>(d.cx());
    for i in 0..N {
        qx[i] += dot(&fx[i], &v_next);
    }
    let mut qu: [f64; M] = load_vec::<_, E>(d.cu());
    for i in 0..M {
        qu[i] += dot(&fu[i], &v_next);
    }
    // Q_xx, Q_ux, Q_uu from S f_x and S f_u
    let sfx = mul(&s_next, &fx);
    let sfu = mul(&s_next, &fu);
    let mut qxx: Cols<N, N> = load::<_, _, E>(d.cols(CXX));
    add_tn_lower(&mut qxx, &fx, &sfx, 1.0);
    let mut qux: Cols<M, N> = load::<_, _, E>(d.cols(CUX));
    add_tn(&mut qux, &fu, &sfx, 1.0);
    let mut quu: Cols<M, M> = load::<_, _, E>(d.cols(CUU));
    add_tn(&mut quu, &fu, &sfu, 1.0);
    if let Some(h) = inp.h {
        add(&mut qxx, &load::<_, _, E>(h.cols(XX)));
        add(&mut qux, &load::<_, _, E>(h.cols(UX)));
        add(&mut quu, &load::<_, _, E>(h.cols(UU)));
    }
    // Q_xx is not symmetrized: only its lower triangle enters S_t (`value_function`)
    symmetrize(&mut quu);
    if !crate::model::all_finite_slice(quu.as_flattened()) {
        return StageOutcome::NonFinite;
    }
    // padded controls get a unit diagonal (their gains are zero, so the value update does
    // not see it); then the regularized blocks
    for i in nu..M {
        quu[i][i] = 1.0;
    }
    // Q̃ = Q without a shift: no copies then (arrays of this size are moved by memmove)
    let mut shifted: Option<(Cols<M, M>, Cols<M, N>)> = None;
    let mut quu_not_pd = false;
    if inp.mu > 0.0 {
        let (mut quu_r, mut qux_r) = (quu, qux);
        add_tn(&mut quu_r, &fu, &fu, inp.mu);
        add_tn(&mut qux_r, &fu, &fx, inp.mu);
        for i in 0..M {
            quu_r[i][i] += inp.mu;
        }
        quu_not_pd = cholesky(&quu).is_none();
        shifted = Some((quu_r, qux_r));
    }
    let (quu_r, qux_r) = match &shifted {
        Some((a, b)) => (a, b),
        None => (&quu, &qux),
    };
    let Some(l) = cholesky(quu_r) else {
        return StageOutcome::NotPositiveDefinite;
    };
    // gains
    let k = solve_neg(&l, &qu);
    let mut gain = [[0.0; M]; N];
    for j in 0..N {
        gain[j] = solve_neg(&l, &qux_r[j]);
    }
    let mut d2 = 0.0;
    for j in 0..M {
        let mut y = 0.0;
        for i in j..M {
            y += l[j][i] * k[i];
        }
        d2 += y * y;
    }
    // a step outside the control limits: the box QP's, out of line on copies of the blocks
    // (their addresses passed to a call here kept them in memory on every path: the 4x1
    // sweep 8.9 -> 10.0 us, 9.5 us so)
    if let Some(b) = limits.filter(|b| B && !inside(&k[..nu], b.lo, b.hi)) {
        let blocks = Blocks {
            qx,
            qxx,
            qu,
            quu,
            qux,
            quu_r: *quu_r,
            qux_r: *qux_r,
            k,
            gain,
        };
        return box_stage::<N, M, E>(b, blocks, out, quu_not_pd);
    }
    let d1 = dot(&k, &qu);
    let (v, s) = (&mut qx, &mut qxx);
    value_function(v, s, (&qu, &quu, &qux), (&k, &gain), inp.mu > 0.0);
    write_out::<N, M, E>(out, (&k, &gain), (v, s));
    StageOutcome::Done {
        d1,
        d2,
        quu_not_pd,
        clamped: 0,
        factored: false,
    }
}

/// The step, the gain, `v_t` and `S_t` into the stage's outputs.
#[inline(always)]
fn write_out<const N: usize, const M: usize, const E: bool>(
    out: &mut StageOut<'_>,
    (k, gain): (&[f64; M], &Cols<M, N>),
    (v, s): (&[f64; N], &Cols<N, N>),
) {
    let nu = out.k.len();
    out.k.copy_from_slice(&k[..nu]);
    store::<_, _, E>(gain, out.gain.rb());
    out.v.copy_from_slice(&v[..out.v.len()]);
    store::<_, _, E>(s, out.s.rb());
}

/// A kernel's blocks when its step leaves the control limits: `Q` (`Q_x`, `Q_xx` to be
/// completed into `v_t`, `S_t`), the regularized `Q̃_uu`, `Q̃_ux`, and the unconstrained step
/// and gain.
struct Blocks<const N: usize, const M: usize> {
    qx: [f64; N],
    qxx: Cols<N, N>,
    qu: [f64; M],
    quu: Cols<M, M>,
    qux: Cols<M, N>,
    quu_r: Cols<M, M>,
    qux_r: Cols<M, N>,
    k: [f64; M],
    gain: Cols<M, N>,
}

/// The rest of a kernel's stage when its step leaves the control limits: the box QP's step
/// and gain (`box_step`), `d1 = k'Q_u`, `d2 = k'Q̃_uu k`, and the value function in the long
/// forms. Cold and out of line, so that the kernel's path without limits is unchanged.
#[cold]
#[inline(never)]
fn box_stage<const N: usize, const M: usize, const E: bool>(
    b: StepBox<'_>,
    mut q: Blocks<N, M>,
    out: &mut StageOut<'_>,
    quu_not_pd: bool,
) -> StageOutcome {
    let (nu, nx) = (out.k.len(), out.v.len());
    let blocks = (q.quu_r.as_flattened(), &q.qu[..], q.qux_r.as_flattened());
    let gain = q.gain.as_flattened_mut();
    let Some(step) = box_step(b, blocks, (nu, nx, M), &mut q.k, gain) else {
        return StageOutcome::NotPositiveDefinite;
    };
    let d1 = dot(&q.k, &q.qu);
    let (v, s) = (&mut q.qx, &mut q.qxx);
    value_function(v, s, (&q.qu, &q.quu, &q.qux), (&q.k, &q.gain), true);
    write_out::<N, M, E>(out, (&q.k, &q.gain), (v, s));
    StageOutcome::Done {
        d1,
        d2: step.d2,
        quu_not_pd,
        clamped: step.clamped,
        factored: false,
    }
}

/// `v_t`, `S_t` from `v = Q_x`, `s = Q_xx` (completed in place) and `Q_u`, `Q_uu`, `Q_ux`: in
/// the long forms with the unregularized `Q_uu` when `long` (a Levenberg-Marquardt shift, or
/// the box QP's step), else in the short ones.
#[inline(always)]
fn value_function<const N: usize, const M: usize>(
    v: &mut [f64; N],
    s: &mut Cols<N, N>,
    (qu, quu, qux): (&[f64; M], &Cols<M, M>, &Cols<M, N>),
    (k, gain): (&[f64; M], &Cols<M, N>),
    long: bool,
) {
    if long {
        // the value function of the step with the unregularized blocks (the long forms: the
        // short ones below assume the unconstrained k, K, and Q̃ = Q)
        // v = Q_x + K'(Q_uu k + Q_u) + Q_ux' k
        let mut h = *qu;
        for p in 0..M {
            for i in 0..M {
                h[i] += quu[p][i] * k[p];
            }
        }
        for i in 0..N {
            v[i] += dot(&gain[i], &h) + dot(&qux[i], k);
        }
        // S = Q_xx + K' Q_uu K + K' Q_ux + Q_ux' K
        let quu_gain = mul(quu, gain);
        add_tn_lower(s, gain, &quu_gain, 1.0);
        add_tn_lower(s, gain, qux, 1.0);
    } else {
        // Q̃ = Q: K'(Q_uu k + Q_u) = 0 and K' Q_uu K + K' Q_ux = 0, so
        // v = Q_x + Q_ux' k and S = Q_xx + Q_ux' K
        for i in 0..N {
            v[i] += dot(&qux[i], k);
        }
    }
    add_tn_lower(s, qux, gain, 1.0);
    symmetrize(s);
}

/// The box QP's step for a kernel's stage (`nu` controls, `nx` states, blocks stored by
/// columns of `stride` entries: `Q̃_uu`, `Q_u`, `Q̃_ux`, and the step and the gain to replace):
/// `H = Q̃_uu`, the classical stage's matrix when the factorization succeeded; `None` when
/// `H_FF` is not positive definite (the classical stage decides then). Out of line, with
/// runtime sizes: one copy for all the kernels (the QP's loops are short and its branches
/// dominate).
#[inline(never)]
fn box_step(
    b: StepBox<'_>,
    (quu_r, qu, qux_r): (&[f64], &[f64], &[f64]),
    (nu, nx, stride): (usize, usize, usize),
    k: &mut [f64],
    gain: &mut [f64],
) -> Option<BoxStep> {
    let h = MatRef::from_column_major_slice_with_stride(quu_r, nu, nu, stride);
    let qux_r = MatRef::from_column_major_slice_with_stride(qux_r, nu, nx, stride);
    let gain = MatMut::from_column_major_slice_with_stride_mut(gain, nu, nx, stride);
    b.qp.step((h, &qu[..nu]), (b.lo, b.hi), &mut k[..nu], (qux_r, gain))
}
