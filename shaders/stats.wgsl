// Texture statistics of x_f for the OOD score (src/ood.rs): each channel's mean and
// population standard deviation over its pixels, two passes (as the CPU path computes
// them). x_f is read in place from the block-2 buffer: channels 0..seg0 and then
// seg1_off..seg1_off + (channels - seg0). One invocation per (patch, channel); a few
// hundred per pass, so no workgroup reduction is worth its barriers here.

struct StatsParams {
    batch: u32,
    pixels: u32,    // pixels per patch (28 * 28 at 224²)
    ld: u32,        // pixel stride of the block-2 buffer (channels)
    seg0: u32,      // channels taken from the start
    seg1_off: u32,  // where the rest starts
    channels: u32,  // channels of x_f
    out_base: u32,  // first float of the statistics in the output buffer
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: StatsParams;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;

@compute @workgroup_size(64)
fn channel_stats(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= p.batch * p.channels) {
        return;
    }
    let n = i / p.channels;
    let c = i % p.channels;
    var ch = c;
    if (c >= p.seg0) {
        ch = p.seg1_off + (c - p.seg0);
    }
    let base = n * p.pixels * p.ld + ch;
    var s = 0.0;
    for (var q = 0u; q < p.pixels; q++) {
        s += x[base + q * p.ld];
    }
    let mean = s / f32(p.pixels);
    var v = 0.0;
    for (var q = 0u; q < p.pixels; q++) {
        let d = x[base + q * p.ld] - mean;
        v += d * d;
    }
    let o = p.out_base + n * 2u * p.channels;
    y[o + c] = mean;
    y[o + p.channels + c] = sqrt(v / f32(p.pixels));
}
