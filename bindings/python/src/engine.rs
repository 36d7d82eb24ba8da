//! `rsnet.Engine`: weights loaded once, batches of patches to spectra, terrain, friction and
//! the OOD score.

use crate::arrays::{describe, is_dtype, is_sequence, kind, rgb8, values};
use crate::errors::{poisoned, to_py, value_error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rsnet::engine::{BackendChoice, Engine};
use rsnet::model::config::{wavelength_nm, BANDS};
use rsnet::ood::OodStats;
use rsnet::preprocess::Rgb8;
use rsnet::weights::{self, Weights};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard};

/// The bundled default weights, compiled in so that an installed wheel carries them.
static BUNDLED_WEIGHTS: &[u8] = include_bytes!("../../../weights/rsnet-default.safetensors");

/// The bundled default: `$RSNET_WEIGHTS_DIR`'s file when that is set (as for the CLI),
/// else the copy compiled into the package.
pub(crate) fn default_weights() -> rsnet::Result<Weights> {
    if std::env::var_os("RSNET_WEIGHTS_DIR").is_some() {
        return weights::load_default();
    }
    weights::load_bytes(
        BUNDLED_WEIGHTS,
        Path::new(&format!(
            "{} (bundled with the rsnet package)",
            weights::DEFAULT_FILE
        )),
        None,
    )
}

/// `"auto"`, `"cpu"` or `"gpu"`.
pub fn parse_backend(s: &str) -> PyResult<BackendChoice> {
    match s {
        "auto" => Ok(BackendChoice::Auto),
        "cpu" => Ok(BackendChoice::Cpu),
        "gpu" => Ok(BackendChoice::Gpu),
        _ => Err(value_error(format!(
            "backend must be \"auto\", \"cpu\" or \"gpu\", got {s:?}"
        ))),
    }
}

/// The RS-Net network, loaded once and run on batches of RGB patches.
///
/// Engine(weights=None, backend="auto", precision="f32")
///
/// weights: path of a weights file (the engine's .safetensors, a reference-layout
///     .safetensors or a torch.save .pth); None takes the bundled trained default
///     (or the file in $RSNET_WEIGHTS_DIR when that is set).
/// backend: "auto" (a hardware GPU when one is usable, else the CPU), "cpu" or "gpu"
///     (an error, rsnet.GpuError, when no adapter is usable).
/// precision: "f32", the only one the engine computes in for now.
///
/// One engine may be shared by threads: calls run one at a time on it, with the GIL
/// released, so other Python threads run meanwhile. For parallel inference make one
/// engine per thread or process.
#[pyclass(name = "Engine", module = "rsnet", frozen)]
pub struct PyEngine {
    engine: Mutex<Engine>,
    ood: Option<OodStats>,
    labels: Option<Vec<String>>,
    trained: bool,
    source: String,
    origin: String,
    input_size: usize,
    backend: &'static str,
    note: Option<String>,
}

/// What one `infer` call computed, before it becomes Python objects.
struct Inferred {
    n: usize,
    spectrum: Vec<f32>,
    probs: Option<Vec<f32>>,
    classes: Vec<usize>,
    friction: Option<Vec<f32>>,
    /// μ_lo per patch, when the weights carry the bound.
    friction_lo: Option<Vec<f32>>,
    ood: Option<Vec<f32>>,
    backend: &'static str,
}

/// Patches as images or as an already normalised tensor.
enum Batch {
    Images(Vec<Rgb8>),
    Tensor { data: Vec<f32>, n: usize },
}

impl PyEngine {
    /// The engine, locked for one call.
    pub fn lock(&self) -> PyResult<MutexGuard<'_, Engine>> {
        self.engine.lock().map_err(|_| poisoned("Engine"))
    }

    /// Reads `images` (see `infer`) into a batch.
    fn batch(&self, images: &Bound<'_, PyAny>) -> PyResult<Batch> {
        let s = self.input_size;
        if let Some((dt, shape)) = describe(images) {
            if is_dtype::<u8>(images) && shape.len() == 3 {
                return Ok(Batch::Images(vec![rgb8(images, "images")?]));
            }
            if is_dtype::<u8>(images) && shape.len() == 4 {
                let mut out = Vec::with_capacity(shape[0]);
                for i in 0..shape[0] {
                    out.push(rgb8(&images.get_item(i)?, &format!("images[{i}]"))?);
                }
                return nonempty(out);
            }
            if is_dtype::<f32>(images) {
                if shape.len() != 4 || shape[1] != 3 || shape[2] != s || shape[3] != s {
                    return Err(value_error(format!(
                        "a float32 batch must have shape (N, 3, {s}, {s}) (normalised (x/255 - 0.5)/0.5, CHW), got {shape:?}"
                    )));
                }
                let (data, _) = values::<f32>(images, "images")?;
                return Ok(Batch::Tensor { data, n: shape[0] });
            }
            if !is_sequence(images) {
                return Err(value_error(format!(
                    "images must be a uint8 (H, W, 3) image, a uint8 (N, H, W, 3) batch, a list of uint8 images or a float32 (N, 3, {s}, {s}) tensor; got dtype {dt} and shape {shape:?}"
                )));
            }
        }
        if !is_sequence(images) {
            return Err(value_error(format!(
                "images must be a uint8 (H, W, 3) numpy array, a list of them or a float32 (N, 3, {s}, {s}) array, got {}",
                kind(images)
            )));
        }
        let mut out = Vec::new();
        for (i, item) in images.try_iter()?.enumerate() {
            out.push(rgb8(&item?, &format!("images[{i}]"))?);
        }
        nonempty(out)
    }
}

fn nonempty(v: Vec<Rgb8>) -> PyResult<Batch> {
    if v.is_empty() {
        return Err(value_error("images is empty: give at least one image"));
    }
    Ok(Batch::Images(v))
}

/// Runs `batch` in chunks of `chunk` patches (bounded memory whatever the caller passes).
fn run(
    engine: &mut Engine,
    ood: Option<&OodStats>,
    batch: Batch,
    chunk: usize,
) -> rsnet::Result<Inferred> {
    let s = engine.input_size();
    let per = 3 * s * s;
    let n = match &batch {
        Batch::Images(v) => v.len(),
        Batch::Tensor { n, .. } => *n,
    };
    let mut r = Inferred {
        n,
        spectrum: Vec::with_capacity(n * BANDS),
        probs: None,
        classes: Vec::new(),
        friction: None,
        friction_lo: None,
        ood: ood.map(|_| Vec::with_capacity(n)),
        backend: "cpu",
    };
    let mut start = 0;
    while start < n {
        let end = (start + chunk).min(n);
        let out = match &batch {
            Batch::Images(v) => engine.run_images(&v[start..end])?,
            Batch::Tensor { data, .. } => {
                engine.run_tensor(&data[start * per..end * per], end - start)?
            }
        };
        // a batch redone on the CPU after a GPU failure says "cpu"; one such chunk does
        if start == 0 || out.backend.name() == "cpu" {
            r.backend = out.backend.name();
        }
        r.spectrum.extend_from_slice(&out.raw.spectrum);
        if let Some(p) = &out.raw.terrain_probs {
            r.probs.get_or_insert_with(Vec::new).extend_from_slice(p);
        }
        if let Some(f) = &out.raw.friction {
            r.friction.get_or_insert_with(Vec::new).extend_from_slice(f);
        }
        for i in 0..out.len() {
            if let Some(k) = out.terrain_class(i) {
                r.classes.push(k);
            }
            if let Some(lo) = out.friction_lo(i) {
                r.friction_lo.get_or_insert_with(Vec::new).push(lo);
            }
            if let (Some(st), Some(scores)) = (ood, r.ood.as_mut()) {
                scores.push(st.score(out.xf_stats(i))?);
            }
        }
        start = end;
    }
    Ok(r)
}

impl PyEngine {
    /// An engine on the bundled default weights, backend "auto".
    pub fn new_default(py: Python<'_>) -> PyResult<Self> {
        PyEngine::open(py, None, BackendChoice::Auto)
    }

    fn open(py: Python<'_>, weights: Option<PathBuf>, choice: BackendChoice) -> PyResult<Self> {
        let engine = py
            .detach(|| {
                let w = match &weights {
                    Some(p) => weights::load(p, None)?,
                    None => default_weights()?,
                };
                Engine::new(w, choice)
            })
            .map_err(to_py)?;
        let meta = &engine.weights().meta;
        if !meta.trained {
            let msg = format!(
                "rsnet: weights {}: {} — outputs are not meaningful",
                engine.weights().origin,
                meta.source
            );
            let msg = std::ffi::CString::new(msg).unwrap_or_default();
            PyErr::warn(
                py,
                &py.get_type::<pyo3::exceptions::PyRuntimeWarning>(),
                &msg,
                1,
            )?;
        }
        Ok(PyEngine {
            ood: OodStats::from_meta(meta).map_err(to_py)?,
            labels: meta.labels.clone(),
            trained: meta.trained,
            source: meta.source.clone(),
            origin: engine.weights().origin.clone(),
            input_size: engine.input_size(),
            backend: engine.backend().name(),
            note: engine.note().map(str::to_string),
            engine: Mutex::new(engine),
        })
    }
}

#[pymethods]
impl PyEngine {
    #[new]
    #[pyo3(signature = (weights=None, backend="auto", precision="f32"))]
    fn new(
        py: Python<'_>,
        weights: Option<PathBuf>,
        backend: &str,
        precision: &str,
    ) -> PyResult<Self> {
        let choice = parse_backend(backend)?;
        if precision != "f32" {
            return Err(value_error(format!(
                "precision {precision:?} is not available: the engine computes in f32 only for now (bf16 is not implemented yet); use precision=\"f32\""
            )));
        }
        PyEngine::open(py, weights, choice)
    }

    /// Runs the network on patches.
    ///
    /// images: one uint8 (H, W, 3) RGB image, a uint8 (N, H, W, 3) batch, a list of uint8
    ///     images of any sizes (each is resized to the network input as the CLI does), or a
    ///     float32 (N, 3, S, S) array already normalised ((x/255 - 0.5)/0.5, S = input_size).
    /// batch_size: patches per pass of the network (memory stays bounded).
    ///
    /// Returns a dict: "spectrum" (N, 1550) float32; with a terrain head "terrain_probs"
    /// (N, K) float32, "labels" (K names), "terrain" (N names); with a friction head
    /// "friction" (N,) float32 (μ̂) and, when the weights carry the bound, "friction_lo"
    /// (N,) float32 (the conservative μ_lo); with OOD statistics "ood_score" (N,) float32,
    /// "ood_outlier" (N,) bool and "ood_threshold" (the training split's 99th percentile);
    /// and "backend" ("cpu" or "gpu"), "trained" (bool). The GIL is released meanwhile.
    #[pyo3(signature = (images, batch_size=16))]
    fn infer<'py>(
        &self,
        py: Python<'py>,
        images: &Bound<'py, PyAny>,
        batch_size: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        if batch_size == 0 {
            return Err(value_error("batch_size must be at least 1"));
        }
        let batch = self.batch(images)?;
        let ood = self.ood.as_ref();
        let r = py.detach(|| -> PyResult<Inferred> {
            let mut e = self.lock()?;
            run(&mut e, ood, batch, batch_size).map_err(to_py)
        })?;
        let d = PyDict::new(py);
        let n = r.n;
        let spectrum = Array2::from_shape_vec((n, BANDS), r.spectrum).expect("N × BANDS");
        d.set_item("spectrum", spectrum.into_pyarray(py))?;
        if let (Some(p), Some(labels)) = (r.probs, &self.labels) {
            let k = labels.len();
            let p = Array2::from_shape_vec((n, k), p).expect("N × K");
            d.set_item("terrain_probs", p.into_pyarray(py))?;
            d.set_item("labels", PyList::new(py, labels)?)?;
            let names: Vec<&str> = r.classes.iter().map(|&c| labels[c].as_str()).collect();
            d.set_item("terrain", PyList::new(py, names)?)?;
        }
        if let Some(f) = r.friction {
            d.set_item("friction", PyArray1::from_vec(py, f))?;
        }
        if let Some(f) = r.friction_lo {
            d.set_item("friction_lo", PyArray1::from_vec(py, f))?;
        }
        if let (Some(scores), Some(st)) = (r.ood, &self.ood) {
            let outlier: Vec<bool> = scores
                .iter()
                .map(|&s| f64::from(s) > st.train_p99)
                .collect();
            d.set_item("ood_score", PyArray1::from_vec(py, scores))?;
            d.set_item("ood_outlier", PyArray1::from_vec(py, outlier))?;
            d.set_item("ood_threshold", st.train_p99)?;
        }
        d.set_item("backend", r.backend)?;
        d.set_item("trained", self.trained)?;
        Ok(d)
    }

    /// Wavelength of each of the 1550 bands (nm), float32.
    #[getter]
    fn wavelengths_nm<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_vec(py, (0..BANDS).map(wavelength_nm).collect())
    }

    /// Terrain class names (None when the weights have no terrain head).
    #[getter]
    fn labels(&self) -> Option<Vec<String>> {
        self.labels.clone()
    }

    /// Whether the weights are trained (False for the seeded initialisation).
    #[getter]
    fn trained(&self) -> bool {
        self.trained
    }

    /// The backend the engine opened on: "cpu" or "gpu".
    #[getter]
    fn backend(&self) -> &'static str {
        self.backend
    }

    /// Which adapter runs the network, or why "auto" chose the CPU (None for "cpu").
    #[getter]
    fn backend_note(&self) -> Option<String> {
        self.note.clone()
    }

    /// Side of the network input (pixels); images are resized to it.
    #[getter]
    fn input_size(&self) -> usize {
        self.input_size
    }

    /// Where the weights came from (their "source" metadata).
    #[getter]
    fn source(&self) -> String {
        self.source.clone()
    }

    /// The 99th-percentile OOD score of the training split (None without OOD statistics).
    #[getter]
    fn ood_threshold(&self) -> Option<f64> {
        self.ood.as_ref().map(|s| s.train_p99)
    }

    fn __repr__(&self) -> String {
        format!(
            "rsnet.Engine(weights={:?}, backend={:?}, input_size={}, labels={:?}, trained={})",
            self.origin,
            self.backend,
            self.input_size,
            self.labels.as_deref().unwrap_or_default(),
            if self.trained { "True" } else { "False" }
        )
    }
}
