//! WGSL sources, their per-pipeline variants, and the pipeline cache (each pipeline is
//! compiled once per device and reused by every pass).

use std::collections::HashMap;

/// GELU/ReLU/erf helpers, prepended to the kernels that use them.
pub const ACTIVATION_WGSL: &str = include_str!("../../shaders/activation.wgsl");
/// Implicit-GEMM convolution (also the batched FC GEMM).
pub const CONV_WGSL: &str = include_str!("../../shaders/conv.wgsl");
/// FC GEMV for 1..4 rows.
pub const FC_WGSL: &str = include_str!("../../shaders/fc.wgsl");
/// Max pool 3×3 s2 p1.
pub const POOL_WGSL: &str = include_str!("../../shaders/pool.wgsl");
/// Row softmax.
pub const SOFTMAX_WGSL: &str = include_str!("../../shaders/softmax.wgsl");
/// Per-channel mean and standard deviation of x_f (OOD features).
pub const STATS_WGSL: &str = include_str!("../../shaders/stats.wgsl");
/// The planner's uniform and stats blocks, prepended to each MPPI kernel.
pub const MPPI_COMMON_WGSL: &str = include_str!("../../shaders/mppi_common.wgsl");
/// MPPI rollouts (one invocation per sample) with the named cost terms.
pub const MPPI_ROLLOUT_WGSL: &str = include_str!("../../shaders/mppi_rollout.wgsl");
/// MPPI weights: min cost, best sample, softmax.
pub const MPPI_WEIGHTS_WGSL: &str = include_str!("../../shaders/mppi_weights.wgsl");
/// MPPI weighted update and warm-start shift.
pub const MPPI_UPDATE_WGSL: &str = include_str!("../../shaders/mppi_update.wgsl");

/// One compiled pipeline: the kernel and its substituted tile constant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PipeKey {
    /// `conv_gemm` with tile width `TN`.
    Conv {
        /// Output channels per tile (32, 64 or 128).
        tn: u32,
    },
    /// `fc_gemv` with `CT` column groups.
    Gemv {
        /// Column groups (4, 8 or 16).
        ct: u32,
    },
    /// `max_pool_3x3_s2`.
    MaxPool,
    /// `softmax_rows`.
    Softmax,
    /// `channel_stats`.
    ChannelStats,
    /// The planner's `mppi_rollout`.
    MppiRollout,
    /// The planner's `mppi_weights`.
    MppiWeights,
    /// The planner's `mppi_update`.
    MppiUpdate,
}

fn substitute(src: &str, decl: &str, value: u32) -> String {
    let line = src
        .lines()
        .find(|l| l.starts_with(decl))
        .unwrap_or_else(|| panic!("shader has no `{decl}` line"));
    src.replacen(line, &format!("{decl}{value}u;"), 1)
}

impl PipeKey {
    /// The complete WGSL module of this pipeline.
    pub fn source(self) -> String {
        match self {
            PipeKey::Conv { tn } => format!(
                "{ACTIVATION_WGSL}\n{}",
                substitute(CONV_WGSL, "const TN: u32 = ", tn)
            ),
            PipeKey::Gemv { ct } => format!(
                "{ACTIVATION_WGSL}\n{}",
                substitute(FC_WGSL, "const CT: u32 = ", ct)
            ),
            PipeKey::MaxPool => POOL_WGSL.to_string(),
            PipeKey::Softmax => SOFTMAX_WGSL.to_string(),
            PipeKey::ChannelStats => STATS_WGSL.to_string(),
            PipeKey::MppiRollout => format!("{MPPI_COMMON_WGSL}\n{MPPI_ROLLOUT_WGSL}"),
            PipeKey::MppiWeights => format!("{MPPI_COMMON_WGSL}\n{MPPI_WEIGHTS_WGSL}"),
            PipeKey::MppiUpdate => format!("{MPPI_COMMON_WGSL}\n{MPPI_UPDATE_WGSL}"),
        }
    }

    /// The entry point.
    pub fn entry(self) -> &'static str {
        match self {
            PipeKey::Conv { .. } => "conv_gemm",
            PipeKey::Gemv { .. } => "fc_gemv",
            PipeKey::MaxPool => "max_pool_3x3_s2",
            PipeKey::Softmax => "softmax_rows",
            PipeKey::ChannelStats => "channel_stats",
            PipeKey::MppiRollout => "mppi_rollout",
            PipeKey::MppiWeights => "mppi_weights",
            PipeKey::MppiUpdate => "mppi_update",
        }
    }

    /// The planner's pipelines.
    pub const MPPI: [PipeKey; 3] = [
        PipeKey::MppiRollout,
        PipeKey::MppiWeights,
        PipeKey::MppiUpdate,
    ];

    /// Every pipeline the network backend may build.
    pub fn network() -> Vec<PipeKey> {
        let mut v: Vec<PipeKey> = super::tiling::CONV_TNS
            .iter()
            .map(|&tn| PipeKey::Conv { tn })
            .collect();
        v.extend(
            super::tiling::GEMV_CTS
                .iter()
                .map(|&ct| PipeKey::Gemv { ct }),
        );
        v.push(PipeKey::MaxPool);
        v.push(PipeKey::Softmax);
        v.push(PipeKey::ChannelStats);
        v
    }

    /// Every pipeline (network and planner): what the validation tests cover.
    pub fn all() -> Vec<PipeKey> {
        let mut v = PipeKey::network();
        v.extend(PipeKey::MPPI);
        v
    }
}

/// Pipelines built on first use and kept for the device's lifetime. Build them inside
/// [`super::failure::scoped`]: a shader that does not compile is then a classified error.
#[derive(Default)]
pub struct Pipelines {
    cache: HashMap<PipeKey, wgpu::ComputePipeline>,
    overrides: HashMap<PipeKey, String>,
}

impl Pipelines {
    /// Test hook: `key` is compiled from `wgsl` instead of its shader (to inject a failing
    /// pipeline and check that it is an error, never a result).
    #[doc(hidden)]
    pub fn override_source(&mut self, key: PipeKey, wgsl: String) {
        self.cache.remove(&key);
        self.overrides.insert(key, wgsl);
    }

    /// The pipeline for `key`, compiled on first request.
    pub fn get(&mut self, device: &wgpu::Device, key: PipeKey) -> &wgpu::ComputePipeline {
        let src = self.overrides.get(&key).cloned();
        self.cache.entry(key).or_insert_with(|| {
            let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(key.entry()),
                source: wgpu::ShaderSource::Wgsl(src.unwrap_or_else(|| key.source()).into()),
            });
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(key.entry()),
                layout: None,
                module: &module,
                entry_point: Some(key.entry()),
                compilation_options: Default::default(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use naga::valid::{Capabilities, ValidationFlags, Validator};

    fn validate(name: &str, src: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        Validator::new(ValidationFlags::all(), Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        module
    }

    #[test]
    fn every_shader_file_parses_and_validates() {
        // Each file as written (the kernels with the activation helpers they use).
        validate("activation.wgsl", ACTIVATION_WGSL);
        validate("pool.wgsl", POOL_WGSL);
        validate("softmax.wgsl", SOFTMAX_WGSL);
        validate("stats.wgsl", STATS_WGSL);
        validate("conv.wgsl", &format!("{ACTIVATION_WGSL}\n{CONV_WGSL}"));
        validate("fc.wgsl", &format!("{ACTIVATION_WGSL}\n{FC_WGSL}"));
        validate("mppi_common.wgsl", MPPI_COMMON_WGSL);
    }

    #[test]
    fn every_pipeline_variant_validates() {
        for key in PipeKey::all() {
            let m = validate(&format!("{key:?}"), &key.source());
            assert!(
                m.entry_points.iter().any(|e| e.name == key.entry()),
                "{key:?}: no entry point {}",
                key.entry()
            );
        }
    }

    /// Every struct a shader binds as uniform or storage (directly or as an array's element)
    /// must have a host mirror with the same member names, offsets and sizes, and the same
    /// size: the one check that the two copies of each layout have not drifted.
    #[test]
    fn every_bound_wgsl_struct_matches_its_host_struct() {
        let mut host: HashMap<&str, (Vec<(&str, usize, usize)>, usize)> = HashMap::new();
        for (name, fields, size) in super::super::kernels::host_layouts()
            .into_iter()
            .chain(crate::planner::gpu::host_layouts())
        {
            assert!(host.insert(name, (fields, size)).is_none(), "{name} twice");
        }
        let mut seen = std::collections::HashSet::new();
        for key in PipeKey::all() {
            let src = key.source();
            let m = validate(&format!("{key:?}"), &src);
            for (_, var) in m.global_variables.iter() {
                if !matches!(
                    var.space,
                    naga::AddressSpace::Uniform | naga::AddressSpace::Storage { .. }
                ) {
                    continue;
                }
                let mut ty = &m.types[var.ty];
                if let naga::TypeInner::Array { base, .. } = ty.inner {
                    ty = &m.types[base];
                }
                let naga::TypeInner::Struct { members, span } = &ty.inner else {
                    continue;
                };
                let name = ty.name.as_deref().unwrap_or("?");
                let (fields, size) = host
                    .get(name)
                    .unwrap_or_else(|| panic!("{key:?}: WGSL struct {name} has no host mirror"));
                let wgsl: Vec<(String, usize, usize)> = members
                    .iter()
                    .map(|mb| {
                        let sz = m.types[mb.ty].inner.size(m.to_ctx()) as usize;
                        (mb.name.clone().unwrap_or_default(), mb.offset as usize, sz)
                    })
                    .collect();
                let rust: Vec<(String, usize, usize)> = fields
                    .iter()
                    .map(|&(n, o, s)| (n.to_string(), o, s))
                    .collect();
                assert_eq!(wgsl, rust, "{key:?}: {name} members (name, offset, size)");
                assert_eq!(*span as usize, *size, "{key:?}: {name} size");
                seen.insert(name.to_string());
            }
        }
        for name in host.keys() {
            assert!(
                seen.contains(*name),
                "host struct {name} is bound by no shader"
            );
        }
    }

    #[test]
    fn substitution_changes_the_tile_constant() {
        let s = PipeKey::Conv { tn: 128 }.source();
        assert!(s.contains("const TN: u32 = 128u;"));
        assert!(!s.contains("const TN: u32 = 64u;"));
        let s = PipeKey::Gemv { ct: 16 }.source();
        assert!(s.contains("const CT: u32 = 16u;"));
    }

    #[test]
    fn shader_files_in_the_tree_are_all_covered() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders");
        let mine = [
            "activation.wgsl",
            "conv.wgsl",
            "fc.wgsl",
            "pool.wgsl",
            "softmax.wgsl",
            "stats.wgsl",
            "mppi_common.wgsl",
            "mppi_rollout.wgsl",
            "mppi_weights.wgsl",
            "mppi_update.wgsl",
        ];
        for e in std::fs::read_dir(dir).unwrap() {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            if name.ends_with(".wgsl") {
                assert!(
                    mine.contains(&name.as_str()),
                    "{name} is not validated here"
                );
            }
        }
    }
}
