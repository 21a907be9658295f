//! The kernels' bodies, generic over the register block (`MR` rows by `NR` columns of `C` held
//! in registers) and over fused multiply-add. Every function here is `#[inline(always)]`: it
//! is compiled into each instruction-set instance of `super::isa`, whose
//! `#[target_feature]` lets the compiler vectorize the fixed-size inner loops with that
//! instance's registers (AVX-512: 8 doubles, AVX2: 4, baseline SSE2: 2).
//!
//! Every entry of `C` is accumulated over `p` in increasing order with one rounding per
//! multiply-add (FMA instances) whatever the block it falls in, so the AVX-512 and the AVX2
//! instances give bit-identical results; the baseline instance (no FMA) rounds twice.
//!
//! Storage is column-major with explicit leading dimensions, entry `(i, j)` of a matrix at
//! `i + j * ld`. The pointer arithmetic is checked once by the callers in `super` (every
//! index a kernel touches lies inside the slices they pass).

/// `acc + a b`, fused when `FMA`.
#[inline(always)]
fn madd<const FMA: bool>(a: f64, b: f64, acc: f64) -> f64 {
    if FMA {
        a.mul_add(b, acc)
    } else {
        a * b + acc
    }
}

/// One register block: `C[0..MR, 0..NR] += alpha sum_{p<k} A[0..MR, p] B(p, 0..NR)`, with
/// `A(i, p) = a[i + p lda]`, `B(p, j) = b[p rsb + j csb]`, `C(i, j) = c[i + j ldc]`.
///
/// # Safety
/// Every index named above lies inside the allocations behind the pointers, and `C` does not
/// overlap `A` or `B`.
#[inline(always)]
unsafe fn block<const MR: usize, const NR: usize, const FMA: bool>(
    k: usize,
    alpha: f64,
    a: *const f64,
    lda: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    c: *mut f64,
    ldc: usize,
) {
    let mut acc = [[0.0f64; MR]; NR];
    for p in 0..k {
        // SAFETY: p < k and i < MR: inside A by the caller's contract; likewise B
        let ap = unsafe { a.add(p * lda) };
        let mut av = [0.0f64; MR];
        for i in 0..MR {
            av[i] = unsafe { *ap.add(i) };
        }
        for j in 0..NR {
            let bj = unsafe { *b.add(p * rsb + j * csb) };
            for i in 0..MR {
                acc[j][i] = madd::<FMA>(av[i], bj, acc[j][i]);
            }
        }
    }
    for j in 0..NR {
        // SAFETY: i < MR, j < NR: inside C by the caller's contract
        let cj = unsafe { c.add(j * ldc) };
        for i in 0..MR {
            unsafe { *cj.add(i) = madd::<FMA>(alpha, acc[j][i], *cj.add(i)) };
        }
    }
}

/// Rows `i0..m` of one block column of `NR` columns, in register blocks of `MR` rows and
/// then 8, 4, 2 and 1 for the remainder.
///
/// # Safety
/// As [`block`], for rows `i0..m` and the block column's `NR` columns.
#[inline(always)]
unsafe fn rows<const MR: usize, const NR: usize, const FMA: bool>(
    i0: usize,
    m: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    lda: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    c: *mut f64,
    ldc: usize,
) {
    let mut i = i0;
    // SAFETY (every call below): rows i..i+R with i + R <= m, inside A and C
    macro_rules! run {
        ($r:literal) => {
            if MR > $r {
                while i + $r <= m {
                    unsafe {
                        block::<$r, NR, FMA>(k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc)
                    };
                    i += $r;
                }
            }
        };
    }
    while i + MR <= m {
        unsafe { block::<MR, NR, FMA>(k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc) };
        i += MR;
    }
    run!(16);
    run!(8);
    run!(4);
    run!(2);
    if MR > 1 {
        while i < m {
            unsafe { block::<1, NR, FMA>(k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc) };
            i += 1;
        }
    }
}

/// [`rows`], or for the AVX-512 instance (the only one with 24-row blocks) and the AVX2 one
/// (8-row blocks) the intrinsic blocks of `avx512.rs` and `avx2.rs`.
///
/// # Safety
/// As [`rows`].
#[inline(always)]
unsafe fn block_column<const MR: usize, const NR: usize, const FMA: bool>(
    i0: usize,
    m: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    lda: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    c: *mut f64,
    ldc: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if MR == super::avx512::MR {
        // SAFETY: the caller's
        unsafe { super::avx512::rows::<NR>(i0, m, k, alpha, a, lda, b, rsb, csb, c, ldc) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if MR == super::avx2::MR && FMA {
        // SAFETY: the caller's (the AVX2 instance, the only one with 8-row blocks)
        unsafe { super::avx2::rows::<NR>(i0, m, k, alpha, a, lda, b, rsb, csb, c, ldc) };
        return;
    }
    // SAFETY: the caller's
    unsafe { rows::<MR, NR, FMA>(i0, m, k, alpha, a, lda, b, rsb, csb, c, ldc) };
}

/// `C[0..m, 0..n] += alpha A B` (`A` m×k, `B(p, j) = b[p rsb + j csb]`). With `lower`, only
/// the block columns' rows from their first column down (`i >= j0`): the lower triangle and
/// the few entries above it in each diagonal block. With `tri_b`, `B` is lower triangular
/// (`B(p, j) = 0` for `p < j`, stored as zeros) and each block column starts its sum at its
/// first column: `C = A L`.
///
/// # Safety
/// Every `(i, p)` with `i < m`, `p < k` inside `a`, every `(p, j)` inside `b`, every `(i, j)`
/// inside `c`; `c` does not overlap the parts of `a` and `b` read.
#[inline(always)]
pub(super) unsafe fn gemm<const MR: usize, const NR: usize, const FMA: bool>(
    m: usize,
    n: usize,
    k: usize,
    alpha: f64,
    a: *const f64,
    lda: usize,
    b: *const f64,
    rsb: usize,
    csb: usize,
    c: *mut f64,
    ldc: usize,
    lower: bool,
    tri_b: bool,
) {
    let mut j = 0;
    // SAFETY (every call below): the block column j..j+R, R <= n - j, and for `tri_b` the
    // sums over p from j (the zeros of B above its diagonal skipped), inside the operands
    macro_rules! column_block {
        ($r:tt) => {{
            let i0 = if lower { j } else { 0 };
            let p0 = if tri_b { j.min(k) } else { 0 };
            unsafe {
                block_column::<MR, $r, FMA>(
                    i0,
                    m,
                    k - p0,
                    alpha,
                    a.add(p0 * lda),
                    lda,
                    b.add(p0 * rsb + j * csb),
                    rsb,
                    csb,
                    c.add(j * ldc),
                    ldc,
                )
            };
            j += $r;
        }};
    }
    // with 6-column blocks, 8 columns left go as 4 + 4, not 6 + 2: a 2-column block's 4 (AVX2)
    // accumulators are too few to cover the multiply-add latency (each Cholesky panel of 8
    // columns is such a remainder)
    while j + NR <= n && !(NR == 6 && n - j == 8) {
        column_block!(NR);
    }
    if NR > 4 {
        while j + 4 <= n {
            column_block!(4);
        }
    }
    while j + 2 <= n {
        column_block!(2);
    }
    while j < n {
        column_block!(1);
    }
}

/// `C = A L` (`A` m×n column-major, `L` n×n lower triangular with zeros above the diagonal):
/// `C` is overwritten.
///
/// # Safety
/// As [`gemm`] for these shapes.
#[inline(always)]
pub(super) unsafe fn trmm_right_lower<const MR: usize, const NR: usize, const FMA: bool>(
    m: usize,
    n: usize,
    a: *const f64,
    lda: usize,
    l: *const f64,
    ldl: usize,
    c: *mut f64,
    ldc: usize,
) {
    for j in 0..n {
        for i in 0..m {
            // SAFETY: inside C by the caller's contract
            unsafe { *c.add(i + j * ldc) = 0.0 };
        }
    }
    unsafe { gemm::<MR, NR, FMA>(m, n, n, 1.0, a, lda, l, 1, ldl, c, ldc, false, true) };
}

/// Blocked Cholesky `A = L L'` of columns `j0..j1` of the lower triangle of the n×n `A` (the
/// columns before `j0` already factored and their updates applied), then the trailing columns
/// `j1..n` updated by the factored ones. Left-looking inside `j0..j1`: each panel of
/// [`PANEL`](super::PANEL) columns first takes the updates of the panels before it (one
/// product), then its diagonal block is factored column by column and the rows below it
/// solved against that block. `Err(j)` at the first pivot
/// `d` that is not finite or not above `rel` times the column's diagonal entry before the
/// factorization (`diag0[j]`, recorded here).
///
/// # Safety
/// `a` holds `n` columns of leading dimension `lda >= n`; `diag0` has `n` entries.
#[inline(always)]
pub(super) unsafe fn cholesky<const MR: usize, const NR: usize, const FMA: bool>(
    a: *mut f64,
    lda: usize,
    n: usize,
    j0: usize,
    j1: usize,
    diag0: &mut [f64],
    rel: f64,
) -> Result<(), usize> {
    // SAFETY: the caller's
    unsafe { factor_panels::<MR, NR, FMA>(a, lda, n, (j0, j1), j0, diag0, rel) }?;
    if j1 < n && j1 > j0 {
        // the trailing columns take the updates of every column factored here (right-looking
        // across calls: after j1 = m the trailing block is the Schur complement)
        // SAFETY: rows j1..n of columns j0..n: inside A; C (columns j1..n) and the operands
        // (columns j0..j1) are disjoint
        unsafe { sub_lower_product::<MR, NR, FMA>(a, lda, n, j1, (j1, n), (j0, j1)) };
    }
    Ok(())
}

/// The panels of columns `c0..c1` (from `c0`, [`PANEL`](super::PANEL) wide), left-looking
/// from column `g0 <= c0`: each panel's diagonal entries recorded in `diag0` (the pivots'
/// reference), then the updates of the columns `g0..k0` factored before it as one product
/// with `k = k0 - g0` (each entry of the panel loaded and stored once; right-looking rank-8
/// updates of the whole trailing triangle loaded and stored it once per panel), then
/// [`factor_panel`]. The columns `g0..c0` are factored and every update from before `g0` is
/// applied to `c0..c1`.
///
/// # Safety
/// Rows `g0..n` of columns `g0..c1` inside `a` (leading dimension `lda`); `diag0` has `c1`
/// entries.
#[inline(always)]
unsafe fn factor_panels<const MR: usize, const NR: usize, const FMA: bool>(
    a: *mut f64,
    lda: usize,
    n: usize,
    (c0, c1): (usize, usize),
    g0: usize,
    diag0: &mut [f64],
    rel: f64,
) -> Result<(), usize> {
    let mut k0 = c0;
    while k0 < c1 {
        let k1 = (k0 + super::PANEL).min(c1);
        // SAFETY: rows k0..n of columns g0..k1: inside A; C (columns k0..k1) and the operands
        // (columns g0..k0) are disjoint
        unsafe {
            for j in k0..k1 {
                diag0[j] = *a.add(j + j * lda);
            }
            if k0 > g0 {
                sub_lower_product::<MR, NR, FMA>(a, lda, n, k0, (k0, k1), (g0, k0));
            }
            factor_panel::<MR, FMA>(a, lda, n, (k0, k1), diag0, rel)?;
        }
        k0 = k1;
    }
    Ok(())
}

/// `A[r0..n, c0..c1] -= L[r0..n, j0..j1] L[c0..c1, j0..j1]'` (the lower part of each block
/// column, `c0 = r0`): the update of columns `c0..c1` by the factored columns `j0..j1`.
///
/// # Safety
/// Rows `r0..n` of columns `j0..c1` inside `a` (leading dimension `lda`), `j0 <= j1 <= r0 =
/// c0 <= c1 <= n`.
#[inline(always)]
unsafe fn sub_lower_product<const MR: usize, const NR: usize, const FMA: bool>(
    a: *mut f64,
    lda: usize,
    n: usize,
    r0: usize,
    (c0, c1): (usize, usize),
    (j0, j1): (usize, usize),
) {
    // SAFETY: the caller's; C (columns c0..c1) and the operands (columns j0..j1) are disjoint
    unsafe {
        let l = a.add(r0 + j0 * lda);
        let c = a.add(r0 + c0 * lda);
        gemm::<MR, NR, FMA>(
            n - r0,
            c1 - c0,
            j1 - j0,
            -1.0,
            l,
            lda,
            l,
            lda,
            1,
            c,
            lda,
            true,
            false,
        )
    };
}

/// One panel of the left-looking Cholesky, its updates applied: the diagonal block of columns
/// `k0..k1` (at most [`PANEL`](super::PANEL)) factored column by column (right-looking inside
/// the block only), then the rows below it solved against that block ([`trsm_panel`]).
/// `Err(j)` at the first pivot `d` that is not finite or not above `rel diag0[j]`.
///
/// # Safety
/// Rows `k0..n` of columns `k0..k1` inside `a` (leading dimension `lda`); `diag0` has `k1`
/// entries.
#[inline(always)]
unsafe fn factor_panel<const MR: usize, const FMA: bool>(
    a: *mut f64,
    lda: usize,
    n: usize,
    (k0, k1): (usize, usize),
    diag0: &[f64],
    rel: f64,
) -> Result<(), usize> {
    for j in k0..k1 {
        // SAFETY: j < n, rows j..k1 of columns j..k1 < n: inside A
        let cj = unsafe { a.add(j * lda) };
        let d = unsafe { *cj.add(j) };
        if !(d > rel * diag0[j]) || !d.is_finite() {
            return Err(j);
        }
        let djj = d.sqrt();
        let inv = 1.0 / djj;
        unsafe { *cj.add(j) = djj };
        for i in j + 1..k1 {
            unsafe { *cj.add(i) *= inv };
        }
        for kk in j + 1..k1 {
            let ck = unsafe { a.add(kk * lda) };
            let lkj = unsafe { *cj.add(kk) };
            for i in kk..k1 {
                unsafe { *ck.add(i) = madd::<FMA>(-lkj, *cj.add(i), *ck.add(i)) };
            }
        }
    }
    // the panel below it: L21 = A21 L11^{-T}, column j = (a_j - sum_{c<j} L_jc l_c) / L_jj
    if k1 < n {
        // SAFETY: rows k1..n of columns k0..k1 and the diagonal block: inside A
        unsafe { trsm_panel::<MR, FMA>(a, lda, n, k0, k1) };
    }
    Ok(())
}

/// `Q += A A'` on the lower triangle of the `p x p` `Q` (`A` `p x k`), then `Q = L L'` in two
/// groups of columns, `0..m` and `m..p`, the second factored as the Schur complement `S = Q_22
/// - L_21 L_21'` (pivots against `rel.0` and `rel.1` times the diagonal of `Q_11` and of `S`,
/// recorded in `diag0`). It is the square-root stage's `gemm(lower)` of the whole update,
/// `cholesky(0..m)` and the Cholesky of `S` in a matrix of its own, fused as BLASFEO's
/// `syrk_potrf`: each chunk of three panels takes its share of the rank-k update just before
/// its panels are factored, while it is in cache, and `S` is neither written whole nor
/// copied. Each entry takes the same operations in the same order as in the three calls
/// (each product's sum is started from zero and added with one multiply-add, whatever the
/// block), so the results are the same bits. `Err(j)` at the first failing pivot (`j < m`:
/// `Q_11`; else `S`); the columns before `j` are factored, the rest is partly updated.
///
/// # Safety
/// `q` holds `p` columns of leading dimension `ldq >= p`, `a` holds `k` columns of `lda >=
/// p`, no overlap; `m <= p`; `diag0` has `p` entries.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn syrk_cholesky<const MR: usize, const NR: usize, const FMA: bool>(
    (q, ldq): (*mut f64, usize),
    p: usize,
    m: usize,
    (a, lda, k): (*const f64, usize, usize),
    diag0: &mut [f64],
    rel: (f64, f64),
) -> Result<(), usize> {
    for (g0, g1, rel) in [(0, m, rel.0), (m, p, rel.1)] {
        let mut c0 = g0;
        while c0 < g1 {
            // the update in chunks of three panels: products of 24 columns run whole 6- and
            // 8-column register blocks, where one panel's 8 columns ran as 4 + 4 (AVX2)
            let c1 = (c0 + 3 * super::PANEL).min(g1);
            // SAFETY (each call): rows c0..p of columns 0..c1 of Q, rows c0..p of A's k
            // columns: inside the operands; C (columns c0..c1) and the factored columns
            // read (before c0) are disjoint
            unsafe {
                // the chunk's share of Q += A A' (B(p, j) = A(j, p))
                gemm::<MR, NR, FMA>(
                    p - c0,
                    c1 - c0,
                    k,
                    1.0,
                    a.add(c0),
                    lda,
                    a.add(c0),
                    lda,
                    1,
                    q.add(c0 + c0 * ldq),
                    ldq,
                    true,
                    false,
                );
                if g0 > 0 {
                    // the Schur complement's update by the first group
                    sub_lower_product::<MR, NR, FMA>(q, ldq, p, c0, (c0, c1), (0, g0));
                }
            }
            // SAFETY: rows c0..p of columns g0..c1 of Q
            unsafe { factor_panels::<MR, NR, FMA>(q, ldq, p, (c0, c1), g0, diag0, rel) }?;
            c0 = c1;
        }
    }
    Ok(())
}

/// `L21 = A21 L11^{-T}` in place: rows `k1..n` of columns `k0..k1` of `A`, with `L11` the
/// factored diagonal block `k0..k1` (at most 8 columns). Column `j` is `(a_j - sum_{c<j} L_jc
/// l_c) / L_jj`, each entry accumulated over `c` in increasing order with fused
/// multiply-adds, the same in every instance.
///
/// # Safety
/// Rows `k0..n` of columns `k0..k1` inside `a` (leading dimension `lda`).
#[inline(always)]
unsafe fn trsm_panel<const MR: usize, const FMA: bool>(
    a: *mut f64,
    lda: usize,
    n: usize,
    k0: usize,
    k1: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if MR == super::avx512::MR && FMA {
        // SAFETY: the caller's
        unsafe { super::avx512::trsm_panel(a, lda, n, k0, k1) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if MR == super::avx2::MR && FMA {
        // SAFETY: the caller's
        unsafe { super::avx2::trsm_panel(a, lda, n, k0, k1) };
        return;
    }
    let w = k1 - k0;
    let mut inv = [0.0f64; super::PANEL];
    let mut l = [[0.0f64; super::PANEL]; super::PANEL];
    for j in 0..w {
        // SAFETY: the diagonal block lies in A
        inv[j] = 1.0 / unsafe { *a.add(k0 + j + (k0 + j) * lda) };
        for c in 0..j {
            l[j][c] = unsafe { *a.add(k0 + j + (k0 + c) * lda) };
        }
    }
    for j in 0..w {
        // SAFETY: rows k1..n of columns k0..k1
        let cj = unsafe { a.add(k1 + (k0 + j) * lda) };
        for i in 0..n - k1 {
            let mut acc = unsafe { *cj.add(i) };
            for c in 0..j {
                let lc = unsafe { *a.add(k1 + i + (k0 + c) * lda) };
                acc = madd::<FMA>(-l[j][c], lc, acc);
            }
            unsafe { *cj.add(i) = acc * inv[j] };
        }
    }
}

/// `dst[i + r ldd] = src[r + i lds]` (`r < rows`, `i < cols`): a transposing copy, by tiles
/// of 8x8 read as eight contiguous column segments and written as eight.
///
/// # Safety
/// Every index named inside the allocations; `dst` does not overlap `src`.
#[inline(always)]
pub(super) unsafe fn transpose<const MR: usize>(
    rows: usize,
    cols: usize,
    src: *const f64,
    lds: usize,
    dst: *mut f64,
    ldd: usize,
) {
    #[cfg(target_arch = "x86_64")]
    if MR == super::avx512::MR {
        // SAFETY: the caller's; the AVX-512 instance
        unsafe { super::avx512::transpose(rows, cols, src, lds, dst, ldd) };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if MR == super::avx2::MR {
        // SAFETY: the caller's; the AVX2 instance
        unsafe { super::avx2::transpose(rows, cols, src, lds, dst, ldd) };
        return;
    }
    const T: usize = 8;
    let (rf, cf) = (rows / T * T, cols / T * T);
    // SAFETY (every access): the caller's
    for i in (0..cf).step_by(T) {
        for r in (0..rf).step_by(T) {
            let mut t = [[0.0f64; T]; T];
            for (ii, ti) in t.iter_mut().enumerate() {
                for (rr, v) in ti.iter_mut().enumerate() {
                    *v = unsafe { *src.add(r + rr + (i + ii) * lds) };
                }
            }
            for rr in 0..T {
                for (ii, ti) in t.iter().enumerate() {
                    unsafe { *dst.add(i + ii + (r + rr) * ldd) = ti[rr] };
                }
            }
        }
    }
    // SAFETY: the caller's
    unsafe { transpose_edges((rows, cols), (rf, cf), src, lds, dst, ldd) };
}

/// The entries a tiled transpose leaves: rows `rf..rows` of the first `cf` columns and every
/// row of the columns `cf..cols` (the tiles covered rows `0..rf` of columns `0..cf`), copied
/// one by one. Shared by every instance's transpose.
///
/// # Safety
/// As [`transpose`].
#[inline(always)]
pub(super) unsafe fn transpose_edges(
    (rows, cols): (usize, usize),
    (rf, cf): (usize, usize),
    src: *const f64,
    lds: usize,
    dst: *mut f64,
    ldd: usize,
) {
    for i in 0..cols {
        let r0 = if i < cf { rf } else { 0 };
        for r in r0..rows {
            // SAFETY: inside both matrices by the caller's contract
            unsafe { *dst.add(i + r * ldd) = *src.add(r + i * lds) };
        }
    }
}
