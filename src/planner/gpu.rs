//! The host side of the WGSL planner. Buffers, pipelines and bind groups are created once in
//! [`GpuPlanner::new`]; the cost map is uploaded by `new`/`set_costmap` and stays on the GPU.
//! One cycle writes the 112-byte uniform block, records three dispatches (rollout, weights,
//! update) and one copy, and reads back only the new control sequence plus four stats words
//! (and the best sample's actions when [`PlannerConfig::best_trajectory`] is set).

use super::config::{GpuParams, PlannerConfig};
use super::costmap::CostMap;
use super::dynamics::{integrate, Control, State};
use super::{check_inputs, check_plan, HostState, Plan, Planner};
use crate::gpu::GpuContext;
use crate::{Error, Result};
use std::sync::Arc;

const COMMON: &str = include_str!("../../shaders/mppi_common.wgsl");
/// `shaders/mppi_rollout.wgsl` with the shared prelude.
pub const ROLLOUT_WGSL: &str = concat!(
    include_str!("../../shaders/mppi_common.wgsl"),
    include_str!("../../shaders/mppi_rollout.wgsl")
);
/// `shaders/mppi_weights.wgsl` with the shared prelude.
pub const WEIGHTS_WGSL: &str = concat!(
    include_str!("../../shaders/mppi_common.wgsl"),
    include_str!("../../shaders/mppi_weights.wgsl")
);
/// `shaders/mppi_update.wgsl` with the shared prelude.
pub const UPDATE_WGSL: &str = concat!(
    include_str!("../../shaders/mppi_common.wgsl"),
    include_str!("../../shaders/mppi_update.wgsl")
);
const _: () = assert!(!COMMON.is_empty());

const ROLLOUT_WG: u32 = 64;
const STATS_WORDS: usize = 4;

/// The WGSL Smooth-MPPI planner.
pub struct GpuPlanner {
    ctx: Arc<GpuContext>,
    cfg: PlannerConfig,
    map: CostMap,
    host: HostState,
    params: wgpu::Buffer,
    nominal: wgpu::Buffer,
    map_buf: wgpu::Buffer,
    lut: wgpu::Buffer,
    actions: wgpu::Buffer,
    costs: wgpu::Buffer,
    // Bound only through the bind groups; kept so every buffer's owner is visible here.
    _weights: wgpu::Buffer,
    _stats: wgpu::Buffer,
    out: wgpu::Buffer,
    readback: wgpu::Buffer,
    rollout: wgpu::ComputePipeline,
    weights_pipe: wgpu::ComputePipeline,
    update: wgpu::ComputePipeline,
    bg_rollout: wgpu::BindGroup,
    bg_weights: wgpu::BindGroup,
    bg_update: wgpu::BindGroup,
}

fn storage(dev: &wgpu::Device, label: &str, bytes: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(16),
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | extra,
        mapped_at_creation: false,
    })
}

fn pipeline(dev: &wgpu::Device, label: &str, src: &str) -> wgpu::ComputePipeline {
    let module = dev.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    dev.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(label),
        layout: None,
        module: &module,
        entry_point: Some("main"),
        compilation_options: Default::default(),
        cache: None,
    })
}

fn bind(
    dev: &wgpu::Device,
    pipe: &wgpu::ComputePipeline,
    bufs: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<_> = bufs
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    dev.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipe.get_bind_group_layout(0),
        entries: &entries,
    })
}

/// u8 cells packed four to a little-endian u32 word (as `cell_at` in the rollout unpacks).
fn pack_map(map: &CostMap) -> Vec<u8> {
    let mut b = map.data().to_vec();
    b.resize(map.data().len().div_ceil(4).max(4) * 4, 0);
    b
}

impl GpuPlanner {
    /// Creates every buffer and pipeline and uploads `map`. Errors when the configuration is
    /// invalid or exceeds the device's limits.
    pub fn new(ctx: Arc<GpuContext>, cfg: PlannerConfig, map: &CostMap) -> Result<Self> {
        cfg.validate()?;
        let (k, t) = (cfg.samples as u64, cfg.horizon as u64);
        let lim = &ctx.limits;
        let act_bytes = k * t * 2 * 4;
        if act_bytes > lim.max_storage_buffer_binding_size {
            return Err(Error::Planner(format!(
                "samples x horizon = {k} x {t} needs {act_bytes} bytes of actions, more than the \
                 device's storage binding limit {}",
                lim.max_storage_buffer_binding_size
            )));
        }
        let max_groups = lim.max_compute_workgroups_per_dimension as u64;
        if 2 * t > max_groups || k.div_ceil(ROLLOUT_WG as u64) > max_groups {
            return Err(Error::Planner(format!(
                "samples {k} / horizon {t} exceed the device's {max_groups} workgroups per dispatch"
            )));
        }
        let map_bytes = pack_map(map).len() as u64;
        if map_bytes > lim.max_storage_buffer_binding_size {
            return Err(Error::Planner(format!(
                "cost map of {map_bytes} bytes exceeds the device's storage binding limit"
            )));
        }
        let dev = &ctx.device;
        let none = wgpu::BufferUsages::empty();
        let params = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("mppi params"),
            size: std::mem::size_of::<GpuParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let nominal = storage(dev, "mppi nominal", t * 2 * 4, none);
        let map_buf = storage(dev, "mppi map", map_bytes, none);
        let lut = storage(dev, "mppi lut", 512 * 4, none);
        let actions = storage(dev, "mppi actions", act_bytes, none);
        let costs = storage(dev, "mppi costs", k * 4, wgpu::BufferUsages::COPY_SRC);
        let weights = storage(dev, "mppi weights", k * 4, none);
        let stats = storage(dev, "mppi stats", STATS_WORDS as u64 * 4, none);
        let out_bytes = (4 * t + STATS_WORDS as u64) * 4;
        let out = storage(dev, "mppi out", out_bytes, wgpu::BufferUsages::COPY_SRC);
        let readback = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("mppi readback"),
            size: out_bytes.max(k * 4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let rollout = pipeline(dev, "mppi_rollout", ROLLOUT_WGSL);
        let weights_pipe = pipeline(dev, "mppi_weights", WEIGHTS_WGSL);
        let update = pipeline(dev, "mppi_update", UPDATE_WGSL);
        let bg_rollout = bind(
            dev,
            &rollout,
            &[&params, &nominal, &map_buf, &lut, &actions, &costs],
        );
        let bg_weights = bind(dev, &weights_pipe, &[&params, &costs, &weights, &stats]);
        let bg_update = bind(
            dev,
            &update,
            &[&params, &actions, &weights, &stats, &nominal, &out],
        );
        ctx.queue
            .write_buffer(&lut, 0, bytemuck::cast_slice(&cfg.cell_cost_table()));
        ctx.queue.write_buffer(&map_buf, 0, &pack_map(map));
        let me = GpuPlanner {
            host: HostState::new(&cfg),
            map: map.clone(),
            ctx,
            cfg,
            params,
            nominal,
            map_buf,
            lut,
            actions,
            costs,
            _weights: weights,
            _stats: stats,
            out,
            readback,
            rollout,
            weights_pipe,
            update,
            bg_rollout,
            bg_weights,
            bg_update,
        };
        me.ctx.wait()?;
        Ok(me)
    }

    /// Reads back the rollout costs of the last cycle (for tests; not part of a cycle).
    pub fn read_costs(&self) -> Result<Vec<f32>> {
        let n = self.cfg.samples as u64 * 4;
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        enc.copy_buffer_to_buffer(&self.costs, 0, &self.readback, 0, n);
        self.ctx.queue.submit([enc.finish()]);
        self.read(n as usize / 4)
    }

    fn read(&self, words: usize) -> Result<Vec<f32>> {
        let slice = self.readback.slice(..(words * 4) as u64);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.ctx.wait()?;
        rx.recv()
            .map_err(|_| Error::Gpu("readback callback dropped".into()))?
            .map_err(|e| Error::Gpu(format!("readback failed: {e}")))?;
        let v = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("readback view failed: {e}")))?;
            bytemuck::cast_slice::<u8, f32>(&view).to_vec()
        };
        self.readback.unmap();
        Ok(v)
    }
}

impl Planner for GpuPlanner {
    fn plan(&mut self, state: State, goal: [f32; 2]) -> Result<Plan> {
        check_inputs(&self.map, state, goal)?;
        let p = self.host.params(&self.cfg, &self.map, state, goal);
        let q = &self.ctx.queue;
        q.write_buffer(&self.params, 0, bytemuck::bytes_of(&p));
        let t_n = self.cfg.horizon;
        let mut enc = self.ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&self.rollout);
            pass.set_bind_group(0, &self.bg_rollout, &[]);
            pass.dispatch_workgroups((self.cfg.samples as u32).div_ceil(ROLLOUT_WG), 1, 1);
            pass.set_pipeline(&self.weights_pipe);
            pass.set_bind_group(0, &self.bg_weights, &[]);
            pass.dispatch_workgroups(1, 1, 1);
            pass.set_pipeline(&self.update);
            pass.set_bind_group(0, &self.bg_update, &[]);
            pass.dispatch_workgroups(2 * t_n as u32, 1, 1);
        }
        let words = if self.cfg.best_trajectory {
            4 * t_n + STATS_WORDS
        } else {
            2 * t_n + STATS_WORDS
        };
        enc.copy_buffer_to_buffer(&self.out, 0, &self.readback, 0, (words * 4) as u64);
        q.submit([enc.finish()]);
        let out = self.read(words)?;
        let controls: Vec<Control> = (0..t_n)
            .map(|t| Control {
                v: out[2 * t],
                w: out[2 * t + 1],
            })
            .collect();
        let min_cost = out[2 * t_n];
        let best_trajectory = self.cfg.best_trajectory.then(|| {
            let b = &out[2 * t_n + STATS_WORDS..];
            let best: Vec<Control> = (0..t_n)
                .map(|t| Control {
                    v: b[2 * t],
                    w: b[2 * t + 1],
                })
                .collect();
            integrate(state, &best, self.cfg.dt)
        });
        let plan = Plan::new(
            state,
            controls,
            best_trajectory,
            min_cost,
            self.host.cycle,
            &self.cfg,
        );
        check_plan(&plan)?;
        // The GPU already holds the shifted nominal; keep the host mirror in step.
        self.host.shift(&plan.controls, self.cfg.shift);
        Ok(plan)
    }

    fn set_costmap(&mut self, map: &CostMap) -> Result<()> {
        let bytes = pack_map(map);
        if bytes.len() as u64 != self.map_buf.size() {
            if bytes.len() as u64 > self.ctx.limits.max_storage_buffer_binding_size {
                return Err(Error::Planner(format!(
                    "cost map of {} bytes exceeds the device's storage binding limit",
                    bytes.len()
                )));
            }
            self.map_buf = storage(
                &self.ctx.device,
                "mppi map",
                bytes.len() as u64,
                wgpu::BufferUsages::empty(),
            );
            self.bg_rollout = bind(
                &self.ctx.device,
                &self.rollout,
                &[
                    &self.params,
                    &self.nominal,
                    &self.map_buf,
                    &self.lut,
                    &self.actions,
                    &self.costs,
                ],
            );
        }
        self.ctx.queue.write_buffer(&self.map_buf, 0, &bytes);
        self.map = map.clone();
        Ok(())
    }

    fn reset(&mut self) {
        self.host = HostState::new(&self.cfg);
        let zeros = vec![0u8; self.cfg.horizon * 2 * 4];
        self.ctx.queue.write_buffer(&self.nominal, 0, &zeros);
    }

    fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    fn backend(&self) -> String {
        format!("gpu {}", self.ctx.describe())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shaders_validate_with_naga() {
        for (name, src) in [
            ("rollout", ROLLOUT_WGSL),
            ("weights", WEIGHTS_WGSL),
            ("update", UPDATE_WGSL),
        ] {
            let module = naga::front::wgsl::parse_str(src)
                .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
            naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::all(),
            )
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {e:?}"));
        }
    }

    #[test]
    fn params_layout_matches_wgsl_size() {
        assert_eq!(std::mem::size_of::<GpuParams>(), 112);
        assert_eq!(std::mem::size_of::<GpuParams>() % 16, 0);
    }
}
