// The weighted update: one workgroup per (channel, step) row i = ch*T + t sums
// w_k · a_k[t][ch] over the K samples (strided partial sums, then a tree), writes the new
// sequence and the best sample's action (index `stats.best`) to `out`, and the next cycle's nominal — shifted by
// one step with the last action repeated (warm start) unless P.shift == 0.

@group(0) @binding(1) var<storage, read> actions: array<f32>;   // [(ch*T + t)*K + k]
@group(0) @binding(2) var<storage, read> weights: array<f32>;
@group(0) @binding(3) var<storage, read> stats: Stats;
@group(0) @binding(4) var<storage, read_write> nominal: array<f32>; // [t*2 + ch]
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

// 256, or 128 on an adapter with the small-board tiles (substituted by the host).
const WG: u32 = 256u;
var<workgroup> s_acc: array<f32, WG>;

@compute @workgroup_size(WG)
fn mppi_update(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) li: u32) {
    // One workgroup per row; the dispatch is exactly 2T workgroups, so `row` is uniform.
    let T = P.horizon;
    let K = P.samples;
    let row = wid.x;
    let ch = row / T;
    let t = row - ch * T;
    let base = row * K;
    var acc = 0.0;
    for (var k = li; k < K; k = k + WG) {
        acc = acc + weights[k] * actions[base + k];
    }
    s_acc[li] = acc;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s >> 1u) {
        if (li < s) {
            s_acc[li] = s_acc[li] + s_acc[li + s];
        }
        workgroupBarrier();
    }
    if (li != 0u) {
        return;
    }
    let a = s_acc[0];
    out[t * 2u + ch] = a;
    out[2u * T + t * 2u + ch] = actions[base + stats.best];
    if (P.shift != 0u) {
        if (t > 0u) {
            nominal[(t - 1u) * 2u + ch] = a;
        }
        if (t == T - 1u) {
            nominal[t * 2u + ch] = a;
        }
    } else {
        nominal[t * 2u + ch] = a;
    }
}
