//! The AVX2 register block written with `std::arch` intrinsics. The compiler's vectorization
//! of the generic 8x4 block ran at 21-25 GFLOP/s on an AMD EPYC (Zen 3) core where BLASFEO's
//! hand-written Haswell kernels reach 45-50 (n = 64..256). Written out, an 8x6 block keeps
//! its 12 accumulators, two 4-double columns of `A` and one broadcast of `B` in 15 of the 16
//! ymm registers: 8 loads per 12 fused multiply-adds. (BLASFEO's 12x4 block needs all 16;
//! written so here, the compiler spilled one accumulator to the stack in the inner loop, a
//! store-to-load chain per iteration: 21-23 GFLOP/s.) Rows past a block's end are masked
//! (`vmaskmovpd`), so one block shape covers every remainder of rows.
//!
//! Each entry is accumulated over `p` in increasing order with one fused multiply-add per
//! term and `C += alpha acc` fused at the end: the same arithmetic as the generic FMA block
//! and the AVX-512 block, bit for bit.

use core::arch::x86_64::*;

/// Rows of the full block (two 4-double registers).
pub(super) const MR: usize = 8;

/// The mask of the lanes `0..rows` of a 4-double register (`rows` saturating at 4).
#[inline(always)]
fn mask(rows: usize) -> __m256i {
    let r = rows.min(4) as i64;
    // SAFETY: AVX2 is enabled in every context these kernels are inlined into
    unsafe { _mm256_cmpgt_epi64(_mm256_set1_epi64x(r), _mm256_setr_epi64x(0, 1, 2, 3)) }
}

/// `C[0..rows, 0..C_] += alpha sum_{p<k} A[0..rows, p] B(p, 0..C_)` with `rows <= 4 V`;
/// `FULL`: `rows == 4 V` (unmasked loads and stores).
///
/// # Safety
/// AVX2 and FMA available; rows `0..rows` of every `A` column `p < k`, `B(p, j)` for `j <
/// C_`, and rows `0..rows` of every `C` column `j < C_` inside their allocations (masked-off
/// rows are not accessed).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn block<const V: usize, const C_: usize, const FULL: bool>(
    rows: usize,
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
    unsafe {
        let mut m = [_mm256_setzero_si256(); V];
        if !FULL {
            for (v, mv) in m.iter_mut().enumerate() {
                *mv = mask(rows.saturating_sub(4 * v));
            }
        }
        let load = |p: *const f64, v: usize| {
            if FULL {
                _mm256_loadu_pd(p)
            } else {
                _mm256_maskload_pd(p, m[v])
            }
        };
        let mut acc = [[_mm256_setzero_pd(); V]; C_];
        for p in 0..k {
            let ap = a.add(p * lda);
            let mut av = [_mm256_setzero_pd(); V];
            for (v, x) in av.iter_mut().enumerate() {
                *x = load(ap.add(4 * v), v);
            }
            let bp = b.add(p * rsb);
            for (j, accj) in acc.iter_mut().enumerate() {
                let bj = _mm256_broadcast_sd(&*bp.add(j * csb));
                for v in 0..V {
                    accj[v] = _mm256_fmadd_pd(av[v], bj, accj[v]);
                }
            }
        }
        let al = _mm256_set1_pd(alpha);
        for (j, accj) in acc.iter().enumerate() {
            let cj = c.add(j * ldc);
            for (v, &x) in accj.iter().enumerate() {
                let cv = _mm256_fmadd_pd(al, x, load(cj.add(4 * v), v));
                if FULL {
                    _mm256_storeu_pd(cj.add(4 * v), cv);
                } else {
                    _mm256_maskstore_pd(cj.add(4 * v), m[v], cv);
                }
            }
        }
    }
}

/// Rows `i0..m` of one block column of `C_` columns: full blocks of 8 rows, then one block
/// of 4 rows or one masked block of 4 or 8 rows for the remainder.
///
/// # Safety
/// As [`block`] for rows `i0..m`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn rows<const C_: usize>(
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
    unsafe {
        while i + MR <= m {
            block::<2, C_, true>(MR, k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc);
            i += MR;
        }
        let r = m - i;
        let (ai, ci) = (a.add(i), c.add(i));
        match r {
            0 => {}
            4 => block::<1, C_, true>(r, k, alpha, ai, lda, b, rsb, csb, ci, ldc),
            5.. => block::<2, C_, false>(r, k, alpha, ai, lda, b, rsb, csb, ci, ldc),
            _ => block::<1, C_, false>(r, k, alpha, ai, lda, b, rsb, csb, ci, ldc),
        }
    }
}

use super::PANEL;

/// `L21 = A21 L11^{-T}` in place for rows `k1..n` of the panel `k0..k1` (at most
/// [`PANEL`] columns; 12-column panels, two whole 8x6 blocks in the left-looking update,
/// measured no faster: Cholesky of 100, 16.3-18.5 us either way): each block of 8 rows
/// (masked at the end) is loaded into registers once (two registers a column), solved
/// column by column against the diagonal block, and stored once. Column `j` is `(a_j -
/// sum_{c<j} L_jc l_c) / L_jj`, accumulated over `c` in increasing order with fused
/// multiply-adds: the generic panel solve's arithmetic. Two registers of rows, not one: each
/// column's sum is a chain of dependent multiply-adds, and one chain at a time left the
/// solve latency-bound (7.5 GFLOP/s, 6.7% of the 100x50 sweep).
///
/// # Safety
/// AVX2 and FMA available; rows `k0..n` of columns `k0..k1` inside `a`.
#[inline(always)]
pub(super) unsafe fn trsm_panel(a: *mut f64, lda: usize, n: usize, k0: usize, k1: usize) {
    let w = k1 - k0;
    let mut inv = [0.0f64; PANEL];
    let mut l = [[0.0f64; PANEL]; PANEL];
    unsafe {
        for j in 0..w {
            inv[j] = 1.0 / *a.add(k0 + j + (k0 + j) * lda);
            for c in 0..j {
                l[j][c] = -*a.add(k0 + j + (k0 + c) * lda);
            }
        }
        let mut i = k1;
        while i < n {
            let r = (n - i).min(MR);
            let full = r == MR;
            let m = [mask(r), mask(r.saturating_sub(4))];
            let mut x = [[_mm256_setzero_pd(); 2]; PANEL];
            for j in 0..w {
                let cj = a.add(i + (k0 + j) * lda);
                for v in 0..2 {
                    if full || r > 4 * v {
                        let p = cj.add(4 * v);
                        let mut acc = if full {
                            _mm256_loadu_pd(p)
                        } else {
                            _mm256_maskload_pd(p, m[v])
                        };
                        for c in 0..j {
                            acc = _mm256_fmadd_pd(_mm256_broadcast_sd(&l[j][c]), x[c][v], acc);
                        }
                        x[j][v] = _mm256_mul_pd(acc, _mm256_set1_pd(inv[j]));
                        if full {
                            _mm256_storeu_pd(p, x[j][v]);
                        } else {
                            _mm256_maskstore_pd(p, m[v], x[j][v]);
                        }
                    }
                }
            }
            i += r;
        }
    }
}

/// `dst[i + r ldd] = src[r + i lds]` for `r < rows`, `i < cols`: the transpose of the
/// column-major `rows x cols` matrix at `src` into `dst`, by 4x4 tiles transposed in
/// registers (4 unpacks and 4 lane permutes per 16 entries). The generic 8x8-tile copy,
/// compiled for AVX2, took 11% of the 100x50 sweep (about 25 us a stage) in scalar moves.
///
/// # Safety
/// AVX2 available; every index named inside the allocations, `dst` not overlapping `src`.
#[inline(always)]
pub(super) unsafe fn transpose(
    rows: usize,
    cols: usize,
    src: *const f64,
    lds: usize,
    dst: *mut f64,
    ldd: usize,
) {
    unsafe {
        let (rf, cf) = (rows / 4 * 4, cols / 4 * 4);
        for i in (0..cf).step_by(4) {
            for r in (0..rf).step_by(4) {
                let s = |q: usize| _mm256_loadu_pd(src.add(r + (i + q) * lds));
                let (c0, c1, c2, c3) = (s(0), s(1), s(2), s(3));
                // t0 = (c0[0], c1[0], c0[2], c1[2]), t1 = (c0[1], c1[1], c0[3], c1[3]), ...
                let (t0, t1) = (_mm256_unpacklo_pd(c0, c1), _mm256_unpackhi_pd(c0, c1));
                let (t2, t3) = (_mm256_unpacklo_pd(c2, c3), _mm256_unpackhi_pd(c2, c3));
                let d = dst.add(i + r * ldd);
                _mm256_storeu_pd(d, _mm256_permute2f128_pd(t0, t2, 0x20));
                _mm256_storeu_pd(d.add(ldd), _mm256_permute2f128_pd(t1, t3, 0x20));
                _mm256_storeu_pd(d.add(2 * ldd), _mm256_permute2f128_pd(t0, t2, 0x31));
                _mm256_storeu_pd(d.add(3 * ldd), _mm256_permute2f128_pd(t1, t3, 0x31));
            }
        }
        super::generic::transpose_edges((rows, cols), (rf, cf), src, lds, dst, ldd);
    }
}
