//! The bf16 GEMM: the driver both bf16 kernels share and the AVX-512 BF16 micro-kernel.
//!
//! It computes what [`super::gemm::gemm`] computes — `C = act(A·B + bias)` over the same
//! row sources and segments — with bf16 products and f32 sums. B is packed once at load in
//! the VNNI layout both kernels read: column panels of 16, each `kp/2` rows of 16 column
//! pairs `(B[2q][j], B[2q+1][j])`, k zero-padded to `kp`, a multiple of 32 (one AMX step),
//! and an even number of panels (kernels work on 32 columns).
//!
//! A is produced per chunk of rows: the f32 rows (in place, or made by the layer's `fill`)
//! are gathered segment by segment and rounded to bf16 into a thread-local buffer of
//! `rows × kp`, zero-padded in k and to whole row tiles. That gather is also the im2col of
//! the 3×3 convolutions, which the f32 kernel reads in place. The epilogue (bias, ReLU) is
//! f32, written through the caller's `out(r)` exactly as the f32 path does.

use super::gemm::{ASource, PackedB, Seg, ROW_SLACK};
use super::precision::Bf16Kernel;
use rayon::prelude::*;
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
        let (k, n) = (b.k, b.n);
        let kp = k.div_ceil(K_STEP) * K_STEP;
        let panels = n.div_ceil(2 * PANEL) * 2;
        let mut data = vec![0u16; panels * kp * PANEL];
        let mut bias = vec![0.0f32; panels * PANEL];
        for j in 0..n {
            let (p, col) = (j / PANEL, j % PANEL);
            let panel = &mut data[p * kp * PANEL..(p + 1) * kp * PANEL];
            for kk in 0..k {
                panel[(kk / 2) * 2 * PANEL + col * 2 + (kk & 1)] = to_bf16(b.at(kk, j));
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

    fn panel(&self, p: usize) -> *const u16 {
        self.data[p * self.kp * PANEL..].as_ptr()
    }
}

thread_local! {
    /// f32 rows made by `fill`, and the bf16 rows the kernels read.
    static SCRATCH: RefCell<(Vec<f32>, Vec<u16>)> = const { RefCell::new((Vec::new(), Vec::new())) };
}

/// [`super::gemm::gemm`] in bf16 (same contract).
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
    assert!(
        b.kernel.available(),
        "bf16 kernel {} not available on this CPU",
        b.kernel.name()
    );
    let lda = match &a {
        ASource::InPlace { lda, .. } | ASource::Fill { lda, .. } => *lda,
    };
    if let ASource::InPlace { data, lda } = &a {
        let need =
            m.saturating_sub(1) * lda + segs.iter().map(|s| s.off + s.len).max().unwrap_or(0);
        assert!(
            data.len() >= need,
            "A buffer too short: {} < {need}",
            data.len()
        );
    }
    let (row_tile, chunk_rows) = match b.kernel {
        Bf16Kernel::Amx => (32, 64),
        Bf16Kernel::Avx512Bf16 => (AVX_MR, 4 * AVX_MR),
    };
    let chunks = m.div_ceil(chunk_rows);
    let pairs = b.panels / 2;
    let threads = rayon::current_num_threads();
    // Few rows (FC layers, tiny images): also split the columns so every thread has work.
    let groups = if chunks >= 4 * threads {
        1
    } else {
        pairs.min(4 * threads).max(1)
    };
    let per_group = pairs.div_ceil(groups);
    let kp = b.kp;
    (0..chunks * groups).into_par_iter().for_each(|w| {
        let (c, g) = (w / groups, w % groups);
        let row0 = c * chunk_rows;
        let rows = chunk_rows.min(m - row0);
        let rows_pad = rows.div_ceil(row_tile) * row_tile;
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            let (f32s, packed) = &mut *s;
            let src: *const f32 = match &a {
                ASource::InPlace { data, lda } => data.as_ptr().add(row0 * lda),
                ASource::Fill { lda, fill } => {
                    let need = (rows + ROW_SLACK) * lda;
                    if f32s.len() < need {
                        f32s.resize(need, 0.0);
                    }
                    fill(row0, rows, &mut f32s[..need]);
                    f32s.as_ptr()
                }
            };
            if packed.len() < rows_pad * kp {
                packed.resize(rows_pad * kp, 0);
            }
            pack_rows(src, lda, rows, rows_pad, segs, kp, packed.as_mut_ptr());
            let mut cbuf = [0.0f32; 32 * 2 * PANEL];
            if b.kernel == Bf16Kernel::Amx {
                super::gemm_amx::begin();
            }
            for pp in g * per_group..((g + 1) * per_group).min(pairs) {
                let (b0, b1) = (b.panel(2 * pp), b.panel(2 * pp + 1));
                let ncols = (2 * PANEL).min(b.n - pp * 2 * PANEL);
                let bias = &b.bias[pp * 2 * PANEL..];
                for t in (0..rows_pad).step_by(row_tile) {
                    let ap = packed.as_ptr().add(t * kp);
                    match b.kernel {
                        Bf16Kernel::Amx => {
                            super::gemm_amx::block(ap, kp, b0, b1, cbuf.as_mut_ptr())
                        }
                        Bf16Kernel::Avx512Bf16 => avx::tile(ap, kp, b0, b1, cbuf.as_mut_ptr()),
                    }
                    for i in 0..row_tile.min(rows.saturating_sub(t)) {
                        let dst = out(row0 + t + i);
                        if !dst.is_null() {
                            avx::epilogue(
                                &cbuf[i * 2 * PANEL..],
                                bias,
                                relu,
                                dst.add(pp * 2 * PANEL),
                                ncols,
                            );
                        }
                    }
                }
            }
            if b.kernel == Bf16Kernel::Amx {
                super::gemm_amx::end();
            }
        });
    });
}

/// Gathers rows `0..rows` of A (row r at `src + r·lda`, segments in order) into bf16 rows
/// of `kp` at `dst`, zero-padded in k and with rows `rows..rows_pad` zero.
unsafe fn pack_rows(
    src: *const f32,
    lda: usize,
    rows: usize,
    rows_pad: usize,
    segs: &[Seg],
    kp: usize,
    dst: *mut u16,
) {
    for r in 0..rows_pad {
        let d = dst.add(r * kp);
        let mut kk = 0;
        if r < rows {
            for s in segs {
                avx::convert(src.add(r * lda + s.off), s.len, d.add(kk));
                kk += s.len;
            }
        }
        std::ptr::write_bytes(d.add(kk), 0, kp - kk);
    }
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
    pub unsafe fn tile(_: *const u16, _: usize, _: *const u16, _: *const u16, _: *mut f32) {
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

    /// `C[14×32] = A[14 × kp] · [B0 B1]` with `vdpbf16ps`: A rows of `kp` bf16, B panels in
    /// the VNNI layout, C rows of 32 f32.
    #[target_feature(enable = "avx512f,avx512bf16")]
    pub unsafe fn tile(a: *const u16, kp: usize, b0: *const u16, b1: *const u16, c: *mut f32) {
        const MR: usize = super::AVX_MR;
        let mut acc0 = [_mm512_setzero_ps(); MR];
        let mut acc1 = [_mm512_setzero_ps(); MR];
        for q in 0..kp / 2 {
            let vb0: __m512bh =
                std::mem::transmute(_mm512_loadu_si512(b0.add(q * 2 * PANEL) as *const _));
            let vb1: __m512bh =
                std::mem::transmute(_mm512_loadu_si512(b1.add(q * 2 * PANEL) as *const _));
            for i in 0..MR {
                let pair = (a.add(i * kp + 2 * q) as *const i32).read_unaligned();
                let va: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                acc0[i] = _mm512_dpbf16_ps(acc0[i], va, vb0);
                acc1[i] = _mm512_dpbf16_ps(acc1[i], va, vb1);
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
