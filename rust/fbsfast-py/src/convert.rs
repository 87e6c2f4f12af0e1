//! numpy ↔ core conversions and error mapping.

use fbsfast_core::constraint::Constraint;
use fbsfast_core::factor::{Method, SolveOptions};
use fbsfast_core::linalg::Info;
use fbsfast_core::stack::StackRef;
use fbsfast_core::truncation::{Count, Truncation};
use fbsfast_core::{c64, FbsError};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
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

/// A strided view of a 3-D complex array (no copy).
pub fn stack<'a>(a: &'a PyReadonlyArray3<'_, c64>) -> StackRef<'a> {
    let v = a.as_array();
    let sh = v.shape();
    let st = v.strides();
    // SAFETY: the readonly borrow keeps the array alive and unaliased by
    // writers for 'a; ndarray's pointer and element strides address exactly
    // the elements of the shape.
    unsafe { StackRef::from_raw_parts(v.as_ptr(), [sh[0], sh[1], sh[2]], [st[0], st[1], st[2]]) }
}

/// A `(n_lines, m)` array as an `(n_lines, 1, m)` stack.
pub fn stack_diag<'a>(a: &'a PyReadonlyArray2<'_, c64>) -> StackRef<'a> {
    let v = a.as_array();
    let sh = v.shape();
    let st = v.strides();
    // SAFETY: as in `stack`; the middle axis has length 1.
    unsafe { StackRef::from_raw_parts(v.as_ptr(), [sh[0], 1, sh[1]], [st[0], 0, st[1]]) }
}

/// `Bu`/`Bf` from a dense array or CSR arrays, `n` DoFs wide.
pub fn constraint(
    name: &str,
    dense: Option<PyReadonlyArray2<'_, c64>>,
    csr: Option<Csr<'_>>,
    n: usize,
) -> PyResult<Constraint> {
    let c = match (dense, csr) {
        (Some(d), None) => {
            let v = d.as_array();
            let (m, w) = (v.shape()[0], v.shape()[1]);
            let data: Vec<c64> = v.iter().copied().collect();
            Constraint::from_dense(name, m, w, &data)
        }
        (None, Some((indptr, indices, data, m, w))) => {
            let to_usize = |a: &PyReadonlyArray1<'_, i64>, what: &str| -> PyResult<Vec<usize>> {
                a.as_array()
                    .iter()
                    .map(|&i| {
                        usize::try_from(i).map_err(|_| {
                            PyValueError::new_err(format!("{name}: negative CSR {what}"))
                        })
                    })
                    .collect()
            };
            let ip = to_usize(&indptr, "indptr")?;
            let ix = to_usize(&indices, "index")?;
            let dv: Vec<c64> = data.as_array().iter().copied().collect();
            Constraint::from_csr(name, m, w, &ip, &ix, &dv)
        }
        _ => {
            return Err(PyValueError::new_err(format!(
                "{name}: give exactly one of a dense or a sparse operator"
            )))
        }
    }
    .map_err(to_py)?;
    if c.ncols() != n {
        return Err(PyValueError::new_err(format!(
            "{name} has {} columns but Y has {n} DoFs (B must be (m, {n}))",
            c.ncols()
        )));
    }
    Ok(c)
}

/// Solve options from the flat keyword arguments.
pub fn options(
    method: &str,
    rtol: f64,
    atol: f64,
    keep: Option<usize>,
    remove: Option<usize>,
    cond_limit: f64,
) -> PyResult<SolveOptions> {
    let method = match method {
        "svd" => Method::Svd,
        "lu" => Method::Lu,
        "auto" => Method::Auto { cond_limit },
        other => {
            return Err(PyValueError::new_err(format!(
                "method must be 'svd', 'lu' or 'auto', got {other:?}"
            )))
        }
    };
    let count = match (keep, remove) {
        (None, None) => Count::All,
        (Some(k), None) => Count::Keep(k),
        (None, Some(k)) => Count::Remove(k),
        _ => {
            return Err(PyValueError::new_err(
                "give at most one of rank/keep and remove",
            ))
        }
    };
    let truncation = Truncation { rtol, atol, count };
    truncation.validate().map_err(to_py)?;
    Ok(SolveOptions {
        method,
        truncation,
        singular_values: false,
    })
}

/// `(rank, cond, used, singular_values)` arrays of an [`Info`].
pub fn info_tuple<'py>(py: Python<'py>, info: Info) -> PyResult<Bound<'py, PyTuple>> {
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
    "An input holds NaN or Inf; attributes `arg`, `line`, `row`, `col` say where."
);

/// A core error as the matching Python exception.
pub fn to_py(e: FbsError) -> PyErr {
    match e {
        FbsError::NonFinite { ref arg, at, .. } => Python::attach(|py| {
            let err = NonFiniteError::new_err(e.to_string());
            let v = err.value(py);
            let _ = v.setattr("arg", arg.as_str());
            let _ = v.setattr("line", at.line);
            let _ = v.setattr("row", at.row);
            let _ = v.setattr("col", at.col);
            err
        }),
        FbsError::NoConvergence { .. } => Python::attach(|py| {
            match py
                .import("numpy.linalg")
                .and_then(|m| m.getattr("LinAlgError"))
            {
                Ok(t) => match t.cast_into::<PyType>() {
                    Ok(t) => PyErr::from_type(t, e.to_string()),
                    Err(_) => PyValueError::new_err(e.to_string()),
                },
                Err(_) => PyValueError::new_err(e.to_string()),
            }
        }),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A zero-filled output array, allocated by numpy: an output too large for
/// the machine is a Python `MemoryError` (rust-numpy's `zeros` would panic).
pub fn zeros<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    py: Python<'py>,
    shape: &[usize],
) -> PyResult<Bound<'py, numpy::PyArray<T, D>>> {
    let arr = py
        .import("numpy")?
        .call_method1("zeros", (shape.to_vec(), numpy::dtype::<T>(py)))?;
    Ok(arr.cast_into::<numpy::PyArray<T, D>>()?)
}
