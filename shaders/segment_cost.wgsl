// Each segment's traversal cost from its fused record (src/perception/mod.rs,
// CostRules::cost): unclassified segments (and segments with no class) cost `unclassified`;
// OOD outliers (fused score above the training p99) cost `outlier_cost` unless it is
// OUTLIER_AS_CLASS; the rest their class's cost. One invocation per segment.

const NONE: u32 = 0xffffffffu;
const OUTLIER_AS_CLASS: u32 = 256u;

struct CostParams {
    segments: u32,
    stride: u32,         // words per fused record (classes + 4)
    classes: u32,
    unclassified: u32,
    outlier_cost: u32,   // OUTLIER_AS_CLASS: outliers take their class's cost
    has_ood: u32,
    ood_above: f32,      // a fused score > this is an outlier (the f32 form of score > p99)
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: CostParams;
@group(0) @binding(1) var<storage, read> fused: array<u32>;
@group(0) @binding(2) var<storage, read> class_costs: array<u32>;
@group(0) @binding(3) var<storage, read_write> seg_cost: array<u32>;

@compute @workgroup_size(64)
fn segment_cost(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = gid.x;
    if (s >= p.segments) {
        return;
    }
    let o = s * p.stride;
    let k = p.classes;
    var cost = p.unclassified;
    if (fused[o + k + 3u] != 0u) {
        let outlier = p.has_ood != 0u && bitcast<f32>(fused[o + k + 1u]) > p.ood_above;
        let label = fused[o + k + 2u];
        if (outlier && p.outlier_cost != OUTLIER_AS_CLASS) {
            cost = p.outlier_cost;
        } else if (label != NONE && label < k) {
            cost = class_costs[label];
        }
    }
    seg_cost[s] = cost;
}
