//! `rsnet.RobotLoop`: the crate's frame → control loop ([`rsnet::RobotLoop`]: the GPU robot
//! loop on a hardware adapter, else perception and the planner on the CPU), built from the
//! same request as `rsnet map` ([`MapRequest`], given as a dict) for one camera.

use crate::arrays::rgb8;
use crate::engine::{default_weights, parse_backend};
use crate::errors::{poisoned, to_py, value_error};
use crate::planner::floats;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsnet::perception::session::{self, MapRequest, MapSession};
use rsnet::planner::State;
use rsnet::{LoopOptions, RobotLoop};
use std::path::PathBuf;
use std::sync::Mutex;

/// The frame → control loop for one camera.
///
/// RobotLoop(camera, image_size, *, ground=None, options=None, planner=None, iters=1,
///           weights=None, backend="auto")
///
/// camera: a camera YAML path or (fx, fy, cx, cy, height_m, pitch_deg), as map_image.
/// image_size: (width, height) of the frames.
/// ground: (range, half_width, res) or (x_min, x_max, y_min, y_max, res), metres (None:
///     (8, 4, 0.05)).
/// options: the rest of `rsnet map`'s options as a dict with the request's names and
///     defaults ("segmenter", "cell", "max_segments", "crops", "patch_px", "batch",
///     "costs" as [[class, cost], ...], "outliers", ...); an unknown name is an error.
/// planner: planner settings, as rsnet.Planner's config.
/// iters: MPPI iterations per frame. weights: a weights file (None: the bundled default).
/// backend: "auto" (the GPU loop on a hardware adapter, else the CPU), "cpu" or "gpu".
#[pyclass(name = "RobotLoop", module = "rsnet", frozen)]
pub struct PyRobotLoop {
    robot: Mutex<RobotLoop>,
    size: (usize, usize),
}

#[pymethods]
impl PyRobotLoop {
    #[new]
    #[pyo3(signature = (camera, image_size, *, ground=None, options=None, planner=None,
        iters=1, weights=None, backend="auto"))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        camera: &Bound<'_, PyAny>,
        image_size: (usize, usize),
        ground: Option<Vec<f32>>,
        options: Option<&Bound<'_, PyDict>>,
        planner: Option<&Bound<'_, PyDict>>,
        iters: usize,
        weights: Option<PathBuf>,
        backend: &str,
    ) -> PyResult<Self> {
        let choice = parse_backend(backend)?;
        let mut request: MapRequest = match options {
            None => MapRequest::default(),
            Some(d) => {
                for k in ["camera", "ground"] {
                    if d.contains(k)? {
                        return Err(value_error(format!(
                            "options: give {k} as RobotLoop's own argument"
                        )));
                    }
                }
                let json: String = py.import("json")?.call_method1("dumps", (d,))?.extract()?;
                serde_json::from_str(&json).map_err(|e| value_error(format!("options: {e}")))?
            }
        };
        request.camera = Some(crate::map::camera(camera)?);
        if let Some(g) = ground {
            request.ground = session::ground_rect(&g).map_err(to_py)?;
        }
        let cfg = crate::planner::config(py, planner)?;
        let robot = py
            .detach(|| -> rsnet::Result<RobotLoop> {
                let plan = request.prepare()?;
                let projection = plan.projection_for(image_size, "the frames", None)?;
                let w = match &weights {
                    Some(p) => rsnet::weights::load(p, None)?,
                    None => default_weights()?,
                };
                let session = MapSession::new(plan, &w)?;
                let opts = LoopOptions {
                    frame: session.frame_options(projection),
                    planner: cfg,
                    iters,
                };
                RobotLoop::new(&w, choice, opts, image_size)
            })
            .map_err(to_py)?;
        Ok(PyRobotLoop {
            robot: Mutex::new(robot),
            size: image_size,
        })
    }

    /// One frame (a uint8 (H, W, 3) RGB array of image_size) from the robot's pose
    /// (x, y, theta) towards goal (x, y), both in the frame's robot frame (m, rad).
    ///
    /// Returns a dict: "control" (2,) float32 [v, w] to apply now, "trajectory" (T + 1, 3)
    /// float32, "reached_goal", "distance_to_goal_m", "backend" ("cpu" or "gpu": where the
    /// frame ran), "note" (why the loop went to the CPU, or None), "readback_bytes", "ms"
    /// (dict: "segment", "host", "device", "total").
    fn step<'py>(
        &self,
        py: Python<'py>,
        image: &Bound<'py, PyAny>,
        start: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let img = rgb8(image, "image")?;
        if (img.width, img.height) != self.size {
            return Err(value_error(format!(
                "image is {}×{} but this loop is for {}×{} frames",
                img.width, img.height, self.size.0, self.size.1
            )));
        }
        let s = floats(start, 3, "start (x, y, theta)")?;
        let g = floats(goal, 2, "goal (x, y)")?;
        let state = State {
            x: s[0],
            y: s[1],
            theta: s[2],
        };
        let out = py.detach(|| -> PyResult<rsnet::gpu_loop::LoopOutput> {
            let mut r = self.robot.lock().map_err(|_| poisoned("RobotLoop"))?;
            r.step(&img, state, [g[0], g[1]], false).map_err(to_py)
        })?;
        let plan = &out.plan;
        let d = PyDict::new(py);
        d.set_item(
            "control",
            PyArray1::from_vec(py, vec![plan.control.v, plan.control.w]),
        )?;
        let poses = Array2::from_shape_vec(
            (plan.trajectory.len(), 3),
            plan.trajectory
                .iter()
                .flat_map(|p| [p.x, p.y, p.theta])
                .collect(),
        )
        .expect("3 per pose");
        d.set_item("trajectory", poses.into_pyarray(py))?;
        d.set_item("reached_goal", plan.reached_goal)?;
        d.set_item("distance_to_goal_m", plan.distance_to_goal_m)?;
        d.set_item("backend", out.backend.name())?;
        d.set_item("note", out.note.clone())?;
        d.set_item("readback_bytes", out.readback_bytes)?;
        let ms = PyDict::new(py);
        ms.set_item("segment", out.ms.segment)?;
        ms.set_item("host", out.ms.host)?;
        ms.set_item("device", out.ms.device)?;
        ms.set_item("total", out.ms.total)?;
        d.set_item("ms", ms)?;
        Ok(d)
    }

    /// Where the next frame runs: "cpu" or "gpu".
    #[getter]
    fn backend(&self) -> PyResult<&'static str> {
        let r = self.robot.lock().map_err(|_| poisoned("RobotLoop"))?;
        Ok(r.backend().name())
    }

    fn __repr__(&self) -> String {
        format!("rsnet.RobotLoop({}×{} frames)", self.size.0, self.size.1)
    }
}
