//! The CPU path's one micro-kernel and its driver.
//!
//! Every layer of RS-Net is a GEMM `C[m, n] = Σ_k A[m, k] · B[k, n]` over channels-last
//! (NHWC) activations: rows are pixels, columns output channels. A tile of `MR` rows by
//! `NR` columns is kept in registers (28 of the 32 AVX-512 registers) while k runs.
//!
//! A is read in place wherever it already exists in memory (3×3 convolutions read the input
//! rows of each tap directly — an implicit GEMM, no im2col), or is produced per chunk of
//! rows into a scratch buffer by a `fill` closure (BN+ReLU pre-activation, pooling, im2col
//! of the stem). Either way the kernel sees rows at a fixed stride `lda`; the common strides
//! are compile-time constants so every row address is a constant displacement.
//!
//! B (weights) is packed once at load into column panels of `NR`, k-major, zero-padded.
//! The epilogue fuses the bias and the ReLU and writes each row to wherever its caller
//! wants it (a channel slice of a dense block, the interior of a padded buffer), or drops it.

use rayon::prelude::*;
use std::cell::{Cell, RefCell};

/// Rows per register tile.
pub const MR: usize = 14;
/// Columns per register tile (two 16-lane vectors).
pub const NR: usize = 32;
/// Row tiles per unit of parallel work.
const TILES_PER_CHUNK: usize = 8;
/// Rows of slack every activation buffer carries so full tiles may read past its end.
pub(crate) const ROW_SLACK: usize = MR + 1;

/// Weights packed for the kernel: `panels` column panels of `NR`, each `k × NR`, k-major.
#[derive(Clone, Debug)]
pub struct PackedB {
    /// Reduction length.
    pub k: usize,
    /// Output columns.
    pub n: usize,
    data: Vec<f32>,
    /// Bias per column, zero-padded to `panels·NR`.
    bias: Vec<f32>,
    /// The same weights in bf16 for [`super::gemm_bf16`], when the network runs in bf16
    /// (then [`gemm`] runs the bf16 kernel).
    bf16: Option<super::gemm_bf16::PackedBf16>,
}

impl PackedB {
    /// Packs `B[k][n] = f(k, n)` and a bias per column.
    pub fn new(k: usize, n: usize, bias: &[f32], f: impl Fn(usize, usize) -> f32) -> PackedB {
        assert_eq!(bias.len(), n);
        let panels = n.div_ceil(NR);
        let mut data = vec![0.0f32; panels * k * NR];
        for p in 0..panels {
            for kk in 0..k {
                for j in 0..NR.min(n - p * NR) {
                    data[(p * k + kk) * NR + j] = f(kk, p * NR + j);
                }
            }
        }
        let mut b = vec![0.0; panels * NR];
        b[..n].copy_from_slice(bias);
        PackedB {
            k,
            n,
            data,
            bias: b,
            bf16: None,
        }
    }

    /// `B[kk][j]` as packed.
    /// (Only before [`PackedB::use_bf16`].)
    pub(crate) fn at(&self, kk: usize, j: usize) -> f32 {
        self.data[((j / NR) * self.k + kk) * NR + j % NR]
    }

    /// The bias of column `j`.
    pub(crate) fn bias_at(&self, j: usize) -> f32 {
        self.bias[j]
    }

    /// Re-packs the weights in bf16 so that [`gemm`] runs them on `kernel` (the f32 copy is
    /// dropped; call once).
    pub fn use_bf16(&mut self, kernel: super::precision::Bf16Kernel) {
        self.use_bf16_split(kernel, super::gemm_bf16::Split::Plain);
    }

    /// [`PackedB::use_bf16`] with the operands split into bf16 parts (more accuracy on the
    /// bf16 kernels at more multiplies, see [`super::gemm_bf16::Split`]).
    pub fn use_bf16_split(
        &mut self,
        kernel: super::precision::Bf16Kernel,
        split: super::gemm_bf16::Split,
    ) {
        assert!(self.bf16.is_none(), "weights are already packed in bf16");
        self.bf16 = Some(super::gemm_bf16::PackedBf16::new_split(self, kernel, split));
        // The f32 copy is never read again (gemm runs the bf16 one): free it.
        self.data = Vec::new();
    }

    /// The bf16 weights, once [`PackedB::use_bf16`] ran.
    pub(crate) fn bf16(&self) -> Option<&super::gemm_bf16::PackedBf16> {
        self.bf16.as_ref()
    }

    /// Bytes of packed weights and biases.
    pub fn bytes(&self) -> usize {
        (self.data.len() + self.bias.len()) * 4 + self.bf16.as_ref().map_or(0, |b| b.bytes())
    }

    /// Number of column panels.
    pub fn panels(&self) -> usize {
        self.n.div_ceil(NR)
    }

    fn panel(&self, p: usize) -> &[f32] {
        &self.data[p * self.k * NR..(p + 1) * self.k * NR]
    }
}

/// A contiguous run of k: rows are read at `a_row + off .. a_row + off + len`.
/// The segments of a GEMM, in order, make up its whole reduction (B's k rows follow them).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Seg {
    /// Offset from the start of the row (in floats).
    pub off: usize,
    /// Length.
    pub len: usize,
}

/// A raw pointer that may cross threads: every row a tile writes is written by that tile alone.
#[derive(Clone, Copy)]
pub(crate) struct SendPtr<T>(pub *mut T);
unsafe impl<T> Send for SendPtr<T> {}
unsafe impl<T> Sync for SendPtr<T> {}

thread_local! {
    static SCRATCH: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
    /// Set while this thread runs whole images on its own (see [`serial`]).
    static SERIAL: Cell<bool> = const { Cell::new(false) };
}

/// Runs `f` with every GEMM (and [`for_each_work`]) it starts kept on this thread, in order:
/// for image-level parallelism, where each thread already runs its own images and a split
/// per layer would only add fork-join and move blocks between the cores' caches.
pub(crate) fn serial<R>(f: impl FnOnce() -> R) -> R {
    // Restores the flag on the way out, a panic included (the thread is a pool worker).
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            SERIAL.with(|s| s.set(self.0));
        }
    }
    let _restore = Restore(SERIAL.with(|s| s.replace(true)));
    f()
}

/// Threads a kernel should split its work over: 1 inside [`serial`], else the pool's.
pub(crate) fn work_threads() -> usize {
    if SERIAL.with(|s| s.get()) {
        1
    } else {
        rayon::current_num_threads()
    }
}

/// `body(w)` for every `w` in `0..n`: over the rayon pool, or in order inside [`serial`].
pub(crate) fn for_each_work(n: usize, body: impl Fn(usize) + Sync + Send) {
    if SERIAL.with(|s| s.get()) {
        (0..n).for_each(body);
    } else {
        (0..n).into_par_iter().for_each(body);
    }
}

/// Where a GEMM's A rows come from.
pub(crate) enum ASource<'a> {
    /// Rows already in memory: row r starts at `data[r·lda]` (reads may go `ROW_SLACK` rows
    /// past `m`; the buffer must hold them).
    InPlace {
        /// The rows.
        data: &'a [f32],
        /// Row stride.
        lda: usize,
    },
    /// Rows made per chunk: `fill(row0, rows, dst)` writes rows `row0..row0+rows` at stride
    /// `lda` into `dst` (of length `(rows + ROW_SLACK)·lda`, not cleared between calls).
    Fill {
        /// Row stride of the scratch rows.
        lda: usize,
        /// The producer.
        fill: &'a (dyn Fn(usize, usize, &mut [f32]) + Sync),
    },
}

/// Runs `C = act(A·B + bias)` for rows `0..m`. `out(r)` gives the pointer where row r's
/// `n` outputs go (null: drop the row). Work is split over rows, and over column panels
/// when there are few rows.
///
/// # Safety
/// `out` must return pointers valid for `n` writes, distinct rows never overlapping.
pub(crate) unsafe fn gemm(
    m: usize,
    segs: &[Seg],
    a: ASource<'_>,
    b: &PackedB,
    relu: bool,
    out: &(dyn Fn(usize) -> *mut f32 + Sync),
) {
    debug_assert_eq!(segs.iter().map(|s| s.len).sum::<usize>(), b.k);
    if let Some(p) = &b.bf16 {
        return super::gemm_bf16::gemm(m, segs, a, p, relu, out);
    }
    super::profile::count_gemm(m, b.n, b.k, &|r| !out(r).is_null());
    gemm_on(current_kernel(), m, segs, a, b, relu, out)
}

/// [`gemm`] in f32 on a given kernel (which must run here).
///
/// # Safety
/// As [`gemm`].
pub(crate) unsafe fn gemm_on(
    kernel: Kernel,
    m: usize,
    segs: &[Seg],
    a: ASource<'_>,
    b: &PackedB,
    relu: bool,
    out: &(dyn Fn(usize) -> *mut f32 + Sync),
) {
    let lda = match &a {
        ASource::InPlace { lda, .. } | ASource::Fill { lda, .. } => *lda,
    };
    if let ASource::InPlace { data, lda } = &a {
        let need =
            (m.div_ceil(MR) * MR - 1) * lda + segs.iter().map(|s| s.off + s.len).max().unwrap_or(0);
        assert!(
            data.len() >= need,
            "A buffer too short: {} < {need}",
            data.len()
        );
    }
    let chunk_rows = MR * TILES_PER_CHUNK;
    let chunks = m.div_ceil(chunk_rows);
    let panels = b.panels();
    let threads = work_threads();
    // Few rows (FC layers, tiny images): also split the columns so every thread has work.
    let groups = if threads == 1 || chunks >= 4 * threads {
        1
    } else {
        panels.min(4 * threads).max(1)
    };
    let per_group = panels.div_ceil(groups);
    for_each_work(chunks * groups, |w| {
        let (c, g) = (w / groups, w % groups);
        let row0 = c * chunk_rows;
        let rows = chunk_rows.min(m - row0);
        // Each row's destination once per chunk, not once per column panel (`out` divides
        // by the image width).
        let mut dst = [std::ptr::null_mut::<f32>(); MR * TILES_PER_CHUNK];
        for (i, d) in dst.iter_mut().enumerate().take(rows) {
            *d = out(row0 + i);
        }
        let run = |a_ptr: *const f32| {
            for p in g * per_group..((g + 1) * per_group).min(panels) {
                let bp = b.panel(p);
                let ncols = NR.min(b.n - p * NR);
                let bias = &b.bias[p * NR..(p + 1) * NR];
                for t in (0..rows).step_by(MR) {
                    let mt = MR.min(rows - t);
                    let mut c_rows = [std::ptr::null_mut(); MR];
                    for (i, c) in c_rows.iter_mut().enumerate().take(mt) {
                        let ptr = dst[t + i];
                        *c = if ptr.is_null() { ptr } else { ptr.add(p * NR) };
                    }
                    tile(
                        kernel,
                        a_ptr.add(t * lda),
                        lda,
                        segs,
                        bp,
                        bias,
                        relu,
                        &c_rows,
                        ncols,
                    );
                }
            }
        };
        match &a {
            ASource::InPlace { data, lda } => run(data.as_ptr().add(row0 * lda)),
            ASource::Fill { lda, fill } => SCRATCH.with(|s| {
                let mut s = s.borrow_mut();
                let need = (rows + ROW_SLACK) * lda;
                if s.len() < need {
                    s.resize(need, 0.0);
                }
                fill(row0, rows, &mut s[..need]);
                run(s.as_ptr());
            }),
        }
    });
}

/// One MR×NR tile on `kernel`. Dispatches to a kernel specialised for the row stride when
/// it is one of the network's strides (AVX-512), or to the kernel's register blocking (AVX2).
#[inline]
#[allow(clippy::too_many_arguments)]
unsafe fn tile(
    kernel: Kernel,
    a: *const f32,
    lda: usize,
    segs: &[Seg],
    b: &[f32],
    bias: &[f32],
    relu: bool,
    c: &[*mut f32; MR],
    ncols: usize,
) {
    let (bp, biasp) = (b.as_ptr(), bias.as_ptr());
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => match lda {
            64 => avx512::tile::<64>(a, lda, segs, bp, biasp, relu, c, ncols),
            128 => avx512::tile::<128>(a, lda, segs, bp, biasp, relu, c, ncols),
            160 => avx512::tile::<160>(a, lda, segs, bp, biasp, relu, c, ncols),
            256 => avx512::tile::<256>(a, lda, segs, bp, biasp, relu, c, ncols),
            512 => avx512::tile::<512>(a, lda, segs, bp, biasp, relu, c, ncols),
            _ => avx512::tile::<0>(a, lda, segs, bp, biasp, relu, c, ncols),
        },
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2(bl) => {
            let k = b.len() / NR;
            let kc = if bl.kc == 0 { k } else { bl.kc as usize };
            match (bl.rows, bl.vecs) {
                (5, 2) => avx2::tile::<5, 2>(a, lda, segs, k, kc, bp, biasp, relu, c, ncols),
                (6, 2) => avx2::tile::<6, 2>(a, lda, segs, k, kc, bp, biasp, relu, c, ncols),
                (7, 1) => avx2::tile::<7, 1>(a, lda, segs, k, kc, bp, biasp, relu, c, ncols),
                (2, 4) => avx2::tile::<2, 4>(a, lda, segs, k, kc, bp, biasp, relu, c, ncols),
                (3, 4) => avx2::tile::<3, 4>(a, lda, segs, k, kc, bp, biasp, relu, c, ncols),
                _ => unreachable!("no AVX2 blocking {bl:?}"),
            }
        }
        _ => portable_tile(a, lda, segs, bp, biasp, relu, c, ncols),
    }
}

/// A register blocking of the AVX2 kernel: a 14×32 tile runs as row groups of `rows` rows by
/// `vecs` 8-float vectors of columns (the last row group smaller), `rows × vecs`
/// accumulators held in registers while k runs; `kc` > 0 also blocks k by `kc` (partial sums
/// kept in a tile buffer), so a group's A rows and B columns stay in L1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Blocking {
    /// Rows per register group.
    pub rows: u8,
    /// 8-float column vectors per register group (1, 2 or 4).
    pub vecs: u8,
    /// k per block (0: all of k at once).
    pub kc: u16,
}

/// The f32 GEMM kernel (all compute the same products in the same k order; the portable
/// kernel rounds the multiply and the add apart, the others fuse them, so results agree to
/// f32 rounding, not bit for bit).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// AVX-512 F: a 14 × 32 register tile.
    Avx512,
    /// AVX2 + FMA with a register blocking.
    Avx2(Blocking),
    /// Plain Rust for the build target.
    Portable,
}

/// The AVX2 blockings tried, by name, best guess first (ties go to the earlier one).
const AVX2_BLOCKINGS: [(&str, Blocking); 6] = [
    (
        "avx2_5x16",
        Blocking {
            rows: 5,
            vecs: 2,
            kc: 0,
        },
    ),
    (
        "avx2_6x16",
        Blocking {
            rows: 6,
            vecs: 2,
            kc: 0,
        },
    ),
    (
        "avx2_5x16_k256",
        Blocking {
            rows: 5,
            vecs: 2,
            kc: 256,
        },
    ),
    (
        "avx2_3x32",
        Blocking {
            rows: 3,
            vecs: 4,
            kc: 0,
        },
    ),
    (
        "avx2_2x32",
        Blocking {
            rows: 2,
            vecs: 4,
            kc: 0,
        },
    ),
    (
        "avx2_7x8",
        Blocking {
            rows: 7,
            vecs: 1,
            kc: 0,
        },
    ),
];

impl Kernel {
    /// Every kernel by name: "avx512", the AVX2 blockings ("avx2_5x16", …), "portable".
    pub fn all() -> Vec<(&'static str, Kernel)> {
        let mut v = vec![("avx512", Kernel::Avx512)];
        v.extend(AVX2_BLOCKINGS.iter().map(|&(n, b)| (n, Kernel::Avx2(b))));
        v.push(("portable", Kernel::Portable));
        v
    }

    /// This kernel's name.
    pub fn name(self) -> &'static str {
        Kernel::all()
            .into_iter()
            .find(|&(_, k)| k == self)
            .map_or("?", |(n, _)| n)
    }

    /// Whether this CPU runs it (`RSNET_NO_AVX512` hides AVX-512).
    pub fn available(self) -> bool {
        match self {
            Kernel::Avx512 => has_avx512(),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2(_) => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            Kernel::Avx2(_) => false,
            Kernel::Portable => true,
        }
    }

    /// The candidates [`kernel`] times: every SIMD kernel this CPU runs, or the portable one
    /// where there is none.
    pub fn candidates() -> Vec<(&'static str, Kernel)> {
        let v: Vec<_> = Kernel::all()
            .into_iter()
            .filter(|&(_, k)| k != Kernel::Portable && k.available())
            .collect();
        if v.is_empty() {
            vec![("portable", Kernel::Portable)]
        } else {
            v
        }
    }
}

/// The f32 kernel every [`gemm`] of this process runs, and how it was chosen: the one
/// `RSNET_GEMM_KERNEL` names when it runs here (any of [`Kernel::all`]), else the fastest
/// of [`Kernel::candidates`] timed on the network's two main GEMM shapes (a dense layer's
/// 3×3 conv and its 1×1 bottleneck at 16×16 pixels, on one thread as images run) at the
/// first GEMM, a few milliseconds each.
pub fn kernel_choice() -> &'static (Kernel, super::autotune::Choice) {
    use std::sync::OnceLock;
    static CHOICE: OnceLock<(Kernel, super::autotune::Choice)> = OnceLock::new();
    CHOICE.get_or_init(|| {
        let forced = super::autotune::env_override("RSNET_GEMM_KERNEL");
        let mut cands = Kernel::candidates();
        if let Some(f) = forced.as_deref() {
            if let Some(&(n, k)) = Kernel::all()
                .iter()
                .find(|&&(n, k)| n == f && k.available())
            {
                if !cands.iter().any(|&(m, _)| m == n) {
                    cands.push((n, k));
                }
            }
        }
        let choice = tune_kernels(&cands, forced.as_deref());
        (cands[choice.index].1, choice)
    })
}

/// The kernel [`kernel_choice`] picked.
pub fn current_kernel() -> Kernel {
    kernel_choice().0
}

/// Times `cands` (see [`kernel_choice`]) and returns the choice.
fn tune_kernels(cands: &[(&'static str, Kernel)], forced: Option<&str>) -> super::autotune::Choice {
    use super::autotune::{pick, Candidate};
    if cands.len() == 1 || forced.is_some_and(|f| cands.iter().any(|&(n, _)| n == f)) {
        return untimed(cands.iter().map(|&(n, _)| n), forced);
    }
    let p = RefCell::new(TuneProblem::new(None));
    let p = &p;
    let mut c: Vec<Candidate> = cands
        .iter()
        .map(|&(n, k)| Candidate::new(n, move || p.borrow_mut().run(Some(k))))
        .collect();
    pick(&mut c, std::time::Duration::from_millis(4), forced)
}

/// The choice among `names` that takes no timing: the one `forced` names, or the only one.
fn untimed(
    names: impl Iterator<Item = &'static str>,
    forced: Option<&str>,
) -> super::autotune::Choice {
    use super::autotune::{pick, Candidate};
    let mut c: Vec<Candidate> = names.map(|n| Candidate::new(n, || {})).collect();
    pick(&mut c, std::time::Duration::ZERO, forced)
}

/// Which bf16 kernel of `cands` runs the network's GEMMs fastest: the one `forced` names
/// when it is among them, else each timed (a few milliseconds) on the same two dense-layer
/// GEMMs as [`kernel_choice`]'s, with the weights packed for it.
pub(crate) fn tune_bf16(
    cands: &[super::precision::Bf16Kernel],
    forced: Option<&str>,
) -> super::autotune::Choice {
    use super::autotune::{pick, Candidate};
    if cands.len() == 1 || forced.is_some_and(|f| cands.iter().any(|k| k.name() == f)) {
        return untimed(cands.iter().map(|k| k.name()), forced);
    }
    let mut problems: Vec<TuneProblem> = cands.iter().map(|&k| TuneProblem::new(Some(k))).collect();
    let mut c: Vec<Candidate> = cands
        .iter()
        .zip(problems.iter_mut())
        .map(|(k, p)| Candidate::new(k.name(), move || p.run(None)))
        .collect();
    pick(&mut c, std::time::Duration::from_millis(4), forced)
}

/// A dense layer's two GEMMs at the 64² input's block-1 size (16 × 16 pixels), random data:
/// the 3×3 conv over the zero-bordered 128-channel bottleneck (nine taps, k = 1152, n = 32)
/// and the 1×1 conv (k = 256 of a 256-wide row, n = 128). What the kernel choices time.
struct TuneProblem {
    m3: usize,
    segs3: Vec<Seg>,
    a3: Vec<f32>,
    b3: PackedB,
    c3: Vec<f32>,
    m1: usize,
    a1: Vec<f32>,
    b1: PackedB,
    c1: Vec<f32>,
}

impl TuneProblem {
    const LDA3: usize = 128;
    const K1: usize = 256;

    /// The problem, its weights packed for `bf16` when given.
    fn new(bf16: Option<super::precision::Bf16Kernel>) -> TuneProblem {
        let side = 16usize;
        let wp = side + 2;
        let m3 = side * wp;
        let lda3 = Self::LDA3;
        let segs3: Vec<Seg> = (0..9)
            .map(|t| Seg {
                off: ((t / 3) * wp + t % 3) * lda3,
                len: lda3,
            })
            .collect();
        let mut seed = 7u32;
        let mut rnd = move || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / 16_777_216.0 - 0.5
        };
        let a3: Vec<f32> = (0..(m3 + 2 * wp + 2 + 2 * ROW_SLACK) * lda3)
            .map(|_| rnd())
            .collect();
        let w3: Vec<f32> = (0..9 * lda3 * 32).map(|_| rnd()).collect();
        let mut b3 = PackedB::new(9 * lda3, 32, &[0.0; 32], |k, j| w3[k * 32 + j]);
        let (m1, k1) = (side * side, Self::K1);
        let a1: Vec<f32> = (0..(m1 + ROW_SLACK) * k1).map(|_| rnd()).collect();
        let w1: Vec<f32> = (0..k1 * 128).map(|_| rnd()).collect();
        let mut b1 = PackedB::new(k1, 128, &[0.0; 128], |k, j| w1[k * 128 + j]);
        if let Some(k) = bf16 {
            b3.use_bf16(k);
            b1.use_bf16(k);
        }
        TuneProblem {
            m3,
            segs3,
            a3,
            b3,
            c3: vec![0.0; m3 * 32],
            m1,
            a1,
            b1,
            c1: vec![0.0; m1 * 128],
        }
    }

    /// Both GEMMs on one thread (as images run), on the f32 `kernel`, or (None) on
    /// whatever the weights are packed for.
    fn run(&mut self, kernel: Option<Kernel>) {
        let (p3, p1) = (SendPtr(self.c3.as_mut_ptr()), SendPtr(self.c1.as_mut_ptr()));
        let (m3, m1, k1) = (self.m3, self.m1, Self::K1);
        let out3 = move |r: usize| {
            let _ = &p3;
            unsafe { p3.0.add(r * 32) }
        };
        let out1 = move |r: usize| {
            let _ = &p1;
            unsafe { p1.0.add(r * 128) }
        };
        let a3 = ASource::InPlace {
            data: &self.a3,
            lda: Self::LDA3,
        };
        let a1 = ASource::InPlace {
            data: &self.a1,
            lda: k1,
        };
        let seg1 = [Seg { off: 0, len: k1 }];
        // SAFETY: the buffers hold every row the GEMMs read (slack included) and write.
        serial(|| unsafe {
            match kernel {
                Some(k) => {
                    gemm_on(k, m3, &self.segs3, a3, &self.b3, true, &out3);
                    gemm_on(k, m1, &seg1, a1, &self.b1, true, &out1);
                }
                None => {
                    gemm(m3, &self.segs3, a3, &self.b3, true, &out3);
                    gemm(m1, &seg1, a1, &self.b1, true, &out1);
                }
            }
        })
    }
}

/// Whether the AVX-512 kernel can run here (checked once; `RSNET_NO_AVX512` says no).
pub fn has_avx512() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static HAS: OnceLock<bool> = OnceLock::new();
        *HAS.get_or_init(|| {
            std::env::var_os("RSNET_NO_AVX512").is_none()
                && std::arch::is_x86_feature_detected!("avx512f")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// Whether AVX2 and FMA run here (checked once).
pub fn has_avx2_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        use std::sync::OnceLock;
        static HAS: OnceLock<bool> = OnceLock::new();
        *HAS.get_or_init(|| {
            std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// A BatchNorm+ReLU pre-activation: `dst[c] = max(src[c]·scale[c] + shift[c], 0)`, or with
/// `ADD` accumulated into `dst` (for pooling pre-activations).
pub fn affine_relu<const ADD: bool>(src: &[f32], scale: &[f32], shift: &[f32], dst: &mut [f32]) {
    let n = dst.len();
    let (src, scale, shift) = (&src[..n], &scale[..n], &shift[..n]);
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx512() {
            unsafe { avx512::affine_relu::<ADD>(src, scale, shift, dst) };
            return;
        }
        if has_avx2_fma() {
            unsafe { avx2::affine_relu::<ADD>(src, scale, shift, dst) };
            return;
        }
    }
    for c in 0..n {
        let v = (src[c] * scale[c] + shift[c]).max(0.0);
        dst[c] = if ADD { dst[c] + v } else { v };
    }
}

/// The same tile in plain Rust (any CPU); the compiler vectorises the column loop.
#[allow(clippy::too_many_arguments, clippy::needless_range_loop)]
unsafe fn portable_tile(
    a: *const f32,
    lda: usize,
    segs: &[Seg],
    b: *const f32,
    bias: *const f32,
    relu: bool,
    c: &[*mut f32; MR],
    ncols: usize,
) {
    let mut acc = [[0.0f32; NR]; MR];
    let mut bp = b;
    for s in segs {
        for kk in 0..s.len {
            let brow = std::slice::from_raw_parts(bp, NR);
            for (i, row) in acc.iter_mut().enumerate() {
                let av = *a.add(i * lda + s.off + kk);
                for j in 0..NR {
                    row[j] += av * brow[j];
                }
            }
            bp = bp.add(NR);
        }
    }
    for (i, row) in acc.iter().enumerate() {
        if c[i].is_null() {
            continue;
        }
        for j in 0..ncols {
            let mut v = row[j] + *bias.add(j);
            if relu {
                v = v.max(0.0);
            }
            *c[i].add(j) = v;
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{Seg, MR, NR};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn affine_relu<const ADD: bool>(
        src: &[f32],
        scale: &[f32],
        shift: &[f32],
        dst: &mut [f32],
    ) {
        let n = dst.len();
        let mut c = 0;
        let zero = _mm256_setzero_ps();
        while c + 8 <= n {
            let x = _mm256_loadu_ps(src.as_ptr().add(c));
            let mut v = _mm256_max_ps(
                _mm256_fmadd_ps(
                    x,
                    _mm256_loadu_ps(scale.as_ptr().add(c)),
                    _mm256_loadu_ps(shift.as_ptr().add(c)),
                ),
                zero,
            );
            let d = dst.as_mut_ptr().add(c);
            if ADD {
                v = _mm256_add_ps(_mm256_loadu_ps(d), v);
            }
            _mm256_storeu_ps(d, v);
            c += 8;
        }
        for c in c..n {
            let v = (src[c] * scale[c] + shift[c]).max(0.0);
            dst[c] = if ADD { dst[c] + v } else { v };
        }
    }

    /// One MR×NR tile as row groups of `R` rows × `V` vectors of 8 columns (see
    /// [`super::Blocking`]), k in blocks of `kc` (`kc ≥ k`: one block).
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn tile<const R: usize, const V: usize>(
        a: *const f32,
        lda: usize,
        segs: &[Seg],
        k: usize,
        kc: usize,
        b: *const f32,
        bias: *const f32,
        relu: bool,
        c: &[*mut f32; MR],
        ncols: usize,
    ) {
        // Partial sums between k blocks.
        let mut part = [[0.0f32; NR]; MR];
        let mut k0 = 0;
        loop {
            let k1 = (k0 + kc).min(k);
            let (first, last) = (k0 == 0, k1 == k);
            let mut c0 = 0;
            while c0 < ncols {
                let mut r0 = 0;
                while r0 < MR {
                    let rest = MR - r0;
                    let g = Group {
                        a: a.add(r0 * lda),
                        lda,
                        segs,
                        k0,
                        k1,
                        b: b.add(c0),
                        bias: bias.add(c0),
                        relu,
                        c: &c[r0..],
                        c0,
                        ncols: ncols - c0,
                        part: part[r0..].as_mut_ptr(),
                        first,
                        last,
                    };
                    if rest >= R {
                        g.run::<R, V>();
                        r0 += R;
                        continue;
                    }
                    match rest {
                        1 => g.run::<1, V>(),
                        2 => g.run::<2, V>(),
                        3 => g.run::<3, V>(),
                        4 => g.run::<4, V>(),
                        5 => g.run::<5, V>(),
                        6 => g.run::<6, V>(),
                        _ => unreachable!(),
                    }
                    break;
                }
                c0 += 8 * V;
            }
            if last {
                break;
            }
            k0 = k1;
        }
    }

    /// One row group over k in `k0..k1`.
    struct Group<'a> {
        /// The group's first A row.
        a: *const f32,
        lda: usize,
        segs: &'a [Seg],
        k0: usize,
        k1: usize,
        /// B at the group's first column.
        b: *const f32,
        bias: *const f32,
        relu: bool,
        /// The group's output rows (the first `R` are read).
        c: &'a [*mut f32],
        /// The group's first column within the panel.
        c0: usize,
        /// Columns left in the panel from `c0`.
        ncols: usize,
        /// Partial sums of the group's rows.
        part: *mut [f32; NR],
        /// Whether k0 = 0 (start from zero) and k1 = k (finish with the epilogue).
        first: bool,
        last: bool,
    }

    impl Group<'_> {
        #[inline(always)]
        unsafe fn run<const R: usize, const V: usize>(&self) {
            let mut acc = [[_mm256_setzero_ps(); V]; R];
            if !self.first {
                for (i, row) in acc.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = _mm256_loadu_ps((*self.part.add(i)).as_ptr().add(self.c0 + 8 * j));
                    }
                }
            }
            let lda = self.lda;
            let mut kk = 0;
            for s in self.segs {
                let (lo, hi) = (kk.max(self.k0), (kk + s.len).min(self.k1));
                if lo < hi {
                    let mut ap = self.a.add(s.off + lo - kk);
                    let mut bp = self.b.add(lo * NR);
                    for _ in lo..hi {
                        let mut bv = [_mm256_setzero_ps(); V];
                        for (j, v) in bv.iter_mut().enumerate() {
                            *v = _mm256_loadu_ps(bp.add(8 * j));
                        }
                        for (i, row) in acc.iter_mut().enumerate() {
                            let av = _mm256_broadcast_ss(&*ap.add(i * lda));
                            for (v, bj) in row.iter_mut().zip(&bv) {
                                *v = _mm256_fmadd_ps(av, *bj, *v);
                            }
                        }
                        ap = ap.add(1);
                        bp = bp.add(NR);
                    }
                }
                kk += s.len;
                if kk >= self.k1 {
                    break;
                }
            }
            if !self.last {
                for (i, row) in acc.iter().enumerate() {
                    for (j, v) in row.iter().enumerate() {
                        _mm256_storeu_ps((*self.part.add(i)).as_mut_ptr().add(self.c0 + 8 * j), *v);
                    }
                }
                return;
            }
            let zero = _mm256_setzero_ps();
            let cols = self.ncols.min(8 * V);
            for (i, row) in acc.iter().enumerate() {
                let dst = self.c[i];
                if dst.is_null() {
                    continue;
                }
                let dst = dst.add(self.c0);
                let mut out = [zero; V];
                for (j, (o, v)) in out.iter_mut().zip(row).enumerate() {
                    let mut x = _mm256_add_ps(*v, _mm256_loadu_ps(self.bias.add(8 * j)));
                    if self.relu {
                        x = _mm256_max_ps(x, zero);
                    }
                    *o = x;
                }
                if cols == 8 * V {
                    for (j, o) in out.iter().enumerate() {
                        _mm256_storeu_ps(dst.add(8 * j), *o);
                    }
                } else {
                    let mut tmp = [0.0f32; 32];
                    for (j, o) in out.iter().enumerate() {
                        _mm256_storeu_ps(tmp.as_mut_ptr().add(8 * j), *o);
                    }
                    std::ptr::copy_nonoverlapping(tmp.as_ptr(), dst, cols);
                }
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod avx512 {
    use super::{Seg, MR, NR};
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f")]
    pub unsafe fn affine_relu<const ADD: bool>(
        src: &[f32],
        scale: &[f32],
        shift: &[f32],
        dst: &mut [f32],
    ) {
        let n = dst.len();
        let mut c = 0;
        let zero = _mm512_setzero_ps();
        while c + 16 <= n {
            let x = _mm512_loadu_ps(src.as_ptr().add(c));
            let mut v = _mm512_max_ps(
                _mm512_fmadd_ps(
                    x,
                    _mm512_loadu_ps(scale.as_ptr().add(c)),
                    _mm512_loadu_ps(shift.as_ptr().add(c)),
                ),
                zero,
            );
            let d = dst.as_mut_ptr().add(c);
            if ADD {
                v = _mm512_add_ps(_mm512_loadu_ps(d), v);
            }
            _mm512_storeu_ps(d, v);
            c += 16;
        }
        for c in c..n {
            let v = (src[c] * scale[c] + shift[c]).max(0.0);
            dst[c] = if ADD { dst[c] + v } else { v };
        }
    }

    /// `LDA == 0` means "use the runtime `lda`".
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn tile<const LDA: usize>(
        a: *const f32,
        lda: usize,
        segs: &[Seg],
        b: *const f32,
        bias: *const f32,
        relu: bool,
        c: &[*mut f32; MR],
        ncols: usize,
    ) {
        let lda = if LDA != 0 { LDA } else { lda };
        let mut acc0 = [_mm512_setzero_ps(); MR];
        let mut acc1 = [_mm512_setzero_ps(); MR];
        let mut bp = b;
        for s in segs {
            let mut ap = a.add(s.off);
            for _ in 0..s.len {
                let b0 = _mm512_loadu_ps(bp);
                let b1 = _mm512_loadu_ps(bp.add(16));
                for i in 0..MR {
                    let av = _mm512_set1_ps(*ap.add(i * lda));
                    acc0[i] = _mm512_fmadd_ps(av, b0, acc0[i]);
                    acc1[i] = _mm512_fmadd_ps(av, b1, acc1[i]);
                }
                ap = ap.add(1);
                bp = bp.add(NR);
            }
        }
        let bias0 = _mm512_loadu_ps(bias);
        let bias1 = _mm512_loadu_ps(bias.add(16));
        let zero = _mm512_setzero_ps();
        let m0: __mmask16 = if ncols >= 16 {
            0xffff
        } else {
            ((1u32 << ncols) - 1) as u16
        };
        let m1: __mmask16 = if ncols >= 32 {
            0xffff
        } else if ncols > 16 {
            ((1u32 << (ncols - 16)) - 1) as u16
        } else {
            0
        };
        for i in 0..MR {
            let dst = c[i];
            if dst.is_null() {
                continue;
            }
            let mut v0 = _mm512_add_ps(acc0[i], bias0);
            let mut v1 = _mm512_add_ps(acc1[i], bias1);
            if relu {
                v0 = _mm512_max_ps(v0, zero);
                v1 = _mm512_max_ps(v1, zero);
            }
            _mm512_mask_storeu_ps(dst, m0, v0);
            _mm512_mask_storeu_ps(dst.add(16), m1, v1);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(seed: &mut u32) -> f32 {
        *seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
        (*seed >> 8) as f32 / 16_777_216.0 - 0.5
    }

    /// Random GEMMs of odd sizes (rows and columns that do not fill tiles, two segments)
    /// against a plain triple loop, for every specialised stride and the runtime one, on
    /// every kernel this CPU runs (each AVX2 blocking, k blocked or not).
    #[test]
    fn gemm_matches_naive_on_odd_shapes() {
        let kernels: Vec<_> = Kernel::all()
            .into_iter()
            .filter(|(_, k)| k.available())
            .collect();
        if cfg!(target_arch = "x86_64") && std::arch::is_x86_feature_detected!("avx2") {
            assert!(kernels.len() >= 1 + AVX2_BLOCKINGS.len(), "{kernels:?}");
        }
        for &(name, kernel) in &kernels {
            gemm_matches_naive_on(name, kernel);
        }
    }

    fn gemm_matches_naive_on(name: &str, kernel: Kernel) {
        let mut s = 42u32;
        for &(m, n, lda, k1, k2, relu) in &[
            (1usize, 1usize, 64usize, 7usize, 0usize, false),
            (13, 9, 64, 40, 24, true),
            (29, 33, 128, 100, 28, true),
            (200, 64, 512, 128, 32, false),
            (45, 70, 77, 50, 20, true),
            (15, 1550, 160, 147, 0, true),
            (31, 40, 600, 300, 290, false),
        ] {
            let rows = m + ROW_SLACK;
            let a: Vec<f32> = (0..rows * lda).map(|_| lcg(&mut s)).collect();
            let segs: Vec<Seg> = [
                Seg { off: 0, len: k1 },
                Seg {
                    off: lda - k2,
                    len: k2,
                },
            ]
            .into_iter()
            .filter(|g| g.len > 0)
            .collect();
            let k = k1 + k2;
            let w: Vec<f32> = (0..k * n).map(|_| lcg(&mut s)).collect();
            let bias: Vec<f32> = (0..n).map(|_| lcg(&mut s)).collect();
            let pb = PackedB::new(k, n, &bias, |kk, j| w[kk * n + j]);
            let mut c = vec![f32::NAN; m * n];
            let cp = SendPtr(c.as_mut_ptr());
            unsafe {
                gemm_on(
                    kernel,
                    m,
                    &segs,
                    ASource::InPlace { data: &a, lda },
                    &pb,
                    relu,
                    &|r| {
                        let _ = &cp;
                        cp.0.add(r * n)
                    },
                );
            }
            for r in 0..m {
                for j in 0..n {
                    let mut want = bias[j];
                    let mut kk = 0;
                    for g in &segs {
                        for t in 0..g.len {
                            want += a[r * lda + g.off + t] * w[kk * n + j];
                            kk += 1;
                        }
                    }
                    if relu {
                        want = want.max(0.0);
                    }
                    let got = c[r * n + j];
                    assert!(
                        (want - got).abs() <= 1e-4 * (1.0 + want.abs()),
                        "{name}: m{m} n{n} lda{lda} r{r} j{j}: {want} vs {got}"
                    );
                }
            }
        }
    }
}
