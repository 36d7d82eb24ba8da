//! The multi-threaded, vectorised CPU Smooth-MPPI planner (also the oracle the GPU path is
//! tested against).
//!
//! Samples are processed in blocks of [`LANES`] with structure-of-arrays state, so the step
//! loop over lanes compiles to SIMD (the hot spots — hash, `ln_poly`, `sincos` — are
//! branch-free f32/u32 arithmetic); blocks run in parallel on rayon. The block kernel is
//! compiled twice (AVX2, baseline x86-64/other) and chosen at run time, because the crate is
//! built for generic x86-64. An AVX-512 variant was measured 30 % slower on the project's
//! Xeon (16- or 8-lane, mask-register selects), so there is none. No FMA is enabled, so every variant rounds like the WGSL
//! (LLVM never contracts a·b + c on its own). All scratch buffers live in the planner.

use super::config::{GpuParams, PlannerConfig, Variant};
use super::cost::{
    goal_cost, lethal_unknown_cost, smoothness_cost, terminal_cost, terrain_cost, terrain_per_metre,
};
use super::costmap::{CostMap, LETHAL};
use super::dynamics::{sincos, Control, State};
use super::lanes::{self, F, U};
use super::noise::sample_prefix;
use super::{check_inputs, check_plan, HostState, Plan, Planner};
use crate::Result;
use rayon::prelude::*;

pub use super::lanes::LANES;

/// What a rollout block reads.
struct Ctx<'a> {
    p: GpuParams,
    nom_v: &'a [f32],
    nom_w: &'a [f32],
    /// The map with a one-cell `LETHAL` border, `(h + 2) × (w + 2)`.
    map: &'a [u8],
    lut: &'a [f32; 512],
}

/// The CPU planner: owns a copy of the cost map and every scratch buffer.
pub struct CpuPlanner {
    cfg: PlannerConfig,
    map: CostMap,
    padded: Vec<u8>,
    lut: [f32; 512],
    pub(super) host: HostState,
    blocks: usize,
    /// Sampled actions, `[block][channel][t][lane]`.
    act: Vec<f32>,
    /// Rollout costs, `blocks · LANES` (padding lanes are +∞).
    costs: Vec<f32>,
    weights: Vec<f32>,
    new_v: Vec<f32>,
    new_w: Vec<f32>,
}

impl CpuPlanner {
    /// A planner for `cfg` over `map` (the map is copied; see [`Planner::set_costmap`]).
    pub fn new(cfg: PlannerConfig, map: &CostMap) -> Result<Self> {
        cfg.validate()?;
        let blocks = cfg.samples.div_ceil(LANES);
        let t = cfg.horizon;
        Ok(CpuPlanner {
            lut: cfg.cell_cost_table(),
            host: HostState::new(&cfg),
            map: map.clone(),
            padded: pad_map(map),
            blocks,
            act: vec![0.0; blocks * 2 * t * LANES],
            costs: vec![0.0; blocks * LANES],
            weights: vec![0.0; blocks * LANES],
            new_v: vec![0.0; t],
            new_w: vec![0.0; t],
            cfg,
        })
    }

    /// The rollout costs of the last cycle, one per sample (for tests and plots).
    pub fn costs(&self) -> &[f32] {
        &self.costs[..self.cfg.samples]
    }

    /// The controls sample `k` used in the last cycle.
    pub fn sample_controls(&self, k: usize) -> Vec<Control> {
        let t_n = self.cfg.horizon;
        let (b, l) = (k / LANES, k % LANES);
        let base = b * 2 * t_n * LANES;
        (0..t_n)
            .map(|t| Control {
                v: self.act[base + t * LANES + l],
                w: self.act[base + (t_n + t) * LANES + l],
            })
            .collect()
    }

    /// The poses sample `k` visited in the last cycle from `start`.
    pub fn sample_trajectory(&self, k: usize, start: State) -> Vec<State> {
        super::dynamics::integrate(start, &self.sample_controls(k), self.cfg.dt)
    }

    fn rollout(&mut self, state: State, goal: [f32; 2]) {
        let p = self.host.params(&self.cfg, &self.map, state, goal);
        let ctx = Ctx {
            p,
            nom_v: &self.host.nom_v,
            nom_w: &self.host.nom_w,
            map: &self.padded,
            lut: &self.lut,
        };
        let chunk = 2 * self.cfg.horizon * LANES;
        let k_total = self.cfg.samples;
        self.act
            .par_chunks_mut(chunk)
            .zip(self.costs.par_chunks_mut(LANES))
            .enumerate()
            .with_min_len(2)
            .for_each(|(b, (act, cost))| {
                let cost: &mut [f32; LANES] = cost.try_into().unwrap();
                rollout_block(&ctx, b, act, cost);
                for (l, c) in cost.iter_mut().enumerate() {
                    if b * LANES + l >= k_total {
                        *c = f32::INFINITY;
                    }
                }
            });
    }

    /// Weights softmax(−(c − min)/λ) and the weighted mean of the sampled actions.
    fn update(&mut self) -> (f32, usize) {
        let k_total = self.cfg.samples;
        let (mut cmin, mut best) = (f32::INFINITY, 0usize);
        for (k, &c) in self.costs[..k_total].iter().enumerate() {
            if c < cmin {
                cmin = c;
                best = k;
            }
        }
        let inv_l = 1.0 / self.cfg.lambda;
        let mut sum = 0.0f32;
        for (k, w) in self.weights.iter_mut().enumerate() {
            let c = self.costs[k];
            *w = if k < k_total {
                (-(c - cmin) * inv_l).exp()
            } else {
                0.0
            };
            sum += *w;
        }
        let inv = 1.0 / sum;
        self.weights.iter_mut().for_each(|w| *w *= inv);
        let t_n = self.cfg.horizon;
        self.new_v.iter_mut().for_each(|v| *v = 0.0);
        self.new_w.iter_mut().for_each(|v| *v = 0.0);
        for b in 0..self.blocks {
            let w: &[f32; LANES] = self.weights[b * LANES..][..LANES].try_into().unwrap();
            let a = &self.act[b * 2 * t_n * LANES..][..2 * t_n * LANES];
            for t in 0..t_n {
                let (av, aw) = (&a[t * LANES..][..LANES], &a[(t_n + t) * LANES..][..LANES]);
                let (mut sv, mut sw) = (0.0f32, 0.0f32);
                for l in 0..LANES {
                    sv += w[l] * av[l];
                    sw += w[l] * aw[l];
                }
                self.new_v[t] += sv;
                self.new_w[t] += sw;
            }
        }
        (cmin, best)
    }
}

impl Planner for CpuPlanner {
    fn plan(&mut self, state: State, goal: [f32; 2]) -> Result<Plan> {
        check_inputs(&self.map, state, goal)?;
        self.rollout(state, goal);
        let (cmin, best) = self.update();
        let controls: Vec<Control> = self
            .new_v
            .iter()
            .zip(&self.new_w)
            .map(|(&v, &w)| Control { v, w })
            .collect();
        let best_trajectory = self
            .cfg
            .best_trajectory
            .then(|| self.sample_trajectory(best, state));
        let plan = Plan::new(
            state,
            controls,
            best_trajectory,
            cmin,
            self.host.cycle,
            &self.cfg,
        );
        check_plan(&plan)?;
        self.host.shift(&plan.controls, self.cfg.shift);
        Ok(plan)
    }

    fn set_costmap(&mut self, map: &CostMap) -> Result<()> {
        self.map = map.clone();
        self.padded = pad_map(map);
        Ok(())
    }

    fn reset(&mut self) {
        self.host = HostState::new(&self.cfg);
    }

    fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    fn backend(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
}

/// The map with a one-cell `LETHAL` border (off the map is lethal).
fn pad_map(map: &CostMap) -> Vec<u8> {
    let (w, h) = (map.width(), map.height());
    let mut p = vec![LETHAL; (w + 2) * (h + 2)];
    for iy in 0..h {
        p[(iy + 1) * (w + 2) + 1..][..w].copy_from_slice(&map.data()[iy * w..][..w]);
    }
    p
}

fn rollout_block(ctx: &Ctx, b: usize, act: &mut [f32], cost: &mut [f32; LANES]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the feature was detected at run time.
            return unsafe { rollout_block_avx2(ctx, b, act, cost) };
        }
    }
    rollout_block_impl(ctx, b, act, cost)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rollout_block_avx2(ctx: &Ctx, b: usize, act: &mut [f32], cost: &mut [f32; LANES]) {
    rollout_block_impl(ctx, b, act, cost)
}

/// One block of [`LANES`] samples over the whole horizon. Mirrors `mppi_rollout` in
/// `shaders/mppi_rollout.wgsl` operation for operation (the same named cost terms of
/// [`super::cost`], in the same order).
#[inline(always)]
fn rollout_block_impl(ctx: &Ctx, b: usize, act: &mut [f32], cost: &mut [f32; LANES]) {
    let p = &ctx.p;
    let t_n = p.horizon as usize;
    let smooth = p.smooth_mode != 0;
    let (av, aw) = act.split_at_mut(t_n * LANES);
    let mut prefix = [0u32; LANES];
    let mut scale = [1.0f32; LANES];
    for l in 0..LANES {
        let k = (b * LANES + l) as u32;
        prefix[l] = sample_prefix(p.seed, p.cycle, k);
        // Sample 0 is the noise-free nominal sequence, so the mean is always a candidate.
        scale[l] = if k == 0 { 0.0 } else { 1.0 };
    }
    let prefix = U(prefix);
    let sv = F(scale) * F::splat(p.sigma_v);
    let sw = F(scale) * F::splat(p.sigma_w);
    let sp = F::splat;
    let (s0, c0) = sincos(p.th0);
    let (mut x, mut y, mut sn, mut cs) = (sp(p.x0), sp(p.y0), sp(s0), sp(c0));
    let (mut pv, mut pw) = (sp(p.a_prev_v), sp(p.a_prev_w));
    let mut c = sp(0.0);
    let mut d = sp(0.0);
    let (mut nprev_v, mut nprev_w) = (p.a_prev_v, p.a_prev_w);
    let (fw, fh) = (sp(p.map_w as f32), sp(p.map_h as f32));
    let dt = sp(p.dt);
    for t in 0..t_n {
        let (nv, nw) = (ctx.nom_v[t], ctx.nom_w[t]);
        let (dnv, dnw) = (nv - nprev_v, nw - nprev_w);
        nprev_v = nv;
        nprev_w = nw;
        let (z0, z1) = lanes::normal_pair(prefix, t as u32);
        let ev = sv * z0;
        let ew = sw * z1;
        let (v, w) = if smooth {
            (pv + sp(dnv) + dt * ev, pw + sp(dnw) + dt * ew)
        } else {
            (sp(nv) + ev, sp(nw) + ew)
        };
        let v = v.clamp(-p.v_max, p.v_max);
        let w = w.clamp(-p.w_max, p.w_max);
        av[t * LANES..][..LANES].copy_from_slice(&v.0);
        aw[t * LANES..][..LANES].copy_from_slice(&w.0);
        let (dv, dw) = (v - pv, w - pw);
        c = c + smoothness_cost(sp(p.w_smooth), dv, dw);
        pv = v;
        pw = w;
        // Unicycle step (dynamics::step): translate, then rotate (sin θ, cos θ) by ω·dt.
        x = x + v * cs * dt;
        y = y + v * sn * dt;
        let (sd, cd) = lanes::sincos_small(w * dt);
        let ns = sn * cd + cs * sd;
        cs = cs * cd - sn * sd;
        sn = ns;
        let (dx, dy) = (x - sp(p.gx), y - sp(p.gy));
        d = (dx * dx + dy * dy).sqrt();
        c = c + goal_cost(sp(p.w_goal), d, dt);
        let fx = ((x - sp(p.origin_x)) * sp(p.inv_res)).floor();
        let fy = ((y - sp(p.origin_y)) * sp(p.inv_res)).floor();
        // Index into the map padded with a lethal border: clamping to [-1, w] × [-1, h] sends
        // every off-map position to a border cell, so no mask is needed (the WGSL tests the
        // bounds instead; same result). Keeps the whole index computation in SIMD.
        let ix = (fx + sp(1.0)).clamp_to_u32(fw.0[0] + 1.0);
        let iy = (fy + sp(1.0)).clamp_to_u32(fh.0[0] + 1.0);
        // black_box materialises the index vector: otherwise LLVM sinks the whole index
        // computation into the scalar gather loop below, lane by lane (measured 10 % slower).
        let idx = std::hint::black_box(iy.wmul(p.map_w + 2).wadd(ix));
        let dist = v.abs() * dt;
        // The map lookup is a gather; done lane by lane.
        let mut tm = [0.0f32; LANES];
        let mut ts = [0.0f32; LANES];
        for l in 0..LANES {
            let cell = ctx.map[idx.0[l] as usize] as usize;
            tm[l] = terrain_per_metre(ctx.lut, cell);
            ts[l] = lethal_unknown_cost(ctx.lut, cell);
        }
        c = c + (terrain_cost(F(tm), dist) + F(ts));
    }
    let total = c + terminal_cost(sp(p.w_terminal), d);
    cost.copy_from_slice(&total.0);
}

/// The variant's name as the CLI and JSON print it.
pub fn variant_name(v: Variant) -> &'static str {
    match v {
        Variant::Smooth => "smppi",
        Variant::Vanilla => "mppi",
    }
}
