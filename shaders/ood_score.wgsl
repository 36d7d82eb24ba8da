// The OOD score of each crop from its x_f texture statistics (src/ood.rs, OodStats::score),
// in f32 where the host computes in f64: standardise, project onto the k principal
// components, then the nearest class's squared Mahalanobis distance (pooled covariance)
// minus the distance to the training split as one class — the same order of summation as
// the host. Three dispatches of this kernel, `phase` telling them apart:
//   0: one invocation per (crop, component): the projection z;
//   1: one invocation per (crop, class or background): one quadratic form;
//   2: one invocation per crop: the nearest class's form minus the background's.
// One quadratic form per invocation also sidesteps llvmpipe (Mesa 22.3), which summed wrong
// when one invocation looped over several forms (the test with the bundled weights'
// statistics, k = 86, guards it).

struct OodParams {
    phase: u32,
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
}

@group(0) @binding(0) var<uniform> p: OodParams;
@group(0) @binding(1) var<storage, read> net: array<f32>;            // network outputs
@group(0) @binding(2) var<storage, read> model: array<f32>;          // the statistics, packed
@group(0) @binding(3) var<storage, read_write> score: array<f32>;    // [crop]
@group(0) @binding(4) var<storage, read_write> proj: array<f32>;     // [crop · k + r]
@group(0) @binding(5) var<storage, read_write> forms: array<f32>;    // [crop · (C + 1) + c]

@compute @workgroup_size(64)
fn ood_score(@builtin(global_invocation_id) gid: vec3<u32>) {
    let g = gid.x;
    // No barriers in this kernel, so the early returns are safe.
    if (p.phase == 0u) {
        if (g >= p.crops * p.k) {
            return;
        }
        let i = g / p.k;
        let r = g % p.k;
        let v = p.stats_base + i * p.xf;
        var s = 0.0;
        for (var j = 0u; j < p.xf; j++) {
            // The standardised statistic (v − mean) / scale, formed where it is used.
            s += model[p.comp_off + r * p.xf + j] * ((net[v + j] - model[j]) / model[p.scale_off + j]);
        }
        proj[g] = s;
    } else if (p.phase == 1u) {
        let per = p.classes + 1u;
        if (g >= p.crops * per) {
            return;
        }
        let i = g / per;
        let c = g % per;
        var m = p.binv_off;
        var mu = p.bmean_off;
        if (c < p.classes) {
            m = p.cinv_off;
            mu = p.cmean_off + c * p.k;
        }
        // dᵀ M d with d = z − μ: Σ_a d_a (Σ_b M_ab d_b), as ood.rs's quad.
        let z = i * p.k;
        var s = 0.0;
        for (var a = 0u; a < p.k; a++) {
            var row = 0.0;
            for (var b = 0u; b < p.k; b++) {
                row += model[m + a * p.k + b] * (proj[z + b] - model[mu + b]);
            }
            s += (proj[z + a] - model[mu + a]) * row;
        }
        forms[g] = s;
    } else {
        if (g >= p.crops) {
            return;
        }
        let per = p.classes + 1u;
        var near = forms[g * per];
        for (var c = 1u; c < p.classes; c++) {
            near = min(near, forms[g * per + c]);
        }
        score[g] = near - forms[g * per + p.classes];
    }
}
