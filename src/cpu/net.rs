//! The RS-Net forward pass on the CPU: weights packed once for [`super::gemm`], activations
//! channels-last, one image's backbone at a time (its buffers stay in cache and are reused),
//! then the fully connected layers over the whole batch (fc1's weights are read once a batch).
//!
//! Dense blocks grow in place: each layer's 32 outputs are written into their channel slice
//! of one block buffer, so concatenation costs nothing. The 3×3 convolutions read a
//! zero-bordered bottleneck buffer through flattened padded rows (an implicit GEMM; the two
//! junk columns per image row are computed and dropped, 3.5 % extra at 56²).
//!
//! In bf16 the dense layers keep that bottleneck in bf16 (conv1's epilogue rounds it, the
//! 3×3 tiles read it in place), and the stem runs on the bf16 kernel from its own bf16
//! im2col; the other layers round their f32 inputs per chunk. The layers on the direct path
//! to the spectrum keep f32 accuracy (see `CpuNet::use_bf16`).

use super::gemm::{
    affine_relu, gemm, serial, work_threads, ASource, PackedB, Seg, SendPtr, ROW_SLACK,
};
use super::gemm_bf16::{self, gemm16, Out16, Rows16, Split, K_STEP};
use super::precision::{Bf16Kernel, Precision};
use super::profile::{self, Family};
use crate::model::config::*;
use crate::model::fold::{Affine, Folded, FoldedConv, FoldedDense};
use crate::model::params::Linear;
pub use crate::network::Outputs;
use crate::network::{Backend, Network};

/// How the stem's operands go to the bf16 kernel in bf16 mode. Plain: its input (the image)
/// and weights rounded once, like every layer's. [`Split::Full`] (three bf16 products, f32
/// accuracy) costs 2.8× the stem's multiplies, 27 of the 146 ms a batch of 16 (2026-12-21
/// profile). With the direct path to the spectrum at f32 accuracy (see `CpuNet::use_bf16`),
/// split → plain moves the error × max|ref| (AVX-512 BF16, 2026-12-21) 6.3e-3 → 8.0e-3 on
/// the 64² golden, 8.6e-3 → 7.8e-3 at 224², the mean over 16 perturbed inputs 7.4e-3 →
/// 7.5e-3 (64²) and 7.6e-3 → 8.3e-3 (224²), and against f32 on the test subset 2.27e-2 →
/// 2.59e-2 (labels 72/72 both).
const STEM_SPLIT: Split = Split::Plain;

/// Stem im2col row stride (7·7·3 = 147 values, padded to a specialised stride).
const STEM_LDA: usize = 160;

struct PackedDense {
    cin: usize,
    pre: Affine,
    conv1: PackedB,
    conv2: PackedB,
}

struct PackedHead {
    layers: [PackedB; 3],
}

/// RS-Net's weights packed for the CPU kernels.
pub struct CpuNet {
    shapes: Shapes,
    stem: PackedB,
    /// bf16 mode: the stem's weights for the bf16 kernel, in the parts of [`STEM_SPLIT`].
    stem_split: Option<PackedB>,
    block1: Vec<PackedDense>,
    trans_pre: Affine,
    trans: PackedB,
    block2: Vec<PackedDense>,
    reduce1: PackedB,
    reduce2: PackedB,
    fc1: PackedB,
    fc2: PackedB,
    terrain: Option<PackedHead>,
    friction: Option<PackedHead>,
}

/// Intermediate tensors of one image, NCHW like PyTorch's, for parity tests.
#[derive(Default, Debug, Clone)]
pub struct Taps {
    /// After the stem (64 × s × s).
    pub stem: Vec<f32>,
    /// x_8 (128 × s × s).
    pub x8: Vec<f32>,
    /// x_f (160 × s × s).
    pub xf: Vec<f32>,
}

/// The CPU network with its buffers: what the engine runs on the CPU ([`Network`]).
pub struct CpuNetwork {
    /// The packed weights.
    pub net: CpuNet,
    /// The buffers, reused across batches.
    pub ws: Workspace,
}

impl CpuNetwork {
    /// Packs `f` for the CPU.
    pub fn new(f: &Folded) -> CpuNetwork {
        CpuNetwork {
            net: CpuNet::new(f),
            ws: Workspace::default(),
        }
    }
}

impl Network for CpuNetwork {
    fn forward(&mut self, input: &[f32], batch: usize) -> crate::Result<Outputs> {
        Ok(self.net.forward(&mut self.ws, input, batch, None))
    }
    fn backend(&self) -> Backend {
        Backend::Cpu
    }
}

/// Buffers of one forward pass, kept between calls (allocated for the largest batch seen).
#[derive(Default)]
pub struct Workspace {
    conv0: Vec<f32>,
    input_nhwc: Vec<f32>,
    block1: Vec<f32>,
    bott1: Vec<f32>,
    block2: Vec<f32>,
    bott2: Vec<f32>,
    /// The bottlenecks in bf16 (bf16 mode): conv1 writes them, the 3×3 tiles read them.
    bott1_16: Vec<u16>,
    bott2_16: Vec<u16>,
    /// The zero-padded channels-last input split into bf16 high and low parts (bf16 mode).
    input_hi: Vec<u16>,
    input_lo: Vec<u16>,
    r1: Vec<f32>,
    feats: Vec<f32>,
    h1: Vec<f32>,
    head_a: Vec<f32>,
    head_b: Vec<f32>,
    head_out: Vec<f32>,
    xf_stats: Vec<f32>,
    /// One workspace per thread for batches run an image per thread (see
    /// [`CpuNet::forward`]); only their backbone buffers are used.
    lanes: Vec<Workspace>,
    batch_cap: usize,
    input: usize,
}

fn grow<T: Copy + Default>(v: &mut Vec<T>, n: usize) {
    if v.len() < n {
        *v = vec![T::default(); n];
    }
}

/// Length of a zero-bordered bf16 bottleneck of side `w`: the padded image (`w + 2` square)
/// and the 33 pixels the 3×3 conv's last row tile (up to 31 rows past its `w·(w+2)` rows,
/// shifted by up to two padded rows and two pixels) reads past it.
fn bott16_len(w: usize) -> usize {
    let wp = w + 2;
    (wp * wp + 33) * BOTTLENECK
}

impl Workspace {
    /// A new input size makes a new workspace (the input's zero border relies on it).
    fn for_input(&mut self, s: &Shapes) {
        if self.input != s.input {
            *self = Workspace {
                input: s.input,
                ..Default::default()
            };
        }
    }

    /// The buffers of one image's backbone.
    fn ensure_backbone(&mut self, s: &Shapes) {
        self.for_input(s);
        let pad = |side: usize| (side + 2) * (side + 2) + 2 * (side + 2) + 2 * ROW_SLACK;
        let sp = s.input + 6;
        grow(&mut self.input_nhwc, sp * sp * 3);
        grow(&mut self.conv0, s.conv0 * s.conv0 * STEM_CH);
        grow(
            &mut self.block1,
            (s.stem * s.stem + 2 * ROW_SLACK) * BLOCK1_CH,
        );
        grow(&mut self.bott1, pad(s.stem) * BOTTLENECK);
        grow(
            &mut self.block2,
            (s.x8 * s.x8 + 2 * s.x8 + 2 + 2 * ROW_SLACK) * BLOCK2_CH,
        );
        grow(&mut self.bott2, pad(s.x8) * BOTTLENECK);
        grow(
            &mut self.r1,
            (s.reduce1 * s.reduce1 + 2 * s.reduce1 + 2 + 2 * ROW_SLACK) * REDUCE1_CH,
        );
    }

    /// The batch's buffers (features, fully connected layers, heads).
    fn ensure_batch(&mut self, s: &Shapes, batch: usize) {
        self.for_input(s);
        if batch > self.batch_cap {
            self.batch_cap = batch;
            let rows = batch + ROW_SLACK;
            self.feats = vec![0.0; rows * s.flatten()];
            self.h1 = vec![0.0; rows * BANDS];
            self.head_a = vec![0.0; rows * HEAD_HIDDEN[0]];
            self.head_b = vec![0.0; rows * HEAD_HIDDEN[1]];
            self.head_out = vec![0.0; rows * 8];
            self.xf_stats = vec![0.0; batch * XF_STATS];
        }
    }
}

fn pack_conv3x3(c: &FoldedConv, in_segs: &[(usize, usize)]) -> PackedB {
    // k runs tap-major, then over the input channels in segment order.
    let cin: usize = in_segs.iter().map(|s| s.1).sum();
    assert_eq!(cin, c.shape[1]);
    PackedB::new(9 * cin, c.shape[0], &c.bias, |k, o| {
        c.at(o, k % cin, (k / cin) / 3, (k / cin) % 3)
    })
}

fn pack_linear(l: &Linear) -> PackedB {
    PackedB::new(l.inp, l.out, &l.bias, |k, o| l.weight[o * l.inp + k])
}

fn pack_dense(d: &FoldedDense) -> PackedDense {
    let cin = d.conv1.shape[1];
    PackedDense {
        cin,
        pre: d.pre.clone(),
        conv1: PackedB::new(cin, BOTTLENECK, &d.conv1.bias, |k, o| {
            d.conv1.at(o, k, 0, 0)
        }),
        conv2: pack_conv3x3(&d.conv2, &[(0, BOTTLENECK)]),
    }
}

/// The nine taps of a 3×3 conv over rows of width `w` (flattened), as segments of
/// `len` channels starting at channel `c0`, with row stride `lda`.
fn tap_segs(w: usize, lda: usize, chans: &[(usize, usize)]) -> Vec<Seg> {
    let mut v = Vec::new();
    for dy in 0..3 {
        for dx in 0..3 {
            for &(c0, len) in chans {
                v.push(Seg {
                    off: (dy * w + dx) * lda + c0,
                    len,
                });
            }
        }
    }
    v
}

/// The batch split [`CpuNet::forward`] chose (see `CpuNet::split_by_image`).
static SPLIT: std::sync::OnceLock<super::autotune::Choice> = std::sync::OnceLock::new();

/// How batches of two or more images are split over the threads ("image" or "layer") and
/// why, once the first such batch ran (None before).
pub fn split_choice() -> Option<&'static super::autotune::Choice> {
    SPLIT.get()
}

impl CpuNet {
    /// Packs folded weights for the CPU kernels (once, at load).
    pub fn new(f: &Folded) -> CpuNet {
        let s = f.shapes;
        let stem = PackedB::new(49 * 3, STEM_CH, &f.stem.bias, |k, o| {
            f.stem.at(o, k % 3, k / 21, (k / 3) % 7)
        });
        let trans = PackedB::new(BLOCK1_CH, TRANS1_CH, &f.trans_conv.bias, |k, o| {
            f.trans_conv.at(o, k, 0, 0)
        });
        let r2 = s.reduce2;
        // fc1 consumes reduce2's output in H,W,C order here; PyTorch flattens C,H,W.
        let fc1 = PackedB::new(f.fc1.inp, BANDS, &f.fc1.bias, |k, o| {
            let (pix, c) = (k / REDUCE2_CH, k % REDUCE2_CH);
            f.fc1.weight[o * f.fc1.inp + c * r2 * r2 + pix]
        });
        let head = |h: &crate::model::params::Head| PackedHead {
            layers: [0, 1, 2].map(|i| pack_linear(&h.layers[i])),
        };
        CpuNet {
            shapes: s,
            stem,
            stem_split: None,
            block1: f.block1.iter().map(pack_dense).collect(),
            trans_pre: f.trans_pre.clone(),
            trans,
            block2: f.block2.iter().map(pack_dense).collect(),
            reduce1: pack_conv3x3(&f.reduce1, &[(0, TRANS1_CH), (BLOCK2_CH - GROWTH, GROWTH)]),
            reduce2: pack_conv3x3(&f.reduce2, &[(0, REDUCE1_CH)]),
            fc1,
            fc2: pack_linear(&f.fc2),
            terrain: f.terrain.as_ref().map(head),
            friction: f.friction.as_ref().map(head),
        }
    }

    /// Packs folded weights for `precision`: f32 as [`CpuNet::new`], or bf16 on the best
    /// bf16 kernel this CPU has (an error where it has none).
    pub fn with_precision(f: &Folded, precision: Precision) -> crate::Result<CpuNet> {
        let mut net = CpuNet::new(f);
        if let Some(kernel) = Bf16Kernel::for_precision(precision)? {
            net.use_bf16(kernel);
        }
        Ok(net)
    }

    /// Re-packs the layers' weights in bf16 for `kernel`: most of them plain (the stem as
    /// [`STEM_SPLIT`] says), the few whose roundings dominate the output's error kept at f32
    /// accuracy (in f32, or the transition as [`Split::Full`] bf16 products).
    ///
    /// Where the error comes from: x_f (the input of the reduce convs, then the FC layers)
    /// is the transition's output and the last dense layer's, so those, the reduce convs and
    /// the FC layers carry their roundings straight to the spectrum, while every other
    /// layer's are diluted by the layers after it. Measured on AVX-512 BF16 (2026-12-21, each
    /// family of layers in f32 alone, × max|ref| on the 64² golden / 224² golden / the mean
    /// over 8 inputs perturbed by ±2 % around each golden's, against rsnet f32): all in bf16
    /// 1.51e-2 / 1.26e-2 / 1.13e-2, 1.27e-2; reduce1 in f32 9.6e-3, 1.0e-2 (the largest
    /// single share); reduce2 1.07e-2, 1.16e-2; the last dense layer 1.01e-2, 1.10e-2; the
    /// transition 1.18e-2, 1.20e-2; the stem, fc1, fc2 and the other dense layers ≥ 1.06e-2,
    /// 1.13e-2 each (the heads do not touch the spectrum). With all of the direct path at f32
    /// accuracy and the stem in plain bf16: 8.0e-3 / 7.8e-3 / 7.3e-3, 8.3e-3 (max 9.3e-3,
    /// 1.0e-2).
    fn use_bf16(&mut self, kernel: Bf16Kernel) {
        let mut stem = self.stem.clone();
        stem.use_bf16_split(kernel, STEM_SPLIT);
        self.stem_split = Some(stem);
        // The transition on the bf16 kernel at f32 accuracy rather than in f32: its family
        // took 10.7 ms a batch in f32 and 3.7 in bf16 (idle profile, 2026-12-21 16:40; the
        // same fill and x_f statistics in both), so tripling its bf16 GEMM (0.05 GFLOP a
        // patch, ≈ 1.8 ms a batch) is the cheaper (estimated, not timed idle).
        self.trans.use_bf16_split(kernel, Split::Full);
        // reduce1, reduce2, fc1, fc2 and the last dense layer stay in f32 (see above): about
        // 0.3 of the network's 4.1 GFLOP a patch.
        let last = self.block2.len() - 1;
        let mut all: Vec<&mut PackedB> = Vec::new();
        for d in self.block1.iter_mut().chain(&mut self.block2[..last]) {
            all.push(&mut d.conv1);
            all.push(&mut d.conv2);
        }
        for h in self.terrain.iter_mut().chain(&mut self.friction) {
            all.extend(h.layers.iter_mut());
        }
        all.into_iter().for_each(|b| b.use_bf16(kernel));
    }

    /// Stage sizes.
    pub fn shapes(&self) -> Shapes {
        self.shapes
    }

    /// Bytes of packed weights (and biases) this network holds.
    pub fn weight_bytes(&self) -> usize {
        let affine = |a: &Affine| (a.scale.len() + a.shift.len()) * 4;
        let dense = |d: &PackedDense| d.conv1.bytes() + d.conv2.bytes() + affine(&d.pre);
        let head = |h: &PackedHead| h.layers.iter().map(PackedB::bytes).sum::<usize>();
        self.stem.bytes()
            + self.stem_split.as_ref().map_or(0, PackedB::bytes)
            + self.block1.iter().map(dense).sum::<usize>()
            + affine(&self.trans_pre)
            + self.trans.bytes()
            + self.block2.iter().map(dense).sum::<usize>()
            + self.reduce1.bytes()
            + self.reduce2.bytes()
            + self.fc1.bytes()
            + self.fc2.bytes()
            + self.terrain.as_ref().map_or(0, head)
            + self.friction.as_ref().map_or(0, head)
    }

    /// Runs a batch. `input` is `batch × 3 × s × s`, normalised, NCHW (PyTorch's layout).
    /// With `taps`, image 0's intermediate tensors are copied out.
    pub fn forward(
        &self,
        ws: &mut Workspace,
        input: &[f32],
        batch: usize,
        mut taps: Option<&mut Taps>,
    ) -> Outputs {
        let s = self.shapes;
        let img = 3 * s.input * s.input;
        assert_eq!(
            input.len(),
            batch * img,
            "input length does not match batch × 3 × {0} × {0}",
            s.input
        );
        ws.ensure_batch(&s, batch);
        // Two or more images: each thread runs whole images through its own workspace (no
        // fork-join per layer, no imbalance at each layer's last chunks, and each core's
        // caches keep its own image's blocks). A remainder that cannot fill every thread,
        // and batch 1's latency, run an image at a time with each layer split over the threads.
        let lanes = rayon::current_num_threads().min(batch);
        let by_image = if lanes >= 2 && self.split_by_image(ws, input, lanes) {
            batch / lanes * lanes
        } else {
            0
        };
        if by_image > 0 {
            self.backbone_lanes(ws, input, by_image, lanes, taps.as_deref_mut());
        }
        if by_image < batch {
            // This workspace's own backbone buffers, only where an image runs on them.
            ws.ensure_backbone(&s);
        }
        for n in by_image..batch {
            self.backbone(
                ws,
                &input[n * img..(n + 1) * img],
                n,
                if n == 0 { taps.as_deref_mut() } else { None },
            );
        }
        self.fully_connected(ws, batch)
    }

    /// Whether a batch runs an image per thread ("image") rather than each layer split over
    /// the threads ("layer"; both compute the same numbers): `RSNET_CPU_SPLIT` when it names
    /// one, else timed once per process at the first batch of two or more images, a few
    /// milliseconds each on that batch's first `lanes` images (their results are
    /// overwritten by the pass that follows). [`split_choice`] tells what was chosen.
    fn split_by_image(&self, ws: &mut Workspace, input: &[f32], lanes: usize) -> bool {
        use super::autotune::{pick, Candidate, Choice};
        let choice = SPLIT.get_or_init(|| {
            let forced = super::autotune::env_override("RSNET_CPU_SPLIT");
            if forced
                .as_deref()
                .is_some_and(|f| f == "image" || f == "layer")
            {
                let f = forced.unwrap();
                return Choice::fixed(
                    usize::from(f == "layer"),
                    if f == "layer" { "layer" } else { "image" },
                    true,
                );
            }
            let img = 3 * self.shapes.input * self.shapes.input;
            ws.ensure_backbone(&self.shapes);
            let ws = std::cell::RefCell::new(ws);
            let mut c = [
                Candidate::new("image", || {
                    self.backbone_lanes(&mut ws.borrow_mut(), input, lanes, lanes, None)
                }),
                Candidate::new("layer", || {
                    let mut ws = ws.borrow_mut();
                    for n in 0..lanes {
                        self.backbone(&mut ws, &input[n * img..(n + 1) * img], n, None);
                    }
                }),
            ];
            pick(&mut c, std::time::Duration::from_millis(4), None)
        });
        choice.index == 0
    }

    /// Images `0..images` of `input`, each run whole by one of `lanes` threads on its own
    /// workspace (`ws.lanes`), taken in order as the threads free up; their features and
    /// x_f statistics land in `ws`'s batch buffers.
    fn backbone_lanes(
        &self,
        ws: &mut Workspace,
        input: &[f32],
        images: usize,
        lanes: usize,
        taps: Option<&mut Taps>,
    ) {
        use rayon::prelude::*;
        use std::sync::atomic::{AtomicUsize, Ordering};
        use std::sync::Mutex;
        let s = self.shapes;
        let img = 3 * s.input * s.input;
        let flat = s.flatten();
        if ws.lanes.len() < lanes {
            ws.lanes.resize_with(lanes, Workspace::default);
        }
        for l in &mut ws.lanes[..lanes] {
            l.ensure_backbone(&s);
        }
        let feats = SendPtr(ws.feats.as_mut_ptr());
        let stats = SendPtr(ws.xf_stats.as_mut_ptr());
        assert!(ws.feats.len() >= images * flat && ws.xf_stats.len() >= images * XF_STATS);
        let next = AtomicUsize::new(0);
        let taps = Mutex::new(taps);
        let profiling = profile::active();
        let profiles = Mutex::new(Vec::new());
        // The lanes' time is profiled on their threads; none of it goes to the caller's family.
        profile::close();
        ws.lanes[..lanes].par_iter_mut().for_each(|lw| {
            let (feats, stats) = (&feats, &stats);
            let mut run = || {
                serial(|| loop {
                    let n = next.fetch_add(1, Ordering::Relaxed);
                    if n >= images {
                        break;
                    }
                    // SAFETY: `next` hands each image out once, so image n's rows of the
                    // features and statistics (inside the buffers, asserted above) are
                    // written by this lane alone while the others run.
                    let (f, st) = unsafe {
                        (
                            std::slice::from_raw_parts_mut(feats.0.add(n * flat), flat),
                            std::slice::from_raw_parts_mut(stats.0.add(n * XF_STATS), XF_STATS),
                        )
                    };
                    let t = if n == 0 {
                        taps.lock().unwrap().take()
                    } else {
                        None
                    };
                    self.backbone_into(lw, &input[n * img..(n + 1) * img], f, st, t);
                })
            };
            if profiling {
                let ((), p) = profile::isolated(run);
                profiles.lock().unwrap().push(p);
            } else {
                run();
            }
        });
        for p in profiles.into_inner().unwrap() {
            profile::merge(&p, 1.0 / lanes as f64);
        }
    }

    /// Image `n`'s backbone on `ws`, its outputs into `ws`'s batch buffers.
    fn backbone(&self, ws: &mut Workspace, x: &[f32], n: usize, taps: Option<&mut Taps>) {
        let flat = self.shapes.flatten();
        let mut feats = std::mem::take(&mut ws.feats);
        let mut stats = std::mem::take(&mut ws.xf_stats);
        self.backbone_into(
            ws,
            x,
            &mut feats[n * flat..(n + 1) * flat],
            &mut stats[n * XF_STATS..(n + 1) * XF_STATS],
            taps,
        );
        ws.feats = feats;
        ws.xf_stats = stats;
    }

    /// One image's backbone on `ws`'s buffers: reduce2's output (H,W,C) into `feats`,
    /// x_f's statistics into `stats`.
    fn backbone_into(
        &self,
        ws: &mut Workspace,
        x: &[f32],
        feats: &mut [f32],
        stats: &mut [f32],
        taps: Option<&mut Taps>,
    ) {
        let s = self.shapes;
        // Stem: the input, zero-padded by 3 and channels-last, so each im2col row is 7 copies
        // of 21 contiguous values.
        profile::enter(Family::Stem);
        let sp = s.input + 6;
        let hw = s.input * s.input;
        // The 3-pixel border is zero from the allocation (a new input size makes a new
        // workspace) and never written; the interior is all overwritten here.
        for y in 0..s.input {
            for xx in 0..s.input {
                let d = ((y + 3) * sp + xx + 3) * 3;
                for c in 0..3 {
                    ws.input_nhwc[d + c] = x[c * hw + y * s.input + xx];
                }
            }
        }
        if let Some(split) = self.stem_split.as_ref().and_then(PackedB::bf16) {
            self.stem_bf16(ws, split);
        } else {
            self.stem_f32(ws);
        }
        max_pool_3x3_s2(&ws.conv0, s.conv0, &mut ws.block1, s.stem, BLOCK1_CH);

        for d in &self.block1 {
            dense_layer(
                d,
                s.stem,
                BLOCK1_CH,
                &mut ws.block1,
                &mut ws.bott1,
                &mut ws.bott1_16,
            );
        }
        let stem_tap = taps
            .as_ref()
            .map(|_| nchw(&ws.block1, s.stem, BLOCK1_CH, &[(0, STEM_CH)]));

        profile::enter(Family::Transition);
        // Transition: BN+ReLU, 2×2 average pool, then the 1×1 conv (pool and 1×1 conv commute).
        let (sb, xs) = (s.stem, s.x8);
        let b1 = &ws.block1;
        let pre = &self.trans_pre;
        let fill_trans = |row0: usize, rows: usize, dst: &mut [f32]| {
            for r in 0..rows {
                let (y, xx) = ((row0 + r) / xs, (row0 + r) % xs);
                let out = &mut dst[r * BLOCK1_CH..(r + 1) * BLOCK1_CH];
                out.fill(0.0);
                for (dy, dx) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                    let src = &b1[((2 * y + dy) * sb + 2 * xx + dx) * BLOCK1_CH..][..BLOCK1_CH];
                    affine_relu::<true>(src, &pre.scale, &pre.shift, out);
                }
                out.iter_mut().for_each(|v| *v *= 0.25);
            }
        };
        let b2 = SendPtr(ws.block2.as_mut_ptr());
        unsafe {
            gemm(
                xs * xs,
                &[Seg {
                    off: 0,
                    len: BLOCK1_CH,
                }],
                ASource::Fill {
                    lda: BLOCK1_CH,
                    fill: &fill_trans,
                },
                &self.trans,
                false,
                &|r| {
                    let _ = &b2;
                    b2.0.add(r * BLOCK2_CH)
                },
            );
        }
        for d in &self.block2 {
            dense_layer(
                d,
                s.x8,
                BLOCK2_CH,
                &mut ws.block2,
                &mut ws.bott2,
                &mut ws.bott2_16,
            );
        }
        profile::enter(Family::Transition);
        xf_channel_stats(&ws.block2[..xs * xs * BLOCK2_CH], stats);
        if let Some(t) = taps {
            t.stem = stem_tap.unwrap_or_default();
            t.x8 = nchw(&ws.block2, xs, BLOCK2_CH, &[(0, TRANS1_CH)]);
            t.xf = nchw(
                &ws.block2,
                xs,
                BLOCK2_CH,
                &[(0, TRANS1_CH), (BLOCK2_CH - GROWTH, GROWTH)],
            );
        }

        profile::enter(Family::Reduce);
        // reduce1 reads x_f = channels 0..128 and 480..512 of the block-2 buffer in place.
        let r1 = SendPtr(ws.r1.as_mut_ptr());
        let w1 = s.reduce1;
        unsafe {
            gemm(
                w1 * xs,
                &tap_segs(
                    xs,
                    BLOCK2_CH,
                    &[(0, TRANS1_CH), (BLOCK2_CH - GROWTH, GROWTH)],
                ),
                ASource::InPlace {
                    data: &ws.block2,
                    lda: BLOCK2_CH,
                },
                &self.reduce1,
                true,
                &|q| {
                    let _ = &r1;
                    let (y, xx) = (q / xs, q % xs);
                    if xx < w1 {
                        r1.0.add((y * w1 + xx) * REDUCE1_CH)
                    } else {
                        std::ptr::null_mut()
                    }
                },
            );
        }
        let w2 = s.reduce2;
        let feats = SendPtr(feats.as_mut_ptr());
        unsafe {
            gemm(
                w2 * w1,
                &tap_segs(w1, REDUCE1_CH, &[(0, REDUCE1_CH)]),
                ASource::InPlace {
                    data: &ws.r1,
                    lda: REDUCE1_CH,
                },
                &self.reduce2,
                true,
                &|q| {
                    let _ = &feats;
                    let (y, xx) = (q / w1, q % w1);
                    if xx < w2 {
                        feats.0.add((y * w2 + xx) * REDUCE2_CH)
                    } else {
                        std::ptr::null_mut()
                    }
                },
            );
        }
    }

    /// The stem's 7×7 stride-2 conv in f32 into `ws.conv0`: im2col rows of 7 runs of 21.
    fn stem_f32(&self, ws: &mut Workspace) {
        let s = self.shapes;
        let sp = s.input + 6;
        let inp = &ws.input_nhwc;
        let c0 = s.conv0;
        let fill_stem = |row0: usize, rows: usize, dst: &mut [f32]| {
            for r in 0..rows {
                let (oy, ox) = ((row0 + r) / c0, (row0 + r) % c0);
                for kh in 0..7 {
                    let src = ((oy * 2 + kh) * sp + ox * 2) * 3;
                    dst[r * STEM_LDA + kh * 21..r * STEM_LDA + kh * 21 + 21]
                        .copy_from_slice(&inp[src..src + 21]);
                }
            }
        };
        let conv0 = SendPtr(ws.conv0.as_mut_ptr());
        unsafe {
            gemm(
                c0 * c0,
                &[Seg { off: 0, len: 147 }],
                ASource::Fill {
                    lda: STEM_LDA,
                    fill: &fill_stem,
                },
                &self.stem,
                true,
                &|r| {
                    let _ = &conv0;
                    conv0.0.add(r * STEM_CH)
                },
            );
        }
    }

    /// The stem on the bf16 kernel: the padded input split once into bf16 high and low
    /// parts, each im2col row made of the parts `split` asks for (see [`Split`]; plain: the
    /// high part alone).
    fn stem_bf16(&self, ws: &mut Workspace, split: &gemm_bf16::PackedBf16) {
        let s = self.shapes;
        let sp = s.input + 6;
        let n = sp * sp * 3;
        grow(&mut ws.input_hi, n);
        grow(&mut ws.input_lo, n);
        gemm_bf16::split_bf16(&ws.input_nhwc[..n], &mut ws.input_hi, &mut ws.input_lo);
        let (hi, lo) = (&ws.input_hi, &ws.input_lo);
        let c0 = s.conv0;
        let (kp, sp_mode) = (split.kp(), split.split());
        let parts = sp_mode.parts();
        const K: usize = 49 * 3;
        let fill = |row0: usize, rows: usize, dst: &mut [u16]| {
            for r in 0..rows {
                let (oy, ox) = ((row0 + r) / c0, (row0 + r) % c0);
                let d = &mut dst[r * kp..(r + 1) * kp];
                for kh in 0..7 {
                    let src = ((oy * 2 + kh) * sp + ox * 2) * 3;
                    let o = kh * 21;
                    for p in 0..parts {
                        let part = if sp_mode.lo(p).0 { lo } else { hi };
                        d[p * K + o..p * K + o + 21].copy_from_slice(&part[src..src + 21]);
                    }
                }
                d[parts * K..].fill(0);
            }
        };
        let conv0 = SendPtr(ws.conv0.as_mut_ptr());
        unsafe {
            gemm16(
                c0 * c0,
                Rows16::Fill(&fill),
                split,
                true,
                Out16::F32(&|r| {
                    let _ = &conv0;
                    conv0.0.add(r * STEM_CH)
                }),
            );
        }
    }

    fn fully_connected(&self, ws: &mut Workspace, batch: usize) -> Outputs {
        let s = self.shapes;
        profile::enter(Family::Fc1);
        linear(&ws.feats, s.flatten(), &self.fc1, true, &mut ws.h1, batch);
        profile::enter(Family::Fc2);
        let mut spectrum = vec![0.0f32; (batch + ROW_SLACK) * BANDS];
        linear(&ws.h1, BANDS, &self.fc2, true, &mut spectrum, batch);
        profile::enter(Family::Heads);
        let mut run_head = |h: &PackedHead| -> Vec<f32> {
            linear(&spectrum, BANDS, &h.layers[0], false, &mut ws.head_a, batch);
            gelu(&mut ws.head_a[..batch * HEAD_HIDDEN[0]]);
            linear(
                &ws.head_a,
                HEAD_HIDDEN[0],
                &h.layers[1],
                false,
                &mut ws.head_b,
                batch,
            );
            gelu(&mut ws.head_b[..batch * HEAD_HIDDEN[1]]);
            let k = h.layers[2].n;
            let mut out = vec![0.0; (batch + ROW_SLACK) * k];
            linear(
                &ws.head_b,
                HEAD_HIDDEN[1],
                &h.layers[2],
                false,
                &mut out,
                batch,
            );
            out.truncate(batch * k);
            out
        };
        let terrain_probs = self.terrain.as_ref().map(|h| {
            let mut logits = run_head(h);
            let k = h.layers[2].n;
            logits.chunks_mut(k).for_each(softmax);
            logits
        });
        let friction = self.friction.as_ref().map(&mut run_head);
        spectrum.truncate(batch * BANDS);
        profile::close();
        Outputs {
            batch,
            spectrum,
            terrain_probs,
            friction,
            xf_stats: ws.xf_stats[..batch * XF_STATS].to_vec(),
        }
    }
}

/// `out[r] = act(a[r]·W + b)` for `rows` rows of width `k` (buffers carry `ROW_SLACK` rows).
fn linear(a: &[f32], k: usize, w: &PackedB, relu: bool, out: &mut [f32], rows: usize) {
    assert_eq!(w.k, k);
    let n = w.n;
    let o = SendPtr(out.as_mut_ptr());
    unsafe {
        gemm(
            rows,
            &[Seg { off: 0, len: k }],
            ASource::InPlace { data: a, lda: k },
            w,
            relu,
            &|r| {
                let _ = &o;
                o.0.add(r * n)
            },
        );
    }
}

/// One dense layer on a block buffer of side `w` and row stride `ldb`:
/// conv1 (pre-activated input, norm2 folded, ReLU) into the zero-bordered bottleneck,
/// then conv2 (3×3) into the layer's 32-channel slice of the block buffer.
fn dense_layer(
    d: &PackedDense,
    w: usize,
    ldb: usize,
    block: &mut [f32],
    bott: &mut [f32],
    bott16: &mut Vec<u16>,
) {
    if let (Some(c1), Some(c2)) = (d.conv1.bf16(), d.conv2.bf16()) {
        return dense_layer_bf16(d, c1, c2, w, ldb, block, bott16);
    }
    let cin = d.cin;
    let lda = if cin <= 256 { 256 } else { 512 };
    let blk = &*block;
    let fill = |row0: usize, rows: usize, dst: &mut [f32]| {
        for r in 0..rows {
            affine_relu::<false>(
                &blk[(row0 + r) * ldb..],
                &d.pre.scale,
                &d.pre.shift,
                &mut dst[r * lda..][..cin],
            );
        }
    };
    profile::enter(Family::Dense1x1);
    let wp = w + 2;
    let bp = SendPtr(bott.as_mut_ptr());
    unsafe {
        gemm(
            w * w,
            &[Seg { off: 0, len: cin }],
            ASource::Fill { lda, fill: &fill },
            &d.conv1,
            true,
            &|r| {
                let _ = &bp;
                bp.0.add(((r / w + 1) * wp + r % w + 1) * BOTTLENECK)
            },
        );
    }
    profile::enter(Family::Dense3x3);
    let out = SendPtr(block.as_mut_ptr());
    unsafe {
        gemm(
            w * wp,
            &tap_segs(wp, BOTTLENECK, &[(0, BOTTLENECK)]),
            ASource::InPlace {
                data: bott,
                lda: BOTTLENECK,
            },
            &d.conv2,
            false,
            &|q| {
                let _ = &out;
                let (y, x) = (q / wp, q % wp);
                if x < w {
                    out.0.add((y * w + x) * ldb + cin)
                } else {
                    std::ptr::null_mut()
                }
            },
        );
    }
}

/// [`dense_layer`] in bf16: conv1's A rows are the pre-activation rounded to bf16 as they
/// are made, its epilogue writes the bottleneck in bf16, and the 3×3 conv's tiles read that
/// zero-bordered buffer in place, each tap a shifted window (no im2col).
#[allow(clippy::too_many_arguments)]
fn dense_layer_bf16(
    d: &PackedDense,
    conv1: &gemm_bf16::PackedBf16,
    conv2: &gemm_bf16::PackedBf16,
    w: usize,
    ldb: usize,
    block: &mut [f32],
    bott: &mut Vec<u16>,
) {
    let cin = d.cin;
    let kp = conv1.kp();
    let wp = w + 2;
    grow(bott, bott16_len(w));
    let blk = &*block;
    let fill = |row0: usize, rows: usize, dst: &mut [u16]| {
        for r in 0..rows {
            gemm_bf16::affine_relu_bf16(
                &blk[(row0 + r) * ldb..][..cin],
                &d.pre.scale,
                &d.pre.shift,
                &mut dst[r * kp..(r + 1) * kp],
            );
        }
    };
    profile::enter(Family::Dense1x1);
    let bp = SendPtr(bott.as_mut_ptr());
    unsafe {
        gemm16(
            w * w,
            Rows16::Fill(&fill),
            conv1,
            true,
            Out16::Bf16(&|r| {
                let _ = &bp;
                bp.0.add(((r / w + 1) * wp + r % w + 1) * BOTTLENECK)
            }),
        );
    }
    profile::enter(Family::Dense3x3);
    // k runs tap-major, then over the bottleneck's channels (as `pack_conv3x3` packs it).
    let koffs: Vec<usize> = (0..9)
        .flat_map(|t| {
            let tap = ((t / 3) * wp + t % 3) * BOTTLENECK;
            (0..BOTTLENECK / K_STEP).map(move |c| tap + c * K_STEP)
        })
        .collect();
    let out = SendPtr(block.as_mut_ptr());
    unsafe {
        gemm16(
            w * wp,
            Rows16::InPlace {
                data: bott,
                lda: BOTTLENECK,
                koffs: &koffs,
            },
            conv2,
            false,
            Out16::F32(&|q| {
                let _ = &out;
                let (y, x) = (q / wp, q % wp);
                if x < w {
                    out.0.add((y * w + x) * ldb + cin)
                } else {
                    std::ptr::null_mut()
                }
            }),
        );
    }
}

/// 3×3, stride 2, pad 1 max pool of `src` (side `w`, 64 channels) into channels 0..64 of
/// `dst` (side `wo`, stride `ldd`). Inputs are post-ReLU (≥ 0), and every window holds at
/// least one real pixel, so skipping the padding equals padding with −∞.
fn max_pool_3x3_s2(src: &[f32], w: usize, dst: &mut [f32], wo: usize, ldd: usize) {
    use rayon::prelude::*;
    let row = |(oy, row): (usize, &mut [f32])| {
        for ox in 0..wo {
            let o = &mut row[ox * ldd..ox * ldd + STEM_CH];
            o.fill(f32::NEG_INFINITY);
            for iy in (2 * oy).saturating_sub(1)..(2 * oy + 2).min(w) {
                for ix in (2 * ox).saturating_sub(1)..(2 * ox + 2).min(w) {
                    let s = &src[(iy * w + ix) * STEM_CH..][..STEM_CH];
                    for c in 0..STEM_CH {
                        o[c] = o[c].max(s[c]);
                    }
                }
            }
        }
    };
    if work_threads() == 1 {
        dst.chunks_mut(wo * ldd).take(wo).enumerate().for_each(row);
    } else {
        dst.par_chunks_mut(wo * ldd)
            .take(wo)
            .enumerate()
            .for_each(row);
    }
}

/// x_f's per-channel mean and population standard deviation over its pixels (two passes:
/// the one-pass formula loses digits when the mean is large against the spread). `block2`
/// is the channels-last block-2 buffer of one image; x_f is its channels 0..128 and the
/// last 32.
fn xf_channel_stats(block2: &[f32], out: &mut [f32]) {
    let pixels = block2.len() / BLOCK2_CH;
    let inv = 1.0 / pixels as f32;
    // x_f's channels of one pixel, contiguous: each channel's sums still run over the pixels
    // in order (the same sums as a loop per channel), but the pixel rows are read once and
    // in order, and the channel loop vectorises.
    let mut mean = [0.0f32; FUSE_CH];
    for p in block2.chunks_exact(BLOCK2_CH) {
        for (c0, src) in xf_halves(p) {
            mean[c0..c0 + src.len()]
                .iter_mut()
                .zip(src)
                .for_each(|(m, v)| *m += v);
        }
    }
    mean.iter_mut().for_each(|m| *m *= inv);
    let mut var = [0.0f32; FUSE_CH];
    for p in block2.chunks_exact(BLOCK2_CH) {
        for (c0, src) in xf_halves(p) {
            var[c0..c0 + src.len()]
                .iter_mut()
                .zip(&mean[c0..])
                .zip(src)
                .for_each(|((s, m), v)| *s += (v - m) * (v - m));
        }
    }
    for c in 0..FUSE_CH {
        out[c] = mean[c];
        out[FUSE_CH + c] = (var[c] * inv).sqrt();
    }
}

/// x_f's two channel ranges of one block-2 pixel, with their first x_f channel.
fn xf_halves(p: &[f32]) -> [(usize, &[f32]); 2] {
    [(0, &p[..TRANS1_CH]), (TRANS1_CH, &p[BLOCK2_CH - GROWTH..])]
}

/// Copies channel segments of a channels-last buffer (side `w`, stride `ld`) out as CHW.
fn nchw(buf: &[f32], w: usize, ld: usize, segs: &[(usize, usize)]) -> Vec<f32> {
    let c_total: usize = segs.iter().map(|s| s.1).sum();
    let mut out = vec![0.0; c_total * w * w];
    let mut c_out = 0;
    for &(c0, len) in segs {
        for c in 0..len {
            for p in 0..w * w {
                out[(c_out + c) * w * w + p] = buf[p * ld + c0 + c];
            }
        }
        c_out += len;
    }
    out
}

/// Exact (erf) GELU, PyTorch's default.
pub fn gelu(v: &mut [f32]) {
    for x in v {
        *x = 0.5 * *x * (1.0 + libm::erff(*x * std::f32::consts::FRAC_1_SQRT_2));
    }
}

/// In-place softmax.
pub fn softmax(v: &mut [f32]) {
    let m = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let mut sum = 0.0;
    for x in v.iter_mut() {
        *x = (*x - m).exp();
        sum += *x;
    }
    v.iter_mut().for_each(|x| *x /= sum);
}
