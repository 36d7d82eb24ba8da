//! The crate's errors as Python exceptions, with the crate's messages.

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

pyo3::create_exception!(
    rsnet,
    GpuError,
    PyRuntimeError,
    "A GPU failure: no usable adapter for backend=\"gpu\", a lost device, out of GPU memory."
);

/// `ValueError` for anything the caller passed (weights, images, arrays, maps, planner
/// inputs), `rsnet.GpuError` for GPU failures, `OSError` for the file system.
pub fn to_py(e: rsnet::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        rsnet::Error::Gpu(_) => GpuError::new_err(msg),
        rsnet::Error::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(msg)
        }
        rsnet::Error::Io { .. } => PyOSError::new_err(msg),
        rsnet::Error::Other(_) => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// A `ValueError` with `msg`.
pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

/// A panic inside the crate poisons the lock it held; say so instead of going on with an
/// object in an unknown state.
pub fn poisoned(what: &str) -> PyErr {
    PyRuntimeError::new_err(format!(
        "this {what} failed inside an earlier call and cannot be used again; make a new one"
    ))
}
