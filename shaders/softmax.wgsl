// Row softmax in place (the terrain head's probabilities), one invocation per row.
// Rows are tiny (K classes), so one thread a row is enough; max-subtracted for stability.

struct SoftmaxParams {
    rows: u32,
    k: u32,
    base: u32,
    stride: u32,
}

@group(0) @binding(0) var<uniform> p: SoftmaxParams;
@group(0) @binding(1) var<storage, read_write> v: array<f32>;

@compute @workgroup_size(64)
fn softmax_rows(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if (r >= p.rows) {
        return;
    }
    let o = p.base + r * p.stride;
    var m = v[o];
    for (var j = 1u; j < p.k; j++) {
        m = max(m, v[o + j]);
    }
    var s = 0.0;
    for (var j = 0u; j < p.k; j++) {
        let e = exp(v[o + j] - m);
        v[o + j] = e;
        s += e;
    }
    let inv = 1.0 / s;
    for (var j = 0u; j < p.k; j++) {
        v[o + j] = v[o + j] * inv;
    }
}
