//! The host side of the WGSL planner, on the GPU runtime the network uses ([`crate::gpu`]):
//! its pipeline cache, parameter slots and bind groups ([`kernels::build`]), error scopes
//! and classified failures ([`failure::scoped`]) and the timed readback
//! ([`failure::read_mapped`]). A pipeline that fails to compile, a lost device or a GPU that
//! does not answer is an [`Error::Gpu`] — never a plan of zeros.
//!
//! Buffers, pipelines and bind groups are created once in [`GpuPlanner::new`]; the cost map
//! is uploaded by `new`/`set_costmap` and stays on the GPU. One cycle writes the 176-byte
//! uniform block (into each kernel's slot), records three dispatches (rollout, weights,
//! update) and two copies, and reads back the 16-byte stats block plus the new control
//! sequence (and the best sample's actions when [`PlannerConfig::best_trajectory`] is set).

use super::config::{GpuParams, PlannerConfig};
use super::costmap::CostMap;
use super::dynamics::{Control, State};
use super::gpu_kernels::{MPPI, MPPI_ROLLOUT, MPPI_UPDATE, MPPI_WEIGHTS};
use super::{
    blind_zone, check_inputs, check_plan, with_path, CycleResult, HostState, PathCache, Plan,
    PlanSource, Planner,
};
use crate::gpu::failure::{read_mapped, scoped, staging};
use crate::gpu::kernel::KernelKey;
use crate::gpu::kernels::{self, Dispatch, OpSpec};
use crate::gpu::pipelines::Pipelines;
use crate::gpu::{FailureKind, GpuContext, GpuFailure};
use crate::{Error, Result};
use std::sync::Arc;

/// Rollout invocations per workgroup (`@workgroup_size` of `mppi_rollout`).
pub(crate) const ROLLOUT_WG: u32 = 64;

/// `Stats` in `shaders/mppi_common.wgsl`, field for field: what the weights kernel finds.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MppiStats {
    /// The lowest rollout cost.
    pub min_cost: f32,
    /// The sample that has it (lowest index on ties; 0 when no cost is finite).
    pub best: u32,
    /// Σ exp(−(c − min)/λ) before normalisation.
    pub weight_sum: f32,
    /// Padding to 16 bytes.
    pub _pad: u32,
}

const STATS_BYTES: u64 = std::mem::size_of::<MppiStats>() as u64;
const _: () = assert!(std::mem::size_of::<GpuParams>() <= kernels::MAX_PARAMS);

/// The WGSL Smooth-MPPI planner.
pub struct GpuPlanner {
    ctx: Arc<GpuContext>,
    pub(super) cfg: PlannerConfig,
    pub(super) map: CostMap,
    pub(super) host: HostState,
    pipes: Pipelines,
    bufs: Buffers,
    /// The three kernels' parameter slots (one uniform buffer) and bind groups.
    uniforms: wgpu::Buffer,
    slot: usize,
    dispatches: Vec<Dispatch>,
    /// Several cycles in one pass ([`GpuPlanner::record_cycles`]): their count, parameter
    /// slots and dispatches (three per cycle), built on first use.
    chain: Option<(usize, wgpu::Buffer, Vec<Dispatch>)>,
    /// The cost table (the fallback's host-side costing reads it).
    lut: [f32; 512],
    /// The goal of the cycles last recorded.
    goal: [f32; 2],
    /// Whether the map is bound in place ([`GpuPlanner::with_device_map`]): `map` then
    /// holds only its geometry (no blind zone, no global path: their cells are on the
    /// device).
    device_map: bool,
    /// The global path, and the field version on the device.
    path: PathCache,
    path_version: u64,
}

/// The planner's device buffers.
struct Buffers {
    nominal: wgpu::Buffer,
    map: wgpu::Buffer,
    lut: wgpu::Buffer,
    actions: wgpu::Buffer,
    costs: wgpu::Buffer,
    weights: wgpu::Buffer,
    stats: wgpu::Buffer,
    out: wgpu::Buffer,
    readback: wgpu::Buffer,
    /// The global path's field, 4 floats per cell ([`super::global_path::PathField`]).
    path: wgpu::Buffer,
}

/// Bytes of the path field buffer for `map`: 16 per cell of the packed map (at least every
/// cell's) when `cfg` plans a global path on it, else a placeholder that is never read.
fn path_bytes(map: &CostMap, cfg: &PlannerConfig) -> u64 {
    if PathCache::wanted(map, cfg) {
        packed_len(map) as u64 * 16
    } else {
        16
    }
}

fn storage(dev: &wgpu::Device, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16).next_multiple_of(4),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
        mapped_at_creation: false,
    })
}

/// u8 cells packed four to a little-endian u32 word (as `cell_at` in the rollout unpacks).
fn pack_map(map: &CostMap) -> Vec<u8> {
    let mut b = map.data().to_vec();
    b.resize(packed_len(map), 0);
    b
}

/// Bytes of `map` packed (whole words, at least one).
pub(crate) fn packed_len(map: &CostMap) -> usize {
    map.data().len().div_ceil(4).max(4) * 4
}

fn too_big(what: String) -> Error {
    Error::Gpu(GpuFailure::new(FailureKind::Unavailable, what))
}

/// The three kernels of a cycle over `b` for a map of `map_bytes` packed bytes: pipeline,
/// buffers (bindings 1..), the bytes each kernel may touch of them, and workgroups.
fn ops(b: &Buffers, cfg: &PlannerConfig, map_bytes: u64) -> Vec<OpSpec> {
    let params = vec![0u8; std::mem::size_of::<GpuParams>()];
    let op = |key, bufs: &[(&wgpu::Buffer, u64)], groups: u32| OpSpec {
        key,
        params: params.clone(),
        bufs: bufs.iter().map(|&(x, _)| x.clone()).collect(),
        extents: bufs.iter().map(|&(_, e)| e).collect(),
        groups: [groups, 1, 1],
    };
    let (k, t) = (cfg.samples as u64, cfg.horizon as u64);
    let (nominal, actions, per_k) = (t * 2 * 4, k * t * 2 * 4, k * 4);
    vec![
        op(
            KernelKey::of(&MPPI_ROLLOUT),
            &[
                (&b.nominal, nominal),
                (&b.map, map_bytes),
                (&b.lut, 512 * 4),
                (&b.actions, actions),
                (&b.costs, per_k),
                (&b.path, b.path.size()),
            ],
            (cfg.samples as u32).div_ceil(ROLLOUT_WG),
        ),
        op(
            KernelKey::of(&MPPI_WEIGHTS),
            &[
                (&b.costs, per_k),
                (&b.weights, per_k),
                (&b.stats, STATS_BYTES),
            ],
            1,
        ),
        op(
            KernelKey::of(&MPPI_UPDATE),
            &[
                (&b.actions, actions),
                (&b.weights, per_k),
                (&b.stats, STATS_BYTES),
                (&b.nominal, nominal),
                (&b.out, 4 * t * 4),
            ],
            2 * cfg.horizon as u32,
        ),
    ]
}

impl GpuPlanner {
    /// Creates every buffer and pipeline and uploads `map`. An [`Error::Planner`] when the
    /// configuration is invalid; an [`Error::Gpu`] when it exceeds the device's limits, a
    /// pipeline does not build, or the device is lost.
    pub fn new(ctx: Arc<GpuContext>, cfg: PlannerConfig, map: &CostMap) -> Result<Self> {
        GpuPlanner::with_pipelines(ctx, cfg, map, Pipelines::default())
    }

    /// As [`GpuPlanner::new`] with a given pipeline cache (a test hook: one with an
    /// overridden, failing shader).
    #[doc(hidden)]
    pub fn with_pipelines(
        ctx: Arc<GpuContext>,
        cfg: PlannerConfig,
        map: &CostMap,
        pipes: Pipelines,
    ) -> Result<Self> {
        GpuPlanner::build(ctx, cfg, map, None, pipes)
    }

    /// A planner that reads its cost map where other kernels write it: `map` holds
    /// `geometry`'s cells as u8 four to a little-endian u32 word (row-major from the origin
    /// cell, as [`CostMap::data`]), and is bound in place — nothing is uploaded, now or per
    /// cycle. `geometry` gives the size, resolution and origin (its cells are not read).
    /// The robot loop ([`crate::gpu_loop`]) paints the grid there in the same submission as
    /// the cycles that read it.
    pub fn with_device_map(
        ctx: Arc<GpuContext>,
        cfg: PlannerConfig,
        geometry: &CostMap,
        map: wgpu::Buffer,
    ) -> Result<Self> {
        let need = packed_len(geometry) as u64;
        if map.size() < need {
            return Err(Error::Gpu(GpuFailure::new(
                FailureKind::Other,
                format!(
                    "the device map holds {} bytes, a {}×{} grid needs {need}",
                    map.size(),
                    geometry.width(),
                    geometry.height()
                ),
            )));
        }
        GpuPlanner::build(ctx, cfg, geometry, Some(map), Pipelines::default())
    }

    fn build(
        ctx: Arc<GpuContext>,
        cfg: PlannerConfig,
        map: &CostMap,
        device_map: Option<wgpu::Buffer>,
        mut pipes: Pipelines,
    ) -> Result<Self> {
        cfg.validate()?;
        let (k, t) = (cfg.samples as u64, cfg.horizon as u64);
        let lim = &ctx.limits;
        let act_bytes = k * t * 2 * 4;
        if act_bytes > lim.max_storage_buffer_binding_size {
            return Err(too_big(format!(
                "samples x horizon = {k} x {t} needs {act_bytes} bytes of actions, more than the \
                 device's storage binding limit {}",
                lim.max_storage_buffer_binding_size
            )));
        }
        let max_groups = lim.max_compute_workgroups_per_dimension as u64;
        if 2 * t > max_groups || k.div_ceil(ROLLOUT_WG as u64) > max_groups {
            return Err(too_big(format!(
                "samples {k} / horizon {t} exceed the device's {max_groups} workgroups per dispatch"
            )));
        }
        let packed = match device_map {
            None => pack_map(map),
            Some(_) => Vec::new(),
        };
        let map_bytes = packed_len(map);
        if map_bytes as u64 > lim.max_storage_buffer_binding_size {
            return Err(too_big(format!(
                "cost map of {map_bytes} bytes exceeds the device's storage binding limit"
            )));
        }
        let built = scoped(&ctx, || {
            let dev = &ctx.device;
            let none = wgpu::BufferUsages::empty();
            let out_bytes = 4 * t * 4;
            let bufs = Buffers {
                nominal: storage(dev, "mppi nominal", t * 2 * 4, none),
                map: device_map
                    .clone()
                    .unwrap_or_else(|| storage(dev, "mppi map", map_bytes as u64, none)),
                lut: storage(dev, "mppi lut", 512 * 4, none),
                actions: storage(dev, "mppi actions", act_bytes, none),
                costs: storage(dev, "mppi costs", k * 4, wgpu::BufferUsages::COPY_SRC),
                weights: storage(dev, "mppi weights", k * 4, none),
                stats: storage(dev, "mppi stats", STATS_BYTES, wgpu::BufferUsages::COPY_SRC),
                out: storage(dev, "mppi out", out_bytes, wgpu::BufferUsages::COPY_SRC),
                readback: staging(dev, (STATS_BYTES + out_bytes).max(k * 4)),
                // A device map is never searched (its cells are not on the host).
                path: storage(
                    dev,
                    "mppi path",
                    if device_map.is_some() {
                        16
                    } else {
                        path_bytes(map, &cfg)
                    },
                    none,
                ),
            };
            for key in MPPI {
                pipes.get(dev, key);
            }
            let (uniforms, dispatches) = kernels::build(
                dev,
                &ctx.queue,
                &mut pipes,
                ops(&bufs, &cfg, map_bytes as u64),
            );
            ctx.queue
                .write_buffer(&bufs.lut, 0, bytemuck::cast_slice(&cfg.cell_cost_table()));
            if device_map.is_none() {
                ctx.queue.write_buffer(&bufs.map, 0, &packed);
            }
            (bufs, uniforms, dispatches)
        })?;
        let (bufs, uniforms, dispatches) = built;
        ctx.wait()?;
        Ok(GpuPlanner {
            host: HostState::new(&cfg),
            map: map.clone(),
            slot: kernels::uniform_slot(&ctx.device),
            ctx,
            pipes,
            bufs,
            uniforms,
            dispatches,
            chain: None,
            lut: cfg.cell_cost_table(),
            goal: [0.0, 0.0],
            device_map: device_map.is_some(),
            path: PathCache::default(),
            path_version: 0,
            cfg,
        })
    }

    /// The blind zone and the global path before a cycle (as the CPU planner's): frees the
    /// zone's unknown cells and uploads the map when any changed, searches the path when
    /// the goal or map changed and uploads its field. Not with a device map.
    fn prepare(&mut self, state: State, goal: [f32; 2]) {
        if self.device_map {
            return;
        }
        if blind_zone::clear(&mut self.map, state, &self.cfg) > 0 {
            self.ctx
                .queue
                .write_buffer(&self.bufs.map, 0, &pack_map(&self.map));
        }
        self.path.update(&self.map, goal, &self.cfg);
        if self.path.version != self.path_version {
            self.path_version = self.path.version;
            if let Some(f) = &self.path.field {
                self.ctx
                    .queue
                    .write_buffer(&self.bufs.path, 0, bytemuck::cast_slice(&f.cells));
            }
        }
    }

    /// The device context.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// Reads back the rollout costs of the last cycle (for tests; not part of a cycle).
    pub fn read_costs(&self) -> Result<Vec<f32>> {
        let n = self.cfg.samples as u64 * 4;
        scoped(&self.ctx, || {
            let mut enc = self.ctx.device.create_command_encoder(&Default::default());
            enc.copy_buffer_to_buffer(&self.bufs.costs, 0, &self.bufs.readback, 0, n);
            self.ctx.queue.submit([enc.finish()]);
        })?;
        let bytes = read_mapped(&self.ctx, &self.bufs.readback, n)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Floats of `out` a cycle reads back: the new sequence and the best sample's actions
    /// (the best-sample fallback needs them).
    fn out_words(&self) -> usize {
        4 * self.cfg.horizon
    }

    /// Bytes [`GpuPlanner::record_cycles`] copies out: the stats block and the result.
    pub(crate) fn result_bytes(&self) -> u64 {
        STATS_BYTES + (self.out_words() * 4) as u64
    }

    /// Records `iters` cycles from `state` towards `goal` into `enc` (one compute pass,
    /// three dispatches a cycle) and copies the last one's stats block and result into
    /// `dst` at `offset` ([`GpuPlanner::result_bytes`] bytes). The cycles all start from
    /// `state` with the same last command, each refining the sequence the one before left;
    /// only the last applies [`PlannerConfig::shift`] — `iters` calls of
    /// [`Planner::plan`] from one pose, without their readbacks. Call inside
    /// [`scoped`]; [`GpuPlanner::finish_cycles`] reads the result once submitted.
    pub(crate) fn record_cycles(
        &mut self,
        enc: &mut wgpu::CommandEncoder,
        state: State,
        goal: [f32; 2],
        iters: usize,
        dst: &wgpu::Buffer,
        offset: u64,
    ) -> Result<()> {
        check_inputs(&self.map, state, goal)?;
        assert!(iters >= 1, "at least one cycle");
        self.goal = goal;
        self.prepare(state, goal);
        let ctx = self.ctx.clone();
        let psize = std::mem::size_of::<GpuParams>();
        if iters > 1 && self.chain.as_ref().is_none_or(|c| c.0 != iters) {
            let map_bytes = self.bufs.map.size();
            let mut specs = Vec::with_capacity(3 * iters);
            for _ in 0..iters {
                specs.extend(ops(&self.bufs, &self.cfg, map_bytes));
            }
            let (u, d) = kernels::build(&ctx.device, &ctx.queue, &mut self.pipes, specs);
            self.chain = Some((iters, u, d));
        }
        let mut host = self.host.clone();
        let mut slots = vec![0u8; self.slot * 3 * iters];
        let field = self.path.active(state);
        for i in 0..iters {
            let mut p = with_path(
                host.params(&self.cfg, &self.map, state, goal),
                &self.cfg,
                field,
            );
            if i + 1 < iters {
                p.shift = 0;
            }
            for j in 0..3 {
                slots[(3 * i + j) * self.slot..][..psize].copy_from_slice(bytemuck::bytes_of(&p));
            }
            host.cycle = host.cycle.wrapping_add(1);
        }
        let (uniforms, dispatches) = match &self.chain {
            Some((n, u, d)) if *n == iters && iters > 1 => (u, d),
            _ => (&self.uniforms, &self.dispatches),
        };
        ctx.queue.write_buffer(uniforms, 0, &slots);
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("mppi cycles"),
                timestamp_writes: None,
            });
            kernels::record(&ctx.device, &mut self.pipes, &mut pass, dispatches);
        }
        let out_bytes = (self.out_words() * 4) as u64;
        enc.copy_buffer_to_buffer(&self.bufs.stats, 0, dst, offset, STATS_BYTES);
        enc.copy_buffer_to_buffer(&self.bufs.out, 0, dst, offset + STATS_BYTES, out_bytes);
        Ok(())
    }

    /// The plan of the `iters` cycles [`GpuPlanner::record_cycles`] recorded, from the
    /// bytes it copied out; advances the host's mirror of the warm start as `iters` calls of
    /// [`Planner::plan`] would have.
    pub(crate) fn finish_cycles(
        &mut self,
        state: State,
        bytes: &[u8],
        iters: usize,
    ) -> Result<Plan> {
        let t_n = self.cfg.horizon;
        let stats: MppiStats = bytemuck::pod_read_unaligned(&bytes[..STATS_BYTES as usize]);
        let out: Vec<f32> = bytemuck::pod_collect_to_vec(
            &bytes[STATS_BYTES as usize..self.result_bytes() as usize],
        );
        let seq = |b: &[f32]| -> Vec<Control> {
            (0..t_n)
                .map(|t| Control {
                    v: b[2 * t],
                    w: b[2 * t + 1],
                })
                .collect()
        };
        // The cycles before the last refined the sequence in place (no shift): only the
        // counter moved.
        self.host.cycle = self.host.cycle.wrapping_add(iters as u32 - 1);
        let goal = self.goal;
        let field = self.path.active(state);
        let p = with_path(
            self.host.params(&self.cfg, &self.map, state, goal),
            &self.cfg,
            field,
        );
        let r = CycleResult {
            mean: seq(&out[..2 * t_n]),
            best: seq(&out[2 * t_n..4 * t_n]),
            min_cost: stats.min_cost,
        };
        let mut plan = Plan::choose(
            state,
            goal,
            r,
            &p,
            (!self.device_map).then_some(&self.map),
            &self.lut,
            field,
            self.host.cycle,
            &self.cfg,
        );
        if field.is_some() {
            plan.global_path = self.path.path_from(state);
        }
        check_plan(&plan)?;
        // The GPU already holds the shifted mean as the next nominal; keep the host mirror in
        // step, and when the best sample was returned, give the GPU its shifted sequence.
        self.host.shift(&plan.controls, self.cfg.shift);
        if plan.source == PlanSource::BestSample {
            let nominal: Vec<f32> = self
                .host
                .nom_v
                .iter()
                .zip(&self.host.nom_w)
                .flat_map(|(&v, &w)| [v, w])
                .collect();
            self.ctx
                .queue
                .write_buffer(&self.bufs.nominal, 0, bytemuck::cast_slice(&nominal));
        }
        Ok(plan)
    }
}

impl Planner for GpuPlanner {
    fn plan(&mut self, state: State, goal: [f32; 2]) -> Result<Plan> {
        check_inputs(&self.map, state, goal)?;
        let ctx = self.ctx.clone();
        let rb = self.bufs.readback.clone();
        let bytes = self.result_bytes();
        scoped(&ctx, || {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            self.record_cycles(&mut enc, state, goal, 1, &rb, 0)?;
            ctx.queue.submit([enc.finish()]);
            Ok::<(), Error>(())
        })??;
        let data = read_mapped(&ctx, &rb, bytes)?;
        self.finish_cycles(state, &data, 1)
    }

    fn set_costmap(&mut self, map: &CostMap) -> Result<()> {
        let bytes = pack_map(map);
        let ctx = self.ctx.clone();
        if bytes.len() as u64 > ctx.limits.max_storage_buffer_binding_size {
            return Err(too_big(format!(
                "cost map of {} bytes exceeds the device's storage binding limit",
                bytes.len()
            )));
        }
        scoped(&ctx, || {
            if bytes.len() as u64 != self.bufs.map.size() || self.device_map {
                self.bufs.map = storage(
                    &ctx.device,
                    "mppi map",
                    bytes.len() as u64,
                    wgpu::BufferUsages::empty(),
                );
                self.bufs.path = storage(
                    &ctx.device,
                    "mppi path",
                    path_bytes(map, &self.cfg),
                    wgpu::BufferUsages::empty(),
                );
                let (u, d) = kernels::build(
                    &ctx.device,
                    &ctx.queue,
                    &mut self.pipes,
                    ops(&self.bufs, &self.cfg, bytes.len() as u64),
                );
                self.uniforms = u;
                self.dispatches = d;
                // The chained cycles' bind groups name the old buffers.
                self.chain = None;
            }
            ctx.queue.write_buffer(&self.bufs.map, 0, &bytes);
        })?;
        self.map = map.clone();
        self.device_map = false;
        self.path.invalidate();
        Ok(())
    }

    fn reset(&mut self) {
        self.host = HostState::new(&self.cfg);
        let zeros = vec![0u8; self.cfg.horizon * 2 * 4];
        self.ctx.queue.write_buffer(&self.bufs.nominal, 0, &zeros);
    }

    fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    fn backend(&self) -> String {
        format!("gpu {}", self.ctx.describe())
    }
}

/// A CPU planner on `map` that takes over `g`'s warm start (what `Auto` does when the GPU
/// fails: the robot sees no jump).
pub(crate) fn cpu_taking_over(g: &GpuPlanner, map: &CostMap) -> Result<super::CpuPlanner> {
    let mut cpu = super::CpuPlanner::new(g.cfg.clone(), map)?;
    cpu.host = g.host.clone();
    Ok(cpu)
}

/// Test hook: runs the weights and update kernels alone on given rollout costs (`K`) and
/// actions (`[(ch·T + t)·K + k]`, `2·T·K`), returning the stats block and `out` (the new
/// sequence and the best sample's actions, `4T`). Lets a test check the best-sample index
/// at sample counts the planner itself does not accept (above 2²³).
#[doc(hidden)]
pub fn weights_and_update(
    ctx: &GpuContext,
    costs: &[f32],
    actions: &[f32],
    horizon: usize,
) -> Result<(MppiStats, Vec<f32>)> {
    let k = costs.len();
    assert_eq!(actions.len(), 2 * horizon * k, "actions length");
    let dev = &ctx.device;
    let mut pipes = Pipelines::default();
    let none = wgpu::BufferUsages::empty();
    let out_bytes = (4 * horizon * 4) as u64;
    let bufs = Buffers {
        nominal: storage(dev, "nominal", (horizon * 2 * 4) as u64, none),
        map: storage(dev, "map", 16, none),
        lut: storage(dev, "lut", 512 * 4, none),
        actions: storage(dev, "actions", (actions.len() * 4) as u64, none),
        costs: storage(dev, "costs", (k * 4) as u64, none),
        weights: storage(dev, "weights", (k * 4) as u64, none),
        stats: storage(dev, "stats", STATS_BYTES, wgpu::BufferUsages::COPY_SRC),
        out: storage(dev, "out", out_bytes, wgpu::BufferUsages::COPY_SRC),
        readback: staging(dev, STATS_BYTES + out_bytes),
        path: storage(dev, "path", 16, none),
    };
    let p = GpuParams {
        samples: k as u32,
        horizon: horizon as u32,
        inv_lambda: 1.0,
        shift: 1,
        ..GpuParams::default()
    };
    scoped(ctx, || {
        ctx.queue
            .write_buffer(&bufs.costs, 0, bytemuck::cast_slice(costs));
        ctx.queue
            .write_buffer(&bufs.actions, 0, bytemuck::cast_slice(actions));
        let cfg = PlannerConfig {
            samples: k,
            horizon,
            ..PlannerConfig::default()
        };
        let mut specs = ops(&bufs, &cfg, 16);
        specs.remove(0);
        for s in &mut specs {
            s.params = bytemuck::bytes_of(&p).to_vec();
        }
        let (_u, d) = kernels::build(dev, &ctx.queue, &mut pipes, specs);
        let mut enc = dev.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            kernels::record(dev, &mut pipes, &mut pass, &d);
        }
        enc.copy_buffer_to_buffer(&bufs.stats, 0, &bufs.readback, 0, STATS_BYTES);
        enc.copy_buffer_to_buffer(&bufs.out, 0, &bufs.readback, STATS_BYTES, out_bytes);
        ctx.queue.submit([enc.finish()]);
    })?;
    let bytes = read_mapped(ctx, &bufs.readback, STATS_BYTES + out_bytes)?;
    Ok((
        bytemuck::pod_read_unaligned(&bytes[..STATS_BYTES as usize]),
        bytemuck::pod_collect_to_vec(&bytes[STATS_BYTES as usize..]),
    ))
}

/// The planner's blocks the shaders mirror (for the layout test).
#[cfg(test)]
pub(crate) fn host_layouts() -> Vec<(&'static str, Vec<(&'static str, usize, usize)>, usize)> {
    use crate::gpu::host_layout;
    vec![
        host_layout!(
            "Params",
            GpuParams {
                samples,
                horizon,
                seed,
                cycle,
                smooth_mode,
                map_w,
                map_h,
                shift,
                dt,
                v_max,
                w_max,
                inv_lambda,
                sigma_v,
                sigma_w,
                inv_res,
                origin_x,
                origin_y,
                x0,
                y0,
                th0,
                gx,
                gy,
                a_prev_v,
                a_prev_w,
                w_goal,
                w_terminal,
                w_smooth,
                v_min,
                dv_max,
                dw_max,
                w_forward,
                w_twirl,
                w_heading,
                goal_cos,
                goal_sin,
                heading_radius,
                goal_tol,
                w_stop,
                w_path_follow,
                w_path_align,
                path_stride,
                path_cap,
                _pad2,
                _pad3,
            }
        ),
        host_layout!(
            "Stats",
            MppiStats {
                min_cost,
                best,
                weight_sum,
                _pad
            }
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_and_stats_sizes() {
        assert_eq!(std::mem::size_of::<GpuParams>(), 176);
        assert_eq!(std::mem::size_of::<GpuParams>() % 16, 0);
        assert_eq!(STATS_BYTES, 16);
    }
}
