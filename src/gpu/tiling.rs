//! Tile and chunk choices, as plain functions on plain numbers (unit-tested without a device).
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

/// How many patches one forward pass may hold: the largest per-patch buffer times the
/// chunk must fit both the binding limit and the buffer-size limit, and the chunk is at
/// most `cap`. An error when even one patch does not fit (the message says which limit).
pub fn max_chunk(
    per_patch_bytes: u64,
    max_binding: u64,
    max_buffer: u64,
    cap: usize,
) -> Result<usize, String> {
    let limit = max_binding.min(max_buffer);
    if per_patch_bytes > limit {
        return Err(format!(
            "one patch needs a {per_patch_bytes}-byte buffer; the adapter binds at most {limit} bytes \
             (max_storage_buffer_binding_size {max_binding}, max_buffer_size {max_buffer})"
        ));
    }
    Ok(((limit / per_patch_bytes.max(1)) as usize).clamp(1, cap.max(1)))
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
            // Workgroup memory the shader declares: As 2048 f32, Bs 512 vec4.
            assert!(TK as u32 * conv_tm(tn) <= 2048);
            assert!(TK as u32 * nt <= 512);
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

    #[test]
    fn chunks_respect_binding_limits() {
        // 224²: block 1 is 56·56·256·4 bytes a patch; lavapipe binds 128 MiB.
        let per = 56 * 56 * 256 * 4;
        assert_eq!(max_chunk(per, 128 << 20, u64::MAX, 64).unwrap(), 41);
        assert_eq!(max_chunk(per, 4 << 30, 4 << 30, 64).unwrap(), 64);
        assert_eq!(max_chunk(per, 1 << 30, 256 << 20, 1000).unwrap(), 83);
        assert!(max_chunk(per, 1 << 20, u64::MAX, 64)
            .unwrap_err()
            .contains("max_storage_buffer_binding_size"));
        assert_eq!(chunks(5, 2), vec![(0, 2), (2, 2), (4, 1)]);
        assert_eq!(chunks(3, 64), vec![(0, 3)]);
        assert_eq!(chunks(64, 41), vec![(0, 41), (41, 23)]);
    }

    #[test]
    fn padding_rounds_up() {
        assert_eq!(round_up(1550, N_ALIGN), 1664);
        assert_eq!(round_up(196, TK), 208);
        assert_eq!(round_up(128, N_ALIGN), 128);
    }
}
