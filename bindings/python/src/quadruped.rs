//! `rsnet.QuadrupedMpc`: the crate's friction-cone MPC (`rsnet::quadruped::mpc`, Clarabel,
//! exact second-order cones) for a control loop written in Python, e.g. one driving an
//! articulated robot in MuJoCo. Conversion only: the QP is the library's.

use crate::arrays::{kind, values};
use crate::errors::{poisoned, value_error};
use numpy::ndarray::{Array2, Array3};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rsnet::quadruped::model::{BodyState, Robot};
use rsnet::quadruped::mpc::{Cone, Mpc, MpcConfig, MpcProblem, Reference, SolveStatus};
use std::sync::{Mutex, MutexGuard};

/// `obj` as float64 values of shape `shape` (anything `numpy.asarray` takes).
fn floats(obj: &Bound<'_, PyAny>, shape: &[usize], what: &str) -> PyResult<Vec<f64>> {
    let np = obj.py().import("numpy")?;
    let arr = np.call_method1("asarray", (obj, "float64")).map_err(|_| {
        value_error(format!(
            "{what} must be numbers of shape {shape:?}, got {}",
            kind(obj)
        ))
    })?;
    let (v, s) = values::<f64>(&arr, what)?;
    if s != shape {
        return Err(value_error(format!(
            "{what} must have shape {shape:?}, got {s:?}"
        )));
    }
    if v.iter().any(|x| !x.is_finite()) {
        return Err(value_error(format!("{what} must be finite")));
    }
    Ok(v)
}

fn vec3(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<nalgebra::Vector3<f64>> {
    let v = floats(obj, &[3], what)?;
    Ok(nalgebra::Vector3::new(v[0], v[1], v[2]))
}

/// The contact schedule: (4,) flags repeated over the horizon, or (k, 4) flags per step.
fn schedule(obj: &Bound<'_, PyAny>, horizon: usize) -> PyResult<Vec<[bool; 4]>> {
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("asarray", (obj, "bool"))
        .map_err(|_| value_error(format!("contacts must be booleans, got {}", kind(obj))))?;
    let (v, s) = values::<bool>(&arr, "contacts")?;
    let rows = match s.as_slice() {
        [4] => vec![[v[0], v[1], v[2], v[3]]; horizon],
        [k, 4] if *k >= 1 => v.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
        _ => {
            return Err(value_error(format!(
                "contacts must have shape (4,) (now, repeated over the horizon) or (k, 4) (per step, the last repeated), got {s:?}"
            )))
        }
    };
    Ok(rows)
}

/// The friction-cone MPC of the `rsnet` crate (MIT-Cheetah-style convex MPC over the
/// stance feet's ground reaction forces, solved with Clarabel).
///
/// QuadrupedMpc(mass=12.0, inertia=(0.081, 0.268, 0.302), horizon=10, dt=0.05,
///              cone="exact", f_max=150.0, state_weights=None)
///
/// mass (kg) and inertia (body frame about the CoM, kg m^2: 3 diagonal values or a 3x3
/// matrix) are the controller's nominal single-rigid-body model, not the simulated robot's;
/// the defaults are the library's `Robot::go1()` (the paper authors' LMPC model).
/// horizon, dt: the MPC's steps and step length (paper Table II: 10, 0.05 s); the state
/// weights and the force weight are the paper's. cone: "exact" (sqrt(fx^2 + fy^2) <= mu fz,
/// a second-order cone) or "pyramid" (|fx|, |fy| <= mu fz). f_max: the largest normal
/// force one foot may be asked for, N. state_weights: the 13 diagonal weights of Q in the
/// MPC's state order [roll, pitch, yaw, x, y, z, wx, wy, wz, vx, vy, vz, g] (default paper
/// Table II: roll, pitch 0.2; z 50; wx, wy, wz 0.2, 0.2, 1; vx 10, vy 5; others 0).
///
/// A failed solve never raises: the result says so and holds the fallback forces (the
/// previous plan's next step, or the weight shared by the stance feet).
#[pyclass(name = "QuadrupedMpc", module = "rsnet", frozen)]
pub struct PyQuadrupedMpc {
    mpc: Mutex<Mpc>,
    robot: Robot,
    cfg: MpcConfig,
    mass: f64,
    horizon: usize,
    dt: f64,
    cone: Cone,
}

impl PyQuadrupedMpc {
    fn lock(&self) -> PyResult<MutexGuard<'_, Mpc>> {
        self.mpc.lock().map_err(|_| poisoned("QuadrupedMpc"))
    }
}

#[pymethods]
impl PyQuadrupedMpc {
    #[new]
    #[pyo3(signature = (mass=12.0, inertia=None, horizon=10, dt=0.05, cone="exact", f_max=150.0, state_weights=None))]
    fn new(
        mass: f64,
        inertia: Option<&Bound<'_, PyAny>>,
        horizon: usize,
        dt: f64,
        cone: &str,
        f_max: f64,
        state_weights: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Self> {
        let mut robot = Robot::go1();
        if !(mass.is_finite() && mass > 0.0) {
            return Err(value_error(format!("mass must be positive, got {mass}")));
        }
        robot.mass = mass;
        if let Some(i) = inertia {
            let diag = floats(i, &[3], "inertia");
            robot.inertia = match diag {
                Ok(d) => {
                    nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::new(d[0], d[1], d[2]))
                }
                Err(_) => {
                    let m = floats(i, &[3, 3], "inertia (3 values or a 3x3 matrix)")?;
                    nalgebra::Matrix3::from_row_slice(&m)
                }
            };
            if robot.inertia.try_inverse().is_none() {
                return Err(value_error("inertia must be invertible"));
            }
        }
        if !(f_max.is_finite() && f_max > 0.0) {
            return Err(value_error(format!("f_max must be positive, got {f_max}")));
        }
        robot.f_max = f_max;
        if horizon == 0 || !(dt.is_finite() && dt > 0.0) {
            return Err(value_error("horizon must be >= 1 and dt > 0"));
        }
        let cone = match cone {
            "exact" => Cone::Exact,
            "pyramid" => Cone::Pyramid,
            c => {
                return Err(value_error(format!(
                    "cone must be \"exact\" or \"pyramid\", got {c:?}"
                )))
            }
        };
        let mut cfg = MpcConfig {
            horizon,
            dt,
            cone,
            ..MpcConfig::paper()
        };
        if let Some(w) = state_weights {
            let w = floats(w, &[13], "state_weights")?;
            if w.iter().any(|x| *x < 0.0) {
                return Err(value_error("state_weights must be >= 0"));
            }
            cfg.state_weights.copy_from_slice(&w);
        }
        Ok(PyQuadrupedMpc {
            mpc: Mutex::new(Mpc::new(robot.clone(), cfg.clone())),
            robot,
            cfg,
            mass,
            horizon,
            dt,
            cone,
        })
    }

    /// One MPC solve. Returns a dict: "forces" (4, 3) float64, the ground reaction force on
    /// the body at each foot to apply now (world frame, N; zero for feet not in stance at
    /// step 0; a stance leg's joint torques are J^T (-f)); "plan" (horizon, 4, 3) the forces
    /// over the horizon; "solved" (bool), "status" ("solved" or why not), "fallback" (the
    /// forces are the fallback's), "iterations", "build_ms", "solve_ms".
    ///
    /// pos (m), rpy (roll, pitch, yaw, rad; Z-Y-X), vel (m/s), omega (rad/s): the body's
    /// CoM state, world frame. feet: (4, 3) foot positions minus the CoM position, world
    /// frame, legs in Unitree's order FR, FL, RR, RL (a swing foot: where it will land).
    /// contacts: (4,) stance flags, repeated over the horizon, or a (k, 4) schedule, step 0
    /// first (the last row repeats). mu: one friction coefficient for every foot, or (4,)
    /// one per foot. vel_x, vel_y (m/s, heading frame), yaw_rate (rad/s), height (m): the
    /// task.
    #[pyo3(signature = (pos, rpy, vel, omega, feet, contacts, mu, vel_x=0.5, vel_y=0.0, yaw_rate=0.0, height=0.32))]
    #[allow(clippy::too_many_arguments)]
    fn solve<'py>(
        &self,
        py: Python<'py>,
        pos: &Bound<'py, PyAny>,
        rpy: &Bound<'py, PyAny>,
        vel: &Bound<'py, PyAny>,
        omega: &Bound<'py, PyAny>,
        feet: &Bound<'py, PyAny>,
        contacts: &Bound<'py, PyAny>,
        mu: &Bound<'py, PyAny>,
        vel_x: f64,
        vel_y: f64,
        yaw_rate: f64,
        height: f64,
    ) -> PyResult<Bound<'py, PyDict>> {
        let state = BodyState {
            rpy: vec3(rpy, "rpy")?,
            pos: vec3(pos, "pos")?,
            omega: vec3(omega, "omega")?,
            vel: vec3(vel, "vel")?,
        };
        let f = floats(feet, &[4, 3], "feet")?;
        let feet: [nalgebra::Vector3<f64>; 4] = std::array::from_fn(|l| {
            nalgebra::Vector3::new(f[3 * l], f[3 * l + 1], f[3 * l + 2]) + state.pos
        });
        let contacts = schedule(contacts, self.horizon)?;
        let mu: [f64; 4] = match mu.extract::<f64>() {
            Ok(m) => [m; 4],
            Err(_) => {
                let m = floats(mu, &[4], "mu (one number or 4, one per foot)")?;
                [m[0], m[1], m[2], m[3]]
            }
        };
        for (what, v) in [
            ("vel_x", vel_x),
            ("vel_y", vel_y),
            ("yaw_rate", yaw_rate),
            ("height", height),
        ] {
            if !v.is_finite() {
                return Err(value_error(format!("{what} must be finite, got {v}")));
            }
        }
        let problem = MpcProblem {
            state,
            feet,
            contacts: &contacts,
            mu: mu[0],
            reference: Reference {
                height,
                vel_x,
                vel_y,
                yaw_rate,
            },
        };
        let sol =
            py.detach(|| -> PyResult<_> { Ok(self.lock()?.solve_per_foot(&problem, &mu)) })?;
        let now = Array2::from_shape_fn((4, 3), |(l, a)| sol.forces[0][l][a]);
        let plan = Array3::from_shape_fn((sol.forces.len(), 4, 3), |(k, l, a)| sol.forces[k][l][a]);
        let d = PyDict::new(py);
        d.set_item("forces", now.into_pyarray(py))?;
        d.set_item("plan", plan.into_pyarray(py))?;
        let (solved, status) = match &sol.status {
            SolveStatus::Solved => (true, "solved".to_string()),
            SolveStatus::Failed(why) => (false, why.clone()),
        };
        d.set_item("solved", solved)?;
        d.set_item("status", status)?;
        d.set_item("fallback", sol.fallback)?;
        d.set_item("iterations", sol.iterations)?;
        d.set_item("build_ms", sol.build_ms)?;
        d.set_item("solve_ms", sol.solve_ms)?;
        Ok(d)
    }

    /// Forgets the previous plan (the fallback's source).
    fn reset(&self) -> PyResult<()> {
        *self.lock()? = Mpc::new(self.robot.clone(), self.cfg.clone());
        Ok(())
    }

    /// The nominal mass, kg.
    #[getter]
    fn mass(&self) -> f64 {
        self.mass
    }

    /// The 13 state weights in use.
    #[getter]
    fn state_weights(&self) -> Vec<f64> {
        self.cfg.state_weights.to_vec()
    }

    /// Steps in the horizon.
    #[getter]
    fn horizon(&self) -> usize {
        self.horizon
    }

    /// Step length, s.
    #[getter]
    fn dt(&self) -> f64 {
        self.dt
    }

    fn __repr__(&self) -> String {
        format!(
            "rsnet.QuadrupedMpc(mass={}, horizon={}, dt={}, cone={:?})",
            self.mass,
            self.horizon,
            self.dt,
            self.cone.name()
        )
    }
}
