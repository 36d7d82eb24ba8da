//! The RS-Net forward pass on the GPU: weights packed from [`Folded`] and uploaded once,
//! pipelines compiled once, buffers and bind groups built once per batch size, then every
//! forward is one input upload, one command buffer with one compute pass (the whole
//! network), one copy of the outputs (spectrum and heads, plus timestamps) into a staging
//! buffer, one submission and one readback. Batches larger than the binding limits allow
//! run in chunks, one such pass each.
//!
//! Activations are channels-last over the whole batch. The dense blocks grow in place: each
//! layer's conv2 writes its 32 channels into their slice of one block buffer. BN before a
//! conv and the transition's average pool are applied in the conv's loads; biases,
//! ReLU and GELU in the epilogues. Schedule (dispatches per pass): stem conv, max pool,
//! 2 per dense layer (conv1, conv2) × 18, transition, reduce1, reduce2, fc1, fc2
//! = 43, plus 3 per head and 1 softmax for the terrain head (50 with both heads), plus
//! one reduction for each GEMM split over k to fill the device (`tiling::gemm_tiling`).
//! The kernels come in the adapter's tile set (`tiling::tile_set_for`).

use super::context::GpuContext;
use super::failure::{read_mapped, scoped, staging, FailureKind, GpuFailure};
use super::kernels::*;
use super::pack::*;
use super::pipelines::{Pipelines, ShaderChecks};
use super::tiling::{
    balanced_chunk, chunk_size, chunks, round_up, splitk_scratch_floats, ChunkLimits, PassBytes,
    TileSet, Tiling,
};
use crate::cpu::Outputs;
use crate::model::config::*;
use crate::model::fold::Folded;
use std::collections::HashMap;
use std::sync::Arc;

/// Row stride of the spectrum and fc1 outputs on the device (1550 rounded to vec4s).
pub const BANDS_LD: usize = BANDS.div_ceil(4) * 4;
/// The most patches one pass holds, whatever the limits allow (bounds device memory).
pub const CHUNK_CAP: usize = 128;

struct GpuDense {
    cin: usize,
    pre: wgpu::Buffer,
    conv1: GpuGemm,
    conv2: GpuGemm,
}

/// Timing and shape of the last forward call.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassStats {
    /// Dispatches in one pass (one chunk).
    pub dispatches_per_pass: usize,
    /// Passes (chunks) the call ran.
    pub passes: usize,
    /// GPU time of the passes from timestamp queries (ms), when the adapter has them.
    pub kernel_ms: Option<f64>,
    /// Workgroups of all dispatches of one pass.
    pub workgroups_per_pass: u64,
    /// Workgroups of the pass's smallest dispatch (what occupancy work raises).
    pub min_workgroups: u64,
    /// Median workgroups per dispatch of one pass.
    pub median_workgroups: u64,
}

struct Plan {
    batch: usize,
    input: wgpu::Buffer,
    out: wgpu::Buffer,
    out_floats: usize,
    staging: wgpu::Buffer,
    timestamps: Option<(wgpu::QuerySet, wgpu::Buffer, u64)>,
    dispatches: Vec<Dispatch>,
    // Intermediate buffers and the uniform buffer, kept alive with their bind groups.
    _keep: Vec<wgpu::Buffer>,
}

/// RS-Net resident on a GPU.
pub struct GpuNet {
    ctx: Arc<GpuContext>,
    shapes: Shapes,
    pipes: Pipelines,
    dummy: wgpu::Buffer,
    stem: GpuGemm,
    block1: Vec<GpuDense>,
    trans_pre: wgpu::Buffer,
    trans: GpuGemm,
    block2: Vec<GpuDense>,
    reduce1: GpuGemm,
    reduce2: GpuGemm,
    fc1: GpuGemm,
    fc2: GpuGemm,
    terrain: Option<[GpuGemm; 3]>,
    friction: Option<[GpuGemm; 3]>,
    plans: HashMap<usize, Plan>,
    chunk: usize,
    last: PassStats,
    /// Tile set and split-K target of every GEMM.
    tiling: Tiling,
    /// Partial sums of the GEMMs split over k (`splitk_scratch_floats`; 4 floats when
    /// nothing is split).
    splitk: wgpu::Buffer,
    /// Host staging of the channels-last input, reused across passes.
    host_in: Vec<f32>,
}

/// Fills `st`'s workgroup counts from `plan`'s dispatches.
fn workgroup_stats(st: &mut PassStats, plan: &Plan) {
    let mut g: Vec<u64> = plan
        .dispatches
        .iter()
        .map(|d| groups_of(d.groups))
        .collect();
    g.sort_unstable();
    st.workgroups_per_pass = g.iter().sum();
    st.min_workgroups = g.first().copied().unwrap_or(0);
    st.median_workgroups = g.get(g.len() / 2).copied().unwrap_or(0);
}

/// NCHW patches of `hw` pixels → channels-last with the 3 channels padded to 4 (the stem's
/// vec4 loads), into `out` (reused across passes).
fn to_nhwc4(x: &[f32], hw: usize, out: &mut Vec<f32>) {
    let n = x.len() / (3 * hw);
    out.clear();
    out.resize(n * hw * 4, 0.0);
    for (src, dst) in x.chunks_exact(3 * hw).zip(out.chunks_exact_mut(hw * 4)) {
        for p in 0..hw {
            dst[p * 4] = src[p];
            dst[p * 4 + 1] = src[hw + p];
            dst[p * 4 + 2] = src[2 * hw + p];
        }
    }
}

fn groups_of(g: [u32; 3]) -> u64 {
    g.iter().map(|&x| x as u64).product()
}

/// fc1's input row stride: the flattened features rounded to vec4s.
fn feats_ld(s: &Shapes) -> usize {
    round_up(s.flatten(), 4)
}

/// Where each output of a pass of `n` patches lies in the output buffer (floats): the one
/// place the offsets are computed, for the kernels that write them and the readback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct OutputLayout {
    /// Patches in the pass.
    pub n: usize,
    /// Terrain classes (0 without a terrain head).
    pub k_terrain: usize,
}

impl OutputLayout {
    /// Spectra: `n` rows of [`BANDS_LD`] (the first [`BANDS`] used).
    pub fn spectrum(self) -> usize {
        0
    }
    /// Terrain probabilities: `n × k_terrain`.
    pub fn terrain(self) -> usize {
        self.n * BANDS_LD
    }
    /// Friction: `n` values.
    pub fn friction(self) -> usize {
        self.terrain() + self.n * self.k_terrain
    }
    /// x_f statistics: `n × XF_STATS`.
    pub fn stats(self) -> usize {
        self.friction() + self.n
    }
    /// Floats of the whole buffer.
    pub fn total(self) -> usize {
        self.stats() + self.n * XF_STATS
    }
}

/// Floats per patch of each activation buffer of a pass (buffers are `n ×` these).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct PatchFloats {
    /// Channels-last input, 3 channels padded to 4.
    pub input: usize,
    /// The stem's output, later each dense layer's bottleneck.
    pub scratch: usize,
    /// Dense block 1 (grown in place).
    pub block1: usize,
    /// Dense block 2 (grown in place).
    pub block2: usize,
    /// reduce1's output.
    pub reduce1: usize,
    /// fc1's input row (reduce2's output, padded to vec4s).
    pub features: usize,
    /// fc1's output.
    pub fc1: usize,
    /// The heads' hidden layers.
    pub heads: usize,
    /// The output buffer ([`OutputLayout`]).
    pub outputs: usize,
}

impl PatchFloats {
    /// The buffers of a network with `s`'s shapes and a `k_terrain`-class head.
    pub fn new(s: &Shapes, k_terrain: usize) -> PatchFloats {
        PatchFloats {
            input: s.input * s.input * 4,
            scratch: (s.conv0 * s.conv0 * STEM_CH).max(s.stem * s.stem * BOTTLENECK),
            block1: s.stem * s.stem * BLOCK1_CH,
            block2: s.x8 * s.x8 * BLOCK2_CH,
            reduce1: s.reduce1 * s.reduce1 * REDUCE1_CH,
            features: feats_ld(s),
            fc1: BANDS_LD,
            heads: HEAD_HIDDEN[0] + HEAD_HIDDEN[1],
            outputs: OutputLayout { n: 1, k_terrain }.total(),
        }
    }

    /// Floats per patch of every buffer of a pass, the readback staging of the outputs
    /// included (what the memory budget counts).
    pub fn total(&self) -> usize {
        self.input
            + self.scratch
            + self.block1
            + self.block2
            + self.reduce1
            + self.features
            + self.fc1
            + self.heads
            + 2 * self.outputs
    }

    /// The largest buffer's floats per patch (what the binding limit caps).
    pub fn largest(&self) -> usize {
        [
            self.input,
            self.scratch,
            self.block1,
            self.block2,
            self.reduce1,
            self.features,
            self.fc1,
            self.heads,
            self.outputs,
        ]
        .into_iter()
        .max()
        .unwrap_or(0)
    }
}

/// The activation and output buffers of one pass, as the op builders bind them.
struct PassBuffers<'a> {
    input: &'a wgpu::Buffer,
    scratch: &'a wgpu::Buffer,
    block1: &'a wgpu::Buffer,
    block2: &'a wgpu::Buffer,
    r1: &'a wgpu::Buffer,
    feats: &'a wgpu::Buffer,
    h1: &'a wgpu::Buffer,
    head_a: &'a wgpu::Buffer,
    head_b: &'a wgpu::Buffer,
    out: &'a wgpu::Buffer,
}

/// A dense layer's conv1 geometry (1×1, BN + ReLU on the loads, into the bottleneck) over a
/// `side`² input of `cin` channels at pixel stride `ldi`: the default the other convs adapt.
fn dense_geom(n: usize, side: usize, ldi: usize, cin: usize) -> ConvGeom {
    ConvGeom {
        batch: n,
        hi: side,
        wi: side,
        ldi,
        seg0_len: cin,
        seg0_off: 0,
        seg1_off: 0,
        cin_pad: cin,
        kw: 1,
        stride: 1,
        pad: 0,
        ho: side,
        wo: side,
        ldo: BOTTLENECK,
        co0: 0,
        out_img_stride: side * side * BOTTLENECK,
        out_base: 0,
        mode: MODE_PRE,
        act: Act::Relu,
    }
}

/// How a [`GpuNet`] is built (the defaults come from the environment).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuNetOptions {
    /// How the shader modules are compiled; `None`: [`ShaderChecks::from_env`].
    pub checks: Option<ShaderChecks>,
    /// Device memory (bytes) the network may use for its weights and one pass; the patches
    /// per pass are capped so both fit. `None`: the context's
    /// ([`GpuContext::memory_budget`]: `RSNET_GPU_MEMORY_MB`, or half the host's available
    /// memory on an adapter that shares it).
    pub memory_budget: Option<u64>,
    /// The kernels' tile set; `None`: `RSNET_GPU_TILES` (`standard`, `small`) when set, else
    /// the adapter's ([`GpuContext::tiles`]). Forcing the standard tiles on an adapter
    /// below them is an `Unavailable` error naming the short limit.
    pub tiles: Option<TileSet>,
    /// Workgroups a dispatch should have to fill the device; GEMMs with fewer tiles are
    /// split over k (`tiling::gemm_tiling`). `None`: `RSNET_GPU_TARGET_WORKGROUPS`, else
    /// by device type (`tiling::default_target_workgroups`: 264 on a discrete card, 1 — no
    /// split — on a CPU driver). Clamped to 1..=`tiling::MAX_TARGET_WORKGROUPS`.
    pub target_workgroups: Option<u32>,
}

/// The tiling `opts` and the environment ask for on `ctx`.
fn tiling_for(ctx: &GpuContext, opts: &GpuNetOptions) -> Result<Tiling, GpuFailure> {
    let bad_env = |e: String| GpuFailure::new(FailureKind::Unavailable, e);
    let forced = match opts.tiles {
        Some(t) => Some(t),
        None => match std::env::var("RSNET_GPU_TILES") {
            Ok(v) => TileSet::parse(&v).map_err(bad_env)?,
            Err(_) => None,
        },
    };
    let set = match forced {
        None => ctx.tiles,
        Some(t) => super::tiling::tile_set_for(&ctx.limits, Some(t)).map_err(|short| {
            GpuFailure::short_limit(
                format!(
                    "the {} tiles were asked for, but adapter {} offers {short}",
                    t.name(),
                    ctx.info.name
                ),
                short,
            )
        })?,
    };
    let target_workgroups = match opts.target_workgroups {
        Some(n) => n.clamp(1, super::tiling::MAX_TARGET_WORKGROUPS),
        None => super::tiling::default_target_workgroups(
            ctx.info.device_type,
            std::env::var("RSNET_GPU_TARGET_WORKGROUPS").ok().as_deref(),
        )
        .map_err(bad_env)?,
    };
    Ok(Tiling {
        set,
        target_workgroups,
    })
}

impl GpuNet {
    /// Packs and uploads the weights, compiles the pipelines. An error when a weight
    /// buffer exceeds the adapter's binding limit (say, fc1 at a very large input size).
    pub fn new(ctx: Arc<GpuContext>, f: &Folded) -> Result<GpuNet, GpuFailure> {
        GpuNet::with_options(ctx, f, GpuNetOptions::default())
    }

    /// As [`GpuNet::new`], with `opts`.
    pub fn with_options(
        ctx: Arc<GpuContext>,
        f: &Folded,
        opts: GpuNetOptions,
    ) -> Result<GpuNet, GpuFailure> {
        let s = f.shapes;
        let tiling = tiling_for(&ctx, &opts)?;
        let net = scoped(&ctx, || {
            let (d, q) = (&ctx.device, &ctx.queue);
            let dense = |layers: &[crate::model::fold::FoldedDense], b: &str| {
                layers
                    .iter()
                    .enumerate()
                    .map(|(i, l)| GpuDense {
                        cin: l.conv1.shape[1],
                        pre: upload(d, q, &format!("{b}.{i}.pre"), &pack_affine(&l.pre)),
                        conv1: GpuGemm::new(d, q, &format!("{b}.{i}.conv1"), &pack_conv(&l.conv1)),
                        conv2: GpuGemm::new(d, q, &format!("{b}.{i}.conv2"), &pack_conv(&l.conv2)),
                    })
                    .collect::<Vec<_>>()
            };
            let head = |h: &crate::model::params::Head| {
                [0, 1, 2].map(|i| GpuGemm::new(d, q, "head", &pack_linear(&h.layers[i])))
            };
            let net = GpuNet {
                shapes: s,
                pipes: Pipelines::new(opts.checks.unwrap_or_else(ShaderChecks::from_env)),
                dummy: upload(d, q, "dummy", &[0.0; 4]),
                stem: GpuGemm::new(d, q, "stem", &pack_conv(&f.stem)),
                block1: dense(&f.block1, "block1"),
                trans_pre: upload(d, q, "trans.pre", &pack_affine(&f.trans_pre)),
                trans: GpuGemm::new(d, q, "trans", &pack_conv(&f.trans_conv)),
                block2: dense(&f.block2, "block2"),
                reduce1: GpuGemm::new(d, q, "reduce1", &pack_conv(&f.reduce1)),
                reduce2: GpuGemm::new(d, q, "reduce2", &pack_conv(&f.reduce2)),
                fc1: GpuGemm::new(
                    d,
                    q,
                    "fc1",
                    &pack_linear_mapped(&f.fc1, fc1_map(s.reduce2, REDUCE2_CH)),
                ),
                fc2: GpuGemm::new(d, q, "fc2", &pack_linear(&f.fc2)),
                terrain: f.terrain.as_ref().map(head),
                friction: f.friction.as_ref().map(head),
                plans: HashMap::new(),
                chunk: 1,
                last: PassStats::default(),
                tiling,
                splitk: storage(
                    d,
                    "splitk partial sums",
                    splitk_scratch_floats(tiling),
                    wgpu::BufferUsages::empty(),
                ),
                host_in: Vec::new(),
                ctx: ctx.clone(),
            };
            net
        })?;
        let mut net = net;
        let lim = &ctx.limits;
        let bytes = net.pass_bytes();
        net.chunk = chunk_size(
            bytes,
            ChunkLimits {
                max_binding: lim.max_storage_buffer_binding_size,
                max_buffer: lim.max_buffer_size,
                budget: opts.memory_budget.or(ctx.memory_budget),
                cap: CHUNK_CAP,
            },
        )
        .map_err(|e| {
            let kind = match e {
                super::tiling::ChunkError::Budget { .. } => FailureKind::OutOfMemory,
                super::tiling::ChunkError::Binding { .. } => FailureKind::Unavailable,
            };
            GpuFailure::new(kind, format!("on {}: {e}", ctx.info.name))
        })?;
        let binding = ctx.limits.max_storage_buffer_binding_size;
        if net.fc1.bytes() > binding {
            return Err(GpuFailure::new(
                FailureKind::Other,
                format!(
                    "fc1's weights are {} MiB; adapter {} binds at most {} MiB per buffer",
                    net.fc1.bytes() >> 20,
                    ctx.info.name,
                    binding >> 20
                ),
            ));
        }
        // Compile every pipeline now, so the first pass does not pay for it.
        scoped(&ctx, || {
            let split = net.tiling.target_workgroups > 1;
            for k in super::net_kernels::network(net.tiling.set, split) {
                net.pipes.get(&ctx.device, k);
            }
        })?;
        Ok(net)
    }

    /// The device context.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// How the network's shader modules were compiled.
    pub fn shader_checks(&self) -> ShaderChecks {
        self.pipes.checks()
    }

    /// The tile set and split-K target the GEMMs are tiled with.
    pub fn tiling(&self) -> Tiling {
        self.tiling
    }

    /// Patches per pass (from the binding limits and the memory budget; see
    /// [`GpuNet::set_max_chunk`]).
    pub fn max_chunk(&self) -> usize {
        self.chunk
    }

    /// What a pass needs on the device: the largest buffer and all buffers per patch, and
    /// the resident weights (with the parameter blocks of the most ops a pass records).
    pub fn pass_bytes(&self) -> PassBytes {
        let kt = self.terrain.as_ref().map_or(0, |h| h[2].n);
        let pp = PatchFloats::new(&self.shapes, kt);
        let gemm = |g: &GpuGemm| g.w.size() + g.bias.size();
        let dense = |l: &GpuDense| l.pre.size() + gemm(&l.conv1) + gemm(&l.conv2);
        let heads = |h: &Option<[GpuGemm; 3]>| h.as_ref().map_or(0, |h| h.iter().map(gemm).sum());
        let weights = [
            &self.stem,
            &self.trans,
            &self.reduce1,
            &self.reduce2,
            &self.fc1,
            &self.fc2,
        ]
        .into_iter()
        .map(gemm)
        .sum::<u64>()
            + self
                .block1
                .iter()
                .chain(&self.block2)
                .map(dense)
                .sum::<u64>()
            + self.trans_pre.size()
            + heads(&self.terrain)
            + heads(&self.friction)
            + self.splitk.size();
        // 128 parameter slots of 256 bytes (a pass records 51 dispatches, and a reduction
        // per split GEMM: at most 2 × 51) and the timestamps.
        let params = 128 * 256 + 64;
        PassBytes {
            largest_per_patch: pp.largest() as u64 * 4,
            total_per_patch: pp.total() as u64 * 4,
            fixed: weights + params,
        }
    }

    /// Lowers the patches per pass (tests use it to exercise chunking at small sizes).
    pub fn set_max_chunk(&mut self, n: usize) {
        self.chunk = self.chunk.min(n.max(1));
    }

    /// Timing and dispatch count of the last [`GpuNet::forward`].
    pub fn last_stats(&self) -> PassStats {
        self.last
    }

    /// Runs a batch: `input` is `batch × 3 × s × s`, normalised, NCHW. Same outputs as
    /// [`crate::cpu::CpuNet::forward`].
    pub fn forward(&mut self, input: &[f32], batch: usize) -> Result<Outputs, GpuFailure> {
        let s = self.shapes;
        let img = 3 * s.input * s.input;
        assert_eq!(input.len(), batch * img, "input length");
        let mut out = Outputs {
            batch,
            spectrum: Vec::with_capacity(batch * BANDS),
            terrain_probs: self.terrain.as_ref().map(|_| Vec::new()),
            friction: self.friction.as_ref().map(|_| Vec::new()),
            xf_stats: Vec::with_capacity(batch * XF_STATS),
        };
        let mut stats = PassStats::default();
        // Equal chunks (the last one shorter by less than the number of chunks runs on the
        // same plan, its spare rows unread): one plan, one set of buffers, per batch size.
        let m = balanced_chunk(batch, self.chunk);
        for (start, n) in chunks(batch, m) {
            let (o, ms, d) = self.run_chunk(&input[start * img..(start + n) * img], n, m)?;
            out.spectrum.extend_from_slice(&o.spectrum);
            out.xf_stats.extend_from_slice(&o.xf_stats);
            if let (Some(a), Some(b)) = (out.terrain_probs.as_mut(), o.terrain_probs) {
                a.extend(b);
            }
            if let (Some(a), Some(b)) = (out.friction.as_mut(), o.friction) {
                a.extend(b);
            }
            stats.passes += 1;
            stats.dispatches_per_pass = stats.dispatches_per_pass.max(d);
            stats.kernel_ms = ms.map(|m| stats.kernel_ms.unwrap_or(0.0) + m);
        }
        if let Some(plan) = self.plans.get(&m) {
            workgroup_stats(&mut stats, plan);
        }
        self.last = stats;
        Ok(out)
    }

    /// Runs `n` patches on the plan for `m ≥ n` (rows past `n` compute stale inputs and are
    /// not read).
    fn run_chunk(
        &mut self,
        x: &[f32],
        n: usize,
        m: usize,
    ) -> Result<(Outputs, Option<f64>, usize), GpuFailure> {
        debug_assert!(n <= m);
        let s = self.shapes;
        let ctx = self.ctx.clone();
        // NCHW → channels-last with the 3 channels padded to 4 (vec4 loads in the stem).
        let hw = s.input * s.input;
        let mut nhwc = std::mem::take(&mut self.host_in);
        to_nhwc4(&x[..n * 3 * hw], hw, &mut nhwc);
        let (out_floats, ts_at) = scoped(&ctx, || {
            self.ensure_plan(m);
            let plan = &self.plans[&m];
            ctx.queue
                .write_buffer(&plan.input, 0, bytemuck::cast_slice(&nhwc));
            self.host_in = std::mem::take(&mut nhwc);
            let mut enc = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("rsnet forward"),
                });
            {
                let tw =
                    plan.timestamps
                        .as_ref()
                        .map(|(q, _, _)| wgpu::ComputePassTimestampWrites {
                            query_set: q,
                            beginning_of_pass_write_index: Some(0),
                            end_of_pass_write_index: Some(1),
                        });
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("rsnet network"),
                    timestamp_writes: tw,
                });
                record(&ctx.device, &mut self.pipes, &mut pass, &plan.dispatches);
            }
            let out_bytes = (plan.out_floats * 4) as u64;
            enc.copy_buffer_to_buffer(&plan.out, 0, &plan.staging, 0, out_bytes);
            let mut ts_at = None;
            if let Some((q, resolve, at)) = &plan.timestamps {
                enc.resolve_query_set(q, 0..2, resolve, 0);
                enc.copy_buffer_to_buffer(resolve, 0, &plan.staging, *at, 16);
                ts_at = Some(*at);
            }
            ctx.queue.submit([enc.finish()]);
            (plan.out_floats, ts_at)
        })?;
        let plan = &self.plans[&m];
        let total = ts_at.map_or((out_floats * 4) as u64, |a| a + 16);
        let bytes = read_mapped(&ctx, &plan.staging, total)?;
        let vals: &[f32] = bytemuck::cast_slice(&bytes[..out_floats * 4]);
        let kernel_ms = ts_at.map(|a| {
            let t: [u64; 2] = bytemuck::pod_read_unaligned(&bytes[a as usize..a as usize + 16]);
            t[1].saturating_sub(t[0]) as f64 * ctx.queue.get_timestamp_period() as f64 / 1e6
        });
        let mut spectrum = Vec::with_capacity(n * BANDS);
        for r in 0..n {
            spectrum.extend_from_slice(&vals[r * BANDS_LD..][..BANDS]);
        }
        let kt = self.terrain.as_ref().map_or(0, |h| h[2].n);
        // The plan's layout (m rows); the first n rows of each region are this chunk's.
        let at = OutputLayout {
            n: m,
            k_terrain: kt,
        };
        let (tb, fb, sb) = (at.terrain(), at.friction(), at.stats());
        let out = Outputs {
            batch: n,
            spectrum,
            terrain_probs: self
                .terrain
                .as_ref()
                .map(|_| vals[tb..tb + n * kt].to_vec()),
            friction: self.friction.as_ref().map(|_| vals[fb..fb + n].to_vec()),
            xf_stats: vals[sb..sb + n * XF_STATS].to_vec(),
        };
        Ok((out, kernel_ms, plan.dispatches.len()))
    }

    /// The backbone's dispatches: stem, max pool, dense block 1, transition, dense block 2,
    /// the x_f statistics, reduce1 and reduce2 (into fc1's input rows).
    fn backbone_ops(&self, n: usize, b: &PassBuffers, at: OutputLayout) -> Vec<OpSpec> {
        let s = self.shapes;
        let mut ops = Vec::new();
        // Stem: 7×7 s2 p3 (norm0 folded) + ReLU into scratch, then the max pool into
        // channels 0..64 of block 1.
        ops.extend(conv_ops(
            &self.stem,
            &self.dummy,
            b.input,
            b.scratch,
            &ConvGeom {
                hi: s.input,
                wi: s.input,
                ldi: 4,
                seg0_len: 4,
                cin_pad: 4,
                kw: 7,
                stride: 2,
                pad: 3,
                ho: s.conv0,
                wo: s.conv0,
                ldo: STEM_CH,
                out_img_stride: s.conv0 * s.conv0 * STEM_CH,
                mode: 0,
                ..dense_geom(n, s.input, 4, 4)
            },
            self.tiling,
            &self.splitk,
        ));
        ops.push(max_pool_op_for(
            b.scratch,
            b.block1,
            &PoolGeom {
                batch: n,
                hi: s.conv0,
                wi: s.conv0,
                c: STEM_CH,
                ldi: STEM_CH,
                ldo: BLOCK1_CH,
                co0: 0,
            },
            self.tiling.set,
        ));
        let dense_block = |ops: &mut Vec<OpSpec>,
                           layers: &[GpuDense],
                           blk: &wgpu::Buffer,
                           side: usize,
                           ldb: usize| {
            for l in layers {
                ops.extend(conv_ops(
                    &l.conv1,
                    &l.pre,
                    blk,
                    b.scratch,
                    &dense_geom(n, side, ldb, l.cin),
                    self.tiling,
                    &self.splitk,
                ));
                ops.extend(conv_ops(
                    &l.conv2,
                    &self.dummy,
                    b.scratch,
                    blk,
                    &ConvGeom {
                        ldi: BOTTLENECK,
                        seg0_len: BOTTLENECK,
                        cin_pad: BOTTLENECK,
                        kw: 3,
                        pad: 1,
                        ldo: ldb,
                        co0: l.cin,
                        out_img_stride: side * side * ldb,
                        mode: 0,
                        act: Act::None,
                        ..dense_geom(n, side, BOTTLENECK, BOTTLENECK)
                    },
                    self.tiling,
                    &self.splitk,
                ));
            }
        };
        dense_block(&mut ops, &self.block1, b.block1, s.stem, BLOCK1_CH);
        // Transition: BN+ReLU and the 2×2 average pool in the loads, 1×1 conv into block 2.
        ops.extend(conv_ops(
            &self.trans,
            &self.trans_pre,
            b.block1,
            b.block2,
            &ConvGeom {
                ho: s.x8,
                wo: s.x8,
                ldo: BLOCK2_CH,
                out_img_stride: s.x8 * s.x8 * BLOCK2_CH,
                mode: MODE_PRE | MODE_POOL2,
                act: Act::None,
                ..dense_geom(n, s.stem, BLOCK1_CH, BLOCK1_CH)
            },
            self.tiling,
            &self.splitk,
        ));
        dense_block(&mut ops, &self.block2, b.block2, s.x8, BLOCK2_CH);
        ops.push(channel_stats_op(
            b.block2,
            b.out,
            n,
            s.x8 * s.x8,
            BLOCK2_CH,
            TRANS1_CH,
            BLOCK2_CH - GROWTH,
            FUSE_CH,
            at.stats(),
        ));
        // reduce1 reads x_f in place: channels 0..128 and the last 32 of block 2.
        ops.extend(conv_ops(
            &self.reduce1,
            &self.dummy,
            b.block2,
            b.r1,
            &ConvGeom {
                seg0_len: TRANS1_CH,
                seg1_off: BLOCK2_CH - GROWTH,
                cin_pad: FUSE_CH,
                kw: 3,
                ho: s.reduce1,
                wo: s.reduce1,
                ldo: REDUCE1_CH,
                out_img_stride: s.reduce1 * s.reduce1 * REDUCE1_CH,
                mode: 0,
                ..dense_geom(n, s.x8, BLOCK2_CH, FUSE_CH)
            },
            self.tiling,
            &self.splitk,
        ));
        // reduce2 writes each patch's features channels-last in one padded row of fc1's input.
        ops.extend(conv_ops(
            &self.reduce2,
            &self.dummy,
            b.r1,
            b.feats,
            &ConvGeom {
                seg0_len: REDUCE1_CH,
                cin_pad: REDUCE1_CH,
                kw: 3,
                ho: s.reduce2,
                wo: s.reduce2,
                ldo: REDUCE2_CH,
                out_img_stride: feats_ld(&s),
                mode: 0,
                ..dense_geom(n, s.reduce1, REDUCE1_CH, REDUCE1_CH)
            },
            self.tiling,
            &self.splitk,
        ));
        ops
    }

    /// fc1 and fc2 over the batch (the spectrum into the output buffer).
    fn fc_ops(&self, n: usize, b: &PassBuffers, at: OutputLayout) -> Vec<OpSpec> {
        let s = self.shapes;
        let mut ops = Vec::new();
        let path = fc_path(n);
        let dm = &self.dummy;
        ops.extend(fc_ops(
            &self.fc1,
            dm,
            b.feats,
            feats_ld(&s),
            b.h1,
            BANDS_LD,
            0,
            n,
            Act::Relu,
            path,
            self.tiling,
            &self.splitk,
        ));
        ops.extend(fc_ops(
            &self.fc2,
            dm,
            b.h1,
            BANDS_LD,
            b.out,
            BANDS_LD,
            at.spectrum(),
            n,
            Act::Relu,
            path,
            self.tiling,
            &self.splitk,
        ));
        ops
    }

    /// The task heads (3 layers each; softmax after the terrain head) into the output buffer.
    fn head_ops(&self, n: usize, b: &PassBuffers, at: OutputLayout) -> Vec<OpSpec> {
        let kt = at.k_terrain;
        let path = fc_path(n);
        let dm = &self.dummy;
        let mut ops = Vec::new();
        let head = |ops: &mut Vec<OpSpec>, h: &[GpuGemm; 3], base: usize| {
            let [wa, wb] = HEAD_HIDDEN;
            ops.extend(fc_ops(
                &h[0],
                dm,
                b.out,
                BANDS_LD,
                b.head_a,
                wa,
                0,
                n,
                Act::Gelu,
                path,
                self.tiling,
                &self.splitk,
            ));
            ops.extend(fc_ops(
                &h[1],
                dm,
                b.head_a,
                wa,
                b.head_b,
                wb,
                0,
                n,
                Act::Gelu,
                path,
                self.tiling,
                &self.splitk,
            ));
            ops.extend(fc_ops(
                &h[2],
                dm,
                b.head_b,
                wb,
                b.out,
                h[2].n,
                base,
                n,
                Act::None,
                path,
                self.tiling,
                &self.splitk,
            ));
        };
        if let Some(h) = &self.terrain {
            head(&mut ops, h, at.terrain());
            ops.push(softmax_op(b.out, n, kt, at.terrain(), kt));
        }
        if let Some(h) = &self.friction {
            head(&mut ops, h, at.friction());
        }
        ops
    }

    /// Buffers, bind groups and the dispatch list for a pass of `n` patches.
    fn plan(&mut self, n: usize) -> Plan {
        let s = self.shapes;
        let (d, q) = (&self.ctx.device, &self.ctx.queue);
        let kt = self.terrain.as_ref().map_or(0, |h| h[2].n);
        let pp = PatchFloats::new(&s, kt);
        let at = OutputLayout { n, k_terrain: kt };
        let none = wgpu::BufferUsages::empty();
        let input = storage(d, "input", n * pp.input, wgpu::BufferUsages::COPY_DST);
        let scratch = storage(d, "scratch", n * pp.scratch, none);
        let block1 = storage(d, "block1", n * pp.block1, none);
        let block2 = storage(d, "block2", n * pp.block2, none);
        let r1 = storage(d, "reduce1", n * pp.reduce1, none);
        let feats = storage(d, "features", n * pp.features, none);
        let h1 = storage(d, "fc1", n * pp.fc1, none);
        let head_a = storage(d, "head_a", n * HEAD_HIDDEN[0], none);
        let head_b = storage(d, "head_b", n * HEAD_HIDDEN[1], none);
        let out_floats = at.total();
        let out = storage(d, "outputs", out_floats, wgpu::BufferUsages::COPY_SRC);
        let timestamps = self.ctx.has_timestamps().then(|| {
            let q = d.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("rsnet pass"),
                ty: wgpu::QueryType::Timestamp,
                count: 2,
            });
            let resolve = d.create_buffer(&wgpu::BufferDescriptor {
                label: Some("rsnet timestamps"),
                size: 16,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            (q, resolve, ((out_floats * 4) as u64).next_multiple_of(16))
        });
        let staging_bytes = timestamps
            .as_ref()
            .map_or((out_floats * 4) as u64, |t| t.2 + 16);
        let staging = staging(d, staging_bytes);

        let b = PassBuffers {
            input: &input,
            scratch: &scratch,
            block1: &block1,
            block2: &block2,
            r1: &r1,
            feats: &feats,
            h1: &h1,
            head_a: &head_a,
            head_b: &head_b,
            out: &out,
        };
        let mut ops = self.backbone_ops(n, &b, at);
        ops.extend(self.fc_ops(n, &b, at));
        ops.extend(self.head_ops(n, &b, at));
        let (uniforms, dispatches) = build(d, q, &mut self.pipes, ops);
        Plan {
            batch: n,
            input,
            out,
            out_floats,
            staging,
            timestamps,
            dispatches,
            _keep: vec![
                scratch, block1, block2, r1, feats, h1, head_a, head_b, uniforms,
            ],
        }
    }

    /// Builds the plan for passes of `n` patches unless it is cached. Cached plans hold
    /// at most [`GpuNet::max_chunk`] patches' buffers together (a chunked batch keeps its
    /// full chunk and its remainder only when both fit), so the memory budget holds.
    fn ensure_plan(&mut self, n: usize) {
        if self.plans.contains_key(&n) {
            return;
        }
        let held: usize = self.plans.keys().sum();
        if held + n > self.chunk || self.plans.len() >= 4 {
            self.plans.clear();
        }
        let plan = self.plan(n);
        self.plans.insert(n, plan);
    }

    /// The shape of a forward of `batch` patches without running it (building its plan if
    /// needed): passes, dispatches per pass and their workgroups (no kernel time).
    pub fn plan_stats(&mut self, batch: usize) -> PassStats {
        let n = balanced_chunk(batch, self.chunk);
        self.ensure_plan(n);
        let mut st = PassStats {
            dispatches_per_pass: self.plans[&n].dispatches.len(),
            passes: batch.div_ceil(n),
            ..PassStats::default()
        };
        workgroup_stats(&mut st, &self.plans[&n]);
        st
    }

    /// Each dispatch of a pass of `batch` patches: its pipeline and workgroups (building
    /// the plan if needed), in order.
    pub fn plan_dispatches(&mut self, batch: usize) -> Vec<(super::kernel::KernelKey, u64)> {
        let n = balanced_chunk(batch, self.chunk);
        self.ensure_plan(n);
        self.plans[&n]
            .dispatches
            .iter()
            .map(|d| (d.key, groups_of(d.groups)))
            .collect()
    }

    /// How many dispatches one pass of `batch` patches records (building its plan if needed).
    pub fn dispatches_for(&mut self, batch: usize) -> usize {
        let n = balanced_chunk(batch, self.chunk);
        self.ensure_plan(n);
        debug_assert_eq!(self.plans[&n].batch, n);
        self.plans[&n].dispatches.len()
    }
}

impl crate::network::Network for GpuNet {
    fn forward(&mut self, input: &[f32], batch: usize) -> crate::Result<Outputs> {
        GpuNet::forward(self, input, batch).map_err(crate::Error::from)
    }
    fn backend(&self) -> crate::network::Backend {
        crate::network::Backend::Gpu
    }
}

/// A network pass recorded by [`GpuNet::record_resident`]: its outputs stay in `out` on the
/// device, at `layout`, for the kernels recorded after it.
#[derive(Clone, Debug)]
pub(crate) struct ResidentPass {
    /// The output buffer (spectra, probabilities, friction, x_f statistics).
    pub out: wgpu::Buffer,
    /// Where each output lies in it (the pass's `n` patches).
    pub layout: OutputLayout,
}

impl GpuNet {
    /// The robot loop's forward pass: uploads `input` (`batch × 3 × s × s`, normalised,
    /// NCHW) and records the whole network for `batch` patches into `enc` as one compute
    /// pass, without a readback: the outputs stay in the returned buffer for the kernels the
    /// caller records next, in the same submission. One pass only, so `batch` must fit
    /// [`GpuNet::max_chunk`] (an [`FailureKind::Unavailable`] failure otherwise).
    pub(crate) fn record_resident(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        input: &[f32],
        batch: usize,
    ) -> Result<ResidentPass, GpuFailure> {
        let s = self.shapes;
        let hw = s.input * s.input;
        assert_eq!(input.len(), batch * 3 * hw, "input length");
        if batch == 0 || batch > self.chunk {
            return Err(GpuFailure::new(
                FailureKind::Unavailable,
                format!(
                    "{batch} crops do not fit one network pass on {} (at most {})",
                    self.ctx.info.name, self.chunk
                ),
            ));
        }
        let mut nhwc = std::mem::take(&mut self.host_in);
        to_nhwc4(input, hw, &mut nhwc);
        let ctx = self.ctx.clone();
        let kt = self.terrain.as_ref().map_or(0, |h| h[2].n);
        let out = scoped(&ctx, || {
            self.ensure_plan(batch);
            let plan = &self.plans[&batch];
            ctx.queue
                .write_buffer(&plan.input, 0, bytemuck::cast_slice(&nhwc));
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("rsnet network (resident)"),
                    timestamp_writes: None,
                });
                record(&ctx.device, &mut self.pipes, &mut pass, &plan.dispatches);
            }
            plan.out.clone()
        })?;
        self.host_in = nhwc;
        let mut st = PassStats {
            dispatches_per_pass: self.plans[&batch].dispatches.len(),
            passes: 1,
            ..PassStats::default()
        };
        workgroup_stats(&mut st, &self.plans[&batch]);
        self.last = st;
        Ok(ResidentPass {
            out,
            layout: OutputLayout {
                n: batch,
                k_terrain: kt,
            },
        })
    }

    /// Terrain classes of the head (0 without one) and whether there is a friction head.
    pub(crate) fn heads(&self) -> (usize, bool) {
        (
            self.terrain.as_ref().map_or(0, |h| h[2].n),
            self.friction.is_some(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_regions_follow_each_other_without_overlap() {
        for (n, k) in [(1, 0), (1, 5), (7, 12), (128, 3)] {
            let at = OutputLayout { n, k_terrain: k };
            assert_eq!(at.spectrum(), 0);
            assert_eq!(at.terrain(), n * BANDS_LD);
            assert_eq!(at.friction() - at.terrain(), n * k);
            assert_eq!(at.stats() - at.friction(), n);
            assert_eq!(at.total() - at.stats(), n * XF_STATS);
        }
        // One patch with a 5-class head: 1552 + 5 + 1 + 320 floats.
        assert_eq!(
            OutputLayout { n: 1, k_terrain: 5 }.total(),
            1552 + 5 + 1 + 320
        );
    }

    #[test]
    fn patch_floats_at_224_name_the_largest_buffer() {
        let s = Shapes::for_input(224).unwrap();
        let pp = PatchFloats::new(&s, 5);
        // Block 1 at 56² (56·56·256) and the stem's conv at 112² (112·112·64) tie as the
        // largest buffers.
        assert_eq!(pp.block1, 56 * 56 * 256);
        assert_eq!(pp.scratch, 112 * 112 * 64);
        assert_eq!(pp.largest(), pp.block1);
        assert_eq!(pp.input, 224 * 224 * 4);
        assert_eq!(pp.outputs, 1552 + 5 + 1 + 320);
    }
}
