//! The bf16 GEMM: the driver both bf16 kernels share and the AVX-512 BF16 micro-kernel.
//!
//! It computes what [`super::gemm::gemm`] computes — `C = act(A·B + bias)` over the same
//! row sources and segments — with bf16 products and f32 sums. B is packed once at load in
//! the VNNI layout both kernels read: column panels of 16, each `kp/2` rows of 16 column
//! pairs `(B[2q][j], B[2q+1][j])`, k zero-padded to `kp`, a multiple of 32 (one AMX step),
//! and an even number of panels (kernels work on 32 columns).
//!
//! A comes in bf16 one of two ways ([`Rows16`]): made per chunk of rows into a thread-local
//! buffer of `rows × kp` by the layer (the dense 1×1 convs' BN+ReLU rounded as it is
//! computed, the stem's im2col; [`gemm`] gathers and rounds f32 rows this way for the
//! other layers), or read in place by the tiles from a bf16 activation buffer at one offset
//! per k-step of 32: the dense 3×3 convs' taps are shifted windows of the zero-bordered bf16
//! bottleneck, so they need no im2col. The epilogue (bias, ReLU) is f32 and writes each row
//! through the caller's `out(r)` in f32 or rounded to bf16 ([`Out16`]).
//!
//! What bounds the AMX kernel here: on the development VM one `tileloadd` (1 KiB) costs
//! about 1.6 `tdpbf16ps` (16×16×32), so the 2×2 block (two A and two B tiles feeding four
//! accumulators, the most reuse eight tile registers allow) is bound by its four loads per
//! four multiplies, at about half the multiply peak; a 64×16 block (four A tiles per B
//! tile) measured slower. The rest is the memory traffic of the f32 activations the
//! BN+ReLU reads.

use super::gemm::{ASource, PackedB, Seg, ROW_SLACK};
use super::precision::Bf16Kernel;
use std::cell::RefCell;

/// k per AMX step; packed k is padded to it.
pub const K_STEP: usize = 32;
/// Columns per packed panel.
pub const PANEL: usize = 16;
/// Rows of the AVX-512 BF16 register tile (28 accumulators, like the f32 kernel).
const AVX_MR: usize = 14;

/// Weights in bf16 for one of the bf16 kernels (see the module docs for the layout).
#[derive(Clone, Debug)]
pub struct PackedBf16 {
    /// Reduction length.
    pub k: usize,
    /// Output columns.
    pub n: usize,
    /// k padded to [`K_STEP`].
    kp: usize,
    /// Panels of [`PANEL`] columns (even).
    panels: usize,
    data: Vec<u16>,
    bias: Vec<f32>,
    kernel: Bf16Kernel,
    /// The depth the profile counts (the useful multiply-adds): `k`, not the `parts() × k`
    /// the kernels run for a split layer.
    useful_k: usize,
    /// How A and B are split into bf16 parts (see [`Split`]).
    split: Split,
}

/// How a layer's f32 operands become bf16. Each part is one more bf16 product over k, so
/// the layer costs `parts()` times its plain bf16 multiplies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// `x·W`, both rounded to bf16.
    Plain,
    /// `[x_hi | x_lo]` against `[W; W]`: the activations exact to about 2⁻¹⁶, W rounded.
    Act,
    /// `[x | x]` against `[W_hi; W_lo]`: the weights exact to about 2⁻¹⁶, x rounded.
    Weights,
    /// `[x_hi | x_lo | x_hi]` against `[W_hi; W_hi; W_lo]`: within about 2⁻¹⁶ of f32's
    /// product (the dropped `x_lo·W_lo` and the low parts' rounding).
    Full,
}

impl Split {
    /// bf16 products per multiply-add.
    pub fn parts(self) -> usize {
        match self {
            Split::Plain => 1,
            Split::Act | Split::Weights => 2,
            Split::Full => 3,
        }
    }

    /// Which half of a split value part `p` of A (`true`: the low part) and of B uses.
    pub(crate) fn lo(self, p: usize) -> (bool, bool) {
        match self {
            Split::Plain => (false, false),
            Split::Act => (p == 1, false),
            Split::Weights => (false, p == 1),
            Split::Full => (p == 1, p == 2),
        }
    }
}

/// f32 → bf16, round to nearest even (inputs are finite).
pub fn to_bf16(x: f32) -> u16 {
    half::bf16::from_f32(x).to_bits()
}

/// bf16 → f32 (exact).
pub fn from_bf16(h: u16) -> f32 {
    f32::from_bits((h as u32) << 16)
}

impl PackedBf16 {
    /// Rounds `b`'s weights to bf16 for `kernel` (the bias stays f32).
    #[allow(clippy::needless_range_loop)]
    pub fn new(b: &PackedB, kernel: Bf16Kernel) -> PackedBf16 {
        PackedBf16::new_split(b, kernel, Split::Plain)
    }

    /// `b`'s weights in bf16 parts for `split`: k runs over the parts, each `k` long, in
    /// the order [`gemm`] (and the stem) lay out A's parts.
    #[allow(clippy::needless_range_loop)]
    pub fn new_split(b: &PackedB, kernel: Bf16Kernel, split: Split) -> PackedBf16 {
        let parts = split.parts();
        let (k, n) = (b.k, b.n);
        let kp = (parts * k).div_ceil(K_STEP) * K_STEP;
        let panels = n.div_ceil(2 * PANEL) * 2;
        let mut data = vec![0u16; panels * kp * PANEL];
        let mut bias = vec![0.0f32; panels * PANEL];
        for j in 0..n {
            let (p, col) = (j / PANEL, j % PANEL);
            let panel = &mut data[p * kp * PANEL..(p + 1) * kp * PANEL];
            for kk in 0..k {
                let w = b.at(kk, j);
                let hi = to_bf16(w);
                for part in 0..parts {
                    let v = if split.lo(part).1 {
                        to_bf16(w - from_bf16(hi))
                    } else {
                        hi
                    };
                    let q = part * k + kk;
                    panel[(q / 2) * 2 * PANEL + col * 2 + (q & 1)] = v;
                }
            }
            bias[j] = b.bias_at(j);
        }
        PackedBf16 {
            k,
            n,
            kp,
            panels,
            data,
            bias,
            kernel,
            useful_k: k,
            split,
        }
    }

    /// Bytes of packed weights and biases.
    pub fn bytes(&self) -> usize {
        self.data.len() * 2 + self.bias.len() * 4
    }

    /// The kernel these weights run on.
    pub fn kernel(&self) -> Bf16Kernel {
        self.kernel
    }

    /// How A's rows are split (see [`Split`]).
    pub(crate) fn split(&self) -> Split {
        self.split
    }

    /// k padded to [`K_STEP`]: the row length of A in the kernels.
    pub(crate) fn kp(&self) -> usize {
        self.kp
    }

    fn panel(&self, p: usize) -> *const u16 {
        self.data[p * self.kp * PANEL..].as_ptr()
    }
}

thread_local! {
    /// f32 rows made by an f32 `fill` ([`gemm`]).
    static F32_ROWS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// The bf16 rows the kernels read, when A is made per chunk.
    static BF16_ROWS: RefCell<Vec<u16>> = const { RefCell::new(Vec::new()) };
}

/// Where the bf16 kernels' A rows come from.
pub(crate) enum Rows16<'a> {
    /// bf16 rows already in memory, read by the tiles in place: k-step `s` of row r is the
    /// 32 values at `data[r·lda + koffs[s]]` (a 3×3 convolution's taps are shifted windows
    /// of one zero-bordered activation buffer, so there is no im2col). Tiles read whole row
    /// tiles (up to 31 rows past `m`); the buffer must hold them.
    InPlace {
        /// The rows.
        data: &'a [u16],
        /// Row stride (bf16 values).
        lda: usize,
        /// Offset of each k-step of 32 within a row, in B's k order.
        koffs: &'a [usize],
    },
    /// Rows made per chunk: `fill(row0, rows, dst)` writes rows `row0..row0+rows`, each all
    /// of `kp` values (k zero-padded), at a stride of `kp` into `dst`.
    Fill(&'a (dyn Fn(usize, usize, &mut [u16]) + Sync)),
}

/// Where the bf16 kernels' output rows go: `out(r)` (null drops row r), f32 or rounded to
/// bf16 (the input of a later bf16 layer, e.g. the dense layers' bottleneck).
pub(crate) enum Out16<'a> {
    /// `n` f32 per row.
    F32(&'a (dyn Fn(usize) -> *mut f32 + Sync)),
    /// `n` bf16 per row.
    Bf16(&'a (dyn Fn(usize) -> *mut u16 + Sync)),
}

impl Out16<'_> {
    fn kept(&self, r: usize) -> bool {
        match self {
            Out16::F32(f) => !f(r).is_null(),
            Out16::Bf16(f) => !f(r).is_null(),
        }
    }
}

/// [`super::gemm::gemm`] in bf16 (same contract): the f32 rows (in place, or made by the
/// layer's f32 `fill`) are gathered segment by segment and rounded to bf16 per chunk.
///
/// # Safety
/// `out` must return pointers valid for `n` writes, distinct rows never overlapping.
pub(crate) unsafe fn gemm(
    m: usize,
    segs: &[Seg],
    a: ASource<'_>,
    b: &PackedBf16,
    relu: bool,
    out: &(dyn Fn(usize) -> *mut f32 + Sync),
) {
    if let ASource::InPlace { data, lda } = &a {
        let need =
            m.saturating_sub(1) * lda + segs.iter().map(|s| s.off + s.len).max().unwrap_or(0);
        assert!(
            data.len() >= need,
            "A buffer too short: {} < {need}",
            data.len()
        );
    }
    let (kp, split) = (b.kp, b.split);
    let pack = |row0: usize, rows: usize, dst: &mut [u16]| match &a {
        ASource::InPlace { data, lda } => pack_rows(
            data.as_ptr().add(row0 * lda),
            *lda,
            rows,
            segs,
            split,
            kp,
            dst,
        ),
        ASource::Fill { lda, fill } => F32_ROWS.with(|s| {
            let mut f32s = s.borrow_mut();
            let need = (rows + ROW_SLACK) * lda;
            if f32s.len() < need {
                f32s.resize(need, 0.0);
            }
            fill(row0, rows, &mut f32s[..need]);
            pack_rows(f32s.as_ptr(), *lda, rows, segs, split, kp, dst);
        }),
    };
    gemm16(m, Rows16::Fill(&pack), b, relu, Out16::F32(out));
}

/// `C = act(A·B + bias)` for rows `0..m` on `b`'s kernel, A in bf16 ([`Rows16`]), f32 sums
/// and epilogue, rows written through `out`.
///
/// # Safety
/// `out` must return pointers valid for `n` writes, distinct rows never overlapping.
pub(crate) unsafe fn gemm16(m: usize, a: Rows16<'_>, b: &PackedBf16, relu: bool, out: Out16<'_>) {
    assert!(
        b.kernel.available(),
        "bf16 kernel {} not available on this CPU",
        b.kernel.name()
    );
    super::profile::count_gemm(m, b.n, b.useful_k, &|r| out.kept(r));
    // Chunks of 64 rows (two AMX row tiles): 128 and 256 measured the same on one thread
    // (bf16 GEMM shapes of the network, 2026-12-15), and more chunks balance two threads.
    let (row_tile, chunk_rows) = match b.kernel {
        Bf16Kernel::Amx => (32, 64),
        Bf16Kernel::Avx512Bf16 => (AVX_MR, 4 * AVX_MR),
    };
    let kp = b.kp;
    let contiguous: Vec<usize> = (0..kp / K_STEP).map(|s| s * K_STEP).collect();
    if let Rows16::InPlace { data, lda, koffs } = &a {
        assert_eq!(koffs.len() * K_STEP, kp, "k-steps do not match the weights");
        let need = (m.div_ceil(row_tile) * row_tile).saturating_sub(1) * lda
            + koffs.iter().max().map_or(0, |o| o + K_STEP);
        assert!(
            data.len() >= need,
            "bf16 A buffer too short: {} < {need}",
            data.len()
        );
    }
    let chunks = m.div_ceil(chunk_rows);
    let pairs = b.panels / 2;
    let threads = super::gemm::work_threads();
    // Few rows (FC layers, tiny images): also split the columns so every thread has work.
    let groups = if threads == 1 || chunks >= 4 * threads {
        1
    } else {
        pairs.min(4 * threads).max(1)
    };
    let per_group = pairs.div_ceil(groups);
    super::gemm::for_each_work(chunks * groups, |w| {
        let (c, g) = (w / groups, w % groups);
        let row0 = c * chunk_rows;
        let rows = chunk_rows.min(m - row0);
        let rows_pad = rows.div_ceil(row_tile) * row_tile;
        let run = |ap: *const u16, lda: usize, koffs: &[usize]| {
            let mut cbuf = [0.0f32; 32 * 2 * PANEL];
            if b.kernel == Bf16Kernel::Amx {
                super::gemm_amx::begin();
            }
            for t in (0..rows_pad).step_by(row_tile) {
                let at = ap.add(t * lda);
                // Each row's destination once per row tile, not once per column panel pair
                // (`out` divides by the image width; that cost as much as the multiplies).
                let live = row_tile.min(rows.saturating_sub(t));
                let mut dst = [std::ptr::null_mut::<u8>(); 32];
                for (i, d) in dst.iter_mut().enumerate().take(live) {
                    *d = match &out {
                        Out16::F32(f) => f(row0 + t + i) as *mut u8,
                        Out16::Bf16(f) => f(row0 + t + i) as *mut u8,
                    };
                }
                for pp in g * per_group..((g + 1) * per_group).min(pairs) {
                    let (b0, b1) = (b.panel(2 * pp), b.panel(2 * pp + 1));
                    let ncols = (2 * PANEL).min(b.n - pp * 2 * PANEL);
                    let bias = &b.bias[pp * 2 * PANEL..];
                    let cp = cbuf.as_mut_ptr();
                    match b.kernel {
                        Bf16Kernel::Amx => super::gemm_amx::block(at, lda, koffs, b0, b1, cp),
                        Bf16Kernel::Avx512Bf16 => avx::tile(at, lda, koffs, b0, b1, cp),
                    }
                    let col0 = pp * 2 * PANEL;
                    for (i, &d) in dst.iter().enumerate().take(live) {
                        if d.is_null() {
                            continue;
                        }
                        let ci = &cbuf[i * 2 * PANEL..];
                        match &out {
                            Out16::F32(_) => {
                                avx::epilogue(ci, bias, relu, (d as *mut f32).add(col0), ncols)
                            }
                            Out16::Bf16(_) => {
                                avx::epilogue_bf16(ci, bias, relu, (d as *mut u16).add(col0), ncols)
                            }
                        }
                    }
                }
            }
            if b.kernel == Bf16Kernel::Amx {
                super::gemm_amx::end();
            }
        };
        match &a {
            Rows16::InPlace { data, lda, koffs } => run(data.as_ptr().add(row0 * lda), *lda, koffs),
            Rows16::Fill(fill) => BF16_ROWS.with(|s| {
                let mut packed = s.borrow_mut();
                if packed.len() < rows_pad * kp {
                    packed.resize(rows_pad * kp, 0);
                }
                fill(row0, rows, &mut packed[..rows * kp]);
                // Rows past m are zero (finite), so the tiles that read them stay finite.
                packed[rows * kp..rows_pad * kp].fill(0);
                run(packed.as_ptr(), kp, &contiguous);
            }),
        }
    });
}

/// Gathers rows `0..rows` of A (row r at `src + r·lda`, segments in order) into bf16 rows
/// of `kp` in `dst`, in the parts of `split`, zero-padded in k.
unsafe fn pack_rows(
    src: *const f32,
    lda: usize,
    rows: usize,
    segs: &[Seg],
    split: Split,
    kp: usize,
    dst: &mut [u16],
) {
    let k: usize = segs.iter().map(|s| s.len).sum();
    let parts = split.parts();
    for r in 0..rows {
        let d = dst[r * kp..(r + 1) * kp].as_mut_ptr();
        let mut kk = 0;
        for s in segs {
            let x = src.add(r * lda + s.off);
            match split {
                Split::Plain | Split::Weights => avx::convert(x, s.len, d.add(kk)),
                // Part 1 is the low half (see `Split::lo`).
                Split::Act | Split::Full => avx::split(x, s.len, d.add(kk), d.add(k + kk)),
            }
            kk += s.len;
        }
        // The parts that repeat the high half.
        for p in 1..parts {
            if !split.lo(p).0 {
                std::ptr::copy_nonoverlapping(d, d.add(p * k), k);
            }
        }
        std::ptr::write_bytes(d.add(parts * k), 0, kp - parts * k);
    }
}

/// `dst[c] = bf16(max(src[c]·scale[c] + shift[c], 0))` for `c < src.len()`, then zeros to
/// the end of `dst`: a BatchNorm+ReLU pre-activation rounded once, for the bf16 kernels.
pub(crate) fn affine_relu_bf16(src: &[f32], scale: &[f32], shift: &[f32], dst: &mut [u16]) {
    let n = src.len();
    assert!(scale.len() >= n && shift.len() >= n && dst.len() >= n);
    // SAFETY: the bf16 kernels only run where AVX-512 BF16 exists; lengths checked above.
    unsafe {
        avx::affine_relu_bf16(
            src.as_ptr(),
            scale.as_ptr(),
            shift.as_ptr(),
            n,
            dst.as_mut_ptr(),
        )
    };
    dst[n..].fill(0);
}

/// Rounds `src` to bf16 into `hi` and the remainder `src − hi` to bf16 into `lo`: `hi + lo`
/// carries 16 of f32's 24 mantissa bits, so `hi·b_hi + lo·b_hi + hi·b_lo` is a product
/// within about 2⁻¹⁶ of f32's (the stem's parts, see [`Split`]).
pub(crate) fn split_bf16(src: &[f32], hi: &mut [u16], lo: &mut [u16]) {
    let n = src.len();
    assert!(hi.len() >= n && lo.len() >= n);
    // SAFETY: the bf16 kernels only run where AVX-512 BF16 exists; lengths checked above.
    unsafe { avx::split(src.as_ptr(), n, hi.as_mut_ptr(), lo.as_mut_ptr()) };
}

/// Stand-ins where there is no x86-64: never called ([`Bf16Kernel::available`] is false).
#[cfg(not(target_arch = "x86_64"))]
mod avx {
    pub unsafe fn convert(_: *const f32, _: usize, _: *mut u16) {
        unreachable!("no bf16 kernel off x86-64")
    }
    pub unsafe fn epilogue(_: &[f32], _: &[f32], _: bool, _: *mut f32, _: usize) {
        unreachable!("no bf16 kernel off x86-64")
    }
    pub unsafe fn epilogue_bf16(_: &[f32], _: &[f32], _: bool, _: *mut u16, _: usize) {
        unreachable!("no bf16 kernel off x86-64")
    }
    pub unsafe fn affine_relu_bf16(
        _: *const f32,
        _: *const f32,
        _: *const f32,
        _: usize,
        _: *mut u16,
    ) {
        unreachable!("no bf16 kernel off x86-64")
    }
    pub unsafe fn split(_: *const f32, _: usize, _: *mut u16, _: *mut u16) {
        unreachable!("no bf16 kernel off x86-64")
    }
    pub unsafe fn tile(
        _: *const u16,
        _: usize,
        _: &[usize],
        _: *const u16,
        _: *const u16,
        _: *mut f32,
    ) {
        unreachable!("no bf16 kernel off x86-64")
    }
}

#[cfg(target_arch = "x86_64")]
mod avx {
    use super::PANEL;
    use std::arch::x86_64::*;

    /// Rounds `len` f32 to bf16 (nearest even).
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub unsafe fn convert(src: *const f32, len: usize, dst: *mut u16) {
        let mut i = 0;
        while i + 16 <= len {
            let h = _mm512_cvtneps_pbh(_mm512_loadu_ps(src.add(i)));
            _mm256_storeu_si256(
                dst.add(i) as *mut __m256i,
                std::mem::transmute::<__m256bh, __m256i>(h),
            );
            i += 16;
        }
        if i < len {
            let mask: __mmask16 = ((1u32 << (len - i)) - 1) as u16;
            let h = _mm512_cvtneps_pbh(_mm512_maskz_loadu_ps(mask, src.add(i)));
            _mm256_mask_storeu_epi16(
                dst.add(i) as *mut i16,
                mask,
                std::mem::transmute::<__m256bh, __m256i>(h),
            );
        }
    }

    /// `dst[j] = act(c[j] + bias[j])` for `j < ncols` (≤ 32).
    #[target_feature(enable = "avx512f")]
    pub unsafe fn epilogue(c: &[f32], bias: &[f32], relu: bool, dst: *mut f32, ncols: usize) {
        let zero = _mm512_setzero_ps();
        for h in 0..2 {
            let cols = ncols.saturating_sub(h * PANEL).min(PANEL);
            if cols == 0 {
                break;
            }
            let mask: __mmask16 = if cols == 16 {
                0xffff
            } else {
                ((1u32 << cols) - 1) as u16
            };
            let mut v = _mm512_add_ps(
                _mm512_loadu_ps(c.as_ptr().add(h * PANEL)),
                _mm512_loadu_ps(bias.as_ptr().add(h * PANEL)),
            );
            if relu {
                v = _mm512_max_ps(v, zero);
            }
            _mm512_mask_storeu_ps(dst.add(h * PANEL), mask, v);
        }
    }

    /// `dst[j] = bf16(act(c[j] + bias[j]))` for `j < ncols` (≤ 32).
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn epilogue_bf16(c: &[f32], bias: &[f32], relu: bool, dst: *mut u16, ncols: usize) {
        let zero = _mm512_setzero_ps();
        let mut v0 = _mm512_add_ps(_mm512_loadu_ps(c.as_ptr()), _mm512_loadu_ps(bias.as_ptr()));
        let mut v1 = _mm512_add_ps(
            _mm512_loadu_ps(c.as_ptr().add(PANEL)),
            _mm512_loadu_ps(bias.as_ptr().add(PANEL)),
        );
        if relu {
            v0 = _mm512_max_ps(v0, zero);
            v1 = _mm512_max_ps(v1, zero);
        }
        // The second operand goes to the low half.
        let h: __m512i = std::mem::transmute(_mm512_cvtne2ps_pbh(v1, v0));
        let mask: __mmask32 = if ncols >= 32 {
            u32::MAX
        } else {
            (1u32 << ncols) - 1
        };
        _mm512_mask_storeu_epi16(dst as *mut i16, mask, h);
    }

    /// `hi[i] = bf16(src[i])`, `lo[i] = bf16(src[i] − hi[i])` for `i < n`.
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512bf16")]
    pub unsafe fn split(src: *const f32, n: usize, hi: *mut u16, lo: *mut u16) {
        let mut i = 0;
        while i < n {
            let len = (n - i).min(16);
            let mask: __mmask16 = if len == 16 {
                0xffff
            } else {
                ((1u32 << len) - 1) as u16
            };
            let x = _mm512_maskz_loadu_ps(mask, src.add(i));
            let h: __m256i = std::mem::transmute(_mm512_cvtneps_pbh(x));
            // bf16 → f32 is a 16-bit shift left.
            let hf = _mm512_castsi512_ps(_mm512_slli_epi32(_mm512_cvtepu16_epi32(h), 16));
            let l: __m256i = std::mem::transmute(_mm512_cvtneps_pbh(_mm512_sub_ps(x, hf)));
            _mm256_mask_storeu_epi16(hi.add(i) as *mut i16, mask, h);
            _mm256_mask_storeu_epi16(lo.add(i) as *mut i16, mask, l);
            i += len;
        }
    }

    /// `dst[c] = bf16(max(src[c]·scale[c] + shift[c], 0))` for `c < n`.
    #[target_feature(enable = "avx512f,avx512bw,avx512bf16")]
    pub unsafe fn affine_relu_bf16(
        src: *const f32,
        scale: *const f32,
        shift: *const f32,
        n: usize,
        dst: *mut u16,
    ) {
        let zero = _mm512_setzero_ps();
        let act = |c: usize, mask: __mmask16| {
            _mm512_max_ps(
                _mm512_fmadd_ps(
                    _mm512_maskz_loadu_ps(mask, src.add(c)),
                    _mm512_maskz_loadu_ps(mask, scale.add(c)),
                    _mm512_maskz_loadu_ps(mask, shift.add(c)),
                ),
                zero,
            )
        };
        let mut c = 0;
        while c + 32 <= n {
            let h = _mm512_cvtne2ps_pbh(act(c + 16, 0xffff), act(c, 0xffff));
            _mm512_storeu_si512(
                dst.add(c) as *mut _,
                std::mem::transmute::<__m512bh, __m512i>(h),
            );
            c += 32;
        }
        while c < n {
            let len = (n - c).min(16);
            let mask: __mmask16 = ((1u32 << len) - 1) as u16;
            let h = _mm512_cvtneps_pbh(act(c, mask));
            _mm256_mask_storeu_epi16(
                dst.add(c) as *mut i16,
                mask,
                std::mem::transmute::<__m256bh, __m256i>(h),
            );
            c += len;
        }
    }

    /// `C[14×32] = Σ_s A_s · [B0 B1]_s` with `vdpbf16ps` over the k-steps of `koffs` (as
    /// [`super::super::gemm_amx::block`]: row i's step s at `a + i·lda + koffs[s]`), B panels
    /// in the VNNI layout, C rows of 32 f32.
    #[target_feature(enable = "avx512f,avx512bf16")]
    pub unsafe fn tile(
        a: *const u16,
        lda: usize,
        koffs: &[usize],
        b0: *const u16,
        b1: *const u16,
        c: *mut f32,
    ) {
        const MR: usize = super::AVX_MR;
        let mut acc0 = [_mm512_setzero_ps(); MR];
        let mut acc1 = [_mm512_setzero_ps(); MR];
        for (s, &off) in koffs.iter().enumerate() {
            for q in 0..super::K_STEP / 2 {
                let bq = s * super::K_STEP / 2 + q;
                let vb0: __m512bh =
                    std::mem::transmute(_mm512_loadu_si512(b0.add(bq * 2 * PANEL) as *const _));
                let vb1: __m512bh =
                    std::mem::transmute(_mm512_loadu_si512(b1.add(bq * 2 * PANEL) as *const _));
                for i in 0..MR {
                    let pair = (a.add(i * lda + off + 2 * q) as *const i32).read_unaligned();
                    let va: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                    acc0[i] = _mm512_dpbf16_ps(acc0[i], va, vb0);
                    acc1[i] = _mm512_dpbf16_ps(acc1[i], va, vb1);
                }
            }
        }
        for i in 0..MR {
            _mm512_storeu_ps(c.add(i * 2 * PANEL), acc0[i]);
            _mm512_storeu_ps(c.add(i * 2 * PANEL + PANEL), acc1[i]);
        }
    }
}

#[cfg(test)]
#[path = "gemm_bf16_tests.rs"]
mod tests;
