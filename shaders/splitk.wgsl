// Split-K's second half (the first is conv.wgsl in MODE_PARTIAL): a GEMM whose k was split
// into `splits` slices left each slice's raw sums in a scratch buffer, slice s at
// s * total + m * n_out + n. One invocation per output (m, n) adds the slices in order, then
// applies the epilogue the unsplit GEMM fuses — bias and activation — and writes the result
// where the GEMM would have: channel slice co0.. of pixel stride ldo, image stride
// out_img_stride, from out_base. Every read of the scratch follows the partial GEMM's
// dispatch in the same pass (wgpu orders the two), so nothing is read back in between.

struct SplitParams {
    total: u32,          // m_total * n_out: floats of one slice
    n_out: u32,
    splits: u32,
    hw_out: u32,         // output pixels per image
    ldo: u32,
    co0: u32,
    out_img_stride: u32,
    out_base: u32,
    act: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: SplitParams;
@group(0) @binding(1) var<storage, read> part: array<f32>;
@group(0) @binding(2) var<storage, read> bias: array<f32>;
@group(0) @binding(3) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn splitk_reduce(@builtin(global_invocation_id) gid: vec3<u32>,
                 @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = gid.x + gid.y * nwg.x * 64u;
    if (i >= p.total) {
        return;
    }
    let m = i / p.n_out;
    let n = i % p.n_out;
    var s = 0.0;
    for (var k = 0u; k < p.splits; k++) {
        s += part[k * p.total + i];
    }
    let img = m / p.hw_out;
    let r = m % p.hw_out;
    y[p.out_base + img * p.out_img_stride + r * p.ldo + p.co0 + n] = apply_act(s + bias[n], p.act);
}
