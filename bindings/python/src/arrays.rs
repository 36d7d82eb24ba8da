//! numpy arrays in: checked for dtype and shape (a `ValueError` naming what was expected)
//! and copied into the crate's types, so the crate computes without holding the GIL.

use crate::errors::value_error;
use numpy::{
    dtype, Element, PyArrayDescrMethods, PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::prelude::*;
use rsnet::preprocess::Rgb8;

/// An ndarray's dtype and shape, or `None` when `obj` is not an ndarray.
pub fn describe(obj: &Bound<'_, PyAny>) -> Option<(String, Vec<usize>)> {
    let a = obj.cast::<PyUntypedArray>().ok()?;
    let name = a
        .dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into());
    Some((name, a.shape().to_vec()))
}

/// Whether `obj` is an ndarray of element type `T`.
pub fn is_dtype<T: Element>(obj: &Bound<'_, PyAny>) -> bool {
    obj.cast::<PyUntypedArray>()
        .is_ok_and(|a| a.dtype().is_equiv_to(&dtype::<T>(obj.py())))
}

/// The values of an ndarray of `T` in C order (any strides), with its shape.
pub fn values<T: Element + Copy>(
    obj: &Bound<'_, PyAny>,
    what: &str,
) -> PyResult<(Vec<T>, Vec<usize>)> {
    let a: PyReadonlyArrayDyn<'_, T> = obj.extract().map_err(|_| {
        value_error(format!(
            "{what} must be a numpy array of {}, got {}",
            std::any::type_name::<T>(),
            kind(obj)
        ))
    })?;
    let shape = a.shape().to_vec();
    let v = match a.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => a.as_array().iter().copied().collect(),
    };
    Ok((v, shape))
}

/// "a uint8 array of shape (2, 3)" or the Python type's name.
pub fn kind(obj: &Bound<'_, PyAny>) -> String {
    match describe(obj) {
        Some((d, s)) => format!("an array of dtype {d} and shape {s:?}"),
        None => format!(
            "a {}",
            obj.get_type()
                .name()
                .map(|n| n.to_string())
                .unwrap_or_else(|_| "?".into())
        ),
    }
}

/// One `uint8` H×W×3 image.
pub fn rgb8(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Rgb8> {
    let shape = describe(obj).map(|(_, s)| s);
    match shape {
        Some(s) if is_dtype::<u8>(obj) && s.len() == 3 && s[2] == 3 && s[0] > 0 && s[1] > 0 => {
            let (v, _) = values::<u8>(obj, what)?;
            Rgb8::new(s[1], s[0], v).map_err(crate::errors::to_py)
        }
        _ => Err(value_error(format!(
            "{what} must be a uint8 array of shape (H, W, 3) with H, W >= 1, got {}",
            kind(obj)
        ))),
    }
}

/// Whether `obj` is a list or tuple (or a 1-D object array, as Ray gives ragged images).
pub fn is_sequence(obj: &Bound<'_, PyAny>) -> bool {
    obj.cast::<pyo3::types::PyList>().is_ok()
        || obj.cast::<pyo3::types::PyTuple>().is_ok()
        || (is_dtype::<Py<PyAny>>(obj) && describe(obj).is_some_and(|(_, s)| s.len() == 1))
}
