//! The closed-loop plan-quality suite: maps a wheeled robot meets (an empty field, a
//! corridor, a wall with a gap, an obstacle field, a goal behind, a goal in unknown ground
//! with the robot in the camera's blind zone, the paper's grid world), each driven like a
//! robot — plan, apply the first command for dt (the unicycle integrated with libm), plan
//! again — until the goal is within the tolerance or the time limit, then two more seconds
//! in place to see whether it turns at the goal. Each run is scored against the shortest
//! grid path ([`GlobalPlanner`] with no terrain weight: 8-connected, around lethal cells).
//!
//! Targets (issue 29): goals reached; path length ≤ 1.25 × the grid path; reversing ≤ 5 %
//! of the time to the goal (≤ 25 % for a goal behind when `v_min < 0` allows it); ≤ 0.3 rad
//! of turning after arrival; no lethal contact. [`Outcome::failures`] lists what misses.

use super::config::PlannerConfig;
use super::costmap::{CostMap, INSCRIBED, LETHAL, UNKNOWN};
use super::dynamics::State;
use super::global_path::GlobalPlanner;
use super::Planner;
use crate::rng::{hash4, unit_f32};
use crate::Result;

/// Seconds the robot is kept running after arrival (to catch turning at the goal).
pub const AFTER_ARRIVAL_S: f32 = 2.0;

/// One map with its start, goal and time limit.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Short name (the table's first column).
    pub name: &'static str,
    /// The map the planner sees and the robot is scored on.
    pub map: CostMap,
    /// Start pose.
    pub start: State,
    /// Goal.
    pub goal: [f32; 2],
    /// The goal lies behind the start pose (reversing is then allowed up to 25 %).
    pub goal_behind: bool,
    /// Time limit (s).
    pub time_limit_s: f32,
}

/// What one closed-loop run did.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Outcome {
    /// The scenario.
    pub name: &'static str,
    /// Reached the goal (within the planner's goal tolerance) in time.
    pub reached: bool,
    /// Time to the goal, or the limit (s).
    pub time_s: f32,
    /// Path length driven until arrival ÷ the shortest grid path's length.
    pub path_ratio: f32,
    /// Fraction of the steps until arrival driven backwards (v < −0.01 m/s).
    pub reverse_fraction: f32,
    /// Σ|Δθ| until arrival (rad).
    pub turn_rad: f32,
    /// Σ|Δθ| of the shortest grid path, smoothed over 0.5-m spans, including the turn
    /// from the start heading onto it (rad).
    pub grid_path_turn_rad: f32,
    /// Σ|Δθ| in the seconds after arrival (rad).
    pub turn_after_arrival_rad: f32,
    /// The closest approach to a lethal cell's centre (m; +∞ on a map without one).
    pub min_clearance_m: f32,
    /// A pose in a lethal or inscribed cell, or off the map.
    pub lethal_contact: bool,
    /// The goal lies behind the start.
    pub goal_behind: bool,
}

impl Outcome {
    /// The targets this run misses, each as a short sentence (empty when all hold).
    pub fn failures(&self, cfg: &PlannerConfig) -> Vec<String> {
        let mut f = Vec::new();
        if !self.reached {
            f.push(format!("goal not reached in {:.1} s", self.time_s));
        }
        if self.path_ratio > 1.25 {
            f.push(format!(
                "path {:.2}× the grid path (> 1.25)",
                self.path_ratio
            ));
        }
        let rev_cap = if self.goal_behind && cfg.v_min < 0.0 {
            0.25
        } else {
            0.05
        };
        if self.reverse_fraction > rev_cap {
            f.push(format!(
                "reversing {:.0} % of the time (> {:.0} %)",
                100.0 * self.reverse_fraction,
                100.0 * rev_cap
            ));
        }
        if self.turn_after_arrival_rad > 0.3 {
            f.push(format!(
                "turned {:.2} rad after arrival (> 0.3)",
                self.turn_after_arrival_rad
            ));
        }
        if self.lethal_contact {
            f.push("lethal contact".into());
        }
        f
    }
}

fn field(w: f32, h: f32) -> CostMap {
    CostMap::new((w / 0.05) as usize, (h / 0.05) as usize, 0.05, [0.0, 0.0]).expect("constants")
}

fn pose(x: f32, y: f32, theta: f32) -> State {
    State { x, y, theta }
}

/// The suite's scenarios (fixed: the obstacle field is seeded).
pub fn scenarios() -> Vec<Scenario> {
    let mut v = Vec::new();
    v.push(Scenario {
        name: "empty field",
        map: field(10.0, 6.0),
        start: pose(1.0, 3.0, 0.0),
        goal: [5.0, 3.0],
        goal_behind: false,
        time_limit_s: 12.0,
    });
    let mut corridor = field(12.0, 3.0);
    corridor.fill_rect(0.0, 0.0, 12.0, 0.6, LETHAL);
    corridor.fill_rect(0.0, 2.4, 12.0, 3.0, LETHAL);
    v.push(Scenario {
        name: "corridor",
        map: corridor,
        start: pose(1.0, 1.5, 0.0),
        goal: [11.0, 1.5],
        goal_behind: false,
        time_limit_s: 15.0,
    });
    let mut wall = field(10.0, 8.0);
    wall.fill_rect(4.8, 0.0, 5.2, 5.5, LETHAL);
    wall.fill_rect(4.8, 6.7, 5.2, 8.0, LETHAL);
    v.push(Scenario {
        name: "wall with a gap",
        map: wall,
        start: pose(1.5, 2.0, 0.0),
        goal: [8.5, 2.0],
        goal_behind: false,
        time_limit_s: 20.0,
    });
    v.push(Scenario {
        name: "obstacle field",
        map: obstacle_field(7),
        start: pose(1.0, 4.0, 0.0),
        goal: [11.0, 4.0],
        goal_behind: false,
        time_limit_s: 20.0,
    });
    v.push(Scenario {
        name: "goal behind",
        map: field(8.0, 8.0),
        start: pose(4.0, 4.0, 0.0),
        goal: [2.4, 5.2],
        goal_behind: true,
        time_limit_s: 12.0,
    });
    // A camera frame's grid: known ground from 1.2 m ahead of the start to x = 6 m,
    // unknown elsewhere (the robot stands in the blind zone; the goal is beyond the view).
    let mut unknown = CostMap::filled(200, 120, 0.05, [0.0, 0.0], UNKNOWN).expect("constants");
    unknown.fill_rect(2.2, 1.0, 6.0, 5.0, 0);
    unknown.fill_rect(3.5, 2.0, 4.0, 2.8, LETHAL);
    v.push(Scenario {
        name: "goal in unknown",
        map: unknown,
        start: pose(1.0, 3.0, 0.0),
        goal: [8.0, 3.0],
        goal_behind: false,
        time_limit_s: 15.0,
    });
    v.push(Scenario {
        name: "grid world",
        map: super::gridworld::world_map(super::gridworld::patch_center(0, 0)),
        start: super::gridworld::world_start(),
        goal: super::gridworld::world_goal(),
        goal_behind: false,
        time_limit_s: 25.0,
    });
    v
}

/// 12 × 8 m with round obstacles of radius 0.3 m at seeded places, none within 1.2 m of
/// the start (1, 4) or the goal (11, 4).
fn obstacle_field(seed: u32) -> CostMap {
    let mut m = field(12.0, 8.0);
    let mut placed = 0;
    let mut i = 0;
    while placed < 14 && i < 1000 {
        let x = 2.0 + 8.0 * unit_f32(hash4(seed, i, 0x0b57, 0));
        let y = 0.8 + 6.4 * unit_f32(hash4(seed, i, 0x0b57, 1));
        i += 1;
        if (x - 1.0).hypot(y - 4.0) < 1.2 || (x - 11.0).hypot(y - 4.0) < 1.2 {
            continue;
        }
        for iy in 0..m.height() {
            for ix in 0..m.width() {
                let (cx, cy) = m.cell_center(ix, iy);
                if (cx - x).hypot(cy - y) <= 0.3 {
                    m.set(ix, iy, LETHAL);
                }
            }
        }
        placed += 1;
    }
    m
}

/// Drives `planner` (configured for `map`) in closed loop on `sc` and scores the run.
pub fn run(planner: &mut dyn Planner, sc: &Scenario) -> Result<Outcome> {
    let cfg = planner.config().clone();
    planner.reset();
    let dt = cfg.dt;
    let steps = (sc.time_limit_s / dt).ceil() as usize;
    let after = (AFTER_ARRIVAL_S / dt).round() as usize;
    let mut s = sc.start;
    let mut poses = vec![s];
    let mut reverse = 0usize;
    let mut arrived_at = None;
    let mut turn_after = 0.0f32;
    let mut extra = 0;
    for i in 0..steps + after {
        let d = (s.x - sc.goal[0]).hypot(s.y - sc.goal[1]);
        if arrived_at.is_none() && d <= cfg.goal_tolerance {
            arrived_at = Some(i);
        }
        if arrived_at.is_some() {
            if extra == after {
                break;
            }
            extra += 1;
        } else if i >= steps {
            break;
        }
        let u = planner.plan(s, sc.goal)?.control;
        let next = State {
            x: s.x + u.v * s.theta.cos() * dt,
            y: s.y + u.v * s.theta.sin() * dt,
            theta: s.theta + u.w * dt,
        };
        if arrived_at.is_some() {
            turn_after += (next.theta - s.theta).abs();
        } else if u.v < -0.01 {
            reverse += 1;
        }
        s = next;
        poses.push(s);
    }
    let n = arrived_at.unwrap_or(poses.len() - 1);
    let driven = &poses[..=n];
    let len: f32 = driven
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    let turn: f32 = driven
        .windows(2)
        .map(|w| (w[1].theta - w[0].theta).abs())
        .sum();
    let (grid_len, grid_turn) = grid_path(sc);
    let mut clearance = f32::INFINITY;
    let mut contact = false;
    for p in &poses {
        if !sc.map.contains(p.x, p.y) || (INSCRIBED..UNKNOWN).contains(&sc.map.cost_at(p.x, p.y)) {
            contact = true;
        }
        clearance = clearance.min(lethal_distance(&sc.map, p.x, p.y, 2.0));
    }
    Ok(Outcome {
        name: sc.name,
        reached: arrived_at.is_some(),
        time_s: n as f32 * dt,
        path_ratio: len / grid_len,
        reverse_fraction: reverse as f32 / n.max(1) as f32,
        turn_rad: turn,
        grid_path_turn_rad: grid_turn,
        turn_after_arrival_rad: turn_after,
        min_clearance_m: clearance,
        lethal_contact: contact,
        goal_behind: sc.goal_behind,
    })
}

/// The shortest grid path's length (m) and its smoothed summed turning (rad).
fn grid_path(sc: &Scenario) -> (f32, f32) {
    let geo = PlannerConfig {
        w_terrain: 0.0,
        path_allow_unknown: true,
        path_unknown_cost: 0,
        ..PlannerConfig::default()
    };
    let g = GlobalPlanner::new(&sc.map, sc.goal, &geo).expect("the goal is on the map");
    let len = g
        .cost_to_go(sc.start.x, sc.start.y)
        .expect("every scenario's goal is reachable");
    let path = g.path_from(sc.start.x, sc.start.y).expect("reachable");
    // Headings over 0.5-m spans (10 cells), so the grid's 45° zigzags do not count.
    let pts: Vec<[f32; 2]> = path
        .iter()
        .step_by(10)
        .chain(path.last())
        .copied()
        .collect();
    let mut heading = sc.start.theta;
    let mut turn = 0.0f32;
    for w in pts.windows(2) {
        let (dx, dy) = (w[1][0] - w[0][0], w[1][1] - w[0][1]);
        if dx.hypot(dy) < 1e-6 {
            continue;
        }
        let h = dy.atan2(dx);
        turn += super::dynamics::wrap_angle(h - heading).abs();
        heading = h;
    }
    (len, turn)
}

/// Distance from (x, y) to the nearest lethal cell's centre within `reach` m (else +∞).
fn lethal_distance(map: &CostMap, x: f32, y: f32, reach: f32) -> f32 {
    let res = map.resolution();
    let [ox, oy] = map.origin();
    let r = (reach / res).ceil() as i64;
    let (cx, cy) = (
        ((x - ox) / res).floor() as i64,
        ((y - oy) / res).floor() as i64,
    );
    let mut best = f32::INFINITY;
    for iy in (cy - r).max(0)..(cy + r + 1).min(map.height() as i64) {
        for ix in (cx - r).max(0)..(cx + r + 1).min(map.width() as i64) {
            if map.get(ix as usize, iy as usize) >= INSCRIBED
                && map.get(ix as usize, iy as usize) != UNKNOWN
            {
                let (px, py) = map.cell_center(ix as usize, iy as usize);
                best = best.min((px - x).hypot(py - y));
            }
        }
    }
    best
}

/// The suite's results as a Markdown table (BENCHMARKS.md's).
pub fn table(outcomes: &[Outcome]) -> String {
    let mut t = String::from(
        "| map | reached | time s | path ÷ grid path | reversing | Σ\\|Δθ\\| rad (grid path) | turn after arrival rad | min clearance m |\n|---|---|---|---|---|---|---|---|\n",
    );
    for o in outcomes {
        t.push_str(&format!(
            "| {} | {} | {:.2} | {:.2} | {:.0} % | {:.2} ({:.2}) | {:.2} | {} |\n",
            o.name,
            if o.reached { "yes" } else { "no" },
            o.time_s,
            o.path_ratio,
            100.0 * o.reverse_fraction,
            o.turn_rad,
            o.grid_path_turn_rad,
            o.turn_after_arrival_rad,
            if o.min_clearance_m.is_finite() {
                format!("{:.2}", o.min_clearance_m)
            } else {
                "—".into()
            }
        ));
    }
    t
}
