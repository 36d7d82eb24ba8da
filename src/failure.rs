//! GPU failures as the rest of the crate sees them: classified ([`FailureKind`]) so callers
//! can react to each, with the driver's words. A leaf: the CPU path, the error type and the
//! backend rule use it without wgpu; catching them on a device is [`crate::gpu::failure`]'s.

use std::fmt;

/// What went wrong on the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FailureKind {
    /// No usable adapter, or one without the limits the kernels need (nothing ran).
    Unavailable,
    /// The device is gone (driver reset, removal, `destroy`); it will not come back.
    DeviceLost,
    /// An allocation failed; a smaller batch may still fit.
    OutOfMemory,
    /// The GPU did not finish within the context's timeout ((`gpu::GpuContext::timeout`)); it
    /// is treated as unusable from then on.
    Timeout,
    /// Anything else (a validation error such as a shader that does not compile: a bug, or
    /// limits the adapter does not have).
    Other,
}

/// A GPU failure with the driver's words.
#[derive(Clone, Debug)]
pub struct GpuFailure {
    /// The kind.
    pub kind: FailureKind,
    /// What wgpu or the driver said.
    pub msg: String,
    /// For an adapter whose limits are below the kernels' needs: which limit.
    pub short_limit: Option<ShortLimit>,
}

impl fmt::Display for GpuFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let what = match self.kind {
            FailureKind::Unavailable => return f.write_str(&self.msg),
            FailureKind::DeviceLost => "device lost",
            FailureKind::OutOfMemory => "out of GPU memory",
            FailureKind::Timeout => "timed out",
            FailureKind::Other => "GPU error",
        };
        write!(f, "{what}: {}", self.msg)
    }
}

impl std::error::Error for GpuFailure {}

impl From<GpuFailure> for crate::Error {
    fn from(e: GpuFailure) -> Self {
        crate::Error::Gpu(e)
    }
}

impl GpuFailure {
    /// A failure of `kind`.
    pub fn new(kind: FailureKind, msg: impl Into<String>) -> GpuFailure {
        GpuFailure {
            kind,
            msg: msg.into(),
            short_limit: None,
        }
    }

    /// [`FailureKind::Unavailable`] for an adapter whose `short` limit is below the kernels'
    /// needs.
    pub fn short_limit(msg: impl Into<String>, short: ShortLimit) -> GpuFailure {
        GpuFailure {
            short_limit: Some(short),
            ..GpuFailure::new(FailureKind::Unavailable, msg)
        }
    }
}

/// A device limit below what the kernels need: which one, what the adapter offers and what
/// is needed (the typed part of the [`FailureKind::Unavailable`] error an adapter like that
/// gets, never a crash or a wrong answer).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ShortLimit {
    /// The `wgpu::Limits` field.
    pub limit: &'static str,
    /// What the adapter offers.
    pub have: u64,
    /// What the kernels need.
    pub need: u64,
}

impl std::fmt::Display for ShortLimit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} = {}, the kernels need at least {}",
            self.limit, self.have, self.need
        )
    }
}
