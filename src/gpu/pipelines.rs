//! The pipeline cache: each kernel variant a consumer names ([`KernelKey`]) is compiled once
//! per device and reused by every pass. The cache knows no consumer: the network, the
//! planner and the robot loop each declare their kernels beside their host code.

use super::kernel::KernelKey;
use super::tiling::TileSet;
use std::collections::HashMap;

/// How shader modules are compiled.
///
/// - `Trusted` (the default): wgpu's runtime checks off
///   ([`wgpu::ShaderRuntimeChecks::unchecked`]: no bounds-check clamps around array
///   accesses, no loop-bounding counters, no guards on integer division) and workgroup
///   memory not zero-initialised, for every kernel whose owner vouches for it ([`super::kernel::KernelDef::trusted`]). Where a
///   driver does not unroll them, the clamps turn register arrays into local memory and the
///   zeroing costs each workgroup a 16 KiB store from one lane (Metal, DX12).
/// - `Checked`: wgpu's defaults (every check on, workgroup memory zeroed), as a WebGPU
///   implementation must do for untrusted code. `RSNET_GPU_CHECKED_SHADERS=1` selects it,
///   to measure what the checks cost or to rule them out when chasing a wrong answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ShaderChecks {
    /// Runtime checks off where the index maths is proven in bounds.
    Trusted,
    /// wgpu's checked modules for every kernel.
    Checked,
}

impl ShaderChecks {
    /// `Checked` when `RSNET_GPU_CHECKED_SHADERS=1`, else `Trusted`.
    pub fn from_env() -> ShaderChecks {
        match std::env::var("RSNET_GPU_CHECKED_SHADERS").as_deref() {
            Ok("1") => ShaderChecks::Checked,
            _ => ShaderChecks::Trusted,
        }
    }

    /// "trusted" or "checked", as the benchmarks print it.
    pub fn name(self) -> &'static str {
        match self {
            ShaderChecks::Trusted => "trusted",
            ShaderChecks::Checked => "checked",
        }
    }
}

/// Pipelines built on first use and kept for the device's lifetime. Build them inside
/// [`super::failure::scoped`]: a shader that does not compile is then a classified error.
pub struct Pipelines {
    cache: HashMap<KernelKey, wgpu::ComputePipeline>,
    overrides: HashMap<KernelKey, String>,
    checks: ShaderChecks,
    /// The device's tile set for the kernels whose key does not carry one,
    /// decided on the first [`Pipelines::get`].
    device_tiles: Option<TileSet>,
}

impl Default for Pipelines {
    /// A cache compiling as [`ShaderChecks::from_env`] says.
    fn default() -> Self {
        Pipelines::new(ShaderChecks::from_env())
    }
}

impl Pipelines {
    /// An empty cache compiling with `checks`.
    pub fn new(checks: ShaderChecks) -> Pipelines {
        Pipelines {
            cache: HashMap::new(),
            overrides: HashMap::new(),
            checks,
            device_tiles: None,
        }
    }

    /// How this cache compiles its modules.
    pub fn checks(&self) -> ShaderChecks {
        self.checks
    }

    /// Test hook: `key` is compiled from `wgsl` instead of its shader (to inject a failing
    /// pipeline and check that it is an error, never a result).
    #[doc(hidden)]
    pub fn override_source(&mut self, key: KernelKey, wgsl: String) {
        self.cache.remove(&key);
        self.overrides.insert(key, wgsl);
    }

    /// The pipeline for `key`, compiled on first request.
    pub fn get(&mut self, device: &wgpu::Device, key: KernelKey) -> &wgpu::ComputePipeline {
        let src = self.overrides.get(&key).cloned();
        // An overridden source (the test hook) is foreign code: always checked.
        let trusted = self.checks == ShaderChecks::Trusted && src.is_none() && key.trusted();
        // The adapter's tile set (RSNET_GPU_TILES may force one, as for the network; an
        // adapter that holds neither never got a context).
        let tiles = *self.device_tiles.get_or_insert_with(|| {
            let forced = std::env::var("RSNET_GPU_TILES")
                .ok()
                .and_then(|v| TileSet::parse(&v).ok().flatten());
            super::tiling::tile_set_for(&device.limits(), forced).unwrap_or(TileSet::Standard)
        });
        self.cache.entry(key).or_insert_with(|| {
            let desc = wgpu::ShaderModuleDescriptor {
                label: Some(key.entry()),
                source: wgpu::ShaderSource::Wgsl(
                    src.unwrap_or_else(|| key.source_on(tiles)).into(),
                ),
            };
            let module = if trusted {
                // SAFETY: each trusted `KernelDef` states, beside it, why every access is in
                // bounds, every loop ends and every divisor is non-zero, given the binding
                // extents `kernels::build` asserts and the dispatch maths' own asserts.
                unsafe {
                    device
                        .create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked())
                }
            } else {
                device.create_shader_module(desc)
            };
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(key.entry()),
                layout: None,
                module: &module,
                entry_point: Some(key.entry()),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: &[],
                    // Every workgroup array is written before it is read (`KernelDef::trusted`).
                    zero_initialize_workgroup_memory: !trusted,
                },
                cache: None,
            })
        })
    }

    /// Pipelines compiled so far.
    pub fn len(&self) -> usize {
        self.cache.len()
    }

    /// Whether none has been compiled yet.
    pub fn is_empty(&self) -> bool {
        self.cache.is_empty()
    }
}
