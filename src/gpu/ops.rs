//! Single kernels run on host data, through the same packing, parameter blocks, pipelines
//! and dispatch code as the network: the per-kernel tests compare these with CPU
//! references on odd shapes. Each call is one submission and one readback.

use super::context::GpuContext;
use super::failure::{read_mapped, scoped, staging, GpuFailure};
use super::kernels::*;
use super::pack::{pack_affine, pack_conv, pack_linear, padded_channels};
use super::pipelines::Pipelines;
use super::tiling::{splitk_scratch_floats, Tiling};
use crate::model::fold::{Affine, FoldedConv};
use crate::model::params::Linear;

/// Runs `ops` (built by `make` from the uploaded buffers) and reads `out` back.
fn run(
    ctx: &GpuContext,
    out: &wgpu::Buffer,
    floats: usize,
    ops: Vec<OpSpec>,
) -> Result<Vec<f32>, GpuFailure> {
    let mut pipes = Pipelines::default();
    let st = staging(&ctx.device, (floats * 4) as u64);
    scoped(ctx, || {
        let (_u, dispatches) = build(&ctx.device, &ctx.queue, &mut pipes, ops);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            record(&ctx.device, &mut pipes, &mut pass, &dispatches);
        }
        enc.copy_buffer_to_buffer(out, 0, &st, 0, (floats * 4) as u64);
        ctx.queue.submit([enc.finish()]);
    })?;
    let bytes = read_mapped(ctx, &st, (floats * 4) as u64)?;
    Ok(bytemuck::cast_slice(&bytes).to_vec())
}

fn buffer_with(ctx: &GpuContext, data: &[f32]) -> wgpu::Buffer {
    let b = storage(
        &ctx.device,
        "ops",
        data.len(),
        wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
    );
    ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(data));
    b
}

/// One convolution case for [`conv`].
#[derive(Clone, Debug)]
pub struct ConvCase<'a> {
    /// Images.
    pub batch: usize,
    /// Input side (square).
    pub side: usize,
    /// Input pixel stride (a multiple of 4, at least the channels read).
    pub ldi: usize,
    /// Input channels [0, seg0_len) start at buffer channel seg0_off, the rest at seg1_off.
    pub segs: (usize, usize, usize),
    /// The conv (OIHW; in-channels = the channels read).
    pub conv: &'a FoldedConv,
    /// Stride.
    pub stride: usize,
    /// Zero padding.
    pub pad: usize,
    /// BN scale/shift + ReLU on the loads.
    pub pre: Option<&'a Affine>,
    /// 2×2 average pool on the loads (1×1 convs).
    pub pool2: bool,
    /// Epilogue activation.
    pub act: Act,
    /// Output pixel stride.
    pub ldo: usize,
    /// First output channel.
    pub co0: usize,
}

impl ConvCase<'_> {
    /// Output side.
    pub fn out_side(&self) -> usize {
        if self.pool2 {
            self.side / 2
        } else {
            (self.side + 2 * self.pad - self.conv.shape[2]) / self.stride + 1
        }
    }
}

/// Runs one conv: `x` is channels-last `batch × side × side × ldi`; `y0` the output buffer's
/// initial contents (`batch × out² × ldo`), returned with the conv's channel slice written.
pub fn conv(
    ctx: &GpuContext,
    c: &ConvCase<'_>,
    x: &[f32],
    y0: &[f32],
) -> Result<Vec<f32>, GpuFailure> {
    conv_tiled(ctx, c, x, y0, Tiling::default())
}

/// [`conv`] under tiling `t` (the small tiles, or split-K: the partial GEMM and the
/// reduction, through a scratch buffer, as in the network).
pub fn conv_tiled(
    ctx: &GpuContext,
    c: &ConvCase<'_>,
    x: &[f32],
    y0: &[f32],
    t: Tiling,
) -> Result<Vec<f32>, GpuFailure> {
    let (d, q) = (&ctx.device, &ctx.queue);
    let so = c.out_side();
    let g = GpuGemm::new(d, q, "w", &pack_conv(c.conv));
    let pre = c
        .pre
        .map(|a| upload(d, q, "pre", &pack_affine(a)))
        .unwrap_or_else(|| upload(d, q, "pre", &[0.0; 4]));
    let xb = buffer_with(ctx, x);
    let yb = buffer_with(ctx, y0);
    let scratch = storage(
        d,
        "splitk",
        splitk_scratch_floats(t),
        wgpu::BufferUsages::empty(),
    );
    let ops = conv_ops(
        &g,
        &pre,
        &xb,
        &yb,
        &ConvGeom {
            batch: c.batch,
            hi: c.side,
            wi: c.side,
            ldi: c.ldi,
            // One segment covering every channel: its padding to 4 reads the buffer's own
            // next channels (zero weights).
            seg0_len: if c.segs.0 >= c.conv.shape[1] {
                padded_channels(c.conv.shape[1])
            } else {
                c.segs.0
            },
            seg0_off: c.segs.1,
            seg1_off: c.segs.2,
            cin_pad: padded_channels(c.conv.shape[1]),
            kw: c.conv.shape[3],
            stride: c.stride,
            pad: c.pad,
            ho: so,
            wo: so,
            ldo: c.ldo,
            co0: c.co0,
            out_img_stride: so * so * c.ldo,
            out_base: 0,
            mode: if c.pre.is_some() { MODE_PRE } else { 0 } | if c.pool2 { MODE_POOL2 } else { 0 },
            act: c.act,
        },
        t,
        &scratch,
    );
    run(ctx, &yb, y0.len(), ops)
}

/// A linear layer over `rows` rows of `x` (`rows × inp`, packed), on `path`.
pub fn linear(
    ctx: &GpuContext,
    l: &Linear,
    x: &[f32],
    rows: usize,
    act: Act,
    path: FcPath,
) -> Result<Vec<f32>, GpuFailure> {
    linear_tiled(ctx, l, x, rows, act, path, Tiling::default())
}

/// [`linear`] under tiling `t`.
pub fn linear_tiled(
    ctx: &GpuContext,
    l: &Linear,
    x: &[f32],
    rows: usize,
    act: Act,
    path: FcPath,
    t: Tiling,
) -> Result<Vec<f32>, GpuFailure> {
    let (d, q) = (&ctx.device, &ctx.queue);
    let ldi = padded_channels(l.inp);
    let mut xp = vec![0.0; rows * ldi];
    for r in 0..rows {
        xp[r * ldi..r * ldi + l.inp].copy_from_slice(&x[r * l.inp..(r + 1) * l.inp]);
    }
    let g = GpuGemm::new(d, q, "w", &pack_linear(l));
    let dummy = upload(d, q, "dummy", &[0.0; 4]);
    let xb = buffer_with(ctx, &xp);
    let yb = buffer_with(ctx, &vec![0.0; rows * l.out]);
    let scratch = storage(
        d,
        "splitk",
        splitk_scratch_floats(t),
        wgpu::BufferUsages::empty(),
    );
    let ops = fc_ops(
        &g, &dummy, &xb, ldi, &yb, l.out, 0, rows, act, path, t, &scratch,
    );
    run(ctx, &yb, rows * l.out, ops)
}

/// Max pool 3×3 s2 p1 of channels-last `x` (`batch × side × side × c`) into channels
/// `co0..co0 + c` of an output with pixel stride `ldo`, initially `y0`.
pub fn max_pool(
    ctx: &GpuContext,
    x: &[f32],
    batch: usize,
    side: usize,
    c: usize,
    ldo: usize,
    co0: usize,
    y0: &[f32],
) -> Result<Vec<f32>, GpuFailure> {
    let xb = buffer_with(ctx, x);
    let yb = buffer_with(ctx, y0);
    let op = max_pool_op(&xb, &yb, batch, side, side, c, c, ldo, co0);
    run(ctx, &yb, y0.len(), vec![op])
}

/// Row softmax of `rows × k` values.
pub fn softmax(ctx: &GpuContext, v: &[f32], rows: usize, k: usize) -> Result<Vec<f32>, GpuFailure> {
    let b = buffer_with(ctx, v);
    let op = softmax_op(&b, rows, k, 0, k);
    run(ctx, &b, v.len(), vec![op])
}
