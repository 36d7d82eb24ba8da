//! The `rsnet` Python package's native module (`rsnet._rsnet`): the engine, the planner and
//! the map step of the `rsnet` crate, numpy in and out. The crate does the work; this
//! layer only converts arrays and errors and releases the GIL while the crate computes.

mod arrays;
mod bag;
mod engine;
mod errors;
mod images;
mod map;
mod planner;
mod quadruped;
mod robot_loop;

use pyo3::prelude::*;

/// RS-Net: RGB patches to 1550-band spectra, terrain classes, friction and an OOD score;
/// terrain cost maps; a Smooth-MPPI planner. See `help(rsnet.Engine)`,
/// `help(rsnet.Planner)` and `help(rsnet.map_image)`.
#[pymodule]
fn _rsnet(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("GpuError", m.py().get_type::<errors::GpuError>())?;
    m.add_class::<engine::PyEngine>()?;
    m.add_class::<planner::PyPlanner>()?;
    m.add_function(wrap_pyfunction!(map::map_image, m)?)?;
    m.add_class::<bag::PyBagReader>()?;
    m.add_class::<bag::BagFrames>()?;
    m.add_function(wrap_pyfunction!(images::read_image, m)?)?;
    m.add_class::<quadruped::PyQuadrupedMpc>()?;
    m.add_class::<robot_loop::PyRobotLoop>()?;
    Ok(())
}
