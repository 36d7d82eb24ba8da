// Fusion of each segment's crop outputs (src/perception/crops.rs, fuse): the mean class
// probabilities and their most probable class, the mean μ and the mean OOD score, straight
// from the network's output buffer. One invocation per segment; its crops are contiguous
// (`table`: first crop, count). The host sums in f64; here a compensated f32 sum and a
// corrected division give the f32 nearest the exact mean, so labels come out the same.
// A segment with a non-finite spectrum (or non-finite x_f statistics when they are scored)
// is counted in `status`, which the host turns into the error the CPU path gives.

const NONE: u32 = 0xffffffffu;

struct FuseParams {
    segments: u32,
    classes: u32,        // terrain classes (0: no terrain head)
    has_friction: u32,
    has_ood: u32,
    bands: u32,          // spectrum values per crop
    spectrum_ld: u32,    // their row stride
    terrain_base: u32,   // where the regions start in the output buffer (floats)
    friction_base: u32,
    stats_base: u32,
    xf: u32,             // x_f statistics per crop
    stride: u32,         // words per fused record: classes + 4
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: FuseParams;
@group(0) @binding(1) var<storage, read> net: array<f32>;             // network outputs
@group(0) @binding(2) var<storage, read> table: array<u32>;           // [2s] first, [2s+1] count
@group(0) @binding(3) var<storage, read> scores: array<f32>;          // OOD score per crop
// Per segment: mean probabilities (classes), μ, OOD score, label (NONE: none), crops; the
// floats as their bits, so no value is touched on the way.
@group(0) @binding(4) var<storage, read_write> fused: array<u32>;
@group(0) @binding(5) var<storage, read_write> status: array<atomic<u32>>;

fn finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}

// Σ v / n for the n values net[base + j·step] (or scores[base + j] when `of_scores`).
fn mean_of(base: u32, step: u32, n: u32, of_scores: bool) -> f32 {
    var hi = 0.0;
    var lo = 0.0;
    for (var j = 0u; j < n; j++) {
        var v: f32;
        if (of_scores) {
            v = scores[base + j];
        } else {
            v = net[base + j * step];
        }
        // TwoSum: hi + lo stays the exact running sum (to f32 precision of lo).
        let s = hi + v;
        let bb = s - hi;
        lo += (hi - (s - bb)) + (v - bb);
        hi = s;
    }
    let nf = f32(n);
    let q = hi / nf;
    return q + (fma(-q, nf, hi) + lo) / nf;
}

@compute @workgroup_size(64)
fn segment_fuse(@builtin(global_invocation_id) gid: vec3<u32>) {
    let s = gid.x;
    // No barriers in this kernel, so the early return is safe.
    if (s >= p.segments) {
        return;
    }
    let first = table[2u * s];
    let n = table[2u * s + 1u];
    let o = s * p.stride;
    let k = p.classes;
    fused[o + k + 3u] = n;
    if (n == 0u) {
        fused[o + k + 2u] = NONE;
        return;
    }
    var bad = false;
    for (var c = first; c < first + n; c++) {
        for (var b = 0u; b < p.bands; b++) {
            bad = bad || !finite(net[c * p.spectrum_ld + b]);
        }
        if (p.has_ood != 0u) {
            for (var j = 0u; j < p.xf; j++) {
                bad = bad || !finite(net[p.stats_base + c * p.xf + j]);
            }
        }
    }
    if (bad) {
        atomicAdd(&status[0], 1u);
    }
    var label = NONE;
    var best = 0.0;
    for (var j = 0u; j < k; j++) {
        let m = mean_of(p.terrain_base + first * k + j, k, n, false);
        fused[o + j] = bitcast<u32>(m);
        // The first of equal maxima wins, as crops::argmax.
        if (j == 0u || m > best) {
            best = m;
            label = j;
        }
    }
    var mu = 0.0;
    if (p.has_friction != 0u) {
        mu = mean_of(p.friction_base + first, 1u, n, false);
    }
    var ood = 0.0;
    if (p.has_ood != 0u) {
        ood = mean_of(first, 1u, n, true);
    }
    fused[o + k] = bitcast<u32>(mu);
    fused[o + k + 1u] = bitcast<u32>(ood);
    fused[o + k + 2u] = label;
}
