//! The GPU runtime (device, pipelines, parameter slots and bind groups, error scopes,
//! classified failures, the timed readback), open to any consumer that declares its kernels
//! ([`kernel::KernelDef`]): the network backend here, the MPPI planner and the robot loop
//! beside their own code. The runtime imports none of them.
//!
//! - [`context`]: adapter/device selection on any wgpu backend, limits checked and explained.
//! - [`kernel`]: what a consumer declares of a kernel, and the key naming a compiled variant.
//! - [`pipelines`]: the pipeline cache.
//! - [`kernels`]: host side of the runtime's ops (parameter slots, bind groups) and of the
//!   network's kernels (parameter blocks, dispatch geometry).
//! - [`net_kernels`]: the network's WGSL sources and their variants.
//! - [`net`]: the forward pass ([`GpuNet`]): one submission and one readback per pass.
//! - [`pack`]: weight layouts packed from [`crate::model::fold::Folded`].
//! - [`tiling`]: tile and chunk choices as plain functions.
//! - [`ops`]: single-kernel runs on host data (the per-kernel tests use them).
//! - [`failure`]: device lost / out of memory / timeout, caught and classified; the timed
//!   readback.

/// `(WGSL struct name, [(member, offset, size)], size)` of a `#[repr(C)]` host struct that a
/// shader mirrors, for the layout tests (`offset_of!`, `size_of_val`).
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
pub mod kernel;
pub mod kernels;
pub mod net;
pub mod net_kernels;
#[doc(hidden)] // single-kernel runs for the per-kernel tests, not an API
pub mod ops;
pub mod pack;
pub mod pipelines;
pub mod tiling;

pub use context::GpuContext;
pub use failure::{FailureKind, GpuFailure};
pub use net::{GpuNet, GpuNetOptions, PassStats};
pub use pipelines::ShaderChecks;
