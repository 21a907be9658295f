//! Dense kernels for the tiny matrices of substep propagation (column-major slices).
//!
//! Written by hand on purpose: a discretized continuous-time model propagates (nx+nu)-square
//! matrices through every substep (100 to 1000 per control interval), and at those sizes
//! (typically 2 to 10) faer's per-call dispatch (~50 ns) costs more than the arithmetic.
//!
//! Each product dispatches its common sizes (the square `(n+m)`-products, and the length of
//! the innermost loop up to 8) to a copy of the same loops with those sizes as constants, which
//! the compiler unrolls and vectorizes; with runtime lengths of 2 to 8 the loops ran in the
//! vectorizer's scalar remainder. The copies run the same operations in the same order, so the
//! results are the same to the bit. Pendulum derivatives (50 stages of 100 substeps): 795
//! against 1170 us per evaluation with runtime lengths; cart-pole (30 stages): 1160 against
//! 1700 us. Systems with `nx <= 6`, `nu <= 2` run a fixed-size copy of the recursion instead
//! (`model/continuous/fixed.rs`); these products serve the larger ones.

/// Evaluates `$call` with its sizes `$m, $k, $n` rebound to constants where they are common:
/// all three for the square products of 2 to 6 (`P = D'PD`, `(n+m)`-square), else the length
/// of the innermost loop, `$inner`, from 1 to 8. `$call` inlines a loop body, which the
/// compiler then specializes to those constants.
#[rustfmt::skip]
macro_rules! with_constant_sizes {
    ($call:expr, $m:ident, $k:ident, $n:ident, inner $inner:ident) => {
        match ($m == $k && $k == $n, $m, $inner) {
            (true, 2, _) => { let ($m, $k, $n) = (2, 2, 2); $call }
            (true, 3, _) => { let ($m, $k, $n) = (3, 3, 3); $call }
            (true, 4, _) => { let ($m, $k, $n) = (4, 4, 4); $call }
            (true, 5, _) => { let ($m, $k, $n) = (5, 5, 5); $call }
            (true, 6, _) => { let ($m, $k, $n) = (6, 6, 6); $call }
            (_, _, 1) => { let $inner = 1; $call }
            (_, _, 2) => { let $inner = 2; $call }
            (_, _, 3) => { let $inner = 3; $call }
            (_, _, 4) => { let $inner = 4; $call }
            (_, _, 5) => { let $inner = 5; $call }
            (_, _, 6) => { let $inner = 6; $call }
            (_, _, 7) => { let $inner = 7; $call }
            (_, _, 8) => { let $inner = 8; $call }
            _ => $call,
        }
    };
}

/// `c (m×n) = beta*c + alpha * a (m×k) * b (k×n)`.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn gemm(
    c: &mut [f64],
    a: &[f64],
    b: &[f64],
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    beta: f64,
) {
    with_constant_sizes!(gemm_body(c, a, b, m, k, n, alpha, beta), m, k, n, inner m)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_body(
    c: &mut [f64],
    a: &[f64],
    b: &[f64],
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    beta: f64,
) {
    for j in 0..n {
        let cj = &mut c[j * m..(j + 1) * m];
        if beta == 0.0 {
            cj.fill(0.0);
        } else if beta != 1.0 {
            cj.iter_mut().for_each(|v| *v *= beta);
        }
        for p in 0..k {
            let s = alpha * b[j * k + p];
            if s != 0.0 {
                let ap = &a[p * m..(p + 1) * m];
                for (ci, ai) in cj.iter_mut().zip(ap) {
                    *ci += s * ai;
                }
            }
        }
    }
}

/// `c (m×n) = beta*c + alpha * a' * b` with `a` k×m and `b` k×n.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn gemm_tn(
    c: &mut [f64],
    a: &[f64],
    b: &[f64],
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    beta: f64,
) {
    with_constant_sizes!(gemm_tn_body(c, a, b, m, k, n, alpha, beta), m, k, n, inner k)
}

#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn gemm_tn_body(
    c: &mut [f64],
    a: &[f64],
    b: &[f64],
    m: usize,
    k: usize,
    n: usize,
    alpha: f64,
    beta: f64,
) {
    for j in 0..n {
        let bj = &b[j * k..(j + 1) * k];
        for i in 0..m {
            let ai = &a[i * k..(i + 1) * k];
            let dot: f64 = ai.iter().zip(bj).map(|(x, y)| x * y).sum();
            let cij = &mut c[j * m + i];
            *cij = if beta == 0.0 {
                alpha * dot
            } else {
                beta * *cij + alpha * dot
            };
        }
    }
}

/// `y = beta*y + alpha * a' x` with `a` k×m, `x` of length k, `y` of length m.
#[inline]
pub(crate) fn gemv_t(y: &mut [f64], a: &[f64], x: &[f64], k: usize, alpha: f64, beta: f64) {
    gemm_tn(y, a, x, y.len(), k, 1, alpha, beta);
}

/// `y = beta*y + alpha * a x` with `a` m×k.
#[inline]
pub(crate) fn gemv(y: &mut [f64], a: &[f64], x: &[f64], k: usize, alpha: f64, beta: f64) {
    gemm(y, a, x, y.len(), k, 1, alpha, beta);
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference: the products written out by hand for 2x3 * 3x2.
    #[test]
    fn gemm_matches_hand_product() {
        // a = [1 3 5; 2 4 6] (col-major), b = [1 0; 0 1; 1 1]
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let b = [1.0, 0.0, 1.0, 0.0, 1.0, 1.0];
        let mut c = [0.0; 4];
        gemm(&mut c, &a, &b, 2, 3, 2, 1.0, 0.0);
        assert_eq!(c, [6.0, 8.0, 8.0, 10.0]);
        // a' (3x2) * [1;1] -> a' x with a as 2x3: y_i = sum_k a_ki
        let mut y = [0.0; 3];
        gemv_t(&mut y, &a, &[1.0, 1.0], 2, 1.0, 0.0);
        assert_eq!(y, [3.0, 7.0, 11.0]);
        let mut z = [1.0; 2];
        gemv(&mut z, &a, &[1.0, 1.0, 1.0], 3, 2.0, 1.0);
        assert_eq!(z, [19.0, 25.0]);
        let mut d = [0.0; 4];
        // a a' = [35 44; 44 56]; via gemm_tn with a' given as 3x2 = a^T stored col-major
        let at = [1.0, 3.0, 5.0, 2.0, 4.0, 6.0];
        gemm_tn(&mut d, &at, &at, 2, 3, 2, 1.0, 0.0);
        assert_eq!(d, [35.0, 44.0, 44.0, 56.0]);
    }

    // Every size class of the dispatch (square 2..6, inner length 1..8, and beyond), against
    // the plain triple loop (reference, to rounding) and against the same loops with the sizes
    // hidden from the compiler (the unspecialized code, to the bit).
    #[test]
    fn dispatched_products_match_the_triple_loop_and_the_generic_code_bitwise() {
        use std::hint::black_box as bb;
        let val = |i: usize, s: usize| {
            let v = ((i * 7 + s * 13) % 17) as f64 / 7.0 - 1.1;
            // exact zeros in b exercise the skipped terms
            if (i + s).is_multiple_of(5) {
                0.0
            } else {
                v
            }
        };
        let mut checked = 0;
        for m in 1..=9 {
            for k in 1..=9 {
                for n in [1, 2, 3, k, m, 9] {
                    for (alpha, beta) in [(1.0, 0.0), (-0.7, 1.0), (1.3, 0.5)] {
                        let a: Vec<f64> = (0..m * k).map(|i| val(i, 1)).collect();
                        let at: Vec<f64> = (0..k * m).map(|i| val(i, 2)).collect();
                        let b: Vec<f64> = (0..k * n).map(|i| val(i, 3)).collect();
                        let c0: Vec<f64> = (0..m * n).map(|i| val(i, 4)).collect();
                        let (mut c, mut g) = (c0.clone(), c0.clone());
                        gemm(&mut c, &a, &b, m, k, n, alpha, beta);
                        gemm_body(&mut g, &a, &b, bb(m), bb(k), bb(n), bb(alpha), bb(beta));
                        assert!(c.iter().zip(&g).all(|(x, y)| x.to_bits() == y.to_bits()));
                        let (mut ct, mut gt) = (c0.clone(), c0.clone());
                        gemm_tn(&mut ct, &at, &b, m, k, n, alpha, beta);
                        gemm_tn_body(&mut gt, &at, &b, bb(m), bb(k), bb(n), bb(alpha), bb(beta));
                        assert!(ct.iter().zip(&gt).all(|(x, y)| x.to_bits() == y.to_bits()));
                        for j in 0..n {
                            for i in 0..m {
                                let (mut ab, mut atb) = (0.0, 0.0);
                                for p in 0..k {
                                    ab += a[p * m + i] * b[j * k + p];
                                    atb += at[i * k + p] * b[j * k + p];
                                }
                                let old = c0[j * m + i];
                                let want = [beta * old + alpha * ab, beta * old + alpha * atb];
                                for (got, want) in [c[j * m + i], ct[j * m + i]].iter().zip(want) {
                                    assert!(
                                        (got - want).abs() <= 1e-14 * (1.0 + want.abs()),
                                        "{m}x{k}x{n}: {got} vs {want}"
                                    );
                                }
                                checked += 1;
                            }
                        }
                    }
                }
            }
        }
        assert!(checked > 5000);
    }
}
