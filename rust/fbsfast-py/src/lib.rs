//! Python bindings of fbsfast-core: `fbsfast._core`.
//!
//! Thin by design: convert numpy arrays to strided views (no copy, any
//! strides), check what the core cannot, release the GIL for the numerics,
//! and turn core errors into `ValueError` / `numpy.linalg.LinAlgError`.
//! A Rust panic becomes a `RuntimeError`, never an abort. The public,
//! documented API is the Python package `fbsfast`.

mod conditioning;
mod convert;
mod hybrid;
mod inverse;
mod options;
mod problem;
mod sweep;
mod synthesis;
mod transform;

use convert::{run_detached, solved, stack, Solved};
use fbsfast_core::{c64, linalg};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3};
use options::Options;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// Thin SVD of every line; returns `(u, s, vh)` or `s`.
#[pyfunction]
#[pyo3(signature = (a, compute_uv, threads))]
fn svd<'py>(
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
fn pinv<'py>(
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
fn kernel<'py>(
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
fn kept_count<'py>(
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

/// Logical cores available to this process.
#[pyfunction]
fn available_threads() -> usize {
    fbsfast_core::parallel::available_threads()
}

/// Whether a dense `(m, n)` operator would be applied as gathers.
#[pyfunction]
fn uses_gathers(b: PyReadonlyArray2<'_, c64>) -> PyResult<bool> {
    Ok(convert::constraint("B", &convert::Operator::Dense(b))?.is_sparse())
}

/// Test hook: panic inside the numerics, to prove a panic becomes a
/// `RuntimeError` and never aborts the interpreter.
#[pyfunction]
fn _debug_panic(py: Python<'_>) -> PyResult<()> {
    run_detached(py, || -> Result<(), fbsfast_core::FbsError> {
        fbsfast_core::parallel::for_each_line(
            8,
            2,
            || Ok(()),
            |_, line| {
                if line == 5 {
                    panic!("deliberate test panic on line {line}");
                }
                Ok(())
            },
        )
    })
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(svd, m)?)?;
    m.add_function(wrap_pyfunction!(pinv, m)?)?;
    m.add_function(wrap_pyfunction!(kernel, m)?)?;
    m.add_function(wrap_pyfunction!(kept_count, m)?)?;
    m.add_class::<problem::CouplingProblem>()?;
    m.add(
        "NonFiniteError",
        m.py().get_type::<convert::NonFiniteError>(),
    )?;
    m.add_function(wrap_pyfunction!(conditioning::symmetrise, m)?)?;
    m.add_function(wrap_pyfunction!(synthesis::modal_sum, m)?)?;
    m.add_function(wrap_pyfunction!(synthesis::mck_receptance, m)?)?;
    m.add_function(wrap_pyfunction!(conditioning::pair_gram, m)?)?;
    m.add_function(wrap_pyfunction!(conditioning::smooth, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::sweep, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::adjoints, m)?)?;
    m.add_function(wrap_pyfunction!(sweep::monte_carlo, m)?)?;
    m.add_function(wrap_pyfunction!(hybrid::semm, m)?)?;
    m.add_function(wrap_pyfunction!(transform::sandwich, m)?)?;
    m.add_function(wrap_pyfunction!(transform::rigid_idms, m)?)?;
    m.add_function(wrap_pyfunction!(inverse::identify_forces, m)?)?;
    m.add_function(wrap_pyfunction!(inverse::predict, m)?)?;
    m.add_function(wrap_pyfunction!(available_threads, m)?)?;
    m.add_function(wrap_pyfunction!(uses_gathers, m)?)?;
    m.add_function(wrap_pyfunction!(_debug_panic, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_THREADS", fbsfast_core::parallel::MAX_THREADS)?;
    Ok(())
}
