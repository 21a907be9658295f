//! The crate's dense linear algebra, in one place, by the sizes it serves:
//!
//! - this file: zero-padded faer matrices ([`zeros`], [`from_fn`]), column slices, and the
//!   branch-free finite test of a buffer;
//! - [`kernels`]: the square-root stage's products, rank-k update, Cholesky and transpose,
//!   written for the panel sizes of the Riccati recursion (AVX-512 intrinsics, AVX2 and
//!   baseline instances chosen at run time);
//! - `factor.rs`: `Q_uu`'s factorizations and inverse, and faer's products behind a size
//!   switch (`mm`);
//! - `small.rs`: the products of the tiny matrices of substep propagation;
//! - `fixed.rs`: products, Cholesky and solves on fixed-size stack blocks (the fixed-size
//!   stages of the engine and of the interior point);
//! - `blocks.rs`: the per-stage block buffers (`BlockBuffer`, `MatStack`) the model's
//!   derivatives and the engine's value Hessians and gains live in.
//!
//! It imports nothing of the crate: the model, the engine and the stages all build on it.

pub(crate) mod blocks;
pub(crate) mod factor;
pub(crate) mod fixed;
pub mod kernels;
pub(crate) mod small;

use faer::{Mat, MatMut, MatRef};

/// The exponent bits of an IEEE double: all ones exactly for ±inf and NaN.
const EXPONENT: u64 = 0x7ff0_0000_0000_0000;

/// An `nrows`×`ncols` zero matrix whose column padding is zero as well.
///
/// faer allocates each column with room up to a multiple of the SIMD width and leaves that
/// padding uninitialized (`Mat::zeros` and `Clone` write the `nrows` entries only). Its
/// matrix-product kernels load whole registers of each column of the left operand, padding
/// included, and discard the extra lanes; when the padding holds leftovers of earlier
/// allocations that read as subnormal doubles (pointers and small integers do), every such lane
/// costs a floating-point assist. Measured: a 50x50 product whose left operand has subnormals
/// in its padding, 85 against 3.8 us (the right operand and the destination are not affected);
/// the backward pass of the benchmark LQR 50x25 (one stage in cache), 28 us per stage with zero
/// padding, 62-123 us after other solvers had used and freed the memory. Every faer matrix the
/// solver allocates is made here (the per-stage blocks live in zeroed buffers of their own,
/// whose padding is never written); a model that multiplies its own matrices with faer should
/// make them here too (or with [`from_fn`]).
///
/// Written here because faer has no constructor that initializes the padding: the matrix is
/// allocated with the padded row count, zeroed whole, and truncated to `nrows` rows (truncation
/// keeps the allocation and its contents).
pub fn zeros(nrows: usize, ncols: usize) -> Mat<f64> {
    let m = Mat::<f64>::zeros(nrows, ncols);
    let stride = m.col_stride().unsigned_abs();
    if ncols == 0 || stride <= nrows {
        return m;
    }
    let mut padded = Mat::<f64>::zeros(stride, ncols);
    padded.truncate(nrows, ncols);
    padded
}

/// [`zeros`] with entry `(i, j)` set to `f(i, j)`: faer's `Mat::from_fn` with zero padding.
pub fn from_fn(nrows: usize, ncols: usize, mut f: impl FnMut(usize, usize) -> f64) -> Mat<f64> {
    let mut m = zeros(nrows, ncols);
    for j in 0..ncols {
        for (i, x) in m.col_as_slice_mut(j).iter_mut().enumerate() {
            *x = f(i, j);
        }
    }
    m
}

/// Column `j` of a view with unit row stride (every matrix and block of this crate) as a
/// slice; the read-only twin of [`col_slice_mut`].
#[inline]
pub(crate) fn col_slice(m: MatRef<'_, f64>, j: usize) -> &[f64] {
    m.col(j)
        .try_as_col_major()
        .expect("a column-major view")
        .as_slice()
}

/// Column `j` of a mutable view with unit row stride (every matrix and block of this crate,
/// e.g. those of [`StageDerivativesMut`](crate::model::StageDerivativesMut)) as a slice, for models that write whole columns.
///
/// # Panics
/// If the view's rows are not contiguous (a transposed view).
#[inline]
pub fn col_slice_mut<'a>(m: &'a mut MatMut<'_, f64>, j: usize) -> &'a mut [f64] {
    use faer::reborrow::ReborrowMut;
    m.rb_mut()
        .col_mut(j)
        .try_as_col_major_mut()
        .expect("a column-major view")
        .as_slice_mut()
}

/// `dst = src` column by column (views of one shape with contiguous columns). faer's
/// `copy_from` dispatches on the shape at every call, about 200 instructions for the 3x3 and
/// 2x3 blocks of a small stage (callgrind, the interior-point sweep on `unicycle-obstacles`),
/// more than the copy itself.
#[inline]
pub(crate) fn copy_cols(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    debug_assert_eq!((dst.nrows(), dst.ncols()), (src.nrows(), src.ncols()));
    for j in 0..src.ncols() {
        col_slice_mut(&mut dst, j).copy_from_slice(col_slice(src, j));
    }
}

/// `dst += src` column by column (the twin of [`copy_cols`]).
#[inline]
pub(crate) fn add_cols(mut dst: MatMut<'_, f64>, src: MatRef<'_, f64>) {
    debug_assert_eq!((dst.nrows(), dst.ncols()), (src.nrows(), src.ncols()));
    for j in 0..src.ncols() {
        for (d, s) in col_slice_mut(&mut dst, j).iter_mut().zip(col_slice(src, j)) {
            *d += s;
        }
    }
}

/// The sign bit of an IEEE double.
pub(crate) const SIGN: u64 = 1 << 63;

/// An OR over the entries of `v` whose sign bit is set iff some entry is not finite: for each
/// entry the exponent field plus one unit carries into the sign bit only when the field is
/// all ones. Integer masks and additions only (no floating-point arithmetic, which subnormal
/// entries would slow down) and no branch. Measured per stage against a max over the
/// exponent fields with a check after each block: 48 -> 29 ns at 4x1, 214 -> 145 ns at 12x4,
/// 5.4 -> 4.6 us at 100x50 (a hand four-lane version was slower).
pub(crate) fn slice_bits(v: &[f64]) -> u64 {
    v.iter()
        .fold(0, |acc, x| acc | ((x.to_bits() & EXPONENT) + (1 << 52)))
}

/// [`slice_bits`] over every column of `m`.
fn mat_bits(m: &Mat<f64>) -> u64 {
    (0..m.ncols()).fold(0, |acc, j| acc | slice_bits(m.col_as_slice(j)))
}

/// Whether every entry of `v` is finite.
pub(crate) fn all_finite_slice(v: &[f64]) -> bool {
    slice_bits(v) & SIGN == 0
}

/// Whether every entry of `m` is finite.
pub(crate) fn all_finite(m: &Mat<f64>) -> bool {
    mat_bits(m) & SIGN == 0
}

/// The tests' deterministic pseudo-random entries in [-1, 1) (a linear congruential
/// sequence from `seed`), one per call.
#[cfg(test)]
pub(crate) fn test_entries(seed: u64) -> impl FnMut() -> f64 {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}
