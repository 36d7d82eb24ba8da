//! `rsnet.map_image`: the `rsnet map` step (segments → largest squares → inference →
//! image-aligned layers → ground cost grid) on the crate's `perception` code.

use crate::arrays::{describe, kind, rgb8, values};
use crate::engine::PyEngine;
use crate::errors::{to_py, value_error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArrayDescrMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsnet::perception::ground::{ground_grid, PinholeCamera, Projection};
use rsnet::perception::segments::Segmentation;
use rsnet::perception::{self, pixel_layers as layers, CostRules, MapOptions};
use rsnet::preprocess::Rgb8;
use std::collections::HashMap;
use std::path::PathBuf;

/// An image-aligned layer as an (H, W) array.
fn grid<T>(h: usize, w: usize, v: Vec<T>) -> Array2<T> {
    Array2::from_shape_vec((h, w), v).expect("one value per pixel")
}

/// An image path (read as the CLI reads it) or a uint8 (H, W, 3) array.
fn image(obj: &Bound<'_, PyAny>) -> PyResult<Rgb8> {
    if describe(obj).is_some() {
        return rgb8(obj, "image");
    }
    let path: PathBuf = obj.extract().map_err(|_| {
        value_error(format!(
            "image must be a path or a uint8 (H, W, 3) array, got {}",
            kind(obj)
        ))
    })?;
    rsnet::preprocess::load_image(&path).map_err(to_py)
}

/// A mask path or an integer (H, W) array of mask values; None: a grid of `cell` pixels.
fn segmentation(
    obj: Option<&Bound<'_, PyAny>>,
    background: Option<u32>,
    cell: usize,
    img: &Rgb8,
) -> PyResult<Segmentation> {
    let Some(obj) = obj else {
        return Segmentation::grid(img.width, img.height, cell).map_err(to_py);
    };
    let seg = match obj.cast::<PyUntypedArray>() {
        Err(_) => {
            let path: PathBuf = obj.extract().map_err(|_| {
                value_error(format!(
                    "segments must be a mask path or an integer (H, W) array, got {}",
                    kind(obj)
                ))
            })?;
            Segmentation::load(&path, background).map_err(to_py)?
        }
        Ok(a) => {
            let shape = a.shape().to_vec();
            if !matches!(a.dtype().kind(), b'i' | b'u') || shape.len() != 2 {
                return Err(value_error(format!(
                    "segments must be an integer array of shape (H, W) (one mask value per pixel), got {}",
                    kind(obj)
                )));
            }
            // Any integer dtype: mask values are read as u32, as the CLI reads mask PNGs.
            let as_u32 = obj.call_method1("astype", ("uint32",))?;
            let mins: i64 = obj.call_method0("min")?.extract()?;
            let maxs: i64 = obj.call_method0("max")?.extract()?;
            if mins < 0 || maxs > u32::MAX as i64 {
                return Err(value_error(format!(
                    "segments values must be in 0..=4294967295, got {mins}..={maxs}"
                )));
            }
            let (v, _) = values::<u32>(&as_u32, "segments")?;
            Segmentation::from_values(shape[1], shape[0], &v, background).map_err(to_py)?
        }
    };
    if (seg.width(), seg.height()) != (img.width, img.height) {
        return Err(value_error(format!(
            "the segment mask is {}×{} but the image is {}×{}",
            seg.width(),
            seg.height(),
            img.width,
            img.height
        )));
    }
    Ok(seg)
}

/// Top-down at `resolution` m/pixel, or through `camera` onto the `ground` grid.
fn projection(
    camera: Option<Vec<f32>>,
    ground: (f32, f32, f32),
    resolution: f32,
) -> PyResult<Projection> {
    let Some(c) = camera else {
        if !(resolution.is_finite() && resolution > 0.0) {
            return Err(value_error(format!(
                "resolution must be finite and > 0 (got {resolution})"
            )));
        }
        return Ok(Projection::TopDown { resolution });
    };
    if c.len() != 6 {
        return Err(value_error(format!(
            "camera must be 6 numbers (fx, fy, cx, cy, height_m, pitch_deg), got {}",
            c.len()
        )));
    }
    let camera = PinholeCamera {
        fx: c[0],
        fy: c[1],
        cx: c[2],
        cy: c[3],
        height: c[4],
        pitch: c[5].to_radians(),
    };
    camera.validate().map_err(to_py)?;
    Ok(Projection::Camera {
        camera,
        range: ground.0,
        half_width: ground.1,
        resolution: ground.2,
    })
}

/// The `rsnet map` step on one image, its layers returned as arrays.
///
/// image: an image path (PNG/JPEG) or a uint8 (H, W, 3) array.
/// camera: None for a top-down view at `resolution` m/pixel (origin at the image's
///     bottom-left corner), or (fx, fy, cx, cy, height_m, pitch_deg) for a pinhole camera
///     over flat ground, projected onto the grid `ground` = (range_m, half_width_m, res_m).
/// segments: a mask path or an integer (H, W) array (each distinct value one segment;
///     `background` marks pixels in none); None: a grid of `cell` pixels.
/// min_side: segments whose largest square is smaller stay unclassified.
/// costs: {class: cost} overrides of the per-class traversal costs (costmap_2d 0..=255).
/// outliers: "unknown" (OOD outliers cost 255) or "class" (their class's cost).
/// engine: an rsnet.Engine to run on (None: a new one on the bundled default, backend
///     "auto"); pass one to reuse it across calls.
///
/// Returns a dict of image-aligned (H, W) arrays "segment_ids" uint16 (65535 none),
/// "label_ids" uint8 (255 none), "friction" float32 (NaN none), "ood" float32 (NaN
/// none), "outlier" bool; the ground grid "cost" uint8 (rows from the origin row, as
/// rsnet.Planner takes it) with "cost_resolution" and "cost_origin"; "labels",
/// "class_costs", "segments" (one dict per segment, as the CLI's segments.json), "spectra"
/// (M, 1550) float32 (row = a segment's "spectrum_index"), "ood_threshold", "backend",
/// "trained". The GIL is released while the network runs.
#[pyfunction]
#[pyo3(signature = (image, camera=None, *, ground=(8.0, 4.0, 0.05), resolution=0.05,
    segments=None, background=None, cell=64, min_side=16, costs=None, outliers="unknown",
    batch=16, engine=None))]
#[allow(clippy::too_many_arguments)]
pub fn map_image<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    camera: Option<Vec<f32>>,
    ground: (f32, f32, f32),
    resolution: f32,
    segments: Option<&Bound<'py, PyAny>>,
    background: Option<u32>,
    cell: usize,
    min_side: usize,
    costs: Option<HashMap<String, i64>>,
    outliers: &str,
    batch: usize,
    engine: Option<Py<PyEngine>>,
) -> PyResult<Bound<'py, PyDict>> {
    // Everything cheap is checked before the network runs, as the CLI does.
    let proj = projection(camera, ground, resolution)?;
    let mut overrides = Vec::new();
    for (name, c) in costs.unwrap_or_default() {
        let c = u8::try_from(c).map_err(|_| {
            value_error(format!(
                "costs[{name:?}] must be an integer 0..=255, got {c}"
            ))
        })?;
        overrides.push((name, c));
    }
    overrides.sort();
    let outlier_class = match outliers {
        "unknown" => false,
        "class" => true,
        _ => {
            return Err(value_error(format!(
                "outliers must be \"unknown\" or \"class\", got {outliers:?}"
            )))
        }
    };
    if cell == 0 || batch == 0 {
        return Err(value_error("cell and batch must be at least 1"));
    }
    let img = self::image(image)?;
    let seg = segmentation(segments, background, cell, &img)?;
    layers::check_segmentation(&seg).map_err(to_py)?;
    let engine = match engine {
        Some(e) => e,
        None => Py::new(py, PyEngine::new_default(py)?)?,
    };
    let eng = engine.get();
    let opts = MapOptions { min_side, batch };
    let (w, h) = (img.width, img.height);
    let (maps, rules, cost, backend, trained, p99) = py.detach(|| -> PyResult<_> {
        let mut e = eng.lock()?;
        let labels = layers::terrain_labels(e.weights()).map_err(to_py)?;
        let mut rules = CostRules::for_labels(&labels, &overrides).map_err(to_py)?;
        if outlier_class {
            rules.outlier = None;
        }
        let ood = rsnet::ood::OodStats::from_meta(&e.weights().meta).map_err(to_py)?;
        let maps = perception::map_image(&mut e, &img, seg, &opts, |_, _| {}).map_err(to_py)?;
        let cost = ground_grid(&proj, w, h, |x, y| rules.cost(&maps, x, y)).map_err(to_py)?;
        Ok((
            maps,
            rules,
            cost,
            e.backend().name(),
            e.weights().meta.trained,
            ood.map(|s| s.train_p99),
        ))
    })?;
    let d = PyDict::new(py);
    d.set_item(
        "segment_ids",
        grid(h, w, layers::segment_ids(&maps)).into_pyarray(py),
    )?;
    d.set_item(
        "label_ids",
        grid(h, w, layers::label_ids(&maps)).into_pyarray(py),
    )?;
    d.set_item(
        "friction",
        grid(h, w, layers::friction(&maps)).into_pyarray(py),
    )?;
    d.set_item("ood", grid(h, w, layers::ood(&maps)).into_pyarray(py))?;
    d.set_item(
        "outlier",
        grid(h, w, layers::outlier(&maps)).into_pyarray(py),
    )?;
    let cells = Array2::from_shape_vec((cost.height(), cost.width()), cost.data().to_vec())
        .expect("one cost per cell");
    d.set_item("cost", cells.into_pyarray(py))?;
    d.set_item("cost_resolution", cost.resolution())?;
    d.set_item("cost_origin", (cost.origin()[0], cost.origin()[1]))?;
    d.set_item("labels", maps.labels.clone())?;
    // as ints, not bytes
    let class_costs: Vec<u32> = rules.class_costs.iter().map(|&c| u32::from(c)).collect();
    d.set_item("class_costs", class_costs)?;
    let seg_json = serde_json::to_string(&maps.segments).expect("plain data");
    d.set_item(
        "segments",
        py.import("json")?.call_method1("loads", (seg_json,))?,
    )?;
    let b = rsnet::model::config::BANDS;
    let spectra =
        Array2::from_shape_vec((maps.spectra.len() / b, b), maps.spectra).expect("BANDS per row");
    d.set_item("spectra", spectra.into_pyarray(py))?;
    d.set_item("ood_threshold", p99)?;
    d.set_item("backend", backend)?;
    d.set_item("trained", trained)?;
    Ok(d)
}
