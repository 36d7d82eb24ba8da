// One workgroup: min cost (and its sample, lowest index on ties; a u32), then the weights
// w_k = exp(-(c_k - min)/λ) / Σ. Tree reductions in workgroup memory; every barrier is in
// uniform control flow (loop bounds depend only on the uniform block and constants), and no
// subgroup size is assumed.

@group(0) @binding(1) var<storage, read> costs: array<f32>;
@group(0) @binding(2) var<storage, read_write> weights: array<f32>;
@group(0) @binding(3) var<storage, read_write> stats: Stats;

// 256, or 128 on an adapter with the small-board tiles (substituted by the host).
const WG: u32 = 256u;
var<workgroup> s_min: array<f32, WG>;
var<workgroup> s_idx: array<u32, WG>;
var<workgroup> s_sum: array<f32, WG>;

// Whether c is a number below +max: decided on its bits, because a compiler in fast-math
// mode (Metal's default) may assume no NaN and fold `c < m` for a NaN c either way.
fn below_max(c: f32) -> bool {
    return (bitcast<u32>(c) & 0x7fffffffu) < 0x7f7fffffu;
}

@compute @workgroup_size(WG)
fn mppi_weights(@builtin(local_invocation_index) li: u32) {
    var m = 3.4028235e38;
    var mi = 0xffffffffu;
    for (var k = li; k < P.samples; k = k + WG) {
        let c = costs[k];
        if (below_max(c) && c < m) {
            m = c;
            mi = k;
        }
    }
    s_min[li] = m;
    s_idx[li] = mi;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s >> 1u) {
        if (li < s) {
            let o = s_min[li + s];
            let oi = s_idx[li + s];
            if (o < s_min[li] || (o == s_min[li] && oi < s_idx[li])) {
                s_min[li] = o;
                s_idx[li] = oi;
            }
        }
        workgroupBarrier();
    }
    let cmin = s_min[0];
    var acc = 0.0;
    for (var k = li; k < P.samples; k = k + WG) {
        let w = exp(-(costs[k] - cmin) * P.inv_lambda);
        weights[k] = w;
        acc = acc + w;
    }
    s_sum[li] = acc;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s >> 1u) {
        if (li < s) {
            s_sum[li] = s_sum[li] + s_sum[li + s];
        }
        workgroupBarrier();
    }
    let total = s_sum[0];
    let inv = 1.0 / total;
    // Each invocation rescales only the entries it wrote, so no barrier is needed.
    for (var k = li; k < P.samples; k = k + WG) {
        weights[k] = weights[k] * inv;
    }
    if (li == 0u) {
        stats.min_cost = cmin;
        // No sample compares below +max (all NaN or all infinite): sample 0, as on the CPU,
        // never an index past the end.
        stats.best = select(s_idx[0], 0u, s_idx[0] >= P.samples);
        stats.weight_sum = total;
        stats._pad = 0u;
    }
}
