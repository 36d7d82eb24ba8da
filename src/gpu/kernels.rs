//! Host side of each kernel: the uniform parameter blocks (mirroring the WGSL structs), the
//! dispatch geometry, and turning a list of kernel invocations into bind groups once, so a
//! forward pass only records `set_pipeline / set_bind_group / dispatch` triples.

use super::kernel::KernelKey;
use super::net_kernels;
use super::pack::PackedGemm;
use super::pipelines::Pipelines;
use super::tiling::{
    gemm_tiling, gemv_ct, round_up, split_groups, GemmTiling, Tiling, GEMV_MAX_ROWS, TK,
};
use bytemuck::{Pod, Zeroable};

/// The activation an epilogue applies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Act {
    /// Identity.
    None = 0,
    /// max(x, 0).
    Relu = 1,
    /// Exact (erf) GELU.
    Gelu = 2,
}

/// `conv.wgsl`'s `ConvParams`, field for field.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ConvParams {
    m_total: u32,
    m_tiles: u32,
    hw_out: u32,
    wo: u32,
    hi: u32,
    wi: u32,
    cin4: u32,
    k_total: u32,
    k_steps: u32,
    ldi4: u32,
    seg0_len4: u32,
    seg0_off4: u32,
    seg1_off4: u32,
    kw: u32,
    stride: u32,
    pad: u32,
    mode: u32,
    n_out: u32,
    n_pad4: u32,
    ldo: u32,
    co0: u32,
    out_img_stride: u32,
    out_base: u32,
    act: u32,
    n_tiles: u32,
    steps_per_split: u32,
    split_stride: u32,
    _pad: u32,
}

/// `splitk.wgsl`'s `SplitParams`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct SplitParams {
    total: u32,
    n_out: u32,
    splits: u32,
    hw_out: u32,
    ldo: u32,
    co0: u32,
    out_img_stride: u32,
    out_base: u32,
    act: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct FcParams {
    rows: u32,
    k4: u32,
    ldi4: u32,
    n_out: u32,
    n_pad4: u32,
    ldo: u32,
    out_base: u32,
    act: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct PoolParams {
    total: u32,
    hi: u32,
    wi: u32,
    ho: u32,
    wo: u32,
    c4: u32,
    ldi4: u32,
    ldo4: u32,
    co4: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct SoftmaxParams {
    rows: u32,
    k: u32,
    base: u32,
    stride: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub(crate) struct StatsParams {
    batch: u32,
    pixels: u32,
    ld: u32,
    seg0: u32,
    seg1_off: u32,
    channels: u32,
    out_base: u32,
    _pad: u32,
}

/// The most bytes a kernel's parameter block may have: uniform slots are this, rounded to
/// the offset alignment ([`uniform_slot`]). Each kernel's owner asserts its blocks fit.
pub const MAX_PARAMS: usize = 256;
const _: () = assert!(std::mem::size_of::<ConvParams>() <= MAX_PARAMS);

/// Bytes between two ops' parameter blocks in one uniform buffer on `device`.
pub fn uniform_slot(device: &wgpu::Device) -> usize {
    let align = device.limits().min_uniform_buffer_offset_alignment as usize;
    super::tiling::round_up(MAX_PARAMS, align.max(16))
}

/// Conv kernel mode bit: BN scale/shift + ReLU on the loads.
pub const MODE_PRE: u32 = 1;
/// Conv kernel mode bit: 2×2 average pool on the loads (1×1 convs).
pub const MODE_POOL2: u32 = 2;
/// Conv kernel mode bit: store raw partial sums of one k slice (split-K), no epilogue.
pub const MODE_PARTIAL: u32 = 4;

/// A packed GEMM operand resident on the device (uploaded once).
pub struct GpuGemm {
    /// `[k_pad][n_pad]` weights.
    pub w: wgpu::Buffer,
    /// `n_pad` biases.
    pub bias: wgpu::Buffer,
    /// Real k.
    pub k: usize,
    /// Padded k.
    pub k_pad: usize,
    /// Real output columns.
    pub n: usize,
    /// Padded output columns.
    pub n_pad: usize,
}

/// A storage buffer holding `data` (at least 16 bytes). Written through the queue rather
/// than mapped at creation, so a lost device gives an error, not a panic.
pub fn upload(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    label: &str,
    data: &[f32],
) -> wgpu::Buffer {
    let b = storage(device, label, data.len(), wgpu::BufferUsages::COPY_DST);
    queue.write_buffer(&b, 0, bytemuck::cast_slice(data));
    b
}

/// A zeroed storage buffer of `floats` values (rounded up to 16 bytes).
pub fn storage(
    device: &wgpu::Device,
    label: &str,
    floats: usize,
    extra: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: (super::tiling::round_up(floats.max(4), 4) * 4) as u64,
        usage: wgpu::BufferUsages::STORAGE | extra,
        mapped_at_creation: false,
    })
}

impl GpuGemm {
    /// Uploads a packed operand.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue, label: &str, p: &PackedGemm) -> GpuGemm {
        GpuGemm {
            w: upload(device, queue, label, &p.w),
            bias: upload(device, queue, label, &p.bias),
            k: p.k,
            k_pad: p.k_pad,
            n: p.n,
            n_pad: p.n_pad,
        }
    }

    /// Bytes of the weight buffer.
    pub fn bytes(&self) -> u64 {
        (self.k_pad * self.n_pad * 4) as u64
    }
}

/// Where a conv reads and writes, in channels-last buffers. Channel counts, offsets and
/// strides of the input are multiples of 4.
#[derive(Clone, Copy, Debug)]
pub struct ConvGeom {
    /// Images.
    pub batch: usize,
    /// Input side (rows, columns).
    pub hi: usize,
    /// Input columns.
    pub wi: usize,
    /// Input pixel stride (channels of the buffer).
    pub ldi: usize,
    /// Input channels [0, seg0_len) are buffer channels seg0_off..; the rest seg1_off...
    pub seg0_len: usize,
    /// See `seg0_len`.
    pub seg0_off: usize,
    /// See `seg0_len`.
    pub seg1_off: usize,
    /// Input channels per tap, padded to 4 (the packing's `cin_pad`).
    pub cin_pad: usize,
    /// Kernel width (square kernels).
    pub kw: usize,
    /// Stride.
    pub stride: usize,
    /// Zero padding.
    pub pad: usize,
    /// Output side (rows).
    pub ho: usize,
    /// Output columns.
    pub wo: usize,
    /// Output pixel stride.
    pub ldo: usize,
    /// First output channel written.
    pub co0: usize,
    /// Output image stride (`ho·wo·ldo` for dense tensors).
    pub out_img_stride: usize,
    /// Output element offset.
    pub out_base: usize,
    /// `MODE_PRE` | `MODE_POOL2`.
    pub mode: u32,
    /// Epilogue activation.
    pub act: Act,
}

/// One kernel invocation before its bind group exists.
pub struct OpSpec {
    /// Pipeline.
    pub key: KernelKey,
    /// Uniform block bytes.
    pub params: Vec<u8>,
    /// Storage buffers, bindings 1.. in order.
    pub bufs: Vec<wgpu::Buffer>,
    /// Bytes of each storage binding the kernel may touch with these parameters (the
    /// largest index it forms, plus one element): [`build`] refuses a smaller buffer, which
    /// is what lets the modules run without runtime bounds checks ([`super::kernel::KernelDef::trusted`]).
    pub extents: Vec<u64>,
    /// Workgroups.
    pub groups: [u32; 3],
}

/// A ready dispatch.
pub struct Dispatch {
    /// Pipeline.
    pub key: KernelKey,
    /// Its bind group (uniform slot + storage buffers).
    pub bind: wgpu::BindGroup,
    /// Workgroups.
    pub groups: [u32; 3],
}

fn u(x: usize) -> u32 {
    u32::try_from(x).expect("sizes fit u32 (buffers are within binding limits)")
}

/// The shape of a packed GEMM operand: what the dispatch maths needs of it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GemmDims {
    /// Real k.
    pub k: usize,
    /// Padded k.
    pub k_pad: usize,
    /// Real output columns.
    pub n: usize,
    /// Padded output columns.
    pub n_pad: usize,
}

impl GpuGemm {
    /// The operand's shape.
    pub fn dims(&self) -> GemmDims {
        GemmDims {
            k: self.k,
            k_pad: self.k_pad,
            n: self.n,
            n_pad: self.n_pad,
        }
    }
}

/// A kernel invocation's maths, before any buffer: pipeline, uniform block, workgroups
/// and how much of each binding it touches. Computed by pure functions ([`conv_math`],
/// [`gemv_math`], [`fc_math`], [`pool_math`], [`softmax_math`], [`stats_math`]) that tests
/// check without a device; binding buffers is the separate step ([`OpMath::bind`]).
#[derive(Clone, Debug, PartialEq)]
pub struct OpMath {
    /// Pipeline.
    pub key: KernelKey,
    /// Uniform block bytes.
    pub params: Vec<u8>,
    /// Bytes touched per storage binding (bindings 1.., see [`OpSpec::extents`]).
    pub extents: Vec<u64>,
    /// Workgroups.
    pub groups: [u32; 3],
}

impl OpMath {
    /// Binds the storage buffers (bindings 1.. in order): the op ready for [`build`].
    pub fn bind(self, bufs: Vec<wgpu::Buffer>) -> OpSpec {
        assert_eq!(bufs.len(), self.extents.len(), "{:?}: bindings", self.key);
        OpSpec {
            key: self.key,
            params: self.params,
            bufs,
            extents: self.extents,
            groups: self.groups,
        }
    }
}

/// Bytes of `floats` f32 values.
fn f32s(floats: usize) -> u64 {
    floats as u64 * 4
}

/// The dispatch maths of a conv (or batched FC GEMM) with operand shape `g` over `c`:
/// the tile width and pipeline, the parameter block and the workgroup grid (standard tiles,
/// never split: [`conv_maths`] with [`Tiling::default`]).
pub fn conv_math(g: GemmDims, c: &ConvGeom) -> OpMath {
    let mut v = conv_maths(g, c, Tiling::default());
    debug_assert_eq!(v.len(), 1);
    v.remove(0)
}

/// The dispatch maths of a conv under tiling `t` ([`gemm_tiling`]): one op (the GEMM with
/// its epilogue), or, when the GEMM is split over k, two — the GEMM storing each slice's
/// raw sums into a scratch binding (`MODE_PARTIAL`; its y binding is the scratch, of
/// `splits · m_total · n_out` floats), then [`splitk_math`] adding the slices with the
/// epilogue into the real output.
pub fn conv_maths(g: GemmDims, c: &ConvGeom, t: Tiling) -> Vec<OpMath> {
    for v in [c.ldi, c.seg0_len, c.seg0_off, c.seg1_off, c.cin_pad] {
        assert_eq!(
            v % 4,
            0,
            "conv input geometry must be in whole vec4s: {c:?}"
        );
    }
    // Divisors of the kernel's index maths (run without division guards when trusted).
    assert!(
        c.batch > 0 && c.ho > 0 && c.wo > 0 && c.kw > 0 && c.cin_pad > 0 && c.ldi > 0,
        "empty conv geometry: {c:?}"
    );
    // Channel segments inside the pixel stride: every x read is inside the input pixels.
    let seg0 = c.seg0_len.min(c.cin_pad);
    assert!(
        c.seg0_off + seg0 <= c.ldi
            && (c.cin_pad <= c.seg0_len || c.seg1_off + c.cin_pad - c.seg0_len <= c.ldi),
        "conv channel segments outside the pixel stride: {c:?}"
    );
    if c.mode & MODE_POOL2 != 0 {
        assert!(
            c.kw == 1 && 2 * c.ho <= c.hi && 2 * c.wo <= c.wi,
            "the 2×2 pool reads outside the input: {c:?}"
        );
    }
    assert!(
        c.mode & MODE_PARTIAL == 0,
        "MODE_PARTIAL is the split's own"
    );
    assert!(
        g.k <= g.k_pad && g.k_pad.is_multiple_of(TK) && g.n <= g.n_pad && g.n > 0,
        "operand {g:?}"
    );
    let m_total = c.batch * c.ho * c.wo;
    let k_steps = u(g.k_pad / TK);
    let gt: GemmTiling = gemm_tiling(m_total, g.n, k_steps, t);
    let tn = gt.tn;
    // Column tiles stay inside the padded weight rows (n_pad is a multiple of every TN).
    assert!(
        gt.n_tiles as usize * tn as usize <= g.n_pad,
        "operand {g:?}"
    );
    let split = gt.splits > 1;
    let hw = c.ho * c.wo;
    let p = ConvParams {
        m_total: u(m_total),
        m_tiles: gt.m_tiles,
        hw_out: u(hw),
        wo: u(c.wo),
        hi: u(c.hi),
        wi: u(c.wi),
        cin4: u(c.cin_pad / 4),
        k_total: u(g.k),
        k_steps,
        ldi4: u(c.ldi / 4),
        seg0_len4: u(c.seg0_len / 4),
        seg0_off4: u(c.seg0_off / 4),
        seg1_off4: u(c.seg1_off / 4),
        kw: u(c.kw),
        stride: u(c.stride),
        pad: u(c.pad),
        mode: c.mode | if split { MODE_PARTIAL } else { 0 },
        n_out: u(g.n),
        n_pad4: u(g.n_pad / 4),
        // Split: slice-major dense partial sums [split][m][n].
        ldo: u(if split { g.n } else { c.ldo }),
        co0: u(if split { 0 } else { c.co0 }),
        out_img_stride: u(if split { hw * g.n } else { c.out_img_stride }),
        out_base: u(if split { 0 } else { c.out_base }),
        act: if split { Act::None } else { c.act } as u32,
        n_tiles: gt.n_tiles,
        steps_per_split: gt.steps_per_split,
        split_stride: u(if split { m_total * g.n } else { 0 }),
        _pad: 0,
    };
    let (gy, gz) = split_groups(gt.m_tiles);
    let y_end = c.out_base + (c.batch - 1) * c.out_img_stride + (hw - 1) * c.ldo + c.co0 + g.n;
    let x_bytes = f32s(c.batch * c.hi * c.wi * c.ldi);
    let pre_bytes = if c.mode & MODE_PRE != 0 {
        f32s(2 * c.cin_pad)
    } else {
        0
    };
    let gemm = OpMath {
        key: net_kernels::conv(tn, t.set),
        params: bytemuck::bytes_of(&p).to_vec(),
        // x, w, bias, pre (only read with MODE_PRE: scales then shifts), y (the scratch
        // when split).
        extents: vec![
            x_bytes,
            f32s(g.k_pad * g.n_pad),
            f32s(g.n),
            pre_bytes,
            if split {
                f32s(gt.splits as usize * m_total * g.n)
            } else {
                f32s(y_end)
            },
        ],
        groups: [gt.n_tiles * gt.splits, gy, gz],
    };
    if !split {
        return vec![gemm];
    }
    vec![gemm, splitk_math(g.n, m_total, gt.splits, c, y_end)]
}

/// The split-K reduction's maths: `splits` slices of `m_total × n_out` partial sums, bias
/// and activation, into the conv's output geometry `c` (last element `y_end − 1`).
fn splitk_math(n_out: usize, m_total: usize, splits: u32, c: &ConvGeom, y_end: usize) -> OpMath {
    let total = m_total * n_out;
    let p = SplitParams {
        total: u(total),
        n_out: u(n_out),
        splits,
        hw_out: u(c.ho * c.wo),
        ldo: u(c.ldo),
        co0: u(c.co0),
        out_img_stride: u(c.out_img_stride),
        out_base: u(c.out_base),
        act: c.act as u32,
        ..SplitParams::default()
    };
    let groups = u(total.div_ceil(64)).max(1);
    let gx = groups.min(super::tiling::MAX_GROUPS_PER_DIM);
    OpMath {
        key: KernelKey::of(&net_kernels::SPLITK_REDUCE),
        params: bytemuck::bytes_of(&p).to_vec(),
        // partial sums, bias, y.
        extents: vec![f32s(splits as usize * total), f32s(n_out), f32s(y_end)],
        groups: [gx, groups.div_ceil(gx), 1],
    }
}

/// A conv over `x` into `y` with operand `g` (and, with `MODE_PRE`, `pre`): [`conv_math`]
/// bound to its buffers.
pub fn conv_op(
    g: &GpuGemm,
    pre: &wgpu::Buffer,
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    c: &ConvGeom,
) -> OpSpec {
    conv_math(g.dims(), c).bind(vec![
        x.clone(),
        g.w.clone(),
        g.bias.clone(),
        pre.clone(),
        y.clone(),
    ])
}

/// A conv under tiling `t` ([`conv_maths`]) bound to its buffers: one op, or the partial
/// GEMM into `scratch` and the reduction into `y` (`scratch` holds
/// [`super::tiling::splitk_scratch_floats`] floats).
pub fn conv_ops(
    g: &GpuGemm,
    pre: &wgpu::Buffer,
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    c: &ConvGeom,
    t: Tiling,
    scratch: &wgpu::Buffer,
) -> Vec<OpSpec> {
    bind_gemm(conv_maths(g.dims(), c, t), g, pre, x, y, scratch)
}

/// Binds a GEMM's maths ([`conv_maths`]): x, w, bias, pre, y — or the scratch for y and a
/// reduction of scratch, bias into y.
fn bind_gemm(
    maths: Vec<OpMath>,
    g: &GpuGemm,
    pre: &wgpu::Buffer,
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    scratch: &wgpu::Buffer,
) -> Vec<OpSpec> {
    let split = maths.len() > 1;
    let mut it = maths.into_iter();
    let gemm = it.next().expect("a GEMM");
    let out = if split { scratch } else { y };
    let mut v = vec![gemm.bind(vec![
        x.clone(),
        g.w.clone(),
        g.bias.clone(),
        pre.clone(),
        out.clone(),
    ])];
    if let Some(red) = it.next() {
        v.push(red.bind(vec![scratch.clone(), g.bias.clone(), y.clone()]));
    }
    v
}

/// Which kernel a fully connected layer runs on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FcPath {
    /// `fc_gemv` (1..=4 rows).
    Gemv,
    /// `conv_gemm` as a 1×1 conv on 1×1 images.
    Gemm,
}

/// The path the backend takes for `rows` rows.
pub fn fc_path(rows: usize) -> FcPath {
    if rows <= GEMV_MAX_ROWS {
        FcPath::Gemv
    } else {
        FcPath::Gemm
    }
}

/// The GEMV's maths: `rows` (1..=4) rows of stride `ldi` (a multiple of 4, ≥ k) through
/// operand `g` into rows of stride `ldo` from element `out_base`.
pub fn gemv_math(
    g: GemmDims,
    rows: usize,
    ldi: usize,
    ldo: usize,
    out_base: usize,
    act: Act,
) -> OpMath {
    gemv_math_for(
        g,
        rows,
        ldi,
        ldo,
        out_base,
        act,
        super::tiling::TileSet::Standard,
    )
}

/// [`gemv_math`] with the tile set `tiles` (its workgroup size).
pub fn gemv_math_for(
    g: GemmDims,
    rows: usize,
    ldi: usize,
    ldo: usize,
    out_base: usize,
    act: Act,
    tiles: super::tiling::TileSet,
) -> OpMath {
    assert!((1..=GEMV_MAX_ROWS).contains(&rows), "GEMV rows {rows}");
    assert!(ldi.is_multiple_of(4) && ldi >= g.k && g.k_pad >= round_up(g.k, 4));
    let ct = gemv_ct(g.n);
    let groups = g.n.div_ceil(4 * ct as usize);
    assert!(groups * 4 * ct as usize <= g.n_pad, "operand {g:?}");
    let p = FcParams {
        rows: u(rows),
        k4: u(g.k.div_ceil(4)),
        ldi4: u(ldi / 4),
        n_out: u(g.n),
        n_pad4: u(g.n_pad / 4),
        ldo: u(ldo),
        out_base: u(out_base),
        act: act as u32,
    };
    OpMath {
        key: net_kernels::gemv(ct, tiles),
        params: bytemuck::bytes_of(&p).to_vec(),
        // x, w, bias, y.
        extents: vec![
            f32s((rows - 1) * ldi + 4 * g.k.div_ceil(4)),
            f32s(g.k_pad * g.n_pad),
            f32s(g.n),
            f32s(out_base + (rows - 1) * ldo + g.n),
        ],
        groups: [u(groups), 1, 1],
    }
}

/// A fully connected layer's maths on `path`: [`gemv_math`], or [`conv_math`] as a 1×1
/// conv on `rows` 1×1 images (which then binds a dummy `pre`).
pub fn fc_math(
    g: GemmDims,
    rows: usize,
    ldi: usize,
    ldo: usize,
    out_base: usize,
    act: Act,
    path: FcPath,
) -> OpMath {
    fc_maths(g, rows, ldi, ldo, out_base, act, path, Tiling::default()).remove(0)
}

/// [`fc_math`] under tiling `t`: the GEMV, or the GEMM of [`conv_maths`] (two ops when
/// split over k).
#[allow(clippy::too_many_arguments)]
pub fn fc_maths(
    g: GemmDims,
    rows: usize,
    ldi: usize,
    ldo: usize,
    out_base: usize,
    act: Act,
    path: FcPath,
    t: Tiling,
) -> Vec<OpMath> {
    match path {
        FcPath::Gemv => vec![gemv_math_for(g, rows, ldi, ldo, out_base, act, t.set)],
        FcPath::Gemm => conv_maths(
            g,
            &ConvGeom {
                batch: rows,
                hi: 1,
                wi: 1,
                ldi,
                seg0_len: ldi,
                seg0_off: 0,
                seg1_off: 0,
                cin_pad: ldi,
                kw: 1,
                stride: 1,
                pad: 0,
                ho: 1,
                wo: 1,
                ldo,
                co0: 0,
                out_img_stride: ldo,
                out_base,
                mode: 0,
                act,
            },
            t,
        ),
    }
}

/// [`fc_op`] under tiling `t` ([`fc_maths`]), the split GEMM's partial sums in `scratch`.
#[allow(clippy::too_many_arguments)]
pub fn fc_ops(
    g: &GpuGemm,
    dummy: &wgpu::Buffer,
    x: &wgpu::Buffer,
    ldi: usize,
    y: &wgpu::Buffer,
    ldo: usize,
    out_base: usize,
    rows: usize,
    act: Act,
    path: FcPath,
    t: Tiling,
    scratch: &wgpu::Buffer,
) -> Vec<OpSpec> {
    let m = fc_maths(g.dims(), rows, ldi, ldo, out_base, act, path, t);
    match path {
        FcPath::Gemv => {
            let (w, b) = (g.w.clone(), g.bias.clone());
            m.into_iter()
                .map(|m| m.bind(vec![x.clone(), w.clone(), b.clone(), y.clone()]))
                .collect()
        }
        FcPath::Gemm => bind_gemm(m, g, dummy, x, y, scratch),
    }
}

/// A fully connected layer: `rows` rows of `x` (stride `ldi`, a multiple of 4) into `y`
/// (stride `ldo`, from element `out_base`): [`fc_math`] bound to its buffers.
#[allow(clippy::too_many_arguments)]
pub fn fc_op(
    g: &GpuGemm,
    dummy: &wgpu::Buffer,
    x: &wgpu::Buffer,
    ldi: usize,
    y: &wgpu::Buffer,
    ldo: usize,
    out_base: usize,
    rows: usize,
    act: Act,
    path: FcPath,
) -> OpSpec {
    let m = fc_math(g.dims(), rows, ldi, ldo, out_base, act, path);
    let (w, b) = (g.w.clone(), g.bias.clone());
    match path {
        FcPath::Gemv => m.bind(vec![x.clone(), w, b, y.clone()]),
        FcPath::Gemm => m.bind(vec![x.clone(), w, b, dummy.clone(), y.clone()]),
    }
}

/// Where a 3×3 s2 p1 max pool reads and writes (channels-last, vec4 over channels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PoolGeom {
    /// Images.
    pub batch: usize,
    /// Input rows.
    pub hi: usize,
    /// Input columns.
    pub wi: usize,
    /// Channels pooled (a multiple of 4).
    pub c: usize,
    /// Input pixel stride.
    pub ldi: usize,
    /// Output pixel stride.
    pub ldo: usize,
    /// First output channel written.
    pub co0: usize,
}

/// The max pool's maths: output side `(h − 1)/2 + 1`, one invocation per output vec4.
pub fn pool_math(g: &PoolGeom) -> OpMath {
    pool_math_for(g, super::tiling::TileSet::Standard)
}

/// [`pool_math`] with the tile set `tiles` (its workgroup size).
pub fn pool_math_for(g: &PoolGeom, tiles: super::tiling::TileSet) -> OpMath {
    assert!(
        g.c > 0
            && g.c.is_multiple_of(4)
            && g.ldi.is_multiple_of(4)
            && g.ldo.is_multiple_of(4)
            && g.co0.is_multiple_of(4)
            && g.c <= g.ldi
            && g.co0 + g.c <= g.ldo
            && g.batch > 0
            && g.hi > 0
            && g.wi > 0,
        "pool geometry {g:?}"
    );
    let (ho, wo) = ((g.hi - 1) / 2 + 1, (g.wi - 1) / 2 + 1);
    let total = g.batch * ho * wo * g.c / 4;
    let p = PoolParams {
        total: u(total),
        hi: u(g.hi),
        wi: u(g.wi),
        ho: u(ho),
        wo: u(wo),
        c4: u(g.c / 4),
        ldi4: u(g.ldi / 4),
        ldo4: u(g.ldo / 4),
        co4: u(g.co0 / 4),
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    };
    let groups = u(total.div_ceil(tiles.invocations() as usize)).max(1);
    let gx = groups.min(super::tiling::MAX_GROUPS_PER_DIM);
    OpMath {
        key: net_kernels::max_pool(tiles),
        params: bytemuck::bytes_of(&p).to_vec(),
        extents: vec![
            f32s(g.batch * g.hi * g.wi * g.ldi),
            f32s((g.batch * ho * wo - 1) * g.ldo + g.co0 + g.c),
        ],
        groups: [gx, groups.div_ceil(gx), 1],
    }
}

/// Max pool 3×3 s2 p1 of `c` channels (a multiple of 4) into channels `co0..` of `y`.
#[allow(clippy::too_many_arguments)]
pub fn max_pool_op(
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    batch: usize,
    hi: usize,
    wi: usize,
    c: usize,
    ldi: usize,
    ldo: usize,
    co0: usize,
) -> OpSpec {
    max_pool_op_for(
        x,
        y,
        &PoolGeom {
            batch,
            hi,
            wi,
            c,
            ldi,
            ldo,
            co0,
        },
        super::tiling::TileSet::Standard,
    )
}

/// [`max_pool_op`] with the tile set `tiles`.
pub fn max_pool_op_for(
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    g: &PoolGeom,
    tiles: super::tiling::TileSet,
) -> OpSpec {
    pool_math_for(g, tiles).bind(vec![x.clone(), y.clone()])
}

/// The softmax's maths: `rows` rows of `k` values at `base + r·stride`, one invocation a
/// row.
pub fn softmax_math(rows: usize, k: usize, base: usize, stride: usize) -> OpMath {
    assert!(
        rows > 0 && k > 0 && k <= stride,
        "softmax of {rows} × {k} (stride {stride})"
    );
    let p = SoftmaxParams {
        rows: u(rows),
        k: u(k),
        base: u(base),
        stride: u(stride),
    };
    OpMath {
        key: KernelKey::of(&net_kernels::SOFTMAX),
        params: bytemuck::bytes_of(&p).to_vec(),
        extents: vec![f32s(base + (rows - 1) * stride + k)],
        groups: [u(rows.div_ceil(64)), 1, 1],
    }
}

/// Softmax over `rows` rows of `k` values at `base + r·stride` of `v`, in place.
pub fn softmax_op(v: &wgpu::Buffer, rows: usize, k: usize, base: usize, stride: usize) -> OpSpec {
    softmax_math(rows, k, base, stride).bind(vec![v.clone()])
}

/// Where the x_f statistics read and write: `batch` patches of `pixels` pixels at pixel
/// stride `ld`, channels `0..seg0` then `seg1_off..` (`channels` in all), written at
/// `out_base` as `batch` rows of `2 · channels` (means, then standard deviations).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StatsGeom {
    /// Patches.
    pub batch: usize,
    /// Pixels per patch.
    pub pixels: usize,
    /// Pixel stride of the input.
    pub ld: usize,
    /// Channels taken from the start.
    pub seg0: usize,
    /// Where the rest start.
    pub seg1_off: usize,
    /// Channels of x_f.
    pub channels: usize,
    /// First output float.
    pub out_base: usize,
}

/// The statistics' maths: one invocation per (patch, channel).
pub fn stats_math(g: &StatsGeom) -> OpMath {
    assert!(
        g.batch > 0
            && g.pixels > 0
            && g.channels > 0
            && g.seg0 <= g.channels
            && g.seg0 <= g.ld
            && g.seg1_off + (g.channels - g.seg0) <= g.ld,
        "statistics geometry {g:?}"
    );
    let p = StatsParams {
        batch: u(g.batch),
        pixels: u(g.pixels),
        ld: u(g.ld),
        seg0: u(g.seg0),
        seg1_off: u(g.seg1_off),
        channels: u(g.channels),
        out_base: u(g.out_base),
        _pad: 0,
    };
    OpMath {
        key: KernelKey::of(&net_kernels::CHANNEL_STATS),
        params: bytemuck::bytes_of(&p).to_vec(),
        extents: vec![
            f32s(g.batch * g.pixels * g.ld),
            f32s(g.out_base + g.batch * 2 * g.channels),
        ],
        groups: [u((g.batch * g.channels).div_ceil(64)), 1, 1],
    }
}

/// Per-channel mean and std over `pixels` pixels of x_f, read in place from `x` (pixel
/// stride `ld`: channels `0..seg0` then `seg1_off..`), written at `out_base` of `y` as
/// `batch` rows of `2 · channels` (means, then standard deviations).
#[allow(clippy::too_many_arguments)]
pub fn channel_stats_op(
    x: &wgpu::Buffer,
    y: &wgpu::Buffer,
    batch: usize,
    pixels: usize,
    ld: usize,
    seg0: usize,
    seg1_off: usize,
    channels: usize,
    out_base: usize,
) -> OpSpec {
    stats_math(&StatsGeom {
        batch,
        pixels,
        ld,
        seg0,
        seg1_off,
        channels,
        out_base,
    })
    .bind(vec![x.clone(), y.clone()])
}

/// Writes every op's parameters into one uniform buffer (one aligned slot each) and builds
/// the bind groups. Returns the uniform buffer (keep it alive) and the dispatches.
pub fn build(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    pipes: &mut Pipelines,
    ops: Vec<OpSpec>,
) -> (wgpu::Buffer, Vec<Dispatch>) {
    let slot = uniform_slot(device);
    let mut bytes = vec![0u8; slot * ops.len().max(1)];
    for (i, op) in ops.iter().enumerate() {
        assert!(
            op.params.len() <= MAX_PARAMS,
            "{:?}: params over MAX_PARAMS",
            op.key
        );
        // The trusted modules run without bounds checks: a binding smaller than what the
        // kernel may touch is a host bug, caught here rather than as stray memory accesses.
        assert_eq!(op.bufs.len(), op.extents.len(), "{:?}: bindings", op.key);
        for (j, (b, &need)) in op.bufs.iter().zip(&op.extents).enumerate() {
            assert!(
                b.size() >= need,
                "{:?}: binding {} holds {} bytes, the kernel may touch {need}",
                op.key,
                j + 1,
                b.size()
            );
        }
        bytes[i * slot..i * slot + op.params.len()].copy_from_slice(&op.params);
    }
    let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("rsnet params"),
        size: bytes.len() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    queue.write_buffer(&uniforms, 0, &bytes);
    let dispatches = ops
        .into_iter()
        .enumerate()
        .map(|(i, op)| {
            let layout = pipes.get(device, op.key).get_bind_group_layout(0);
            let mut entries = vec![wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                    buffer: &uniforms,
                    offset: (i * slot) as u64,
                    size: std::num::NonZeroU64::new(op.params.len() as u64),
                }),
            }];
            for (j, b) in op.bufs.iter().enumerate() {
                entries.push(wgpu::BindGroupEntry {
                    binding: j as u32 + 1,
                    resource: b.as_entire_binding(),
                });
            }
            let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &layout,
                entries: &entries,
            });
            Dispatch {
                key: op.key,
                bind,
                groups: op.groups,
            }
        })
        .collect();
    (uniforms, dispatches)
}

/// Records `dispatches` into one compute pass.
pub fn record(
    device: &wgpu::Device,
    pipes: &mut Pipelines,
    pass: &mut wgpu::ComputePass<'_>,
    dispatches: &[Dispatch],
) {
    for d in dispatches {
        pass.set_pipeline(pipes.get(device, d.key));
        pass.set_bind_group(0, &d.bind, &[]);
        pass.dispatch_workgroups(d.groups[0], d.groups[1], d.groups[2]);
    }
}

/// Every kernel parameter block the shaders mirror (for the layout test).
#[cfg(test)]
pub(crate) fn host_layouts() -> Vec<(&'static str, Vec<(&'static str, usize, usize)>, usize)> {
    vec![
        host_layout!(
            "ConvParams",
            ConvParams {
                m_total,
                m_tiles,
                hw_out,
                wo,
                hi,
                wi,
                cin4,
                k_total,
                k_steps,
                ldi4,
                seg0_len4,
                seg0_off4,
                seg1_off4,
                kw,
                stride,
                pad,
                mode,
                n_out,
                n_pad4,
                ldo,
                co0,
                out_img_stride,
                out_base,
                act,
                n_tiles,
                steps_per_split,
                split_stride,
                _pad,
            }
        ),
        host_layout!(
            "SplitParams",
            SplitParams {
                total,
                n_out,
                splits,
                hw_out,
                ldo,
                co0,
                out_img_stride,
                out_base,
                act,
                _pad0,
                _pad1,
                _pad2,
            }
        ),
        host_layout!(
            "FcParams",
            FcParams {
                rows,
                k4,
                ldi4,
                n_out,
                n_pad4,
                ldo,
                out_base,
                act
            }
        ),
        host_layout!(
            "PoolParams",
            PoolParams {
                total,
                hi,
                wi,
                ho,
                wo,
                c4,
                ldi4,
                ldo4,
                co4,
                _pad0,
                _pad1,
                _pad2,
            }
        ),
        host_layout!(
            "SoftmaxParams",
            SoftmaxParams {
                rows,
                k,
                base,
                stride
            }
        ),
        host_layout!(
            "StatsParams",
            StatsParams {
                batch,
                pixels,
                ld,
                seg0,
                seg1_off,
                channels,
                out_base,
                _pad,
            }
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::super::tiling::{conv_tm, conv_tn, TileSet, WG};
    use super::*;

    fn stem_geom(batch: usize) -> ConvGeom {
        ConvGeom {
            batch,
            hi: 224,
            wi: 224,
            ldi: 4,
            seg0_len: 4,
            seg0_off: 0,
            seg1_off: 0,
            cin_pad: 4,
            kw: 7,
            stride: 2,
            pad: 3,
            ho: 112,
            wo: 112,
            ldo: 64,
            co0: 0,
            out_img_stride: 112 * 112 * 64,
            out_base: 0,
            mode: 0,
            act: Act::Relu,
        }
    }

    #[test]
    fn conv_math_of_the_224_stem_without_a_device() {
        // 7·7·4 = 196 reduction values (padded to the K tile), 64 output channels.
        let g = GemmDims {
            k: 196,
            k_pad: 196usize.next_multiple_of(TK),
            n: 64,
            n_pad: 64,
        };
        for batch in [1, 16] {
            let m = conv_math(g, &stem_geom(batch));
            assert!(m.key.is(&net_kernels::CONV), "{:?}", m.key);
            let tn = m.key.variant()[0];
            assert_eq!(tn, conv_tn(64, batch * 112 * 112));
            let p: ConvParams = bytemuck::pod_read_unaligned(&m.params);
            assert_eq!(p.m_total as usize, batch * 112 * 112);
            let m_tiles = (batch * 112 * 112).div_ceil(conv_tm(tn) as usize);
            assert_eq!(p.m_tiles as usize, m_tiles);
            assert_eq!(p.k_steps as usize, g.k_pad / TK);
            assert_eq!((p.cin4, p.ldi4, p.kw, p.stride, p.pad), (1, 1, 7, 2, 3));
            // Column tiles × the row tiles split over y and z, covering every tile once.
            assert_eq!(m.groups[0] as usize, 64usize.div_ceil(tn as usize));
            let (gy, gz) = (m.groups[1] as usize, m.groups[2] as usize);
            assert!(gy * gz >= m_tiles && gy <= super::super::tiling::MAX_GROUPS_PER_DIM as usize);
        }
    }

    #[test]
    fn conv_extents_cover_what_the_kernel_touches() {
        // The 224 stem at batch 2: x is 2·224²·4 floats, y 2·112²·64, w k_pad·n_pad.
        let g = GemmDims {
            k: 196,
            k_pad: 208,
            n: 64,
            n_pad: 128,
        };
        let m = conv_math(g, &stem_geom(2));
        assert_eq!(
            m.extents,
            vec![
                (2 * 224 * 224 * 4 * 4) as u64,
                (208 * 128 * 4) as u64,
                64 * 4,
                0, // no MODE_PRE: `pre` is never read
                (2 * 112 * 112 * 64 * 4) as u64,
            ]
        );
        // A dense layer's conv2 writing its 32 channels into slice 96.. of a 256-channel
        // block: the last write is the last pixel's channel 127.
        let c = ConvGeom {
            batch: 1,
            hi: 56,
            wi: 56,
            ldi: 128,
            seg0_len: 128,
            cin_pad: 128,
            kw: 3,
            pad: 1,
            ho: 56,
            wo: 56,
            stride: 1,
            ldo: 256,
            co0: 96,
            out_img_stride: 56 * 56 * 256,
            mode: MODE_PRE,
            ..stem_geom(1)
        };
        let g = GemmDims {
            k: 1152,
            k_pad: 1152,
            n: 32,
            n_pad: 128,
        };
        let m = conv_math(g, &c);
        assert_eq!(m.extents[3], 2 * 128 * 4);
        assert_eq!(m.extents[4], ((56 * 56 - 1) * 256 + 96 + 32) as u64 * 4);
    }

    #[test]
    fn a_split_conv_is_a_partial_gemm_and_a_reduction_into_the_real_output() {
        // Block 2's 3×3 conv at 224², batch 1, on a card wanting 264 workgroups: the 7
        // tiles split 15 ways (5 k steps each) into scratch, then the reduction writes the
        // 32 channels into slice 480.. of the 512-channel block.
        let c = ConvGeom {
            batch: 1,
            hi: 28,
            wi: 28,
            ldi: 128,
            seg0_len: 128,
            cin_pad: 128,
            kw: 3,
            pad: 1,
            ho: 28,
            wo: 28,
            stride: 1,
            ldo: 512,
            co0: 480,
            out_img_stride: 28 * 28 * 512,
            mode: 0,
            act: Act::None,
            ..stem_geom(1)
        };
        let g = GemmDims {
            k: 1152,
            k_pad: 1152,
            n: 32,
            n_pad: 128,
        };
        let t = Tiling {
            set: TileSet::Standard,
            target_workgroups: 264,
        };
        let v = conv_maths(g, &c, t);
        assert_eq!(v.len(), 2);
        let p: ConvParams = bytemuck::pod_read_unaligned(&v[0].params);
        assert_eq!(p.mode, MODE_PARTIAL);
        assert_eq!((p.n_tiles, p.steps_per_split, p.k_steps), (1, 5, 72));
        assert_eq!(
            (p.ldo, p.co0, p.out_base, p.split_stride),
            (32, 0, 0, 784 * 32)
        );
        assert_eq!(v[0].groups, [15, 7, 1]);
        assert_eq!(v[0].extents[4], 15 * 784 * 32 * 4);
        assert!(v[0].extents[4] as usize <= 4 * super::super::tiling::splitk_scratch_floats(t));
        assert_eq!(v[1].key, KernelKey::of(&net_kernels::SPLITK_REDUCE));
        let r: SplitParams = bytemuck::pod_read_unaligned(&v[1].params);
        assert_eq!(
            (r.total, r.n_out, r.splits, r.ldo, r.co0),
            (784 * 32, 32, 15, 512, 480)
        );
        assert_eq!(v[1].extents[2], ((783 * 512 + 480 + 32) * 4) as u64);
        assert_eq!(v[1].groups, [392, 1, 1]);
        // Unsplit (the default tiling): one op, the epilogue fused, the same grid as before.
        let one = conv_maths(g, &c, Tiling::default());
        assert_eq!(one.len(), 1);
        assert_eq!(one[0], conv_math(g, &c));
        let p: ConvParams = bytemuck::pod_read_unaligned(&one[0].params);
        assert_eq!(
            (p.mode, p.n_tiles, p.steps_per_split, p.split_stride),
            (0, 1, 72, 0)
        );
        assert_eq!(one[0].groups, [1, 7, 1]);
        // Small tiles: half the rows a tile, twice the row tiles.
        let small = conv_maths(
            g,
            &c,
            Tiling {
                set: TileSet::Small,
                target_workgroups: 1,
            },
        );
        assert_eq!(small[0].key, net_kernels::conv(32, TileSet::Small));
        assert_eq!(small[0].groups, [1, 13, 1]);
    }

    #[test]
    #[should_panic(expected = "segments outside the pixel stride")]
    fn conv_math_rejects_channels_past_the_pixel_stride() {
        let g = GemmDims {
            k: 1152,
            k_pad: 1152,
            n: 32,
            n_pad: 128,
        };
        conv_math(
            g,
            &ConvGeom {
                seg0_len: 64,
                seg1_off: 100, // 100 + (128 − 64) > 128
                cin_pad: 128,
                ldi: 128,
                ..stem_geom(1)
            },
        );
    }

    #[test]
    fn gemv_and_fc_maths_without_a_device() {
        // fc2 at batch 3: 1550 → 1550, rows of 1552 floats, written at 0.
        let g = GemmDims {
            k: 1550,
            k_pad: 1552,
            n: 1550,
            n_pad: 1664,
        };
        let m = gemv_math(g, 3, 1552, 1552, 0, Act::Relu);
        let ct = gemv_ct(1550);
        assert_eq!(m.key, net_kernels::gemv(ct, TileSet::Standard));
        assert_eq!(m.groups, [1550usize.div_ceil(4 * ct as usize) as u32, 1, 1]);
        let p: FcParams = bytemuck::pod_read_unaligned(&m.params);
        assert_eq!((p.rows, p.k4, p.ldi4, p.n_pad4), (3, 388, 388, 416));
        assert_eq!(
            m.extents,
            vec![
                ((2 * 1552 + 1552) * 4) as u64,
                (1552 * 1664 * 4) as u64,
                1550 * 4,
                ((2 * 1552 + 1550) * 4) as u64,
            ]
        );
        // The same layer at batch 16 is a GEMM: five bindings (a dummy `pre`), one row of
        // 1×1 "pixels" per patch.
        let m = fc_math(g, 16, 1552, 1552, 10, Act::Relu, FcPath::Gemm);
        assert!(m.key.is(&net_kernels::CONV));
        assert_eq!(m.extents.len(), 5);
        assert_eq!(m.extents[4], ((10 + 15 * 1552 + 1550) * 4) as u64);
        assert_eq!(fc_path(4), FcPath::Gemv);
        assert_eq!(fc_path(5), FcPath::Gemm);
    }

    #[test]
    #[should_panic(expected = "GEMV rows")]
    fn gemv_refuses_more_rows_than_its_accumulators() {
        let g = GemmDims {
            k: 8,
            k_pad: 16,
            n: 8,
            n_pad: 128,
        };
        gemv_math(g, 5, 8, 8, 0, Act::None);
    }

    #[test]
    fn pool_softmax_and_stats_maths_without_a_device() {
        // The 224 stem's pool: 112² × 64 channels into slice 0.. of block 1 (256 channels).
        let m = pool_math(&PoolGeom {
            batch: 2,
            hi: 112,
            wi: 112,
            c: 64,
            ldi: 64,
            ldo: 256,
            co0: 0,
        });
        let p: PoolParams = bytemuck::pod_read_unaligned(&m.params);
        assert_eq!((p.ho, p.wo, p.c4, p.ldo4), (56, 56, 16, 64));
        assert_eq!(p.total as usize, 2 * 56 * 56 * 16);
        assert!((m.groups[0] * m.groups[1]) as usize * WG as usize >= p.total as usize);
        assert_eq!(m.extents[0], (2 * 112 * 112 * 64 * 4) as u64);
        assert_eq!(m.extents[1], ((2 * 56 * 56 - 1) * 256 + 64) as u64 * 4);
        // Odd sides round up: 7 → 4.
        let m = pool_math(&PoolGeom {
            batch: 1,
            hi: 7,
            wi: 5,
            c: 4,
            ldi: 4,
            ldo: 4,
            co0: 0,
        });
        let p: PoolParams = bytemuck::pod_read_unaligned(&m.params);
        assert_eq!((p.ho, p.wo), (4, 3));

        let m = softmax_math(130, 5, 1552 * 130, 5);
        assert_eq!(m.groups, [3, 1, 1]);
        assert_eq!(m.extents, vec![((1552 * 130 + 129 * 5 + 5) * 4) as u64]);

        // x_f at 224: 28² pixels of the 512-channel block 2, channels 0..128 and 480..512.
        let m = stats_math(&StatsGeom {
            batch: 3,
            pixels: 784,
            ld: 512,
            seg0: 128,
            seg1_off: 480,
            channels: 160,
            out_base: 100,
        });
        assert_eq!(m.groups, [(3 * 160usize).div_ceil(64) as u32, 1, 1]);
        assert_eq!(
            m.extents,
            vec![(3 * 784 * 512 * 4) as u64, ((100 + 3 * 320) * 4) as u64]
        );
    }

    #[test]
    #[should_panic(expected = "statistics geometry")]
    fn stats_refuse_channels_past_the_pixel_stride() {
        stats_math(&StatsGeom {
            batch: 1,
            pixels: 4,
            ld: 500,
            seg0: 128,
            seg1_off: 480,
            channels: 160,
            out_base: 0,
        });
    }

    #[test]
    #[should_panic(expected = "whole vec4s")]
    fn conv_math_rejects_inputs_not_in_vec4s() {
        let g = GemmDims {
            k: 27,
            k_pad: 27usize.next_multiple_of(TK),
            n: 64,
            n_pad: 64,
        };
        conv_math(
            g,
            &ConvGeom {
                ldi: 3,
                ..stem_geom(1)
            },
        );
    }
}
