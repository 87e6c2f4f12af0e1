//! Binding of the poly-reference LSCF (PolyMAX): `fbsfast._core.lscf`, and
//! its companion eigenvalue step `fbsfast._core.eigenvalues` (benchmark 22's floor).
//!
//! The settings cross as one typed object, `fbsfast.ema.LscfOptions`
//! (validated and resolved on the Python side), read here by attribute once;
//! the core re-checks what depends on the data (the lines the order needs,
//! the frequencies, NaN/Inf FRFs), so a direct `_core` caller gets the same
//! errors.

use crate::convert::{mat, run_detached, stack, values};
use crate::options::option_attr;
use fbsfast_core::c64;
use fbsfast_core::ema::{
    eigenvalues as core_eigenvalues, lscf as core_lscf, LscfParams, LscfPoles,
};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The settings of one estimation and the threads.
pub struct LscfOptions {
    max_order: usize,
    threads: usize,
}

impl<'a, 'py> FromPyObject<'a, 'py> for LscfOptions {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let get = |name: &str| option_attr(&obj, name, "fbsfast.ema.LscfOptions");
        let max_order: usize = get("max_order")?.extract()?;
        let threads: usize = get("resolved_threads")?.extract()?;
        if threads == 0 {
            return Err(PyValueError::new_err(
                "threads must be a positive integer, got 0",
            ));
        }
        Ok(LscfOptions { max_order, threads })
    }
}

type Out<'py> = (
    f64,
    Bound<'py, PyArray1<i64>>,
    Bound<'py, PyArray1<c64>>,
    Bound<'py, PyArray2<c64>>,
    Bound<'py, PyArray1<i64>>,
);

/// Poles of every model order `1..=max_order` of `frf` `(n_lines, n_outputs,
/// n_inputs)` at `omega` (rad/s): `(dt, order, poles, participation,
/// dropped)` — see `fbsfast_core::ema::lscf`.
#[pyfunction]
#[pyo3(signature = (frf, omega, options))]
pub fn lscf<'py>(
    py: Python<'py>,
    frf: PyReadonlyArray3<'py, c64>,
    omega: PyReadonlyArray1<'py, f64>,
    options: LscfOptions,
) -> PyResult<Out<'py>> {
    let h = stack("frf", &frf)?;
    let w = values("omega", &omega)?;
    let params = LscfParams {
        max_order: options.max_order,
    };
    let r: LscfPoles = run_detached(py, || core_lscf(h, &w, &params, options.threads))?;
    let n = r.poles.len();
    let order = PyArray1::from_vec(py, r.order.iter().map(|&o| o as i64).collect());
    let poles = PyArray1::from_vec(py, r.poles);
    let part = PyArray1::from_vec(py, r.participation).reshape([n, r.n_inputs])?;
    let dropped = PyArray1::from_vec(py, r.dropped.iter().map(|&d| d as i64).collect());
    Ok((r.dt, order, poles, part, dropped))
}

/// The eigenvalues of the real square matrix `a` by the companion step of
/// `lscf` (`fbsfast_core::ema::eigenvalues`), in no particular order.
#[pyfunction]
#[pyo3(signature = (a,))]
pub fn eigenvalues<'py>(
    py: Python<'py>,
    a: PyReadonlyArray2<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<c64>>> {
    let m = mat("a", &a)?;
    if m.nrows() != m.ncols() || m.nrows() == 0 {
        return Err(PyValueError::new_err(format!(
            "a must be a non-empty square matrix, got {} x {}",
            m.nrows(),
            m.ncols()
        )));
    }
    if !m.col_iter().all(|c| c.iter().all(|v| v.is_finite())) {
        return Err(PyValueError::new_err("a is not finite"));
    }
    let s = run_detached(py, || {
        core_eigenvalues(m).ok_or_else(|| {
            fbsfast_core::FbsError::invalid("a", "the QR iteration did not converge")
        })
    })?;
    Ok(PyArray1::from_vec(py, s))
}
