//! WGSL sources, their per-pipeline variants, and the pipeline cache (each pipeline is
//! compiled once per device and reused by every pass).

use super::tiling::TileSet;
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
/// Split-K's second half: the partial sums added, bias and activation applied.
pub const SPLITK_WGSL: &str = include_str!("../../shaders/splitk.wgsl");
/// The planner's uniform and stats blocks, prepended to each MPPI kernel.
pub const MPPI_COMMON_WGSL: &str = include_str!("../../shaders/mppi_common.wgsl");
/// MPPI rollouts (one invocation per sample) with the named cost terms.
pub const MPPI_ROLLOUT_WGSL: &str = include_str!("../../shaders/mppi_rollout.wgsl");
/// MPPI weights: min cost, best sample, softmax.
pub const MPPI_WEIGHTS_WGSL: &str = include_str!("../../shaders/mppi_weights.wgsl");
/// MPPI weighted update and warm-start shift.
pub const MPPI_UPDATE_WGSL: &str = include_str!("../../shaders/mppi_update.wgsl");
/// The robot loop's OOD score per crop (relative Mahalanobis of the x_f statistics).
pub const OOD_SCORE_WGSL: &str = include_str!("../../shaders/ood_score.wgsl");
/// The robot loop's fusion of crop outputs per segment.
pub const SEGMENT_FUSE_WGSL: &str = include_str!("../../shaders/segment_fuse.wgsl");
/// The robot loop's traversal cost per segment.
pub const SEGMENT_COST_WGSL: &str = include_str!("../../shaders/segment_cost.wgsl");
/// The robot loop's painting of the planner's packed cost grid.
pub const PAINT_GRID_WGSL: &str = include_str!("../../shaders/paint_grid.wgsl");

/// One compiled pipeline: the kernel and its substituted constants (tile width, and the
/// workgroup size of its [`TileSet`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PipeKey {
    /// `conv_gemm` with tile width `TN`.
    Conv {
        /// Output channels per tile (32, 64 or 128; 32 or 64 with the small tiles).
        tn: u32,
        /// Workgroup shape.
        tiles: TileSet,
    },
    /// `fc_gemv` with `CT` column groups.
    Gemv {
        /// Column groups (4, 8 or 16).
        ct: u32,
        /// Workgroup shape.
        tiles: TileSet,
    },
    /// `max_pool_3x3_s2`.
    MaxPool {
        /// Workgroup shape.
        tiles: TileSet,
    },
    /// `splitk_reduce`: a split GEMM's partial sums, bias and activation.
    SplitKReduce,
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
    /// The robot loop's `ood_score`.
    OodScore,
    /// The robot loop's `segment_fuse`.
    SegmentFuse,
    /// The robot loop's `segment_cost`.
    SegmentCost,
    /// The robot loop's `paint_grid`.
    PaintGrid,
}

/// The workgroup-size line of the kernels that come in both tile sets (`@workgroup_size(WG)`
/// and their workgroup arrays follow it).
const WG_DECL: &str = "const WG: u32 = ";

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
            PipeKey::Conv { tn, tiles } => format!(
                "{ACTIVATION_WGSL}\n{}",
                substitute(
                    &substitute(CONV_WGSL, "const TN: u32 = ", tn),
                    WG_DECL,
                    tiles.invocations()
                )
            ),
            PipeKey::Gemv { ct, tiles } => format!(
                "{ACTIVATION_WGSL}\n{}",
                substitute(
                    &substitute(FC_WGSL, "const CT: u32 = ", ct),
                    WG_DECL,
                    tiles.invocations()
                )
            ),
            PipeKey::MaxPool { tiles } => substitute(POOL_WGSL, WG_DECL, tiles.invocations()),
            PipeKey::SplitKReduce => format!("{ACTIVATION_WGSL}\n{SPLITK_WGSL}"),
            PipeKey::Softmax => SOFTMAX_WGSL.to_string(),
            PipeKey::ChannelStats => STATS_WGSL.to_string(),
            PipeKey::MppiRollout => format!("{MPPI_COMMON_WGSL}\n{MPPI_ROLLOUT_WGSL}"),
            PipeKey::MppiWeights => format!("{MPPI_COMMON_WGSL}\n{MPPI_WEIGHTS_WGSL}"),
            PipeKey::MppiUpdate => format!("{MPPI_COMMON_WGSL}\n{MPPI_UPDATE_WGSL}"),
            PipeKey::OodScore => OOD_SCORE_WGSL.to_string(),
            PipeKey::SegmentFuse => SEGMENT_FUSE_WGSL.to_string(),
            PipeKey::SegmentCost => SEGMENT_COST_WGSL.to_string(),
            PipeKey::PaintGrid => PAINT_GRID_WGSL.to_string(),
        }
    }

    /// The WGSL module of this pipeline on a device whose kernels take the tile set
    /// `device`: the planner's reductions (`mppi_weights`, `mppi_update`: one workgroup
    /// of WG threads each, whatever WG is) are built at its workgroup size; every other
    /// kernel carries its own set in its key ([`PipeKey::source`]).
    pub fn source_on(self, device: TileSet) -> String {
        match self {
            PipeKey::MppiWeights | PipeKey::MppiUpdate => {
                substitute(&self.source(), WG_DECL, device.invocations())
            }
            _ => self.source(),
        }
    }

    /// The entry point.
    pub fn entry(self) -> &'static str {
        match self {
            PipeKey::Conv { .. } => "conv_gemm",
            PipeKey::Gemv { .. } => "fc_gemv",
            PipeKey::MaxPool { .. } => "max_pool_3x3_s2",
            PipeKey::SplitKReduce => "splitk_reduce",
            PipeKey::Softmax => "softmax_rows",
            PipeKey::ChannelStats => "channel_stats",
            PipeKey::MppiRollout => "mppi_rollout",
            PipeKey::MppiWeights => "mppi_weights",
            PipeKey::MppiUpdate => "mppi_update",
            PipeKey::OodScore => "ood_score",
            PipeKey::SegmentFuse => "segment_fuse",
            PipeKey::SegmentCost => "segment_cost",
            PipeKey::PaintGrid => "paint_grid",
        }
    }

    /// The planner's pipelines.
    pub const MPPI: [PipeKey; 3] = [
        PipeKey::MppiRollout,
        PipeKey::MppiWeights,
        PipeKey::MppiUpdate,
    ];

    /// The robot loop's pipelines (frame outputs → the planner's grid).
    pub const ROBOT_LOOP: [PipeKey; 4] = [
        PipeKey::OodScore,
        PipeKey::SegmentFuse,
        PipeKey::SegmentCost,
        PipeKey::PaintGrid,
    ];

    /// Every pipeline the network backend may build with `tiles` (`split`: the split-K
    /// reduction too).
    pub fn network(tiles: TileSet, split: bool) -> Vec<PipeKey> {
        let mut v: Vec<PipeKey> = tiles
            .conv_tns()
            .iter()
            .map(|&tn| PipeKey::Conv { tn, tiles })
            .collect();
        v.extend(
            super::tiling::GEMV_CTS
                .iter()
                .map(|&ct| PipeKey::Gemv { ct, tiles }),
        );
        v.push(PipeKey::MaxPool { tiles });
        v.push(PipeKey::Softmax);
        v.push(PipeKey::ChannelStats);
        if split {
            v.push(PipeKey::SplitKReduce);
        }
        v
    }

    /// Every pipeline (network with either tile set, planner, robot loop): what the
    /// validation tests cover.
    pub fn all() -> Vec<PipeKey> {
        let mut v = PipeKey::network(TileSet::Standard, true);
        v.extend(PipeKey::network(TileSet::Small, false));
        v.extend(PipeKey::MPPI);
        v.extend(PipeKey::ROBOT_LOOP);
        v
    }
}

/// How shader modules are compiled.
///
/// - `Trusted` (the default): wgpu's runtime checks off
///   ([`wgpu::ShaderRuntimeChecks::unchecked`]: no bounds-check clamps around array
///   accesses, no loop-bounding counters, no guards on integer division) and workgroup
///   memory not zero-initialised, for every kernel [`PipeKey::trusted`] vouches for. Where a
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

impl PipeKey {
    /// Whether this kernel's modules may be compiled without runtime checks: every index it
    /// forms is proven in bounds of its bindings (given the extents the host checks before
    /// binding: [`super::kernels::OpSpec::extents`], asserted in
    /// [`super::kernels::build`]), every loop ends, every integer divisor is non-zero (the
    /// dispatch maths asserts it), and every workgroup array element is written before any
    /// invocation reads it (so zero-initialising workgroup memory changes nothing).
    pub fn trusted(self) -> bool {
        match self {
            // conv.wgsl. Workgroup memory: the A loop stores all TK·TM floats of As
            // (s < 4·TM, four k each) and the B loop all TK·NT vec4s of Bs before the first
            // barrier of every k step; reads (kk·TM + ty + i·MT < TK·TM, kk·NT + tx < TK·NT)
            // stay inside what was written, and the arrays are declared TK·TM and TK·NT long. The accumulators are named vectors, not an array. Global: A loads return 0 unless
            // m < m_total and k < k_total, and (without the pool) only read pixels with
            // 0 ≤ iy < hi, 0 ≤ ix < wi; channel segments lie inside the pixel stride and
            // the pool reads 2·ho ≤ hi rows (asserted by `conv_math`); B reads rows < k_pad
            // and column tiles < n_pad (n_pad is a multiple of every TN); epilogue writes
            // only m < m_total, n < n_out (split: into slice split < splits of the scratch,
            // whose extent is splits · m_total · n_out; the dispatch has n_tiles · splits
            // columns, so split = wid.x / n_tiles < splits). Its k steps stay below
            // k_steps (min with the total). Divisors cin4, hw_out, wo, kw, n_tiles ≥ 1
            // (asserted).
            PipeKey::Conv { .. } => true,
            // fc.wgsl. `red` ([ROWS][WG]) is written for all ROWS·WG entries before the
            // first barrier; the tree reads lid + s·CT < WG for ks < s. Weights: rows
            // 4·kq + 3 < 4·k4 ≤ k_pad, columns col4 < groups·CT ≤ n_pad/4. x: rows < p.rows
            // ≤ 4 (asserted), kq < k4 ≤ ldi/4. Writes n < n_out of rows < p.rows.
            PipeKey::Gemv { .. } => true,
            // pool.wgsl: no workgroup memory; taps are clamped to [0, hi) × [0, wi); the
            // channel c < c4 ≤ ldi/4 and co4 + c4 ≤ ldo/4 (asserted); c4, wo, ho ≥ 1.
            PipeKey::MaxPool { .. } => true,
            // splitk.wgsl: no workgroup memory; i < total = m_total·n_out before the
            // divisions by n_out (≥ 1) and hw_out (≥ 1, asserted); partial reads
            // k·total + i < splits·total (the scratch extent); writes only the real outputs
            // (the y extent is the conv epilogue's); bias reads n < n_out.
            PipeKey::SplitKReduce => true,
            // softmax.wgsl: one row per invocation, r < rows, j < k; the host checks the
            // buffer holds base + (rows − 1)·stride + k floats.
            PipeKey::Softmax => true,
            // stats.wgsl: i < batch·channels before the division by channels; x_f's two
            // channel segments lie inside the pixel stride (asserted); q < pixels.
            PipeKey::ChannelStats => true,
            // mppi_rollout.wgsl: no workgroup memory; k < K, t < T over buffers sized 2·T·K
            // and 2·T; map reads only inside map_w × map_h (the packed map holds every
            // cell); cell ≤ 255 into the 512-entry table; path-field reads 4·idx + j < 4·w·h
            // for in-map cells only (the buffer holds 16 bytes per packed cell). No integer
            // division.
            PipeKey::MppiRollout => true,
            // mppi_weights.wgsl: s_min / s_idx / s_sum are written by all 256 invocations
            // before each reduction's first barrier; k < K; the best index is clamped below
            // K. Loops step by WG up to K ≤ 2^24 (no wrap).
            PipeKey::MppiWeights => true,
            // mppi_update.wgsl: s_acc is written by all invocations before the barrier; the
            // dispatch is exactly 2·T workgroups (row < 2T); best < K; T ≥ 1 (validated).
            PipeKey::MppiUpdate => true,
            // The robot loop's kernels (ood_score, segment_fuse, segment_cost, paint_grid)
            // run once per frame over a few hundred crops, segments or grid words: they keep
            // wgpu's checks, which cost nothing measurable at that size, rather than carry a
            // proof that every table index (segment ids, lookup pixels) is in bounds.
            PipeKey::OodScore
            | PipeKey::SegmentFuse
            | PipeKey::SegmentCost
            | PipeKey::PaintGrid => false,
        }
    }
}

/// Pipelines built on first use and kept for the device's lifetime. Build them inside
/// [`super::failure::scoped`]: a shader that does not compile is then a classified error.
pub struct Pipelines {
    cache: HashMap<PipeKey, wgpu::ComputePipeline>,
    overrides: HashMap<PipeKey, String>,
    checks: ShaderChecks,
    /// The device's tile set for the kernels whose key does not carry one (the planner's),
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
    pub fn override_source(&mut self, key: PipeKey, wgsl: String) {
        self.cache.remove(&key);
        self.overrides.insert(key, wgsl);
    }

    /// The pipeline for `key`, compiled on first request.
    pub fn get(&mut self, device: &wgpu::Device, key: PipeKey) -> &wgpu::ComputePipeline {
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
                // SAFETY: `PipeKey::trusted` states, per kernel, why every access is in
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
                    // Every workgroup array is written before it is read (`PipeKey::trusted`).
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
        validate("splitk.wgsl", &format!("{ACTIVATION_WGSL}\n{SPLITK_WGSL}"));
        validate("conv.wgsl", &format!("{ACTIVATION_WGSL}\n{CONV_WGSL}"));
        validate("fc.wgsl", &format!("{ACTIVATION_WGSL}\n{FC_WGSL}"));
        validate("mppi_common.wgsl", MPPI_COMMON_WGSL);
        validate("ood_score.wgsl", OOD_SCORE_WGSL);
        validate("segment_fuse.wgsl", SEGMENT_FUSE_WGSL);
        validate("segment_cost.wgsl", SEGMENT_COST_WGSL);
        validate("paint_grid.wgsl", PAINT_GRID_WGSL);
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
            .chain(crate::gpu_loop::kernels::host_layouts())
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

    /// Workgroup memory and invocations each pipeline declares, from the module itself:
    /// within what its tile set requires of an adapter (`tiling::tile_set_for`), and the
    /// conv tiles sized to their TN.
    #[test]
    fn workgroup_memory_and_size_fit_the_tile_set() {
        let shape = |key: PipeKey| -> (u32, u32) {
            let m = validate(&format!("{key:?}"), &key.source());
            let bytes = m
                .global_variables
                .iter()
                .filter(|(_, v)| v.space == naga::AddressSpace::WorkGroup)
                .map(|(_, v)| m.types[v.ty].inner.size(m.to_ctx()))
                .sum();
            let ep = m
                .entry_points
                .iter()
                .find(|e| e.name == key.entry())
                .unwrap();
            (bytes, ep.workgroup_size.iter().product())
        };
        for key in PipeKey::all() {
            let tiles = match key {
                PipeKey::Conv { tiles, .. }
                | PipeKey::Gemv { tiles, .. }
                | PipeKey::MaxPool { tiles } => tiles,
                _ => TileSet::Standard,
            };
            let (b, inv) = shape(key);
            assert!(
                b <= tiles.workgroup_bytes() && inv <= tiles.invocations(),
                "{key:?} declares {b} bytes of workgroup memory, {inv} invocations"
            );
        }
        let std = TileSet::Standard;
        let small = TileSet::Small;
        assert_eq!(shape(PipeKey::Conv { tn: 64, tiles: std }), (8 << 10, 256));
        assert_eq!(shape(PipeKey::Conv { tn: 32, tiles: std }), (10 << 10, 256));
        assert_eq!(
            shape(PipeKey::Conv {
                tn: 128,
                tiles: std
            }),
            (10 << 10, 256)
        );
        assert_eq!(
            shape(PipeKey::Conv {
                tn: 64,
                tiles: small
            }),
            (6 << 10, 128)
        );
        assert_eq!(
            shape(PipeKey::Conv {
                tn: 32,
                tiles: small
            }),
            (6 << 10, 128)
        );
        assert_eq!(shape(PipeKey::Gemv { ct: 4, tiles: std }), (16 << 10, 256));
        assert_eq!(
            shape(PipeKey::Gemv {
                ct: 16,
                tiles: small
            }),
            (8 << 10, 128)
        );
        assert_eq!(shape(PipeKey::MaxPool { tiles: std }), (0, 256));
        assert_eq!(shape(PipeKey::MaxPool { tiles: small }), (0, 128));
        assert_eq!(shape(PipeKey::SplitKReduce), (0, 64));
        // The planner's reductions on a small-tile device: 128 threads, arrays to match.
        for (key, bytes) in [
            (PipeKey::MppiWeights, 3 * 4 * 128),
            (PipeKey::MppiUpdate, 4 * 128),
        ] {
            let src = key.source_on(small);
            let m = validate(&format!("{key:?} small"), &src);
            let b: u32 = m
                .global_variables
                .iter()
                .filter(|(_, v)| v.space == naga::AddressSpace::WorkGroup)
                .map(|(_, v)| m.types[v.ty].inner.size(m.to_ctx()))
                .sum();
            let ep = m
                .entry_points
                .iter()
                .find(|e| e.name == key.entry())
                .unwrap();
            assert_eq!((b, ep.workgroup_size), (bytes, [128, 1, 1]), "{key:?}");
            assert_eq!(key.source_on(std), key.source());
        }
    }

    /// Storage buffers each kernel binds (counted in the module): none needs more than
    /// `tiling::STORAGE_BUFFERS_NEEDED` (6), which the adapter check requires — within the
    /// 8 per stage of WebGPU's defaults and a Raspberry Pi 5, above OpenGL ES 3.1's 4.
    #[test]
    fn storage_buffers_per_kernel_fit_the_adapter_check() {
        let mut most = 0;
        let mut counts = Vec::new();
        for key in PipeKey::all() {
            let m = validate(&format!("{key:?}"), &key.source());
            let n = m
                .global_variables
                .iter()
                .filter(|(_, v)| matches!(v.space, naga::AddressSpace::Storage { .. }))
                .count() as u32;
            counts.push(format!("{}: {n}", key.entry()));
            most = most.max(n);
        }
        counts.dedup();
        eprintln!("storage buffers per kernel: {}", counts.join(", "));
        assert_eq!(
            most,
            super::super::tiling::STORAGE_BUFFERS_NEEDED,
            "{counts:?}"
        );
        let n = |key: PipeKey| {
            let m = validate("", &key.source());
            m.global_variables
                .iter()
                .filter(|(_, v)| matches!(v.space, naga::AddressSpace::Storage { .. }))
                .count()
        };
        let std = TileSet::Standard;
        assert_eq!(n(PipeKey::Conv { tn: 64, tiles: std }), 5);
        assert_eq!(n(PipeKey::Gemv { ct: 4, tiles: std }), 4);
        assert_eq!(n(PipeKey::SplitKReduce), 3);
    }

    #[test]
    fn substitution_changes_the_tile_constant() {
        let s = PipeKey::Conv {
            tn: 128,
            tiles: TileSet::Standard,
        }
        .source();
        assert!(s.contains("const TN: u32 = 128u;"));
        assert!(!s.contains("const TN: u32 = 64u;"));
        assert!(s.contains("const WG: u32 = 256u;"));
        let s = PipeKey::Gemv {
            ct: 16,
            tiles: TileSet::Small,
        }
        .source();
        assert!(s.contains("const CT: u32 = 16u;"));
        assert!(s.contains("const WG: u32 = 128u;"));
        let s = PipeKey::MaxPool {
            tiles: TileSet::Small,
        }
        .source();
        assert!(s.contains("const WG: u32 = 128u;"));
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
            "splitk.wgsl",
            "mppi_common.wgsl",
            "mppi_rollout.wgsl",
            "mppi_weights.wgsl",
            "mppi_update.wgsl",
            "ood_score.wgsl",
            "segment_fuse.wgsl",
            "segment_cost.wgsl",
            "paint_grid.wgsl",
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
