//! GPU side: device selection (shared with the planner), and the network backend.

pub mod context;

pub use context::GpuContext;
