//! `rsnet.read_image`: an image file or its bytes decoded as the CLI decodes them
//! (`rsnet::preprocess`: PNG or JPEG by content, sizes over the crate's limits refused before
//! any pixel is decoded), so a batch job's "unreadable" is the CLI's.

use crate::errors::{to_py, value_error};
use numpy::ndarray::Array3;
use numpy::{IntoPyArray, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyBytes;
use rsnet::preprocess::{self, Rgb8};
use std::path::{Path, PathBuf};

/// read_image(source, name=None) -> (H, W, 3) uint8
///
/// source: a path (read as `rsnet infer` reads it: a regular file within the crate's image
///     size limit) or the file's bytes.
/// name: what error messages call bytes (a path or URI); default "<bytes>".
///
/// Raises ValueError for content that is not a readable PNG/JPEG (truncated, not an image,
/// a declared size over the limit, empty), FileNotFoundError / PermissionError / OSError
/// for a file that cannot be read. The GIL is released while decoding.
#[pyfunction]
#[pyo3(signature = (source, name=None))]
pub fn read_image<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    name: Option<PathBuf>,
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let img: Rgb8 = if let Ok(b) = source.cast::<PyBytes>() {
        let bytes = b.as_bytes();
        let name = name.unwrap_or_else(|| PathBuf::from("<bytes>"));
        let limit = &rsnet::io::IMAGE;
        if bytes.len() as u64 > limit.max_bytes {
            return Err(value_error(format!(
                "image {}: {} bytes is over the {}-byte {} limit",
                name.display(),
                bytes.len(),
                limit.max_bytes,
                limit.what
            )));
        }
        py.detach(|| decode(&name, bytes)).map_err(to_py)?
    } else {
        let path: PathBuf = source.extract().map_err(|_| {
            value_error(format!(
                "source must be a path or bytes, got {}",
                crate::arrays::kind(source)
            ))
        })?;
        py.detach(|| preprocess::load_image(&path)).map_err(to_py)?
    };
    let (w, h) = (img.width, img.height);
    let a = Array3::from_shape_vec((h, w, 3), img.data).expect("H × W × 3 bytes");
    Ok(a.into_pyarray(py))
}

fn decode(name: &Path, bytes: &[u8]) -> rsnet::Result<Rgb8> {
    let img = preprocess::decode_bytes_checked(name, bytes)?.into_rgb8();
    let (w, h) = img.dimensions();
    Rgb8::new(w as usize, h as usize, img.into_raw())
}
