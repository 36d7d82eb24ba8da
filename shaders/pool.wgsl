// Max pool 3x3, stride 2, pad 1 (the stem's pool0), channels-last, vec4 over channels.
// Writes into a channel slice of a wider buffer (the dense block-1 buffer), so block 1
// starts without a copy. The inputs are post-ReLU and every window holds a real pixel, so
// skipping padded taps equals padding with -inf.
//
// The 2x2 average pool of transition 1 is not here: it is folded into the transition
// conv's load (conv.wgsl, MODE_POOL2), since a 2x2 average and a 1x1 conv commute.

struct PoolParams {
    total: u32,   // batch * ho * wo * c4
    hi: u32,
    wi: u32,
    ho: u32,
    wo: u32,
    c4: u32,      // channels / 4
    ldi4: u32,    // input pixel stride / 4
    ldo4: u32,    // output pixel stride / 4
    co4: u32,     // output channel offset / 4
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Invocations per workgroup: 256, or 128 for the small-board tiles (substituted by the host).
const WG: u32 = 256u;

@group(0) @binding(0) var<uniform> p: PoolParams;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> y: array<vec4<f32>>;

@compute @workgroup_size(WG)
fn max_pool_3x3_s2(@builtin(global_invocation_id) gid: vec3<u32>,
                   @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * WG;
    if (i >= p.total) {
        return;
    }
    let c = i % p.c4;
    let pix = i / p.c4;
    let ox = pix % p.wo;
    let t = pix / p.wo;
    let oy = t % p.ho;
    let n = t / p.ho;
    var m = vec4<f32>(-3.4e38);
    let y0 = max(i32(2u * oy) - 1, 0);
    let y1 = min(i32(2u * oy) + 2, i32(p.hi));
    let x0 = max(i32(2u * ox) - 1, 0);
    let x1 = min(i32(2u * ox) + 2, i32(p.wi));
    for (var iy = y0; iy < y1; iy++) {
        for (var ix = x0; ix < x1; ix++) {
            let src = ((n * p.hi + u32(iy)) * p.wi + u32(ix)) * p.ldi4 + c;
            m = max(m, x[src]);
        }
    }
    y[pix * p.ldo4 + p.co4 + c] = m;
}
