//! Adapter and device selection, shared by the network backend and the MPPI planner.
//!
//! Any wgpu backend works (Vulkan, Metal, DX12, GL). Limits are requested from what the
//! adapter offers, and the few the kernels depend on are checked with a message saying why.

use crate::error::{Error, Result};
use crate::failure::{FailureKind, GpuFailure};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How long a readback waits for the GPU by default (`RSNET_GPU_TIMEOUT_S` overrides):
/// generous, because a software adapter runs a large batch for tens of seconds.
const DEFAULT_TIMEOUT_S: u64 = 120;

fn unavailable(msg: String) -> Error {
    Error::Gpu(GpuFailure::new(FailureKind::Unavailable, msg))
}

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
    /// The tile set the adapter's limits hold ([`super::tiling::tile_set_for`]): the
    /// standard one, or the small one on an adapter below 256 invocations or 16 KiB.
    pub tiles: super::tiling::TileSet,
    /// Device memory the network may use for its weights and one pass, when bounded
    /// ([`super::tiling::default_budget`]: `RSNET_GPU_MEMORY_MB`, or half the host's
    /// available memory on an adapter that shares it); it caps the patches per pass.
    pub memory_budget: Option<u64>,
    /// Set by the device-lost callback.
    lost: Arc<AtomicBool>,
    /// Set when a wait ran past the timeout: the device is not trusted again.
    hung: AtomicBool,
    /// How long a readback waits (ms).
    timeout_ms: AtomicU64,
    /// The last error no error scope caught.
    last_error: Arc<Mutex<Option<String>>>,
    /// Why the device was lost.
    lost_reason: Arc<Mutex<Option<String>>>,
}

impl GpuContext {
    /// Opens the most capable adapter (high-performance preference) on any backend, or the
    /// first whose name contains `WGPU_ADAPTER_NAME` (case-insensitive) when that is set.
    /// Returns [`Error::Gpu`] when there is none or it lacks what the kernels need.
    pub fn new() -> Result<Self> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = match std::env::var("WGPU_ADAPTER_NAME") {
            Ok(want) if !want.is_empty() => {
                // By hand: wgpu::util::initialize_adapter_from_env panics when none matches.
                let all = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::all()));
                let needle = want.to_lowercase();
                let found: Vec<String> = all
                    .iter()
                    .map(|a| {
                        let i = a.get_info();
                        format!("{} ({:?})", i.name, i.backend)
                    })
                    .collect();
                all.into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&needle))
                    .ok_or_else(|| {
                        unavailable(format!(
                            "WGPU_ADAPTER_NAME={want:?} matches no adapter (found: {})",
                            if found.is_empty() {
                                "none".into()
                            } else {
                                found.join(", ")
                            }
                        ))
                    })?
            }
            _ => pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                power_preference: wgpu::PowerPreference::HighPerformance,
                force_fallback_adapter: false,
                compatible_surface: None,
                apply_limit_buckets: false,
            }))
            .map_err(|e| unavailable(format!("no GPU adapter found ({e}); install a Vulkan, Metal or DX12 driver, or use the CPU backend")))?,
        };
        let info = adapter.get_info();
        let offered = adapter.limits();
        let tiles = kernel_fit(&offered).map_err(|short| {
            Error::Gpu(GpuFailure::short_limit(
                format!("adapter {} offers {short}", info.name),
                short,
            ))
        })?;
        let memory_budget = super::tiling::default_budget(
            info.device_type,
            std::env::var("RSNET_GPU_MEMORY_MB").ok().as_deref(),
            super::tiling::host_available_bytes(),
        )
        .map_err(unavailable)?;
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
        .map_err(|e| unavailable(format!("adapter {} refused a device: {e}", info.name)))?;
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
            // Errors outside an error scope are recorded instead of wgpu's default panic, so
            // a lost device or an out-of-memory becomes an `Error::Gpu` (the library does not
            // print; [`failure::scoped`](super::failure::scoped) reports it).
            let last = last_error.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                *last.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
            }));
        }
        Ok(GpuContext {
            device,
            queue,
            info,
            limits: offered,
            features,
            tiles,
            memory_budget,
            lost,
            hung: AtomicBool::new(false),
            timeout_ms: AtomicU64::new(
                std::env::var("RSNET_GPU_TIMEOUT_S")
                    .ok()
                    .and_then(|v| v.parse::<u64>().ok())
                    .filter(|&v| v > 0)
                    .unwrap_or(DEFAULT_TIMEOUT_S)
                    * 1000,
            ),
            last_error,
            lost_reason,
        })
    }

    /// One context per process, opened on first use. Later calls return the same device
    /// (pipelines and weights stay resident) or the same error — until that device is lost
    /// or hung, when the next call opens a new one (objects built on the old one keep
    /// failing; build them again).
    pub fn shared() -> Result<Arc<GpuContext>> {
        static CACHE: ContextCache = ContextCache::new();
        CACHE.get(GpuContext::new)
    }

    /// The context [`BackendChoice::Auto`](crate::BackendChoice) may use:
    /// [`GpuContext::shared`], except that a software adapter (a CPU-emulated driver such
    /// as lavapipe/llvmpipe) is declined, since the CPU path is far faster than emulation;
    /// choosing the GPU backend explicitly still runs on it. Set
    /// `RSNET_AUTO_SOFTWARE_GPU=1` to let `Auto` take a software adapter too.
    pub fn for_auto() -> Result<Arc<GpuContext>> {
        let ctx = GpuContext::shared()?;
        let allow = std::env::var("RSNET_AUTO_SOFTWARE_GPU")
            .map(|v| v == "1")
            .unwrap_or(false);
        if ctx.is_software() && !allow {
            // Short, because `Auto` prints it on every run of a machine without a GPU; the
            // adapter's name up to its details ("llvmpipe (LLVM 15.0.7, 256 bits)").
            let name = ctx.info.name.split(" (").next().unwrap_or(&ctx.info.name);
            return Err(unavailable(format!(
                "{name} is software (a CPU-emulated driver: slower than the CPU path)"
            )));
        }
        Ok(ctx)
    }

    /// Whether the adapter is a CPU-emulated driver (lavapipe, llvmpipe, WARP, SwiftShader).
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// A one-line description: adapter name, device type, backend, driver (the device type
    /// says `Cpu` for a software adapter, which the device check looks for).
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}, {} {})",
            self.info.name,
            self.info.device_type,
            self.info.backend,
            self.info.driver,
            self.info.driver_info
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

    /// Whether a wait on this device ran past [`GpuContext::timeout`].
    pub fn is_hung(&self) -> bool {
        self.hung.load(Ordering::SeqCst)
    }

    /// Marks the device as hung (a wait ran out); it is not used again.
    pub(crate) fn mark_hung(&self) {
        self.hung.store(true, Ordering::SeqCst);
    }

    /// Whether the device can no longer be used (lost or hung).
    pub fn is_unusable(&self) -> bool {
        self.is_lost() || self.is_hung()
    }

    /// How long a readback waits for the GPU before it is a [`FailureKind::Timeout`]
    /// (default 120 s, or `RSNET_GPU_TIMEOUT_S`).
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms.load(Ordering::SeqCst))
    }

    /// Sets [`GpuContext::timeout`] (at least 1 ms).
    pub fn set_timeout(&self, t: Duration) {
        self.timeout_ms
            .store((t.as_millis() as u64).max(1), Ordering::SeqCst);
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

    /// Waits (at most [`GpuContext::timeout`]) for all submitted work; a lost device or a
    /// wait that runs out becomes [`Error::Gpu`].
    pub fn wait(&self) -> Result<()> {
        match self.device.poll(wgpu::PollType::Wait {
            submission_index: None,
            timeout: Some(self.timeout()),
        }) {
            Ok(_) if self.is_lost() => Err(GpuFailure::lost(self).into()),
            Ok(_) => Ok(()),
            Err(wgpu::PollError::Timeout) => {
                self.mark_hung();
                Err(GpuFailure::new(FailureKind::Timeout, "waiting for the GPU").into())
            }
            Err(e) => Err(if self.is_lost() {
                GpuFailure::lost(self).into()
            } else {
                GpuFailure::new(FailureKind::Other, format!("device poll failed: {e}")).into()
            }),
        }
    }
}

/// A process-wide slot for one context: opened on first use, the same context (or the
/// same opening error) returned after, and reopened once the context is lost or hung.
pub(crate) struct ContextCache {
    slot: Mutex<Option<std::result::Result<Arc<GpuContext>, GpuFailure>>>,
}

impl ContextCache {
    pub(crate) const fn new() -> Self {
        ContextCache {
            slot: Mutex::new(None),
        }
    }

    /// The cached context, opening one with `open` when there is none or it is unusable.
    pub(crate) fn get(&self, open: impl FnOnce() -> Result<GpuContext>) -> Result<Arc<GpuContext>> {
        let mut slot = self.slot.lock().unwrap_or_else(|p| p.into_inner());
        match slot.as_ref() {
            Some(Ok(ctx)) if !ctx.is_unusable() => return Ok(ctx.clone()),
            Some(Err(e)) => return Err(Error::Gpu(e.clone())),
            _ => {}
        }
        let opened = open().map(Arc::new).map_err(|e| match e {
            Error::Gpu(f) => f,
            other => GpuFailure::new(FailureKind::Unavailable, other.to_string()),
        });
        *slot = Some(opened.clone());
        opened.map_err(Error::Gpu)
    }
}

pub use crate::failure::ShortLimit;

/// Whether the kernels run within `l`: the tile set they run with (the standard one, or
/// the 128-invocation / 8 KiB one where only that fits: [`super::tiling::tile_set_for`]),
/// else the first limit that is short for even the small tiles — so an adapter below them
/// is told which limit is short rather than given kernels that do not compile or run wrong.
pub fn kernel_fit(l: &wgpu::Limits) -> std::result::Result<super::tiling::TileSet, ShortLimit> {
    super::tiling::tile_set_for(l, None)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_fit_names_the_limit_that_is_short() {
        use super::super::tiling::TileSet;
        // WebGPU's defaults (what a Raspberry Pi 5's V3D offers for compute: 16 KiB of
        // workgroup memory, 256 invocations) hold the standard tiles; 128 invocations or
        // 8 KiB the small ones.
        assert_eq!(kernel_fit(&wgpu::Limits::default()), Ok(TileSet::Standard));
        let with = |f: fn(&mut wgpu::Limits)| {
            let mut l = wgpu::Limits::default();
            f(&mut l);
            kernel_fit(&l)
        };
        assert_eq!(
            with(|l| l.max_compute_invocations_per_workgroup = 128),
            Ok(TileSet::Small)
        );
        assert_eq!(
            with(|l| l.max_compute_workgroup_storage_size = 8 << 10),
            Ok(TileSet::Small)
        );
        let s = with(|l| l.max_compute_invocations_per_workgroup = 64).unwrap_err();
        assert_eq!(
            (s.limit, s.have, s.need),
            ("max_compute_invocations_per_workgroup", 64, 128)
        );
        let s = with(|l| l.max_compute_workgroup_storage_size = 4 << 10).unwrap_err();
        assert_eq!(
            (s.limit, s.have, s.need),
            ("max_compute_workgroup_storage_size", 4096, 8192)
        );
        let s = with(|l| l.max_compute_workgroup_size_x = 64).unwrap_err();
        assert_eq!(s.limit, "max_compute_workgroup_size_x");
        let s = with(|l| l.max_storage_buffer_binding_size = 1 << 20).unwrap_err();
        assert_eq!(s.limit, "max_storage_buffer_binding_size");
        // WebGL2-class limits (no compute at all) are refused on the first short limit.
        assert!(kernel_fit(&wgpu::Limits::downlevel_webgl2_defaults()).is_err());
        // The error an adapter like that gets: Unavailable, with the limit attached.
        let s = with(|l| l.max_compute_invocations_per_workgroup = 64).unwrap_err();
        let e = GpuFailure::short_limit(format!("adapter test offers {s}"), s);
        assert_eq!(e.kind, FailureKind::Unavailable);
        assert_eq!(e.short_limit, Some(s));
        assert!(
            e.to_string().contains(
                "max_compute_invocations_per_workgroup = 64, the kernels need at least 128"
            ),
            "{e}"
        );
    }

    #[test]
    fn a_lost_context_is_reopened_and_a_failed_open_is_remembered() {
        let cache = ContextCache::new();
        let Ok(first) = cache.get(GpuContext::new) else {
            return; // no adapter here: the GPU integration tests say so
        };
        let again = cache
            .get(|| panic!("must not reopen a healthy context"))
            .unwrap();
        assert!(Arc::ptr_eq(&first, &again));
        first.device.destroy();
        // Let the device-lost callback run.
        let _ = first.device.poll(wgpu::PollType::Poll);
        assert!(first.is_lost(), "destroy() did not mark the device lost");
        let fresh = cache.get(GpuContext::new).unwrap();
        assert!(!Arc::ptr_eq(&first, &fresh) && !fresh.is_unusable());

        let failing = ContextCache::new();
        let e = failing
            .get(|| Err(unavailable("no adapter (test)".into())))
            .err()
            .unwrap();
        assert_eq!(e.gpu_kind(), Some(FailureKind::Unavailable));
        let e = failing.get(|| panic!("must not retry")).err().unwrap();
        assert!(e.to_string().contains("no adapter (test)"));
    }
}
