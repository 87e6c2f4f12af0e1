//! Bindings of inverse source identification (component TPA): the
//! regularised per-line inversion and the prediction through paths.

use crate::convert::{indices, run_detached, stack, values, zeros};
use crate::options::option_attr;
use fbsfast_core::c64;
use fbsfast_core::inverse::{self, Outputs, Responses, REPORT_COLUMNS};
use fbsfast_core::regularisation::{Choice, Filter, Grid, Regularisation};
use numpy::{PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The regularisation of one call, read from `fbsfast.tpa.Regularisation`
/// (validated there; the meaningless values are refused here again).
#[derive(Clone, Copy, Debug)]
pub struct RegOptions {
    pub reg: Regularisation,
    pub threads: usize,
}

impl<'a, 'py> FromPyObject<'a, 'py> for RegOptions {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let get = |name: &str| option_attr(&obj, name, "fbsfast.tpa.Regularisation");
        let method: String = get("method")?.extract()?;
        let choice: String = get("resolved_choice")?.extract()?;
        let rcond: f64 = get("rcond")?.extract()?;
        let grid_min: f64 = get("grid_min")?.extract()?;
        let grid_points: usize = get("grid_points")?.extract()?;
        let threads: usize = get("resolved_threads")?.extract()?;
        let filter = match method.as_str() {
            "pinv" | "tsvd" => Filter::Tsvd,
            "tikhonov" => Filter::Tikhonov,
            other => {
                return Err(PyValueError::new_err(format!(
                    "method must be 'pinv', 'tsvd' or 'tikhonov', got {other:?}"
                )))
            }
        };
        let choice = match (method.as_str(), choice.as_str()) {
            ("pinv", _) if rcond.is_finite() && rcond >= 0.0 => Choice::Cutoff(rcond),
            ("pinv", _) => {
                return Err(PyValueError::new_err(format!(
                    "rcond must be >= 0, got {rcond}"
                )))
            }
            (_, "fixed") => Choice::Fixed,
            (_, "gcv") => Choice::Gcv,
            (_, "lcurve") => Choice::LCurve,
            (_, "discrepancy") => Choice::Discrepancy,
            (_, other) => {
                return Err(PyValueError::new_err(format!(
                    "choice must be 'gcv', 'lcurve', 'discrepancy' or 'fixed', got {other:?}"
                )))
            }
        };
        if !(grid_min.is_finite() && (0.0..1.0).contains(&grid_min)) || grid_points < 2 {
            return Err(PyValueError::new_err(format!(
                "grid_min must be in [0, 1) and grid_points >= 2, got {grid_min} and {grid_points}"
            )));
        }
        if threads == 0 {
            return Err(PyValueError::new_err(
                "threads must be a positive integer, got 0",
            ));
        }
        Ok(RegOptions {
            reg: Regularisation {
                filter,
                choice,
                grid: Grid {
                    min_ratio: grid_min,
                    n: grid_points,
                },
            },
            threads,
        })
    }
}

type Identified<'py> = (Bound<'py, PyArray3<c64>>, Bound<'py, PyDict>);

/// Regularised `H⁺ u` (or `H⁺ S H⁺ᴴ` with `csd`) of every line; with `band`
/// (the band of each line) one parameter per band, chosen in the core.
/// Returns `(forces, report)`: the report a dict of per-line arrays named
/// by `REPORT_COLUMNS`.
#[pyfunction]
#[pyo3(signature = (h, responses, csd, options, given=None, band=None))]
pub fn identify_forces<'py>(
    py: Python<'py>,
    h: PyReadonlyArray3<'py, c64>,
    responses: PyReadonlyArray3<'py, c64>,
    csd: bool,
    options: RegOptions,
    given: Option<PyReadonlyArray1<'py, f64>>,
    band: Option<PyReadonlyArray1<'py, i64>>,
) -> PyResult<Identified<'py>> {
    let hv = stack("frf", &h)?;
    let uv = stack("responses", &responses)?;
    let [nf, _m, n] = hv.shape();
    let c = if csd { n } else { uv.shape()[2] };
    let g = given.as_ref().map(|g| values("parameter", g)).transpose()?;
    let band = band.as_ref().map(|b| indices("band", b)).transpose()?;
    let forces = zeros::<c64, numpy::Ix3>(py, &[nf, n, c])?;
    let nc = REPORT_COLUMNS.len();
    let mut report = vec![0.0; nf * nc];
    {
        let mut f_rw = forces.readwrite();
        let f_buf = f_rw.as_slice_mut()?;
        let resp = if csd {
            Responses::Csd(uv)
        } else {
            Responses::Spectra(uv)
        };
        let out = Outputs {
            forces: Some(f_buf),
            report: &mut report,
            curves: None,
        };
        run_detached(py, || match &band {
            Some(b) => inverse::identify_in_bands(
                &hv,
                &resp,
                &options.reg,
                g.as_deref(),
                b,
                out,
                options.threads,
            ),
            None => inverse::identify(&hv, &resp, &options.reg, g.as_deref(), out, options.threads),
        })?;
    }
    let named = PyDict::new(py);
    for (j, name) in REPORT_COLUMNS.iter().enumerate() {
        let column: Vec<f64> = report.iter().skip(j).step_by(nc).copied().collect();
        named.set_item(*name, PyArray1::from_vec(py, column))?;
    }
    Ok((forces, named))
}

/// `Y f` per line, or `Y S Yᴴ` with `csd`.
#[pyfunction]
#[pyo3(signature = (y, forces, csd, threads))]
pub fn predict<'py>(
    py: Python<'py>,
    y: PyReadonlyArray3<'py, c64>,
    forces: PyReadonlyArray3<'py, c64>,
    csd: bool,
    threads: usize,
) -> PyResult<Bound<'py, PyArray3<c64>>> {
    let yv = stack("frf", &y)?;
    let fv = stack("forces", &forces)?;
    let [nf, p, _n] = yv.shape();
    let q = if csd { p } else { fv.shape()[2] };
    let out = zeros::<c64, numpy::Ix3>(py, &[nf, p, q])?;
    {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        let f = if csd {
            Responses::Csd(fv)
        } else {
            Responses::Spectra(fv)
        };
        run_detached(py, || inverse::predict(&yv, &f, buf, threads))?;
    }
    Ok(out)
}
