//! The AVX-512 register block written with `std::arch` intrinsics: the compiler's
//! vectorization of the generic block keeps at most 8 accumulators in registers (16x4); larger
//! blocks spill (measured 24x8: 13-17 GF/s against 37-46 for 16x4). Written out, a 24x8 block
//! keeps its 24 accumulators, three columns of `A` and one broadcast of `B` in the 32 zmm
//! registers: 11 loads per 24 fused multiply-adds. Rows past a block's end are masked, so one
//! block shape covers every remainder of rows.
//!
//! Each entry is accumulated over `p` in increasing order with one fused multiply-add per
//! term and `C += alpha acc` fused at the end: the same arithmetic as the generic FMA block,
//! bit for bit.

use core::arch::x86_64::*;

/// Rows of the full block (three 8-double registers).
pub(super) const MR: usize = 24;

/// The mask of the rows `0..rows` of an 8-double register (`rows` saturating at 8).
#[inline(always)]
fn mask(rows: usize) -> __mmask8 {
    if rows >= 8 {
        0xff
    } else {
        ((1u16 << rows) - 1) as __mmask8
    }
}

/// `C[0..rows, 0..C_] += alpha sum_{p<k} A[0..rows, p] B(p, 0..C_)` with `rows <= 8 V`.
///
/// # Safety
/// AVX-512F available; rows `0..rows` of every `A` column `p < k`, `B(p, j)` for `j < C_`, and
/// rows `0..rows` of every `C` column `j < C_` inside their allocations (masked-off rows are
/// not accessed).
#[inline(always)]
unsafe fn block<const V: usize, const C_: usize>(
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
        let mut m = [0 as __mmask8; V];
        for (v, mv) in m.iter_mut().enumerate() {
            *mv = mask(rows.saturating_sub(8 * v));
        }
        let mut acc = [[_mm512_setzero_pd(); V]; C_];
        for p in 0..k {
            let ap = a.add(p * lda);
            let mut av = [_mm512_setzero_pd(); V];
            for v in 0..V {
                av[v] = _mm512_maskz_loadu_pd(m[v], ap.add(8 * v));
            }
            let bp = b.add(p * rsb);
            for j in 0..C_ {
                let bj = _mm512_set1_pd(*bp.add(j * csb));
                for v in 0..V {
                    acc[j][v] = _mm512_fmadd_pd(av[v], bj, acc[j][v]);
                }
            }
        }
        let al = _mm512_set1_pd(alpha);
        for j in 0..C_ {
            let cj = c.add(j * ldc);
            for v in 0..V {
                let cv = _mm512_maskz_loadu_pd(m[v], cj.add(8 * v));
                _mm512_mask_storeu_pd(cj.add(8 * v), m[v], _mm512_fmadd_pd(al, acc[j][v], cv));
            }
        }
    }
}

/// Rows `i0..m` of one block column of `C_` columns: full blocks of 24 rows, then one masked
/// block of 8, 16 or 24 rows for the remainder.
///
/// # Safety
/// As [`block`] for rows `i0..m`.
#[inline(always)]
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
            block::<3, C_>(MR, k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc);
            i += MR;
        }
        let r = m - i;
        if r > 16 {
            block::<3, C_>(r, k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc);
        } else if r > 8 {
            block::<2, C_>(r, k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc);
        } else if r > 0 {
            block::<1, C_>(r, k, alpha, a.add(i), lda, b, rsb, csb, c.add(i), ldc);
        }
    }
}

/// `L21 = A21 L11^{-T}` in place for rows `k1..n` of the panel `k0..k1` (at most 8 columns):
/// each block of 24 rows (masked at the end) is loaded into registers once, solved column by
/// column against the diagonal block, and stored once.
///
/// # Safety
/// AVX-512F available; rows `k0..n` of columns `k0..k1` inside `a`.
#[inline(always)]
pub(super) unsafe fn trsm_panel(a: *mut f64, lda: usize, n: usize, k0: usize, k1: usize) {
    let w = k1 - k0;
    let mut inv = [0.0f64; 8];
    let mut l = [[0.0f64; 8]; 8];
    unsafe {
        for j in 0..w {
            inv[j] = 1.0 / *a.add(k0 + j + (k0 + j) * lda);
            for c in 0..j {
                l[j][c] = *a.add(k0 + j + (k0 + c) * lda);
            }
        }
        let mut i = k1;
        while i < n {
            let r = (n - i).min(MR);
            let m = [
                mask(r),
                mask(r.saturating_sub(8)),
                mask(r.saturating_sub(16)),
            ];
            let mut x = [[_mm512_setzero_pd(); 3]; 8];
            for j in 0..w {
                let cj = a.add(i + (k0 + j) * lda);
                for v in 0..3 {
                    if m[v] != 0 {
                        let mut acc = _mm512_maskz_loadu_pd(m[v], cj.add(8 * v));
                        for c in 0..j {
                            acc = _mm512_fmadd_pd(_mm512_set1_pd(-l[j][c]), x[c][v], acc);
                        }
                        x[j][v] = _mm512_mul_pd(acc, _mm512_set1_pd(inv[j]));
                        _mm512_mask_storeu_pd(cj.add(8 * v), m[v], x[j][v]);
                    }
                }
            }
            i += r;
        }
    }
}

/// `dst[i + r ldd] = src[r + i lds]` for `r < rows`, `i < cols`: the transpose of the
/// column-major `rows x cols` matrix at `src` into `dst`, by 8x8 tiles transposed in registers
/// (24 two-source permutes per 64 entries; the compiler's version of an element-wise
/// transpose is scatters or spilled scalar moves, 1.4 ns an entry at 100x50).
///
/// # Safety
/// AVX-512F available; every index named inside the allocations, `dst` not overlapping `src`.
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
        let idx = |v: [i64; 8]| _mm512_loadu_si512(v.as_ptr().cast());
        let (lo2, hi2) = (
            idx([0, 1, 8, 9, 4, 5, 12, 13]),
            idx([2, 3, 10, 11, 6, 7, 14, 15]),
        );
        let (lo4, hi4) = (
            idx([0, 1, 2, 3, 8, 9, 10, 11]),
            idx([4, 5, 6, 7, 12, 13, 14, 15]),
        );
        let (rf, cf) = (rows / 8 * 8, cols / 8 * 8);
        for i in (0..cf).step_by(8) {
            for r in (0..rf).step_by(8) {
                let mut c = [_mm512_setzero_pd(); 8];
                for (q, cq) in c.iter_mut().enumerate() {
                    *cq = _mm512_loadu_pd(src.add(r + (i + q) * lds));
                }
                let t = [
                    _mm512_unpacklo_pd(c[0], c[1]),
                    _mm512_unpackhi_pd(c[0], c[1]),
                    _mm512_unpacklo_pd(c[2], c[3]),
                    _mm512_unpackhi_pd(c[2], c[3]),
                    _mm512_unpacklo_pd(c[4], c[5]),
                    _mm512_unpackhi_pd(c[4], c[5]),
                    _mm512_unpacklo_pd(c[6], c[7]),
                    _mm512_unpackhi_pd(c[6], c[7]),
                ];
                // s: entries (0,4), (2,6), (1,5), (3,7) of columns 0-3 and then 4-7
                let s = [
                    _mm512_permutex2var_pd(t[0], lo2, t[2]),
                    _mm512_permutex2var_pd(t[0], hi2, t[2]),
                    _mm512_permutex2var_pd(t[1], lo2, t[3]),
                    _mm512_permutex2var_pd(t[1], hi2, t[3]),
                    _mm512_permutex2var_pd(t[4], lo2, t[6]),
                    _mm512_permutex2var_pd(t[4], hi2, t[6]),
                    _mm512_permutex2var_pd(t[5], lo2, t[7]),
                    _mm512_permutex2var_pd(t[5], hi2, t[7]),
                ];
                let d = [
                    (0, _mm512_permutex2var_pd(s[0], lo4, s[4])),
                    (4, _mm512_permutex2var_pd(s[0], hi4, s[4])),
                    (2, _mm512_permutex2var_pd(s[1], lo4, s[5])),
                    (6, _mm512_permutex2var_pd(s[1], hi4, s[5])),
                    (1, _mm512_permutex2var_pd(s[2], lo4, s[6])),
                    (5, _mm512_permutex2var_pd(s[2], hi4, s[6])),
                    (3, _mm512_permutex2var_pd(s[3], lo4, s[7])),
                    (7, _mm512_permutex2var_pd(s[3], hi4, s[7])),
                ];
                for (rr, v) in d {
                    _mm512_storeu_pd(dst.add(i + (r + rr) * ldd), v);
                }
            }
        }
        super::generic::transpose_edges((rows, cols), (rf, cf), src, lds, dst, ldd);
    }
}
