//! The Python boundary — the only place that imports pyo3. Converts arrays to
//! core types and back (`into_pyarray`, no copy), maps the core error to Python
//! exceptions, and runs long work in chunks with the GIL released, checking for
//! Ctrl-C and calling an optional progress callback between chunks.

mod cg;
mod config;
mod engine;
mod stiffness;

use glam::DVec2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::{PyException, PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use crate::error::Error;

create_exception!(
    _granrs,
    InstabilityError,
    PyException,
    "A run went numerically wrong (a non-finite value, or an overlap beyond the bound); the message names the step and the disk."
);

/// A contiguous 1-D array as a slice; a non-contiguous one is a clear error.
pub(crate) fn slice<'a, T: numpy::Element>(a: &'a PyReadonlyArray1<'_, T>, name: &str) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| PyValueError::new_err(format!("{name}: the array must be contiguous (use np.ascontiguousarray)")))
}

/// An (N, 2) array as 2-vectors.
pub(crate) fn vec2_in(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<Vec<DVec2>> {
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(PyValueError::new_err(format!("{name}: expected shape (N, 2), got {:?}", v.shape())));
    }
    Ok(v.rows().into_iter().map(|r| DVec2::new(r[0], r[1])).collect())
}

/// 2-vectors as an (N, 2) array.
pub(crate) fn vec2_out<'py>(py: Python<'py>, v: &[DVec2]) -> Bound<'py, PyArray2<f64>> {
    let flat: Vec<f64> = v.iter().flat_map(|p| [p.x, p.y]).collect();
    Array2::from_shape_vec((v.len(), 2), flat).expect("shape").into_pyarray(py)
}

pub(crate) fn to_py(e: Error) -> PyErr {
    match e {
        Error::InvalidInput(m) => PyValueError::new_err(m),
        e @ Error::Instability { .. } => InstabilityError::new_err(e.to_string()),
        Error::ThreadPool(m) => PyRuntimeError::new_err(m),
    }
}

#[pymodule]
fn _granrs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("InstabilityError", m.py().get_type::<InstabilityError>())?;
    m.add_class::<engine::Engine>()?;
    m.add_function(wrap_pyfunction!(engine::validate_disks, m)?)?;
    m.add_function(wrap_pyfunction!(engine::candidate_pairs, m)?)?;
    m.add_function(wrap_pyfunction!(engine::scene_defaults, m)?)?;
    m.add_function(wrap_pyfunction!(engine::disk_masses, m)?)?;
    m.add_function(wrap_pyfunction!(engine::contact_time, m)?)?;
    m.add("SKIPS", crate::simulation::Skips::NAMES.to_vec())?;
    m.add("PACKING_LIMIT_FRACTION", crate::simulation::PACKING_LIMIT_FRACTION)?;
    cg::register(m)?;
    stiffness::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
