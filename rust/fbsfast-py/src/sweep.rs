//! The connector sweeps and the Monte Carlo of FRF errors of a coupling
//! problem (`CouplingProblem.sweep` / `.monte_carlo`): the argument
//! conversion, with the blocks read from the problem itself.

use crate::convert::{indices, run_detached, stack, values};
use crate::options::Options;
use fbsfast_core::c64;
use fbsfast_core::montecarlo::{
    monte_carlo as core_monte_carlo, Map, Request, Statistics, Uncertain,
};
use fbsfast_core::sweep::{sweep as core_sweep, LineSource, VariantFlex};
use numpy::{
    PyArray4, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyTuple;

/// Every variant's `D − x (Cc + Γ_v)⁺ y` with the blocks read from `src`
/// (gathered stacks, or the coupling problem in place): `(P, nf, p, q)`.
pub(crate) fn run_sweep<'py, S: LineSource>(
    py: Python<'py>,
    src: &S,
    flex_diag: Option<PyReadonlyArray3<'py, c64>>,
    flex_full: Option<PyReadonlyArray3<'py, c64>>,
    full_per_line: bool,
    options: Options,
) -> PyResult<Bound<'py, PyArray4<c64>>> {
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
    let (nf, _m, p, q) = src.dims().map_err(crate::convert::to_py)?;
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
            core_sweep(src, &flex, &options.solve, buf, options.threads)
        })?;
    }
    Ok(out)
}

/// One uncertain block from Python: `(row_ptr, row_to, row_w, col_ptr,
/// col_to, col_w, std, nominal, row_gain, col_gain)` (the last four
/// optional, C-contiguous).
pub(crate) type UncertainArgs<'py> = (
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, f64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, i64>,
    PyReadonlyArray1<'py, f64>,
    Option<PyReadonlyArray3<'py, f64>>,
    Option<PyReadonlyArray3<'py, c64>>,
    Option<PyReadonlyArray2<'py, f64>>,
    Option<PyReadonlyArray2<'py, f64>>,
);

fn contiguous<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    name: &str,
    a: &'a Option<numpy::PyReadonlyArray<'_, T, D>>,
) -> PyResult<Option<&'a [T]>> {
    // (as_slice also takes an F-contiguous array, whose order the core would misread)
    let err = || PyValueError::new_err(format!("{name} must be C-contiguous"));
    a.as_ref()
        .map(|v| {
            if v.is_c_contiguous() {
                v.as_slice().map_err(|_| err())
            } else {
                Err(err())
            }
        })
        .transpose()
}

/// What a Monte Carlo run is asked, as the problem's method receives it.
pub(crate) struct Sampling<'py> {
    pub(crate) parts: Vec<UncertainArgs<'py>>,
    pub(crate) n: usize,
    pub(crate) seed: u64,
    pub(crate) common_random_numbers: bool,
    pub(crate) levels: Vec<f64>,
    pub(crate) keep_samples: bool,
}

/// The Monte Carlo statistics with the blocks read from `src` (the coupling
/// problem, in place): `(mean, std, magnitude_std, percentiles, samples)`.
pub(crate) fn run_monte_carlo<'py, S: LineSource>(
    py: Python<'py>,
    src: &S,
    sampling: Sampling<'py>,
    options: Options,
) -> PyResult<Bound<'py, PyTuple>> {
    let Sampling {
        parts,
        n,
        seed,
        common_random_numbers,
        levels,
        keep_samples,
    } = sampling;
    let map = |ptr: &PyReadonlyArray1<'_, i64>,
               to: &PyReadonlyArray1<'_, i64>,
               w: &PyReadonlyArray1<'_, f64>,
               what: &str|
     -> PyResult<Map> {
        Ok(Map {
            ptr: indices(&format!("{what}_ptr"), ptr)?,
            to: indices(&format!("{what}_to"), to)?,
            w: values(&format!("{what}_w"), w)?,
        })
    };
    let mut unc = Vec::with_capacity(parts.len());
    for p in &parts {
        unc.push(Uncertain {
            rows: map(&p.0, &p.1, &p.2, "row")?,
            cols: map(&p.3, &p.4, &p.5, "col")?,
            std: contiguous("std", &p.6)?,
            nominal: contiguous("nominal", &p.7)?,
            row_gain: contiguous("row_gain", &p.8)?,
            col_gain: contiguous("col_gain", &p.9)?,
        });
    }
    let (nf, _m, pp, q) = src.dims().map_err(crate::convert::to_py)?;
    let nl = levels.len();
    let mean = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, pp, q])?;
    let std = crate::convert::zeros::<f64, numpy::Ix3>(py, &[nf, pp, q])?;
    let mstd = crate::convert::zeros::<f64, numpy::Ix3>(py, &[nf, pp, q])?;
    let pct = crate::convert::zeros::<f64, numpy::Ix4>(py, &[nl, nf, pp, q])?;
    let samples = if keep_samples {
        Some(crate::convert::zeros::<c64, numpy::Ix4>(
            py,
            &[n, nf, pp, q],
        )?)
    } else {
        None
    };
    {
        let (mut mr, mut sr, mut msr, mut pr) = (
            mean.readwrite(),
            std.readwrite(),
            mstd.readwrite(),
            pct.readwrite(),
        );
        let mut smr = samples.as_ref().map(|s| s.readwrite());
        let out = Statistics {
            mean: mr.as_slice_mut()?,
            std: sr.as_slice_mut()?,
            magnitude_std: msr.as_slice_mut()?,
            percentiles: pr.as_slice_mut()?,
            samples: match smr.as_mut() {
                Some(s) => Some(s.as_slice_mut()?),
                None => None,
            },
        };
        let req = Request {
            n_samples: n,
            seed,
            common_random_numbers,
            levels: &levels,
        };
        run_detached(py, || {
            core_monte_carlo(src, &unc, &req, &options.solve, out, options.threads)
        })?;
    }
    let smp = match samples {
        Some(s) => s.into_any(),
        None => py.None().into_bound(py),
    };
    PyTuple::new(
        py,
        [
            mean.into_any(),
            std.into_any(),
            mstd.into_any(),
            pct.into_any(),
            smp,
        ],
    )
}
