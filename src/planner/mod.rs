//! Terrain-aware cost maps and the Smooth MPPI planner (CPU and WGSL).
//!
//! Robot code builds a [`CostMap`] (or loads one with [`CostMap::load`]), makes a planner
//! with [`new_planner`] (or [`CpuPlanner::new`] / [`GpuPlanner::new`]) and calls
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
pub mod costmap;
pub mod cpu;
pub mod dynamics;
pub mod gpu;
pub mod gridworld;
pub mod lanes;
pub mod map_image;
pub mod noise;
pub mod plot;

pub use config::{PlannerConfig, Variant};
pub use costmap::{CostMap, MapFormat, TerrainCostTable};
pub use cpu::CpuPlanner;
pub use dynamics::{Control, State};
pub use gpu::GpuPlanner;

use crate::cli::BackendArg;
use crate::{Error, Result};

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
}

/// A planner on the chosen backend. `Auto` takes the GPU when one is usable and otherwise
/// the CPU, saying so on stderr.
pub fn new_planner(
    backend: BackendArg,
    cfg: PlannerConfig,
    map: &CostMap,
) -> Result<Box<dyn Planner>> {
    match backend {
        BackendArg::Cpu => Ok(Box::new(CpuPlanner::new(cfg, map)?)),
        BackendArg::Gpu => {
            let ctx = crate::gpu::GpuContext::shared()?;
            Ok(Box::new(GpuPlanner::new(ctx, cfg, map)?))
        }
        BackendArg::Auto => match crate::gpu::GpuContext::for_auto() {
            Ok(ctx) => Ok(Box::new(GpuPlanner::new(ctx, cfg, map)?)),
            Err(e) => {
                eprintln!("rsnet: no GPU ({e}); planning on the CPU");
                Ok(Box::new(CpuPlanner::new(cfg, map)?))
            }
        },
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
    if !map.contains(state.x, state.y) {
        let e = map.extent();
        return Err(Error::Planner(format!(
            "start ({}, {}) is outside the map (x in [{}, {}), y in [{}, {}))",
            state.x, state.y, e[0], e[1], e[2], e[3]
        )));
    }
    Ok(())
}

/// The warm start both backends keep on the host: the shifted nominal sequence, the last
/// command and the cycle counter.
#[derive(Clone, Debug)]
struct HostState {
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
            smooth: (cfg.variant == Variant::Smooth) as u32,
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
