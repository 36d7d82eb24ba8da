//! The network backend's kernels ([`super::net`]): its WGSL sources, their variants (conv
//! tile width, GEMV column groups, the tile set) and why each may compile without runtime
//! checks. The runtime ([`super::pipelines`]) compiles them as it compiles any consumer's.

use super::kernel::{substitute, KernelDef, KernelKey, Variant, WG_DECL};
use super::tiling::TileSet;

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

fn conv_source(v: Variant, tiles: TileSet) -> String {
    format!(
        "{ACTIVATION_WGSL}\n{}",
        substitute(
            &substitute(CONV_WGSL, "const TN: u32 = ", v[0]),
            WG_DECL,
            tiles.invocations()
        )
    )
}

fn gemv_source(v: Variant, tiles: TileSet) -> String {
    format!(
        "{ACTIVATION_WGSL}\n{}",
        substitute(
            &substitute(FC_WGSL, "const CT: u32 = ", v[0]),
            WG_DECL,
            tiles.invocations()
        )
    )
}

/// `conv_gemm`. Trusted: workgroup memory — the A loop stores all TK·TM floats of As
/// (s < 4·TM, four k each) and the B loop all TK·NT vec4s of Bs before the first barrier of
/// every k step; reads (kk·TM + ty + i·MT < TK·TM, kk·NT + tx < TK·NT) stay inside what was
/// written, and the arrays are declared TK·TM and TK·NT long. The accumulators are named
/// vectors, not an array. Global: A loads return 0 unless m < m_total and k < k_total, and
/// (without the pool) only read pixels with 0 ≤ iy < hi, 0 ≤ ix < wi; channel segments lie
/// inside the pixel stride and the pool reads 2·ho ≤ hi rows (asserted by `conv_math`); B
/// reads rows < k_pad and column tiles < n_pad (n_pad is a multiple of every TN); the
/// epilogue writes only m < m_total, n < n_out (split: into slice split < splits of the
/// scratch, whose extent is splits · m_total · n_out; the dispatch has n_tiles · splits
/// columns, so split = wid.x / n_tiles < splits). Its k steps stay below k_steps (min with
/// the total). Divisors cin4, hw_out, wo, kw, n_tiles ≥ 1 (asserted).
pub static CONV: KernelDef = KernelDef {
    entry: "conv_gemm",
    source: conv_source,
    trusted: true,
};

/// `fc_gemv`. Trusted: `red` ([ROWS][WG]) is written for all ROWS·WG entries before the
/// first barrier; the tree reads lid + s·CT < WG for ks < s. Weights: rows 4·kq + 3 < 4·k4
/// ≤ k_pad, columns col4 < groups·CT ≤ n_pad/4. x: rows < p.rows ≤ 4 (asserted), kq < k4 ≤
/// ldi/4. Writes n < n_out of rows < p.rows.
pub static GEMV: KernelDef = KernelDef {
    entry: "fc_gemv",
    source: gemv_source,
    trusted: true,
};

/// `max_pool_3x3_s2`. Trusted: no workgroup memory; taps are clamped to [0, hi) × [0, wi);
/// the channel c < c4 ≤ ldi/4 and co4 + c4 ≤ ldo/4 (asserted); c4, wo, ho ≥ 1.
pub static MAX_POOL: KernelDef = KernelDef {
    entry: "max_pool_3x3_s2",
    source: |_, tiles| substitute(POOL_WGSL, WG_DECL, tiles.invocations()),
    trusted: true,
};

/// `splitk_reduce`: a split GEMM's partial sums, bias and activation. Trusted: no workgroup
/// memory; i < total = m_total·n_out before the divisions by n_out (≥ 1) and hw_out (≥ 1,
/// asserted); partial reads k·total + i < splits·total (the scratch extent); writes only the
/// real outputs (the y extent is the conv epilogue's); bias reads n < n_out.
pub static SPLITK_REDUCE: KernelDef = KernelDef {
    entry: "splitk_reduce",
    source: |_, _| format!("{ACTIVATION_WGSL}\n{SPLITK_WGSL}"),
    trusted: true,
};

/// `softmax_rows`. Trusted: one row per invocation, r < rows, j < k; the host checks the
/// buffer holds base + (rows − 1)·stride + k floats.
pub static SOFTMAX: KernelDef = KernelDef {
    entry: "softmax_rows",
    source: |_, _| SOFTMAX_WGSL.to_string(),
    trusted: true,
};

/// `channel_stats`. Trusted: i < batch·channels before the division by channels; x_f's two
/// channel segments lie inside the pixel stride (asserted); q < pixels.
pub static CHANNEL_STATS: KernelDef = KernelDef {
    entry: "channel_stats",
    source: |_, _| STATS_WGSL.to_string(),
    trusted: true,
};

/// `conv_gemm` with tile width `tn` (32, 64 or 128; 32 or 64 with the small tiles).
pub fn conv(tn: u32, tiles: TileSet) -> KernelKey {
    KernelKey::new(&CONV, [tn, 0], Some(tiles))
}

/// `fc_gemv` with `ct` column groups (4, 8 or 16).
pub fn gemv(ct: u32, tiles: TileSet) -> KernelKey {
    KernelKey::new(&GEMV, [ct, 0], Some(tiles))
}

/// `max_pool_3x3_s2` for `tiles`.
pub fn max_pool(tiles: TileSet) -> KernelKey {
    KernelKey::new(&MAX_POOL, [0, 0], Some(tiles))
}

/// Every pipeline the network backend may build with `tiles` (`split`: the split-K
/// reduction too).
pub fn network(tiles: TileSet, split: bool) -> Vec<KernelKey> {
    let mut v: Vec<KernelKey> = tiles.conv_tns().iter().map(|&tn| conv(tn, tiles)).collect();
    v.extend(super::tiling::GEMV_CTS.iter().map(|&ct| gemv(ct, tiles)));
    v.push(max_pool(tiles));
    v.push(KernelKey::of(&SOFTMAX));
    v.push(KernelKey::of(&CHANNEL_STATS));
    if split {
        v.push(KernelKey::of(&SPLITK_REDUCE));
    }
    v
}

/// Every network pipeline with either tile set: what the validation tests cover.
pub fn all() -> Vec<KernelKey> {
    let mut v = network(TileSet::Standard, true);
    v.extend(network(TileSet::Small, false));
    v
}

/// The shader files this module owns.
pub const FILES: [&str; 7] = [
    "activation.wgsl",
    "conv.wgsl",
    "fc.wgsl",
    "pool.wgsl",
    "softmax.wgsl",
    "stats.wgsl",
    "splitk.wgsl",
];

#[cfg(test)]
mod tests {
    use super::super::kernel::testing::{storage_buffers, validate, validate_all, workgroup_shape};
    use super::*;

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
    }

    #[test]
    fn every_pipeline_variant_validates() {
        validate_all(&all());
    }

    /// Workgroup memory and invocations each pipeline declares, from the module itself:
    /// within what its tile set requires of an adapter (`tiling::tile_set_for`), and the
    /// conv tiles sized to their TN.
    #[test]
    fn workgroup_memory_and_size_fit_the_tile_set() {
        for key in all() {
            let tiles = key.tiles().unwrap_or(TileSet::Standard);
            let (b, inv) = workgroup_shape(key, TileSet::Standard);
            assert!(
                b <= tiles.workgroup_bytes() && inv <= tiles.invocations(),
                "{key:?} declares {b} bytes of workgroup memory, {inv} invocations"
            );
        }
        let shape = |k| workgroup_shape(k, TileSet::Standard);
        let (std, small) = (TileSet::Standard, TileSet::Small);
        assert_eq!(shape(conv(64, std)), (8 << 10, 256));
        assert_eq!(shape(conv(32, std)), (10 << 10, 256));
        assert_eq!(shape(conv(128, std)), (10 << 10, 256));
        assert_eq!(shape(conv(64, small)), (6 << 10, 128));
        assert_eq!(shape(conv(32, small)), (6 << 10, 128));
        assert_eq!(shape(gemv(4, std)), (16 << 10, 256));
        assert_eq!(shape(gemv(16, small)), (8 << 10, 128));
        assert_eq!(shape(max_pool(std)), (0, 256));
        assert_eq!(shape(max_pool(small)), (0, 128));
        assert_eq!(shape(KernelKey::of(&SPLITK_REDUCE)), (0, 64));
    }

    #[test]
    fn storage_buffers_of_the_gemm_kernels() {
        let std = TileSet::Standard;
        assert_eq!(storage_buffers(conv(64, std)), 5);
        assert_eq!(storage_buffers(gemv(4, std)), 4);
        assert_eq!(storage_buffers(KernelKey::of(&SPLITK_REDUCE)), 3);
    }

    #[test]
    fn substitution_changes_the_tile_constant() {
        let s = conv(128, TileSet::Standard).source();
        assert!(s.contains("const TN: u32 = 128u;"));
        assert!(!s.contains("const TN: u32 = 64u;"));
        assert!(s.contains("const WG: u32 = 256u;"));
        let s = gemv(16, TileSet::Small).source();
        assert!(s.contains("const CT: u32 = 16u;"));
        assert!(s.contains("const WG: u32 = 128u;"));
        let s = max_pool(TileSet::Small).source();
        assert!(s.contains("const WG: u32 = 128u;"));
        // a key's own tile set wins over the device's
        assert_eq!(
            conv(64, TileSet::Small).source_on(TileSet::Standard),
            conv(64, TileSet::Small).source()
        );
    }
}
