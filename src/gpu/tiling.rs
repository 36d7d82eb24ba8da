//! Tile and chunk choices, as plain functions on plain numbers (unit-tested without a device):
//! the kernels' tile shapes, and how many patches one pass holds within the adapter's
//! binding limits and the memory budget ([`chunk_size`], [`default_budget`]).
//!
//! The kernels' fixed shapes: the implicit-GEMM conv (`shaders/conv.wgsl`) runs 256
//! invocations, each accumulating 4 × 4 outputs, so a tile of `TN` output channels holds
//! `TM = 4 · 256 / (TN / 4)` pixels; it steps through k by [`TK`]. The GEMV
//! (`shaders/fc.wgsl`) gives each workgroup `4 · CT` output columns and splits k over
//! `256 / CT` slices.

/// Invocations per workgroup of the conv and GEMV kernels.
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

/// Pixels per conv tile for tile width `tn`.
pub const fn conv_tm(tn: u32) -> u32 {
    4 * (WG / (tn / 4))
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
