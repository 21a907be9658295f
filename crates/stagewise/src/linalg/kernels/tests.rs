//! The kernels against faer's products and Cholesky factorization (an independent
//! implementation) on every instance this CPU runs, at random sizes 1..120 with odd ones;
//! each instance against a plain loop (the products) and the fused instances against the
//! generic bodies (products, triangular product, Cholesky), the fused update and
//! factorization against the three calls it replaces, and the transpose against its
//! definition at every size 1..130.

use super::*;
use faer::{Accum, Mat, Par};

/// A deterministic pseudo-random matrix (entries in [-1, 1)).
fn random(r: usize, c: usize, seed: u64) -> Mat<f64> {
    let mut next = crate::linalg::test_entries(seed);
    Mat::from_fn(r, c, |_, _| next())
}

fn flat(a: &Mat<f64>, ld: usize) -> Vec<f64> {
    let mut v = vec![f64::NAN; ld * a.ncols().max(1)];
    for j in 0..a.ncols() {
        for i in 0..a.nrows() {
            v[i + j * ld] = a[(i, j)];
        }
    }
    v
}

fn max_rel(got: impl Fn(usize, usize) -> f64, want: &Mat<f64>, lower: bool) -> f64 {
    let scale = (0..want.ncols())
        .flat_map(|j| (0..want.nrows()).map(move |i| (i, j)))
        .map(|(i, j)| want[(i, j)].abs())
        .fold(1.0f64, f64::max);
    let mut e = 0.0f64;
    for j in 0..want.ncols() {
        for i in 0..want.nrows() {
            if lower && i < j {
                continue;
            }
            e = e.max((got(i, j) - want[(i, j)]).abs() / scale);
        }
    }
    e
}

/// The instances this CPU runs that fuse their multiply-adds (every one but the baseline).
fn fused_instances() -> Vec<Isa> {
    Isa::available()
        .into_iter()
        .filter(|i| *i != Isa::Baseline)
        .collect()
}

const SIZES: [usize; 14] = [1, 2, 3, 5, 7, 8, 12, 13, 16, 31, 50, 75, 101, 120];

#[test]
fn gemm_matches_faer() {
    for isa in Isa::available() {
        for (s, &m) in SIZES.iter().enumerate() {
            for &(n, k) in &[(m, m), (SIZES[(s + 3) % 14], SIZES[(s + 7) % 14]), (1, 17)] {
                let (a, b, c0) = (random(m, k, 1), random(k, n, 2), random(m, n, 3));
                let (lda, ldb, ldc) = (m + 3, k + 1, m + 2);
                let (af, bf) = (flat(&a, lda), flat(&b, ldb));
                let mut cf = flat(&c0, ldc);
                gemm(isa, (m, n, k), -0.7, (&af, lda), (&bf, ldb), (&mut cf, ldc));
                let mut want = c0.clone();
                faer::linalg::matmul::matmul(
                    want.as_mut(),
                    Accum::Add,
                    a.as_ref(),
                    b.as_ref(),
                    -0.7,
                    Par::Seq,
                );
                let e = max_rel(|i, j| cf[i + j * ldc], &want, false);
                assert!(e < 1e-12, "{isa:?} gemm {m}x{n}x{k}: {e:e}");
                // the padding between columns is not written
                if ldc > m {
                    assert!(cf[m].is_nan(), "{isa:?} gemm wrote past row {m}");
                }
            }
        }
    }
}

#[test]
fn syrk_and_trmm_match_faer() {
    for isa in Isa::available() {
        for (s, &m) in SIZES.iter().enumerate() {
            let k = SIZES[(s + 5) % 14];
            let (a, c0) = (random(m, k, 4), random(m, m, 5));
            let lda = m + 1;
            let af = flat(&a, lda);
            let mut cf = flat(&c0, m);
            syrk_lower(isa, (m, k), 1.3, (&af, lda), (&mut cf, m));
            let mut want = c0.clone();
            faer::linalg::matmul::matmul(
                want.as_mut(),
                Accum::Add,
                a.as_ref(),
                a.transpose(),
                1.3,
                Par::Seq,
            );
            let e = max_rel(|i, j| cf[i + j * m], &want, true);
            assert!(e < 1e-12, "{isa:?} syrk {m}x{k}: {e:e}");

            // C = A L with L lower triangular (zeros stored above the diagonal)
            let n = m;
            let mm = SIZES[(s + 2) % 14];
            let mut l = random(n, n, 6);
            for j in 0..n {
                for i in 0..j {
                    l[(i, j)] = 0.0;
                }
            }
            let a = random(mm, n, 7);
            let (af, lf) = (flat(&a, mm), flat(&l, n + 2));
            let mut cf = vec![f64::NAN; mm * n];
            trmm_right_lower(isa, (mm, n), (&af, mm), (&lf, n + 2), (&mut cf, mm));
            let want = &a * &l;
            let e = max_rel(|i, j| cf[i + j * mm], &want, false);
            assert!(e < 1e-12, "{isa:?} trmm {mm}x{n}: {e:e}");
        }
    }
}

#[test]
fn cholesky_matches_faer_and_stops_at_the_failing_pivot() {
    for isa in Isa::available() {
        for &n in &SIZES {
            let g = random(n, n + 3, 8);
            let mut a = &g * g.transpose();
            for i in 0..n {
                a[(i, i)] += 1.0;
            }
            let want = a.llt(faer::Side::Lower).expect("SPD").L().to_owned();
            let mut af = flat(&a, n + 1);
            let mut diag0 = vec![0.0; n];
            // in two calls: columns 0..n/2 with their trailing update, then the rest
            cholesky(isa, (&mut af, n + 1), n, (0, n / 2), &mut diag0, 0.0).expect("SPD");
            cholesky(isa, (&mut af, n + 1), n, (n / 2, n), &mut diag0, 0.0).expect("SPD");
            let e = max_rel(|i, j| af[i + j * (n + 1)], &want, true);
            assert!(e < 1e-12, "{isa:?} cholesky {n}: {e:e}");

            // an indefinite matrix: the first failing column is the one where the leading
            // minors change sign (here the last diagonal entry made negative enough)
            if n > 1 {
                let mut b = a.clone();
                b[(n - 1, n - 1)] = -1.0;
                let mut bf = flat(&b, n);
                let r = cholesky(isa, (&mut bf, n), n, (0, n), &mut diag0, 0.0);
                assert_eq!(r, Err(n - 1), "{isa:?} cholesky {n} indefinite");
            }
        }
    }
}

#[test]
fn instances_agree_bit_for_bit_where_both_fuse() {
    // AVX-512 and AVX2 accumulate each entry in the same order with fused multiply-adds
    let fused = fused_instances();
    if fused.len() < 2 {
        return;
    }
    let (m, n, k) = (37, 29, 41);
    let (a, b) = (flat(&random(m, k, 9), m), flat(&random(k, n, 10), k));
    let run = |isa| {
        let mut c = vec![0.5; m * n];
        gemm(isa, (m, n, k), 1.0, (&a, m), (&b, k), (&mut c, m));
        c
    };
    assert_eq!(run(fused[0]), run(fused[1]));
}

#[test]
fn transpose_matches_the_definition() {
    struct T<'a> {
        rows: usize,
        cols: usize,
        src: &'a [f64],
        dst: &'a mut [f64],
        ldd: usize,
    }
    impl WithKernels for T<'_> {
        type Output = ();
        fn run<K: Kernels>(self) {
            // SAFETY: the shapes below fit the slices
            unsafe {
                K::transpose(
                    self.rows,
                    self.cols,
                    self.src.as_ptr(),
                    self.rows + 1,
                    self.dst.as_mut_ptr(),
                    self.ldd,
                )
            }
        }
    }
    for isa in Isa::available() {
        // every row count 1..=130 (each remainder of the 4x4 and 8x8 tiles) against column
        // counts that leave every remainder, and a few wide ones
        let shapes = (1..=130usize).map(|r| (r, 1 + (r * 7) % 19)).chain([
            (1, 1),
            (8, 8),
            (13, 7),
            (16, 24),
            (50, 75),
            (9, 100),
        ]);
        for (rows, cols) in shapes {
            let src: Vec<f64> = (0..(rows + 1) * cols).map(|i| i as f64).collect();
            let ldd = cols + 2;
            let mut dst = vec![f64::NAN; ldd * rows];
            dispatch(
                isa,
                T {
                    rows,
                    cols,
                    src: &src,
                    dst: &mut dst,
                    ldd,
                },
            );
            for r in 0..rows {
                for i in 0..cols {
                    assert_eq!(
                        dst[i + r * ldd],
                        src[r + i * (rows + 1)],
                        "{isa:?} {rows}x{cols}"
                    );
                }
                assert!(dst[cols + r * ldd].is_nan());
            }
        }
    }
}

/// The generic FMA arithmetic written out as a plain loop: each entry accumulated over `p`
/// in increasing order with one fused multiply-add per term, then `C += alpha acc` fused.
fn fused_reference(
    (m, n, k): (usize, usize, usize),
    alpha: f64,
    a: &[f64],
    b: &[f64],
    c: &mut [f64],
) {
    for j in 0..n {
        for i in 0..m {
            let mut acc = 0.0f64;
            for p in 0..k {
                acc = a[i + p * m].mul_add(b[p + j * k], acc);
            }
            c[i + j * m] = alpha.mul_add(acc, c[i + j * m]);
        }
    }
}

// Reference: the plain loop above (independent of the register blocks). Every row count
// 1..=130 (each remainder of the 24-, 8- and 4-row blocks, and the masked rows), against
// column counts that leave each remainder of the 8-, 6- and 4-column blocks: the fused
// instances equal it bit for bit, the baseline (two roundings a term) within 1e-13 relative.
#[test]
fn every_instance_against_the_plain_loop_at_sizes_1_to_130() {
    for isa in Isa::available() {
        for m in 1..=130usize {
            let (n, k) = (1 + (m * 7) % 15, 1 + (m * 13) % 37);
            let (a, b) = (flat(&random(m, k, 11), m), flat(&random(k, n, 12), k));
            let c0 = flat(&random(m, n, 13), m);
            let mut want = c0.clone();
            fused_reference((m, n, k), -0.9, &a, &b, &mut want);
            let mut got = c0.clone();
            gemm(isa, (m, n, k), -0.9, (&a, m), (&b, k), (&mut got, m));
            if isa == Isa::Baseline {
                let e = got
                    .iter()
                    .zip(&want)
                    .map(|(g, w)| (g - w).abs() / w.abs().max(1.0))
                    .fold(0.0f64, f64::max);
                assert!(e < 1e-13, "{isa:?} {m}x{n}x{k}: {e:e}");
            } else {
                assert_eq!(got, want, "{isa:?} {m}x{n}x{k}");
            }
        }
    }
}

// Reference: the generic bodies at a 4x4 block with fused multiply-adds in software (no
// target features: `f64::mul_add`), the arithmetic every fused instance documents (each
// entry summed over `p` in increasing order with one rounding a term, the same panel solve
// and diagonal blocks). At every size 1..=130, so every remainder of the 24-, 8- and 4-row
// blocks and of the 8-, 6- and 4-column blocks, each fused instance's rank-k update,
// triangular product and Cholesky factorization (in the square-root stage's two calls,
// columns 0..m and then the rest) equal it bit for bit on the lower triangle (above the
// diagonal the register blocks leave scratch, which differs with the block).
#[test]
fn fused_instances_equal_the_generic_fused_bodies_at_sizes_1_to_130() {
    let fused = fused_instances();
    let lower = |v: &[f64], n: usize| -> Vec<f64> {
        (0..n)
            .flat_map(|j| (j..n).map(move |i| i + j * n))
            .map(|ij| v[ij])
            .collect()
    };
    for n in 1..=130usize {
        let k = 1 + (n * 13) % 37;
        let a = flat(&random(n, k, 21), n);
        let c0 = flat(&random(n, n, 22), n);
        let mut syrk_want = c0.clone();
        // SAFETY: a is n x k, c n x n, both of leading dimension n
        unsafe {
            generic::gemm::<4, 4, true>(
                n,
                n,
                k,
                -0.7,
                a.as_ptr(),
                n,
                a.as_ptr(),
                n,
                1,
                syrk_want.as_mut_ptr(),
                n,
                true,
                false,
            )
        };
        // C = A L, L k x k lower with zeros above its diagonal
        let mut l = flat(&random(k, k, 23), k);
        for j in 0..k {
            l[j * k..j * k + j].fill(0.0);
        }
        let mut trmm_want = vec![f64::NAN; n * k];
        // SAFETY: a n x k, l k x k, c n x k
        unsafe {
            generic::trmm_right_lower::<4, 4, true>(
                n,
                k,
                a.as_ptr(),
                n,
                l.as_ptr(),
                k,
                trmm_want.as_mut_ptr(),
                n,
            )
        };
        // an SPD matrix, factored in two calls at m = n / 3
        let g = random(n, n + 2, 24);
        let mut s = &g * g.transpose();
        for i in 0..n {
            s[(i, i)] += 1.0;
        }
        let (s0, m) = (flat(&s, n), n / 3);
        let mut diag0 = vec![0.0; n];
        let mut chol_want = s0.clone();
        for (j0, j1) in [(0, m), (m, n)] {
            // SAFETY: n columns of leading dimension n, diag0 of n
            let ok = unsafe {
                generic::cholesky::<4, 4, true>(
                    chol_want.as_mut_ptr(),
                    n,
                    n,
                    j0,
                    j1,
                    &mut diag0,
                    0.0,
                )
            };
            assert_eq!(ok, Ok(()), "SPD {n}");
        }
        for &isa in &fused {
            let mut c = c0.clone();
            syrk_lower(isa, (n, k), -0.7, (&a, n), (&mut c, n));
            assert_eq!(lower(&c, n), lower(&syrk_want, n), "{isa:?} syrk {n}x{k}");
            let mut c = vec![f64::NAN; n * k];
            trmm_right_lower(isa, (n, k), (&a, n), (&l, k), (&mut c, n));
            assert_eq!(c, trmm_want, "{isa:?} trmm {n}x{k}");
            let mut c = s0.clone();
            for cols in [(0, m), (m, n)] {
                cholesky(isa, (&mut c, n), n, cols, &mut diag0, 0.0).expect("SPD");
            }
            assert_eq!(lower(&c, n), lower(&chol_want, n), "{isa:?} cholesky {n}");
        }
    }
}

/// The lower triangle of the `rows x cols` block at `(r0, c0)` of a column-major matrix.
fn lower_block(
    v: &[f64],
    ld: usize,
    (r0, c0): (usize, usize),
    (rows, cols): (usize, usize),
) -> Vec<f64> {
    (0..cols)
        .flat_map(|j| (j..rows).map(move |i| v[r0 + i + (c0 + j) * ld]))
        .collect()
}

/// [`syrk_cholesky`] with `A`'s leading dimension that of `Q` and the square-root stage's
/// pivot thresholds (`Q_11` positive, `S` above 1e-10 of its diagonal).
fn fused(
    isa: Isa,
    q: (&mut [f64], usize),
    pm: (usize, usize),
    (a, k): (&[f64], usize),
    diag0: &mut [f64],
) -> Result<(), usize> {
    let ld = q.1;
    syrk_cholesky(isa, q, pm, (a, ld, k), diag0, (0.0, 1e-10))
}

#[test]
fn syrk_cholesky_is_the_three_calls_bit_for_bit_at_sizes_1_to_130() {
    // the fused update and factorization against, on the same instance, `syrk_lower` of the
    // whole update, `cholesky` of the first m columns (with the trailing update) and the
    // Cholesky of the Schur complement copied into a matrix of its own: the square-root
    // stage's three calls before the fusion
    for isa in Isa::available() {
        for p in 1..=130usize {
            let k = 1 + (p * 7) % 53;
            let ld = p + 1;
            let a = flat(&random(p, k, 31), ld);
            let mut q0 = &random(p, p, 32) * random(p, p, 32).transpose();
            for i in 0..p {
                q0[(i, i)] += p as f64;
            }
            let q0 = flat(&q0, ld);
            let mut ms = vec![0, 1, p / 3, p - 1, p];
            ms.sort_unstable();
            ms.dedup();
            for m in ms {
                let n = p - m;
                let mut want = q0.clone();
                let mut diag0 = vec![0.0; p];
                syrk_lower(isa, (p, k), 1.0, (&a, ld), (&mut want, ld));
                cholesky(isa, (&mut want, ld), p, (0, m), &mut diag0, 0.0).expect("SPD");
                let mut s = vec![0.0; n * n];
                for j in 0..n {
                    for i in j..n {
                        s[i + j * n] = want[m + i + (m + j) * ld];
                    }
                }
                cholesky(isa, (&mut s, n.max(1)), n, (0, n), &mut diag0, 1e-10).expect("SPD");

                let mut got = q0.clone();
                fused(isa, (&mut got, ld), (p, m), (&a, k), &mut diag0).expect("SPD");
                let tag = format!("{isa:?} p {p} m {m} k {k}");
                assert_eq!(
                    lower_block(&got, ld, (0, 0), (p, m)),
                    lower_block(&want, ld, (0, 0), (p, m)),
                    "{tag}: L_11, L_21"
                );
                assert_eq!(
                    lower_block(&got, ld, (m, m), (n, n)),
                    lower_block(&s, n, (0, 0), (n, n)),
                    "{tag}: the Schur complement's factor"
                );
            }
        }
    }
}

#[test]
fn syrk_cholesky_matches_faer_and_names_the_failing_group() {
    // faer's Cholesky of Q + A A' (an independent implementation): the fused factor's lower
    // triangle is its L, whatever the split m
    for isa in Isa::available() {
        for &p in &SIZES {
            let k = SIZES[(p * 5) % 14];
            let (g, am) = (random(p, p + 2, 41), random(p, k, 42));
            let mut q = &g * g.transpose();
            for i in 0..p {
                q[(i, i)] += 1.0;
            }
            let want = (&q + &am * am.transpose())
                .llt(faer::Side::Lower)
                .expect("SPD");
            let want = want.L().to_owned();
            let a = flat(&am, p);
            let mut diag0 = vec![0.0; p];
            for m in [p / 2, p] {
                let mut got = flat(&q, p);
                fused(isa, (&mut got, p), (p, m), (&a, k), &mut diag0).expect("SPD");
                let e = max_rel(|i, j| got[i + j * p], &want, true);
                assert!(e < 1e-12, "{isa:?} syrk_cholesky {p} m {m}: {e:e}");
            }
            if p < 2 {
                continue;
            }
            // an indefinite first group fails in it; an indefinite Schur complement in it
            let m = p / 2;
            for at in [m - 1, p - 1] {
                let mut b = q.clone();
                b[(at, at)] = -1e3;
                let mut got = flat(&b, p);
                let r = fused(isa, (&mut got, p), (p, m), (&a, k), &mut diag0);
                assert_eq!(
                    r,
                    Err(at),
                    "{isa:?} syrk_cholesky {p} m {m} indefinite at {at}"
                );
            }
        }
    }
}
