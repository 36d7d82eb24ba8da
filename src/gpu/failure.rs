//! GPU failures the engine and the planner react to, and catching them: wgpu error scopes
//! around a pass, the device-lost flag, and a readback that waits with a timeout and
//! reports a lost device instead of hanging.

use super::context::GpuContext;

pub use crate::failure::{FailureKind, GpuFailure};

/// Catching failures on a device.
impl GpuFailure {
    fn classify(ctx: &GpuContext, e: &wgpu::Error) -> GpuFailure {
        // Let a pending device-lost callback run before deciding what this was.
        let _ = ctx.device.poll(wgpu::PollType::Poll);
        let msg = match e {
            wgpu::Error::Validation { description, .. } => description.trim().to_string(),
            _ => e.to_string(),
        };
        let kind = match e {
            wgpu::Error::OutOfMemory { .. } => FailureKind::OutOfMemory,
            _ if ctx.is_lost() || msg.to_ascii_lowercase().contains("lost") => {
                return GpuFailure::lost(ctx);
            }
            _ => FailureKind::Other,
        };
        GpuFailure::new(kind, msg)
    }

    /// The device-lost failure (with the callback's reason when there is one).
    pub fn lost(ctx: &GpuContext) -> GpuFailure {
        GpuFailure::new(
            FailureKind::DeviceLost,
            ctx.lost_reason()
                .unwrap_or_else(|| "no reason given".into()),
        )
    }
}

/// Runs `f` inside out-of-memory and validation error scopes; any error caught (or an
/// uncaptured one recorded meanwhile, or a lost device) becomes a [`GpuFailure`].
pub fn scoped<T>(ctx: &GpuContext, f: impl FnOnce() -> T) -> Result<T, GpuFailure> {
    if ctx.is_lost() {
        return Err(GpuFailure::lost(ctx));
    }
    if ctx.is_hung() {
        return Err(GpuFailure::new(
            FailureKind::Timeout,
            "an earlier submission never finished",
        ));
    }
    let oom = ctx.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
    let val = ctx.device.push_error_scope(wgpu::ErrorFilter::Validation);
    let out = f();
    let v = pollster::block_on(val.pop());
    let o = pollster::block_on(oom.pop());
    if let Some(e) = o.or(v) {
        return Err(GpuFailure::classify(ctx, &e));
    }
    if ctx.is_lost() {
        return Err(GpuFailure::lost(ctx));
    }
    if let Some(m) = ctx.take_error() {
        return Err(GpuFailure::new(FailureKind::Other, m));
    }
    Ok(out)
}

/// Maps `staging` (after the submission that filled it), waits at most the context's
/// timeout, and copies out `bytes`. A wait that runs out is a [`FailureKind::Timeout`]
/// (and marks the context hung, so later work fails fast instead of hanging again).
pub fn read_mapped(
    ctx: &GpuContext,
    staging: &wgpu::Buffer,
    bytes: u64,
) -> Result<Vec<u8>, GpuFailure> {
    let timeout = ctx.timeout();
    let slice = staging.slice(..bytes);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    let hung = |what: &str| {
        ctx.mark_hung();
        GpuFailure::new(
            FailureKind::Timeout,
            format!("{what} did not finish within {} ms", timeout.as_millis()),
        )
    };
    match ctx.device.poll(wgpu::PollType::Wait {
        submission_index: None,
        timeout: Some(timeout),
    }) {
        Ok(_) => {}
        Err(wgpu::PollError::Timeout) => return Err(hung("the GPU work")),
        Err(e) => {
            return Err(if ctx.is_lost() {
                GpuFailure::lost(ctx)
            } else {
                GpuFailure::new(FailureKind::Other, format!("waiting for the GPU: {e}"))
            })
        }
    }
    // The map callback may run on another thread that polls the same device (several
    // engines sharing one context): our poll can return before that thread has invoked it,
    // so wait for the callback rather than expecting it to have run already.
    match rx.recv_timeout(timeout) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            return Err(if ctx.is_lost() {
                GpuFailure::lost(ctx)
            } else {
                GpuFailure::new(FailureKind::Other, format!("reading results back: {e}"))
            })
        }
        Err(_) => {
            return Err(if ctx.is_lost() {
                GpuFailure::lost(ctx)
            } else {
                hung("the readback")
            })
        }
    }
    let data = slice
        .get_mapped_range()
        .map_err(|e| GpuFailure::new(FailureKind::Other, format!("mapping the readback: {e}")))?
        .to_vec();
    staging.unmap();
    Ok(data)
}

/// A MAP_READ staging buffer of `bytes`.
pub fn staging(device: &wgpu::Device, bytes: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("rsnet readback"),
        size: bytes.max(16).next_multiple_of(16),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}
