//! Python bindings of fbsfast-core: `fbsfast._core`.
//!
//! Thin by design: convert numpy arrays to strided views (no copy, any
//! strides), check what the core cannot, release the GIL for the numerics,
//! and turn core errors into `ValueError` / `numpy.linalg.LinAlgError`.
//! A Rust panic becomes a `RuntimeError`, never an abort. The public,
//! documented API is the Python package `fbsfast`.
//!
//! This file only registers the module's functions and classes; each is
//! defined in the module named for what it binds.

mod auralisation;
mod checksum;
mod conditioning;
mod convert;
mod ema;
mod hybrid;
mod inverse;
mod linalg;
mod options;
mod parallel;
mod problem;
mod spectral;
mod sweep;
mod synthesis;
mod transform;

use pyo3::prelude::*;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(linalg::svd, m)?)?;
    m.add_function(wrap_pyfunction!(linalg::pinv, m)?)?;
    m.add_function(wrap_pyfunction!(linalg::kernel, m)?)?;
    m.add_function(wrap_pyfunction!(linalg::kept_count, m)?)?;
    m.add_class::<problem::CouplingProblem>()?;
    m.add(
        "NonFiniteError",
        m.py().get_type::<convert::NonFiniteError>(),
    )?;
    m.add_function(wrap_pyfunction!(conditioning::symmetrise, m)?)?;
    m.add_function(wrap_pyfunction!(synthesis::modal_sum, m)?)?;
    m.add_function(wrap_pyfunction!(synthesis::mck_receptance, m)?)?;
    m.add_function(wrap_pyfunction!(conditioning::pair_gram, m)?)?;
    m.add_function(wrap_pyfunction!(conditioning::smooth, m)?)?;
    m.add_function(wrap_pyfunction!(hybrid::semm, m)?)?;
    m.add_function(wrap_pyfunction!(transform::sandwich, m)?)?;
    m.add_function(wrap_pyfunction!(transform::rigid_idms, m)?)?;
    m.add_function(wrap_pyfunction!(inverse::identify_forces, m)?)?;
    m.add_function(wrap_pyfunction!(inverse::predict, m)?)?;
    m.add_function(wrap_pyfunction!(spectral::welch, m)?)?;
    m.add_class::<auralisation::Convolver>()?;
    m.add_function(wrap_pyfunction!(spectral::window, m)?)?;
    m.add_function(wrap_pyfunction!(ema::lscf, m)?)?;
    m.add_function(wrap_pyfunction!(ema::eigenvalues, m)?)?;
    m.add_class::<spectral::WelchAccumulator>()?;
    m.add_function(wrap_pyfunction!(parallel::available_threads, m)?)?;
    m.add_function(wrap_pyfunction!(checksum::fletcher32, m)?)?;
    m.add_function(wrap_pyfunction!(checksum::fletcher32_matches, m)?)?;
    m.add_function(wrap_pyfunction!(problem::uses_gathers, m)?)?;
    m.add_function(wrap_pyfunction!(parallel::_debug_panic, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_THREADS", fbsfast_core::parallel::MAX_THREADS)?;
    Ok(())
}
