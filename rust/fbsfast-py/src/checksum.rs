//! HDF5's Fletcher-32 of a chunk's bytes (`fbsfast_core::checksum`), for the
//! HDF5 reader that takes chunks straight from the file.

use numpy::PyReadonlyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

fn bytes<'a>(data: &'a PyReadonlyArray1<'_, u8>) -> PyResult<&'a [u8]> {
    data.as_slice()
        .map_err(|_| PyValueError::new_err("data must be a contiguous 1-D uint8 array"))
}

/// HDF5's Fletcher-32 checksum of `data` (1-D contiguous uint8).
#[pyfunction]
pub fn fletcher32(py: Python<'_>, data: PyReadonlyArray1<'_, u8>) -> PyResult<u32> {
    let d = bytes(&data)?;
    Ok(py.detach(|| fbsfast_core::checksum::fletcher32(d)))
}

/// Whether `stored` (the little-endian word after a chunk) is the checksum
/// of `data` as HDF5's filter accepts it (also the pre-1.6.3 byte order).
#[pyfunction]
pub fn fletcher32_matches(
    py: Python<'_>,
    data: PyReadonlyArray1<'_, u8>,
    stored: u32,
) -> PyResult<bool> {
    let d = bytes(&data)?;
    Ok(py.detach(|| fbsfast_core::checksum::fletcher32_matches(d, stored)))
}
