//! Fallible workspace allocation.
//!
//! Every per-task buffer (faer matrices, dyn-stack scratch, plain vectors)
//! is allocated through these helpers before any line is computed, so that a
//! problem too large for the machine is an [`FbsError::Memory`] naming the
//! size — a Python `MemoryError` — and never an abort of the process.

use crate::error::{FbsError, Result};
use faer::dyn_stack::{MemBuffer, StackReq};
use faer::{c64, Mat};

const ZERO: c64 = c64::new(0.0, 0.0);

fn too_large(what: &str, bytes: usize) -> FbsError {
    FbsError::Memory {
        what: what.into(),
        bytes,
    }
}

/// Bytes of `n` values of `T`, saturating (a size that overflows is simply too large).
fn bytes_of<T>(n: usize) -> usize {
    n.saturating_mul(std::mem::size_of::<T>())
}

/// A zero `r × c` matrix (complex or real).
pub fn mat<T: Default>(r: usize, c: usize) -> Result<Mat<T>> {
    let n = r
        .checked_mul(c)
        .ok_or_else(|| too_large("a workspace matrix", usize::MAX))?;
    let mut m = Mat::<T>::new();
    m.try_reserve(r, c)
        .map_err(|_| too_large("a workspace matrix", bytes_of::<T>(n)))?;
    m.resize_with(r, c, |_, _| T::default());
    Ok(m)
}

/// A vector of `n` copies of `value`.
pub fn vec<T: Clone>(n: usize, value: T) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n)
        .map_err(|_| too_large("a workspace vector", bytes_of::<T>(n)))?;
    v.resize(n, value);
    Ok(v)
}

/// A zero complex vector of length `n`.
pub fn cvec(n: usize) -> Result<Vec<c64>> {
    vec(n, ZERO)
}

/// faer's scratch memory for `req`.
pub fn buffer(req: StackReq) -> Result<MemBuffer> {
    MemBuffer::try_new(req)
        .map_err(|_| too_large("the decomposition scratch", req.unaligned_bytes_required()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn too_large_is_an_error_not_an_abort() {
        assert!(matches!(
            mat::<c64>(1 << 40, 1 << 20),
            Err(FbsError::Memory { .. })
        ));
        assert!(matches!(
            mat::<f64>(usize::MAX, 2),
            Err(FbsError::Memory { .. })
        ));
        assert!(matches!(cvec(1 << 60), Err(FbsError::Memory { .. })));
        let m = mat::<c64>(3, 2).unwrap();
        assert_eq!((m.nrows(), m.ncols()), (3, 2));
        assert!(m.col(1).iter().all(|z| *z == ZERO));
    }
}
