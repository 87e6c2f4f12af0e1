//! Bindings of the FRF synthesis kernels: modal superposition and the
//! direct solve of an MCK model.

use crate::convert::{indices, mat, run_detached, stack_diag, values};
use fbsfast_core::c64;
use fbsfast_core::direct::{Csc, Loads, Mck, Outputs};
use fbsfast_core::synthesis::{modal_sum as core_modal_sum, Shapes};
use numpy::{PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// `out[k] = L diag(d[k]) R`: `l` (p, r), `r` (r, q) both real or both complex, `d` (nf, r).
#[pyfunction]
#[pyo3(signature = (l, r, d, threads))]
pub fn modal_sum<'py>(
    py: Python<'py>,
    l: &Bound<'py, PyAny>,
    r: &Bound<'py, PyAny>,
    d: PyReadonlyArray2<'py, c64>,
    threads: usize,
) -> PyResult<Bound<'py, PyArray3<c64>>> {
    let dv = stack_diag("modal receptances", &d)?;
    let nf = dv.n_lines();
    let run = |shapes: Shapes<'_>, p: usize, q: usize| -> PyResult<Bound<'py, PyArray3<c64>>> {
        let out = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?;
        {
            let mut rw = out.readwrite();
            let buf = rw.as_slice_mut()?;
            run_detached(py, || core_modal_sum(&shapes, &dv, buf, threads))?;
        }
        Ok(out)
    };
    if let (Ok(lr), Ok(rr)) = (
        l.extract::<PyReadonlyArray2<'py, f64>>(),
        r.extract::<PyReadonlyArray2<'py, f64>>(),
    ) {
        let (lm, rm) = (mat("l", &lr)?, mat("r", &rr)?);
        return run(Shapes::Real(lm, rm), lm.nrows(), rm.ncols());
    }
    match (
        l.extract::<PyReadonlyArray2<'py, c64>>(),
        r.extract::<PyReadonlyArray2<'py, c64>>(),
    ) {
        (Ok(lc), Ok(rc)) => {
            let (lm, rm) = (mat("l", &lc)?, mat("r", &rc)?);
            run(Shapes::Complex(lm, rm), lm.nrows(), rm.ncols())
        }
        _ => Err(PyValueError::new_err(
            "shapes must be both float64 or both complex128 2-D arrays",
        )),
    }
}

/// A CSC matrix from Python: `(indptr, indices, data)`.
type PyCsc<'py> = (
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, c64>,
);

#[allow(clippy::type_complexity)]
fn csc_parts(name: &str, a: &PyCsc<'_>) -> PyResult<(Vec<usize>, Vec<usize>, Vec<c64>)> {
    Ok((
        indices(&format!("{name}: sparse indptr"), &a.0)?,
        indices(&format!("{name}: sparse index"), &a.1)?,
        values(name, &a.2)?,
    ))
}

/// Receptance `(nf, p, q)` of `K − ω²M + iωC + Σ g_j(ω) E_j` at rows
/// `outputs`, columns `inputs`; `terms` are `(E_j as CSC, g_j per line)`.
#[pyfunction]
#[pyo3(signature = (n, m, k, c, omega, outputs, inputs, threads, terms=None, loads=None, projection=None))]
#[allow(clippy::too_many_arguments)]
pub fn mck_receptance<'py>(
    py: Python<'py>,
    n: usize,
    m: PyCsc<'py>,
    k: PyCsc<'py>,
    c: Option<PyCsc<'py>>,
    omega: PyReadonlyArray1<'py, f64>,
    outputs: Vec<usize>,
    inputs: Vec<usize>,
    threads: usize,
    terms: Option<Vec<(PyCsc<'py>, PyReadonlyArray1<'py, c64>)>>,
    loads: Option<PyReadonlyArray2<'py, c64>>,
    projection: Option<PyReadonlyArray2<'py, c64>>,
) -> PyResult<Bound<'py, PyArray3<c64>>> {
    let (mp, mi, mv) = csc_parts("M", &m)?;
    let mut term_parts = Vec::new();
    for (j, (e, g)) in terms.iter().flatten().enumerate() {
        term_parts.push((
            csc_parts(&format!("term {j}"), e)?,
            values(&format!("term {j}"), g)?,
        ));
    }
    let (kp, ki, kv) = csc_parts("K", &k)?;
    let cparts = c.as_ref().map(|c| csc_parts("C", c)).transpose()?;
    let w: Vec<f64> = values("freq", &omega)?;
    let lv = loads.as_ref().map(|l| mat("loads", l)).transpose()?;
    let q = lv.map(|v| v.ncols()).unwrap_or(inputs.len());
    let pv = projection
        .as_ref()
        .map(|p| mat("projection", p))
        .transpose()?;
    if pv.is_some() && !outputs.is_empty() {
        return Err(PyValueError::new_err(
            "give outputs or a projection, not both",
        ));
    }
    let p = pv.map(|v| v.nrows()).unwrap_or(outputs.len());
    let out = crate::convert::zeros::<c64, numpy::Ix3>(py, &[w.len(), p, q])?;
    {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        run_detached(py, || {
            let cm = cparts.as_ref().map(|p| Csc {
                col_ptr: &p.0,
                row_idx: &p.1,
                values: &p.2,
            });
            let terms = term_parts
                .iter()
                .map(|((p, i, v), g)| {
                    (
                        Csc {
                            col_ptr: p,
                            row_idx: i,
                            values: v,
                        },
                        g.clone(),
                    )
                })
                .collect();
            let model = Mck::with_terms(
                n,
                Csc {
                    col_ptr: &mp,
                    row_idx: &mi,
                    values: &mv,
                },
                Csc {
                    col_ptr: &kp,
                    row_idx: &ki,
                    values: &kv,
                },
                cm,
                terms,
            )?;
            let l = match lv {
                Some(v) => Loads::Vectors(v),
                None => Loads::Unit(&inputs),
            };
            let o = match pv {
                Some(v) => Outputs::Project(v),
                None => Outputs::Rows(&outputs),
            };
            model.response(&w, o, l, buf, threads)
        })?;
    }
    Ok(out)
}
