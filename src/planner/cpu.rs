//! The multi-threaded, vectorised CPU Smooth-MPPI planner (also the oracle the GPU path is
//! tested against).
//!
//! Samples are processed in blocks of N lanes ([`Kernel::lanes`]) with structure-of-arrays
//! state, so the step loop over lanes compiles to SIMD (the hot spots — hash, `ln_poly`,
//! `sincos` — are branch-free f32/u32 arithmetic); blocks run in parallel on rayon. The
//! block kernel is compiled four times, because the crate is built for generic x86-64: 16
//! lanes on AVX-512 with the map lookup as one gather of cell codes (`CellCode`), 16 or 8
//! lanes on AVX2 (16: two registers a value, two independent chains interleaved), 8 lanes
//! portable. Which runs is chosen by timing those the CPU runs on the planner's own problem
//! ([`Kernel::choose`], once per process and shape). A block draws the
//! noise of all its steps before the state recurrence, so that the noise (independent of
//! the state) overlaps instead of queueing behind the recurrence. All three are the same
//! arithmetic in
//! the same order: no FMA is enabled, so every variant rounds like the scalar reference and
//! the WGSL (LLVM never contracts a·b + c on its own), and costs and actions are
//! bit-identical whichever runs (tests below). All scratch buffers live in the planner.
//!
//! The update (weights and weighted mean) is parallel too: fixed partitions of
//! [`PART`] samples each accumulate Σ w·a per step into [`ACC`] lane sums, summed in
//! partition order, so the plan is bit-identical across kernels and thread counts.

use super::config::{GpuParams, PlannerConfig, Variant};
use super::cost::{
    arrival, goal_cost, lethal_unknown_cost, path_align_cost, path_follow_cost, smoothness_cost,
    step_critics, terminal_cost, terrain_cost, terrain_per_metre, until_arrived,
};
use super::costmap::{CostMap, LETHAL};
use super::dynamics::{sincos, Control, State};
use super::global_path::PathField;
use super::lanes::{self, F, U};
use super::noise::sample_prefix;
use super::{blind_zone, with_path, PathCache};
use super::{check_inputs, check_plan, CycleResult, HostState, Plan, Planner};
use crate::Result;
use rayon::prelude::*;

pub use super::lanes::{LANES, WIDE};

/// Samples per partition of the update; a multiple of [`ACC`] (so of every kernel's width).
pub const PART: usize = 128;
/// Lane sums per step of the update's accumulators (`k mod ACC` picks the sum).
pub const ACC: usize = 16;
const _: () =
    assert!(PART.is_multiple_of(ACC) && ACC.is_multiple_of(WIDE) && ACC.is_multiple_of(LANES));

/// Extra bytes after the padded map: the AVX-512 lookup gathers 4 bytes at each cell index.
const MAP_SLACK: usize = 3;

/// Which rollout kernel runs (all compute bit-identical results).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// 16 lanes, AVX-512 F/BW/DQ/VL, the map lookup as `vpgatherdd`.
    Avx512,
    /// 16 lanes, AVX2 (two 8-lane halves a value), the map lookup as `vpgatherdd`.
    Avx2WideGather,
    /// 8 lanes, AVX2, the map lookup as `vpgatherdd`.
    Avx2Gather,
    /// 16 lanes, AVX2 (two 8-lane halves a value).
    Avx2Wide,
    /// 8 lanes, AVX2.
    Avx2,
    /// 8 lanes, whatever the build target has.
    Portable,
}

/// Every kernel, in the order [`Kernel::choose`] breaks ties.
pub const KERNELS: [Kernel; 6] = [
    Kernel::Avx512,
    Kernel::Avx2WideGather,
    Kernel::Avx2Gather,
    Kernel::Avx2Wide,
    Kernel::Avx2,
    Kernel::Portable,
];

/// A kernel choice: the kernel and how [`crate::cpu::autotune::pick`] made it.
#[derive(Clone, Debug, PartialEq)]
pub struct KernelChoice {
    /// The kernel that runs.
    pub kernel: Kernel,
    /// The candidates' times (or that `RSNET_PLANNER_KERNEL` forced it).
    pub how: crate::cpu::autotune::Choice,
}

/// The choices made so far in this process, by (samples, horizon).
static CHOICES: std::sync::Mutex<Vec<((usize, usize), KernelChoice)>> =
    std::sync::Mutex::new(Vec::new());

impl Kernel {
    /// The kernels this CPU runs, in [`KERNELS`] order; without AVX2 only the portable one
    /// (with AVX2 the portable kernel is never the fastest, so it is not timed).
    pub fn candidates() -> Vec<Kernel> {
        let simd: Vec<Kernel> = KERNELS
            .into_iter()
            .filter(|&k| k != Kernel::Portable && k.available())
            .collect();
        if simd.is_empty() {
            vec![Kernel::Portable]
        } else {
            simd
        }
    }

    /// The kernel `RSNET_PLANNER_KERNEL` (any [`Kernel::name`]; empty or
    /// `auto`: none) names, when it runs here.
    pub fn forced() -> Option<Kernel> {
        crate::cpu::autotune::env_override("RSNET_PLANNER_KERNEL")
            .and_then(|n| Kernel::from_name(&n))
            .filter(|k| k.available())
    }

    /// The kernel for planners of `cfg` on maps like `map`: [`Kernel::forced`] when set,
    /// else the fastest of [`Kernel::candidates`], each timed for a few milliseconds on
    /// full cycles (rollouts and update) of `cfg` on `map` from its centre. Made once per
    /// process for each (samples, horizon) and cached ([`Kernel::choice_for`]); every kernel
    /// plans the same, bit for bit, so the choice changes only the time.
    pub fn choose(cfg: &PlannerConfig, map: &CostMap) -> Kernel {
        let key = (cfg.samples, cfg.horizon);
        if let Some(c) = Kernel::choice_for(key.0, key.1) {
            return c.kernel;
        }
        // Measured without the lock held (the candidates run on the rayon pool, whose
        // workers may be waiting to choose too); the first choice stored wins.
        let choice = Kernel::measure(cfg, map, Kernel::forced());
        let mut done = CHOICES.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, c)) = done.iter().find(|(k, _)| *k == key) {
            return c.kernel;
        }
        let kernel = choice.kernel;
        done.push((key, choice));
        kernel
    }

    /// The choice [`Kernel::choose`] made for (samples, horizon), if it ran.
    pub fn choice_for(samples: usize, horizon: usize) -> Option<KernelChoice> {
        let done = CHOICES.lock().unwrap_or_else(|e| e.into_inner());
        done.iter()
            .find(|(k, _)| *k == (samples, horizon))
            .map(|(_, c)| c.clone())
    }

    /// Times the candidates (plus `forced`, which wins untimed) on `cfg` over `map`.
    fn measure(cfg: &PlannerConfig, map: &CostMap, forced: Option<Kernel>) -> KernelChoice {
        use crate::cpu::autotune::{pick, Candidate};
        let mut kernels = Kernel::candidates();
        if let Some(f) = forced {
            if !kernels.contains(&f) {
                kernels.push(f);
            }
        }
        let (w, h) = (map.width() as f32, map.height() as f32);
        let [ox, oy] = map.origin();
        let res = map.resolution();
        let start = State {
            x: ox + 0.5 * w * res,
            y: oy + 0.5 * h * res,
            theta: 0.0,
        };
        let goal = [ox + 0.8 * w * res, oy + 0.8 * h * res];
        let mut planners: Vec<(Kernel, Option<(CpuPlanner, GpuParams)>)> = kernels
            .iter()
            .map(|&k| {
                let pl = (forced.is_none() && kernels.len() > 1)
                    .then(|| CpuPlanner::with_kernel(cfg.clone(), map, k).ok())
                    .flatten()
                    .map(|mut pl| {
                        let p = pl.prepare(start, goal);
                        (pl, p)
                    });
                (k, pl)
            })
            .collect();
        let mut cands: Vec<Candidate> = planners
            .iter_mut()
            .map(|(k, pl)| {
                Candidate::new(k.name(), move || {
                    if let Some((pl, p)) = pl.as_mut() {
                        let p = *p;
                        std::hint::black_box(rayon::scope(|_| {
                            pl.rollout(p);
                            pl.update()
                        }));
                    }
                })
            })
            .collect();
        let how = pick(
            &mut cands,
            std::time::Duration::from_millis(6),
            forced.map(Kernel::name),
        );
        KernelChoice {
            kernel: kernels[how.index],
            how,
        }
    }

    /// The kernel a name (as [`Kernel::name`] prints it) stands for.
    pub fn from_name(name: &str) -> Option<Kernel> {
        KERNELS.into_iter().find(|k| k.name() == name)
    }

    /// "avx512", "avx2x16g", "avx2g", "avx2x16", "avx2" or "portable".
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Avx512 => "avx512",
            Kernel::Avx2WideGather => "avx2x16g",
            Kernel::Avx2Gather => "avx2g",
            Kernel::Avx2Wide => "avx2x16",
            Kernel::Avx2 => "avx2",
            Kernel::Portable => "portable",
        }
    }

    /// Samples per block.
    pub fn lanes(self) -> usize {
        match self {
            Kernel::Avx512 | Kernel::Avx2Wide | Kernel::Avx2WideGather => WIDE,
            Kernel::Avx2 | Kernel::Avx2Gather | Kernel::Portable => LANES,
        }
    }

    /// Whether this CPU runs it.
    pub fn available(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 | Kernel::Avx2Wide | Kernel::Avx2Gather | Kernel::Avx2WideGather => {
                std::arch::is_x86_feature_detected!("avx2")
            }
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512 => {
                std::env::var_os("RSNET_NO_AVX512").is_none()
                    && std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512dq")
                    && std::arch::is_x86_feature_detected!("avx512vl")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// What a rollout block reads.
struct Ctx<'a> {
    p: GpuParams,
    nom_v: &'a [f32],
    nom_w: &'a [f32],
    /// The map with a one-cell `LETHAL` border, `(h + 2) × (w + 2)`, then [`MAP_SLACK`]
    /// more bytes (empty when `coded` is used).
    map: &'a [u8],
    /// The same cells as [`CellCode`]s (empty when the table cannot be coded).
    coded: &'a [u32],
    lut: &'a [f32; 512],
    /// The global path's field on the padded grid (the border and, when no path is
    /// active, everything `[cap, 0, 0, 0]`; read only when a path weight is set).
    path: &'a [[f32; 4]],
}

/// The cost table's two entries of a cell in one word, so that the lookup is one load (one
/// gather on AVX-512) instead of three dependent ones: `t` for a cell whose lethal/unknown
/// entry is +0 and terrain entry `t` has a clear sign bit, `l | 2³¹` for one whose terrain
/// entry is +0 and lethal/unknown entry `l` has a clear sign bit. Every table
/// [`PlannerConfig::cell_cost_table`] makes with non-negative weights is such (terrain
/// entries up to 252, lethal/unknown above); other tables (a weight of −0.0) keep the bytes.
struct CellCode;

impl CellCode {
    /// Each cell value's code, or None when the table does not fit the scheme.
    fn table(lut: &[f32; 512]) -> Option<[u32; 256]> {
        let mut code = [0u32; 256];
        for (c, e) in code.iter_mut().enumerate() {
            let (tm, ts) = (lut[c].to_bits(), lut[256 + c].to_bits());
            *e = if ts == 0 && tm >> 31 == 0 {
                tm
            } else if tm == 0 && ts >> 31 == 0 {
                ts | 1 << 31
            } else {
                return None;
            };
        }
        Some(code)
    }

    /// (terrain per metre, lethal/unknown) back from the codes: exactly the table's entries.
    #[inline(always)]
    fn decode<const N: usize>(code: U<N>) -> (F<N>, F<N>) {
        let (mut tm, mut ts) = ([0.0f32; N], [0.0f32; N]);
        for l in 0..N {
            let u = code.0[l];
            let obstacle = ((u as i32) >> 31) as u32;
            tm[l] = f32::from_bits(u & !obstacle);
            ts[l] = f32::from_bits(u & obstacle & 0x7fff_ffff);
        }
        (F(tm), F(ts))
    }
}

/// The padded map as the kernels read it.
enum Cells {
    /// [`CellCode`]s.
    Coded(Vec<u32>),
    /// Cell bytes, then [`MAP_SLACK`] bytes.
    Bytes(Vec<u8>),
}

impl Cells {
    fn new(map: &CostMap, lut: &[f32; 512]) -> Cells {
        let bytes = pad_map(map);
        match CellCode::table(lut) {
            Some(code) => Cells::Coded(
                bytes[..bytes.len() - MAP_SLACK]
                    .iter()
                    .map(|&c| code[c as usize])
                    .collect(),
            ),
            None => Cells::Bytes(bytes),
        }
    }
}

/// The CPU planner: owns a copy of the cost map and every scratch buffer.
pub struct CpuPlanner {
    cfg: PlannerConfig,
    map: CostMap,
    cells: Cells,
    lut: [f32; 512],
    pub(super) host: HostState,
    kernel: Kernel,
    /// The global path and its field padded as the map (empty until a path is searched).
    path: PathCache,
    path_padded: Vec<[f32; 4]>,
    path_version: u64,
    /// Sampled actions, `[block][channel][t][lane]` (`kernel.lanes()` lanes).
    act: Vec<f32>,
    /// Rollout costs, `blocks · lanes` (padding lanes are +∞).
    costs: Vec<f32>,
    /// Per partition: Σ w·a, `[channel][t][ACC]`.
    acc: Vec<f32>,
    /// Per partition: Σ w.
    wsum: Vec<f32>,
    new_v: Vec<f32>,
    new_w: Vec<f32>,
}

impl CpuPlanner {
    /// A planner for `cfg` over `map` (the map is copied; see [`Planner::set_costmap`]), on
    /// the kernel [`Kernel::choose`] picks.
    pub fn new(cfg: PlannerConfig, map: &CostMap) -> Result<Self> {
        cfg.validate()?;
        let kernel = Kernel::choose(&cfg, map);
        Self::with_kernel(cfg, map, kernel)
    }

    /// As [`CpuPlanner::new`] on a given kernel (the portable one if `kernel` cannot run
    /// here). For tests and measurements: every kernel plans the same.
    pub fn with_kernel(cfg: PlannerConfig, map: &CostMap, kernel: Kernel) -> Result<Self> {
        cfg.validate()?;
        let kernel = if kernel.available() {
            kernel
        } else {
            Kernel::Portable
        };
        let n = kernel.lanes();
        let blocks = cfg.samples.div_ceil(n);
        let parts = (blocks * n).div_ceil(PART);
        let t = cfg.horizon;
        let lut = cfg.cell_cost_table();
        Ok(CpuPlanner {
            cells: Cells::new(map, &lut),
            lut,
            host: HostState::new(&cfg),
            map: map.clone(),
            kernel,
            act: vec![0.0; blocks * 2 * t * n],
            costs: vec![0.0; blocks * n],
            acc: vec![0.0; parts * 2 * t * ACC],
            wsum: vec![0.0; parts],
            new_v: vec![0.0; t],
            new_w: vec![0.0; t],
            path: PathCache::default(),
            path_padded: Vec::new(),
            path_version: 0,
            cfg,
        })
    }

    /// The kernel that runs the rollouts.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The rollout costs of the last cycle, one per sample (for tests and plots).
    pub fn costs(&self) -> &[f32] {
        &self.costs[..self.cfg.samples]
    }

    /// The controls sample `k` used in the last cycle.
    pub fn sample_controls(&self, k: usize) -> Vec<Control> {
        let t_n = self.cfg.horizon;
        let n = self.kernel.lanes();
        let (b, l) = (k / n, k % n);
        let base = b * 2 * t_n * n;
        (0..t_n)
            .map(|t| Control {
                v: self.act[base + t * n + l],
                w: self.act[base + (t_n + t) * n + l],
            })
            .collect()
    }

    /// The poses sample `k` visited in the last cycle from `start`.
    pub fn sample_trajectory(&self, k: usize, start: State) -> Vec<State> {
        super::dynamics::integrate(start, &self.sample_controls(k), self.cfg.dt)
    }

    /// The blind zone and the global path before a cycle: frees the zone's unknown cells
    /// (recoding the map when any changed), searches the path when the goal or map changed
    /// and pads its field. Returns the cycle's uniform block.
    fn prepare(&mut self, state: State, goal: [f32; 2]) -> GpuParams {
        if blind_zone::clear(&mut self.map, state, &self.cfg) > 0 {
            self.cells = Cells::new(&self.map, &self.lut);
        }
        self.path.update(&self.map, goal, &self.cfg);
        if self.path.version != self.path_version {
            self.path_version = self.path.version;
            self.path_padded = match self.path.field.as_ref() {
                Some(f) => pad_field(&self.map, f),
                None => Vec::new(),
            };
        }
        let p = self.host.params(&self.cfg, &self.map, state, goal);
        with_path(p, &self.cfg, self.path.active(state))
    }

    fn rollout(&mut self, p: GpuParams) {
        let ctx = Ctx {
            p,
            nom_v: &self.host.nom_v,
            nom_w: &self.host.nom_w,
            map: match &self.cells {
                Cells::Bytes(b) => b,
                Cells::Coded(_) => &[],
            },
            coded: match &self.cells {
                Cells::Coded(c) => c,
                Cells::Bytes(_) => &[],
            },
            lut: &self.lut,
            path: &self.path_padded,
        };
        let (act, costs) = (&mut self.act[..], &mut self.costs[..]);
        let k_total = self.cfg.samples;
        let coded = matches!(self.cells, Cells::Coded(_));
        match (self.kernel, coded) {
            // SAFETY (all four): `with_kernel` checked that the CPU has the features.
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, true) => run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                rollout_block_avx512::<true>(c, b, a, o)
            }),
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx512, false) => run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                rollout_block_avx512::<false>(c, b, a, o)
            }),
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2WideGather, true) => {
                run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                    rollout_block_avx2_gather::<true, WIDE>(c, b, a, o)
                })
            }
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2WideGather, false) => {
                run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                    rollout_block_avx2_gather::<false, WIDE>(c, b, a, o)
                })
            }
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2Gather, true) => {
                run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                    rollout_block_avx2_gather::<true, LANES>(c, b, a, o)
                })
            }
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2Gather, false) => {
                run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                    rollout_block_avx2_gather::<false, LANES>(c, b, a, o)
                })
            }
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2Wide, true) => {
                run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                    rollout_block_avx2_wide::<true>(c, b, a, o)
                })
            }
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2Wide, false) => {
                run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                    rollout_block_avx2_wide::<false>(c, b, a, o)
                })
            }
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, true) => run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                rollout_block_avx2::<true>(c, b, a, o)
            }),
            #[cfg(target_arch = "x86_64")]
            (Kernel::Avx2, false) => run_blocks(&ctx, act, costs, k_total, |c, b, a, o| unsafe {
                rollout_block_avx2::<false>(c, b, a, o)
            }),
            (_, true) => run_blocks(&ctx, act, costs, k_total, rollout_block_portable::<true>),
            (_, false) => run_blocks(&ctx, act, costs, k_total, rollout_block_portable::<false>),
        }
    }

    /// Weights exp(−(c − min)/λ) and the weighted mean of the sampled actions, normalised
    /// once at the end (softmax weights). Returns the lowest cost and its sample.
    fn update(&mut self) -> (f32, usize) {
        let k_total = self.cfg.samples;
        let (mut cmin, mut best) = (f32::INFINITY, 0usize);
        for (k, &c) in self.costs[..k_total].iter().enumerate() {
            if c < cmin {
                cmin = c;
                best = k;
            }
        }
        let t_n = self.cfg.horizon;
        let u = Upd {
            costs: &self.costs,
            act: &self.act,
            k_total,
            t_n,
            cmin,
            inv_l: 1.0 / self.cfg.lambda,
        };
        let kernel = self.kernel;
        self.acc
            .par_chunks_mut(2 * t_n * ACC)
            .zip(self.wsum.par_iter_mut())
            .enumerate()
            .for_each(|(part, (acc, ws))| {
                *ws = match kernel {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: `with_kernel` checked the features.
                    Kernel::Avx512 => unsafe { accumulate_avx512(&u, part, acc) },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: `with_kernel` checked the features.
                    Kernel::Avx2 | Kernel::Avx2Gather => unsafe { accumulate_avx2(&u, part, acc) },
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: `with_kernel` checked the features.
                    Kernel::Avx2Wide | Kernel::Avx2WideGather => unsafe {
                        accumulate_avx2_wide(&u, part, acc)
                    },
                    _ => accumulate::<LANES>(&u, part, acc, mul_add_lanes),
                }
            });
        // Partition order, whatever thread did which: the plan does not depend on the
        // thread count.
        let (first, rest) = self.acc.split_at_mut(2 * t_n * ACC);
        for a in rest.chunks_exact(2 * t_n * ACC) {
            for (f, x) in first.iter_mut().zip(a) {
                *f += x;
            }
        }
        let sum: f32 = self.wsum.iter().sum();
        let inv = 1.0 / sum;
        for t in 0..t_n {
            self.new_v[t] = first[t * ACC..][..ACC].iter().sum::<f32>() * inv;
            self.new_w[t] = first[(t_n + t) * ACC..][..ACC].iter().sum::<f32>() * inv;
        }
        (cmin, best)
    }
}

/// What the update's partitions read.
struct Upd<'a> {
    costs: &'a [f32],
    act: &'a [f32],
    k_total: usize,
    t_n: usize,
    cmin: f32,
    inv_l: f32,
}

/// Partition `part` of the update on the layout of an N-lane kernel: overwrites `acc`
/// (`[channel][t][ACC]`) with Σ_k w_k·a_k[t] over its samples, lane sum `k mod ACC` taking
/// sample k, in increasing k; returns Σ w_k in increasing k. Samples past K weigh 0. Every
/// N gives the same bits (each lane sum sees the same samples in the same order).
#[inline(always)]
fn accumulate<const N: usize>(
    u: &Upd,
    part: usize,
    acc: &mut [f32],
    mul_add: impl Fn(&mut [f32; N], &[f32; N], &[f32; N]),
) -> f32 {
    let mut w = [0.0f32; PART];
    let k0 = part * PART;
    let k1 = (k0 + PART).min(u.costs.len());
    let mut sum = 0.0f32;
    for (k, wk) in (k0..k1).zip(w.iter_mut()) {
        *wk = if k < u.k_total {
            (-(u.costs[k] - u.cmin) * u.inv_l).exp()
        } else {
            0.0
        };
        sum += *wk;
    }
    let rows = 2 * u.t_n;
    let acc = &mut acc[..rows * ACC];
    acc.fill(0.0);
    for k in (k0..k1).step_by(N) {
        let (b, j0) = (k / N, k % ACC);
        let wb: &[f32; N] = w[k - k0..][..N].try_into().unwrap();
        let a = &u.act[b * rows * N..][..rows * N];
        for (src, dst) in a.chunks_exact(N).zip(acc.chunks_exact_mut(ACC)) {
            let src: &[f32; N] = src.try_into().unwrap();
            let dst: &mut [f32; N] = (&mut dst[j0..][..N]).try_into().unwrap();
            mul_add(dst, wb, src);
        }
    }
    sum
}

/// `dst += w · a`, lane by lane (a multiply, then an add: no FMA).
#[inline(always)]
fn mul_add_lanes<const N: usize>(dst: &mut [f32; N], w: &[f32; N], a: &[f32; N]) {
    for l in 0..N {
        dst[l] += w[l] * a[l];
    }
}

/// [`mul_add_lanes`] on 16 lanes in one register each: written out because LLVM vectorises
/// the 16-lane loop nest the wrong way round (gathers across rows).
///
/// # Safety
/// The CPU has AVX-512 F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn mul_add_wide(dst: &mut [f32; WIDE], w: &[f32; WIDE], a: &[f32; WIDE]) {
    use std::arch::x86_64::*;
    // SAFETY: each pointer is to 16 f32s, the widths of the unaligned loads and store.
    unsafe {
        let p = _mm512_mul_ps(_mm512_loadu_ps(w.as_ptr()), _mm512_loadu_ps(a.as_ptr()));
        _mm512_storeu_ps(
            dst.as_mut_ptr(),
            _mm512_add_ps(_mm512_loadu_ps(dst.as_ptr()), p),
        );
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
unsafe fn accumulate_avx512(u: &Upd, part: usize, acc: &mut [f32]) -> f32 {
    // SAFETY: this function has the feature `mul_add_wide` needs.
    accumulate::<WIDE>(u, part, acc, |d, w, a| unsafe { mul_add_wide(d, w, a) })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn accumulate_avx2(u: &Upd, part: usize, acc: &mut [f32]) -> f32 {
    accumulate::<LANES>(u, part, acc, mul_add_lanes)
}

/// [`mul_add_lanes`] on 16 lanes as two 8-lane AVX registers (see [`mul_add_wide`]).
///
/// # Safety
/// The CPU has AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn mul_add_wide_avx2(dst: &mut [f32; WIDE], w: &[f32; WIDE], a: &[f32; WIDE]) {
    use std::arch::x86_64::*;
    // SAFETY: each pointer is to 16 f32s, two unaligned 8-float loads and stores each.
    unsafe {
        for h in [0, 8] {
            let p = _mm256_mul_ps(
                _mm256_loadu_ps(w.as_ptr().add(h)),
                _mm256_loadu_ps(a.as_ptr().add(h)),
            );
            let d = dst.as_mut_ptr().add(h);
            _mm256_storeu_ps(d, _mm256_add_ps(_mm256_loadu_ps(d), p));
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn accumulate_avx2_wide(u: &Upd, part: usize, acc: &mut [f32]) -> f32 {
    // SAFETY: this function has the feature `mul_add_wide_avx2` needs.
    accumulate::<WIDE>(u, part, acc, |d, w, a| unsafe {
        mul_add_wide_avx2(d, w, a)
    })
}

/// Runs `block` over every block of N samples in parallel; padding lanes cost +∞.
fn run_blocks<const N: usize>(
    ctx: &Ctx,
    act: &mut [f32],
    costs: &mut [f32],
    k_total: usize,
    block: impl Fn(&Ctx, usize, &mut [f32], &mut [f32; N]) + Sync,
) {
    let chunk = 2 * ctx.p.horizon as usize * N;
    act.par_chunks_mut(chunk)
        .zip(costs.par_chunks_mut(N))
        .enumerate()
        .with_min_len(2)
        .for_each(|(b, (act, cost))| {
            let cost: &mut [f32; N] = cost.try_into().unwrap();
            block(ctx, b, act, cost);
            for (l, c) in cost.iter_mut().enumerate() {
                if b * N + l >= k_total {
                    *c = f32::INFINITY;
                }
            }
        });
}

impl Planner for CpuPlanner {
    fn plan(&mut self, state: State, goal: [f32; 2]) -> Result<Plan> {
        check_inputs(&self.map, state, goal)?;
        // One hand-over to the pool for both parallel passes: called from outside it, each
        // parallel iterator would wake a worker and put this thread to sleep on its own.
        let p = self.prepare(state, goal);
        let (cmin, best) = rayon::scope(|_| {
            self.rollout(p);
            self.update()
        });
        let mean: Vec<Control> = self
            .new_v
            .iter()
            .zip(&self.new_w)
            .map(|(&v, &w)| Control { v, w })
            .collect();
        let r = CycleResult {
            mean,
            best: self.sample_controls(best),
            min_cost: cmin,
        };
        let field = self.path.active(state);
        let mut plan = Plan::choose(
            state,
            goal,
            r,
            &p,
            Some(&self.map),
            &self.lut,
            field,
            self.host.cycle,
            &self.cfg,
        );
        if field.is_some() {
            plan.global_path = self.path.path_from(state);
        }
        check_plan(&plan)?;
        self.host.shift(&plan.controls, self.cfg.shift);
        Ok(plan)
    }

    fn set_costmap(&mut self, map: &CostMap) -> Result<()> {
        self.map = map.clone();
        self.cells = Cells::new(map, &self.lut);
        self.path.invalidate();
        Ok(())
    }

    fn reset(&mut self) {
        self.host = HostState::new(&self.cfg);
    }

    fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    fn backend(&self) -> String {
        format!(
            "cpu ({} threads, {} kernel)",
            rayon::current_num_threads(),
            self.kernel.name()
        )
    }
}

/// The map with a one-cell `LETHAL` border (off the map is lethal), then [`MAP_SLACK`]
/// bytes no index reaches.
fn pad_map(map: &CostMap) -> Vec<u8> {
    let (w, h) = (map.width(), map.height());
    let mut p = vec![LETHAL; (w + 2) * (h + 2) + MAP_SLACK];
    for iy in 0..h {
        p[(iy + 1) * (w + 2) + 1..][..w].copy_from_slice(&map.data()[iy * w..][..w]);
    }
    p
}

/// The path field on the padded grid: the map's cells' entries inside a border of
/// `[cap, 0, 0, 0]` (off the map), as [`pad_map`] pads the cells.
fn pad_field(map: &CostMap, f: &PathField) -> Vec<[f32; 4]> {
    let (w, h) = (map.width(), map.height());
    let mut p = vec![[f.cap, 0.0, 0.0, 0.0]; (w + 2) * (h + 2)];
    for iy in 0..h {
        p[(iy + 1) * (w + 2) + 1..][..w].copy_from_slice(&f.cells[iy * w..][..w]);
    }
    p
}

/// Entry `j` of the path field at each lane's padded cell.
#[inline(always)]
fn path_entry<const N: usize>(ctx: &Ctx, idx: U<N>, j: usize) -> F<N> {
    F(idx.0.map(|i| ctx.path[i as usize][j]))
}

/// The kernels, each on the coded cells (`CODED`) or the bytes.
fn rollout_block_portable<const CODED: bool>(
    ctx: &Ctx,
    b: usize,
    act: &mut [f32],
    cost: &mut [f32; LANES],
) {
    rollout_block_impl(ctx, b, act, cost, |idx| {
        lookup_scalar::<CODED, LANES>(ctx, idx)
    })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rollout_block_avx2<const CODED: bool>(
    ctx: &Ctx,
    b: usize,
    act: &mut [f32],
    cost: &mut [f32; LANES],
) {
    rollout_block_impl(ctx, b, act, cost, |idx| {
        lookup_scalar::<CODED, LANES>(ctx, idx)
    })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rollout_block_avx2_wide<const CODED: bool>(
    ctx: &Ctx,
    b: usize,
    act: &mut [f32],
    cost: &mut [f32; WIDE],
) {
    rollout_block_impl(ctx, b, act, cost, |idx| {
        lookup_scalar::<CODED, WIDE>(ctx, idx)
    })
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rollout_block_avx2_gather<const CODED: bool, const N: usize>(
    ctx: &Ctx,
    b: usize,
    act: &mut [f32],
    cost: &mut [f32; N],
) {
    // SAFETY: this function's features are those the gathers need, and every index the
    // rollout makes is a cell of the padded map (see `rollout_block_impl`).
    rollout_block_impl(ctx, b, act, cost, |idx| unsafe {
        lookup_gather_avx2::<CODED, N>(ctx, idx)
    })
}

/// As [`lookup_gather`] / [`lookup_gather_coded`] with 8-lane AVX2 gathers (`N` a multiple
/// of 8): the result comes back in registers, not assembled from scalar loads.
///
/// # Safety
/// The CPU has AVX2, and every index is below `(w + 2) · (h + 2)`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn lookup_gather_avx2<const CODED: bool, const N: usize>(
    ctx: &Ctx,
    idx: U<N>,
) -> (F<N>, F<N>) {
    use std::arch::x86_64::*;
    debug_assert!(idx.0.iter().all(|&i| if CODED {
        (i as usize) < ctx.coded.len()
    } else {
        i as usize + 4 <= ctx.map.len()
    }));
    let (mut tm, mut ts) = ([0.0f32; N], [0.0f32; N]);
    let mut code = [0u32; N];
    // SAFETY: 8 u32 lanes are 32 bytes, the width of each load and store; by the caller's
    // guarantee each gathered read lies inside `coded`, or inside `map` (MAP_SLACK bytes
    // follow the last cell) with each cell byte indexing a 256-entry half of the table.
    unsafe {
        for h in (0..N).step_by(8) {
            let vi = _mm256_loadu_si256(idx.0.as_ptr().add(h).cast());
            if CODED {
                let raw = _mm256_i32gather_epi32::<4>(ctx.coded.as_ptr().cast(), vi);
                _mm256_storeu_si256(code.as_mut_ptr().add(h).cast(), raw);
            } else {
                let raw = _mm256_i32gather_epi32::<1>(ctx.map.as_ptr().cast(), vi);
                let cell = _mm256_and_si256(raw, _mm256_set1_epi32(0xff));
                let lut = ctx.lut.as_ptr();
                _mm256_storeu_ps(tm.as_mut_ptr().add(h), _mm256_i32gather_ps::<4>(lut, cell));
                _mm256_storeu_ps(
                    ts.as_mut_ptr().add(h),
                    _mm256_i32gather_ps::<4>(lut.add(256), cell),
                );
            }
        }
    }
    if CODED {
        CellCode::decode(U(code))
    } else {
        (F(tm), F(ts))
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl")]
unsafe fn rollout_block_avx512<const CODED: bool>(
    ctx: &Ctx,
    b: usize,
    act: &mut [f32],
    cost: &mut [f32; WIDE],
) {
    // SAFETY: this function's features are those the gathers need, and every index the
    // rollout makes is a cell of the padded map (see `rollout_block_impl`).
    rollout_block_impl(ctx, b, act, cost, |idx| unsafe {
        if CODED {
            lookup_gather_coded(ctx, idx)
        } else {
            lookup_gather(ctx, idx)
        }
    })
}

/// (terrain per metre, lethal/unknown) of the cells `idx` of the padded map, lane by lane.
#[inline(always)]
fn lookup_scalar<const CODED: bool, const N: usize>(ctx: &Ctx, idx: U<N>) -> (F<N>, F<N>) {
    // black_box materialises the index vector: otherwise LLVM sinks the whole index
    // computation into this scalar loop, lane by lane (measured 10 % slower).
    let idx = std::hint::black_box(idx);
    if CODED {
        return CellCode::decode(U(idx.0.map(|i| ctx.coded[i as usize])));
    }
    let mut tm = [0.0f32; N];
    let mut ts = [0.0f32; N];
    for l in 0..N {
        let cell = ctx.map[idx.0[l] as usize] as usize;
        tm[l] = terrain_per_metre(ctx.lut, cell);
        ts[l] = lethal_unknown_cost(ctx.lut, cell);
    }
    (F(tm), F(ts))
}

/// As [`lookup_scalar`] with three 16-lane gathers: the cell bytes (4 bytes read at each
/// index, hence [`MAP_SLACK`], masked to the low one), then the two table entries.
///
/// # Safety
/// The CPU has AVX-512 F, and every index is below `(w + 2) · (h + 2)`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn lookup_gather(ctx: &Ctx, idx: U<WIDE>) -> (F<WIDE>, F<WIDE>) {
    use std::arch::x86_64::*;
    debug_assert!(idx.0.iter().all(|&i| i as usize + 4 <= ctx.map.len()));
    // SAFETY: [u32; 16] and __m512i are both 64 plain bytes; by the caller's guarantee each
    // 4-byte read lies inside `map` (MAP_SLACK bytes follow the last cell) and each cell
    // byte indexes a 256-entry half of the 512-entry table.
    unsafe {
        let vi: __m512i = std::mem::transmute(idx.0);
        let raw = _mm512_i32gather_epi32::<1>(vi, ctx.map.as_ptr().cast());
        let cell = _mm512_and_si512(raw, _mm512_set1_epi32(0xff));
        let lut = ctx.lut.as_ptr();
        let tm = _mm512_i32gather_ps::<4>(cell, lut.cast());
        let ts = _mm512_i32gather_ps::<4>(cell, lut.add(256).cast());
        (
            F(std::mem::transmute::<__m512, [f32; WIDE]>(tm)),
            F(std::mem::transmute::<__m512, [f32; WIDE]>(ts)),
        )
    }
}

/// As [`lookup_scalar`] on the coded cells: one gather.
///
/// # Safety
/// The CPU has AVX-512 F, and every index is below `(w + 2) · (h + 2)`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
unsafe fn lookup_gather_coded(ctx: &Ctx, idx: U<WIDE>) -> (F<WIDE>, F<WIDE>) {
    use std::arch::x86_64::*;
    debug_assert!(idx.0.iter().all(|&i| (i as usize) < ctx.coded.len()));
    // SAFETY: [u32; 16] and __m512i are both 64 plain bytes; by the caller's guarantee each
    // read lies inside `coded`.
    let code = unsafe {
        let vi: __m512i = std::mem::transmute(idx.0);
        let raw = _mm512_i32gather_epi32::<4>(vi, ctx.coded.as_ptr().cast());
        std::mem::transmute::<__m512i, [u32; WIDE]>(raw)
    };
    CellCode::decode(U(code))
}

/// One block of N samples over the whole horizon. Mirrors `mppi_rollout` in
/// `shaders/mppi_rollout.wgsl` operation for operation (the same named cost terms of
/// [`super::cost`], in the same order). `lookup` returns the cost table's two entries for
/// the cells at the given indices of the padded map.
#[inline(always)]
fn rollout_block_impl<const N: usize>(
    ctx: &Ctx,
    b: usize,
    act: &mut [f32],
    cost: &mut [f32; N],
    lookup: impl Fn(U<N>) -> (F<N>, F<N>),
) {
    let p = &ctx.p;
    let t_n = p.horizon as usize;
    let smooth = p.smooth_mode != 0;
    let (av, aw) = act.split_at_mut(t_n * N);
    let mut prefix = [0u32; N];
    let mut scale = [1.0f32; N];
    for l in 0..N {
        let k = (b * N + l) as u32;
        prefix[l] = sample_prefix(p.seed, p.cycle, k);
        // Sample 0 is the noise-free nominal sequence, so the mean is always a candidate.
        scale[l] = if k == 0 { 0.0 } else { 1.0 };
    }
    let prefix = U(prefix);
    let sp = F::<N>::splat;
    let sv = F(scale) * sp(p.sigma_v);
    let sw = F(scale) * sp(p.sigma_w);
    let (s0, c0) = sincos(p.th0);
    let (mut x, mut y, mut sn, mut cs) = (sp(p.x0), sp(p.y0), sp(s0), sp(c0));
    let (mut pv, mut pw) = (sp(p.a_prev_v), sp(p.a_prev_w));
    let mut c = sp(0.0);
    let mut d = sp(0.0);
    let mut arrived = sp(0.0);
    // The last step's padded cell (the path-follow term's) and the path-align counter.
    let mut last = U::<N>::splat(0);
    let mut since = 0u32;
    let (mut nprev_v, mut nprev_w) = (p.a_prev_v, p.a_prev_w);
    let (fw, fh) = (p.map_w as f32, p.map_h as f32);
    let dt = sp(p.dt);
    // The noise first, for every step, into the action rows (overwritten below): it does not
    // depend on the state, so these steps overlap freely, while the state recurrence below
    // is one long dependency chain that the noise would otherwise be queued behind.
    for t in 0..t_n {
        let (z0, z1) = lanes::normal_pair(prefix, t as u32);
        av[t * N..][..N].copy_from_slice(&z0.0);
        aw[t * N..][..N].copy_from_slice(&z1.0);
    }
    for t in 0..t_n {
        let (nv, nw) = (ctx.nom_v[t], ctx.nom_w[t]);
        let (dnv, dnw) = (nv - nprev_v, nw - nprev_w);
        nprev_v = nv;
        nprev_w = nw;
        let z0 = F(av[t * N..][..N].try_into().unwrap());
        let z1 = F(aw[t * N..][..N].try_into().unwrap());
        let ev = sv * z0;
        let ew = sw * z1;
        let (v, w) = if smooth {
            (pv + sp(dnv) + dt * ev, pw + sp(dnw) + dt * ew)
        } else {
            (sp(nv) + ev, sp(nw) + ew)
        };
        // The acceleration limits around the last action, then the speed limits.
        let v = v
            .clamp_lanes(pv - sp(p.dv_max), pv + sp(p.dv_max))
            .clamp(p.v_min, p.v_max);
        let w = w
            .clamp_lanes(pw - sp(p.dw_max), pw + sp(p.dw_max))
            .clamp(-p.w_max, p.w_max);
        av[t * N..][..N].copy_from_slice(&v.0);
        aw[t * N..][..N].copy_from_slice(&w.0);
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
        arrived = arrival(arrived, d, sp(p.goal_tol));
        c = c + until_arrived(goal_cost(sp(p.w_goal), d, dt), arrived);
        c = c + step_critics(p, arrived, v, w, d, sn, cs);
        let fx = ((x - sp(p.origin_x)) * sp(p.inv_res)).floor();
        let fy = ((y - sp(p.origin_y)) * sp(p.inv_res)).floor();
        // Index into the map padded with a lethal border: clamping to [-1, w] × [-1, h] sends
        // every off-map position to a border cell, so no mask is needed (the WGSL tests the
        // bounds instead; same result). Keeps the whole index computation in SIMD.
        let ix = (fx + sp(1.0)).clamp_to_u32(fw + 1.0);
        let iy = (fy + sp(1.0)).clamp_to_u32(fh + 1.0);
        let idx = iy.wmul(p.map_w + 2).wadd(ix);
        let dist = v.abs() * dt;
        let (tm, ts) = lookup(idx);
        c = c + (terrain_cost(tm, dist) + ts);
        if p.w_path_align != 0.0 {
            since += 1;
            if since == p.path_stride {
                since = 0;
                let span = sp(p.path_stride as f32) * dt;
                let (dx, dy) = (path_entry(ctx, idx, 1), path_entry(ctx, idx, 2));
                let a = path_align_cost(sp(p.w_path_align), sn, cs, dx, dy, span);
                c = c + until_arrived(a, arrived);
            }
        }
        last = idx;
    }
    let mut total = c + until_arrived(terminal_cost(sp(p.w_terminal), d), arrived);
    if p.w_path_follow != 0.0 {
        let ctg = path_entry(ctx, last, 0);
        total = total + until_arrived(path_follow_cost(sp(p.w_path_follow), ctg), arrived);
    }
    cost.copy_from_slice(&total.0);
}

/// The variant's name as the CLI and JSON print it.
pub fn variant_name(v: Variant) -> &'static str {
    match v {
        Variant::Smooth => "smppi",
        Variant::Vanilla => "mppi",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::costmap::{INSCRIBED, UNKNOWN};
    use crate::planner::{cost, noise};

    const ALL: [Kernel; 6] = KERNELS;

    /// A map with every kind of cell (terrain ramps, inscribed, lethal, unknown) near the
    /// start, so rollouts cross cell edges, obstacles and the map's border.
    fn mixed_map() -> CostMap {
        let mut m = CostMap::new(61, 47, 0.05, [-1.0, -0.5]).unwrap();
        for iy in 0..47 {
            for ix in 0..61 {
                let c = match (ix * 7 + iy * 3) % 23 {
                    0 => LETHAL,
                    1 => INSCRIBED,
                    2 => UNKNOWN,
                    r => ((r * 11 + ix) % 253) as u8,
                };
                m.set(ix, iy, c);
            }
        }
        m
    }

    /// Sample `k`'s actions (the noise and clamps written out in scalar) and their cost
    /// by [`cost::sequence_cost`] (the WGSL's bounds test for off-map cells instead of the
    /// padded border).
    fn scalar_rollout(
        p: &GpuParams,
        nom: (&[f32], &[f32]),
        map: &CostMap,
        lut: &[f32; 512],
        path: Option<&PathField>,
        k: u32,
    ) -> (Vec<(f32, f32)>, f32) {
        let prefix = noise::sample_prefix(p.seed, p.cycle, k);
        let scale = if k == 0 { 0.0 } else { 1.0 };
        let (sv, sw) = (scale * p.sigma_v, scale * p.sigma_w);
        let (mut pv, mut pw) = (p.a_prev_v, p.a_prev_w);
        let (mut nprev_v, mut nprev_w) = (p.a_prev_v, p.a_prev_w);
        let dt = p.dt;
        let mut acts = Vec::new();
        for t in 0..p.horizon as usize {
            let (nv, nw) = (nom.0[t], nom.1[t]);
            let (dnv, dnw) = (nv - nprev_v, nw - nprev_w);
            (nprev_v, nprev_w) = (nv, nw);
            let (z0, z1) = noise::normal_pair(prefix, t as u32);
            let (ev, ew) = (sv * z0, sw * z1);
            let (v, w) = if p.smooth_mode != 0 {
                (pv + dnv + dt * ev, pw + dnw + dt * ew)
            } else {
                (nv + ev, nw + ew)
            };
            let v = v.max(pv - p.dv_max).min(pv + p.dv_max);
            let w = w.max(pw - p.dw_max).min(pw + p.dw_max);
            let v = v.max(p.v_min).min(p.v_max);
            let w = w.max(-p.w_max).min(p.w_max);
            acts.push((v, w));
            (pv, pw) = (v, w);
        }
        let controls: Vec<Control> = acts.iter().map(|&(v, w)| Control { v, w }).collect();
        (acts, cost::sequence_cost(p, &controls, map, lut, path))
    }

    fn bits(v: &[Control]) -> Vec<(u32, u32)> {
        v.iter().map(|c| (c.v.to_bits(), c.w.to_bits())).collect()
    }

    #[test]
    fn every_kernel_matches_the_scalar_reference_bitwise() {
        let map = mixed_map();
        // The last case's −0.0 terrain weight cannot be coded: the byte lookups run. The
        // cases cover the goal-heading critic (a goal yaw), the path critics (on, with
        // path align; off) and a goal near enough for rollouts to arrive.
        for (variant, samples, horizon, w_terrain, goal_yaw, w_path_follow, goal) in [
            (Variant::Smooth, 100, 37, 8.0, Some(1.0), 4.0, [1.6, 1.4]),
            (Variant::Vanilla, 77, 20, 3.0, None, 0.0, [0.6, 0.7]),
            (Variant::Smooth, 50, 30, -0.0, Some(-2.0), 2.0, [0.5, 0.5]),
        ] {
            let base = match variant {
                Variant::Smooth => PlannerConfig::default(),
                Variant::Vanilla => PlannerConfig::vanilla(),
            };
            let cfg = PlannerConfig {
                samples,
                horizon,
                seed: 9,
                w_terrain,
                goal_yaw,
                w_path_follow,
                w_path_align: w_path_follow * 0.5,
                ..base
            };
            let mut plans: Vec<(Kernel, Vec<Vec<(u32, u32)>>)> = Vec::new();
            for kernel in ALL.into_iter().filter(|k| k.available()) {
                let mut pl = CpuPlanner::with_kernel(cfg.clone(), &map, kernel).unwrap();
                assert_eq!(pl.kernel(), kernel);
                let coded = matches!(pl.cells, Cells::Coded(_));
                assert_eq!(
                    coded,
                    w_terrain.to_bits() >> 31 == 0,
                    "w_terrain {w_terrain}"
                );
                let mut s = State {
                    x: 0.2,
                    y: 0.6,
                    theta: 2.5,
                };
                let mut seq = Vec::new();
                for cycle in 0..4 {
                    // The block, blind zone and path the cycle will use (preparing twice
                    // changes nothing).
                    let p = pl.prepare(s, goal);
                    let seen = pl.map.clone();
                    let field = pl.path.active(s).cloned();
                    assert_eq!(field.is_some(), cfg.w_path_follow > 0.0, "path active");
                    let nom = (pl.host.nom_v.clone(), pl.host.nom_w.clone());
                    let plan = pl.plan(s, goal).unwrap();
                    for k in 0..samples {
                        let (acts, c) = scalar_rollout(
                            &p,
                            (&nom.0, &nom.1),
                            &seen,
                            &pl.lut,
                            field.as_ref(),
                            k as u32,
                        );
                        let got: Vec<(f32, f32)> =
                            pl.sample_controls(k).iter().map(|u| (u.v, u.w)).collect();
                        assert_eq!(
                            pl.costs()[k].to_bits(),
                            c.to_bits(),
                            "{} cycle {cycle} sample {k}: {} vs {c}",
                            kernel.name(),
                            pl.costs()[k]
                        );
                        assert!(
                            got.iter()
                                .zip(&acts)
                                .all(|(a, b)| a.0.to_bits() == b.0.to_bits()
                                    && a.1.to_bits() == b.1.to_bits()),
                            "{} cycle {cycle} sample {k}: actions differ",
                            kernel.name()
                        );
                    }
                    seq.push(bits(&plan.controls));
                    s = plan.trajectory[1];
                }
                plans.push((kernel, seq));
            }
            for (k, seq) in &plans[1..] {
                assert!(
                    *seq == plans[0].1,
                    "{} and {} plan differently",
                    k.name(),
                    plans[0].0.name()
                );
            }
        }
    }

    #[test]
    fn the_update_is_the_softmax_weighted_mean() {
        let map = mixed_map();
        for kernel in ALL.into_iter().filter(|k| k.available()) {
            let cfg = PlannerConfig {
                samples: 300,
                horizon: 25,
                lambda: 0.5,
                ..PlannerConfig::default()
            };
            let mut pl = CpuPlanner::with_kernel(cfg.clone(), &map, kernel).unwrap();
            let s = State {
                x: 0.5,
                y: 0.5,
                theta: 0.0,
            };
            pl.plan(s, [1.5, 1.5]).unwrap();
            let plan = pl.plan(s, [1.5, 1.5]).unwrap();
            let c = pl.costs();
            let cmin = c.iter().copied().fold(f32::INFINITY, f32::min) as f64;
            let w: Vec<f64> = c
                .iter()
                .map(|&c| (-(c as f64 - cmin) / 0.5).exp())
                .collect();
            let sum: f64 = w.iter().sum();
            assert_eq!(plan.min_cost as f64, cmin);
            for t in 0..cfg.horizon {
                let (mut v, mut om) = (0.0f64, 0.0f64);
                for (k, wk) in w.iter().enumerate() {
                    let u = pl.sample_controls(k)[t];
                    v += wk * u.v as f64;
                    om += wk * u.w as f64;
                }
                let (v, om) = (v / sum, om / sum);
                // The mean itself (the plan may be the best sample instead).
                let got = Control {
                    v: pl.new_v[t],
                    w: pl.new_w[t],
                };
                assert!(
                    (got.v as f64 - v).abs() < 1e-5 && (got.w as f64 - om).abs() < 1e-5,
                    "{} step {t}: {got:?} vs ({v}, {om})",
                    kernel.name()
                );
            }
        }
    }

    #[test]
    fn the_plan_does_not_depend_on_the_thread_count() {
        let map = mixed_map();
        let cfg = PlannerConfig {
            samples: 1000,
            horizon: 30,
            ..PlannerConfig::default()
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut pl = CpuPlanner::new(cfg.clone(), &map).unwrap();
                let s = State {
                    x: 0.3,
                    y: 0.4,
                    theta: 1.0,
                };
                (0..3)
                    .map(|_| bits(&pl.plan(s, [1.7, 1.6]).unwrap().controls))
                    .collect::<Vec<_>>()
            })
        };
        let one = run(1);
        assert_eq!(one, run(3));
        assert_eq!(one, run(2));
    }

    #[test]
    fn cell_codes_decode_to_the_table_entries() {
        for cfg in [PlannerConfig::default(), PlannerConfig::vanilla()] {
            let lut = cfg.cell_cost_table();
            let code = CellCode::table(&lut).expect("a default table is codable");
            let (tm, ts) = CellCode::decode(U::<WIDE>(std::array::from_fn(|l| code[l * 16 + 13])));
            for l in 0..WIDE {
                let c = l * 16 + 13;
                assert_eq!(tm.0[l].to_bits(), lut[c].to_bits(), "cell {c}");
                assert_eq!(ts.0[l].to_bits(), lut[256 + c].to_bits(), "cell {c}");
            }
            for c in [0, 1, 126, 252, 253, 254, 255] {
                let (tm, ts) = CellCode::decode(U::<1>([code[c]]));
                assert_eq!((tm.0[0], ts.0[0]), (lut[c], lut[256 + c]), "cell {c}");
            }
        }
        let mut lut = PlannerConfig::default().cell_cost_table();
        lut[256 + 7] = 1.0; // a cell with both entries non-zero
        assert!(CellCode::table(&lut).is_none());
    }

    #[test]
    fn kernel_names_round_trip() {
        for k in ALL {
            assert_eq!(Kernel::from_name(k.name()), Some(k));
        }
        assert!(Kernel::Portable.available());
        assert!(Kernel::candidates().iter().all(|k| k.available()));
        assert_eq!(Kernel::from_name("sse"), None);
    }
}
