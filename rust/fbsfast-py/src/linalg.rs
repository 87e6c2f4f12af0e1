//! Bindings of the batched linear algebra: the SVD and the truncated
//! pseudo-inverse of every line (eqs. 4.13, 4.25), the kernel
//! `x · pinv(C) · y` (eq. 4.12), and the truncation's count of kept
//! singular values.

use crate::convert::{self, run_detached, solved, stack, Solved};
use crate::options::Options;
use fbsfast_core::{c64, linalg};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// Thin SVD of every line; returns `(u, s, vh)` or `s`.
#[pyfunction]
#[pyo3(signature = (a, compute_uv, threads))]
pub fn svd<'py>(
    py: Python<'py>,
    a: PyReadonlyArray3<'py, c64>,
    compute_uv: bool,
    threads: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let av = stack("a", &a)?;
    let [nf, m, n] = av.shape();
    let k = m.min(n);
    let s = crate::convert::zeros::<f64, numpy::Ix2>(py, &[nf, k])?;
    let mut s_rw = s.readwrite();
    let s_buf = s_rw.as_slice_mut()?;
    if compute_uv {
        let u = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, k])?;
        let vh = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, k, n])?;
        {
            let mut u_rw = u.readwrite();
            let mut vh_rw = vh.readwrite();
            let (ub, vb) = (u_rw.as_slice_mut()?, vh_rw.as_slice_mut()?);
            run_detached(py, || linalg::svd(&av, s_buf, Some((ub, vb)), threads))?;
        }
        drop(s_rw);
        Ok(PyTuple::new(py, [u.into_any(), s.into_any(), vh.into_any()])?.into_any())
    } else {
        run_detached(py, || linalg::svd(&av, s_buf, None, threads))?;
        drop(s_rw);
        Ok(s.into_any())
    }
}

/// Truncated pseudo-inverse of every line; returns `(pinv, info)`.
#[pyfunction]
#[pyo3(signature = (a, options, return_info=false))]
pub fn pinv<'py>(
    py: Python<'py>,
    a: PyReadonlyArray3<'py, c64>,
    options: Options,
    return_info: bool,
) -> PyResult<Solved<'py>> {
    let av = stack("a", &a)?;
    let [nf, m, n] = av.shape();
    let (opts, threads) = (options.solve, options.threads);
    solved(py, [nf, n, m], return_info, |buf| {
        linalg::pinv(&av, &opts, buf, return_info, threads)
    })
}

/// `x @ pinv(C) @ y` for every line; returns `(v, info)`.
#[pyfunction]
#[pyo3(signature = (x, c, y, options, return_info=false))]
pub fn kernel<'py>(
    py: Python<'py>,
    x: PyReadonlyArray3<'py, c64>,
    c: PyReadonlyArray3<'py, c64>,
    y: PyReadonlyArray3<'py, c64>,
    options: Options,
    return_info: bool,
) -> PyResult<Solved<'py>> {
    let (xv, cv, yv) = (stack("x", &x)?, stack("C", &c)?, stack("y", &y)?);
    let (opts, threads) = (options.solve, options.threads);
    let shape = [cv.n_lines(), xv.nrows(), yv.ncols()];
    solved(py, shape, return_info, |buf| {
        linalg::kernel(&xv, &cv, &yv, &opts, buf, return_info, threads)
    })
}

/// How many singular values per line the truncation of `options` keeps
/// (the rule of `pinv`, for singular values already at hand): `sv` is
/// `(n_lines, k)`, non-increasing per line.
#[pyfunction]
#[pyo3(signature = (sv, options))]
pub fn kept_count<'py>(
    py: Python<'py>,
    sv: PyReadonlyArray2<'py, f64>,
    options: Options,
) -> PyResult<Bound<'py, PyArray1<i64>>> {
    let s = convert::mat("singular_values", &sv)?;
    let t = options.solve.truncation;
    let kept = (0..s.nrows())
        .map(|i| {
            let row: Vec<f64> = (0..s.ncols()).map(|j| s[(i, j)]).collect();
            t.kept(&row) as i64
        })
        .collect::<Vec<_>>();
    Ok(PyArray1::from_vec(py, kept))
}
