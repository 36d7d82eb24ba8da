//! Adapter and device selection, shared by the network backend and the MPPI planner.
//!
//! Any wgpu backend works (Vulkan, Metal, DX12, GL). Limits are requested from what the
//! adapter offers, and the few the kernels depend on are checked with a message saying why.

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, OnceLock};

/// Limits below which the kernels cannot run (checked against the adapter).
const MIN_STORAGE_BINDING: u64 = 16 << 20;
const MIN_WORKGROUP_STORAGE: u32 = 16 << 10;
const MIN_STORAGE_BUFFERS_PER_STAGE: u32 = 8;
const MIN_INVOCATIONS_PER_WORKGROUP: u32 = 256;

/// A wgpu device and queue with what the kernels need to know about them.
pub struct GpuContext {
    /// The logical device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// Name, backend and driver of the adapter (for the "backend" lines users see).
    pub info: wgpu::AdapterInfo,
    /// The limits that were granted.
    pub limits: wgpu::Limits,
    /// The optional features that were enabled (timestamp queries, f16).
    pub features: wgpu::Features,
    /// Set by the device-lost callback.
    lost: Arc<AtomicBool>,
    /// The last error no error scope caught.
    last_error: Arc<Mutex<Option<String>>>,
    /// Why the device was lost.
    lost_reason: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    /// Opens the most capable adapter (high-performance preference) on any backend.
    /// Returns [`Error::Gpu`] when there is none or it lacks what the kernels need.
    pub fn new() -> Result<Self> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|e| Error::Gpu(format!("no GPU adapter found ({e}); install a Vulkan, Metal or DX12 driver, or use --backend cpu")))?;
        let info = adapter.get_info();
        let offered = adapter.limits();
        check_limits(&offered, &info)?;
        let wanted = wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::SHADER_F16;
        let features = adapter.features() & wanted;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rsnet"),
            required_features: features,
            required_limits: offered.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| Error::Gpu(format!("adapter {} refused a device: {e}", info.name)))?;
        let lost = Arc::new(AtomicBool::new(false));
        let last_error = Arc::new(Mutex::new(None));
        let lost_reason = Arc::new(Mutex::new(None));
        {
            let (lost, last) = (lost.clone(), lost_reason.clone());
            device.set_device_lost_callback(move |reason, msg| {
                lost.store(true, Ordering::SeqCst);
                *last.lock().unwrap_or_else(|p| p.into_inner()) = Some(if msg.is_empty() {
                    format!("{reason:?}")
                } else {
                    format!("{reason:?}: {msg}")
                });
            });
        }
        {
            // Errors outside an error scope are recorded (and printed) instead of wgpu's
            // default panic, so a lost device or an out-of-memory becomes an `Error::Gpu`.
            let last = last_error.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                eprintln!("rsnet: wgpu error: {e}");
                *last.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
            }));
        }
        Ok(GpuContext {
            device,
            queue,
            info,
            limits: offered,
            features,
            lost,
            last_error,
            lost_reason,
        })
    }

    /// One context per process, opened on first use. Later calls return the same device
    /// (pipelines and weights stay resident) or the same error.
    pub fn shared() -> Result<Arc<GpuContext>> {
        static CTX: OnceLock<std::result::Result<Arc<GpuContext>, String>> = OnceLock::new();
        CTX.get_or_init(|| GpuContext::new().map(Arc::new).map_err(|e| e.to_string()))
            .clone()
            .map_err(|m| Error::Gpu(m.trim_start_matches("GPU: ").to_string()))
    }

    /// The context `--backend auto` may use: [`GpuContext::shared`], except that a software
    /// adapter (a CPU-emulated driver such as lavapipe/llvmpipe) is declined, since the CPU
    /// path is far faster than emulation; `--backend gpu` still runs on it. Set
    /// `RSNET_AUTO_SOFTWARE_GPU=1` to let `auto` take a software adapter too.
    pub fn for_auto() -> Result<Arc<GpuContext>> {
        let ctx = GpuContext::shared()?;
        let allow = std::env::var("RSNET_AUTO_SOFTWARE_GPU")
            .map(|v| v == "1")
            .unwrap_or(false);
        if ctx.is_software() && !allow {
            return Err(Error::Gpu(format!(
                "the only adapter, {}, is a software (CPU-emulated) driver, slower than the CPU path \
                 (--backend gpu uses it anyway)",
                ctx.info.name
            )));
        }
        Ok(ctx)
    }

    /// Whether the adapter is a CPU-emulated driver (lavapipe, llvmpipe, WARP, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// A one-line description: adapter name, backend, driver.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {} {})",
            self.info.name, self.info.backend, self.info.driver, self.info.driver_info
        )
    }

    /// Whether timestamp queries can time kernels on this device.
    pub fn has_timestamps(&self) -> bool {
        self.features.contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Whether the device has been lost (driver reset, `destroy`, removal).
    pub fn is_lost(&self) -> bool {
        self.lost.load(Ordering::SeqCst)
    }

    /// Why the device was lost (the device-lost callback's reason), once it has been.
    pub fn lost_reason(&self) -> Option<String> {
        self.lost_reason
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Takes the last error that no error scope caught.
    pub fn take_error(&self) -> Option<String> {
        self.last_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
    }

    /// Waits for all submitted work; a lost device becomes [`Error::Gpu`].
    pub fn wait(&self) -> Result<()> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Gpu(format!("device poll failed: {e}")))
    }
}

fn check_limits(l: &wgpu::Limits, info: &wgpu::AdapterInfo) -> Result<()> {
    let short = |what: &str, have: u64, need: u64| {
        Error::Gpu(format!(
            "adapter {} offers {what} = {have}, the kernels need at least {need}",
            info.name
        ))
    };
    if l.max_storage_buffer_binding_size < MIN_STORAGE_BINDING {
        return Err(short(
            "max_storage_buffer_binding_size",
            l.max_storage_buffer_binding_size,
            MIN_STORAGE_BINDING,
        ));
    }
    if l.max_compute_workgroup_storage_size < MIN_WORKGROUP_STORAGE {
        return Err(short(
            "max_compute_workgroup_storage_size",
            l.max_compute_workgroup_storage_size as u64,
            MIN_WORKGROUP_STORAGE as u64,
        ));
    }
    if l.max_storage_buffers_per_shader_stage < MIN_STORAGE_BUFFERS_PER_STAGE {
        return Err(short(
            "max_storage_buffers_per_shader_stage",
            l.max_storage_buffers_per_shader_stage as u64,
            MIN_STORAGE_BUFFERS_PER_STAGE as u64,
        ));
    }
    if l.max_compute_invocations_per_workgroup < MIN_INVOCATIONS_PER_WORKGROUP {
        return Err(short(
            "max_compute_invocations_per_workgroup",
            l.max_compute_invocations_per_workgroup as u64,
            MIN_INVOCATIONS_PER_WORKGROUP as u64,
        ));
    }
    Ok(())
}
