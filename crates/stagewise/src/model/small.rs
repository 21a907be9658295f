//! Dense kernels for the tiny matrices of substep propagation (column-major slices).
//!
//! Written by hand on purpose: a discretized continuous-time model propagates (nx+nu)-square
//! matrices through every substep (100 to 1000 per control interval), and at those sizes
//! (typically 2 to 10) faer's per-call dispatch (~50 ns) costs more than the arithmetic.

/// `c (m×n) = beta*c + alpha * a (m×k) * b (k×n)`.
#[allow(clippy::too_many_arguments)]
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
pub(crate) fn gemv_t(y: &mut [f64], a: &[f64], x: &[f64], k: usize, alpha: f64, beta: f64) {
    gemm_tn(y, a, x, y.len(), k, 1, alpha, beta);
}

/// `y = beta*y + alpha * a x` with `a` m×k.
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
}
