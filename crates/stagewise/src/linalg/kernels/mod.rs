//! Dense kernels of the square-root Riccati sweep, chosen at run time by the CPU's features:
//! the products `C += alpha A B` (and `A A'` into a lower triangle, `A L` with `L` lower
//! triangular), the blocked Cholesky factorization and the two fused ([`syrk_cholesky`],
//! BLASFEO's `syrk_potrf`), column-major with explicit leading dimensions.
//!
//! Why by hand: the stage of the square-root sweep is a chain of small operations (n = 4..100)
//! on triangular operands, `L' [f_u f_x]`, a rank-n update of the (n+m)² stacked `Q` and its
//! Cholesky factorization. faer's kernels are made for large matrices: each call costs
//! dispatch and blocking overhead (about 50 ns, more than the arithmetic below n = 8), and
//! faer has no lower-triangular rank-k update fused with the factorization. nalgebra and
//! ndarray call out to BLAS or are slower than faer at these sizes. A register-blocked kernel
//! without packing (the operands of one stage fit in L1/L2 at n <= 100) is what BLASFEO's
//! micro-kernels do; here its fixed-size inner loops are vectorized by the compiler inside
//! `#[target_feature]` instances.
//!
//! **Run-time dispatch.** [`isa`] picks, once per process, the best instance the CPU runs:
//! AVX-512 (8 doubles a register, 24x8 register blocks), AVX2 with FMA (4 doubles, 8x6) or
//! the x86-64 baseline (SSE2, 4x4, no FMA). A crate that depends on stagewise gets the fast
//! path without `-C target-cpu`; the instances are compiled in every build.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
mod generic;

use std::sync::OnceLock;

/// The instruction sets the kernels are compiled for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512F with FMA: 16x4 register blocks of 8-double registers.
    Avx512,
    /// AVX2 with FMA: 8x6 register blocks of 4-double registers.
    Avx2,
    /// The x86-64 baseline or another architecture: 4x4 blocks, no fused multiply-add.
    Baseline,
}

impl Isa {
    /// Every instance this CPU can run, best first.
    pub fn available() -> Vec<Isa> {
        [Isa::Avx512, Isa::Avx2, Isa::Baseline]
            .into_iter()
            .filter(|i| i.runs())
            .collect()
    }

    /// Whether this CPU runs the instance (feature detection, cached by std).
    pub fn runs(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            Isa::Baseline => true,
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }

    /// `self` if this CPU runs it, else the baseline: the kernels below never execute an
    /// instruction the CPU lacks, whatever `Isa` they are given.
    fn or_baseline(self) -> Isa {
        if self.runs() {
            self
        } else {
            Isa::Baseline
        }
    }

    /// Name as the bench prints it.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Baseline => "baseline",
        }
    }
}

/// The instance the kernels run: the best the CPU has, unless `STAGEWISE_ISA` names another
/// one it has (`avx512`, `avx2`, `baseline`; to compare them). Detected once per process.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        let avail = Isa::available();
        let wanted = std::env::var("STAGEWISE_ISA").ok();
        wanted
            .and_then(|w| avail.iter().copied().find(|i| i.name() == w))
            .unwrap_or(avail[0])
    })
}

/// A kernel instance: the register block and the fused multiply-add of one instruction set,
/// and the kernels' bodies for it (inlined into the caller, which must run inside that
/// instruction set's `#[target_feature]` context: [`dispatch`]).
pub(crate) trait Kernels {
    /// `C += alpha A B(rsb, csb)` (see `generic::gemm`).
    ///
    /// # Safety
    /// As `generic::gemm`, inside the instance's target features.
    #[allow(clippy::too_many_arguments)]
    unsafe fn gemm(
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
    );
    /// `C = A L`.
    ///
    /// # Safety
    /// As `generic::trmm_right_lower`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn trmm_right_lower(
        m: usize,
        n: usize,
        a: *const f64,
        lda: usize,
        l: *const f64,
        ldl: usize,
        c: *mut f64,
        ldc: usize,
    );
    /// `dst[i + r ldd] = src[r + i lds]`: the transpose of the column-major `rows x cols`
    /// matrix at `src`.
    ///
    /// # Safety
    /// Every index named inside the allocations; no overlap.
    unsafe fn transpose(
        rows: usize,
        cols: usize,
        src: *const f64,
        lds: usize,
        dst: *mut f64,
        ldd: usize,
    );
    /// Cholesky of columns `j0..j1`.
    ///
    /// # Safety
    /// As `generic::cholesky`.
    unsafe fn cholesky(
        a: *mut f64,
        lda: usize,
        n: usize,
        j0: usize,
        j1: usize,
        diag0: &mut [f64],
        rel: f64,
    ) -> Result<(), usize>;
    /// `Q += A A'` and its Cholesky factor in two groups of columns, fused.
    ///
    /// # Safety
    /// As `generic::syrk_cholesky`.
    unsafe fn syrk_cholesky(
        q: (*mut f64, usize),
        p: usize,
        m: usize,
        a: (*const f64, usize, usize),
        diag0: &mut [f64],
        rel: (f64, f64),
    ) -> Result<(), usize>;
}

/// Columns per panel of the blocked Cholesky factorization.
pub(crate) const PANEL: usize = 8;

macro_rules! instance {
    ($name:ident, $mr:literal, $nr:literal, $fma:literal) => {
        pub(crate) struct $name;
        impl Kernels for $name {
            #[inline(always)]
            unsafe fn gemm(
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
            ) {
                // SAFETY: the caller's
                unsafe {
                    generic::gemm::<$mr, $nr, $fma>(
                        m, n, k, alpha, a, lda, b, rsb, csb, c, ldc, lower, false,
                    )
                }
            }
            #[inline(always)]
            unsafe fn trmm_right_lower(
                m: usize,
                n: usize,
                a: *const f64,
                lda: usize,
                l: *const f64,
                ldl: usize,
                c: *mut f64,
                ldc: usize,
            ) {
                // SAFETY: the caller's
                unsafe { generic::trmm_right_lower::<$mr, $nr, $fma>(m, n, a, lda, l, ldl, c, ldc) }
            }
            #[inline(always)]
            unsafe fn transpose(
                rows: usize,
                cols: usize,
                src: *const f64,
                lds: usize,
                dst: *mut f64,
                ldd: usize,
            ) {
                // SAFETY: the caller's
                unsafe { generic::transpose::<$mr>(rows, cols, src, lds, dst, ldd) }
            }
            #[inline(always)]
            unsafe fn cholesky(
                a: *mut f64,
                lda: usize,
                n: usize,
                j0: usize,
                j1: usize,
                diag0: &mut [f64],
                rel: f64,
            ) -> Result<(), usize> {
                // SAFETY: the caller's
                unsafe { generic::cholesky::<$mr, $nr, $fma>(a, lda, n, j0, j1, diag0, rel) }
            }
            #[inline(always)]
            unsafe fn syrk_cholesky(
                q: (*mut f64, usize),
                p: usize,
                m: usize,
                a: (*const f64, usize, usize),
                diag0: &mut [f64],
                rel: (f64, f64),
            ) -> Result<(), usize> {
                // SAFETY: the caller's
                unsafe { generic::syrk_cholesky::<$mr, $nr, $fma>(q, p, m, a, diag0, rel) }
            }
        }
    };
}

// (24 rows: the intrinsic blocks of `avx512.rs`)
instance!(Avx512, 24, 8, true);
// (8 rows by 6 columns: the intrinsic blocks of `avx2.rs`)
instance!(Avx2, 8, 6, true);
instance!(Baseline, 4, 4, false);

/// Work run inside one instruction set's `#[target_feature]` context: `run` and everything it
/// inlines (the kernels' bodies, the loops around them) are compiled for that instruction set.
pub(crate) trait WithKernels {
    /// What the work returns.
    type Output;
    /// The work, on instance `K` (implementations mark it `#[inline(always)]`).
    fn run<K: Kernels>(self) -> Self::Output;
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn run_avx512<W: WithKernels>(w: W) -> W::Output {
    w.run::<Avx512>()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn run_avx2<W: WithKernels>(w: W) -> W::Output {
    w.run::<Avx2>()
}

/// Runs `w` on the instance `isa` (the baseline if this CPU does not run `isa`).
#[inline]
pub(crate) fn dispatch<W: WithKernels>(isa: Isa, w: W) -> W::Output {
    match isa.or_baseline() {
        // SAFETY: `or_baseline` checked that the CPU has the features
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { run_avx512(w) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { run_avx2(w) },
        _ => w.run::<Baseline>(),
    }
}

/// Entries a column-major `rows x cols` matrix of leading dimension `ld` spans.
fn span(rows: usize, cols: usize, ld: usize) -> usize {
    if rows == 0 || cols == 0 {
        0
    } else {
        (cols - 1) * ld + rows
    }
}

/// `C[0..m, 0..n] += alpha A B`, `A` m×k (`a[i + p lda]`), `B` k×n (`b[p + j ldb]`), `C`
/// (`c[i + j ldc]`), on the instance `isa`.
///
/// # Panics
/// If a slice is shorter than its shape needs or a leading dimension is below the row count
/// (an `isa` this CPU does not run falls back to the baseline).
pub fn gemm(
    isa: Isa,
    (m, n, k): (usize, usize, usize),
    alpha: f64,
    (a, lda): (&[f64], usize),
    (b, ldb): (&[f64], usize),
    (c, ldc): (&mut [f64], usize),
) {
    assert!(lda >= m && ldb >= k && ldc >= m, "leading dimensions");
    assert!(a.len() >= span(m, k, lda) && b.len() >= span(k, n, ldb));
    assert!(c.len() >= span(m, n, ldc));
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    // SAFETY: the spans are checked above; `c` is a distinct &mut slice
    unsafe {
        raw_gemm(
            isa,
            m,
            n,
            k,
            alpha,
            a.as_ptr(),
            lda,
            b.as_ptr(),
            1,
            ldb,
            c.as_mut_ptr(),
            ldc,
            false,
        )
    }
}

/// # Safety
/// The operands' spans as in [`generic::gemm`], `isa` available.
#[allow(clippy::too_many_arguments)]
unsafe fn raw_gemm(
    isa: Isa,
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
) {
    struct Gemm {
        args: (usize, usize, usize, f64, *const f64, usize),
        b: (*const f64, usize, usize),
        c: (*mut f64, usize, bool),
    }
    impl WithKernels for Gemm {
        type Output = ();
        #[inline(always)]
        fn run<K: Kernels>(self) {
            let (m, n, k, alpha, a, lda) = self.args;
            let (b, rsb, csb) = self.b;
            let (c, ldc, lower) = self.c;
            // SAFETY: raw_gemm's caller's
            unsafe { K::gemm(m, n, k, alpha, a, lda, b, rsb, csb, c, ldc, lower) }
        }
    }
    dispatch(
        isa,
        Gemm {
            args: (m, n, k, alpha, a, lda),
            b: (b, rsb, csb),
            c: (c, ldc, lower),
        },
    )
}

/// The lower triangle of `C` (m×m) `+= alpha A A'`, `A` m×k: the symmetric rank-k update
/// (entries just above the diagonal, inside the register blocks that straddle it, change too:
/// the upper triangle is scratch).
///
/// # Panics
/// As [`gemm`].
pub fn syrk_lower(
    isa: Isa,
    (m, k): (usize, usize),
    alpha: f64,
    (a, lda): (&[f64], usize),
    (c, ldc): (&mut [f64], usize),
) {
    assert!(lda >= m && ldc >= m, "leading dimensions");
    assert!(a.len() >= span(m, k, lda) && c.len() >= span(m, m, ldc));
    if m == 0 || k == 0 {
        return;
    }
    // SAFETY: spans checked; B(p, j) = A(j, p) = a[j + p lda] lies in `a`
    unsafe {
        raw_gemm(
            isa,
            m,
            m,
            k,
            alpha,
            a.as_ptr(),
            lda,
            a.as_ptr(),
            lda,
            1,
            c.as_mut_ptr(),
            ldc,
            true,
        )
    }
}

/// `C = A L`: `A` m×n, `L` n×n lower triangular **with zeros stored above its diagonal**,
/// `C` m×n overwritten. m n² flops instead of the full product's 2 m n².
///
/// # Panics
/// As [`gemm`].
pub fn trmm_right_lower(
    isa: Isa,
    (m, n): (usize, usize),
    (a, lda): (&[f64], usize),
    (l, ldl): (&[f64], usize),
    (c, ldc): (&mut [f64], usize),
) {
    assert!(lda >= m && ldl >= n && ldc >= m, "leading dimensions");
    assert!(a.len() >= span(m, n, lda) && l.len() >= span(n, n, ldl));
    assert!(c.len() >= span(m, n, ldc));
    if m == 0 || n == 0 {
        return;
    }
    struct Trmm<'a> {
        m: usize,
        n: usize,
        a: (&'a [f64], usize),
        l: (&'a [f64], usize),
        c: (&'a mut [f64], usize),
    }
    impl WithKernels for Trmm<'_> {
        type Output = ();
        #[inline(always)]
        fn run<K: Kernels>(self) {
            let ((a, lda), (l, ldl), (c, ldc)) = (self.a, self.l, self.c);
            // SAFETY: the spans are checked by trmm_right_lower, `c` is distinct
            unsafe {
                K::trmm_right_lower(
                    self.m,
                    self.n,
                    a.as_ptr(),
                    lda,
                    l.as_ptr(),
                    ldl,
                    c.as_mut_ptr(),
                    ldc,
                )
            }
        }
    }
    dispatch(
        isa,
        Trmm {
            m,
            n,
            a: (a, lda),
            l: (l, ldl),
            c: (c, ldc),
        },
    )
}

/// Cholesky `A = L L'` in place of columns `j0..j1` of the lower triangle of the n×n `A`,
/// with the trailing columns `j1..n` updated by them (after `j1 = m` the
/// trailing block holds the Schur complement `A22 - L21 L21'`). The upper triangle is not
/// read, and it is scratch: the trailing updates write into it next to the diagonal. `Err(j)`: the pivot of column `j` was not finite or not above `rel` times that
/// column's diagonal entry on entry (`rel = 0`: not positive); the columns before `j` are
/// factored, the rest is partly updated. `diag0` is scratch of `n` entries.
///
/// # Panics
/// If `a` is shorter than `n` columns of `lda >= n`, `j0 <= j1 <= n` fails or `diag0` is
/// shorter than `n`.
pub fn cholesky(
    isa: Isa,
    (a, lda): (&mut [f64], usize),
    n: usize,
    (j0, j1): (usize, usize),
    diag0: &mut [f64],
    rel: f64,
) -> Result<(), usize> {
    assert!(lda >= n && a.len() >= span(n, n, lda) && j0 <= j1 && j1 <= n);
    assert!(diag0.len() >= n);
    struct Chol<'a> {
        a: (&'a mut [f64], usize),
        n: usize,
        cols: (usize, usize),
        diag0: &'a mut [f64],
        rel: f64,
    }
    impl WithKernels for Chol<'_> {
        type Output = Result<(), usize>;
        #[inline(always)]
        fn run<K: Kernels>(self) -> Result<(), usize> {
            let (a, lda) = self.a;
            // SAFETY: the span is checked by cholesky
            unsafe {
                K::cholesky(
                    a.as_mut_ptr(),
                    lda,
                    self.n,
                    self.cols.0,
                    self.cols.1,
                    self.diag0,
                    self.rel,
                )
            }
        }
    }
    dispatch(
        isa,
        Chol {
            a: (a, lda),
            n,
            cols: (j0, j1),
            diag0,
            rel,
        },
    )
}

/// `Q += A A'` on the lower triangle of the `p x p` `Q` (`A` `p x k`, leading dimension
/// `lda`), then the Cholesky factorization `Q = L L'` in place, its columns `m..p` as the
/// factor of the Schur complement `S = Q_22 - L_21 L_21'`; a pivot must be above `rel.0`
/// times its diagonal entry in `Q_11` (columns `0..m`) and `rel.1` times its diagonal entry in
/// `S` (columns `m..p`). The fusion of [`syrk_lower`], [`cholesky`] of columns `0..m` and the
/// Cholesky of `S` (BLASFEO's `syrk_potrf`): each chunk of three panels (24 columns) takes
/// its share of the update just before its panels are factored, with the same bits as the
/// three calls. The
/// upper triangle is scratch, as in [`cholesky`]. `Err(j)`: the pivot of column `j` failed
/// (`j < m`: in `Q_11`; else in `S`), the columns before `j` factored, the rest partly updated.
///
/// # Panics
/// If `q` is shorter than `p` columns of `ldq >= p`, `a` shorter than `k` columns of `lda >=
/// p`, `m > p`, or `diag0` shorter than `p`.
pub fn syrk_cholesky(
    isa: Isa,
    (q, ldq): (&mut [f64], usize),
    (p, m): (usize, usize),
    (a, lda, k): (&[f64], usize, usize),
    diag0: &mut [f64],
    rel: (f64, f64),
) -> Result<(), usize> {
    assert!(ldq >= p && q.len() >= span(p, p, ldq) && m <= p && diag0.len() >= p);
    assert!(lda >= p && a.len() >= span(p, k, lda));
    struct Fused<'a> {
        q: (&'a mut [f64], usize),
        sizes: (usize, usize),
        a: (&'a [f64], usize, usize),
        diag0: &'a mut [f64],
        rel: (f64, f64),
    }
    impl WithKernels for Fused<'_> {
        type Output = Result<(), usize>;
        #[inline(always)]
        fn run<K: Kernels>(self) -> Result<(), usize> {
            let ((q, ldq), (p, m), (a, lda, k)) = (self.q, self.sizes, self.a);
            // SAFETY: the spans are checked by syrk_cholesky
            unsafe {
                K::syrk_cholesky(
                    (q.as_mut_ptr(), ldq),
                    p,
                    m,
                    (a.as_ptr(), lda, k),
                    self.diag0,
                    self.rel,
                )
            }
        }
    }
    dispatch(
        isa,
        Fused {
            q: (q, ldq),
            sizes: (p, m),
            a: (a, lda, k),
            diag0,
            rel,
        },
    )
}

#[cfg(test)]
mod tests;
