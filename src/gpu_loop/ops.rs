//! The robot loop's kernels run one at a time on host data, through the same parameter
//! blocks, pipelines and dispatch maths as the loop: the per-kernel tests compare them with
//! the CPU functions they mirror. Each call is one submission and one readback.

use super::kernels::{self, CostTerms, PackedOod};
use crate::backend::Outputs;
use crate::gpu::failure::{read_mapped, scoped, staging};
use crate::gpu::kernels::{build, record, storage, OpSpec};
use crate::gpu::net::{OutputLayout, BANDS_LD};
use crate::gpu::pipelines::Pipelines;
use crate::gpu::GpuContext;
use crate::model::config::{BANDS, XF_STATS};
use crate::ood::OodStats;
use crate::Result;

/// One segment's fused record as `segment_fuse` writes it.
#[derive(Clone, Debug, PartialEq)]
pub struct FusedSegment {
    /// Mean class probabilities.
    pub probabilities: Vec<f32>,
    /// Mean μ (0 without a friction head).
    pub friction: f32,
    /// Mean OOD score (0 without scores).
    pub ood: f32,
    /// The most probable class (none without a terrain head or crops).
    pub label: Option<usize>,
    /// Crops fused.
    pub crops: u32,
}

fn buffer(ctx: &GpuContext, words: &[u32]) -> wgpu::Buffer {
    let b = storage(
        &ctx.device,
        "loop ops",
        words.len(),
        wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
    );
    ctx.queue.write_buffer(&b, 0, bytemuck::cast_slice(words));
    b
}

fn run(ctx: &GpuContext, ops: Vec<OpSpec>, out: &wgpu::Buffer, words: usize) -> Result<Vec<u32>> {
    let mut pipes = Pipelines::default();
    let bytes = (words.max(1) * 4) as u64;
    let st = staging(&ctx.device, bytes);
    scoped(ctx, || {
        let (_u, d) = build(&ctx.device, &ctx.queue, &mut pipes, ops);
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            record(&ctx.device, &mut pipes, &mut pass, &d);
        }
        enc.copy_buffer_to_buffer(out, 0, &st, 0, bytes);
        ctx.queue.submit([enc.finish()]);
    })?;
    Ok(bytemuck::pod_collect_to_vec(&read_mapped(ctx, &st, bytes)?))
}

/// `out` laid out as the network's output buffer of a pass of its patches.
fn network_buffer(ctx: &GpuContext, out: &Outputs) -> (wgpu::Buffer, OutputLayout) {
    let n = out.batch;
    let k = out.terrain_probs.as_ref().map_or(0, |p| p.len() / n.max(1));
    let at = OutputLayout { n, k_terrain: k };
    let mut v = vec![0f32; at.total()];
    for r in 0..n {
        v[r * BANDS_LD..r * BANDS_LD + BANDS]
            .copy_from_slice(&out.spectrum[r * BANDS..(r + 1) * BANDS]);
    }
    if let Some(p) = &out.terrain_probs {
        v[at.terrain()..at.terrain() + n * k].copy_from_slice(p);
    }
    if let Some(f) = &out.friction {
        v[at.friction()..at.friction() + n].copy_from_slice(f);
    }
    v[at.stats()..at.stats() + n * XF_STATS].copy_from_slice(&out.xf_stats);
    (buffer(ctx, bytemuck::cast_slice(&v)), at)
}

/// `ood_score` on the x_f statistics of `out`'s patches.
pub fn ood_scores(ctx: &GpuContext, out: &Outputs, st: &OodStats) -> Result<Vec<f32>> {
    let packed = PackedOod::new(st);
    let (net, at) = network_buffer(ctx, out);
    let model = buffer(ctx, bytemuck::cast_slice(&packed.data));
    let scores = buffer(ctx, &vec![0; out.batch]);
    let proj = buffer(ctx, &vec![0; out.batch * packed.k]);
    let forms = buffer(ctx, &vec![0; out.batch * (packed.classes + 1)]);
    let ops = kernels::ood_math(at, out.batch, &packed)
        .into_iter()
        .map(|m| {
            m.bind(vec![
                net.clone(),
                model.clone(),
                scores.clone(),
                proj.clone(),
                forms.clone(),
            ])
        })
        .collect();
    let w = run(ctx, ops, &scores, out.batch)?;
    Ok(bytemuck::cast_slice(&w).to_vec())
}

/// `segment_fuse` of `out`'s patches into segments (`table`: first crop and count per
/// segment), with per-crop OOD `scores` when given; also the status word (segments with a
/// non-finite output).
pub fn fuse(
    ctx: &GpuContext,
    out: &Outputs,
    table: &[(u32, u32)],
    scores: Option<&[f32]>,
) -> Result<(Vec<FusedSegment>, u32)> {
    let (net, at) = network_buffer(ctx, out);
    let k = at.k_terrain;
    let stride = kernels::fused_stride(k);
    let flat: Vec<u32> = table.iter().flat_map(|&(a, b)| [a, b]).collect();
    let tb = buffer(ctx, &flat);
    let sc = buffer(ctx, bytemuck::cast_slice(scores.unwrap_or(&[0.0; 4])));
    let fused = buffer(ctx, &vec![0; table.len() * stride]);
    let status = buffer(ctx, &[0]);
    let op = kernels::fuse_math(
        at,
        table.len(),
        out.batch,
        out.friction.is_some(),
        scores.is_some(),
    )
    .bind(vec![net, tb, sc, fused.clone(), status.clone()]);
    let w = run(ctx, vec![op], &fused, table.len() * stride)?;
    let s = run(ctx, vec![], &status, 1)?[0];
    let segs = w
        .chunks(stride)
        .map(|r| FusedSegment {
            probabilities: r[..k].iter().map(|&b| f32::from_bits(b)).collect(),
            friction: f32::from_bits(r[k]),
            ood: f32::from_bits(r[k + 1]),
            label: (r[k + 2] != u32::MAX).then_some(r[k + 2] as usize),
            crops: r[k + 3],
        })
        .collect();
    Ok((segs, s))
}

/// `segment_cost` of fused records of `class_costs.len()` classes under `terms`.
pub fn costs(
    ctx: &GpuContext,
    fused: &[FusedSegment],
    class_costs: &[u8],
    terms: CostTerms,
) -> Result<Vec<u8>> {
    let k = class_costs.len();
    let mut words = Vec::with_capacity(fused.len() * kernels::fused_stride(k));
    for f in fused {
        assert_eq!(f.probabilities.len(), k, "classes");
        words.extend(f.probabilities.iter().map(|p| p.to_bits()));
        words.extend([
            f.friction.to_bits(),
            f.ood.to_bits(),
            f.label.map_or(u32::MAX, |l| l as u32),
            f.crops,
        ]);
    }
    let fb = buffer(ctx, &words);
    let cc: Vec<u32> = class_costs.iter().map(|&c| c as u32).collect();
    let cb = buffer(ctx, if cc.is_empty() { &[0] } else { &cc });
    let out = buffer(ctx, &vec![0; fused.len()]);
    let op = kernels::cost_math(fused.len(), k, terms).bind(vec![fb, cb, out.clone()]);
    Ok(run(ctx, vec![op], &out, fused.len())?
        .into_iter()
        .map(|c| c as u8)
        .collect())
}
