//! Binding of System Equivalent Model Mixing (SEMM).

use crate::convert::{indices, run_detached, stack};
use crate::options::Options;
use fbsfast_core::c64;
use fbsfast_core::hybrid::{semm as core_semm, Kind, Positions};
use numpy::{
    PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The hybrid model `Y_SEMM[rows, cols]` `(n_lines, |rows|, |cols|)` of
/// `kind` "basic" or "fully-extend" (truncating `eq`/`comp` options give
/// the SVD-filtered type); `root_weights` `(n_lines, |channels|)` is `√w`.
/// `out`: a C-contiguous array of that shape written in place (and
/// returned) instead of a new one.
#[pyfunction]
#[pyo3(signature = (y, overlay, channels, impacts, rows, cols, kind, root_weights, comp, eq, out=None))]
#[allow(clippy::too_many_arguments)]
pub fn semm<'py>(
    py: Python<'py>,
    y: PyReadonlyArray3<'py, c64>,
    overlay: PyReadonlyArray3<'py, c64>,
    channels: PyReadonlyArray1<'py, i64>,
    impacts: PyReadonlyArray1<'py, i64>,
    rows: PyReadonlyArray1<'py, i64>,
    cols: PyReadonlyArray1<'py, i64>,
    kind: &str,
    root_weights: Option<PyReadonlyArray2<'py, f64>>,
    comp: Options,
    eq: Options,
    out: Option<Bound<'py, PyArray3<c64>>>,
) -> PyResult<Bound<'py, PyArray3<c64>>> {
    let kind = match kind {
        "basic" => Kind::Basic,
        "fully-extend" => Kind::FullyExtended,
        other => {
            return Err(PyValueError::new_err(format!(
                "kind must be 'basic' or 'fully-extend', got {other:?}"
            )))
        }
    };
    let (yv, ov) = (stack("numerical", &y)?, stack("overlay", &overlay)?);
    let (ch, im) = (
        indices("channels", &channels)?,
        indices("impacts", &impacts)?,
    );
    let (ri, ci) = (indices("rows", &rows)?, indices("cols", &cols)?);
    let sw = match &root_weights {
        Some(w) if w.is_c_contiguous() => Some(
            w.as_slice()
                .map_err(|_| PyValueError::new_err("root_weights must be C-contiguous"))?,
        ),
        Some(_) => return Err(PyValueError::new_err("root_weights must be C-contiguous")),
        None => None,
    };
    let nf = yv.shape()[0];
    let shape = [nf, ri.len(), ci.len()];
    let out = match out {
        Some(o) => {
            if o.shape() != shape {
                return Err(PyValueError::new_err(format!(
                    "out has shape {:?}; the hybrid model is {shape:?}",
                    o.shape()
                )));
            }
            // (an F-contiguous array is "contiguous" to as_slice_mut: the C
            // order the core writes must be checked here)
            if !o.is_c_contiguous() {
                return Err(PyValueError::new_err("out must be C-contiguous"));
            }
            o
        }
        None => crate::convert::zeros::<c64, numpy::Ix3>(py, &shape)?,
    };
    {
        let mut rw = out
            .try_readwrite()
            .map_err(|_| PyValueError::new_err("out is not writeable or is in use"))?;
        let buf = rw
            .as_slice_mut()
            .map_err(|_| PyValueError::new_err("out must be C-contiguous"))?;
        let at = Positions {
            channels: &ch,
            impacts: &im,
            rows: &ri,
            cols: &ci,
        };
        run_detached(py, || {
            core_semm(
                &yv,
                &ov,
                &at,
                kind,
                sw,
                &comp.solve,
                &eq.solve,
                buf,
                comp.threads,
            )
        })?;
    }
    Ok(out)
}
