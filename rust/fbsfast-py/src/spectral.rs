//! Binding of the Welch spectral estimation: `fbsfast._core.welch`.
//!
//! The Welch settings cross as one typed object, `fbsfast.measure.WelchOptions`
//! (validated and resolved on the Python side), read here by attribute once;
//! the core re-checks what depends on the data (`nperseg` against the record,
//! the channel indices, NaN/Inf samples), so a direct `_core` caller gets the
//! same errors.

use crate::convert::{indices, mat, run_detached, to_py, values};
use crate::options::option_attr;
use fbsfast_core::c64;
use fbsfast_core::spectral::{
    welch as core_welch, Channels, Detrend, Sample, Scaling, Spectra, WelchParams, Window,
};
use numpy::{
    Element, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The Welch settings of one call (all but the sampling rate) and the threads.
pub struct WelchOptions {
    window: Window,
    nperseg: usize,
    noverlap: usize,
    detrend: Detrend,
    scaling: Scaling,
    full_csd: bool,
    threads: usize,
}

impl<'a, 'py> FromPyObject<'a, 'py> for WelchOptions {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let get = |name: &str| option_attr(&obj, name, "fbsfast.measure.WelchOptions");
        let w = get("window")?;
        let window = match w.extract::<String>() {
            Ok(name) => Window::from_name(&name).map_err(to_py)?,
            Err(_) => {
                let arr: PyReadonlyArray1<'py, f64> = w.extract().map_err(|_| {
                    PyValueError::new_err("window must be a name or a 1-D float64 array")
                })?;
                Window::Custom(values("window", &arr)?)
            }
        };
        let detrend = match get("detrend")?.extract::<Option<String>>()?.as_deref() {
            None | Some("none") => Detrend::None,
            Some("constant") => Detrend::Constant,
            Some("linear") => Detrend::Linear,
            Some(other) => {
                return Err(PyValueError::new_err(format!(
                    "detrend must be 'constant', 'linear' or None, got {other:?}"
                )))
            }
        };
        let scaling = match get("scaling")?.extract::<String>()?.as_str() {
            "density" => Scaling::Density,
            "spectrum" => Scaling::Spectrum,
            other => {
                return Err(PyValueError::new_err(format!(
                    "scaling must be 'density' or 'spectrum', got {other:?}"
                )))
            }
        };
        let threads: usize = get("resolved_threads")?.extract()?;
        if threads == 0 {
            return Err(PyValueError::new_err(
                "threads must be a positive integer, got 0",
            ));
        }
        Ok(WelchOptions {
            window,
            nperseg: get("nperseg")?.extract()?,
            noverlap: get("resolved_noverlap")?.extract()?,
            detrend,
            scaling,
            full_csd: get("full_csd")?.extract()?,
            threads,
        })
    }
}

type Out<'py> = (
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray3<c64>>,
    Bound<'py, PyArray2<f64>>,
    Option<Bound<'py, PyArray3<c64>>>,
    usize,
);

fn run<'py, T: Sample + Element>(
    py: Python<'py>,
    x: &PyReadonlyArray2<'py, T>,
    fs: f64,
    refs: &[usize],
    resp: &[usize],
    o: &WelchOptions,
) -> PyResult<Out<'py>> {
    let m = mat("x", x)?;
    // SAFETY: `mat` checked the strides and alignment; the readonly borrow
    // of `x` keeps the data alive and unwritten during the call.
    let data = unsafe {
        Channels::from_raw_parts(
            m.as_ptr(),
            [m.nrows(), m.ncols()],
            [m.row_stride(), m.col_stride()],
        )
    };
    let params = WelchParams {
        fs,
        window: o.window.clone(),
        nperseg: o.nperseg,
        noverlap: o.noverlap,
        detrend: o.detrend,
        scaling: o.scaling,
        full_csd: o.full_csd,
    };
    let s: Spectra = run_detached(py, || core_welch(data, refs, resp, &params, o.threads))?;
    let (nl, nr, ny) = (s.n_lines, refs.len(), resp.len());
    let gxx = PyArray1::from_vec(py, s.gxx).reshape([nl, nr, nr])?;
    let gyx = PyArray1::from_vec(py, s.gyx).reshape([nl, ny, nr])?;
    let gyy = PyArray1::from_vec(py, s.gyy).reshape([nl, ny])?;
    let full = match s.gyy_full {
        Some(g) => Some(PyArray1::from_vec(py, g).reshape([nl, ny, ny])?),
        None => None,
    };
    Ok((gxx, gyx, gyy, full, s.n_averages))
}

/// Welch estimates of `G_xx`, `G_yx`, `G_yy` (and the full response CSD) of
/// `x` `(n_channels, n_samples)`, float32 or float64, any strides;
/// `G_yx[l, i, j] = scipy.signal.csd(x[references[j]], x[responses[i]])[1][l]`.
#[pyfunction]
#[pyo3(signature = (x, fs, references, responses, options))]
pub fn welch<'py>(
    py: Python<'py>,
    x: &Bound<'py, PyAny>,
    fs: f64,
    references: PyReadonlyArray1<'py, i64>,
    responses: PyReadonlyArray1<'py, i64>,
    options: WelchOptions,
) -> PyResult<Out<'py>> {
    let refs = indices("references", &references)?;
    let resp = indices("responses", &responses)?;
    if let Ok(a) = x.extract::<PyReadonlyArray2<'py, f64>>() {
        return run(py, &a, fs, &refs, &resp, &options);
    }
    if let Ok(a) = x.extract::<PyReadonlyArray2<'py, f32>>() {
        return run(py, &a, fs, &refs, &resp, &options);
    }
    Err(PyValueError::new_err(
        "x must be a 2-D float32 or float64 array (n_channels, n_samples)",
    ))
}
