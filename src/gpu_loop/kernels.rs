//! Host side of the robot loop's kernels (`shaders/ood_score.wgsl`, `segment_fuse.wgsl`,
//! `segment_cost.wgsl`, `paint_grid.wgsl`): their parameter blocks, the packed OOD
//! statistics, and each kernel's dispatch maths as a pure function (pipeline, parameters,
//! bytes touched per binding, workgroups) that [`OpMath::bind`] turns into an op.

use crate::gpu::kernel::{KernelDef, KernelKey};
use crate::gpu::kernels::OpMath;
use crate::gpu::net::OutputLayout;
use crate::model::config::{BANDS, XF_STATS};
use crate::ood::OodStats;
use bytemuck::{Pod, Zeroable};

/// The robot loop's OOD score per crop (relative Mahalanobis of the x_f statistics).
pub const OOD_SCORE_WGSL: &str = include_str!("../../shaders/ood_score.wgsl");
/// The robot loop's fusion of crop outputs per segment.
pub const SEGMENT_FUSE_WGSL: &str = include_str!("../../shaders/segment_fuse.wgsl");
/// The robot loop's traversal cost per segment.
pub const SEGMENT_COST_WGSL: &str = include_str!("../../shaders/segment_cost.wgsl");
/// The robot loop's painting of the planner's packed cost grid.
pub const PAINT_GRID_WGSL: &str = include_str!("../../shaders/paint_grid.wgsl");

// The loop's kernels run once per frame over a few hundred crops, segments or grid words:
// they keep wgpu's runtime checks, which cost nothing measurable at that size, rather than
// carry a proof that every table index (segment ids, lookup pixels) is in bounds.

/// `ood_score`.
pub static OOD_SCORE: KernelDef = KernelDef {
    entry: "ood_score",
    source: |_, _| OOD_SCORE_WGSL.to_string(),
    trusted: false,
};
/// `segment_fuse`.
pub static SEGMENT_FUSE: KernelDef = KernelDef {
    entry: "segment_fuse",
    source: |_, _| SEGMENT_FUSE_WGSL.to_string(),
    trusted: false,
};
/// `segment_cost`.
pub static SEGMENT_COST: KernelDef = KernelDef {
    entry: "segment_cost",
    source: |_, _| SEGMENT_COST_WGSL.to_string(),
    trusted: false,
};
/// `paint_grid`.
pub static PAINT_GRID: KernelDef = KernelDef {
    entry: "paint_grid",
    source: |_, _| PAINT_GRID_WGSL.to_string(),
    trusted: false,
};

/// The robot loop's pipelines (frame outputs → the planner's grid).
pub const ROBOT_LOOP: [KernelKey; 4] = [
    KernelKey::of(&OOD_SCORE),
    KernelKey::of(&SEGMENT_FUSE),
    KernelKey::of(&SEGMENT_COST),
    KernelKey::of(&PAINT_GRID),
];

/// The shader files this module owns.
pub const FILES: [&str; 4] = [
    "ood_score.wgsl",
    "segment_fuse.wgsl",
    "segment_cost.wgsl",
    "paint_grid.wgsl",
];

/// Invocations per workgroup of every loop kernel (`@workgroup_size(64)`).
const WG: usize = 64;
/// Words per fused segment record beyond the class probabilities: μ, OOD score, label,
/// crops (`segment_fuse.wgsl`).
pub const FUSED_EXTRA: usize = 4;
/// `segment_cost.wgsl`'s `OUTLIER_AS_CLASS`: outliers take their class's cost.
pub const OUTLIER_AS_CLASS: u32 = 256;

/// `OodParams` in `ood_score.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct OodParams {
    phase: u32,
    crops: u32,
    k: u32,
    classes: u32,
    xf: u32,
    stats_base: u32,
    scale_off: u32,
    comp_off: u32,
    cmean_off: u32,
    cinv_off: u32,
    bmean_off: u32,
    binv_off: u32,
}

/// `FuseParams` in `segment_fuse.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct FuseParams {
    segments: u32,
    classes: u32,
    has_friction: u32,
    has_ood: u32,
    bands: u32,
    spectrum_ld: u32,
    terrain_base: u32,
    friction_base: u32,
    stats_base: u32,
    xf: u32,
    stride: u32,
    _pad: u32,
}

/// `CostParams` in `segment_cost.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct CostParams {
    segments: u32,
    stride: u32,
    classes: u32,
    unclassified: u32,
    outlier_cost: u32,
    has_ood: u32,
    ood_above: f32,
    _pad: u32,
}

/// `PaintParams` in `paint_grid.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct PaintParams {
    words: u32,
    cells: u32,
    unclassified: u32,
    _pad: u32,
}

fn u(x: usize) -> u32 {
    u32::try_from(x).expect("sizes fit u32 (buffers are within binding limits)")
}

fn groups(n: usize) -> [u32; 3] {
    [u(n.div_ceil(WG).max(1)), 1, 1]
}

/// The OOD statistics packed for `ood_score.wgsl` (f32), and where each part starts.
#[derive(Clone, Debug, PartialEq)]
pub struct PackedOod {
    /// mean, scale, components, class means, cov_inv, background mean, background cov_inv.
    pub data: Vec<f32>,
    /// Projection dimension.
    pub k: usize,
    /// Classes with a mean.
    pub classes: usize,
    offsets: [usize; 6],
}

impl PackedOod {
    /// Packs `st`.
    pub fn new(st: &OodStats) -> PackedOod {
        let k = st.k;
        let f = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
        let mut data = f(&st.mean);
        let mut offsets = [0usize; 6];
        let mut mark = |data: &mut Vec<f32>, i: usize, part: Vec<f32>| {
            offsets[i] = data.len();
            data.extend(part);
        };
        mark(&mut data, 0, f(&st.scale));
        mark(
            &mut data,
            1,
            st.components.iter().flat_map(|r| f(r)).collect(),
        );
        mark(
            &mut data,
            2,
            st.class_means.iter().flat_map(|r| f(r)).collect(),
        );
        mark(&mut data, 3, st.cov_inv.iter().flat_map(|r| f(r)).collect());
        mark(&mut data, 4, f(&st.background_mean));
        mark(
            &mut data,
            5,
            st.background_cov_inv.iter().flat_map(|r| f(r)).collect(),
        );
        PackedOod {
            data,
            k,
            classes: st.class_means.len(),
            offsets,
        }
    }
}

/// The f32 `t` such that, for every f32 score `x`, `x > t` exactly when `f64(x) > p99`:
/// the largest f32 not above `p99` (what the host's outlier test compares against).
pub fn ood_above(p99: f64) -> f32 {
    let t = p99 as f32;
    if f64::from(t) > p99 {
        t.next_down()
    } else {
        t
    }
}

/// `ood_score`'s three dispatches (projection, quadratic forms, score) over `crops` crops
/// of a pass laid out as `at`, with the statistics `ood`: bindings network outputs, model,
/// scores, projections (`crops × k` floats of scratch), forms (`crops × (C + 1)`).
pub(crate) fn ood_math(at: OutputLayout, crops: usize, ood: &PackedOod) -> [OpMath; 3] {
    assert!(crops <= at.n && ood.k >= 1 && ood.classes >= 1);
    let o = ood.offsets;
    let per = ood.classes + 1;
    let extents = vec![
        4 * at.total() as u64,
        4 * ood.data.len() as u64,
        4 * crops as u64,
        4 * (crops * ood.k) as u64,
        4 * (crops * per) as u64,
    ];
    [crops * ood.k, crops * per, crops]
        .into_iter()
        .enumerate()
        .map(|(phase, items)| {
            let p = OodParams {
                phase: phase as u32,
                crops: u(crops),
                k: u(ood.k),
                classes: u(ood.classes),
                xf: u(XF_STATS),
                stats_base: u(at.stats()),
                scale_off: u(o[0]),
                comp_off: u(o[1]),
                cmean_off: u(o[2]),
                cinv_off: u(o[3]),
                bmean_off: u(o[4]),
                binv_off: u(o[5]),
            };
            OpMath {
                key: KernelKey::of(&OOD_SCORE),
                params: bytemuck::bytes_of(&p).to_vec(),
                extents: extents.clone(),
                groups: groups(items),
            }
        })
        .collect::<Vec<_>>()
        .try_into()
        .expect("three phases")
}

/// Words of one fused segment record with `classes` terrain classes.
pub fn fused_stride(classes: usize) -> usize {
    classes + FUSED_EXTRA
}

/// `segment_fuse` over `segments` segments whose crops (`crops` in all) ran in a pass laid
/// out as `at`: bindings network outputs, crop table, OOD scores, fused records, status.
pub(crate) fn fuse_math(
    at: OutputLayout,
    segments: usize,
    crops: usize,
    has_friction: bool,
    has_ood: bool,
) -> OpMath {
    assert!(crops <= at.n);
    let stride = fused_stride(at.k_terrain);
    let p = FuseParams {
        segments: u(segments),
        classes: u(at.k_terrain),
        has_friction: has_friction as u32,
        has_ood: has_ood as u32,
        bands: u(BANDS),
        spectrum_ld: u(crate::gpu::net::BANDS_LD),
        terrain_base: u(at.terrain()),
        friction_base: u(at.friction()),
        stats_base: u(at.stats()),
        xf: u(XF_STATS),
        stride: u(stride),
        _pad: 0,
    };
    OpMath {
        key: KernelKey::of(&SEGMENT_FUSE),
        params: bytemuck::bytes_of(&p).to_vec(),
        extents: vec![
            4 * at.total() as u64,
            8 * segments as u64,
            if has_ood { 4 * crops as u64 } else { 0 },
            4 * (segments * stride) as u64,
            4,
        ],
        groups: groups(segments),
    }
}

/// What a segment costs besides its class (the [`crate::perception::CostRules`] the kernel
/// applies, in the kernel's terms).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostTerms {
    /// Cost of unclassified segments and of pixels in none.
    pub unclassified: u8,
    /// Cost of OOD outliers; `None`: their class's cost.
    pub outlier: Option<u8>,
    /// The outlier threshold ([`ood_above`]), when the weights carry OOD statistics.
    pub ood_above: Option<f32>,
}

/// `segment_cost` over `segments` fused records of `classes` classes: bindings fused
/// records, class costs, segment costs.
pub fn cost_math(segments: usize, classes: usize, t: CostTerms) -> OpMath {
    let stride = fused_stride(classes);
    let p = CostParams {
        segments: u(segments),
        stride: u(stride),
        classes: u(classes),
        unclassified: t.unclassified as u32,
        outlier_cost: t.outlier.map_or(OUTLIER_AS_CLASS, u32::from),
        has_ood: t.ood_above.is_some() as u32,
        ood_above: t.ood_above.unwrap_or(0.0),
        _pad: 0,
    };
    OpMath {
        key: KernelKey::of(&SEGMENT_COST),
        params: bytemuck::bytes_of(&p).to_vec(),
        extents: vec![
            4 * (segments * stride) as u64,
            4 * classes as u64,
            4 * segments as u64,
        ],
        groups: groups(segments),
    }
}

/// `paint_grid` over a grid of `cells` cells seen through a lookup into a `pixels`-pixel
/// image of `segments` segments: bindings lookup, segment ids, segment costs, grid words.
pub fn paint_math(cells: usize, pixels: usize, segments: usize, unclassified: u8) -> OpMath {
    let words = cells.div_ceil(4);
    let p = PaintParams {
        words: u(words),
        cells: u(cells),
        unclassified: unclassified as u32,
        _pad: 0,
    };
    OpMath {
        key: KernelKey::of(&PAINT_GRID),
        params: bytemuck::bytes_of(&p).to_vec(),
        extents: vec![
            4 * cells as u64,
            4 * pixels as u64,
            4 * segments as u64,
            4 * words as u64,
        ],
        groups: groups(words),
    }
}

/// The loop's blocks the shaders mirror (for the layout test).
#[cfg(test)]
pub(crate) fn host_layouts() -> Vec<(&'static str, Vec<(&'static str, usize, usize)>, usize)> {
    use crate::gpu::host_layout;
    vec![
        host_layout!(
            "OodParams",
            OodParams {
                phase,
                crops,
                k,
                classes,
                xf,
                stats_base,
                scale_off,
                comp_off,
                cmean_off,
                cinv_off,
                bmean_off,
                binv_off
            }
        ),
        host_layout!(
            "FuseParams",
            FuseParams {
                segments,
                classes,
                has_friction,
                has_ood,
                bands,
                spectrum_ld,
                terrain_base,
                friction_base,
                stats_base,
                xf,
                stride,
                _pad
            }
        ),
        host_layout!(
            "CostParams",
            CostParams {
                segments,
                stride,
                classes,
                unclassified,
                outlier_cost,
                has_ood,
                ood_above,
                _pad
            }
        ),
        host_layout!(
            "PaintParams",
            PaintParams {
                words,
                cells,
                unclassified,
                _pad
            }
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shader_file_and_pipeline_validates() {
        crate::gpu::kernel::testing::validate_all(&ROBOT_LOOP);
    }

    #[test]
    fn the_outlier_threshold_in_f32_decides_as_the_f64_test() {
        for p99 in [20.916853101751187, 1.0, -3.25, 0.1, 1e-30, 123456.789] {
            let t = ood_above(p99);
            for x in [t.next_down(), t, t.next_up(), t.next_up().next_up()] {
                assert_eq!(x > t, f64::from(x) > p99, "p99 {p99} x {x}");
            }
        }
    }

    #[test]
    fn dispatch_maths_cover_every_item_once() {
        let at = OutputLayout {
            n: 10,
            k_terrain: 6,
        };
        let f = fuse_math(at, 130, 10, true, false);
        assert_eq!(f.groups, [3, 1, 1]);
        assert_eq!(f.extents[3], 4 * 130 * 10);
        assert_eq!(f.extents[2], 0, "no OOD: the scores are not read");
        // 1001 cells: 251 words, the last holding one cell.
        let p = paint_math(1001, 320 * 192, 40, 255);
        assert_eq!(p.extents[3], 4 * 251);
        assert_eq!(p.groups, [4, 1, 1]);
        let c = cost_math(
            40,
            6,
            CostTerms {
                unclassified: 255,
                outlier: None,
                ood_above: None,
            },
        );
        let cp: CostParams = bytemuck::pod_read_unaligned(&c.params);
        assert_eq!((cp.outlier_cost, cp.has_ood), (OUTLIER_AS_CLASS, 0));
    }
}
