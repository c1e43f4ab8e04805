//! The Python boundary — the only place that imports pyo3. Converts arrays to
//! core types and back (`into_pyarray`, no copy), maps the core error to Python
//! exceptions, and runs long work in chunks with the GIL released, checking for
//! Ctrl-C and calling an optional progress callback between chunks.

mod cg;
mod engine;

use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyKeyboardInterrupt, PyOSError, PyValueError};
use pyo3::prelude::*;

use crate::error::Error;

create_exception!(
    _granrs,
    InstabilityError,
    PyException,
    "A run went numerically wrong (a non-finite value, or an overlap beyond the bound); the message names the step and the disk."
);

pub(crate) fn to_py(e: Error) -> PyErr {
    match e {
        Error::InvalidInput(m) => PyValueError::new_err(m),
        e @ Error::Instability { .. } => InstabilityError::new_err(e.to_string()),
        e @ Error::Cancelled { .. } => PyKeyboardInterrupt::new_err(e.to_string()),
        Error::Io(m) => PyOSError::new_err(m),
    }
}

#[pymodule]
fn _granrs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("InstabilityError", m.py().get_type::<InstabilityError>())?;
    m.add_class::<engine::Engine>()?;
    m.add_function(wrap_pyfunction!(engine::validate_disks, m)?)?;
    m.add_function(wrap_pyfunction!(engine::candidate_pairs, m)?)?;
    cg::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
