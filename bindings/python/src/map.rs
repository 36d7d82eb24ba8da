//! `rsnet.map_image`: one frame through the library's perception pipeline
//! (`perception::pipeline::process_frame`, what `rsnet map` runs), its layers as arrays.
//! This file only turns Python arguments into the pipeline's options and its results into
//! numpy arrays; the defaults are the library's (`SegmenterOptions`, `SlicParams`,
//! `FelzenszwalbParams`, `MapOptions`, `GroundParams`), which `rsnet map`'s defaults equal.

use crate::arrays::{describe, is_dtype, kind, rgb8, values};
use crate::engine::PyEngine;
use crate::errors::{to_py, value_error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArrayDescrMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsnet::perception::segments::Segmentation;
use rsnet::perception::session::{
    self, CameraSpec, MapRequest, MapSession, MaskSource, OutlierCost, PointSource, SegmenterChoice,
};
use rsnet::preprocess::Rgb8;
use std::collections::BTreeMap;
use std::path::PathBuf;

/// A `rows × cols` array of `v`.
fn grid<T>(rows: usize, cols: usize, v: Vec<T>) -> Array2<T> {
    Array2::from_shape_vec((rows, cols), v).expect("one value per cell")
}

/// A path or a str (not an ndarray), as a path.
fn path_of(obj: &Bound<'_, PyAny>) -> Option<PathBuf> {
    if describe(obj).is_some() {
        return None;
    }
    obj.extract().ok()
}

/// An image path (read as the CLI reads it) or a uint8 (H, W, 3) array.
fn image(obj: &Bound<'_, PyAny>) -> PyResult<Rgb8> {
    if describe(obj).is_some() {
        return rgb8(obj, "image");
    }
    let path = path_of(obj).ok_or_else(|| {
        value_error(format!(
            "image must be a path or a uint8 (H, W, 3) array, got {}",
            kind(obj)
        ))
    })?;
    rsnet::preprocess::load_image(&path).map_err(to_py)
}

/// Segment masks: a path (a folder of binary PNGs or one index image, as `--segments`) or
/// an integer (H, W) array of mask values.
fn masks(obj: &Bound<'_, PyAny>, background: Option<u32>) -> PyResult<MaskSource> {
    if let Some(path) = path_of(obj) {
        return Ok(MaskSource::File(path));
    }
    let a = obj.cast::<PyUntypedArray>().map_err(|_| {
        value_error(format!(
            "segments must be a mask path or an integer (H, W) array, got {}",
            kind(obj)
        ))
    })?;
    let shape = a.shape().to_vec();
    if !matches!(a.dtype().kind(), b'i' | b'u') || shape.len() != 2 {
        return Err(value_error(format!(
            "segments must be an integer array of shape (H, W) (one mask value per pixel), got {}",
            kind(obj)
        )));
    }
    if shape[0] == 0 || shape[1] == 0 {
        return Err(value_error("segments must not be empty"));
    }
    // Any integer dtype: mask values are read as u32, as the CLI reads mask PNGs.
    let lo: i128 = obj.call_method0("min")?.extract()?;
    let hi: i128 = obj.call_method0("max")?.extract()?;
    if lo < 0 || hi > i128::from(u32::MAX) {
        return Err(value_error(format!(
            "segments values must be in 0..=4294967295, got {lo}..={hi}"
        )));
    }
    let as_u32 = obj.call_method1("astype", ("uint32",))?;
    let (v, _) = values::<u32>(&as_u32, "segments")?;
    let s = Segmentation::from_values(shape[1], shape[0], &v, background).map_err(to_py)?;
    Ok(MaskSource::Given(s))
}

/// `--camera`: a camera YAML path, or (fx, fy, cx, cy, height_m, pitch_deg) of a forward
/// pinhole whose image size is the frame's.
pub(crate) fn camera(obj: &Bound<'_, PyAny>) -> PyResult<CameraSpec> {
    if let Some(path) = path_of(obj) {
        return Ok(CameraSpec::File(path));
    }
    let v: Vec<f64> = obj.extract().map_err(|_| {
        value_error(format!(
            "camera must be a camera YAML path or 6 numbers (fx, fy, cx, cy, height_m, pitch_deg), got {}",
            kind(obj)
        ))
    })?;
    let v: [f64; 6] = v.try_into().map_err(|v: Vec<f64>| {
        value_error(format!(
            "camera must be 6 numbers (fx, fy, cx, cy, height_m, pitch_deg), got {}",
            v.len()
        ))
    })?;
    Ok(CameraSpec::Pinhole(v))
}

/// `--points`: a .pcd/.ply path or an (N, 3) float array (robot frame, metres); non-finite
/// points are dropped, as the file reader drops them.
fn points(obj: &Bound<'_, PyAny>) -> PyResult<PointSource> {
    if let Some(path) = path_of(obj) {
        return Ok(PointSource::File(path));
    }
    let pts = {
        let shape = describe(obj).map(|(_, s)| s).unwrap_or_default();
        if shape.len() != 2 || shape[1] != 3 || !(is_dtype::<f32>(obj) || is_dtype::<f64>(obj)) {
            return Err(value_error(format!(
                "points must be a .pcd/.ply path or a float (N, 3) array, got {}",
                kind(obj)
            )));
        }
        if shape[0] > rsnet::perception::points::MAX_POINTS {
            return Err(value_error(format!(
                "points: {} points exceed the limit of {}",
                shape[0],
                rsnet::perception::points::MAX_POINTS
            )));
        }
        let as_f32 = obj.call_method1("astype", ("float32",))?;
        let (v, _) = values::<f32>(&as_f32, "points")?;
        v.chunks_exact(3)
            .map(|p| [p[0], p[1], p[2]])
            .filter(|p| p.iter().all(|x| x.is_finite()))
            .collect()
    };
    Ok(PointSource::Given(pts))
}

/// One frame through `rsnet map`'s pipeline, its layers as numpy arrays.
///
/// map_image(image, camera=None, *, segmenter=None, segments=None, background=None,
///           cell=64, max_segments=None, crops=None, patch_px=None, batch=None,
///           costs=None, outliers="unknown", resolution=0.05, ground=None,
///           points=None, engine=None, ...)
///
/// The same library code as `rsnet map IMAGE` (perception::pipeline::process_frame), with
/// the same defaults; each argument is the CLI option of the same name.
///
/// image: an image path (PNG/JPEG) or a uint8 (H, W, 3) RGB array.
/// camera: None for a top-down view at `resolution` m per pixel (the grid is the image,
///     origin at its bottom-left corner); a camera YAML path (ROS camera_info plus a pose)
///     or (fx, fy, cx, cy, height_m, pitch_deg) for a camera over flat ground, projected
///     onto the grid `ground`: (range, half_width, res) or (x_min, x_max, y_min, y_max,
///     res), metres (None: (8, 4, 0.05), as the CLI).
/// segmenter: "slic" (the default without segments), "felzenszwalb", "grid" (cells of
///     `cell` px) or "mask" (the default with segments). slic_segments, compactness,
///     slic_iters, fh_scale, fh_sigma, fh_min_size, merge_delta_e, work_side tune the
///     built-in segmenters (None: the library defaults 200, 10, 10, 300, 0.8, 100, 4, 640).
/// segments: a mask path (a folder of binary PNGs, or one index image) or an integer
///     (H, W) array, each distinct value one segment; `background` belongs to none.
/// max_segments: the network's budget of segments (None: 32). crops: crops per segment
///     (None: 2). patch_px: crop side (None: the weights' patch_px, else 64). batch:
///     patches per network pass (None: 64).
/// costs: {class: cost} overrides of the traversal costs (costmap_2d 0..=255).
/// outliers: what OOD-outlier segments cost: "unknown" (255) or "class".
/// points: a .pcd/.ply path or a float (N, 3) array (robot frame) painted onto the grid
///     (needs a camera); ground_distance, max_height (None: 0.1 m, 2 m) separate ground.
/// engine: an rsnet.Engine to run on (None: a new one on the bundled default, backend
///     "auto"); pass one to reuse it across calls.
///
/// Returns a dict. Image-aligned (H, W), as label_ids.png and segment_ids.png:
/// "label_ids" uint8 (class index, 255 none), "segment_ids" uint16 (65535 none). The
/// ground grid (rows, cols), row 0 the origin row (as rsnet.Planner takes it; costmap.png
/// is this flipped), as layer_*.npy: "cost" uint8 (costmap_2d), "label" float32 (class
/// index, NaN none), "friction" float32 (mu, NaN none), "friction_lo" float32 (the
/// conservative bound mu_lo, NaN none), "ood" float32 (OOD score, NaN none), "points" uint32; with "resolution" (m per cell) and "origin" (x, y of cell
/// (0, 0)'s lower-left corner). As segments.json: "segments" (one dict per segment:
/// "id", "mask_value", "area", "square", "crops", "skipped", "spectrum_index", "label",
/// "probabilities", "friction", "friction_lo", "ood", "outlier", "spread"), "labels", "class_costs",
/// "classified", "ood_outliers", "ood_threshold", "ood_fraction", "warnings", "patch_px",
/// "crops_per_segment", "backend", "trained", "ms"; "spectra" (M, 1550) float32 as
/// spectra.f32 (row = a segment's "spectrum_index"); with points, "cloud" (counts and
/// the fitted ground plane). Per-pixel friction: take `segments[segment_ids]`'s values.
/// The GIL is released while the pipeline runs.
#[pyfunction]
#[pyo3(signature = (image, camera=None, *, segmenter=None, segments=None, background=None,
    cell=64, slic_segments=None, compactness=None, slic_iters=None, fh_scale=None,
    fh_sigma=None, fh_min_size=None, merge_delta_e=None, max_segments=None, work_side=None,
    crops=None, patch_px=None, batch=None, costs=None, outliers="unknown", resolution=0.05,
    ground=None, points=None, ground_distance=None, max_height=None,
    engine=None))]
#[allow(clippy::too_many_arguments)]
pub fn map_image<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    camera: Option<&Bound<'py, PyAny>>,
    segmenter: Option<&str>,
    segments: Option<&Bound<'py, PyAny>>,
    background: Option<u32>,
    cell: usize,
    slic_segments: Option<usize>,
    compactness: Option<f32>,
    slic_iters: Option<usize>,
    fh_scale: Option<f32>,
    fh_sigma: Option<f32>,
    fh_min_size: Option<usize>,
    merge_delta_e: Option<f32>,
    max_segments: Option<usize>,
    work_side: Option<usize>,
    crops: Option<usize>,
    patch_px: Option<usize>,
    batch: Option<usize>,
    costs: Option<BTreeMap<String, i64>>,
    outliers: &str,
    resolution: f32,
    ground: Option<Vec<f32>>,
    points: Option<&Bound<'py, PyAny>>,
    ground_distance: Option<f32>,
    max_height: Option<f32>,
    engine: Option<Py<PyEngine>>,
) -> PyResult<Bound<'py, PyDict>> {
    // Everything cheap is checked before the weights are touched, as the CLI does: the
    // arguments become the library's request, whose rules are the CLI's.
    let mut overrides = Vec::new();
    for (name, c) in costs.unwrap_or_default() {
        let c = u8::try_from(c).map_err(|_| {
            value_error(format!(
                "costs[{name:?}] must be an integer 0..=255, got {c}"
            ))
        })?;
        overrides.push((name, c));
    }
    let outliers = match outliers {
        "unknown" => OutlierCost::Unknown,
        "class" => OutlierCost::Class,
        _ => {
            return Err(value_error(format!(
                "outliers must be \"unknown\" or \"class\", got {outliers:?}"
            )))
        }
    };
    let segmenter = match segmenter {
        None => None,
        Some("slic") => Some(SegmenterChoice::Slic),
        Some("felzenszwalb") => Some(SegmenterChoice::Felzenszwalb),
        Some("grid") => Some(SegmenterChoice::Grid),
        Some("mask") => Some(SegmenterChoice::Mask),
        Some(m) => {
            return Err(value_error(format!(
                "segmenter must be \"slic\", \"felzenszwalb\", \"grid\" or \"mask\", got {m:?}"
            )))
        }
    };
    // u32 fields: a value past u32 is out of the request's bounds as well
    let u32_of = |name: &str, v: usize| -> PyResult<u32> {
        u32::try_from(v)
            .map_err(|_| value_error(format!("{name} must be at most {}, got {v}", u32::MAX)))
    };
    let d = MapRequest::default();
    let request = MapRequest {
        segmenter,
        segments: segments.map(|s| masks(s, background)).transpose()?,
        background,
        cell: u32_of("cell", cell)?,
        slic_segments: slic_segments.unwrap_or(d.slic_segments),
        compactness: compactness.unwrap_or(d.compactness),
        slic_iters: slic_iters.unwrap_or(d.slic_iters),
        fh_scale: fh_scale.unwrap_or(d.fh_scale),
        fh_sigma: fh_sigma.unwrap_or(d.fh_sigma),
        fh_min_size: fh_min_size.unwrap_or(d.fh_min_size),
        merge_delta_e: merge_delta_e.unwrap_or(d.merge_delta_e),
        max_segments: max_segments.map_or(Ok(d.max_segments), |v| u32_of("max_segments", v))?,
        work_side: work_side.unwrap_or(d.work_side),
        crops: crops.map_or(Ok(d.crops), |v| u32_of("crops", v))?,
        patch_px: patch_px.map(|v| u32_of("patch_px", v)).transpose()?,
        batch: batch.map_or(Ok(d.batch), |v| u32_of("batch", v))?,
        costs: overrides,
        outliers,
        resolution,
        camera: camera.map(self::camera).transpose()?,
        ground: match &ground {
            Some(g) => session::ground_rect(g).map_err(to_py)?,
            None => d.ground,
        },
        points: points.map(self::points).transpose()?,
        ground_distance: ground_distance.unwrap_or(d.ground_distance),
        max_height: max_height.unwrap_or(d.max_height),
    };
    let plan = request.prepare().map_err(to_py)?;
    let img = self::image(image)?;
    let name = path_of(image).map_or("(array)".to_string(), |p| p.display().to_string());
    // the masks and the camera must fit the image
    plan.projection(&img, &name, None).map_err(to_py)?;
    let engine = match engine {
        Some(e) => e,
        None => Py::new(py, PyEngine::new_default(py)?)?,
    };
    let eng = engine.get();
    let (frame, session, backend) = py.detach(|| -> PyResult<_> {
        let mut e = eng.lock()?;
        let session = MapSession::new(plan, e.weights()).map_err(to_py)?;
        let (frame, _) = session
            .process(&mut e, &img, &name, None, |_, _| {})
            .map_err(to_py)?;
        Ok((frame, session, e.backend().name()))
    })?;
    let (rules, patch_px, crops, trained) = (
        session.rules(),
        session.map_options().patch_px,
        session.map_options().crops,
        session.trained(),
    );
    let maps = &frame.maps;
    let (w, h) = (img.width, img.height);
    let d = PyDict::new(py);
    d.set_item(
        "label_ids",
        grid(h, w, maps.label_ids().map_err(to_py)?).into_pyarray(py),
    )?;
    d.set_item(
        "segment_ids",
        grid(h, w, maps.segment_ids().map_err(to_py)?).into_pyarray(py),
    )?;
    let layers = &frame.layers;
    let (cols, rows) = (layers.cost.width(), layers.cost.height());
    d.set_item(
        "cost",
        grid(rows, cols, layers.cost.data().to_vec()).into_pyarray(py),
    )?;
    d.set_item(
        "label",
        grid(rows, cols, layers.label.clone()).into_pyarray(py),
    )?;
    d.set_item(
        "friction",
        grid(rows, cols, layers.friction.clone()).into_pyarray(py),
    )?;
    d.set_item(
        "friction_lo",
        grid(rows, cols, layers.friction_lo.clone()).into_pyarray(py),
    )?;
    d.set_item("ood", grid(rows, cols, layers.ood.clone()).into_pyarray(py))?;
    d.set_item(
        "points",
        grid(rows, cols, layers.points.clone()).into_pyarray(py),
    )?;
    d.set_item("resolution", layers.cost.resolution())?;
    let [ox, oy] = layers.cost.origin();
    d.set_item("origin", (ox, oy))?;
    let json = py.import("json")?;
    let to_py_json = |v: &serde_json::Value| -> PyResult<Bound<'py, PyAny>> {
        json.call_method1("loads", (v.to_string(),))
    };
    d.set_item(
        "segments",
        to_py_json(&serde_json::to_value(&maps.segments).expect("plain data"))?,
    )?;
    d.set_item("labels", maps.labels.clone())?;
    // as ints, not bytes
    let class_costs: Vec<u32> = rules.class_costs.iter().map(|&c| u32::from(c)).collect();
    d.set_item("class_costs", class_costs)?;
    d.set_item("classified", maps.classified())?;
    d.set_item("ood_outliers", maps.outliers())?;
    d.set_item("ood_threshold", maps.ood_threshold)?;
    d.set_item("ood_fraction", frame.ood_fraction)?;
    d.set_item("warnings", frame.warnings.clone())?;
    d.set_item("patch_px", patch_px)?;
    d.set_item("crops_per_segment", crops)?;
    d.set_item("backend", backend)?;
    d.set_item("trained", trained)?;
    d.set_item(
        "ms",
        to_py_json(&serde_json::to_value(frame.ms).expect("plain data"))?,
    )?;
    let b = rsnet::model::config::BANDS;
    let spectra = grid(maps.spectra.len() / b, b, maps.spectra.clone());
    d.set_item("spectra", spectra.into_pyarray(py))?;
    if let Some(c) = &frame.cloud {
        use rsnet::perception::points::PointKind;
        let count = |k| c.points.iter().filter(|p| p.kind == k).count();
        let cloud = serde_json::json!({
            "points": c.points.len(),
            "ground": count(PointKind::Ground),
            "obstacle": count(PointKind::Obstacle),
            "overhead": count(PointKind::Overhead),
            "behind_camera": c.behind_camera,
            "outside_image": c.outside_image,
            "outside_grid": c.outside_grid,
            "ground_plane": {"normal": c.plane.normal, "d": c.plane.d},
        });
        d.set_item("cloud", to_py_json(&cloud)?)?;
    }
    Ok(d)
}
