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

pub mod config;
pub mod cost;
pub mod costmap;
pub mod cpu;
pub mod dynamics;
pub mod gpu;
pub mod gridworld;
pub(crate) mod lanes;
pub mod noise;
#[cfg(feature = "cli")]
pub mod plot;

pub use config::{PlannerConfig, Variant};
pub use costmap::{CostMap, TerrainCostTable};
pub use cpu::CpuPlanner;
pub use dynamics::{Control, State};
pub use gpu::GpuPlanner;

use crate::backend::{self, BackendChoice, NoteSink};
use crate::gpu::GpuContext;
use crate::{Error, Result};
use std::sync::Arc;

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
    /// The cycle counter that keyed this cycle's noise.
    pub cycle: u32,
    /// Set when `Auto` redid this cycle on the CPU after a GPU failure (says why).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl Plan {
    fn new(
        state: State,
        controls: Vec<Control>,
        best_trajectory: Option<Vec<State>>,
        min_cost: f32,
        cycle: u32,
        cfg: &PlannerConfig,
    ) -> Plan {
        Plan {
            control: controls[0],
            trajectory: dynamics::integrate(state, &controls, cfg.dt),
            controls,
            best_trajectory,
            min_cost,
            cycle,
            note: None,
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
            _pad1: 0.0,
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
