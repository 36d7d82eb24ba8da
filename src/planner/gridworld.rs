//! The paper's grid world (Fig. 10) and the benchmark problem.

use super::costmap::CostMap;
use super::dynamics::State;

/// The benchmark map: 20 m × 20 m at 0.05 m (400 × 400 cells) of 1-m terrain tiles whose
/// cost is `((ix / 20 + iy / 20) mod 4) · 60`; `python/bench_mppi.py` builds the same grid.
pub fn bench_map() -> CostMap {
    let mut m = CostMap::new(400, 400, 0.05, [0.0, 0.0]).expect("valid constants");
    for iy in 0..400 {
        for ix in 0..400 {
            m.set(ix, iy, (((ix / 20 + iy / 20) % 4) * 60) as u8);
        }
    }
    m
}

/// Start and goal of the benchmark problem.
pub fn bench_start_goal() -> (State, [f32; 2]) {
    (
        State {
            x: 2.0,
            y: 2.0,
            theta: 0.0,
        },
        [18.0, 18.0],
    )
}

use super::config::PlannerConfig;
use super::costmap::{INSCRIBED, MAX_NON_OBSTACLE};
use super::Planner;
use crate::rng::{hash4, unit_f32};
use crate::Result;

/// Grid-world layout: a 16 m × 10 m map at 0.1 m, start (1.5, 5) facing +x, goal (14.5, 5).
pub const WORLD_W: usize = 160;
/// Map height in cells.
pub const WORLD_H: usize = 100;
/// Cell size (m).
pub const WORLD_RES: f32 = 0.1;
/// Side of the square material patch (m).
pub const PATCH_SIDE: f32 = 3.0;
/// Cost of the patch cells (costmap_2d scale; e.g. dense grass against asphalt at 0).
pub const PATCH_COST: u8 = 200;
/// Distance at which the goal counts as reached (m).
pub const GOAL_TOL: f32 = 0.3;
/// Episode time limit (s).
pub const TIME_LIMIT_S: f32 = 25.0;

/// The fixed start pose.
pub fn world_start() -> State {
    State {
        x: 1.5,
        y: 5.0,
        theta: 0.0,
    }
}
/// The fixed goal.
pub fn world_goal() -> [f32; 2] {
    [14.5, 5.0]
}

/// The centre of episode `ep`'s patch: x uniform in [5, 11], y in [3.5, 6.5] (the patch
/// always straddles or touches the straight line from start to goal).
pub fn patch_center(seed: u32, ep: u32) -> [f32; 2] {
    let u = unit_f32(hash4(seed, ep, 0x9a7c, 0));
    let v = unit_f32(hash4(seed, ep, 0x9a7c, 1));
    [5.0 + 6.0 * u, 3.5 + 3.0 * v]
}

/// The true map of an episode: free ground with one square patch of [`PATCH_COST`].
pub fn world_map(center: [f32; 2]) -> CostMap {
    let mut m = CostMap::new(WORLD_W, WORLD_H, WORLD_RES, [0.0, 0.0]).expect("valid constants");
    let h = PATCH_SIDE / 2.0;
    m.fill_rect(
        center[0] - h,
        center[1] - h,
        center[0] + h,
        center[1] + h,
        PATCH_COST,
    );
    m
}

/// What one closed-loop run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Episode {
    /// Reached the goal within the time limit without entering a lethal cell.
    pub success: bool,
    /// Time until the goal was reached (or the limit) (s).
    pub time_s: f32,
    /// Distance driven on cells of non-zero, non-lethal cost (m).
    pub patch_distance_m: f32,
    /// Path cost on the true map: Σ ds · (1 + w_terrain · c/252) over the driven path.
    pub path_cost: f32,
    /// Whether a lethal/inscribed cell (or the outside) was entered.
    pub entered_lethal: bool,
    /// Distance from the last pose to the goal (m).
    pub distance_to_goal_m: f32,
    /// The poses driven, start first.
    pub path: Vec<State>,
}

/// Drives `planner` in closed loop from `start` to `goal`: every cycle it plans, applies the
/// first command for dt with the same unicycle model, and scores the step on `truth`.
pub fn run_episode(
    planner: &mut dyn Planner,
    truth: &CostMap,
    start: State,
    goal: [f32; 2],
    time_limit_s: f32,
) -> Result<Episode> {
    let cfg: PlannerConfig = planner.config().clone();
    planner.reset();
    let steps = (time_limit_s / cfg.dt).ceil() as usize;
    let mut s = start;
    let mut path = vec![s];
    let (mut patch, mut cost, mut lethal) = (0.0f32, 0.0f32, false);
    let mut reached = None;
    for i in 0..steps {
        if ((s.x - goal[0]).powi(2) + (s.y - goal[1]).powi(2)).sqrt() < GOAL_TOL {
            reached = Some(i);
            break;
        }
        let plan = planner.plan(s, goal)?;
        // The simulated robot: the same unicycle, integrated with libm sin/cos.
        let u = plan.control;
        let (x, y, th) = (
            s.x + u.v * s.theta.cos() * cfg.dt,
            s.y + u.v * s.theta.sin() * cfg.dt,
            s.theta + u.w * cfg.dt,
        );
        let ds = ((x - s.x).powi(2) + (y - s.y).powi(2)).sqrt();
        s = State { x, y, theta: th };
        path.push(s);
        let c = truth.cost_at(x, y);
        if c >= INSCRIBED {
            lethal = true;
            if c != 255 {
                break;
            }
        } else {
            if c > 0 {
                patch += ds;
            }
            cost += ds * (1.0 + cfg.w_terrain * c as f32 / MAX_NON_OBSTACLE as f32);
        }
    }
    let n = reached.unwrap_or(path.len() - 1);
    Ok(Episode {
        distance_to_goal_m: (s.x - goal[0]).hypot(s.y - goal[1]),
        success: reached.is_some() && !lethal,
        time_s: n as f32 * cfg.dt,
        patch_distance_m: patch,
        path_cost: cost,
        entered_lethal: lethal,
        path,
    })
}

/// Summary over episodes (the `rsnet gridworld` table row and JSON object).
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct Summary {
    /// Episodes run.
    pub episodes: usize,
    /// Fraction that reached the goal.
    pub success_rate: f64,
    /// Whether every episode reached the goal.
    pub reached_goal: bool,
    /// The largest distance to the goal at an episode's end (m).
    pub max_distance_to_goal_m: f64,
    /// Mean time to goal over successful episodes (s).
    pub mean_time_to_goal_s: f64,
    /// Mean distance on the patch over all episodes (m).
    pub mean_patch_distance_m: f64,
    /// Mean path cost over successful episodes.
    pub mean_cost: f64,
}

impl Summary {
    /// Aggregates `eps`.
    pub fn of(eps: &[Episode]) -> Summary {
        let n = eps.len().max(1) as f64;
        let ok: Vec<&Episode> = eps.iter().filter(|e| e.success).collect();
        let m = |f: &dyn Fn(&Episode) -> f32, v: &[&Episode]| {
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().map(|e| f(e) as f64).sum::<f64>() / v.len() as f64
            }
        };
        Summary {
            episodes: eps.len(),
            success_rate: ok.len() as f64 / n,
            reached_goal: ok.len() == eps.len(),
            max_distance_to_goal_m: eps
                .iter()
                .map(|e| e.distance_to_goal_m as f64)
                .fold(0.0, f64::max),
            mean_time_to_goal_s: m(&|e| e.time_s, &ok),
            mean_patch_distance_m: eps.iter().map(|e| e.patch_distance_m as f64).sum::<f64>() / n,
            mean_cost: m(&|e| e.path_cost, &ok),
        }
    }
}
