//! The per-line driver seen from Python: the threads it may use, and the
//! test hook proving that a panic inside it becomes a `RuntimeError`.

use crate::convert::run_detached;
use pyo3::prelude::*;

/// Logical cores available to this process.
#[pyfunction]
pub fn available_threads() -> usize {
    fbsfast_core::parallel::available_threads()
}

/// Test hook: panic inside the numerics, to prove a panic becomes a
/// `RuntimeError` and never aborts the interpreter.
#[pyfunction]
pub fn _debug_panic(py: Python<'_>) -> PyResult<()> {
    run_detached(py, || -> Result<(), fbsfast_core::FbsError> {
        fbsfast_core::parallel::for_each_line(
            8,
            2,
            || Ok(()),
            |_, line| {
                if line == 5 {
                    panic!("deliberate test panic on line {line}");
                }
                Ok(())
            },
        )
    })
}
