// Convolution as a tiled implicit GEMM over channels-last (NHWC) activations.
//
//   C[m, n] = sum_k A[m, k] * B[k, n]
//   m: output pixel (image, oy, ox), n: output channel, k: (tap ky,kx) major, input channel minor.
//
// One kernel serves the 7x7 s2 stem, the 1x1 convs, the 3x3 convs (pad 1 and pad 0) and the
// fully connected layers at batch > 4 (a 1x1 conv on a 1x1 image: m = patch, k = feature).
// A workgroup computes a TM x TN output tile; per step of TK it stages A (gathered from the
// input: im2col never exists in memory) and B (weights, packed [k_pad][n_pad] at load) in
// workgroup memory, then each of the WG invocations accumulates a 4 x 4 register tile.
//
// Split-K: when a GEMM has too few tiles to fill the device, the host splits its k steps
// into `splits` slices of `steps_per_split`; workgroup column wid.x = tile_n + n_tiles *
// split runs one slice and (MODE_PARTIAL) stores its raw sums into slice `split` of a
// scratch buffer (split_stride floats apart); splitk.wgsl then adds the slices, the bias
// and the activation. Unsplit, split is 0 and the epilogue is fused here.
//
// Fused into the A loads (never a separate pass):
//   MODE_PRE:   per-input-channel scale/shift + ReLU (the BN before a dense layer's conv1 and
//               before the transition conv),
//   MODE_POOL2: the transition's 2x2 average pool (a 1x1 conv and the pool commute).
// Fused into the epilogue: bias and activation (ReLU/GELU); the result is written into a
// channel slice [co0, co0 + n_out) of a buffer with pixel stride ldo, which is how a dense
// layer appends its 32 channels to the block buffer without a concatenation.
//
// Loads are vec4 over input channels: the host keeps every channel count, offset and
// stride a multiple of 4 (the 3-channel input is padded to 4 at upload).
//
// TN (32, 64 or 128) and WG (256, or 128 for the small-board tiles) are substituted by the
// host per pipeline; TM follows (WG threads, 4 x 4 each). The lines below are the defaults
// used when this file is validated alone.
const TN: u32 = 64u;
const WG: u32 = 256u;
const TK: u32 = 16u;
const NT: u32 = TN / 4u;     // invocations along n (each 4 columns)
const MT: u32 = WG / NT;     // invocations along m (each 4 rows, MT apart)
const TM: u32 = MT * 4u;     // pixels per tile

const MODE_PRE: u32 = 1u;
const MODE_POOL2: u32 = 2u;
const MODE_PARTIAL: u32 = 4u;

struct ConvParams {
    m_total: u32,        // batch * ho * wo
    m_tiles: u32,        // ceil(m_total / TM)
    hw_out: u32,         // ho * wo
    wo: u32,
    hi: u32,
    wi: u32,
    cin4: u32,           // input channels / 4 (per tap)
    k_total: u32,        // kh * kw * cin
    k_steps: u32,        // k_pad / TK
    ldi4: u32,           // input pixel stride / 4
    seg0_len4: u32,      // input channels [0, seg0_len) come from seg0_off, the rest from seg1_off
    seg0_off4: u32,
    seg1_off4: u32,
    kw: u32,
    stride: u32,
    pad: u32,
    mode: u32,
    n_out: u32,
    n_pad4: u32,         // weight row stride / 4
    ldo: u32,            // output pixel stride
    co0: u32,            // output channel offset
    out_img_stride: u32, // output image stride (>= hw_out * ldo)
    out_base: u32,       // output element offset
    act: u32,
    n_tiles: u32,        // column tiles (workgroup columns per k slice)
    steps_per_split: u32,// k steps of one slice (k_steps when unsplit)
    split_stride: u32,   // floats between two slices' partial sums (MODE_PARTIAL)
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: ConvParams;
@group(0) @binding(1) var<storage, read> x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> w: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> pre: array<vec4<f32>>;   // [scale: cin4][shift: cin4]
@group(0) @binding(5) var<storage, read_write> y: array<f32>;

// Sized to the pipeline's tile (256 threads: TN 64: 4 + 4 KiB; TN 32 or 128: 8 + 2 or
// 2 + 8 KiB; 128 threads: 2 + 4 or 4 + 2 KiB), not to the largest one: less workgroup
// memory, more workgroups resident per core.
var<workgroup> As: array<f32, TK * TM>;       // [TK][TM]
var<workgroup> Bs: array<vec4<f32>, TK * NT>; // [TK][NT]

fn pre_act(v: vec4<f32>, c4: u32) -> vec4<f32> {
    return max(v * pre[c4] + pre[p.cin4 + c4], vec4<f32>(0.0));
}

// Four consecutive k (one tap, four channels) of output pixel m.
fn load_a(m: u32, k: u32) -> vec4<f32> {
    if (m >= p.m_total || k >= p.k_total) {
        return vec4<f32>(0.0);
    }
    let k4 = k / 4u;
    let tap = k4 / p.cin4;
    let c4 = k4 % p.cin4;
    let ch4 = select(p.seg1_off4 + c4 - p.seg0_len4, p.seg0_off4 + c4, c4 < p.seg0_len4);
    let img = m / p.hw_out;
    let r = m % p.hw_out;
    let oy = r / p.wo;
    let ox = r % p.wo;
    if ((p.mode & MODE_POOL2) != 0u) {
        var s = vec4<f32>(0.0);
        for (var d = 0u; d < 4u; d++) {
            let iy = 2u * oy + d / 2u;
            let ix = 2u * ox + d % 2u;
            var v = x[((img * p.hi + iy) * p.wi + ix) * p.ldi4 + ch4];
            if ((p.mode & MODE_PRE) != 0u) {
                v = pre_act(v, c4);
            }
            s += v;
        }
        return s * 0.25;
    }
    let ky = tap / p.kw;
    let kx = tap % p.kw;
    let iy = i32(oy * p.stride + ky) - i32(p.pad);
    let ix = i32(ox * p.stride + kx) - i32(p.pad);
    if (iy < 0 || ix < 0 || iy >= i32(p.hi) || ix >= i32(p.wi)) {
        return vec4<f32>(0.0);
    }
    var v = x[((img * p.hi + u32(iy)) * p.wi + u32(ix)) * p.ldi4 + ch4];
    if ((p.mode & MODE_PRE) != 0u) {
        v = pre_act(v, c4);
    }
    return v;
}

@compute @workgroup_size(WG)
fn conv_gemm(@builtin(local_invocation_index) lid: u32,
             @builtin(workgroup_id) wid: vec3<u32>,
             @builtin(num_workgroups) nwg: vec3<u32>) {
    let tile_n = wid.x % p.n_tiles;
    let split = wid.x / p.n_tiles;
    let tile_m = wid.y + wid.z * nwg.y;
    // Whole workgroups past the end leave together (workgroup_id is uniform).
    if (tile_m >= p.m_tiles) {
        return;
    }
    let m0 = tile_m * TM;
    let tx = lid % NT;
    let ty = lid / NT;
    // The 4 x 4 register tile as four named vectors, not an indexed local array: FXC (DX12
    // without DXC) miscompiles dynamically indexed local arrays in loops with barriers, and
    // a driver that does not unroll would keep such an array in local memory.
    var acc0 = vec4<f32>(0.0);
    var acc1 = vec4<f32>(0.0);
    var acc2 = vec4<f32>(0.0);
    var acc3 = vec4<f32>(0.0);
    let s0 = split * p.steps_per_split;
    let s1 = min(s0 + p.steps_per_split, p.k_steps);
    for (var step = s0; step < s1; step++) {
        let k0 = step * TK;
        // A: TM pixels x TK k as TM * 4 vec4 slots; stored transposed [k][m].
        for (var s = lid; s < TM * 4u; s += WG) {
            let ml = s / 4u;
            let kq = s % 4u;
            let v = load_a(m0 + ml, k0 + 4u * kq);
            As[(4u * kq + 0u) * TM + ml] = v.x;
            As[(4u * kq + 1u) * TM + ml] = v.y;
            As[(4u * kq + 2u) * TM + ml] = v.z;
            As[(4u * kq + 3u) * TM + ml] = v.w;
        }
        // B: TK rows x NT vec4 (zero-padded at pack time: no guards).
        for (var s = lid; s < TK * NT; s += WG) {
            let kk = s / NT;
            let n4 = s % NT;
            Bs[s] = w[(k0 + kk) * p.n_pad4 + tile_n * NT + n4];
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            let b = Bs[kk * NT + tx];
            let a = kk * TM + ty;
            acc0 = fma(vec4<f32>(As[a]), b, acc0);
            acc1 = fma(vec4<f32>(As[a + MT]), b, acc1);
            acc2 = fma(vec4<f32>(As[a + 2u * MT]), b, acc2);
            acc3 = fma(vec4<f32>(As[a + 3u * MT]), b, acc3);
        }
        workgroupBarrier();
    }
    let n0 = tile_n * TN + tx * 4u;
    let base = p.out_base + split * p.split_stride;
    store_row(base, m0 + ty, n0, acc0);
    store_row(base, m0 + ty + MT, n0, acc1);
    store_row(base, m0 + ty + 2u * MT, n0, acc2);
    store_row(base, m0 + ty + 3u * MT, n0, acc3);
}

// One output pixel's four channels n0..n0+3 (bias, activation; raw in MODE_PARTIAL), those
// that exist.
fn store_row(base: u32, m: u32, n0: u32, v: vec4<f32>) {
    if (m >= p.m_total) {
        return;
    }
    let img = m / p.hw_out;
    let r = m % p.hw_out;
    let o = base + img * p.out_img_stride + r * p.ldo + p.co0;
    store_one(o, n0, v.x);
    store_one(o, n0 + 1u, v.y);
    store_one(o, n0 + 2u, v.z);
    store_one(o, n0 + 3u, v.w);
}

fn store_one(o: u32, n: u32, v: f32) {
    if (n < p.n_out) {
        if ((p.mode & MODE_PARTIAL) != 0u) {
            y[o + n] = v;
        } else {
            y[o + n] = apply_act(v + bias[n], p.act);
        }
    }
}
