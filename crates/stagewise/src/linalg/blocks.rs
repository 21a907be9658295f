//! One buffer holding a fixed list of column-major blocks: the storage behind
//! [`super::StageDerivatives`], [`super::DynamicsHessian`] and [`super::TerminalDerivatives`],
//! and ([`MatStack`]) behind the solver's value Hessians and gains.
//!
//! Written by hand rather than as one faer matrix per block because a faer matrix pads every
//! column to 64 bytes and is its own allocation: the seven derivative blocks of a 4x1 stage
//! took about 1.5 KB for 46 numbers, and clearing and checking them took 19 fills and 19
//! column scans (about 60 ns of the 100 ns per stage of the benchmark LQR's derivatives). In
//! one buffer a clear is one fill and a finiteness check one pass. Columns of fewer than 8
//! rows are packed tightly; larger ones are padded to a multiple of 8 entries and start on a
//! 64-byte boundary, as faer's do, so that SIMD loads of a column do not split cache lines. The
//! padding is zero and never reachable through the views, so it stays zero and a check of
//! the whole buffer is a check of the blocks.

use faer::{MatMut, MatRef};

/// `x` rounded up to a multiple of `m`, saturating.
fn round_up(x: u128, m: u128) -> u128 {
    x.div_ceil(m).saturating_mul(m)
}

/// Column stride of a block with `nrows` rows: tight below 8 rows, else a multiple of 8.
fn block_stride(nrows: u128) -> u128 {
    if nrows < 8 {
        nrows
    } else {
        round_up(nrows, 8)
    }
}

/// Where a block with column stride `stride` starts at or after entry `offset`: on a 64-byte
/// boundary (a multiple of 8 entries from an aligned base) when its columns are padded.
fn block_start(offset: u128, stride: u128) -> u128 {
    if stride >= 8 {
        round_up(offset, 8)
    } else {
        offset
    }
}

/// The layout of blocks of `shapes` (rows, columns) in one buffer: each block's column
/// stride and offset, and the end of the last block, in entries. The one layout behind the
/// allocation ([`BlockBuffer::zeros`]) and its size ([`buffer_bytes`], which the solver's
/// memory estimate adds up); in `u128`, saturating, so that sizes beyond the address space
/// give a huge size rather than an overflow.
fn layout<const K: usize>(shapes: [(usize, usize); K]) -> ([(u128, u128); K], u128) {
    let mut at = [(0u128, 0u128); K];
    let mut end = 0u128;
    for (a, &(r, c)) in at.iter_mut().zip(&shapes) {
        let stride = block_stride(r as u128);
        let off = block_start(end, stride);
        *a = (stride, off);
        end = off.saturating_add(stride.saturating_mul(c as u128));
    }
    (at, end)
}

/// Bytes of the buffer [`BlockBuffer::zeros`] allocates for `shapes` (with the 7 spare
/// entries of its alignment).
pub(crate) fn buffer_bytes<const K: usize>(shapes: [(usize, usize); K]) -> u128 {
    layout(shapes).1.saturating_add(7).saturating_mul(8)
}

/// `(column stride, entries from one matrix to the next)` of a [`MatStack`] of
/// `rows`×`cols` matrices.
fn stack_layout(rows: usize, cols: usize) -> (u128, u128) {
    let stride = block_stride(rows as u128);
    (
        stride,
        block_start(stride.saturating_mul(cols as u128), stride),
    )
}

/// A zeroed buffer of `len` entries from a 64-byte aligned offset, and that offset (7 spare
/// entries make room for it).
fn aligned_zeros(len: usize) -> (Vec<f64>, usize) {
    let buf = vec![0.0; len + 7];
    let base = (buf.as_ptr() as usize / 8).wrapping_neg() % 8;
    (buf, base)
}

/// A size of a buffer that is being allocated (so it fits the address space).
fn entries(n: u128) -> usize {
    usize::try_from(n).unwrap_or(usize::MAX)
}

/// `K` blocks of given shapes in one zero-initialized buffer.
pub(crate) struct BlockBuffer<const K: usize> {
    /// the blocks start at `buf[base]`, 64-byte aligned
    buf: Vec<f64>,
    base: usize,
    /// offset of each block from `base`
    off: [usize; K],
    /// offset of the end of the last block from `base`
    end: usize,
    /// `(rows, columns, column stride)` of each block
    shape: [(usize, usize, usize); K],
}

impl<const K: usize> BlockBuffer<K> {
    /// Zeroed blocks of the given `(rows, columns)`.
    pub(crate) fn zeros(shapes: [(usize, usize); K]) -> Self {
        let (at, end) = layout(shapes);
        let off = at.map(|(_, o)| entries(o));
        let mut shape = [(0, 0, 0); K];
        for ((s, &(r, c)), (stride, _)) in shape.iter_mut().zip(&shapes).zip(at) {
            *s = (r, c, entries(stride));
        }
        let end = entries(end);
        let (buf, base) = aligned_zeros(end);
        Self {
            buf,
            base,
            off,
            end,
            shape,
        }
    }

    /// All blocks and the padding between them.
    #[inline]
    pub(crate) fn data(&self) -> &[f64] {
        &self.buf[self.base..self.base + self.end]
    }

    /// The storage of block `i` (`stride * columns` entries).
    #[inline]
    fn storage(&self, i: usize) -> &[f64] {
        let (_, c, stride) = self.shape[i];
        let start = self.base + self.off[i];
        &self.buf[start..start + stride * c]
    }

    /// Block `i` as a matrix view.
    #[inline]
    pub(crate) fn mat(&self, i: usize) -> MatRef<'_, f64> {
        self.cols(i).mat()
    }

    /// Block `i` as its storage.
    #[inline]
    pub(crate) fn cols(&self, i: usize) -> ColsRef<'_> {
        let (rows, cols, stride) = self.shape[i];
        ColsRef {
            data: self.storage(i),
            rows,
            cols,
            stride,
        }
    }

    /// Block `i`, a single column, as a slice.
    #[inline]
    pub(crate) fn vec(&self, i: usize) -> &[f64] {
        self.cols(i).col(0)
    }

    /// Every block's storage, mutably and at once, in order.
    #[inline]
    pub(crate) fn parts_mut(&mut self) -> [ColsMut<'_>; K] {
        let (off, end, shape) = (self.off, self.end, self.shape);
        let mut rest = &mut self.buf[self.base..self.base + end];
        let mut at = 0;
        core::array::from_fn(|i| {
            let (_, tail) = core::mem::take(&mut rest).split_at_mut(off[i] - at);
            let (r, c, stride) = shape[i];
            let (block, tail) = tail.split_at_mut(stride * c);
            rest = tail;
            at = off[i] + stride * c;
            ColsMut {
                data: block,
                rows: r,
                cols: c,
                stride,
            }
        })
    }

    /// Sets every entry to zero.
    #[inline]
    pub(crate) fn clear(&mut self) {
        let (a, b) = (self.base, self.base + self.end);
        self.buf[a..b].fill(0.0);
    }

    /// The name of the first block (in order) with a non-finite entry: one pass over the
    /// buffer, the blocks searched only when it fails.
    pub(crate) fn first_non_finite(&self, names: [&'static str; K]) -> Option<&'static str> {
        if crate::linalg::slice_bits(self.data()) & crate::linalg::SIGN == 0 {
            return None;
        }
        (0..K).find_map(|i| {
            (crate::linalg::slice_bits(self.storage(i)) & crate::linalg::SIGN != 0)
                .then_some(names[i])
        })
    }
}

impl<const K: usize> Clone for BlockBuffer<K> {
    fn clone(&self) -> Self {
        // a new buffer has its own alignment offset
        let mut out = Self::zeros(self.shape.map(|(r, c, _)| (r, c)));
        let (a, b) = (out.base, out.base + out.end);
        out.buf[a..b].copy_from_slice(self.data());
        out
    }
}

impl<const K: usize> PartialEq for BlockBuffer<K> {
    fn eq(&self, other: &Self) -> bool {
        // same shapes: same layout, and the padding is zero in both
        self.shape == other.shape && self.data() == other.data()
    }
}

/// `count` matrices of one shape in one buffer, each laid out as a block of [`BlockBuffer`]:
/// the engine's value Hessians `S_t` and gains `K_t`. One allocation instead of one faer
/// matrix per stage (whose columns are padded to 64 bytes: a 1x4 gain took 256 bytes).
pub(crate) struct MatStack {
    buf: Vec<f64>,
    base: usize,
    rows: usize,
    cols: usize,
    stride: usize,
    /// entries from one matrix to the next
    step: usize,
}

impl MatStack {
    /// `count` zero matrices of `rows`×`cols`.
    pub(crate) fn zeros(count: usize, rows: usize, cols: usize) -> Self {
        let (stride, step) = stack_layout(rows, cols);
        let (stride, step) = (entries(stride), entries(step));
        let (buf, base) = aligned_zeros(count * step);
        Self {
            buf,
            base,
            rows,
            cols,
            stride,
            step,
        }
    }

    /// Bytes [`zeros`](Self::zeros) allocates for `count` matrices of `rows`×`cols`.
    pub(crate) fn allocated_bytes(count: usize, rows: usize, cols: usize) -> u128 {
        let (_, step) = stack_layout(rows, cols);
        (count as u128)
            .saturating_mul(step)
            .saturating_add(7)
            .saturating_mul(8)
    }

    /// Every entry zero again (as [`zeros`](Self::zeros) made them).
    pub(crate) fn clear(&mut self) {
        self.buf.fill(0.0);
    }

    /// Matrix `t` takes the values of matrix `t + 1` for `t < count - 1` (one copy: the
    /// matrices lie at a fixed step).
    pub(crate) fn shift_down(&mut self, count: usize) {
        let (from, to) = (self.base + self.step, self.base + (count - 1) * self.step);
        self.buf
            .copy_within(from..to + self.stride * self.cols, self.base);
    }

    #[inline]
    fn range(&self, t: usize) -> core::ops::Range<usize> {
        let start = self.base + t * self.step;
        start..start + self.stride * self.cols
    }

    /// Matrix `t`.
    #[inline]
    pub(crate) fn get(&self, t: usize) -> MatRef<'_, f64> {
        self.cols(t).mat()
    }

    /// Matrix `t`, mutably.
    #[inline]
    pub(crate) fn get_mut(&mut self, t: usize) -> MatMut<'_, f64> {
        self.cols_mut(t).mat()
    }

    /// Matrix `t` as its storage.
    #[inline]
    fn cols(&self, t: usize) -> ColsRef<'_> {
        ColsRef {
            data: &self.buf[self.range(t)],
            rows: self.rows,
            cols: self.cols,
            stride: self.stride,
        }
    }

    /// Matrix `t` mutably and matrix `t + 1`, as their storage.
    #[inline]
    pub(crate) fn split_next_cols(&mut self, t: usize) -> (ColsMut<'_>, ColsRef<'_>) {
        let (a, b) = (self.range(t), self.range(t + 1));
        let (lo, hi) = self.buf.split_at_mut(b.start);
        let (rows, cols, stride) = (self.rows, self.cols, self.stride);
        (
            ColsMut {
                data: &mut lo[a],
                rows,
                cols,
                stride,
            },
            ColsRef {
                data: &hi[..b.len()],
                rows,
                cols,
                stride,
            },
        )
    }

    /// Matrix `t` mutably, as its storage.
    #[inline]
    pub(crate) fn cols_mut(&mut self, t: usize) -> ColsMut<'_> {
        let r = self.range(t);
        ColsMut {
            data: &mut self.buf[r],
            rows: self.rows,
            cols: self.cols,
            stride: self.stride,
        }
    }

    /// Column `j` of matrix `t`.
    #[inline]
    pub(crate) fn col(&self, t: usize, j: usize) -> &[f64] {
        self.cols(t).col(j)
    }
}

/// A column-major block as its storage (column `j` at `data[j * stride..][..rows]`), for the
/// fixed-size kernels, which take columns by plain slicing: taking them from a faer view
/// checks its layout per column (4x1 sweep: 11.5 against 12.3 us).
#[derive(Clone, Copy)]
pub(crate) struct ColsRef<'a> {
    data: &'a [f64],
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    stride: usize,
}

impl<'a> ColsRef<'a> {
    /// Column `j`.
    #[inline(always)]
    pub(crate) fn col(&self, j: usize) -> &'a [f64] {
        &self.data[j * self.stride..j * self.stride + self.rows]
    }

    /// As a matrix view.
    #[inline]
    pub(crate) fn mat(self) -> MatRef<'a, f64> {
        MatRef::from_column_major_slice_with_stride(self.data, self.rows, self.cols, self.stride)
    }
}

/// [`ColsRef`], mutable.
pub(crate) struct ColsMut<'a> {
    data: &'a mut [f64],
    pub(crate) rows: usize,
    pub(crate) cols: usize,
    stride: usize,
}

impl<'a> ColsMut<'a> {
    /// `rows`×`cols` column-major in `data`, column `j` at `data[j * stride..]`.
    ///
    /// # Panics
    /// If `data` is shorter than the last column's end.
    pub(crate) fn new(data: &'a mut [f64], rows: usize, cols: usize, stride: usize) -> Self {
        assert!(stride >= rows && (cols == 0 || (cols - 1) * stride + rows <= data.len()));
        Self {
            data,
            rows,
            cols,
            stride,
        }
    }

    /// Column `j`.
    #[inline(always)]
    pub(crate) fn col_mut(&mut self, j: usize) -> &mut [f64] {
        &mut self.data[j * self.stride..j * self.stride + self.rows]
    }

    /// A shorter borrow.
    #[inline]
    pub(crate) fn rb(&mut self) -> ColsMut<'_> {
        ColsMut {
            data: self.data,
            rows: self.rows,
            cols: self.cols,
            stride: self.stride,
        }
    }

    /// As a matrix view.
    #[inline(always)]
    pub(crate) fn mat(self) -> MatMut<'a, f64> {
        MatMut::from_column_major_slice_with_stride_mut(
            self.data,
            self.rows,
            self.cols,
            self.stride,
        )
    }

    /// As a slice (a single-column block).
    #[inline(always)]
    pub(crate) fn vec(self) -> &'a mut [f64] {
        &mut self.data[..self.rows]
    }
}
