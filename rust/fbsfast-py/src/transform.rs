//! Binding of the constant-transformation kernel (virtual points; §4.4's 6 × 6 point FRFs).

use crate::convert::{indices, mat, run_detached, stack};
use fbsfast_core::c64;
use fbsfast_core::transform::{transform as core_transform, Side};
use fbsfast_core::vpt::{Kind, VirtualPoint};
use numpy::{PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The block transformation of every line:
/// `[[L Y[rows, cols] R, L Y[rows, cols_passed]], [Y[rows_passed, cols] R, Y[rows_passed, cols_passed]]]`;
/// `left`/`right` None for the identity.
#[pyfunction]
#[pyo3(signature = (y, rows, left, cols, right, threads, rows_passed=None, cols_passed=None))]
#[allow(clippy::too_many_arguments)]
pub fn sandwich<'py>(
    py: Python<'py>,
    y: PyReadonlyArray3<'py, c64>,
    rows: PyReadonlyArray1<'py, i64>,
    left: Option<PyReadonlyArray2<'py, c64>>,
    cols: PyReadonlyArray1<'py, i64>,
    right: Option<PyReadonlyArray2<'py, c64>>,
    threads: usize,
    rows_passed: Option<PyReadonlyArray1<'py, i64>>,
    cols_passed: Option<PyReadonlyArray1<'py, i64>>,
) -> PyResult<Bound<'py, PyArray3<c64>>> {
    let yv = stack("FRF", &y)?;
    let (ri, ci) = (indices("rows", &rows)?, indices("cols", &cols)?);
    let rp = match &rows_passed {
        Some(a) => indices("rows_passed", a)?,
        None => Vec::new(),
    };
    let cp = match &cols_passed {
        Some(a) => indices("cols_passed", a)?,
        None => Vec::new(),
    };
    let lm = left.as_ref().map(|l| mat("left", l)).transpose()?;
    let rm = right.as_ref().map(|r| mat("right", r)).transpose()?;
    let p = lm.map_or(ri.len(), |l| l.nrows()) + rp.len();
    let q = rm.map_or(ci.len(), |r| r.ncols()) + cp.len();
    let out = crate::convert::zeros::<c64, numpy::Ix3>(py, &[yv.n_lines(), p, q])?;
    {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        let rs = Side {
            transformed: &ri,
            op: lm,
            passed: &rp,
        };
        let cs = Side {
            transformed: &ci,
            op: rm,
            passed: &cp,
        };
        run_detached(py, || core_transform(&yv, &rs, &cs, buf, threads))?;
    }
    Ok(out)
}

/// The `(n, 6)` rigid IDM matrix of channels about a virtual point.
///
/// `positions`, `directions` `(n, 3)`; `rotational[i]` marks a rotational
/// sensor (or an applied moment); `origin` `(3,)`, `axes` `(3, 3)` rows.
#[pyfunction]
#[pyo3(signature = (positions, directions, rotational, origin, axes))]
pub fn rigid_idms<'py>(
    py: Python<'py>,
    positions: PyReadonlyArray2<'py, f64>,
    directions: PyReadonlyArray2<'py, f64>,
    rotational: Vec<bool>,
    origin: [f64; 3],
    axes: [[f64; 3]; 3],
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    let rows3 = |name: &str, a: &PyReadonlyArray2<'py, f64>| -> PyResult<Vec<[f64; 3]>> {
        let v = mat(name, a)?;
        if v.ncols() != 3 {
            return Err(PyValueError::new_err(format!(
                "{name} must be (n, 3), got ({}, {})",
                v.nrows(),
                v.ncols()
            )));
        }
        Ok((0..v.nrows())
            .map(|i| [v[(i, 0)], v[(i, 1)], v[(i, 2)]])
            .collect())
    };
    let (p, e) = (
        rows3("positions", &positions)?,
        rows3("directions", &directions)?,
    );
    let kinds: Vec<Kind> = rotational
        .iter()
        .map(|&r| if r { Kind::Rotation } else { Kind::Translation })
        .collect();
    let vp = VirtualPoint::new(origin, axes).map_err(crate::convert::to_py)?;
    let rows = fbsfast_core::vpt::rigid_idms(&vp, &p, &e, &kinds).map_err(crate::convert::to_py)?;
    let n = p.len();
    let out = numpy::PyArray1::from_vec(py, rows).reshape([n, 6])?;
    Ok(out)
}
