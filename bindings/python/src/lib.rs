//! The `rsnet` Python package's native module (`rsnet._rsnet`): the engine and the planner of
//! the `rsnet` crate, numpy in and out. The crate does the work; this
//! layer only converts arrays and errors and releases the GIL while the crate computes.

mod arrays;
mod engine;
mod errors;
mod planner;

use pyo3::prelude::*;

/// RS-Net: RGB patches to 1550-band spectra, terrain classes, friction and an OOD score;
/// terrain cost maps; a Smooth-MPPI planner. See `help(rsnet.Engine)` and
/// `help(rsnet.Planner)`.
#[pymodule]
fn _rsnet(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("GpuError", m.py().get_type::<errors::GpuError>())?;
    m.add_class::<engine::PyEngine>()?;
    m.add_class::<planner::PyPlanner>()?;
    Ok(())
}
