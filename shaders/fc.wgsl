// Fully connected layers for 1..4 rows (the GEMV path: batch-1 latency). Larger batches use
// the tiled GEMM in conv.wgsl (a 1x1 conv on 1x1 images).
//
// Weights are packed [k_pad][n_pad] (k-major, columns contiguous), the same packing the GEMM
// uses. A workgroup owns 4 * CT output columns; its WG invocations are CT column groups
// (one vec4 of columns each) times KS = WG / CT slices of k; the slices' partial sums are
// reduced in workgroup memory (ROWS * WG vec4s: 16 KiB at 256 threads, 8 KiB at 128). Bias
// and activation are fused into the final write.
//
// CT and WG (256, or 128 for the small-board tiles) are substituted by the host per
// pipeline; the lines below are the defaults.
const CT: u32 = 4u;
const WG: u32 = 256u;
const KS: u32 = WG / CT;
const ROWS: u32 = 4u;

struct FcParams {
    rows: u32,      // 1..=4
    k4: u32,        // ceil(k_total / 4): vec4 steps over the input row
    ldi4: u32,      // input row stride / 4
    n_out: u32,
    n_pad4: u32,    // weight row stride / 4
    ldo: u32,       // output row stride
    out_base: u32,  // output element offset
    act: u32,
}

@group(0) @binding(0) var<uniform> p: FcParams;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

var<workgroup> red: array<vec4<f32>, ROWS * WG>;   // [ROWS][WG]

// acc + xv.x * w0 + xv.y * w1 + xv.z * w2 + xv.w * w3, in that order.
fn row_fma(xv: vec4<f32>, w0: vec4<f32>, w1: vec4<f32>, w2: vec4<f32>, w3: vec4<f32>,
           acc: vec4<f32>) -> vec4<f32> {
    var a = fma(vec4<f32>(xv.x), w0, acc);
    a = fma(vec4<f32>(xv.y), w1, a);
    a = fma(vec4<f32>(xv.z), w2, a);
    return fma(vec4<f32>(xv.w), w3, a);
}

@compute @workgroup_size(WG)
fn fc_gemv(@builtin(local_invocation_index) lid: u32,
           @builtin(workgroup_id) wid: vec3<u32>) {
    let ct = lid % CT;
    let ks = lid / CT;
    let col4 = wid.x * CT + ct;
    // One accumulator per row as named vectors (not an array indexed by the runtime row
    // count: FXC miscompiles such arrays in loops with barriers, and a driver that does not
    // unroll keeps them in local memory). Rows past p.rows stay zero; the branches are
    // uniform (p is the uniform block).
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    for (var kq = ks; kq < p.k4; kq += KS) {
        let base = 4u * kq * p.n_pad4 + col4;
        let w0 = w[base];
        let w1 = w[base + p.n_pad4];
        let w2 = w[base + 2u * p.n_pad4];
        let w3 = w[base + 3u * p.n_pad4];
        acc0 = row_fma(x[kq], w0, w1, w2, w3, acc0);
        if (p.rows > 1u) {
            acc1 = row_fma(x[p.ldi4 + kq], w0, w1, w2, w3, acc1);
        }
        if (p.rows > 2u) {
            acc2 = row_fma(x[2u * p.ldi4 + kq], w0, w1, w2, w3, acc2);
        }
        if (p.rows > 3u) {
            acc3 = row_fma(x[3u * p.ldi4 + kq], w0, w1, w2, w3, acc3);
        }
    }
    red[lid] = acc0;
    red[WG + lid] = acc1;
    red[2u * WG + lid] = acc2;
    red[3u * WG + lid] = acc3;
    workgroupBarrier();
    for (var s = KS / 2u; s > 0u; s = s / 2u) {
        if (ks < s) {
            for (var r = 0u; r < ROWS; r++) {
                red[r * WG + lid] += red[r * WG + lid + s * CT];
            }
        }
        workgroupBarrier();
    }
    if (ks == 0u) {
        for (var r = 0u; r < p.rows; r++) {
            let v = red[r * WG + ct];
            for (var j = 0u; j < 4u; j++) {
                let n = col4 * 4u + j;
                if (n < p.n_out) {
                    y[p.out_base + r * p.ldo + n] = apply_act(v[j] + bias[n], p.act);
                }
            }
        }
    }
}
