//! Phase 2, the square-root stage of the backward sweep (HPIPM's recursion, Frison & Diehl):
//! with the value Hessian factored, `S_{t+1} = L L'`,
//!
//! ```text
//! M = L' [f_u f_x]                                  (n x (m+n), a triangular product)
//! [Q_uu  .  ]   [c_uu  .  ]         [w·f_uu  .    ]
//! [Q_xu Q_xx] = [c_xu c_xx] + M'M + [w·f_xu w·f_xx]  (one symmetric rank-n update)
//! [Q_uu  .  ]   [L_uu   .  ] [L_uu   .  ]'
//! [Q_xu Q_xx] = [L_xu L_xx ] [L_xu L_xx ]           (one Cholesky of the stacked matrix)
//! ```
//!
//! (the update and the factorization fused, each panel updated just before it is factored:
//! [`syrk_cholesky`](crate::linalg::kernels::syrk_cholesky), BLASFEO's `syrk_potrf`)
//!
//! and the stage's results follow from the factor: `S_t = Q_xx - Q_xu Q_uu^{-1} Q_ux =
//! L_xx L_xx'` is the next stage's `L` (never formed as a matrix), with `y = L_uu^{-1} Q_u`
//! the step `k = -L_uu^{-T} y`, the gains `K = -L_uu^{-T} L_xu'` (kept as the factor columns
//! `[L_uu; L_xu]`, applied and formed by `gain.rs`), `v_t = Q_x - L_xu y`, and the
//! predicted-change terms `k' Q_u` and `k' Q_uu k = y'y`. At m = n/2 this takes about
//! 1.65x fewer flops than the classical stage (`(n+m)² n + n²(n+m) + (n+m)³/3` against
//! `4n³ + 6n²m + ...`).
//!
//! It needs `S_{t+1}` and the stacked matrix positive definite. Where `Q_uu` is not (DDP, SN
//! and SQP curvature, or an indefinite model) the classical stage of `backward.rs` runs
//! instead, with its regularizations; where `Q_uu` is but `S_t` is not, this stage's step and
//! gains stand and `S_t` is kept as the matrix (the Schur complement). The sweep counts the
//! stages done here ([`IterationRecord::square_root_stages`](crate::IterationRecord::square_root_stages)).

use super::StageOutcome;
use crate::engine::first_order;
use crate::linalg::kernels::{self, Isa, Kernels, WithKernels};
use crate::model::col_slice;
use faer::{MatMut, MatRef};

/// Smallest pivot of `S_t`'s factorization, relative to its diagonal entry, for the factor to
/// be kept (a value function closer to singular is kept as the matrix, where the classical
/// stage takes it: the square-root stage's accuracy rests on `S_{t+1}` being well inside the
/// positive definite cone).
pub(in crate::engine) const PIVOT_REL: f64 = 1e-10;

/// Scratch of the square-root stage (`p = m + n`).
pub(in crate::engine) struct Scratch {
    n: usize,
    m: usize,
    /// `[f_u f_x]'` (p x n)
    xt: Vec<f64>,
    /// `M' = [f_u f_x]' L` (p x n)
    mt: Vec<f64>,
    /// `[f_u f_x]` (n x p, unpadded)
    raw: Vec<f64>,
    /// the stacked `Q` and then its factor (p x p, lower)
    q: Vec<f64>,
    diag0: Vec<f64>,
    qx: Vec<f64>,
    qu: Vec<f64>,
    y: Vec<f64>,
    pub(in crate::engine) isa: Isa,
}

impl Scratch {
    pub(in crate::engine) fn new(nx: usize, nu: usize) -> Self {
        let p = nx + nu;
        Self {
            n: nx,
            m: nu,
            xt: vec![0.0; p * nx],
            mt: vec![0.0; p * nx],
            raw: vec![0.0; p * nx],
            q: vec![0.0; p * p],
            diag0: vec![0.0; p.max(nx)],
            qx: vec![0.0; nx],
            qu: vec![0.0; nu],
            y: vec![0.0; nu],
            isa: kernels::isa(),
        }
    }
}

/// The inputs of a square-root stage: `S_{t+1}` as its factor `L` (n x n, column-major,
/// zeros above the diagonal); μ is 0 (the sweep runs the stage only without a shift).
pub(in crate::engine) type StageIn<'a> = super::StageIn<'a, &'a [f64]>;

/// `S_t` as the square-root stage writes it: the factor `L` (n x n, column-major; zeros above
/// the diagonal when factored), or the matrix when it could not be factored.
pub(in crate::engine) struct Value<'a> {
    pub l: &'a mut [f64],
    pub s: MatMut<'a, f64>,
}

/// The outputs of a square-root stage: the gain as the factor columns `[L_uu; L_xu]`
/// ((n+m) x m, the slot of [`Gains::factor_slot`](super::gain::Gains::factor_slot)), `S_t` as
/// [`Value`].
pub(in crate::engine) type StageOut<'a> = super::StageOut<'a, &'a mut [f64], Value<'a>>;

/// One stage of the square-root sweep (module docs), run inside the kernels' instruction-set
/// instance: the loops around the kernels are compiled for it too.
pub(in crate::engine) fn stage(
    sc: &mut Scratch,
    inp: &StageIn<'_>,
    out: &mut StageOut<'_>,
) -> StageOutcome {
    struct Work<'s, 'a, 'b> {
        sc: &'s mut Scratch,
        inp: &'s StageIn<'a>,
        out: &'s mut StageOut<'b>,
    }
    impl WithKernels for Work<'_, '_, '_> {
        type Output = StageOutcome;
        #[inline(always)]
        fn run<K: Kernels>(self) -> StageOutcome {
            stage_in::<K>(self.sc, self.inp, self.out)
        }
    }
    let isa = sc.isa;
    kernels::dispatch(isa, Work { sc, inp, out })
}

/// `dst[i0 + i + r ld] = src[r + i lds]` for `r < rows`, `i < cols`: the transpose of a
/// column-major `rows x cols` matrix into `dst` from row `i0`, by the kernels' tiles.
#[inline(always)]
fn transpose_into<K: Kernels>(
    (rows, cols): (usize, usize),
    (src, lds): (&[f64], usize),
    dst: &mut [f64],
    i0: usize,
    ld: usize,
) {
    if rows == 0 || cols == 0 {
        return;
    }
    assert!(lds >= rows && (cols - 1) * lds + rows <= src.len());
    assert!(i0 + cols - 1 + (rows - 1) * ld < dst.len());
    // SAFETY: both spans asserted; distinct slices
    unsafe { K::transpose(rows, cols, src.as_ptr(), lds, dst.as_mut_ptr().add(i0), ld) };
}

#[inline(always)]
fn stage_in<K: Kernels>(
    sc: &mut Scratch,
    inp: &StageIn<'_>,
    out: &mut StageOut<'_>,
) -> StageOutcome {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    assert!(sc.xt.len() >= p * n && sc.mt.len() >= p * n && sc.q.len() >= p * p);
    assert!(inp.s_next.len() >= n * n && out.s.l.len() >= n * n && sc.diag0.len() >= p);
    propagate_factor::<K>(sc, inp);
    stack_cost::<K>(sc, inp);
    let fused = update_and_factor::<K>(sc);
    if matches!(fused, Err(j) if j < m) {
        return StageOutcome::NotPositiveDefinite;
    }
    let (d1, d2) = gains_and_value::<K>(sc, inp, out);
    let factored = fused.is_ok();
    if factored {
        // S_t's factor L_xx, the trailing block of the stacked factor
        store_lower(
            |j| &sc.q[(m + j) * p + m + j..(m + j + 1) * p],
            &mut out.s.l[..n * n],
            n,
        );
    } else {
        schur_complement_into::<K>(sc, inp, &mut out.s.s);
    }
    StageOutcome::Done {
        d1,
        d2,
        quu_not_pd: false,
        clamped: 0,
        factored,
    }
}

/// `M' = [f_u f_x]' L_{t+1}` (p×n) into `sc.mt`.
#[inline(always)]
fn propagate_factor<K: Kernels>(sc: &mut Scratch, inp: &StageIn<'_>) {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    let (fx, fu) = (inp.d.fx(), inp.d.fu());
    // [f_u f_x]' (p x n): first copied column by column (sequential reads, which the
    // hardware prefetches), then transposed in cache; straight from the stage's derivatives,
    // which are not in cache, the transposing copy waited on its eight column streams
    // (100x50 sweep 17.7-17.9 against 17.1-17.2 ms; 50x25 the same)
    for i in 0..m {
        sc.raw[i * n..(i + 1) * n].copy_from_slice(col_slice(fu, i));
    }
    for i in 0..n {
        sc.raw[(m + i) * n..(m + i + 1) * n].copy_from_slice(col_slice(fx, i));
    }
    transpose_into::<K>((n, p), (&sc.raw, n), &mut sc.xt, 0, p);
    // M' = [f_u f_x]' L
    // SAFETY: the spans are asserted above
    unsafe {
        K::trmm_right_lower(
            p,
            n,
            sc.xt.as_ptr(),
            p,
            inp.s_next.as_ptr(),
            n,
            sc.mt.as_mut_ptr(),
            p,
        )
    };
}

/// The stacked cost blocks `[c_uu c_ux'; c_ux c_xx]` (lower triangle) and the method's
/// curvature term into `sc.q` (p×p).
#[inline(always)]
fn stack_cost<K: Kernels>(sc: &mut Scratch, inp: &StageIn<'_>) {
    stack_u_columns::<K>(sc, inp);
    stack_x_columns(sc, inp);
}

/// The first `m` columns of [`stack_cost`]: `c_uu` (lower) over `c_ux'`, with the curvature
/// term's.
#[inline(always)]
fn stack_u_columns<K: Kernels>(sc: &mut Scratch, inp: &StageIn<'_>) {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    let (cuu, cux) = (inp.d.cuu(), inp.d.cux());
    for j in 0..m {
        sc.q[j * p + j..j * p + m].copy_from_slice(&col_slice(cuu, j)[j..]);
    }
    // Q_xu = c_ux' below Q_uu
    let qlen = sc.q.len();
    let qs = &mut sc.q[m..qlen];
    let ldc = cux.col_stride() as usize;
    assert!(cux.row_stride() == 1 && ldc >= m);
    // SAFETY: the view's storage spans (n - 1) ldc + m entries from its pointer
    let cux_s = unsafe { std::slice::from_raw_parts(cux.as_ptr(), (n - 1) * ldc + m) };
    transpose_into::<K>((m, n), (cux_s, ldc), qs, 0, p);
    if let Some(h) = inp.h {
        let (huu, hux) = (h.uu(), h.ux());
        for j in 0..m {
            let c = col_slice(huu, j);
            for i in j..m {
                sc.q[i + j * p] += c[i];
            }
        }
        for i in 0..n {
            let c = col_slice(hux, i);
            for j in 0..m {
                sc.q[m + i + j * p] += c[j];
            }
        }
    }
}

/// The last `n` columns of [`stack_cost`]: `c_xx` (lower), with the curvature term's.
#[inline(always)]
fn stack_x_columns(sc: &mut Scratch, inp: &StageIn<'_>) {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    let cxx = inp.d.cxx();
    for j in 0..n {
        let q = &mut sc.q[(m + j) * p..(m + j + 1) * p];
        q[m + j..].copy_from_slice(&col_slice(cxx, j)[j..]);
    }
    if let Some(h) = inp.h {
        let hxx = h.xx();
        for j in 0..n {
            let c = col_slice(hxx, j);
            for i in j..n {
                sc.q[m + i + (m + j) * p] += c[i];
            }
        }
    }
}

/// `Q += M'M` (lower) and its Cholesky factor, fused: `L_uu` and `L_xu` in the first `m`
/// columns, `S_t`'s factor `L_xx` (pivots above [`PIVOT_REL`] of `S_t`'s diagonal) in the
/// trailing block. `Err(j)` at the first failing pivot (`j < m`: `Q_uu` is not positive
/// definite; else `S_t` could not be factored, [`schur_complement_into`]).
#[inline(always)]
fn update_and_factor<K: Kernels>(sc: &mut Scratch) -> Result<(), usize> {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    // SAFETY: q holds p columns of p, mt n columns of p (asserted by the caller)
    unsafe {
        K::syrk_cholesky(
            (sc.q.as_mut_ptr(), p),
            p,
            m,
            (sc.mt.as_ptr(), p, n),
            &mut sc.diag0,
            (0.0, PIVOT_REL),
        )
    }
}

/// `S_t = Q_xx - L_xu L_xu'` as a matrix (both triangles) into `s`, where its factorization
/// failed: the trailing block restacked and updated again, each entry by the same operations
/// as in [`update_and_factor`] (`Q_xx = c_xx (+ w·f_xx) + M_x'M_x`, then `- L_xu L_xu'`).
#[inline(always)]
fn schur_complement_into<K: Kernels>(sc: &mut Scratch, inp: &StageIn<'_>, s: &mut MatMut<'_, f64>) {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    stack_x_columns(sc, inp);
    let q = sc.q.as_mut_ptr();
    // SAFETY: rows and columns m..p of q, rows m..p of mt's n columns, rows m..p of q's first
    // m columns (L_xu): inside the buffers (asserted by the caller); C (q's columns m..p) is
    // disjoint from the operands
    unsafe {
        K::gemm(
            n,
            n,
            n,
            1.0,
            sc.mt.as_ptr().add(m),
            p,
            sc.mt.as_ptr().add(m),
            p,
            1,
            q.add(m + m * p),
            p,
            true,
        );
        K::gemm(
            n,
            n,
            m,
            -1.0,
            q.add(m),
            p,
            q.add(m),
            p,
            1,
            q.add(m + m * p),
            p,
            true,
        );
    }
    symmetric_from_lower(&sc.q[m + m * p..], p, n, s);
}

/// From the factor: `Q_x, Q_u`, the feedforward `k`, the value gradient `v_t` and the gain's
/// factor columns into `out`; returns the predicted-change terms `(d1, d2)`.
#[inline(always)]
fn gains_and_value<K: Kernels>(
    sc: &mut Scratch,
    inp: &StageIn<'_>,
    out: &mut StageOut<'_>,
) -> (f64, f64) {
    let (n, m) = (sc.n, sc.m);
    let p = n + m;
    let (fx, fu) = (inp.d.fx(), inp.d.fu());
    let d = inp.d;
    first_order(&mut sc.qx, d.cx(), fx, inp.v_next);
    first_order(&mut sc.qu, d.cu(), fu, inp.v_next);
    let q = &sc.q;
    // y = L_uu^{-1} Q_u, k = -L_uu^{-T} y
    for i in 0..m {
        let mut s = sc.qu[i];
        for j in 0..i {
            s -= q[i + j * p] * sc.y[j];
        }
        sc.y[i] = s / q[i + i * p];
    }
    for i in (0..m).rev() {
        let c = &q[i * p..i * p + m];
        let mut s = -sc.y[i];
        for j in i + 1..m {
            s -= c[j] * out.k[j];
        }
        out.k[i] = s / c[i];
    }
    // v_t = Q_x - L_xu y
    out.v[..n].copy_from_slice(&sc.qx);
    for j in 0..m {
        let (c, yj) = (&q[j * p + m..(j + 1) * p], sc.y[j]);
        for (v, l) in out.v[..n].iter_mut().zip(c) {
            *v -= l * yj;
        }
    }
    // the gain as the factor columns [L_uu; L_xu] (`gain.rs` applies and forms it)
    out.gain[..p * m].copy_from_slice(&q[..p * m]);
    let d1 = out.k.iter().zip(&sc.qu).map(|(a, b)| a * b).sum::<f64>();
    let d2 = sc.y.iter().map(|a| a * a).sum::<f64>();
    (d1, d2)
}

/// The lower triangle given column by column from the diagonal down (`lower(j)`, `n - j`
/// entries) into the n x n `l`, zeros above the diagonal.
fn store_lower<'a>(lower: impl Fn(usize) -> &'a [f64], l: &mut [f64], n: usize) {
    for j in 0..n {
        l[j * n + j..(j + 1) * n].copy_from_slice(lower(j));
    }
    zero_upper(l, n);
}

/// `s` (n x n, both triangles) from the lower triangle of the column-major `src` (leading
/// dimension `ld`).
fn symmetric_from_lower(src: &[f64], ld: usize, n: usize, s: &mut MatMut<'_, f64>) {
    for j in 0..n {
        for i in j..n {
            let v = src[i + j * ld];
            s[(i, j)] = v;
            s[(j, i)] = v;
        }
    }
}

/// Zeros above the diagonal of the n x n `l`: the blocked factorization leaves rounding
/// scratch there (its rank-k updates straddle the diagonal), and the triangular product
/// reads the stored zeros.
fn zero_upper(l: &mut [f64], n: usize) {
    for j in 1..n {
        l[j * n..j * n + j].fill(0.0);
    }
}

/// `out += L L' x` (`L` n x n lower, zeros above the diagonal; `tmp` n scratch).
pub(in crate::engine) fn apply_factor(
    l: &[f64],
    n: usize,
    x: &[f64],
    tmp: &mut [f64],
    out: &mut [f64],
) {
    // tmp = L' x: column j of L dotted with x
    for j in 0..n {
        tmp[j] = crate::linalg::factor::dot(&l[j * n + j..(j + 1) * n], &x[j..n]);
    }
    for j in 0..n {
        let c = &l[j * n..(j + 1) * n];
        for i in j..n {
            out[i] += c[i] * tmp[j];
        }
    }
}

impl Scratch {
    /// `S = L L'` (both triangles) from the factor `l` (n x n).
    pub(in crate::engine) fn form(&mut self, l: &[f64], mut s: MatMut<'_, f64>) {
        // the lower triangle by the rank-n update into zeroed scratch, then mirrored
        let n = self.n;
        let tmp = &mut self.mt[..n * n];
        tmp.fill(0.0);
        kernels::syrk_lower(self.isa, (n, n), 1.0, (l, n), (tmp, n));
        symmetric_from_lower(tmp, n, n, &mut s);
    }

    /// `L` with `S = L L'` into `l` (n x n, zeros above the diagonal); false if a pivot is
    /// below [`PIVOT_REL`] of its diagonal entry (or not finite).
    pub(in crate::engine) fn factor(&mut self, s: MatRef<'_, f64>, l: &mut [f64]) -> bool {
        let n = self.n;
        let l = &mut l[..n * n];
        store_lower(|j| &col_slice(s, j)[j..], l, n);
        let ok = kernels::cholesky(self.isa, (l, n), n, (0, n), &mut self.diag0, PIVOT_REL);
        // the blocked factorization leaves rounding scratch above the diagonal
        zero_upper(l, n);
        ok.is_ok()
    }
}
