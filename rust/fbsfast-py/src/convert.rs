//! numpy ↔ core conversions and error mapping: the one place where a numpy
//! array becomes a strided view of the core.
//!
//! Every array argument of every `_core` entry goes through [`stack`],
//! [`stack_diag`] or [`mat`]: they check what the core cannot — that the
//! byte strides are whole multiples of the element size and the data is
//! aligned (a field of a structured array is neither) — so that a direct
//! `_core` caller can never make the core read between elements.

use faer::MatRef;
use fbsfast_core::constraint::Constraint;
use fbsfast_core::stack::StackRef;
use fbsfast_core::{c64, FbsError};
use numpy::{
    Element, PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray, PyReadonlyArray1,
    PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyTuple, PyType};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// A CSR operator from Python: `(indptr, indices, data, m, n)`.
pub type Csr<'py> = (
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, c64>,
    usize,
    usize,
);

/// A solved stack and, if asked for, its per-line report.
pub type Solved<'py> = (Bound<'py, PyArray3<c64>>, Option<Bound<'py, PyTuple>>);

/// A constraint operator: a dense `(m, n)` array or CSR arrays.
#[derive(FromPyObject)]
pub enum Operator<'py> {
    Dense(PyReadonlyArray2<'py, c64>),
    Csr(Csr<'py>),
}

/// The pointer and element strides of an array, after checking that every
/// byte stride is a whole number of elements and the data is aligned.
fn parts<T: Element, D: numpy::ndarray::Dimension, const N: usize>(
    name: &str,
    a: &PyReadonlyArray<'_, T, D>,
) -> PyResult<(*const T, [usize; N], [isize; N])> {
    let item = std::mem::size_of::<T>() as isize;
    let (shape, bytes) = (a.shape(), a.strides());
    debug_assert_eq!(shape.len(), N);
    let ptr = a.data() as *const T;
    let empty = shape.contains(&0);
    if !empty && !(ptr as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(PyValueError::new_err(format!(
            "{name}: the data is not aligned to its {}-byte elements; pass np.ascontiguousarray({name})",
            std::mem::size_of::<T>()
        )));
    }
    let mut sh = [0usize; N];
    let mut st = [0isize; N];
    for k in 0..N {
        sh[k] = shape[k];
        // a stride along an axis of length 0 or 1 is never used
        if shape[k] > 1 {
            if bytes[k] % item != 0 {
                let shown: Vec<String> = bytes.iter().map(|b| b.to_string()).collect();
                return Err(PyValueError::new_err(format!(
                    "{name}: byte strides ({}) are not multiples of the {item}-byte element; \
                     pass np.ascontiguousarray({name})",
                    shown.join(", ")
                )));
            }
            st[k] = bytes[k] / item;
        }
    }
    Ok((ptr, sh, st))
}

/// A strided view of a 3-D complex array (no copy).
pub fn stack<'a>(name: &str, a: &'a PyReadonlyArray3<'_, c64>) -> PyResult<StackRef<'a>> {
    let (ptr, shape, strides) = parts::<c64, _, 3>(name, a)?;
    // SAFETY: the readonly borrow keeps the array alive and unwritten for
    // 'a; the strides were checked to address whole, aligned elements
    // within the shape.
    Ok(unsafe { StackRef::from_raw_parts(ptr, shape, strides) })
}

/// A `(n_lines, m)` array as an `(n_lines, 1, m)` stack.
pub fn stack_diag<'a>(name: &str, a: &'a PyReadonlyArray2<'_, c64>) -> PyResult<StackRef<'a>> {
    let (ptr, [l, m], [sl, sm]) = parts::<c64, _, 2>(name, a)?;
    // SAFETY: as in `stack`; the middle axis has length 1.
    Ok(unsafe { StackRef::from_raw_parts(ptr, [l, 1, m], [sl, 0, sm]) })
}

/// A faer view of a 2-D array (any strides, no copy).
pub fn mat<'a, T: Element>(name: &str, a: &'a PyReadonlyArray2<'_, T>) -> PyResult<MatRef<'a, T>> {
    let (ptr, [r, c], [sr, sc]) = parts::<T, _, 2>(name, a)?;
    // SAFETY: the readonly borrow keeps the array alive and unwritten for 'a.
    Ok(unsafe { MatRef::from_raw_parts(ptr, r, c, sr, sc) })
}

/// A 1-D array's values (copied; index lists and small vectors).
pub fn values<T: Element + Copy>(name: &str, a: &PyReadonlyArray1<'_, T>) -> PyResult<Vec<T>> {
    let (ptr, [n], [s]) = parts::<T, _, 1>(name, a)?;
    // SAFETY: checked strides, the readonly borrow is held during the copy.
    Ok((0..n)
        .map(|i| unsafe { *ptr.offset(i as isize * s) })
        .collect())
}

/// A 1-D array of indices (`i64`), each `>= 0`.
pub fn indices(name: &str, a: &PyReadonlyArray1<'_, i64>) -> PyResult<Vec<usize>> {
    values(name, a)?
        .into_iter()
        .map(|i| {
            usize::try_from(i)
                .map_err(|_| PyValueError::new_err(format!("{name}: negative index {i}")))
        })
        .collect()
}

/// `Bu`/`Bf` from a dense array or CSR arrays.
pub fn constraint(name: &str, op: &Operator<'_>) -> PyResult<Constraint> {
    match op {
        Operator::Dense(d) => {
            let v = mat(name, d)?;
            let (m, w) = (v.nrows(), v.ncols());
            let data: Vec<c64> = (0..m)
                .flat_map(|i| (0..w).map(move |j| v[(i, j)]))
                .collect();
            Constraint::from_dense(name, m, w, &data)
        }
        Operator::Csr((indptr, ix, data, m, w)) => {
            let ip = indices(&format!("{name}: CSR indptr"), indptr)?;
            let ix = indices(&format!("{name}: CSR index"), ix)?;
            let dv = values(&format!("{name}: CSR data"), data)?;
            Constraint::from_csr(name, *m, *w, &ip, &ix, &dv)
        }
    }
    .map_err(to_py)
}

/// The per-line report as `(rank, cond, used, singular_values)` arrays.
pub fn info_tuple<'py>(
    py: Python<'py>,
    info: fbsfast_core::info::Info,
) -> PyResult<Bound<'py, PyTuple>> {
    let nf = info.lines.len();
    let rank = PyArray1::from_iter(py, info.lines.iter().map(|l| l.rank as i64));
    let cond = PyArray1::from_iter(py, info.lines.iter().map(|l| l.cond));
    let used = PyArray1::from_iter(py, info.lines.iter().map(|l| l.used as u8));
    let sv: Bound<'py, PyAny> = match info.singular_values {
        Some(v) => PyArray1::from_vec(py, v).reshape([nf, info.k])?.into_any(),
        None => py.None().into_bound(py),
    };
    PyTuple::new(py, [rank.into_any(), cond.into_any(), used.into_any(), sv])
}

/// A fresh `(shape)` complex output filled by `solve` without the GIL, and
/// the per-line report as a tuple when `return_info`.
pub fn solved<'py>(
    py: Python<'py>,
    shape: [usize; 3],
    return_info: bool,
    solve: impl FnOnce(&mut [c64]) -> Result<fbsfast_core::info::Info, FbsError> + Send,
) -> PyResult<Solved<'py>> {
    // (solve writes every entry of a line it succeeds on, and an error
    // drops the array: pinv, kernel and the coupling are tested for it)
    let out = allocate::<c64, numpy::Ix3>(py, &shape, "empty")?;
    let info = {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        run_detached(py, || solve(buf))?
    };
    let info = if return_info {
        Some(info_tuple(py, info)?)
    } else {
        None
    };
    Ok((out, info))
}

/// Run the numerics without the GIL; panics become `RuntimeError`.
pub fn run_detached<T: Send>(
    py: Python<'_>,
    f: impl FnOnce() -> Result<T, FbsError> + Send,
) -> PyResult<T> {
    match py.detach(|| catch_unwind(AssertUnwindSafe(f))) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(to_py(e)),
        Err(panic) => {
            let msg = panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(PyRuntimeError::new_err(format!(
                "fbsfast internal error (please report): {msg}"
            )))
        }
    }
}

pyo3::create_exception!(
    fbsfast,
    NonFiniteError,
    PyValueError,
    "An input holds NaN or Inf; attributes `arg`, `line`, `row`, `col` say where (None where unknown)."
);

/// A core error as the matching Python exception: `NonFiniteError` for a
/// NaN/Inf input, `MemoryError` for a workspace that does not fit,
/// `numpy.linalg.LinAlgError` for an SVD that did not converge, else
/// `ValueError`.
pub fn to_py(e: FbsError) -> PyErr {
    let message = e.to_string();
    match e {
        FbsError::NonFinite { arg, at, .. } => {
            non_finite(message, &arg, Some(at.line), Some(at.row), Some(at.col))
        }
        FbsError::NonFiniteValue { arg, line, .. } => non_finite(message, &arg, line, None, None),
        FbsError::Memory { .. } => PyMemoryError::new_err(message),
        FbsError::NoConvergence { .. } => Python::attach(|py| {
            match py
                .import("numpy.linalg")
                .and_then(|m| m.getattr("LinAlgError"))
            {
                Ok(t) => match t.cast_into::<PyType>() {
                    Ok(t) => PyErr::from_type(t, message),
                    Err(_) => PyValueError::new_err(message),
                },
                Err(_) => PyValueError::new_err(message),
            }
        }),
        _ => PyValueError::new_err(message),
    }
}

fn non_finite(
    message: String,
    arg: &str,
    line: Option<usize>,
    row: Option<usize>,
    col: Option<usize>,
) -> PyErr {
    Python::attach(|py| {
        let err = NonFiniteError::new_err(message);
        let v = err.value(py);
        let _ = v.setattr("arg", arg);
        let _ = v.setattr("line", line);
        let _ = v.setattr("row", row);
        let _ = v.setattr("col", col);
        err
    })
}

/// A zero-filled output array, allocated by numpy: an output too large for
/// the machine is a Python `MemoryError` (rust-numpy's `zeros` would panic).
///
/// numpy asks the kernel for transparent huge pages on large arrays. On this
/// project's 2-core VM that is 10–25 % faster for the pseudo-inverse, the
/// coupling and the symmetrisation (fewer faults and TLB misses) but 30 %
/// slower for SEMM's 3 GB outputs (huge-page faults with compaction after the
/// data generation); measured 2026-12-15, alternating builds. numpy's
/// allocation stays the one rule.
pub fn zeros<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    py: Python<'py>,
    shape: &[usize],
) -> PyResult<Bound<'py, numpy::PyArray<T, D>>> {
    allocate(py, shape, "zeros")
}

/// `numpy.zeros`, or `numpy.empty` (`how`) for an output the core writes
/// in full: no zero fill of memory numpy's allocator reuses (5 % of a
/// coupling line at m = 30, measured 2026-12-15).
fn allocate<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    py: Python<'py>,
    shape: &[usize],
    how: &str,
) -> PyResult<Bound<'py, numpy::PyArray<T, D>>> {
    let arr = py
        .import("numpy")?
        .call_method1(how, (shape.to_vec(), numpy::dtype::<T>(py)))?;
    Ok(arr.cast_into::<numpy::PyArray<T, D>>()?)
}
