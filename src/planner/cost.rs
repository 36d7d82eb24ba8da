//! The MPPI cost terms, one function each (Nav2's critics without the plugin machinery):
//! goal (running and terminal), terrain, lethal/unknown and smoothness. The CPU rollout
//! calls them on 8- or 16-lane vectors ([`super::lanes::F`]) and on scalars alike; the rollout
//! shader (`shaders/mppi_rollout.wgsl`) has a function of the same name for each, with the
//! same operations in the same order, so both paths add up bit-identical step costs.
//!
//! A step adds `smoothness, goal, (terrain + lethal_unknown)` in that order; the terminal
//! goal term is added once after the last step.

use std::ops::{Add, Mul};

/// What the cost terms compute on: `f32` or a lane vector.
pub trait Scalar: Copy + Add<Output = Self> + Mul<Output = Self> {}
impl<T: Copy + Add<Output = T> + Mul<Output = T>> Scalar for T {}

/// Smoothness: `w_smooth · ‖a_t − a_{t−1}‖²` of the action change `(dv, dω)`.
#[inline(always)]
pub fn smoothness_cost<T: Scalar>(w_smooth: T, dv: T, dw: T) -> T {
    w_smooth * (dv * dv + dw * dw)
}

/// Goal, running: `w_goal` per metre of distance `d` to the goal per second (`dt` s).
#[inline(always)]
pub fn goal_cost<T: Scalar>(w_goal: T, d: T, dt: T) -> T {
    w_goal * d * dt
}

/// Goal, terminal: `w_terminal` per metre of distance `d` left after the last step.
#[inline(always)]
pub fn terminal_cost<T: Scalar>(w_terminal: T, d: T) -> T {
    w_terminal * d
}

/// Terrain: the cell's cost per metre (`per_metre`, entry `c` of
/// [`PlannerConfig::cell_cost_table`](super::PlannerConfig::cell_cost_table): `w_terrain ·
/// c/252` for c ≤ 252, 0 otherwise) times the metres `dist` driven in the step.
#[inline(always)]
pub fn terrain_cost<T: Scalar>(per_metre: T, dist: T) -> T {
    per_metre * dist
}

/// Lethal/unknown: the cell's per-step cost (entry `256 + c` of the cost table:
/// `w_lethal` for inscribed 253 and lethal 254 — also used off the map — `w_unknown` for
/// 255, 0 for every traversable cell).
#[inline(always)]
pub fn lethal_unknown_cost(table: &[f32; 512], cell: usize) -> f32 {
    table[256 + cell]
}

/// The terrain cost per metre of `cell` from the table.
#[inline(always)]
pub fn terrain_per_metre(table: &[f32; 512], cell: usize) -> f32 {
    table[cell]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::costmap::{INSCRIBED, LETHAL, UNKNOWN};
    use crate::planner::PlannerConfig;

    #[test]
    fn smoothness_is_zero_for_a_constant_command_and_quadratic_in_the_change() {
        assert_eq!(smoothness_cost(1.0f32, 0.0, 0.0), 0.0);
        assert_eq!(smoothness_cost(2.0f32, 3.0, 4.0), 50.0); // 2 · (9 + 16)
        assert_eq!(smoothness_cost(1.0f32, -0.5, 0.0), 0.25);
    }

    #[test]
    fn goal_terms_scale_with_distance_and_time() {
        // 1 per metre per second: 3 m away for one 0.05 s step costs 0.15.
        assert!((goal_cost(1.0f32, 3.0, 0.05) - 0.15).abs() < 1e-7);
        assert_eq!(goal_cost(1.0f32, 0.0, 0.05), 0.0);
        assert_eq!(terminal_cost(4.0f32, 2.5), 10.0);
    }

    #[test]
    fn terrain_costs_w_terrain_per_metre_at_252_and_nothing_when_free() {
        let cfg = PlannerConfig::default();
        let t = cfg.cell_cost_table();
        assert_eq!(terrain_cost(terrain_per_metre(&t, 0), 1.0), 0.0);
        let full = terrain_cost(terrain_per_metre(&t, 252), 1.0);
        assert!((full - cfg.w_terrain).abs() < 1e-6, "{full}");
        // Linear in the cell cost and in the distance: 126 over 0.5 m is a quarter.
        let quarter = terrain_cost(terrain_per_metre(&t, 126), 0.5);
        assert!((quarter - cfg.w_terrain / 4.0).abs() < 1e-6, "{quarter}");
        // Obstacles are charged per step, not per metre.
        for c in [INSCRIBED, LETHAL, UNKNOWN] {
            assert_eq!(terrain_per_metre(&t, c as usize), 0.0);
        }
    }

    #[test]
    fn lethal_and_unknown_cost_per_step_and_free_cells_nothing() {
        let cfg = PlannerConfig::default();
        let t = cfg.cell_cost_table();
        assert_eq!(lethal_unknown_cost(&t, LETHAL as usize), cfg.w_lethal);
        assert_eq!(lethal_unknown_cost(&t, INSCRIBED as usize), cfg.w_lethal);
        assert_eq!(lethal_unknown_cost(&t, UNKNOWN as usize), cfg.w_unknown);
        for c in 0..=252 {
            assert_eq!(lethal_unknown_cost(&t, c), 0.0);
        }
    }
}
