//! Binding of the overlap-add convolution: `fbsfast._core.Convolver`.
//!
//! The settings cross as one typed object, `fbsfast.auralisation.SynthesisOptions`
//! (validated and resolved on the Python side: the FFT length, the threads),
//! read here by attribute once. The convolver keeps its paths' tails between
//! calls of `process`, so a long record streams through it chunk by chunk;
//! the outputs are arrays the caller allocated (views of larger arrays are
//! fine: any row stride, unit sample stride), written without the GIL, of
//! the options' dtype (float64, or float32: the core's `f32` convolver).

use crate::convert::{indices, mat, run_detached};
use crate::options::option_attr;
use faer::MatRef;
use fbsfast_core::auralisation::{Convolver as CoreConvolver, Real, Rows};
use numpy::{
    Element, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// The settings of a convolver: the FFT length (None: automatic), the
/// threads and the precision (`float32`: true).
pub struct SynthesisOptions {
    fft_len: Option<usize>,
    threads: usize,
    single: bool,
}

impl<'a, 'py> FromPyObject<'a, 'py> for SynthesisOptions {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let get = |name: &str| option_attr(&obj, name, "fbsfast.auralisation.SynthesisOptions");
        let fft_len: Option<usize> = get("fft_len")?.extract().map_err(|_| {
            PyValueError::new_err("options.fft_len must be None or a positive integer")
        })?;
        let threads: usize = get("resolved_threads")?.extract()?;
        if threads == 0 {
            return Err(PyValueError::new_err(
                "threads must be a positive integer, got 0",
            ));
        }
        let dtype: String = get("dtype")?.getattr("name")?.extract()?;
        let single = match dtype.as_str() {
            "float64" => false,
            "float32" => true,
            other => {
                return Err(PyValueError::new_err(format!(
                    "options.dtype must be float64 or float32, got {other}"
                )))
            }
        };
        Ok(SynthesisOptions {
            fft_len,
            threads,
            single,
        })
    }
}

/// A writable `(n_rows, len)` array as the core's rows (unit sample stride).
fn rows<T: Element>(name: &str, a: &mut PyReadwriteArray2<'_, T>) -> PyResult<Rows<T>> {
    let (shape, strides) = (a.shape().to_vec(), a.strides().to_vec());
    let item = std::mem::size_of::<T>() as isize;
    if shape[1] > 1 && strides[1] != item {
        return Err(PyValueError::new_err(format!(
            "{name}: the samples of a row must be contiguous (a unit last-axis stride)"
        )));
    }
    if shape[0] > 1 && strides[0] % item != 0 {
        return Err(PyValueError::new_err(format!(
            "{name}: the row stride is not a multiple of {item} bytes"
        )));
    }
    let ptr = a.as_array_mut().as_mut_ptr();
    if !(ptr as usize).is_multiple_of(std::mem::align_of::<T>()) {
        return Err(PyValueError::new_err(format!(
            "{name}: the data is not aligned to {item} bytes"
        )));
    }
    // SAFETY: the readwrite borrow gives this call exclusive access to the
    // array for as long as the view is used (numpy's borrow checker refuses
    // an overlapping second borrow, e.g. paths and total the same array).
    Ok(unsafe { Rows::from_raw_parts(ptr, shape[0], shape[1], strides[0] / item) })
}

/// Overlap-add convolution of the inputs through impulse responses, path
/// `p` from input `inputs[p]` to target `targets[p]`; a stream (the tails
/// are kept between calls of `process`).
#[pyclass(module = "fbsfast._core")]
pub struct Convolver {
    inner: Inner,
    threads: usize,
}

/// The core convolver of the options' precision.
enum Inner {
    F64(CoreConvolver<f64>),
    F32(CoreConvolver<f32>),
}

/// Dispatch on the precision: `$c` is the core convolver of either.
macro_rules! with_inner {
    ($inner:expr, $c:ident => $body:expr) => {
        match $inner {
            Inner::F64($c) => $body,
            Inner::F32($c) => $body,
        }
    };
}

/// `a` as a writable 2-D array of the convolver's precision `T`.
fn output<'py, T: Element>(
    name: &str,
    a: &Bound<'py, PyAny>,
) -> PyResult<PyReadwriteArray2<'py, T>> {
    let want = if std::mem::size_of::<T>() == 4 {
        "float32"
    } else {
        "float64"
    };
    a.extract::<PyReadwriteArray2<'py, T>>().map_err(|_| {
        PyValueError::new_err(format!(
            "{name} must be a writable 2-D {want} array: this convolver computes in {want} \
             (SynthesisOptions.dtype)"
        ))
    })
}

/// One call of `process` on a convolver of precision `T`: the outputs must be `T` arrays.
fn process_as<'py, T: Real + Element>(
    py: Python<'py>,
    conv: &mut CoreConvolver<T>,
    x: MatRef<'_, f64>,
    paths: &Bound<'py, PyAny>,
    total: Option<&Bound<'py, PyAny>>,
    threads: usize,
) -> PyResult<()> {
    let mut pa = output::<T>("paths", paths)?;
    let mut ta = match total {
        Some(t) => Some(output::<T>("total", t)?),
        None => None,
    };
    let p = rows("paths", &mut pa)?;
    let t = match ta.as_mut() {
        Some(a) => Some(rows("total", a)?),
        None => None,
    };
    run_detached(py, || conv.process(x, p, t, threads))
}

#[pymethods]
impl Convolver {
    /// `filters` `(n_paths, L)` float64 impulse responses; `targets[p]`,
    /// `inputs[p]` path p's target and input indices; `options.dtype` the
    /// precision of the transforms and the outputs.
    #[new]
    #[pyo3(signature = (filters, targets, inputs, n_targets, n_inputs, options))]
    fn new(
        py: Python<'_>,
        filters: PyReadonlyArray2<'_, f64>,
        targets: PyReadonlyArray1<'_, i64>,
        inputs: PyReadonlyArray1<'_, i64>,
        n_targets: usize,
        n_inputs: usize,
        options: SynthesisOptions,
    ) -> PyResult<Self> {
        let f = mat("filters", &filters)?;
        let tg = indices("targets", &targets)?;
        let ip = indices("inputs", &inputs)?;
        let th = options.threads;
        let n = options.fft_len;
        let inner = run_detached(py, || {
            Ok(if options.single {
                Inner::F32(CoreConvolver::new(f, &tg, &ip, n_targets, n_inputs, n, th)?)
            } else {
                Inner::F64(CoreConvolver::new(f, &tg, &ip, n_targets, n_inputs, n, th)?)
            })
        })?;
        Ok(Convolver { inner, threads: th })
    }

    /// The next samples: `input` `(n_inputs, m)` float64 in; every path's
    /// signal written into `paths` `(n_paths, m)` and, if given, each
    /// target's total (the sum of its paths) into `total` `(n_targets, m)`,
    /// arrays of the convolver's dtype.
    #[pyo3(signature = (input, paths, total=None))]
    fn process(
        &mut self,
        py: Python<'_>,
        input: PyReadonlyArray2<'_, f64>,
        paths: &Bound<'_, PyAny>,
        total: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let x = mat("input", &input)?;
        let th = self.threads;
        with_inner!(&mut self.inner, c => process_as(py, c, x, paths, total, th))
    }

    /// Back to silence (the tails cleared).
    fn reset(&mut self) {
        with_inner!(&mut self.inner, c => c.reset())
    }

    /// The FFTs alone that `n_samples` samples take through this plan (the
    /// benchmark's floor): nothing is written.
    fn fft_floor(&self, py: Python<'_>, n_samples: usize) -> PyResult<()> {
        let th = self.threads;
        with_inner!(&self.inner, c => run_detached(py, || c.fft_floor(n_samples, th)))
    }

    /// The precision of the transforms and outputs: `"float64"` or `"float32"`.
    #[getter]
    fn dtype(&self) -> &'static str {
        match self.inner {
            Inner::F64(_) => "float64",
            Inner::F32(_) => "float32",
        }
    }
    #[getter]
    fn fft_len(&self) -> usize {
        with_inner!(&self.inner, c => c.fft_len())
    }
    #[getter]
    fn filter_len(&self) -> usize {
        with_inner!(&self.inner, c => c.filter_len())
    }
    #[getter]
    fn hop(&self) -> usize {
        with_inner!(&self.inner, c => c.hop())
    }
    #[getter]
    fn n_paths(&self) -> usize {
        with_inner!(&self.inner, c => c.n_paths())
    }
    #[getter]
    fn samples_done(&self) -> usize {
        with_inner!(&self.inner, c => c.samples_done())
    }
}
