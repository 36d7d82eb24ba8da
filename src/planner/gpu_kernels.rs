//! The planner's WGSL kernels ([`super::gpu`]): rollouts, weights and the update, declared
//! for the GPU runtime beside the planner's host code, with why each may compile without
//! runtime checks.

use crate::gpu::kernel::{substitute, KernelDef, KernelKey, WG_DECL};

/// The planner's uniform and stats blocks, prepended to each MPPI kernel.
pub const MPPI_COMMON_WGSL: &str = include_str!("../../shaders/mppi_common.wgsl");
/// MPPI rollouts (one invocation per sample) with the named cost terms.
pub const MPPI_ROLLOUT_WGSL: &str = include_str!("../../shaders/mppi_rollout.wgsl");
/// MPPI weights: min cost, best sample, softmax.
pub const MPPI_WEIGHTS_WGSL: &str = include_str!("../../shaders/mppi_weights.wgsl");
/// MPPI weighted update and warm-start shift.
pub const MPPI_UPDATE_WGSL: &str = include_str!("../../shaders/mppi_update.wgsl");

/// `mppi_rollout`. Trusted: no workgroup memory; k < K, t < T over buffers sized 2·T·K and
/// 2·T; map reads only inside map_w × map_h (the packed map holds every cell); cell ≤ 255
/// into the 512-entry table; path-field reads 4·idx + j < 4·w·h for in-map cells only (the
/// buffer holds 16 bytes per packed cell). No integer division.
pub static MPPI_ROLLOUT: KernelDef = KernelDef {
    entry: "mppi_rollout",
    source: |_, _| format!("{MPPI_COMMON_WGSL}\n{MPPI_ROLLOUT_WGSL}"),
    trusted: true,
};

/// `mppi_weights`: one workgroup of the device's WG threads, whatever WG is. Trusted:
/// s_min / s_idx / s_sum are written by all WG invocations before each reduction's first
/// barrier; k < K; the best index is clamped below K. Loops step by WG up to K ≤ 2^24 (no
/// wrap).
pub static MPPI_WEIGHTS: KernelDef = KernelDef {
    entry: "mppi_weights",
    source: |_, tiles| {
        substitute(
            &format!("{MPPI_COMMON_WGSL}\n{MPPI_WEIGHTS_WGSL}"),
            WG_DECL,
            tiles.invocations(),
        )
    },
    trusted: true,
};

/// `mppi_update`: one workgroup of the device's WG threads per action row. Trusted: s_acc
/// is written by all invocations before the barrier; the dispatch is exactly 2·T workgroups
/// (row < 2T); best < K; T ≥ 1 (validated).
pub static MPPI_UPDATE: KernelDef = KernelDef {
    entry: "mppi_update",
    source: |_, tiles| {
        substitute(
            &format!("{MPPI_COMMON_WGSL}\n{MPPI_UPDATE_WGSL}"),
            WG_DECL,
            tiles.invocations(),
        )
    },
    trusted: true,
};

/// The planner's pipelines, built for the device's tile set.
pub const MPPI: [KernelKey; 3] = [
    KernelKey::of(&MPPI_ROLLOUT),
    KernelKey::of(&MPPI_WEIGHTS),
    KernelKey::of(&MPPI_UPDATE),
];

/// The shader files this module owns.
pub const FILES: [&str; 4] = [
    "mppi_common.wgsl",
    "mppi_rollout.wgsl",
    "mppi_weights.wgsl",
    "mppi_update.wgsl",
];

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::kernel::testing::{validate, validate_all, workgroup_shape};
    use crate::gpu::tiling::TileSet;

    #[test]
    fn every_shader_file_and_pipeline_validates() {
        validate("mppi_common.wgsl", MPPI_COMMON_WGSL);
        validate_all(&MPPI);
    }

    #[test]
    fn the_reductions_take_the_device_s_workgroup_size() {
        // On a small-tile device: 128 threads, arrays to match; on the standard set, the
        // files as written.
        for (key, bytes) in [(MPPI[1], 3 * 4 * 128), (MPPI[2], 4 * 128)] {
            assert_eq!(
                workgroup_shape(key, TileSet::Small),
                (bytes, 128),
                "{key:?}"
            );
            assert_eq!(workgroup_shape(key, TileSet::Standard), (2 * bytes, 256));
        }
        assert_eq!(
            MPPI[1].source(),
            format!("{MPPI_COMMON_WGSL}\n{MPPI_WEIGHTS_WGSL}"),
            "the standard set is the file as written"
        );
        // the rollout's workgroup is its own
        assert_eq!(
            workgroup_shape(MPPI[0], TileSet::Small).1,
            super::super::gpu::ROLLOUT_WG
        );
    }
}
