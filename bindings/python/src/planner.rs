//! `rsnet.Planner`: the crate's Smooth-MPPI planner over a cost map.

use crate::arrays::{describe, is_dtype, kind, values};
use crate::engine::parse_backend;
use crate::errors::{poisoned, to_py, value_error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsnet::planner::{self, CostMap, Planner, PlannerConfig, State, Variant};
use std::path::PathBuf;
use std::sync::{Mutex, MutexGuard};

/// A cost map from a map YAML path, or a uint8 2-D array with its resolution and origin.
fn costmap(
    obj: &Bound<'_, PyAny>,
    resolution: Option<f32>,
    origin: Option<(f32, f32)>,
) -> PyResult<CostMap> {
    if describe(obj).is_none() {
        let path: PathBuf = obj.extract().map_err(|_| {
            value_error(format!(
                "costmap must be a map YAML path or a uint8 2-D numpy array, got {}",
                kind(obj)
            ))
        })?;
        if resolution.is_some() || origin.is_some() {
            return Err(value_error(
                "resolution and origin come from the map YAML; give them only with an array",
            ));
        }
        return CostMap::load(&path).map_err(to_py);
    }
    let shape = describe(obj).map(|(_, s)| s).unwrap_or_default();
    if !is_dtype::<u8>(obj) || shape.len() != 2 {
        return Err(value_error(format!(
            "costmap array must be uint8 of shape (height, width) with costmap_2d values, got {}",
            kind(obj)
        )));
    }
    let (Some(res), Some((ox, oy))) = (resolution, origin) else {
        return Err(value_error(
            "a costmap array needs resolution (m per cell) and origin (x, y of cell (0, 0)'s lower-left corner)",
        ));
    };
    let (cells, _) = values::<u8>(obj, "costmap")?;
    let mut map = CostMap::new(shape[1], shape[0], res, [ox, oy]).map_err(to_py)?;
    map.data_mut().copy_from_slice(&cells);
    Ok(map)
}

/// `PlannerConfig::for_variant` (the defaults `rsnet plan` starts from too) of the
/// variant `config` names ("smooth" unless given), with the fields `config` names replaced;
/// unknown fields are an error naming them.
pub(crate) fn config(
    py: Python<'_>,
    config: Option<&Bound<'_, PyDict>>,
) -> PyResult<PlannerConfig> {
    let Some(config) = config else {
        return Ok(PlannerConfig::default());
    };
    let json: String = py
        .import("json")?
        .call_method1("dumps", (config,))
        .and_then(|s| s.extract())
        .map_err(|e| {
            value_error(format!(
                "config must be a dict of numbers, booleans and strings: {e}"
            ))
        })?;
    let mut given: serde_json::Map<String, serde_json::Value> = serde_json::from_str(&json)
        .map_err(|e| value_error(format!("config must be a dict of numbers and strings: {e}")))?;
    let variant = match given.remove("variant") {
        None => Variant::Smooth,
        Some(v) => match v.as_str().map(str::to_lowercase).as_deref() {
            Some("smooth") => Variant::Smooth,
            Some("vanilla") => Variant::Vanilla,
            _ => {
                return Err(value_error(format!(
                    "config variant must be \"smooth\" or \"vanilla\", got {v}"
                )))
            }
        },
    };
    let mut merged = serde_json::to_value(PlannerConfig::for_variant(variant)).expect("plain data");
    let fields = merged.as_object_mut().expect("a struct");
    for (k, v) in given {
        if !fields.contains_key(&k) {
            let mut known: Vec<&str> = fields.keys().map(String::as_str).collect();
            known.push("variant");
            known.sort();
            return Err(value_error(format!(
                "config has no field {k:?} (fields: {})",
                known.join(", ")
            )));
        }
        fields.insert(k, v);
    }
    let cfg: PlannerConfig =
        serde_json::from_value(merged).map_err(|e| value_error(format!("config: {e}")))?;
    cfg.validate().map_err(to_py)?;
    Ok(cfg)
}

/// `n` finite numbers from a sequence.
pub(crate) fn floats(obj: &Bound<'_, PyAny>, n: usize, what: &str) -> PyResult<Vec<f32>> {
    let v: Vec<f32> = obj
        .extract()
        .map_err(|_| value_error(format!("{what} must be {n} numbers, got {}", kind(obj))))?;
    if v.len() != n {
        return Err(value_error(format!(
            "{what} must be {n} numbers, got {}",
            v.len()
        )));
    }
    Ok(v)
}

/// Smooth-MPPI planning over a terrain cost map (CPU or WGSL on the GPU).
///
/// Planner(costmap, resolution=None, origin=None, config=None, backend="auto")
///
/// costmap: path of a map YAML (ROS map_server style), or a uint8 (height, width) array
///     of costmap_2d values (0 free ... 252, 253/254 lethal, 255 unknown) whose row 0 is the
///     row at the origin (lowest y) and column 0 the lowest x; then resolution (m per cell)
///     and origin (x, y of cell (0, 0)'s lower-left corner, m) are required.
/// config: dict of planner settings replacing the defaults (samples, horizon, dt, v_max,
///     v_min, w_max, accel_v_max, accel_w_max, lambda, sigma_v, sigma_w, variant
///     "smooth"|"vanilla", w_goal, w_terminal, w_terrain, w_lethal, w_unknown, w_smooth,
///     w_forward, w_twirl, w_heading, goal_yaw, heading_radius, goal_tolerance, w_stop,
///     best_sample_fallback, seed, best_trajectory, shift; docs/planner.md). The
///     defaults are the library's PlannerConfig for the variant, the ones `rsnet plan`
///     starts from too (the paper's K = 1024, T = 100, dt = 0.05 s; "vanilla" changes the
///     noise and drops the smoothness cost); `rsnet plan` then sets shift False and
///     best_trajectory True, as offline planning from one pose, where the defaults here
///     (shift True) suit a control loop. The same settings and seed give the same plan as
///     `rsnet plan` (tested to 1e-6 over every control).
/// backend: "auto" (a usable hardware GPU, else the CPU), "cpu" or "gpu".
///
/// Between calls to plan() the planner keeps its warm start (shifted by one step when
/// config "shift" is true, the default for a control loop).
#[pyclass(name = "Planner", module = "rsnet", frozen)]
pub struct PyPlanner {
    planner: Mutex<Box<dyn Planner>>,
    backend: String,
}

impl PyPlanner {
    fn lock(&self) -> PyResult<MutexGuard<'_, Box<dyn Planner>>> {
        self.planner.lock().map_err(|_| poisoned("Planner"))
    }
}

#[pymethods]
impl PyPlanner {
    #[new]
    #[pyo3(signature = (costmap, resolution=None, origin=None, config=None, backend="auto"))]
    fn new(
        py: Python<'_>,
        costmap: &Bound<'_, PyAny>,
        resolution: Option<f32>,
        origin: Option<(f32, f32)>,
        config: Option<&Bound<'_, PyDict>>,
        backend: &str,
    ) -> PyResult<Self> {
        let choice = parse_backend(backend)?;
        let map = self::costmap(costmap, resolution, origin)?;
        let cfg = self::config(py, config)?;
        let p = py
            .detach(|| planner::new_planner(choice, cfg, &map))
            .map_err(to_py)?;
        Ok(PyPlanner {
            backend: p.backend(),
            planner: Mutex::new(p),
        })
    }

    /// One planning cycle from state (x, y, theta) towards goal (x, y) (m, rad).
    ///
    /// Returns a dict: "control" (2,) float32 [v, w] to apply now, "controls" (T, 2)
    /// float32 [v, w] per step, "trajectory" (T + 1, 3) float32 [x, y, theta] from the
    /// state, "min_cost" (the lowest rollout cost), "plan_cost" (the cost of "controls"),
    /// "plan_source" ("weighted_mean", or "best_sample" when the mean cost more),
    /// "reached_goal" (the trajectory ends within config "goal_tolerance"),
    /// "distance_to_goal_m" (from its last pose), "turns_back" (it came closer than it
    /// ends by more than the tolerance), "cycle" (the noise cycle counter) and, with config
    /// "best_trajectory", "best_trajectory" (T + 1, 3).
    fn plan<'py>(
        &self,
        py: Python<'py>,
        state: &Bound<'py, PyAny>,
        goal: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let s = floats(state, 3, "state (x, y, theta)")?;
        let g = floats(goal, 2, "goal (x, y)")?;
        let state = State {
            x: s[0],
            y: s[1],
            theta: s[2],
        };
        let plan = py.detach(|| -> PyResult<planner::Plan> {
            self.lock()?.plan(state, [g[0], g[1]]).map_err(to_py)
        })?;
        let poses = |p: &[State]| {
            Array2::from_shape_vec(
                (p.len(), 3),
                p.iter().flat_map(|s| [s.x, s.y, s.theta]).collect(),
            )
            .expect("3 per pose")
        };
        let d = PyDict::new(py);
        d.set_item(
            "control",
            PyArray1::from_vec(py, vec![plan.control.v, plan.control.w]),
        )?;
        let controls = Array2::from_shape_vec(
            (plan.controls.len(), 2),
            plan.controls.iter().flat_map(|c| [c.v, c.w]).collect(),
        )
        .expect("2 per step");
        d.set_item("controls", controls.into_pyarray(py))?;
        d.set_item("trajectory", poses(&plan.trajectory).into_pyarray(py))?;
        if let Some(b) = &plan.best_trajectory {
            d.set_item("best_trajectory", poses(b).into_pyarray(py))?;
        }
        d.set_item("min_cost", plan.min_cost)?;
        d.set_item("plan_cost", Some(plan.plan_cost).filter(|c| c.is_finite()))?;
        d.set_item(
            "plan_source",
            match plan.source {
                planner::PlanSource::WeightedMean => "weighted_mean",
                planner::PlanSource::BestSample => "best_sample",
            },
        )?;
        d.set_item("reached_goal", plan.reached_goal)?;
        d.set_item("distance_to_goal_m", plan.distance_to_goal_m)?;
        d.set_item("turns_back", plan.turns_back)?;
        d.set_item("cycle", plan.cycle)?;
        Ok(d)
    }

    /// Replaces the cost map (a YAML path, or an array with resolution and origin, as in
    /// the constructor). The warm start is kept.
    #[pyo3(signature = (costmap, resolution=None, origin=None))]
    fn set_costmap(
        &self,
        py: Python<'_>,
        costmap: &Bound<'_, PyAny>,
        resolution: Option<f32>,
        origin: Option<(f32, f32)>,
    ) -> PyResult<()> {
        let map = self::costmap(costmap, resolution, origin)?;
        py.detach(|| self.lock()?.set_costmap(&map).map_err(to_py))
    }

    /// Forgets the warm start: zero control sequence, zero last command, cycle 0.
    fn reset(&self) -> PyResult<()> {
        self.lock()?.reset();
        Ok(())
    }

    /// Where it runs (a one-line description).
    #[getter]
    fn backend(&self) -> String {
        self.backend.clone()
    }

    /// The configuration in use, as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let json = serde_json::to_string(self.lock()?.config()).expect("plain data");
        py.import("json")?.call_method1("loads", (json,))
    }

    fn __repr__(&self) -> String {
        format!("rsnet.Planner(backend={:?})", self.backend)
    }
}
