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
    transpose_into(a, &mut at);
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

/// [`add_tn`] on the lower triangle of a square `c` (`c += alpha a' b`, a: P×R, b: P×R),
/// for the products whose upper triangle is overwritten by [`symmetrize`] afterwards: column
/// `j` from the first row of its diagonal block of 4, `4 floor(j / 4)` (at R = 12, 24 of the
/// 36 blocks of 4 entries; the entries above the diagonal inside the diagonal blocks are
/// updated too, the others left as they were). Every entry it computes takes [`add_tn`]'s
/// operations in the same order, so the lower triangle has the same bits. `R` not a multiple
/// of 4, or above the kernels' largest capacity 16: [`add_tn`].
#[inline(always)]
pub(crate) fn add_tn_lower<const P: usize, const R: usize>(
    c: &mut Cols<R, R>,
    a: &Cols<P, R>,
    b: &Cols<P, R>,
    alpha: f64,
) {
    if !R.is_multiple_of(4) || R > 16 {
        return add_tn(c, a, b, alpha);
    }
    let mut at = [[0.0; R]; P];
    transpose_into(a, &mut at);
    // columns in groups of 4, each from the first row of its diagonal block, the group's
    // first row a constant
    lower_group::<P, R, 0>(c, &at, b, alpha);
    if R > 4 {
        lower_group::<P, R, 4>(c, &at, b, alpha);
    }
    if R > 8 {
        lower_group::<P, R, 8>(c, &at, b, alpha);
    }
    if R > 12 {
        lower_group::<P, R, 12>(c, &at, b, alpha);
    }
}

/// Columns `I0..I0 + 4` of [`add_tn_lower`], rows `I0..R`: one broadcast of `b_pj` serves the
/// column's whole vector of rows, whose bounds are constants (with the group's first row a
/// loop variable, the products ran in loops of runtime length; by blocks of 4 rows a column
/// the broadcast served 4 rows: the 12x4 stage's two lower products 1754 instructions,
/// against 1459 so, callgrind).
#[inline(always)]
fn lower_group<const P: usize, const R: usize, const I0: usize>(
    c: &mut Cols<R, R>,
    at: &Cols<R, P>,
    b: &Cols<P, R>,
    alpha: f64,
) {
    for j in I0..I0 + 4 {
        let mut sum = [0.0; R];
        for p in 0..P {
            let bpj = b[j][p];
            for i in I0..R {
                sum[i] += at[p][i] * bpj;
            }
        }
        for i in I0..R {
            c[j][i] += alpha * sum[i];
        }
    }
}

/// `at = a'` (a: P×R): the products' left factor, rows as vectors.
#[inline(always)]
fn transpose_into<const P: usize, const R: usize>(a: &Cols<P, R>, at: &mut Cols<R, P>) {
    for (i, ai) in a.iter().enumerate() {
        for p in 0..P {
            at[p][i] = ai[p];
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Entries in [-1, 1) from the tests' shared sequence.
    fn fill<const R: usize, const C: usize>(seed: u64) -> Cols<R, C> {
        let mut next = crate::linalg::test_entries(seed);
        std::array::from_fn(|_| std::array::from_fn(|_| next()))
    }

    /// `add_tn` and `add_tn_lower` against their definition, entry by entry
    /// `c_ij + alpha (a_i · b_j)` with the dot product summed in the order of `p` ([`dot`]),
    /// bit for bit: `add_tn` everywhere; `add_tn_lower` on and below the diagonal, with the
    /// entries above the diagonal blocks of 4 left as they were.
    fn check<const P: usize, const R: usize>(seed: u64) {
        let (a, b) = (fill::<P, R>(seed), fill::<P, R>(seed + 1));
        let c0 = fill::<R, R>(seed + 2);
        let alpha = -0.75;
        let (mut full, mut lower) = (c0, c0);
        add_tn(&mut full, &a, &b, alpha);
        add_tn_lower(&mut lower, &a, &b, alpha);
        for j in 0..R {
            for i in 0..R {
                let want = c0[j][i] + alpha * dot(&a[i], &b[j]);
                assert_eq!(
                    full[j][i].to_bits(),
                    want.to_bits(),
                    "add_tn ({i}, {j}) of {R}"
                );
                if i >= j {
                    assert_eq!(lower[j][i].to_bits(), want.to_bits(), "({i}, {j}) of {R}");
                } else if R.is_multiple_of(4) && R <= 16 && j >= i / 4 * 4 + 4 {
                    assert_eq!(
                        lower[j][i].to_bits(),
                        c0[j][i].to_bits(),
                        "({i}, {j}) of {R}"
                    );
                }
            }
        }
    }

    #[test]
    fn products_equal_their_definition_bit_for_bit() {
        check::<12, 12>(1);
        check::<4, 12>(2);
        check::<16, 16>(3);
        check::<8, 8>(4);
        check::<1, 4>(5);
        check::<2, 6>(6);
        check::<3, 3>(7);
        check::<5, 20>(8);
    }
}
