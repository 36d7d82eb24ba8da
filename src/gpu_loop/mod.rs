//! The robot loop on the GPU: camera frame → control, with the frame's work kept on the
//! device and one readback per cycle.
//!
//! Per frame the host segments the image and cuts the crops (the CPU code of
//! [`crate::perception`]), then records into **one command encoder, submitted once**: the
//! network over the crops ([`GpuNet`], outputs left on the device), the OOD score per crop
//! (`shaders/ood_score.wgsl`), the fusion per segment (`segment_fuse.wgsl`), the cost per
//! segment (`segment_cost.wgsl`), the planner's grid painted through the ground lookup
//! (`paint_grid.wgsl`, into the buffer the planner binds in place:
//! [`GpuPlanner::with_device_map`]) and the planner's MPPI iterations. The one readback
//! holds the plan (stats block and control sequence) and a status word — and, when the
//! caller asks to save, the grid and the crops' network outputs, so the maps and every file
//! of `rsnet map` can be written from it.
//!
//! Uploaded per frame: the crop tensor, the crop → segment table (first crop, count per
//! segment), and the pixel → segment ids only when they changed. Uploaded once per camera
//! and grid: the ground lookup (cell → pixel), the class costs and the OOD statistics.
//!
//! [`RobotLoop`] is the call robot code makes once per frame: the GPU loop, or the host
//! path ([`HostLoop`]: [`process_frame`] then a planner, the maps crossing the bus) on the
//! CPU, by the rule of [`crate::backend`]; under `Auto` a GPU failure during a frame redoes
//! that frame on the CPU and stays there.
//!
//! ```no_run
//! use rsnet::gpu_loop::{LoopOptions, RobotLoop};
//! # fn f(opts: LoopOptions, image: &rsnet::Rgb8) -> rsnet::Result<()> {
//! let weights = rsnet::weights::load_default()?;
//! let mut robot = RobotLoop::new(&weights, rsnet::BackendChoice::Auto, opts, (image.width, image.height))?;
//! let start = rsnet::State { x: 0.5, y: 0.0, theta: 0.0 };
//! let out = robot.step(image, start, [4.0, 0.0], false)?;
//! println!("v {} ω {} ({} bytes read back)", out.plan.control.v, out.plan.control.w, out.readback_bytes);
//! # Ok(()) }
//! ```

pub mod kernels;
#[doc(hidden)] // single-kernel runs for the per-kernel tests, not an API
pub mod ops;

use crate::backend::{self, Backend, BackendChoice, Outputs};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::friction_bound::FrictionBound;
use crate::gpu::failure::{read_mapped, scoped, staging};
use crate::gpu::kernels::{self as gk, storage};
use crate::gpu::net::OutputLayout;
use crate::gpu::pipelines::Pipelines;
use crate::gpu::{GpuContext, GpuNet};
use crate::model::config::{BANDS, XF_STATS};
use crate::model::fold::Folded;
use crate::ood::OodStats;
use crate::perception::ground::GroundLookup;
use crate::perception::pipeline::{
    check_classified, finish_frame, process_frame, segment_frame, FrameOptions, FrameResult,
};
use crate::perception::segments::Segmentation;
use crate::perception::{
    check_map_inputs, crop, crop_list, fuse_segments, plan_crops, CropOutputs, SegmentResult,
    TerrainMaps,
};
use crate::planner::gpu::packed_len;
use crate::planner::{self, CostMap, GpuPlanner, Plan, Planner, PlannerConfig, State};
use crate::preprocess::{to_input, Rgb8};
use crate::weights::Weights;
use kernels::{CostTerms, PackedOod};
use std::sync::Arc;
use std::time::Instant;

/// What the loop runs each frame with.
#[derive(Clone, Debug)]
pub struct LoopOptions {
    /// Segments, crops, costs and the camera's projection (no point cloud: the GPU loop
    /// paints the flat-ground grid only).
    pub frame: FrameOptions,
    /// The planner.
    pub planner: PlannerConfig,
    /// MPPI iterations per frame (from the frame's start pose), at least 1.
    pub iters: usize,
}

/// Milliseconds of one frame.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LoopMs {
    /// Segmenting the frame (CPU).
    pub segment: f64,
    /// Crops, preprocessing, uploads and recording (CPU), or on the host path the network,
    /// fusion and projection.
    pub host: f64,
    /// From the submission to the readback in hand (GPU loop), or the planner's cycles on
    /// the host path.
    pub device: f64,
    /// The whole call.
    pub total: f64,
}

/// What one frame gave.
#[derive(Clone, Debug)]
pub struct LoopOutput {
    /// The plan (its `control` is the command to apply now).
    pub plan: Plan,
    /// The frame's maps and ground layers when saving was asked for (the cost layer is the
    /// grid the planner read), for writing files.
    pub frame: Option<FrameResult>,
    /// Bytes brought back from the device this frame (network outputs, grids, plans).
    pub readback_bytes: u64,
    /// Timings.
    pub ms: LoopMs,
    /// Where the frame ran.
    pub backend: Backend,
    /// Set when `Auto` redid this frame on the CPU after a GPU failure (says why).
    pub note: Option<String>,
}

/// The frame → control loop with its work on the GPU (module docs).
pub struct GpuRobotLoop {
    ctx: Arc<GpuContext>,
    net: GpuNet,
    planner: GpuPlanner,
    pipes: Pipelines,
    opts: FrameOptions,
    iters: usize,
    ood: Option<OodStats>,
    /// The weights' conservative friction bound (μ_lo in the saved frames' segments).
    bound: Option<FrictionBound>,
    ood_buf: Option<wgpu::Buffer>,
    packed_ood: Option<PackedOod>,
    labels: Option<Vec<String>>,
    input_size: usize,
    image_size: (usize, usize),
    lookup: GroundLookup,
    lookup_buf: wgpu::Buffer,
    grid_buf: wgpu::Buffer,
    class_costs: wgpu::Buffer,
    classes: usize,
    has_friction: bool,
    status: wgpu::Buffer,
    dummy: wgpu::Buffer,
    ids: Option<(Vec<u32>, wgpu::Buffer)>,
    staging: Option<wgpu::Buffer>,
    input: Vec<f32>,
}

fn u32_storage(
    ctx: &GpuContext,
    label: &str,
    words: usize,
    extra: wgpu::BufferUsages,
) -> wgpu::Buffer {
    storage(
        &ctx.device,
        label,
        words,
        extra | wgpu::BufferUsages::COPY_DST,
    )
}

impl GpuRobotLoop {
    /// Builds the network, the kernels and the planner on `ctx` for `image_size` frames, and
    /// uploads what stays for the run (ground lookup, class costs, OOD statistics).
    pub fn new(
        weights: &Weights,
        ctx: Arc<GpuContext>,
        opts: LoopOptions,
        image_size: (usize, usize),
    ) -> Result<GpuRobotLoop> {
        let fo = opts.frame;
        if fo.points.is_some() {
            return Err(Error::Input(
                "the GPU robot loop paints the flat-ground grid; a point cloud is painted on the host path"
                    .into(),
            ));
        }
        if opts.iters == 0 {
            return Err(Error::Input("MPPI iterations per frame must be ≥ 1".into()));
        }
        opts.planner.validate()?;
        let ood = OodStats::from_meta(&weights.meta)?;
        let bound = FrictionBound::from_meta(&weights.meta)?;
        let packed_ood = ood.as_ref().map(PackedOod::new);
        let lookup = GroundLookup::new(&fo.projection, image_size.0, image_size.1)?;
        let net = GpuNet::new(ctx.clone(), &Folded::new(&weights.params))?;
        let (classes, has_friction) = net.heads();
        if classes > 0 && fo.rules.class_costs.len() != classes {
            return Err(Error::Input(format!(
                "{} class costs for a {classes}-class terrain head",
                fo.rules.class_costs.len()
            )));
        }
        let grid_bytes = packed_len(&lookup.grid);
        let none = wgpu::BufferUsages::empty();
        let built = scoped(&ctx, || {
            let q = &ctx.queue;
            let grid_buf = u32_storage(
                &ctx,
                "loop grid",
                grid_bytes / 4,
                wgpu::BufferUsages::COPY_SRC,
            );
            let lookup_buf = u32_storage(&ctx, "loop lookup", lookup.pixel.len(), none);
            q.write_buffer(&lookup_buf, 0, bytemuck::cast_slice(&lookup.pixel));
            let costs: Vec<u32> = fo.rules.class_costs.iter().map(|&c| c as u32).collect();
            let class_costs = u32_storage(&ctx, "loop class costs", costs.len(), none);
            q.write_buffer(&class_costs, 0, bytemuck::cast_slice(&costs));
            let ood_buf = packed_ood.as_ref().map(|p| {
                let b = u32_storage(&ctx, "loop ood", p.data.len(), none);
                q.write_buffer(&b, 0, bytemuck::cast_slice(&p.data));
                b
            });
            let status = u32_storage(&ctx, "loop status", 1, wgpu::BufferUsages::COPY_SRC);
            let dummy = u32_storage(&ctx, "loop dummy", 4, none);
            (grid_buf, lookup_buf, class_costs, ood_buf, status, dummy)
        })?;
        let (grid_buf, lookup_buf, class_costs, ood_buf, status, dummy) = built;
        let planner =
            GpuPlanner::with_device_map(ctx.clone(), opts.planner, &lookup.grid, grid_buf.clone())?;
        let mut pipes = Pipelines::default();
        scoped(&ctx, || {
            for k in kernels::ROBOT_LOOP {
                pipes.get(&ctx.device, k);
            }
        })?;
        Ok(GpuRobotLoop {
            input_size: weights.params.input_size,
            labels: weights.meta.labels.clone(),
            ctx,
            net,
            planner,
            pipes,
            opts: fo,
            iters: opts.iters,
            ood,
            bound,
            ood_buf,
            packed_ood,
            image_size,
            lookup,
            lookup_buf,
            grid_buf,
            class_costs,
            classes,
            has_friction,
            status,
            dummy,
            ids: None,
            staging: None,
            input: Vec::new(),
        })
    }

    /// The device context.
    pub fn context(&self) -> &Arc<GpuContext> {
        &self.ctx
    }

    /// The planner (its configuration, backend).
    pub fn planner(&self) -> &GpuPlanner {
        &self.planner
    }

    /// The ground lookup the grid is painted through.
    pub fn lookup(&self) -> &GroundLookup {
        &self.lookup
    }

    /// One frame: segments and crops on the CPU, then network, OOD, fusion, costs, grid
    /// and `iters` MPPI iterations from `start` towards `goal` in one submission, and one
    /// readback. With `save`, the readback also carries the grid and the crops' network
    /// outputs, and [`LoopOutput::frame`] holds the maps and layers built from them.
    pub fn step(
        &mut self,
        image: &Rgb8,
        start: State,
        goal: [f32; 2],
        save: bool,
    ) -> Result<LoopOutput> {
        let t_all = Instant::now();
        if (image.width, image.height) != self.image_size {
            return Err(Error::Input(format!(
                "the frame is {}×{} but the loop was built for {}×{} frames",
                image.width, image.height, self.image_size.0, self.image_size.1
            )));
        }
        let t = Instant::now();
        let seg = segment_frame(image, &self.opts.segments)?;
        let segment_ms = ms(t);
        let t = Instant::now();
        check_map_inputs(image, &seg, &self.opts.map)?;
        if seg.count() >= u16::MAX as usize {
            return Err(Error::Input(format!(
                "{} segments: at most {} a frame",
                seg.count(),
                u16::MAX - 1
            )));
        }
        let mut segments = plan_crops(&seg, &self.opts.map);
        check_classified(&segments, &self.opts.map)?;
        let todo = crop_list(&segments);
        let n = todo.len();
        let mut input = std::mem::take(&mut self.input);
        input.clear();
        for &(_, sq) in &todo {
            to_input(&crop(image, sq)?, self.input_size, &mut input);
        }
        let mut table = Vec::with_capacity(2 * segments.len());
        let mut first = 0u32;
        for s in &segments {
            table.extend([first, s.crops.len() as u32]);
            first += s.crops.len() as u32;
        }
        let cells = self.lookup.pixel.len();
        let at_bytes = |at: OutputLayout| 4 * at.total() as u64;
        let plan_bytes = self.planner.result_bytes();
        // Readback: plan, status word, then (saving) the grid and the network outputs.
        let status_at = plan_bytes.next_multiple_of(4);
        let grid_at = status_at + 4;
        let grid_bytes = packed_len(&self.lookup.grid) as u64;
        let ctx = self.ctx.clone();
        let recorded = scoped(&ctx, || -> Result<(u64, OutputLayout)> {
            let (dev, q) = (&ctx.device, &ctx.queue);
            let ids_changed = self
                .ids
                .as_ref()
                .is_none_or(|(old, _)| old.as_slice() != seg.ids());
            if ids_changed {
                let b = u32_storage(
                    &ctx,
                    "loop ids",
                    seg.ids().len(),
                    wgpu::BufferUsages::empty(),
                );
                q.write_buffer(&b, 0, bytemuck::cast_slice(seg.ids()));
                self.ids = Some((seg.ids().to_vec(), b));
            }
            let ids_buf = &self.ids.as_ref().expect("uploaded above").1;
            let table_buf = u32_storage(
                &ctx,
                "loop crop table",
                table.len(),
                wgpu::BufferUsages::empty(),
            );
            q.write_buffer(&table_buf, 0, bytemuck::cast_slice(&table));
            let nseg = segments.len();
            let stride = kernels::fused_stride(self.classes);
            let fused = u32_storage(
                &ctx,
                "loop fused",
                nseg * stride,
                wgpu::BufferUsages::empty(),
            );
            let seg_cost = u32_storage(
                &ctx,
                "loop segment costs",
                nseg,
                wgpu::BufferUsages::empty(),
            );
            let scores = u32_storage(&ctx, "loop ood scores", n, wgpu::BufferUsages::empty());
            let k_ood = self.packed_ood.as_ref().map_or(0, |p| p.k);
            let proj = u32_storage(
                &ctx,
                "loop ood projections",
                n * k_ood,
                wgpu::BufferUsages::empty(),
            );
            let per = self.packed_ood.as_ref().map_or(0, |p| p.classes + 1);
            let forms = u32_storage(&ctx, "loop ood forms", n * per, wgpu::BufferUsages::empty());
            let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("rsnet robot loop"),
            });
            enc.clear_buffer(&self.status, 0, None);
            let pass = self.net.record_resident(&mut enc, &input, n)?;
            let at = pass.layout;
            let mut ops = Vec::new();
            if let (Some(p), Some(b)) = (&self.packed_ood, &self.ood_buf) {
                for m in kernels::ood_math(at, n, p) {
                    ops.push(m.bind(vec![
                        pass.out.clone(),
                        b.clone(),
                        scores.clone(),
                        proj.clone(),
                        forms.clone(),
                    ]));
                }
            }
            let has_ood = self.packed_ood.is_some();
            ops.push(
                kernels::fuse_math(at, nseg, n, self.has_friction, has_ood).bind(vec![
                    pass.out.clone(),
                    table_buf.clone(),
                    if has_ood {
                        scores.clone()
                    } else {
                        self.dummy.clone()
                    },
                    fused.clone(),
                    self.status.clone(),
                ]),
            );
            let rules = &self.opts.rules;
            let terms = CostTerms {
                unclassified: rules.unclassified,
                outlier: rules.outlier,
                ood_above: self.ood.as_ref().map(|s| kernels::ood_above(s.train_p99)),
            };
            let costs = if self.classes > 0 {
                self.class_costs.clone()
            } else {
                self.dummy.clone()
            };
            ops.push(kernels::cost_math(nseg, self.classes, terms).bind(vec![
                fused.clone(),
                costs,
                seg_cost.clone(),
            ]));
            ops.push(
                kernels::paint_math(cells, seg.ids().len(), nseg, rules.unclassified).bind(vec![
                    self.lookup_buf.clone(),
                    ids_buf.clone(),
                    seg_cost.clone(),
                    self.grid_buf.clone(),
                ]),
            );
            let (_uniforms, dispatches) = gk::build(dev, q, &mut self.pipes, ops);
            {
                let mut p = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("rsnet fuse, cost, paint"),
                    timestamp_writes: None,
                });
                gk::record(dev, &mut self.pipes, &mut p, &dispatches);
            }
            let total = if save {
                grid_at + grid_bytes.next_multiple_of(4) + at_bytes(at)
            } else {
                grid_at
            };
            if self.staging.as_ref().is_none_or(|s| s.size() < total) {
                self.staging = Some(staging(dev, total));
            }
            let st = self.staging.as_ref().expect("made above");
            self.planner
                .record_cycles(&mut enc, start, goal, self.iters, st, 0)?;
            enc.copy_buffer_to_buffer(&self.status, 0, st, status_at, 4);
            if save {
                enc.copy_buffer_to_buffer(&self.grid_buf, 0, st, grid_at, grid_bytes);
                let out_at = grid_at + grid_bytes.next_multiple_of(4);
                enc.copy_buffer_to_buffer(&pass.out, 0, st, out_at, at_bytes(at));
            }
            q.submit([enc.finish()]);
            Ok((total, at))
        })??;
        self.input = input;
        let (total, at) = recorded;
        let host_ms = ms(t);
        let t = Instant::now();
        let st = self.staging.as_ref().expect("made while recording");
        let bytes = read_mapped(&ctx, st, total)?;
        let device_ms = ms(t);
        let status = u32::from_le_bytes(
            bytes[status_at as usize..][..4]
                .try_into()
                .expect("4 bytes"),
        );
        // The cycles ran on the device whatever the status: the host's mirror of the warm
        // start follows them first, so the next frame starts where the device is.
        let plan = self
            .planner
            .finish_cycles(start, &bytes[..plan_bytes as usize], self.iters);
        if status > 0 {
            return Err(Error::Other(format!(
                "{status} segment(s): the network produced a non-finite spectrum or feature statistics"
            )));
        }
        let plan = plan?;
        let frame = if save {
            let mut grid = self.lookup.grid.clone();
            let g = &bytes[grid_at as usize..][..grid.data().len()];
            grid.data_mut().copy_from_slice(g);
            let out_at = (grid_at + grid_bytes.next_multiple_of(4)) as usize;
            let vals: Vec<f32> =
                bytemuck::pod_collect_to_vec(&bytes[out_at..][..at_bytes(at) as usize]);
            let outs = self.crop_outputs(&vals, at, &todo)?;
            let spectra =
                fuse_segments(&mut segments, &outs, self.ood.as_ref(), self.bound.as_ref());
            let maps = self.maps(seg, segments, spectra);
            let mut f = finish_frame(maps, self.lookup.clone(), grid, &self.opts)?;
            f.ms.segment = segment_ms;
            f.ms.total = ms(t_all);
            Some(f)
        } else {
            None
        };
        Ok(LoopOutput {
            plan,
            frame,
            readback_bytes: total,
            ms: LoopMs {
                segment: segment_ms,
                host: host_ms,
                device: device_ms,
                total: ms(t_all),
            },
            backend: Backend::Gpu,
            note: None,
        })
    }

    /// The crops' outputs from a read-back output buffer laid out as `at`.
    fn crop_outputs(
        &self,
        vals: &[f32],
        at: OutputLayout,
        todo: &[(usize, crate::perception::segments::Square)],
    ) -> Result<CropOutputs> {
        let n = todo.len();
        let ld = crate::gpu::net::BANDS_LD;
        let k = at.k_terrain;
        let raw = Outputs {
            batch: n,
            spectrum: (0..n)
                .flat_map(|r| vals[r * ld..r * ld + BANDS].iter().copied())
                .collect(),
            terrain_probs: (k > 0).then(|| vals[at.terrain()..at.terrain() + n * k].to_vec()),
            friction: self
                .has_friction
                .then(|| vals[at.friction()..at.friction() + n].to_vec()),
            xf_stats: vals[at.stats()..at.stats() + n * XF_STATS].to_vec(),
        };
        let mut outs = CropOutputs::default();
        outs.push(&raw, todo, self.ood.as_ref())?;
        Ok(outs)
    }

    fn maps(
        &self,
        seg: Segmentation,
        segments: Vec<SegmentResult>,
        spectra: Vec<f32>,
    ) -> TerrainMaps {
        TerrainMaps {
            segmentation: seg,
            segments,
            spectra,
            labels: self.labels.clone(),
            ood_threshold: self.ood.as_ref().map(|s| s.train_p99),
        }
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The host path of the same loop: [`process_frame`] (network on the engine's backend, the
/// outputs read back, fusion, costs and the grid on the CPU), the grid handed to the planner
/// ([`Planner::set_costmap`]: an upload on the GPU), then `iters` planner cycles (one
/// readback each on the GPU). What runs on the CPU, and what the GPU loop is measured
/// against.
pub struct HostLoop {
    grid: CostMap,
    engine: Engine,
    planner: Box<dyn Planner>,
    opts: FrameOptions,
    iters: usize,
    classes: usize,
}

impl HostLoop {
    /// The engine and the planner on `choice` (the rule of [`crate::backend`] for each).
    pub fn new(
        weights: &Weights,
        choice: BackendChoice,
        opts: LoopOptions,
        image_size: (usize, usize),
    ) -> Result<HostLoop> {
        if opts.iters == 0 {
            return Err(Error::Input("MPPI iterations per frame must be ≥ 1".into()));
        }
        let lookup = GroundLookup::new(&opts.frame.projection, image_size.0, image_size.1)?;
        let engine = Engine::new(weights.clone(), choice)?;
        let planner = planner::new_planner(choice, opts.planner, &lookup.grid)?;
        Ok(HostLoop {
            grid: lookup.grid,
            classes: weights.meta.labels.as_ref().map_or(0, Vec::len),
            engine,
            planner,
            opts: opts.frame,
            iters: opts.iters,
        })
    }

    /// The planner (its configuration, backend).
    pub fn planner(&self) -> &dyn Planner {
        self.planner.as_ref()
    }

    /// The engine (its backend).
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// One frame (the frame is always returned: the maps are on the host anyway).
    pub fn step(&mut self, image: &Rgb8, start: State, goal: [f32; 2]) -> Result<LoopOutput> {
        let t_all = Instant::now();
        let frame = process_frame(&mut self.engine, image, &self.opts, |_, _| {})?;
        self.planner.set_costmap(&frame.layers.cost)?;
        let t = Instant::now();
        let mut plan = self.planner.plan(start, goal)?;
        for _ in 1..self.iters {
            plan = self.planner.plan(start, goal)?;
        }
        let device_ms = ms(t);
        let crops: usize = frame.maps.segments.iter().map(|s| s.crops.len()).sum();
        let mut readback = 0u64;
        if self.engine.backend() == Backend::Gpu {
            // The network's outputs of every crop (GpuNet's output rows).
            readback += 4 * OutputLayout {
                n: crops,
                k_terrain: self.classes,
            }
            .total() as u64;
        }
        if self.planner.backend().starts_with("gpu") {
            // The mean and the best sample's actions (the best-sample fallback reads both).
            let words = 4 * self.planner.config().horizon as u64;
            readback += self.iters as u64 * (16 + 4 * words);
        }
        let ms_f = frame.ms;
        Ok(LoopOutput {
            plan,
            frame: Some(frame),
            readback_bytes: readback,
            ms: LoopMs {
                segment: ms_f.segment,
                host: ms_f.total - ms_f.segment,
                device: device_ms,
                total: ms(t_all),
            },
            backend: self.engine.backend(),
            note: None,
        })
    }
}

/// The loop robot code calls once per frame: the GPU loop, or the host path on the CPU, by
/// the rule of [`crate::backend`] (module docs).
pub struct RobotLoop {
    choice: BackendChoice,
    gpu: Option<GpuRobotLoop>,
    host: Option<HostLoop>,
    /// Kept under `Auto` to build the CPU path should the GPU fail.
    fallback: Option<(Weights, LoopOptions, (usize, usize))>,
    note: Option<String>,
}

impl RobotLoop {
    /// The loop on `choice` for `image_size` frames: `Gpu` the GPU loop or an error, `Cpu`
    /// the host path on the CPU, `Auto` the GPU loop on a hardware adapter, else the CPU
    /// (saying why in [`RobotLoop::note`]). A point cloud in the options keeps the host
    /// path (the GPU loop paints the flat-ground grid only).
    pub fn new(
        weights: &Weights,
        choice: BackendChoice,
        opts: LoopOptions,
        image_size: (usize, usize),
    ) -> Result<RobotLoop> {
        Self::on(
            weights,
            choice,
            backend::gpu_context(choice),
            opts,
            image_size,
        )
    }

    /// As [`RobotLoop::new`], on a given GPU context (or the error opening one gave).
    pub fn on(
        weights: &Weights,
        choice: BackendChoice,
        ctx: Result<Arc<GpuContext>>,
        opts: LoopOptions,
        image_size: (usize, usize),
    ) -> Result<RobotLoop> {
        let host_choice = |c: BackendChoice| match c {
            BackendChoice::Gpu => BackendChoice::Gpu,
            _ => BackendChoice::Cpu,
        };
        if opts.frame.points.is_some() || choice == BackendChoice::Cpu {
            let host = HostLoop::new(weights, host_choice(choice), opts, image_size)?;
            return Ok(RobotLoop {
                choice,
                gpu: None,
                host: Some(host),
                fallback: None,
                note: None,
            });
        }
        let sel = backend::select(choice, ctx, "the robot loop", |ctx| {
            GpuRobotLoop::new(weights, ctx, opts.clone(), image_size)
        })?;
        let (host, fallback) = match &sel.gpu {
            Some(_) => (
                None,
                (choice == BackendChoice::Auto).then(|| (weights.clone(), opts, image_size)),
            ),
            None => (
                Some(HostLoop::new(
                    weights,
                    BackendChoice::Cpu,
                    opts,
                    image_size,
                )?),
                None,
            ),
        };
        Ok(RobotLoop {
            choice,
            gpu: sel.gpu,
            host,
            fallback,
            note: sel.note,
        })
    }

    /// Which adapter runs the loop, or why it runs on the CPU (or went back to it).
    pub fn note(&self) -> Option<&str> {
        self.note.as_deref()
    }

    /// The ground grid's geometry (its cells are not this frame's).
    pub fn grid(&self) -> &CostMap {
        match (&self.gpu, &self.host) {
            (Some(g), _) => &g.lookup.grid,
            (None, Some(h)) => &h.grid,
            (None, None) => unreachable!("a RobotLoop always holds one loop"),
        }
    }

    /// Where the next frame runs.
    pub fn backend(&self) -> Backend {
        if self.gpu.is_some() {
            Backend::Gpu
        } else {
            Backend::Cpu
        }
    }

    /// A one-line description of where the planner runs.
    pub fn planner_backend(&self) -> String {
        match (&self.gpu, &self.host) {
            (Some(g), _) => g.planner().backend(),
            (None, Some(h)) => h.planner().backend(),
            (None, None) => unreachable!("a RobotLoop always holds one loop"),
        }
    }

    /// One frame → one plan ([`GpuRobotLoop::step`] or [`HostLoop::step`]); `save` asks the
    /// GPU loop to bring the grid and the maps back too (the host path always has them).
    pub fn step(
        &mut self,
        image: &Rgb8,
        start: State,
        goal: [f32; 2],
        save: bool,
    ) -> Result<LoopOutput> {
        let Some(g) = self.gpu.as_mut() else {
            return self
                .host
                .as_mut()
                .expect("a RobotLoop always holds one loop")
                .step(image, start, goal);
        };
        let failure = match g.step(image, start, goal, save) {
            Err(Error::Gpu(f)) => f,
            other => return other,
        };
        let Some(fb) = backend::runtime_fallback(self.choice, &failure, "frame", true) else {
            return Err(Error::Gpu(failure));
        };
        // The device may be torn: the CPU takes over for good, from the host's copy of the
        // planner's warm start before this frame.
        let g = self.gpu.take().expect("checked above");
        let (w, opts, size) = self
            .fallback
            .take()
            .expect("Auto keeps what the CPU path needs");
        let mut host = HostLoop::new(&w, BackendChoice::Cpu, opts, size)?;
        host.planner = Box::new(crate::planner::gpu::cpu_taking_over(
            &g.planner, &host.grid,
        )?);
        self.host = Some(host);
        self.note = Some(fb.note.clone());
        let mut out = self
            .host
            .as_mut()
            .expect("made above")
            .step(image, start, goal)?;
        out.note = Some(fb.note);
        Ok(out)
    }
}

/// The map the GPU loop painted, checked against the host's rule: `lookup.map` of the
/// pixels' segment costs ([`crate::perception::CostRules::cost`]) — for tests and the
/// benchmark's sanity check.
pub fn host_grid(frame: &FrameResult, opts: &FrameOptions) -> CostMap {
    let w = frame.maps.segmentation.width();
    frame
        .lookup
        .map(w, |x, y| opts.rules.cost(&frame.maps, x, y))
}
