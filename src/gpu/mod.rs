//! The GPU runtime (device, pipelines, parameter slots and bind groups, error scopes,
//! classified failures, the timed readback) shared by the network backend and the MPPI
//! planner (`crate::planner::gpu`) — and by the robot loop (`crate::gpu_loop`), which chains
//! them in one submission — and the WGSL network backend.
//!
//! - [`context`]: adapter/device selection on any wgpu backend, limits checked and explained.
//! - [`net`]: the forward pass ([`GpuNet`]): one submission and one readback per pass.
//! - [`kernels`]: host side of each WGSL kernel (parameter blocks, dispatch geometry).
//! - [`pipelines`]: shader sources, their variants and the pipeline cache.
//! - [`pack`]: weight layouts packed from [`crate::model::fold::Folded`].
//! - [`tiling`]: tile and chunk choices as plain functions.
//! - [`ops`]: single-kernel runs on host data (the per-kernel tests use them).
//! - [`failure`]: device lost / out of memory / timeout, caught and classified; the timed
//!   readback.

/// `(WGSL struct name, [(member, offset, size)], size)` of a `#[repr(C)]` host struct that a
/// shader mirrors, for the layout test in [`pipelines`] (`offset_of!`, `size_of_val`).
#[cfg(test)]
macro_rules! host_layout {
    ($wgsl:literal, $t:ty { $($f:ident),* $(,)? }) => {{
        let z = <$t as bytemuck::Zeroable>::zeroed();
        (
            $wgsl,
            vec![$((stringify!($f), std::mem::offset_of!($t, $f), std::mem::size_of_val(&z.$f))),*],
            std::mem::size_of::<$t>(),
        )
    }};
}
#[cfg(test)]
pub(crate) use host_layout;

pub mod context;
pub mod failure;
pub mod kernels;
pub mod net;
#[doc(hidden)] // single-kernel runs for the per-kernel tests, not an API
pub mod ops;
pub mod pack;
pub mod pipelines;
pub mod tiling;

pub use context::GpuContext;
pub use failure::{FailureKind, GpuFailure};
pub use net::{GpuNet, GpuNetOptions, PassStats};
pub use pipelines::ShaderChecks;
