// The OOD score of each crop from its x_f texture statistics (src/ood.rs, OodStats::score),
// in f32 where the host computes in f64: standardise, project onto the k principal
// components, then the nearest class's squared Mahalanobis distance (pooled covariance)
// minus the distance to the training split as one class. One invocation per crop (a frame
// has at most a few hundred), the same order of summation as the host.

const MAX_XF: u32 = 320u;  // statistics per crop (XF_STATS; checked on the host)
const MAX_K: u32 = 128u;   // projection dimension (checked on the host)

struct OodParams {
    crops: u32,
    k: u32,
    classes: u32,
    xf: u32,          // statistics per crop
    stats_base: u32,  // first statistic in the network's output buffer
    scale_off: u32,   // model: mean at 0, scale, components (k × xf), class means (C × k),
    comp_off: u32,    // inverse pooled covariance (k × k), training mean (k), its inverse
    cmean_off: u32,   // covariance (k × k); each offset in floats
    cinv_off: u32,
    bmean_off: u32,
    binv_off: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: OodParams;
@group(0) @binding(1) var<storage, read> net: array<f32>;            // network outputs
@group(0) @binding(2) var<storage, read> model: array<f32>;          // the statistics, packed
@group(0) @binding(3) var<storage, read_write> score: array<f32>;    // [crop]

// dᵀ M d with M the k × k matrix at `off`: Σ_a d_a (Σ_b M_ab d_b), as ood.rs's quad.
fn quad(off: u32, d: ptr<function, array<f32, MAX_K>>) -> f32 {
    var s = 0.0;
    for (var a = 0u; a < p.k; a++) {
        var row = 0.0;
        for (var b = 0u; b < p.k; b++) {
            row += model[off + a * p.k + b] * (*d)[b];
        }
        s += (*d)[a] * row;
    }
    return s;
}

@compute @workgroup_size(64)
fn ood_score(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    // No barriers in this kernel, so the early return is safe.
    if (i >= p.crops) {
        return;
    }
    var x: array<f32, MAX_XF>;
    for (var j = 0u; j < p.xf; j++) {
        x[j] = (net[p.stats_base + i * p.xf + j] - model[j]) / model[p.scale_off + j];
    }
    var z: array<f32, MAX_K>;
    for (var r = 0u; r < p.k; r++) {
        var s = 0.0;
        for (var j = 0u; j < p.xf; j++) {
            s += model[p.comp_off + r * p.xf + j] * x[j];
        }
        z[r] = s;
    }
    var d: array<f32, MAX_K>;
    var near = 3.4028235e38;
    for (var c = 0u; c < p.classes; c++) {
        for (var a = 0u; a < p.k; a++) {
            d[a] = z[a] - model[p.cmean_off + c * p.k + a];
        }
        near = min(near, quad(p.cinv_off, &d));
    }
    for (var a = 0u; a < p.k; a++) {
        d[a] = z[a] - model[p.bmean_off + a];
    }
    score[i] = near - quad(p.binv_off, &d);
}
