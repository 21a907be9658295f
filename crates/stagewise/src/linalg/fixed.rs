//! Products, a Cholesky factorization and solves on fixed-size column-major blocks (stack
//! arrays, the sizes as constants): the pieces of the engine's fixed-size stage kernels
//! (`engine/stage/fixed_size.rs`, which says why they are written by hand) and of the
//! interior point's fixed-size stage (`constrained/ipm/fixed.rs`). Generic over the sizes,
//! they are compiled into each caller's instance (for its instruction set where inlined); no
//! multiply-add is fused, so every instance gives the same bits.

/// Column-major fixed-size block: `a[j][i]` is entry `(i, j)`.
pub(crate) type Cols<const R: usize, const C: usize> = [[f64; R]; C];

pub(crate) fn dot<const R: usize>(a: &[f64; R], b: &[f64; R]) -> f64 {
    let mut s = 0.0;
    for i in 0..R {
        s += a[i] * b[i];
    }
    s
}

/// `a b` (R×P times P×C), column by column as combinations of `a`'s columns.
#[inline(always)]
pub(crate) fn mul<const R: usize, const P: usize, const C: usize>(
    a: &Cols<R, P>,
    b: &Cols<P, C>,
) -> Cols<R, C> {
    let mut out = [[0.0; R]; C];
    for j in 0..C {
        for p in 0..P {
            let bpj = b[j][p];
            for i in 0..R {
                out[j][i] += a[p][i] * bpj;
            }
        }
    }
    out
}

/// `c += alpha a' b` (a: P×R, b: P×C), every entry `alpha` times the dot product of two
/// columns, `sum_p a_pi b_pj` summed from zero in the order of `p` as [`dot`] does, but all
/// `R` sums of a column at once over `a` transposed (vectors along `i`; dot products one by
/// one leave the vector units idle): the same bits, the 12x4 sweep 115-117 -> 95-97 us
/// (`stagewise bench --threads 1`, AVX2; the 114-run `solve --json --no-timings` set
/// byte-identical).
#[inline(always)]
pub(crate) fn add_tn<const P: usize, const R: usize, const C: usize>(
    c: &mut Cols<R, C>,
    a: &Cols<P, R>,
    b: &Cols<P, C>,
    alpha: f64,
) {
    let mut at = [[0.0; R]; P];
    for (i, ai) in a.iter().enumerate() {
        for p in 0..P {
            at[p][i] = ai[p];
        }
    }
    for j in 0..C {
        let mut sum = [0.0; R];
        for p in 0..P {
            let bpj = b[j][p];
            for i in 0..R {
                sum[i] += at[p][i] * bpj;
            }
        }
        for i in 0..R {
            c[j][i] += alpha * sum[i];
        }
    }
}

pub(crate) fn add<const R: usize, const C: usize>(c: &mut Cols<R, C>, a: &Cols<R, C>) {
    for j in 0..C {
        for i in 0..R {
            c[j][i] += a[j][i];
        }
    }
}

pub(crate) fn symmetrize<const R: usize>(a: &mut Cols<R, R>) {
    // as the general stage: the lower triangle copied onto the upper one
    for j in 1..R {
        for i in 0..j {
            a[j][i] = a[i][j];
        }
    }
}

/// Lower Cholesky factor `L` (`l[j][i] = L(i, j)`) of the lower triangle of `a`; `None` if
/// `a` is not numerically positive definite.
pub(crate) fn cholesky<const M: usize>(a: &Cols<M, M>) -> Option<Cols<M, M>> {
    let mut l = [[0.0; M]; M];
    for j in 0..M {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[k][j] * l[k][j];
        }
        if !(d > 0.0) || !d.is_finite() {
            return None;
        }
        let djj = d.sqrt();
        l[j][j] = djj;
        for i in (j + 1)..M {
            let mut s = a[j][i];
            for k in 0..j {
                s -= l[k][i] * l[k][j];
            }
            l[j][i] = s / djj;
        }
    }
    Some(l)
}

/// `-(L L')^{-1} b` by forward and back substitution.
pub(crate) fn solve_neg<const M: usize>(l: &Cols<M, M>, b: &[f64; M]) -> [f64; M] {
    let mut y = [0.0; M];
    for i in 0..M {
        let mut s = b[i];
        for k in 0..i {
            s -= l[k][i] * y[k];
        }
        y[i] = s / l[i][i];
    }
    for i in (0..M).rev() {
        let mut s = y[i];
        for k in (i + 1)..M {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    for v in &mut y {
        *v = -*v;
    }
    y
}
