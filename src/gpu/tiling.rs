//! Tile and chunk choices, as plain functions on plain numbers (unit-tested without a device):
//! the kernels' tile shapes, and how many patches one pass holds within the adapter's
//! binding limits and the memory budget ([`chunk_size`], [`default_budget`]).
//!
//! The kernels' shapes: the implicit-GEMM conv (`shaders/conv.wgsl`) runs `WG` invocations
//! (256, or 128 with the [`TileSet::Small`] tiles), each accumulating 4 × 4 outputs, so a
//! tile of `TN` output channels holds `TM = 4 · WG / (TN / 4)` pixels; it steps through k by
//! [`TK`]. The GEMV (`shaders/fc.wgsl`) gives each workgroup `4 · CT` output columns and
//! splits k over `WG / CT` slices. Which tile set an adapter gets is [`tile_set_for`]; how a
//! GEMM with few tiles is split over k to fill the device is [`gemm_tiling`].

use crate::failure::ShortLimit;

/// Invocations per workgroup of the conv and GEMV kernels with the standard tiles.
pub const WG: u32 = 256;
/// Reduction step of the conv GEMM (weights are packed with k padded to a multiple of it).
pub const TK: usize = 16;
/// Weight columns are padded to a multiple of this, so any tile width up to it reads
/// whole, zero-padded rows (no guards on B loads).
pub const N_ALIGN: usize = 128;
/// Rows up to which fully connected layers take the GEMV path instead of the GEMM.
pub const GEMV_MAX_ROWS: usize = 4;
/// Tile widths the conv shader is built with.
pub const CONV_TNS: [u32; 3] = [32, 64, 128];
/// Column-group counts the GEMV shader is built with.
pub const GEMV_CTS: [u32; 3] = [4, 8, 16];
/// The most workgroups one dispatch dimension may have (WebGPU's default limit).
pub const MAX_GROUPS_PER_DIM: u32 = 65535;

/// Pixels per conv tile for tile width `tn` (standard tiles).
pub const fn conv_tm(tn: u32) -> u32 {
    TileSet::Standard.conv_tm(tn)
}

/// The workgroup shape the network's kernels are compiled with. One WGSL source per kernel
/// serves both (the host substitutes `WG`, and the tile width, per pipeline); the set is
/// part of every network pipeline's cache key.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TileSet {
    /// 256 invocations; conv tiles 32, 64 or 128 wide (8–10 KiB of workgroup memory), the
    /// GEMV's reduction 16 KiB. WebGPU's default limits (a Raspberry Pi 5's V3D) hold it.
    Standard,
    /// 128 invocations; conv tiles 32 or 64 wide (6 KiB), the GEMV's reduction 8 KiB: for
    /// adapters with fewer than 256 invocations or 16 KiB of workgroup memory (OpenGL ES
    /// 3.1-class boards offer 128 and 16 352 bytes).
    Small,
}

impl TileSet {
    /// Invocations per workgroup of the conv, GEMV and pool kernels.
    pub const fn invocations(self) -> u32 {
        match self {
            TileSet::Standard => WG,
            TileSet::Small => WG / 2,
        }
    }

    /// The most workgroup memory any kernel of the set declares (bytes).
    pub const fn workgroup_bytes(self) -> u32 {
        match self {
            TileSet::Standard => 16 << 10,
            TileSet::Small => 8 << 10,
        }
    }

    /// Conv tile widths the set is built with (a 128-wide tile of 128 invocations would
    /// hold 9 KiB of B tile, over the small set's 8 KiB).
    pub fn conv_tns(self) -> &'static [u32] {
        match self {
            TileSet::Standard => &CONV_TNS,
            TileSet::Small => &CONV_TNS[..2],
        }
    }

    /// Pixels per conv tile of width `tn`.
    pub const fn conv_tm(self, tn: u32) -> u32 {
        4 * (self.invocations() / (tn / 4))
    }

    /// "standard" or "small".
    pub fn name(self) -> &'static str {
        match self {
            TileSet::Standard => "standard",
            TileSet::Small => "small",
        }
    }

    /// `RSNET_GPU_TILES`'s value: `standard`, `small`, or empty / `auto` for the adapter's
    /// choice.
    pub fn parse(v: &str) -> Result<Option<TileSet>, String> {
        match v.trim().to_ascii_lowercase().as_str() {
            "" | "auto" => Ok(None),
            "standard" => Ok(Some(TileSet::Standard)),
            "small" => Ok(Some(TileSet::Small)),
            _ => Err(format!(
                "RSNET_GPU_TILES={v:?} is not one of standard, small, auto"
            )),
        }
    }
}

/// Storage buffers per shader stage the kernels need: the most any network or planner
/// kernel binds (the planner's rollout binds 6 since it reads the global path's field; the
/// conv and the planner's update 5; counted from the modules by a test in `pipelines`).
pub const STORAGE_BUFFERS_NEEDED: u32 = 6;
/// The storage binding size the kernels need (WebGPU's default, 128 MiB, is far more).
pub const MIN_STORAGE_BINDING: u64 = 16 << 20;

/// The tile set for an adapter with limits `l`: the standard one where it fits, the small
/// one where only that fits, or the first limit that is short for even the small one
/// (what `context::kernel_fit` reports). `forced` (`GpuNetOptions::tiles`,
/// `RSNET_GPU_TILES`) picks one; forcing the standard tiles on an adapter too small for
/// them is the same error.
pub fn tile_set_for(l: &wgpu::Limits, forced: Option<TileSet>) -> Result<TileSet, ShortLimit> {
    let short = |limit: &'static str, have: u64, need: u64| {
        (have < need).then_some(ShortLimit { limit, have, need })
    };
    let common = [
        short(
            "max_storage_buffer_binding_size",
            l.max_storage_buffer_binding_size,
            MIN_STORAGE_BINDING,
        ),
        short(
            "max_storage_buffers_per_shader_stage",
            l.max_storage_buffers_per_shader_stage as u64,
            STORAGE_BUFFERS_NEEDED as u64,
        ),
    ];
    if let Some(s) = common.into_iter().flatten().next() {
        return Err(s);
    }
    let fits = |t: TileSet| -> Result<TileSet, ShortLimit> {
        let checks = [
            short(
                "max_compute_workgroup_storage_size",
                l.max_compute_workgroup_storage_size as u64,
                t.workgroup_bytes() as u64,
            ),
            short(
                "max_compute_invocations_per_workgroup",
                l.max_compute_invocations_per_workgroup as u64,
                t.invocations() as u64,
            ),
            short(
                "max_compute_workgroup_size_x",
                l.max_compute_workgroup_size_x as u64,
                t.invocations() as u64,
            ),
        ];
        match checks.into_iter().flatten().next() {
            Some(s) => Err(s),
            None => Ok(t),
        }
    };
    match forced {
        Some(t) => fits(t),
        None => fits(TileSet::Standard).or_else(|_| fits(TileSet::Small)),
    }
}

/// The largest split-K target accepted (4 × the 2 × 132 of an H100, rounded): it bounds
/// the partial sums' scratch ([`splitk_scratch_floats`]: 32 MiB with the standard tiles,
/// inside any adapter's 128 MiB binding).
pub const MAX_TARGET_WORKGROUPS: u32 = 1024;

/// Workgroups that fill a device of type `device_type`, the default of the split-K rule
/// ([`gemm_tiling`]): `RSNET_GPU_TARGET_WORKGROUPS` when set (`env`); else 264 on a
/// discrete card (2 × the 132 SMs of an H100, the largest card the backend targets: a
/// smaller card then gets a few more, shorter workgroups than it needs, which costs a
/// reduction of a few hundred KB), 32 on an integrated GPU (a few to a few dozen compute
/// units), 1 on a CPU driver (lavapipe runs workgroups on a handful of threads: splitting
/// only adds work) and 64 otherwise. wgpu reports no SM count, hence a heuristic.
pub fn default_target_workgroups(
    device_type: wgpu::DeviceType,
    env: Option<&str>,
) -> Result<u32, String> {
    if let Some(v) = env {
        return match v.trim().parse::<u32>() {
            Ok(n) if (1..=MAX_TARGET_WORKGROUPS).contains(&n) => Ok(n),
            _ => Err(format!(
                "RSNET_GPU_TARGET_WORKGROUPS={v:?} is not a whole number from 1 to \
                 {MAX_TARGET_WORKGROUPS}"
            )),
        };
    }
    Ok(match device_type {
        wgpu::DeviceType::DiscreteGpu => 264,
        wgpu::DeviceType::IntegratedGpu => 32,
        wgpu::DeviceType::Cpu => 1,
        _ => 64,
    })
}

/// How the network's GEMMs are tiled: the tile set and how many workgroups fill the device.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Tiling {
    /// Workgroup shape.
    pub set: TileSet,
    /// Workgroups a dispatch should have to fill the device; a GEMM with fewer tiles is
    /// split over k ([`gemm_tiling`]). 1: never split.
    pub target_workgroups: u32,
}

impl Default for Tiling {
    /// Standard tiles, never split.
    fn default() -> Self {
        Tiling {
            set: TileSet::Standard,
            target_workgroups: 1,
        }
    }
}

/// Most k-splits of one GEMM.
pub const MAX_SPLITS: u32 = 16;
/// Fewest k steps ([`TK`] each) a split runs: below that the partial sums' traffic and the
/// reduction outweigh the parallelism.
pub const MIN_SPLIT_STEPS: u32 = 4;

/// One GEMM's tiling: tile shape, the tile grid and the split over k.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GemmTiling {
    /// Output channels per tile.
    pub tn: u32,
    /// Output pixels (rows) per tile.
    pub tm: u32,
    /// Row tiles.
    pub m_tiles: u32,
    /// Column tiles.
    pub n_tiles: u32,
    /// Slices of k, each a workgroup per tile (1: no split, the epilogue in the GEMM).
    pub splits: u32,
    /// k steps per slice (the last may be shorter, never empty).
    pub steps_per_split: u32,
}

impl GemmTiling {
    /// Workgroups of the GEMM dispatch.
    pub fn workgroups(&self) -> u64 {
        self.m_tiles as u64 * self.n_tiles as u64 * self.splits as u64
    }
}

/// The tiling of a GEMM of `m_total` rows, `n_out` columns and `k_steps` steps of [`TK`]
/// under `t`: the tile width of [`conv_tn`] (capped at what the set builds), and, when its
/// tiles are fewer than `t.target_workgroups`, a split of k into
/// `min(⌈target / tiles⌉, k_steps / MIN_SPLIT_STEPS, MAX_SPLITS)` slices of equal steps
/// (so `splits · tiles < 2 · target`, which bounds the partial sums' scratch:
/// [`splitk_scratch_floats`]).
pub fn gemm_tiling(m_total: usize, n_out: usize, k_steps: u32, t: Tiling) -> GemmTiling {
    let tn = conv_tn(n_out, m_total).min(*t.set.conv_tns().last().expect("tile widths"));
    let tm = t.set.conv_tm(tn);
    let m_tiles = m_total.div_ceil(tm as usize).max(1) as u32;
    let n_tiles = n_out.div_ceil(tn as usize).max(1) as u32;
    let tiles = m_tiles.saturating_mul(n_tiles);
    let mut splits = 1;
    if tiles < t.target_workgroups {
        splits = t
            .target_workgroups
            .div_ceil(tiles)
            .min(k_steps / MIN_SPLIT_STEPS)
            .clamp(1, MAX_SPLITS);
    }
    let steps_per_split = k_steps.div_ceil(splits).max(1);
    GemmTiling {
        tn,
        tm,
        m_tiles,
        n_tiles,
        splits: k_steps.div_ceil(steps_per_split).max(1),
        steps_per_split,
    }
}

/// Floats of scratch that holds any split GEMM's partial sums under `t` (`splits` slices of
/// `m_total × n_out`, at most `splits · tiles · TM · TN` with `TM · TN = 16 · WG`, and
/// `splits · tiles < 2 · target`); 0 when nothing is split.
pub fn splitk_scratch_floats(t: Tiling) -> usize {
    if t.target_workgroups <= 1 {
        return 0;
    }
    2 * t.target_workgroups as usize * 16 * t.set.invocations() as usize
}

/// Rounds `x` up to a multiple of `a`.
pub const fn round_up(x: usize, a: usize) -> usize {
    x.div_ceil(a) * a
}

/// Output-channel tile width for a GEMM with `n_out` columns over `m_total` rows.
///
/// Narrow layers get narrow tiles (the 3×3 convs have 32 outputs; reduce2 has 9), so no
/// more than a tile's worth of columns is wasted; wide layers over few rows (the fully
/// connected layers at batch 5..63) get the widest tile, whose short `TM = 32` wastes the
/// fewest rows; everything else takes 64 × 64, the best reuse per staged value.
pub fn conv_tn(n_out: usize, m_total: usize) -> u32 {
    if n_out <= 32 {
        32
    } else if n_out > 64 && m_total < conv_tm(64) as usize {
        128
    } else {
        64
    }
}

/// Column groups per GEMV workgroup for `n_out` columns: the widest that still gives at
/// least 64 workgroups (to spread one row's k-loop over many cores), else the narrowest.
pub fn gemv_ct(n_out: usize) -> u32 {
    for ct in [16u32, 8] {
        if n_out.div_ceil(4 * ct as usize) >= 64 {
            return ct;
        }
    }
    4
}

/// Splits `groups` workgroups over dispatch dimensions y and z (x is the column tiles),
/// each at most [`MAX_GROUPS_PER_DIM`]; the kernel recombines `y + z · ny` and skips the
/// overhang.
pub fn split_groups(groups: u32) -> (u32, u32) {
    let g = groups.max(1);
    let y = g.min(MAX_GROUPS_PER_DIM);
    (y, g.div_ceil(y))
}

/// What one pass of patches needs on the device, in bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PassBytes {
    /// The largest single buffer per patch (what the binding and buffer-size limits cap).
    pub largest_per_patch: u64,
    /// Every buffer of a pass per patch (activations, outputs, the readback staging).
    pub total_per_patch: u64,
    /// What does not grow with the chunk: the resident weights and parameter blocks.
    pub fixed: u64,
}

/// What bounds the patches of one pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ChunkLimits {
    /// The adapter's `max_storage_buffer_binding_size`.
    pub max_binding: u64,
    /// The adapter's `max_buffer_size`.
    pub max_buffer: u64,
    /// Device memory the network may use (weights + one pass), if bounded.
    pub budget: Option<u64>,
    /// The most patches a pass holds whatever the rest allows.
    pub cap: usize,
}

/// Why not even one patch fits a pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ChunkError {
    /// One patch's largest buffer exceeds what the adapter binds.
    Binding {
        /// Bytes of that buffer.
        per_patch: u64,
        /// `max_storage_buffer_binding_size`.
        max_binding: u64,
        /// `max_buffer_size`.
        max_buffer: u64,
    },
    /// The weights and one patch's buffers exceed the memory budget.
    Budget {
        /// Weights + one patch.
        needed: u64,
        /// The budget.
        budget: u64,
    },
}

impl std::fmt::Display for ChunkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            ChunkError::Binding {
                per_patch,
                max_binding,
                max_buffer,
            } => write!(
                f,
                "one patch needs a {per_patch}-byte buffer; the adapter binds at most {} bytes \
                 (max_storage_buffer_binding_size {max_binding}, max_buffer_size {max_buffer})",
                max_binding.min(max_buffer)
            ),
            ChunkError::Budget { needed, budget } => write!(
                f,
                "the weights and one patch need {} MiB of GPU memory, more than the budget of \
                 {} MiB (--gpu-memory-mb, RSNET_GPU_MEMORY_MB or GpuNetOptions::memory_budget)",
                needed.div_ceil(1 << 20),
                budget >> 20
            ),
        }
    }
}

/// Patches per pass: the most whose largest buffer fits the binding limits, whose buffers
/// plus the weights fit the memory budget, and at most `cap` (at least 1, else an error
/// naming what is short).
pub fn chunk_size(b: PassBytes, l: ChunkLimits) -> Result<usize, ChunkError> {
    let bind = l.max_binding.min(l.max_buffer);
    if b.largest_per_patch > bind {
        return Err(ChunkError::Binding {
            per_patch: b.largest_per_patch,
            max_binding: l.max_binding,
            max_buffer: l.max_buffer,
        });
    }
    let mut n = (bind / b.largest_per_patch.max(1)).min(l.cap.max(1) as u64);
    if let Some(budget) = l.budget {
        let needed = b.fixed + b.total_per_patch;
        if needed > budget {
            return Err(ChunkError::Budget { needed, budget });
        }
        n = n.min((budget - b.fixed) / b.total_per_patch.max(1));
    }
    Ok(n.max(1) as usize)
}

/// The default memory budget of an adapter: `RSNET_GPU_MEMORY_MB` when set (`env`);
/// otherwise, for an adapter that shares the host's memory (integrated GPUs such as a
/// Raspberry Pi's V3D or a Jetson's, and CPU drivers), half of what the host has available
/// (`host_available`, from /proc/meminfo), so a pass cannot push the board into the OS's
/// out-of-memory killer; a discrete card's memory size is not exposed by wgpu, so there only
/// the binding limits and the chunk cap bound a pass (set the variable on small cards).
pub fn default_budget(
    device_type: wgpu::DeviceType,
    env: Option<&str>,
    host_available: Option<u64>,
) -> Result<Option<u64>, String> {
    if let Some(v) = env {
        return match v.trim().parse::<u64>() {
            Ok(mb) if mb > 0 => Ok(Some(mb << 20)),
            _ => Err(format!(
                "RSNET_GPU_MEMORY_MB={v:?} is not a positive whole number of MiB"
            )),
        };
    }
    let shared = matches!(
        device_type,
        wgpu::DeviceType::IntegratedGpu | wgpu::DeviceType::Cpu
    );
    Ok(if shared {
        host_available.map(|b| b / 2)
    } else {
        None
    })
}

/// The host's available memory (`MemAvailable` of /proc/meminfo; None elsewhere).
pub fn host_available_bytes() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = s.lines().find(|l| l.starts_with("MemAvailable:"))?;
    let kb: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024)
}

/// The patches of each pass when `batch` patches run at most `chunk` a pass: as equal as
/// can be (`⌈batch / ⌈batch / chunk⌉⌉`), so one plan serves every pass of the batch (the
/// last pass, shorter by less than the number of passes, runs on it too).
pub fn balanced_chunk(batch: usize, chunk: usize) -> usize {
    let passes = batch.div_ceil(chunk.max(1)).max(1);
    batch.div_ceil(passes).max(1)
}

/// The chunks `batch` patches run in, at most `chunk` each: `(start, len)` pairs.
pub fn chunks(batch: usize, chunk: usize) -> Vec<(usize, usize)> {
    let c = chunk.max(1);
    (0..batch.div_ceil(c))
        .map(|i| (i * c, c.min(batch - i * c)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tile_shapes_fill_the_workgroup() {
        for tn in CONV_TNS {
            let (nt, mt) = (tn / 4, WG / (tn / 4));
            assert_eq!(nt * mt, WG);
            assert_eq!(conv_tm(tn), 4 * mt);
            // The tiles the shader declares (As: TK·TM f32, Bs: TK·NT vec4) fit 16 KiB.
            assert!(TK as u32 * conv_tm(tn) * 4 + TK as u32 * nt * 16 <= 16 << 10);
            assert_eq!(N_ALIGN as u32 % tn, 0);
        }
        assert_eq!(conv_tm(32), 128);
        assert_eq!(conv_tm(64), 64);
        assert_eq!(conv_tm(128), 32);
        for ct in GEMV_CTS {
            assert_eq!(WG % ct, 0);
            assert!((WG / ct).is_power_of_two());
            assert_eq!(N_ALIGN as u32 % (4 * ct), 0);
        }
    }

    #[test]
    fn small_tiles_fill_128_invocations_within_8_kib() {
        let t = TileSet::Small;
        for &tn in t.conv_tns() {
            let (nt, mt) = (tn / 4, t.invocations() / (tn / 4));
            assert_eq!(nt * mt, t.invocations());
            assert_eq!(t.conv_tm(tn) * tn, 16 * t.invocations());
            assert!(TK as u32 * t.conv_tm(tn) * 4 + TK as u32 * nt * 16 <= t.workgroup_bytes());
        }
        // A 128-wide tile would not fit: 16 · 32 vec4s of B alone are 8 KiB.
        assert!(TK as u32 * t.conv_tm(128) * 4 + TK as u32 * 32 * 16 > t.workgroup_bytes());
        // The GEMV's reduction: ROWS · WG vec4s.
        assert_eq!(4 * t.invocations() * 16, t.workgroup_bytes());
        assert_eq!(
            4 * TileSet::Standard.invocations() * 16,
            TileSet::Standard.workgroup_bytes()
        );
        assert_eq!(TileSet::parse("small"), Ok(Some(TileSet::Small)));
        assert_eq!(TileSet::parse(" Standard "), Ok(Some(TileSet::Standard)));
        assert_eq!(TileSet::parse("auto"), Ok(None));
        assert!(TileSet::parse("tiny")
            .unwrap_err()
            .contains("RSNET_GPU_TILES"));
    }

    #[test]
    fn the_tile_set_follows_the_adapter_limits() {
        let with = |f: fn(&mut wgpu::Limits)| {
            let mut l = wgpu::Limits::default();
            f(&mut l);
            l
        };
        // A desktop card (Vulkan on an RTX/H100: 48 KiB, 1024 invocations).
        let desktop = with(|l| {
            l.max_compute_workgroup_storage_size = 48 << 10;
            l.max_compute_invocations_per_workgroup = 1024;
            l.max_compute_workgroup_size_x = 1024;
            l.max_storage_buffers_per_shader_stage = 1 << 20;
        });
        assert_eq!(tile_set_for(&desktop, None), Ok(TileSet::Standard));
        assert_eq!(
            tile_set_for(&desktop, Some(TileSet::Small)),
            Ok(TileSet::Small)
        );
        // A Jetson Orin (Vulkan: 48 KiB shared, 1024 invocations, 2^20 storage buffers)
        // reports the same limits as the desktop card: the standard tiles.
        // Raspberry Pi 5's V3D: 16 KiB, 256 invocations, 8 storage buffers: the standard
        // tiles exactly (WebGPU's defaults).
        let pi5 = with(|l| {
            l.max_compute_workgroup_storage_size = 16 << 10;
            l.max_compute_invocations_per_workgroup = 256;
            l.max_compute_workgroup_size_x = 256;
            l.max_storage_buffers_per_shader_stage = 8;
        });
        assert_eq!(tile_set_for(&pi5, None), Ok(TileSet::Standard));
        // A GLES 3.1-class board (128 invocations) or 16 352 bytes of workgroup memory
        // (wgpu's downlevel defaults): the small tiles.
        let gles = with(|l| {
            l.max_compute_invocations_per_workgroup = 128;
            l.max_compute_workgroup_size_x = 128;
        });
        assert_eq!(tile_set_for(&gles, None), Ok(TileSet::Small));
        let s = tile_set_for(&gles, Some(TileSet::Standard)).unwrap_err();
        assert_eq!(
            (s.limit, s.have, s.need),
            ("max_compute_invocations_per_workgroup", 128, 256)
        );
        let tight = with(|l| l.max_compute_workgroup_storage_size = 16352);
        assert_eq!(tile_set_for(&tight, None), Ok(TileSet::Small));
        // Below even the small tiles: the limit that is short, against the small need.
        let s = tile_set_for(
            &with(|l| l.max_compute_invocations_per_workgroup = 64),
            None,
        )
        .unwrap_err();
        assert_eq!(
            (s.limit, s.have, s.need),
            ("max_compute_invocations_per_workgroup", 64, 128)
        );
        let s =
            tile_set_for(&with(|l| l.max_compute_workgroup_storage_size = 4096), None).unwrap_err();
        assert_eq!(s.need, 8 << 10);
        let s =
            tile_set_for(&with(|l| l.max_storage_buffers_per_shader_stage = 4), None).unwrap_err();
        assert_eq!(
            (s.limit, s.need),
            ("max_storage_buffers_per_shader_stage", 6)
        );
        assert!(tile_set_for(&wgpu::Limits::downlevel_webgl2_defaults(), None).is_err());
    }

    #[test]
    fn split_k_fills_the_target_and_never_leaves_a_slice_empty() {
        let h100 = |set| Tiling {
            set,
            target_workgroups: 264,
        };
        // Block 2's 3×3 convs at 224², batch 1: 28² pixels, 32 outputs, k = 1152 (72 steps):
        // 7 tiles of 128 × 32, split 15 × 5 steps (the last 2) → 105 workgroups.
        let g = gemm_tiling(784, 32, 72, h100(TileSet::Standard));
        assert_eq!((g.tn, g.tm, g.m_tiles, g.n_tiles), (32, 128, 7, 1));
        assert_eq!((g.splits, g.steps_per_split), (15, 5));
        assert_eq!(g.workgroups(), 105);
        // Block 1's at batch 1 (56²: 25 tiles) split 11 ways.
        let g = gemm_tiling(3136, 32, 72, h100(TileSet::Standard));
        assert_eq!((g.m_tiles, g.splits, g.steps_per_split), (25, 11, 7));
        // At batch 64 block 2 has 392 tiles already: no split.
        let g = gemm_tiling(64 * 784, 32, 72, h100(TileSet::Standard));
        assert_eq!((g.splits, g.steps_per_split), (1, 72));
        // fc2 as a GEMM at batch 64: 1 × 25 tiles of 64 × 64 over 97 steps → 11 splits.
        let g = gemm_tiling(64, 1550, 97, h100(TileSet::Standard));
        assert_eq!((g.tn, g.m_tiles, g.n_tiles), (64, 1, 25));
        assert_eq!(g.splits, 11);
        // reduce2 at batch 1 (k = 64·9 = 36 steps, 5² · 9): one tile, 9 splits of 4 steps.
        let g = gemm_tiling(25, 9, 36, h100(TileSet::Standard));
        assert_eq!((g.splits, g.steps_per_split), (9, 4));
        // A CPU driver (target 1) never splits; short k never splits.
        assert_eq!(gemm_tiling(784, 32, 72, Tiling::default()).splits, 1);
        assert_eq!(gemm_tiling(784, 32, 7, h100(TileSet::Standard)).splits, 1);
        // The small tiles halve TM, and cap TN at 64.
        let g = gemm_tiling(16, 1550, 97, h100(TileSet::Small));
        assert_eq!((g.tn, g.tm), (64, 32));
        // The invariants, over a sweep.
        for set in [TileSet::Standard, TileSet::Small] {
            for target in [1, 2, 7, 64, 264, MAX_TARGET_WORKGROUPS] {
                let t = Tiling {
                    set,
                    target_workgroups: target,
                };
                for m in [1, 5, 25, 64, 784, 3136, 50176] {
                    for n in [9, 32, 64, 128, 1550] {
                        for k_steps in [1, 3, 4, 13, 72, 97] {
                            let g = gemm_tiling(m, n, k_steps, t);
                            assert!(g.splits >= 1 && g.splits <= MAX_SPLITS);
                            assert!(g.splits * g.steps_per_split >= k_steps);
                            assert!((g.splits - 1) * g.steps_per_split < k_steps, "{g:?}");
                            let tiles = g.m_tiles as u64 * g.n_tiles as u64;
                            assert!(g.m_tiles as usize * g.tm as usize >= m);
                            assert!(g.n_tiles as usize * g.tn as usize >= n);
                            if g.splits > 1 {
                                assert!(tiles < target as u64);
                                assert!(g.steps_per_split >= MIN_SPLIT_STEPS);
                                assert!(g.workgroups() < 2 * target as u64);
                                let scratch = g.splits as usize * m * n;
                                assert!(scratch <= splitk_scratch_floats(t), "{g:?}");
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(splitk_scratch_floats(Tiling::default()), 0);
    }

    #[test]
    fn the_split_target_follows_the_device_type() {
        use wgpu::DeviceType::*;
        assert_eq!(default_target_workgroups(DiscreteGpu, None), Ok(264));
        assert_eq!(default_target_workgroups(Cpu, None), Ok(1));
        assert_eq!(default_target_workgroups(IntegratedGpu, None), Ok(32));
        assert_eq!(default_target_workgroups(Cpu, Some("264")), Ok(264));
        assert!(default_target_workgroups(Cpu, Some("0")).is_err());
        assert!(default_target_workgroups(Cpu, Some("1025")).is_err());
        let most = Tiling {
            set: TileSet::Standard,
            target_workgroups: MAX_TARGET_WORKGROUPS,
        };
        assert_eq!(splitk_scratch_floats(most) * 4, 32 << 20);
    }

    #[test]
    fn conv_tile_width_follows_the_layer() {
        assert_eq!(conv_tn(32, 50176), 32); // dense conv2
        assert_eq!(conv_tn(9, 576), 32); // reduce2
        assert_eq!(conv_tn(64, 12544), 64); // stem, reduce1
        assert_eq!(conv_tn(128, 3136), 64); // dense conv1, transition
        assert_eq!(conv_tn(1550, 16), 128); // fc at batch 16
        assert_eq!(conv_tn(1550, 64), 64); // fc at batch 64
        assert_eq!(conv_tn(1, 7), 32);
    }

    #[test]
    fn gemv_width_keeps_many_workgroups() {
        assert_eq!(gemv_ct(1550), 4);
        assert_eq!(gemv_ct(4096), 16);
        assert_eq!(gemv_ct(2048), 8);
        assert_eq!(gemv_ct(1), 4);
    }

    #[test]
    fn groups_split_over_two_dimensions() {
        assert_eq!(split_groups(0), (1, 1));
        assert_eq!(split_groups(10), (10, 1));
        assert_eq!(split_groups(65535), (65535, 1));
        assert_eq!(split_groups(65536), (65535, 2));
        let (y, z) = split_groups(200_000);
        assert!(y * z >= 200_000 && y <= MAX_GROUPS_PER_DIM);
    }

    fn bytes_224() -> PassBytes {
        // 224²: block 1 is the largest buffer (56·56·256 floats); about 9 MB a patch in all.
        PassBytes {
            largest_per_patch: 56 * 56 * 256 * 4,
            total_per_patch: 9_000_000,
            fixed: 28 << 20,
        }
    }

    #[test]
    fn chunks_respect_binding_limits() {
        let lim = |max_binding, max_buffer, cap| ChunkLimits {
            max_binding,
            max_buffer,
            budget: None,
            cap,
        };
        // lavapipe binds 128 MiB: 41 patches of block 1.
        assert_eq!(
            chunk_size(bytes_224(), lim(128 << 20, u64::MAX, 64)),
            Ok(41)
        );
        assert_eq!(chunk_size(bytes_224(), lim(4 << 30, 4 << 30, 64)), Ok(64));
        assert_eq!(
            chunk_size(bytes_224(), lim(1 << 30, 256 << 20, 1000)),
            Ok(83)
        );
        let e = chunk_size(bytes_224(), lim(1 << 20, u64::MAX, 64)).unwrap_err();
        assert!(matches!(e, ChunkError::Binding { .. }));
        assert!(e.to_string().contains("max_storage_buffer_binding_size"));
        assert_eq!(chunks(5, 2), vec![(0, 2), (2, 2), (4, 1)]);
        assert_eq!(chunks(3, 64), vec![(0, 3)]);
        assert_eq!(chunks(64, 41), vec![(0, 41), (41, 23)]);
    }

    #[test]
    fn balanced_chunks_need_one_plan() {
        // 64 at 41 a pass: two passes of 32, not 41 + 23.
        assert_eq!(balanced_chunk(64, 41), 32);
        assert_eq!(balanced_chunk(100, 41), 34);
        assert_eq!(chunks(100, 34), vec![(0, 34), (34, 34), (68, 32)]);
        assert_eq!(balanced_chunk(5, 2), 2);
        assert_eq!(balanced_chunk(16, 128), 16);
        assert_eq!(balanced_chunk(1, 1), 1);
        for batch in 1..300 {
            for chunk in 1..70 {
                let m = balanced_chunk(batch, chunk);
                assert!(m <= chunk && m >= 1);
                // As few passes as `chunk` allows, and the last one not empty.
                assert_eq!(batch.div_ceil(m), batch.div_ceil(chunk));
            }
        }
    }

    #[test]
    fn a_memory_budget_caps_the_chunk() {
        let b = bytes_224();
        let lim = |budget| ChunkLimits {
            max_binding: 4 << 30,
            max_buffer: 4 << 30,
            budget,
            cap: 128,
        };
        // A 4 GiB board: (4 GiB − 28 MiB) / 9 MB = 474 → the cap of 128.
        assert_eq!(chunk_size(b, lim(Some(4 << 30))), Ok(128));
        // 512 MiB: (512 − 28) MiB / 9 MB = 56 patches, whose buffers and the weights fit.
        let n = chunk_size(b, lim(Some(512 << 20))).unwrap();
        assert_eq!(n, ((512u64 << 20) - b.fixed) as usize / 9_000_000);
        assert!(b.fixed + n as u64 * b.total_per_patch <= 512 << 20);
        assert!(b.fixed + (n as u64 + 1) * b.total_per_patch > 512 << 20);
        // Exactly the weights and one patch: 1; a byte less: an error naming the budget.
        let one = b.fixed + b.total_per_patch;
        assert_eq!(chunk_size(b, lim(Some(one))), Ok(1));
        let e = chunk_size(b, lim(Some(one - 1))).unwrap_err();
        assert_eq!(
            e,
            ChunkError::Budget {
                needed: one,
                budget: one - 1
            }
        );
        assert!(e.to_string().contains("budget"), "{e}");
    }

    #[test]
    fn the_default_budget_follows_the_adapter_and_the_environment() {
        use wgpu::DeviceType::*;
        let avail = Some(8u64 << 30);
        assert_eq!(
            default_budget(IntegratedGpu, None, avail),
            Ok(Some(4 << 30))
        );
        assert_eq!(default_budget(Cpu, None, avail), Ok(Some(4 << 30)));
        assert_eq!(default_budget(DiscreteGpu, None, avail), Ok(None));
        assert_eq!(default_budget(IntegratedGpu, None, None), Ok(None));
        assert_eq!(
            default_budget(DiscreteGpu, Some("300"), avail),
            Ok(Some(300 << 20))
        );
        assert!(default_budget(DiscreteGpu, Some("0"), avail).is_err());
        let e = default_budget(DiscreteGpu, Some("lots"), avail).unwrap_err();
        assert!(e.contains("RSNET_GPU_MEMORY_MB"), "{e}");
    }

    #[test]
    fn padding_rounds_up() {
        assert_eq!(round_up(1550, N_ALIGN), 1664);
        assert_eq!(round_up(196, TK), 208);
        assert_eq!(round_up(128, N_ALIGN), 128);
    }
}
