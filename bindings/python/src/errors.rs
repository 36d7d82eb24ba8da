//! The crate's errors as Python exceptions, with the crate's messages.

use pyo3::exceptions::{
    PyFileNotFoundError, PyOSError, PyPermissionError, PyRuntimeError, PyValueError,
};
use pyo3::PyErr;

pyo3::create_exception!(
    rsnet,
    GpuError,
    PyRuntimeError,
    "A GPU failure: no usable adapter for backend=\"gpu\", a lost device, out of GPU memory."
);

/// The crate's errors as Python's: `rsnet.GpuError` for GPU failures; for files the
/// file system refused, what Python's `open()` raises (`FileNotFoundError`,
/// `PermissionError`, else `OSError`); `ValueError` for anything the caller passed that is
/// unsuitable (weights, images, arrays, maps, planner inputs, a file that is there but too
/// large, not a regular file or not what it should hold). The message is the crate's.
pub fn to_py(e: rsnet::Error) -> PyErr {
    let msg = e.to_string();
    match e {
        rsnet::Error::Gpu(_) => GpuError::new_err(msg),
        rsnet::Error::Io { source, .. }
        | rsnet::Error::File {
            source: Some(source),
            ..
        } => os_error(source.kind(), msg),
        rsnet::Error::Other(_) => PyRuntimeError::new_err(msg),
        _ => PyValueError::new_err(msg),
    }
}

/// The `OSError` subclass Python raises for `kind`.
fn os_error(kind: std::io::ErrorKind, msg: String) -> PyErr {
    match kind {
        std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        std::io::ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
        _ => PyOSError::new_err(msg),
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
