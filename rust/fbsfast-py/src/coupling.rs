//! Bindings of the LM-FBS coupling and its interface diagnostics.

use crate::convert::{self, constraint, info_tuple, options, run_detached, stack, stack_diag};
use fbsfast_core::c64;
use fbsfast_core::coupling::{BlockDiag, Coupling, Flexibility};
use numpy::{PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// A coupling problem from Python, as one tuple:
/// `(ys, names, bu_dense, bu_csr, bf_dense, bf_csr, flex_full, flex_diag,
/// row_maps, col_maps)`; of each `(dense, csr)` pair one is given (`bf`
/// both None: `Bf = Bu`), `csr` being `(indptr, indices, data, m, n)`.
/// The maps (None: square blocks) give, per block and DoF, its row / column
/// in the block's stack, or -1.
#[derive(FromPyObject)]
pub struct Problem<'py>(
    Vec<PyReadonlyArray3<'py, c64>>,
    Vec<String>,
    Option<PyReadonlyArray2<'py, c64>>,
    Option<convert::Csr<'py>>,
    Option<PyReadonlyArray2<'py, c64>>,
    Option<convert::Csr<'py>>,
    Option<PyReadonlyArray3<'py, c64>>,
    Option<PyReadonlyArray2<'py, c64>>,
    Option<Vec<Vec<i64>>>,
    Option<Vec<Vec<i64>>>,
);

impl<'py> Problem<'py> {
    /// The core problem, borrowing the arrays (no copy).
    fn coupling<'a>(
        &'a mut self,
        rows: Option<Vec<usize>>,
        cols: Option<Vec<usize>>,
    ) -> PyResult<Coupling<'a>> {
        let Problem(
            ys,
            names,
            bu_dense,
            bu_csr,
            bf_dense,
            bf_csr,
            flex_full,
            flex_diag,
            row_maps,
            col_maps,
        ) = self;
        if names.len() != ys.len() {
            return Err(PyValueError::new_err("names must name every Y block"));
        }
        let blocks = ys.iter().map(stack).collect();
        let y = match (row_maps.take(), col_maps.take()) {
            (None, None) => BlockDiag::new(blocks, names.clone()),
            (Some(r), Some(c)) if r.len() == ys.len() && c.len() == ys.len() => {
                let opt = |v: Vec<Vec<i64>>| -> Vec<Vec<Option<usize>>> {
                    v.into_iter()
                        .map(|m| m.into_iter().map(|i| usize::try_from(i).ok()).collect())
                        .collect()
                };
                BlockDiag::with_maps(blocks, names.clone(), opt(r), opt(c))
            }
            _ => {
                return Err(PyValueError::new_err(
                    "row_maps and col_maps must both be given, one per block",
                ))
            }
        }
        .map_err(convert::to_py)?;
        let n = y.n_dofs();
        let bu = constraint("Bu", bu_dense.take(), bu_csr.take(), n)?;
        let bf = match (bf_dense.take(), bf_csr.take()) {
            (None, None) => bu.clone(),
            (d, c) => constraint("Bf", d, c, n)?,
        };
        let flex = match (&*flex_full, &*flex_diag) {
            (Some(f), None) => Flexibility::Full(stack(f)),
            (None, Some(d)) => Flexibility::Diagonal(stack_diag(d)),
            (None, None) => Flexibility::None,
            _ => return Err(PyValueError::new_err("interface_flexibility given twice")),
        };
        Coupling::new(y, bu, bf, flex, rows, cols).map_err(convert::to_py)
    }
}

/// LM-FBS coupling of a block-diagonal admittance; returns `(Y_C, info)`.
#[pyfunction]
#[pyo3(signature = (problem, rows, cols, method, rtol, atol, keep, remove, cond_limit, return_info, threads))]
#[allow(clippy::too_many_arguments)]
pub fn lm_fbs<'py>(
    py: Python<'py>,
    mut problem: Problem<'py>,
    rows: Option<Vec<usize>>,
    cols: Option<Vec<usize>>,
    method: &str,
    rtol: f64,
    atol: f64,
    keep: Option<usize>,
    remove: Option<usize>,
    cond_limit: f64,
    return_info: bool,
    threads: usize,
) -> PyResult<(Bound<'py, PyArray3<c64>>, Option<Bound<'py, PyTuple>>)> {
    let opts = options(method, rtol, atol, keep, remove, cond_limit)?;
    let cp = problem.coupling(rows, cols)?;
    let (p, q) = cp.out_shape();
    let out = crate::convert::zeros::<c64, numpy::Ix3>(py, &[cp.n_lines(), p, q])?;
    let info = {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        run_detached(py, || cp.run(&opts, buf, return_info, threads))?
    };
    let info = if return_info {
        Some(info_tuple(py, info)?)
    } else {
        None
    };
    Ok((out, info))
}

/// The gathered kernel blocks `(Cc, x, y, direct)`: `(nf, m, m)`,
/// `(nf, p, m)`, `(nf, m, q)`, `(nf, p, q)`, with `Y_C = direct − x Cc⁺ y`.
#[pyfunction]
#[pyo3(signature = (problem, rows, cols, threads))]
#[allow(clippy::type_complexity)]
pub fn coupling_blocks<'py>(
    py: Python<'py>,
    mut problem: Problem<'py>,
    rows: Option<Vec<usize>>,
    cols: Option<Vec<usize>>,
    threads: usize,
) -> PyResult<(
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
)> {
    let cp = problem.coupling(rows, cols)?;
    let (nf, m) = (cp.n_lines(), cp.n_constraints());
    let (p, q) = cp.out_shape();
    let c = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, m])?;
    let x = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, m])?;
    let y = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, q])?;
    let d = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?;
    {
        let (mut cw, mut xw, mut yw, mut dw) =
            (c.readwrite(), x.readwrite(), y.readwrite(), d.readwrite());
        let (cb, xb, yb, db) = (
            cw.as_slice_mut()?,
            xw.as_slice_mut()?,
            yw.as_slice_mut()?,
            dw.as_slice_mut()?,
        );
        run_detached(py, || cp.blocks(cb, xb, yb, db, threads))?;
    }
    Ok((c, x, y, d))
}

/// Singular values `(n_lines, m)` of the interface matrix `Bu Y Bfᵀ + Γ`.
#[pyfunction]
#[pyo3(signature = (problem, threads))]
pub fn interface_singular_values<'py>(
    py: Python<'py>,
    mut problem: Problem<'py>,
    threads: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    // Coupling::new wants one output and one input; any will do (nothing is
    // coupled): the first DoF that is an output, and the first that is an input
    let first = |maps: &Option<Vec<Vec<i64>>>| {
        maps.as_ref()
            .and_then(|m| m.iter().flatten().position(|&i| i >= 0))
            .unwrap_or(0)
    };
    let (row, col) = (first(&problem.8), first(&problem.9));
    let cp = problem.coupling(Some(vec![row]), Some(vec![col]))?;
    let (nf, m) = (cp.n_lines(), cp.n_constraints());
    let sv = run_detached(py, || cp.interface_singular_values(threads))?;
    Ok(numpy::PyArray1::from_vec(py, sv).reshape([nf, m])?)
}
