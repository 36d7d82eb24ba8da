//! GPU side: device selection (shared with the planner), and the WGSL network backend.
//!
//! - [`context`]: adapter/device selection on any wgpu backend, limits checked and explained.
//! - [`net`]: the forward pass ([`GpuNet`]): one submission and one readback per pass.
//! - [`kernels`]: host side of each WGSL kernel (parameter blocks, dispatch geometry).
//! - [`pipelines`]: shader sources, their variants and the pipeline cache.
//! - [`pack`]: weight layouts packed from [`crate::model::fold::Folded`].
//! - [`tiling`]: tile and chunk choices as plain functions.
//! - [`ops`]: single-kernel runs on host data (the per-kernel tests use them).
//! - [`failure`]: device lost / out of memory, caught and classified.

pub mod context;
pub mod failure;
pub mod kernels;
pub mod net;
pub mod ops;
pub mod pack;
pub mod pipelines;
pub mod tiling;

pub use context::GpuContext;
pub use failure::{FailureKind, GpuFailure};
pub use net::{GpuNet, PassStats};
