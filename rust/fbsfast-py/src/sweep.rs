//! Bindings of the connector sweeps and adjoints (sensitivities).

use crate::convert::{run_detached, stack};
use crate::options::Options;
use fbsfast_core::c64;
use fbsfast_core::stack::StackRef;
use fbsfast_core::sweep::{adjoints as core_adjoints, sweep as core_sweep, Blocks, VariantFlex};
use numpy::{PyArray4, PyArrayMethods, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

fn blocks<'a>(
    cc: &'a PyReadonlyArray3<'_, c64>,
    x: &'a PyReadonlyArray3<'_, c64>,
    y: &'a PyReadonlyArray3<'_, c64>,
    d: &'a PyReadonlyArray3<'_, c64>,
) -> PyResult<Blocks<'a>> {
    Ok(Blocks {
        cc: stack("Cc", cc)?,
        x: stack("x", x)?,
        y: stack("y", y)?,
        d: stack("D", d)?,
    })
}

/// `out[v, k] = D − x (Cc + Γ_v)⁺ y`: `flex_diag` `(P, nf, m)` (any strides,
/// a zero line stride broadcasts) or `flex_full` `(P·nf, m, m)` /
/// `(P, m, m)` (`full_per_line` False); returns `(P, nf, p, q)`.
#[pyfunction]
#[pyo3(signature = (cc, x, y, d, flex_diag, flex_full, full_per_line, options))]
#[allow(clippy::too_many_arguments)]
pub fn sweep<'py>(
    py: Python<'py>,
    cc: PyReadonlyArray3<'py, c64>,
    x: PyReadonlyArray3<'py, c64>,
    y: PyReadonlyArray3<'py, c64>,
    d: PyReadonlyArray3<'py, c64>,
    flex_diag: Option<PyReadonlyArray3<'py, c64>>,
    flex_full: Option<PyReadonlyArray3<'py, c64>>,
    full_per_line: bool,
    options: Options,
) -> PyResult<Bound<'py, PyArray4<c64>>> {
    let b = blocks(&cc, &x, &y, &d)?;
    let flex: VariantFlex<'_> = match (&flex_diag, &flex_full) {
        (Some(g), None) => VariantFlex::Diagonal(stack("interface_flexibility", g)?),
        (None, Some(g)) => VariantFlex::Full {
            stack: stack("interface_flexibility", g)?,
            per_line: full_per_line,
        },
        _ => {
            return Err(PyValueError::new_err(
                "give exactly one of flex_diag and flex_full",
            ))
        }
    };
    let nf = cc.shape()[0];
    let (p, q) = (d.shape()[1], d.shape()[2]);
    let n_var = match (&flex_diag, &flex_full) {
        (Some(g), _) => g.shape()[0],
        (_, Some(g)) if full_per_line => g.shape()[0] / nf.max(1),
        (_, Some(g)) => g.shape()[0],
        _ => 0,
    };
    let out = crate::convert::zeros::<c64, numpy::Ix4>(py, &[n_var, nf, p, q])?;
    {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        run_detached(py, || {
            core_sweep(&b, &flex, &options.solve, buf, options.threads)
        })?;
    }
    Ok(out)
}

/// `(Y_C, a, b)` with `a = x Cc⁺`, `b = Cc⁺ y`, `Y_C = D − a y`.
#[pyfunction]
#[pyo3(signature = (cc, x, y, d, options))]
pub fn adjoints<'py>(
    py: Python<'py>,
    cc: PyReadonlyArray3<'py, c64>,
    x: PyReadonlyArray3<'py, c64>,
    y: PyReadonlyArray3<'py, c64>,
    d: PyReadonlyArray3<'py, c64>,
    options: Options,
) -> PyResult<Bound<'py, PyTuple>> {
    let b: Blocks<'_> = blocks(&cc, &x, &y, &d)?;
    let [nf, m, _]: [usize; 3] = StackRef::shape(&b.cc);
    let (p, q) = (d.shape()[1], d.shape()[2]);
    let yc = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?;
    let a = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, p, m])?;
    let bb = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, m, q])?;
    {
        let (mut yr, mut ar, mut br) = (yc.readwrite(), a.readwrite(), bb.readwrite());
        let (ys, as_, bs) = (yr.as_slice_mut()?, ar.as_slice_mut()?, br.as_slice_mut()?);
        run_detached(py, || {
            core_adjoints(&b, &options.solve, ys, as_, bs, options.threads)
        })?;
    }
    PyTuple::new(py, [yc.into_any(), a.into_any(), bb.into_any()])
}
