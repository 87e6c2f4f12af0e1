//! Bindings of the FRF conditioning kernels (smoothing, symmetrisation).

use crate::convert::{run_detached, stack};
use fbsfast_core::c64;
use fbsfast_core::conditioning::smooth::{self as core_smooth, Axis, Components};
use fbsfast_core::conditioning::symmetrise::{self as core_sym, Method, Pair};
use fbsfast_core::conditioning::Band;
use numpy::{PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray3};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

type PairSpec = (usize, usize, usize, usize);

/// The symmetrised FRFs and the discarded energy `(n_bands, n_pairs)`.
type Symmetrised<'py> = (Bound<'py, PyArray3<c64>>, Bound<'py, PyArray2<f64>>);

fn pairs_of(spec: &[PairSpec]) -> Vec<Pair> {
    spec.iter()
        .map(|&(r1, c1, r2, c2)| Pair {
            a: (r1, c1),
            b: (r2, c2),
        })
        .collect()
}

fn bands_of(spec: &[(usize, usize)]) -> Vec<Band> {
    spec.iter()
        .map(|&(start, stop)| Band { start, stop })
        .collect()
}

/// Symmetrise reciprocal pairs; returns `(H_sym, discarded_energy (n_bands, n_pairs))`.
#[pyfunction]
#[pyo3(signature = (h, pairs, bands, method, threads))]
pub fn symmetrise<'py>(
    py: Python<'py>,
    h: PyReadonlyArray3<'py, c64>,
    pairs: Vec<PairSpec>,
    bands: Vec<(usize, usize)>,
    method: &str,
    threads: usize,
) -> PyResult<Symmetrised<'py>> {
    let method = match method {
        "pca" => Method::Pca,
        "mean" => Method::Mean,
        other => {
            return Err(PyValueError::new_err(format!(
                "method must be 'pca' or 'mean', got {other:?}"
            )))
        }
    };
    let hv = stack("H", &h)?;
    let (pairs, bands) = (pairs_of(&pairs), bands_of(&bands));
    let [nf, r, c] = hv.shape();
    let out = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, r, c])?;
    let energy = {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        run_detached(py, || {
            core_sym::symmetrise(&hv, &pairs, &bands, method, buf, threads)
        })?
    };
    let energy = PyArray1::from_vec(py, energy).reshape([bands.len(), pairs.len()])?;
    Ok((out, energy))
}

/// `(Σ|a|², Σ|b|², Σ a b̄)` per band and pair, each `(n_bands, n_pairs)`.
#[pyfunction]
#[pyo3(signature = (h, pairs, bands, threads))]
#[allow(clippy::type_complexity)]
pub fn pair_gram<'py>(
    py: Python<'py>,
    h: PyReadonlyArray3<'py, c64>,
    pairs: Vec<PairSpec>,
    bands: Vec<(usize, usize)>,
    threads: usize,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<c64>>,
)> {
    let hv = stack("H", &h)?;
    let (pairs, bands) = (pairs_of(&pairs), bands_of(&bands));
    let g = run_detached(py, || core_sym::pair_gram(&hv, &pairs, &bands, threads))?;
    let shape = [bands.len(), pairs.len()];
    let aa = PyArray1::from_iter(py, g.iter().map(|x| x.aa)).reshape(shape)?;
    let bb = PyArray1::from_iter(py, g.iter().map(|x| x.bb)).reshape(shape)?;
    let ab = PyArray1::from_iter(py, g.iter().map(|x| x.ab)).reshape(shape)?;
    Ok((aa, bb, ab))
}

/// PCA smoothing; returns `(H_smooth, singular_values (n_bands, k), kept (n_bands,))`.
#[pyfunction]
#[pyo3(signature = (h, bands, n_components, energy, axis, threads))]
#[allow(clippy::type_complexity)]
pub fn smooth<'py>(
    py: Python<'py>,
    h: PyReadonlyArray3<'py, c64>,
    bands: Vec<(usize, usize)>,
    n_components: Option<usize>,
    energy: Option<f64>,
    axis: &str,
    threads: usize,
) -> PyResult<(
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<i64>>,
)> {
    let components = match (n_components, energy) {
        (Some(r), None) => Components::Fixed(r),
        (None, Some(f)) => Components::Energy(f),
        _ => {
            return Err(PyValueError::new_err(
                "give exactly one of n_components and energy",
            ))
        }
    };
    let axis = match axis {
        "outputs" => Axis::Outputs,
        "inputs" => Axis::Inputs,
        other => {
            return Err(PyValueError::new_err(format!(
                "axis must be 'outputs' or 'inputs', got {other:?}"
            )))
        }
    };
    let hv = stack("H", &h)?;
    let bands = bands_of(&bands);
    let [nf, r, c] = hv.shape();
    let out = crate::convert::zeros::<c64, numpy::Ix3>(py, &[nf, r, c])?;
    let info = {
        let mut rw = out.readwrite();
        let buf = rw.as_slice_mut()?;
        run_detached(py, || {
            core_smooth::smooth(&hv, &bands, components, axis, buf, threads)
        })?
    };
    let sv = PyArray1::from_vec(py, info.singular_values).reshape([bands.len(), info.k])?;
    let kept = PyArray1::from_iter(py, info.kept.iter().map(|&k| k as i64));
    Ok((out, sv, kept))
}
