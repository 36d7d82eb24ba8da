//! Terrain-aware cost maps and the Smooth MPPI planner (CPU and WGSL).
//!
//! Robot code builds a [`CostMap`] (or loads one with [`CostMap::load`]), makes a planner
//! with [`new_planner`] (the backend rule of [`crate::backend`]; or [`CpuPlanner::new`] /
//! [`GpuPlanner::new`]) and calls
//! [`Planner::plan`] once per control cycle with the current pose and the goal; it applies
//! [`Plan::control`] for `dt` and calls again. Between calls the planner keeps the optimised
//! control sequence, shifted by one step (warm start; the last action is repeated), and its
//! last command (the smoothness cost's a₋₁).
//!
//! One cycle (SPEC §3, Kim et al. 2022): K rollouts of T steps; sample k draws standard
//! normal noise keyed by (seed, cycle, k, t) ([`noise`]), integrates it into the command
//! (Smooth) or adds it (Vanilla), clamps to the limits, rolls the unicycle out and sums
//! goal distance, terrain cost per metre, lethal/unknown step costs and Σ‖aₜ − aₜ₋₁‖²;
//! the weights softmax(−(c − min c)/λ) average the sampled action sequences into the new one.
//! The cost terms are named functions in [`cost`], mirrored by WGSL functions of the same
//! names.
//!
//! ```no_run
//! use rsnet::planner::{CostMap, CpuPlanner, Planner, PlannerConfig, State};
//! let map = CostMap::new(200, 200, 0.05, [0.0, 0.0])?;
//! let mut planner = CpuPlanner::new(PlannerConfig::default(), &map)?;
//! let plan = planner.plan(State { x: 1.0, y: 1.0, theta: 0.0 }, [8.0, 8.0])?;
//! println!("v = {}, ω = {}", plan.control.v, plan.control.w);
//! # Ok::<(), rsnet::Error>(())
//! ```

pub mod blind_zone;
pub mod config;
pub mod cost;
pub mod cost_scale;
pub mod costmap;
pub mod cpu;
pub mod dynamics;
pub mod global_path;
pub mod gpu;
pub mod gpu_kernels;
pub mod gridworld;
pub(crate) mod lanes;
pub mod map_image;
pub mod noise;
#[cfg(feature = "cli")]
pub mod plot;
pub mod quality;

pub use config::{PlannerConfig, Variant};
pub use costmap::{CostMap, MapFormat, TerrainCostTable};
pub use cpu::CpuPlanner;
pub use dynamics::{Control, State};
pub use global_path::GlobalPlanner;
pub use gpu::GpuPlanner;

use crate::backend::{self, BackendChoice, NoteSink};
use crate::gpu::GpuContext;
use crate::{Error, Result};
use std::sync::Arc;

/// Which control sequence a [`Plan`] returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlanSource {
    /// The MPPI update: the softmax-weighted mean of the sampled sequences.
    WeightedMean,
    /// The lowest-cost sample, because the weighted mean cost more (an average of good
    /// rollouts that go round an obstacle on either side can go through it).
    BestSample,
}

/// The result of one planning cycle.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Plan {
    /// The command to apply now (the first of `controls`).
    pub control: Control,
    /// The optimised control sequence (T entries).
    pub controls: Vec<Control>,
    /// The poses `controls` lead to from the current pose (T + 1 entries, start first).
    pub trajectory: Vec<State>,
    /// The lowest-cost sampled trajectory, when [`PlannerConfig::best_trajectory`] is set.
    pub best_trajectory: Option<Vec<State>>,
    /// The lowest rollout cost of this cycle.
    pub min_cost: f32,
    /// The cost of `controls` (the rollout's sum for that sequence); NaN (JSON null) without
    /// [`PlannerConfig::best_sample_fallback`] or where the map's cells are only on the GPU
    /// (the robot loop), which then return the mean.
    pub plan_cost: f32,
    /// Whether `controls` is the weighted mean or the best sample.
    pub source: PlanSource,
    /// Whether the trajectory ends within [`PlannerConfig::goal_tolerance`] of the goal.
    pub reached_goal: bool,
    /// Distance from the trajectory's last pose to the goal (m).
    pub distance_to_goal_m: f32,
    /// Whether the trajectory came closer to the goal than where it ends, by more than the
    /// goal tolerance (it hooks back).
    pub turns_back: bool,
    /// The global path from the pose to the goal (cell centres, m) the path critics
    /// followed this cycle, when there was one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub global_path: Option<Vec<[f32; 2]>>,
    /// The cycle counter that keyed this cycle's noise.
    pub cycle: u32,
    /// Set when `Auto` redid this cycle on the CPU after a GPU failure (says why).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// What a cycle's update produced, for [`Plan::choose`].
pub(crate) struct CycleResult {
    /// The weighted mean.
    pub mean: Vec<Control>,
    /// The lowest-cost sample's actions.
    pub best: Vec<Control>,
    /// Its cost.
    pub min_cost: f32,
}

/// How much more than the best sample the weighted mean must cost, relatively, before the
/// best sample is returned instead: above the float rounding by which the CPU and a GPU
/// may differ, so both choose alike.
pub const FALLBACK_MARGIN: f32 = 1e-4;

impl Plan {
    /// The plan of a cycle: the weighted mean, or the best sample when the mean costs more
    /// (both costed by [`cost::sequence_cost`] with this cycle's block `p`).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn choose(
        state: State,
        goal: [f32; 2],
        r: CycleResult,
        p: &config::GpuParams,
        map: Option<&CostMap>,
        lut: &[f32; 512],
        path: Option<&global_path::PathField>,
        cycle: u32,
        cfg: &PlannerConfig,
    ) -> Plan {
        // Without the fallback, or without the map's cells on the host (the GPU robot loop
        // paints them on the device), the mean is returned uncosted (NaN).
        let best_trajectory = cfg
            .best_trajectory
            .then(|| dynamics::integrate(state, &r.best, cfg.dt));
        let (controls, source, plan_cost) = match map.filter(|_| cfg.best_sample_fallback) {
            None => (r.mean, PlanSource::WeightedMean, f32::NAN),
            Some(map) => {
                let mean_cost = cost::sequence_cost(p, &r.mean, map, lut, path);
                let fallback = mean_cost.is_finite()
                    && r.min_cost.is_finite()
                    && mean_cost > r.min_cost + FALLBACK_MARGIN * r.min_cost.abs().max(1.0);
                if fallback {
                    let c = cost::sequence_cost(p, &r.best, map, lut, path);
                    (r.best, PlanSource::BestSample, c)
                } else {
                    (r.mean, PlanSource::WeightedMean, mean_cost)
                }
            }
        };
        let trajectory = dynamics::integrate(state, &controls, cfg.dt);
        let check = GoalCheck::of(&trajectory, goal, cfg.goal_tolerance);
        Plan {
            control: controls[0],
            trajectory,
            controls,
            best_trajectory,
            min_cost: r.min_cost,
            plan_cost,
            source,
            reached_goal: check.reached,
            distance_to_goal_m: check.distance_m,
            turns_back: check.turns_back,
            global_path: None,
            cycle,
            note: None,
        }
    }

    /// A one-line warning when the plan does not end at the goal or turns back (what the
    /// CLI prints on stderr and draws in the picture), else None.
    pub fn goal_warning(&self) -> Option<String> {
        if self.reached_goal {
            return None;
        }
        let mut w = format!(
            "the plan ends {:.2} m from the goal (not reached)",
            self.distance_to_goal_m
        );
        if self.turns_back {
            w.push_str(", after turning back");
        }
        Some(w)
    }
}

/// Where a trajectory ends against the goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalCheck {
    /// The last pose is within the tolerance.
    pub reached: bool,
    /// The last pose's distance to the goal (m).
    pub distance_m: f32,
    /// The closest pose was closer than the last by more than the tolerance.
    pub turns_back: bool,
}

impl GoalCheck {
    /// Checks `trajectory` (at least one pose) against `goal` with `tolerance` (m).
    pub fn of(trajectory: &[State], goal: [f32; 2], tolerance: f32) -> GoalCheck {
        let dist = |s: &State| (s.x - goal[0]).hypot(s.y - goal[1]);
        let end = trajectory.last().map_or(f32::INFINITY, dist);
        let closest = trajectory.iter().map(dist).fold(f32::INFINITY, f32::min);
        GoalCheck {
            reached: end <= tolerance,
            distance_m: end,
            turns_back: end > tolerance && end - closest > tolerance,
        }
    }
}

/// What a robot's control loop calls. Implemented by [`CpuPlanner`] and [`GpuPlanner`],
/// which compute the same thing (same noise, same rounding up to float reassociation).
pub trait Planner: Send {
    /// One planning cycle from `state` towards `goal` (x, y). Errors when the pose is off
    /// the map or anything is not finite.
    fn plan(&mut self, state: State, goal: [f32; 2]) -> Result<Plan>;
    /// Replaces the cost map (same or different size). The GPU path uploads it once here.
    fn set_costmap(&mut self, map: &CostMap) -> Result<()>;
    /// Forgets the warm start: zero control sequence, zero last command, cycle 0.
    fn reset(&mut self);
    /// The configuration.
    fn config(&self) -> &PlannerConfig;
    /// A one-line description of where it runs.
    fn backend(&self) -> String;
    /// Which adapter runs it, or why `Auto` chose the CPU (or went back to it).
    fn note(&self) -> Option<&str> {
        None
    }
    /// Installs a callback for the notes of later fallbacks (each is also in that cycle's
    /// [`Plan::note`]). Planners that never fall back ignore it.
    fn set_note_sink(&mut self, _sink: NoteSink) {}
}

/// A planner on the chosen backend, by the rule of [`crate::backend`]: `Cpu` is a
/// [`CpuPlanner`]; `Gpu` a [`GpuPlanner`] or an error; `Auto` a GPU planner when a hardware
/// adapter is usable (else the CPU one, saying why in [`Planner::note`]) that moves to the
/// CPU when the GPU fails during a cycle, redoing that cycle (the cycle's [`Plan::note`]
/// says so). An invalid configuration is an error on every backend.
pub fn new_planner(
    backend: BackendChoice,
    cfg: PlannerConfig,
    map: &CostMap,
) -> Result<Box<dyn Planner>> {
    new_planner_on(backend, backend::gpu_context(backend), cfg, map)
}

/// As [`new_planner`], on a given GPU context (or the error opening one produced). Tests
/// use it to plan on a private device they can break.
pub fn new_planner_on(
    backend: BackendChoice,
    ctx: Result<Arc<GpuContext>>,
    cfg: PlannerConfig,
    map: &CostMap,
) -> Result<Box<dyn Planner>> {
    cfg.validate()?;
    let sel = backend::select(backend, ctx, "the planner", |ctx| {
        GpuPlanner::new(ctx, cfg.clone(), map)
    })?;
    Ok(match (backend, sel.gpu) {
        (BackendChoice::Cpu, _) => Box::new(CpuPlanner::new(cfg, map)?),
        (BackendChoice::Gpu, Some(g)) => Box::new(g),
        (_, gpu) => {
            let cpu = match gpu {
                Some(_) => None,
                None => Some(CpuPlanner::new(cfg, map)?),
            };
            Box::new(AutoPlanner {
                gpu,
                cpu,
                note: sel.note,
                sink: None,
            })
        }
    })
}

/// `Auto`'s planner: the GPU one until the GPU fails, then the CPU one, carrying over the
/// warm start so the robot sees no jump.
struct AutoPlanner {
    gpu: Option<GpuPlanner>,
    cpu: Option<CpuPlanner>,
    note: Option<String>,
    sink: Option<NoteSink>,
}

impl AutoPlanner {
    fn active(&mut self) -> &mut dyn Planner {
        match (&mut self.gpu, &mut self.cpu) {
            (Some(g), _) => g,
            (None, Some(c)) => c,
            (None, None) => unreachable!("an AutoPlanner always holds one planner"),
        }
    }
}

impl Planner for AutoPlanner {
    fn plan(&mut self, state: State, goal: [f32; 2]) -> Result<Plan> {
        let Some(g) = self.gpu.as_mut() else {
            return self.active().plan(state, goal);
        };
        let failure = match g.plan(state, goal) {
            Err(Error::Gpu(f)) => f,
            other => return other,
        };
        let fb = backend::runtime_fallback(BackendChoice::Auto, &failure, "cycle", true)
            .expect("Auto always falls back");
        // The device may hold a half-updated warm start, so the CPU takes over for good,
        // from the host's copy of the state before this cycle.
        let g = self.gpu.take().expect("checked above");
        let mut cpu = CpuPlanner::new(g.cfg.clone(), &g.map)?;
        cpu.host = g.host.clone();
        self.cpu = Some(cpu);
        if let Some(sink) = self.sink.as_mut() {
            sink(&fb.note);
        }
        self.note = Some(fb.note.clone());
        let mut plan = self.active().plan(state, goal)?;
        plan.note = Some(fb.note);
        Ok(plan)
    }

    fn set_costmap(&mut self, map: &CostMap) -> Result<()> {
        if let Some(c) = self.cpu.as_mut() {
            c.set_costmap(map)?;
        }
        match self.gpu.as_mut().map(|g| g.set_costmap(map)) {
            Some(Err(Error::Gpu(f))) => {
                // Take the CPU now; the next cycle plans there.
                let g = self.gpu.take().expect("checked above");
                let mut cpu = CpuPlanner::new(g.cfg.clone(), map)?;
                cpu.host = g.host.clone();
                self.cpu = Some(cpu);
                let fb = backend::runtime_fallback(BackendChoice::Auto, &f, "cycle", true)
                    .expect("Auto always falls back");
                if let Some(sink) = self.sink.as_mut() {
                    sink(&fb.note);
                }
                self.note = Some(fb.note);
                Ok(())
            }
            Some(r) => r,
            None => Ok(()),
        }
    }

    fn reset(&mut self) {
        self.active().reset()
    }

    fn config(&self) -> &PlannerConfig {
        match (&self.gpu, &self.cpu) {
            (Some(g), _) => g.config(),
            (None, Some(c)) => c.config(),
            (None, None) => unreachable!("an AutoPlanner always holds one planner"),
        }
    }

    fn backend(&self) -> String {
        match (&self.gpu, &self.cpu) {
            (Some(g), _) => g.backend(),
            (None, Some(c)) => c.backend(),
            (None, None) => unreachable!("an AutoPlanner always holds one planner"),
        }
    }

    fn note(&self) -> Option<&str> {
        self.note.as_deref()
    }

    fn set_note_sink(&mut self, sink: NoteSink) {
        self.sink = Some(sink);
    }
}

/// Checks a cycle's inputs against the map.
fn check_inputs(map: &CostMap, state: State, goal: [f32; 2]) -> Result<()> {
    if !(state.x.is_finite() && state.y.is_finite() && state.theta.is_finite()) {
        return Err(Error::Planner(format!(
            "state must be finite (got x={}, y={}, theta={})",
            state.x, state.y, state.theta
        )));
    }
    if !(goal[0].is_finite() && goal[1].is_finite()) {
        return Err(Error::Planner(format!(
            "goal must be finite (got {}, {})",
            goal[0], goal[1]
        )));
    }
    let e = map.extent();
    if !map.contains(state.x, state.y) {
        return Err(Error::Planner(format!(
            "start ({}, {}) is outside the map (x in [{}, {}), y in [{}, {}))",
            state.x, state.y, e[0], e[1], e[2], e[3]
        )));
    }
    // Off the map is lethal to the planner, so a goal there could only be approached to the
    // edge: refused rather than silently clamped.
    if !map.contains(goal[0], goal[1]) {
        return Err(Error::Planner(format!(
            "goal ({}, {}) is outside the map (x in [{}, {}), y in [{}, {})); give a goal on the map",
            goal[0], goal[1], e[0], e[1], e[2], e[3]
        )));
    }
    Ok(())
}

/// Checks a cycle's result before it is returned: a robot must never be given a
/// non-finite command, so NaN or infinity anywhere is an error (and the warm start is
/// not advanced).
fn check_plan(plan: &Plan) -> Result<()> {
    let bad_control = plan
        .controls
        .iter()
        .position(|c| !(c.v.is_finite() && c.w.is_finite()));
    let bad_pose = plan
        .trajectory
        .iter()
        .position(|s| !(s.x.is_finite() && s.y.is_finite() && s.theta.is_finite()));
    if let Some(t) = bad_control {
        return Err(Error::Planner(format!(
            "the optimised command at step {t} is not finite ({:?}, min cost {}): refusing to return it",
            plan.controls[t], plan.min_cost
        )));
    }
    if let Some(t) = bad_pose {
        return Err(Error::Planner(format!(
            "the planned pose at step {t} is not finite: refusing to return the plan"
        )));
    }
    if !plan.min_cost.is_finite() {
        return Err(Error::Planner(format!(
            "the lowest rollout cost is {}: the cost weights overflow on this map; lower them",
            plan.min_cost
        )));
    }
    Ok(())
}

/// The global path of the planner's map and goal ([`global_path`]), searched again when
/// the goal's cell or the map changes; off when both path weights are 0.
#[derive(Clone, Debug, Default)]
pub(crate) struct PathCache {
    goal_cell: Option<(usize, usize)>,
    planner: Option<global_path::GlobalPlanner>,
    field: Option<global_path::PathField>,
    /// Counts the fields computed (a planner re-uploads when it moves).
    version: u64,
}

impl PathCache {
    /// Forgets the search (the map changed).
    pub(crate) fn invalidate(&mut self) {
        self.goal_cell = None;
        self.planner = None;
        self.field = None;
    }

    /// Whether `cfg` asks for a global path on `map` (a path weight set, and the map at
    /// most [`global_path::MAX_PATH_CELLS`]).
    pub(crate) fn wanted(map: &CostMap, cfg: &PlannerConfig) -> bool {
        (cfg.w_path_follow != 0.0 || cfg.w_path_align != 0.0)
            && map.width() * map.height() <= global_path::MAX_PATH_CELLS
    }

    /// Searches `map` from `goal` unless that is done already (or the path is off).
    pub(crate) fn update(&mut self, map: &CostMap, goal: [f32; 2], cfg: &PlannerConfig) {
        if !PathCache::wanted(map, cfg) {
            return;
        }
        let cell = map.world_to_cell(goal[0], goal[1]);
        if cell.is_some() && cell == self.goal_cell {
            return;
        }
        self.goal_cell = cell;
        self.planner = global_path::GlobalPlanner::new(map, goal, cfg);
        self.field = self.planner.as_ref().map(|g| g.field());
        self.version += 1;
    }

    /// The field, when the goal can be reached from `state` (else the path critics are off
    /// this cycle and the straight-line terminal term counts).
    pub(crate) fn active(&self, state: State) -> Option<&global_path::PathField> {
        let g = self.planner.as_ref()?;
        g.cost_to_go(state.x, state.y)?;
        self.field.as_ref()
    }

    /// The global path from `state`, when active.
    pub(crate) fn path_from(&self, state: State) -> Option<Vec<[f32; 2]>> {
        self.planner.as_ref()?.path_from(state.x, state.y)
    }
}

/// The uniform block's path fields: the path weights, the cap, and the straight-line
/// terminal term dropped (path follow takes its place) while a path is active.
pub(crate) fn with_path(
    mut p: config::GpuParams,
    cfg: &PlannerConfig,
    field: Option<&global_path::PathField>,
) -> config::GpuParams {
    if let Some(f) = field {
        p.w_path_follow = cfg.w_path_follow;
        p.w_path_align = cfg.w_path_align;
        p.path_cap = f.cap;
        if cfg.w_path_follow != 0.0 {
            p.w_terminal = 0.0;
        }
    }
    p
}

/// The warm start both backends keep on the host: the shifted nominal sequence, the last
/// command and the cycle counter.
#[derive(Clone, Debug)]
pub(crate) struct HostState {
    nom_v: Vec<f32>,
    nom_w: Vec<f32>,
    prev: Control,
    cycle: u32,
}

impl HostState {
    fn new(cfg: &PlannerConfig) -> Self {
        HostState {
            nom_v: vec![0.0; cfg.horizon],
            nom_w: vec![0.0; cfg.horizon],
            prev: Control::default(),
            cycle: 0,
        }
    }

    /// The uniform block for this cycle.
    fn params(
        &self,
        cfg: &PlannerConfig,
        map: &CostMap,
        state: State,
        goal: [f32; 2],
    ) -> config::GpuParams {
        let yaw = dynamics::sincos(cfg.goal_yaw.unwrap_or(0.0));
        config::GpuParams {
            samples: cfg.samples as u32,
            horizon: cfg.horizon as u32,
            seed: cfg.seed,
            cycle: self.cycle,
            smooth_mode: (cfg.variant == Variant::Smooth) as u32,
            map_w: map.width() as u32,
            map_h: map.height() as u32,
            shift: cfg.shift as u32,
            dt: cfg.dt,
            v_max: cfg.v_max,
            w_max: cfg.w_max,
            inv_lambda: 1.0 / cfg.lambda,
            sigma_v: cfg.sigma_v,
            sigma_w: cfg.sigma_w,
            inv_res: 1.0 / map.resolution(),
            origin_x: map.origin()[0],
            origin_y: map.origin()[1],
            x0: state.x,
            y0: state.y,
            th0: dynamics::wrap_angle(state.theta),
            gx: goal[0],
            gy: goal[1],
            a_prev_v: self.prev.v,
            a_prev_w: self.prev.w,
            w_goal: cfg.w_goal,
            w_terminal: cfg.w_terminal,
            w_smooth: cfg.w_smooth,
            v_min: cfg.v_min,
            dv_max: cfg.accel_v_max * cfg.dt,
            dw_max: cfg.accel_w_max * cfg.dt,
            w_forward: cfg.w_forward,
            w_twirl: cfg.w_twirl,
            w_heading: if cfg.goal_yaw.is_some() {
                cfg.w_heading
            } else {
                0.0
            },
            goal_cos: yaw.1,
            goal_sin: yaw.0,
            heading_radius: cfg.heading_radius,
            // Rollouts arrive at half the tolerance: arriving exactly at its edge saves so
            // little running cost that the closed loop would creep up to it and never in.
            goal_tol: 0.5 * cfg.goal_tolerance,
            w_stop: cfg.w_stop,
            w_path_follow: 0.0,
            w_path_align: 0.0,
            path_stride: config::PATH_ALIGN_STRIDE,
            path_cap: 0.0,
            _pad2: 0.0,
            _pad3: 0.0,
        }
    }

    /// Warm start for the next cycle: drop the first action, repeat the last; the applied
    /// command becomes a₋₁.
    fn shift(&mut self, controls: &[Control], shift: bool) {
        let t_n = controls.len();
        for t in 0..t_n {
            let u = controls[if shift { (t + 1).min(t_n - 1) } else { t }];
            self.nom_v[t] = u.v;
            self.nom_w[t] = u.w;
        }
        if shift {
            self.prev = controls[0];
        }
        self.cycle = self.cycle.wrapping_add(1);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_sample_is_returned_when_the_weighted_mean_costs_more() {
        // A block straight ahead: the "mean" drives into it, the "best sample" goes round.
        let mut map = CostMap::new(60, 40, 0.05, [0.0, 0.0]).unwrap();
        map.fill_rect(1.2, 0.8, 1.6, 1.2, costmap::LETHAL);
        let cfg = PlannerConfig {
            horizon: 40,
            ..PlannerConfig::default()
        };
        let (start, goal) = (
            State {
                x: 0.5,
                y: 1.0,
                theta: 0.0,
            },
            [2.5, 1.0],
        );
        let p = HostState::new(&cfg).params(&cfg, &map, start, goal);
        let lut = cfg.cell_cost_table();
        let straight = vec![Control { v: 1.0, w: 0.0 }; 40];
        let detour: Vec<Control> = (0..40)
            .map(|t| Control {
                v: 1.0,
                w: if t < 10 || t >= 30 { 1.5 } else { -1.5 },
            })
            .collect();
        let cost_of = |c: &[Control]| cost::sequence_cost(&p, c, &map, &lut, None);
        assert!(cost_of(&straight) > cost_of(&detour) + cfg.w_lethal);
        let choose = |mean: &[Control], best: &[Control], cfg: &PlannerConfig| {
            let r = CycleResult {
                mean: mean.to_vec(),
                best: best.to_vec(),
                min_cost: cost_of(best),
            };
            Plan::choose(start, goal, r, &p, Some(&map), &lut, None, 3, cfg)
        };
        let plan = choose(&straight, &detour, &cfg);
        assert_eq!(plan.source, PlanSource::BestSample);
        assert_eq!(plan.controls, detour);
        assert_eq!(plan.plan_cost, cost_of(&detour));
        assert_eq!(plan.min_cost, cost_of(&detour));
        assert_eq!(plan.cycle, 3);
        // The mean when it costs no more than the best sample.
        let plan = choose(&detour, &detour, &cfg);
        assert_eq!(plan.source, PlanSource::WeightedMean);
        // Turned off: the mean, uncosted.
        let off = PlannerConfig {
            best_sample_fallback: false,
            ..cfg.clone()
        };
        let plan = choose(&straight, &detour, &off);
        assert_eq!(
            (plan.source, plan.controls.clone()),
            (PlanSource::WeightedMean, straight)
        );
        assert!(plan.plan_cost.is_nan());
    }

    #[test]
    fn the_goal_check_says_reached_short_or_turned_back() {
        let line = |xs: &[f32]| -> Vec<State> {
            xs.iter()
                .map(|&x| State {
                    x,
                    y: 0.0,
                    theta: 0.0,
                })
                .collect()
        };
        let g = [4.0, 0.0];
        let reached = GoalCheck::of(&line(&[0.0, 2.0, 3.9]), g, 0.25);
        assert!(reached.reached && !reached.turns_back);
        assert!((reached.distance_m - 0.1).abs() < 1e-6);
        let short = GoalCheck::of(&line(&[0.0, 1.0, 2.0]), g, 0.25);
        assert!(!short.reached && !short.turns_back);
        assert_eq!(short.distance_m, 2.0);
        let back = GoalCheck::of(&line(&[0.0, 3.5, 2.0]), g, 0.25);
        assert!(!back.reached && back.turns_back);
    }
}
