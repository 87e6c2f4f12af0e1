//! Frequency-first stacks of complex matrices, `(n_lines, rows, cols)`.
//!
//! A [`StackRef`] is a strided view of someone else's memory (a numpy array,
//! a `Vec`): every stride is in elements and may be negative or zero (zero
//! along the lines broadcasts one matrix to every line). Each line is handed
//! to faer as a [`MatRef`] without copying, whatever the layout.
//!
//! Outputs are always our own C-contiguous buffers; [`LinesMut`] splits one
//! into per-line slices that parallel tasks write without locks.

use crate::error::{FbsError, Position, Result};
use faer::{c64, MatMut, MatRef};
use std::marker::PhantomData;

/// A read-only strided stack of complex matrices.
#[derive(Clone, Copy, Debug)]
pub struct StackRef<'a> {
    ptr: *const c64,
    shape: [usize; 3],
    strides: [isize; 3],
    _data: PhantomData<&'a c64>,
}

// SAFETY: a StackRef is a shared borrow of immutable complex numbers.
unsafe impl Send for StackRef<'_> {}
unsafe impl Sync for StackRef<'_> {}

impl<'a> StackRef<'a> {
    /// A C-contiguous stack over a slice.
    pub fn from_slice(data: &'a [c64], shape: [usize; 3]) -> Self {
        assert_eq!(
            data.len(),
            shape.iter().product::<usize>(),
            "slice length != shape"
        );
        let strides = [(shape[1] * shape[2]) as isize, shape[2] as isize, 1];
        Self {
            ptr: data.as_ptr(),
            shape,
            strides,
            _data: PhantomData,
        }
    }

    /// A strided view of raw memory.
    ///
    /// # Safety
    /// Every element `ptr + l*strides[0] + i*strides[1] + j*strides[2]` for
    /// indices within `shape` must be valid, aligned, initialised and not
    /// written to for the lifetime `'a`.
    pub unsafe fn from_raw_parts(ptr: *const c64, shape: [usize; 3], strides: [isize; 3]) -> Self {
        Self {
            ptr,
            shape,
            strides,
            _data: PhantomData,
        }
    }

    pub fn shape(&self) -> [usize; 3] {
        self.shape
    }
    pub fn n_lines(&self) -> usize {
        self.shape[0]
    }
    pub fn nrows(&self) -> usize {
        self.shape[1]
    }
    pub fn ncols(&self) -> usize {
        self.shape[2]
    }

    /// Line `k` as a faer matrix view (no copy).
    #[inline]
    pub fn line(&self, k: usize) -> MatRef<'a, c64> {
        assert!(k < self.shape[0]);
        // SAFETY: k is in range and the constructor's contract covers the rest.
        unsafe {
            MatRef::from_raw_parts(
                self.ptr.offset(k as isize * self.strides[0]),
                self.shape[1],
                self.shape[2],
                self.strides[1],
                self.strides[2],
            )
        }
    }

    /// One element, without bounds checks in release builds.
    #[inline(always)]
    pub fn at(&self, k: usize, i: usize, j: usize) -> c64 {
        debug_assert!(k < self.shape[0] && i < self.shape[1] && j < self.shape[2]);
        // SAFETY: indices within shape (checked by callers, debug-asserted here).
        unsafe {
            *self.ptr.offset(
                k as isize * self.strides[0]
                    + i as isize * self.strides[1]
                    + j as isize * self.strides[2],
            )
        }
    }

    /// Row `i` of line `k`.
    #[inline(always)]
    pub fn row(&self, k: usize, i: usize) -> StridedRow<'a> {
        debug_assert!(k < self.shape[0] && i < self.shape[1]);
        // SAFETY: in range (debug-asserted; callers index within shape).
        let ptr = unsafe {
            self.ptr
                .offset(k as isize * self.strides[0] + i as isize * self.strides[1])
        };
        StridedRow {
            ptr,
            len: self.shape[2],
            stride: self.strides[2],
            _data: PhantomData,
        }
    }

    /// The first non-finite element of line `k`, in row-major order.
    pub fn first_non_finite_in_line(&self, k: usize) -> Option<(usize, usize, c64)> {
        first_non_finite(self.line(k))
    }

    /// An error if line `k` holds a NaN or Inf, naming `arg` and the position.
    pub fn check_line_finite(&self, arg: &str, k: usize) -> Result<()> {
        if all_finite(self.line(k)) {
            return Ok(());
        }
        match self.first_non_finite_in_line(k) {
            None => Ok(()),
            Some((row, col, v)) => Err(FbsError::NonFinite {
                arg: arg.to_string(),
                at: Position { line: k, row, col },
                value: (v.re, v.im),
            }),
        }
    }
}

/// One row of a [`StackRef`] line.
#[derive(Clone, Copy)]
pub struct StridedRow<'a> {
    ptr: *const c64,
    len: usize,
    stride: isize,
    _data: PhantomData<&'a c64>,
}

impl<'a> StridedRow<'a> {
    /// Element `j` (bounds debug-asserted: callers pass validated indices).
    #[inline(always)]
    pub fn get(&self, j: usize) -> c64 {
        debug_assert!(j < self.len);
        // SAFETY: j < len, within the stack's shape.
        unsafe { *self.ptr.offset(j as isize * self.stride) }
    }

    /// The row as a slice when its elements are contiguous.
    #[inline]
    pub fn as_slice(&self) -> Option<&'a [c64]> {
        // SAFETY: stride 1 means `len` consecutive elements of the stack.
        (self.stride == 1).then(|| unsafe { std::slice::from_raw_parts(self.ptr, self.len) })
    }
}

/// The first non-finite element of a matrix, in row-major order.
pub fn first_non_finite(m: MatRef<'_, c64>) -> Option<(usize, usize, c64)> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            let v = m[(i, j)];
            if !(v.re.is_finite() && v.im.is_finite()) {
                return Some((i, j, v));
            }
        }
    }
    None
}

/// Whether every element of a matrix is finite (fast path, no position).
#[inline]
pub fn all_finite(m: MatRef<'_, c64>) -> bool {
    // Walk along the unit stride when there is one.
    let m = if m.row_stride().unsigned_abs() == 1 || m.ncols() <= 1 {
        m
    } else {
        m.transpose()
    };
    let (rows, cols) = m.shape();
    if rows == 0 || cols == 0 {
        return true;
    }
    if m.row_stride() == 1 {
        // SAFETY: with a unit row stride, column j is `rows` consecutive values;
        // with a column stride of `rows` as well, the whole matrix is.
        if m.col_stride() == rows as isize {
            return all_finite_slice(unsafe {
                std::slice::from_raw_parts(m.as_ptr(), rows * cols)
            });
        }
        return (0..cols).all(|j| {
            all_finite_slice(unsafe { std::slice::from_raw_parts(m.ptr_at(0, j), rows) })
        });
    }
    (0..cols).all(|j| {
        let col = m.col(j);
        let mut ok = true;
        for i in 0..rows {
            let v = col[i];
            ok &= is_finite_bits(v.re) & is_finite_bits(v.im);
        }
        ok
    })
}

/// Whether every element of a slice is finite; branch-free inner loop.
#[inline]
pub fn all_finite_slice(d: &[c64]) -> bool {
    d.chunks(512).all(|chunk| {
        chunk.iter().fold(true, |ok, v| {
            ok & is_finite_bits(v.re) & is_finite_bits(v.im)
        })
    })
}

#[inline(always)]
fn is_finite_bits(x: f64) -> bool {
    const EXP: u64 = 0x7ff0_0000_0000_0000;
    x.to_bits() & EXP != EXP
}

/// A C-contiguous output buffer split into equal per-line slices that
/// parallel tasks may write concurrently, one task per line.
pub struct LinesMut<'a, T> {
    ptr: *mut T,
    n_lines: usize,
    line_len: usize,
    _data: PhantomData<&'a mut [T]>,
}

// SAFETY: disjoint lines are handed out (see `line`), T is Send.
unsafe impl<T: Send> Send for LinesMut<'_, T> {}
unsafe impl<T: Send> Sync for LinesMut<'_, T> {}

impl<'a, T> LinesMut<'a, T> {
    pub fn new(data: &'a mut [T], n_lines: usize) -> Self {
        let line_len = data.len().checked_div(n_lines).unwrap_or(0);
        assert_eq!(
            line_len * n_lines,
            data.len(),
            "buffer is not n_lines equal lines"
        );
        Self {
            ptr: data.as_mut_ptr(),
            n_lines,
            line_len,
            _data: PhantomData,
        }
    }

    pub fn n_lines(&self) -> usize {
        self.n_lines
    }

    /// The slice of line `k`.
    ///
    /// # Safety
    /// No two live slices may belong to the same line: the parallel driver
    /// hands every line to exactly one task.
    #[inline]
    #[allow(clippy::mut_from_ref)]
    pub unsafe fn line(&self, k: usize) -> &'a mut [T] {
        assert!(k < self.n_lines);
        // SAFETY: k < n_lines (asserted above), the caller hands out each line once.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(k * self.line_len), self.line_len) }
    }
}

/// A row-major `(rows, cols)` matrix view of a line slice.
#[inline]
pub fn row_major_mut(data: &mut [c64], rows: usize, cols: usize) -> MatMut<'_, c64> {
    assert_eq!(data.len(), rows * cols);
    // SAFETY: the slice holds exactly rows*cols elements, row-major.
    unsafe { MatMut::from_raw_parts_mut(data.as_mut_ptr(), rows, cols, cols as isize, 1) }
}

/// A row-major `(rows, cols)` read-only matrix view of a slice.
#[inline]
pub fn row_major(data: &[c64], rows: usize, cols: usize) -> MatRef<'_, c64> {
    assert_eq!(data.len(), rows * cols);
    // SAFETY: as above.
    unsafe { MatRef::from_raw_parts(data.as_ptr(), rows, cols, cols as isize, 1) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_view_reads_the_right_elements() {
        // A (2, 3, 4) C-order buffer viewed transposed per line: (2, 4, 3).
        let data: Vec<c64> = (0..24).map(|k| c64::new(k as f64, -(k as f64))).collect();
        let s = unsafe { StackRef::from_raw_parts(data.as_ptr(), [2, 4, 3], [12, 1, 4]) };
        assert_eq!(s.at(1, 2, 1), data[12 + 4 + 2]);
        assert_eq!(s.line(1)[(3, 2)], data[12 + 2 * 4 + 3]);
    }

    #[test]
    fn zero_line_stride_broadcasts() {
        let data: Vec<c64> = (0..4).map(|k| c64::new(k as f64, 0.0)).collect();
        let s = unsafe { StackRef::from_raw_parts(data.as_ptr(), [5, 2, 2], [0, 2, 1]) };
        assert_eq!(s.at(4, 1, 0), c64::new(2.0, 0.0));
    }

    #[test]
    fn finds_the_first_non_finite_value() {
        let mut data = vec![c64::new(1.0, 0.0); 2 * 3 * 3];
        data[9 + 2 * 3 + 1] = c64::new(0.0, f64::NAN);
        data[9 + 2 * 3 + 2] = c64::new(f64::INFINITY, 0.0);
        let s = StackRef::from_slice(&data, [2, 3, 3]);
        assert!(s.check_line_finite("a", 0).is_ok());
        match s.check_line_finite("a", 1) {
            Err(FbsError::NonFinite { at, .. }) => assert_eq!(
                at,
                Position {
                    line: 1,
                    row: 2,
                    col: 1
                }
            ),
            other => panic!("{other:?}"),
        }
        assert!(!all_finite(s.line(1)));
        assert!(all_finite(s.line(0)));
    }
}
