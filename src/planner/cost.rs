//! The MPPI cost terms, one function each (Nav2's critics without the plugin machinery):
//! goal (running and terminal), terrain, lethal/unknown, smoothness, prefer-forward,
//! twirling, goal heading and stop-at-goal. The CPU rollout calls them on 8- or 16-lane
//! vectors ([`super::lanes::F`]) and on scalars alike; the rollout shader
//! (`shaders/mppi_rollout.wgsl`) has a function of the same name for each, with the same
//! operations in the same order, so both paths add up the same step costs (bit-identical
//! across the CPU kernels and the scalar reference; to rounding on a GPU that fuses).
//!
//! A step adds `smoothness`, then the goal term (until arrival), then the critics
//! `prefer_forward + twirling + stop_at_goal` (`+ goal_heading` when a goal yaw is set),
//! then `terrain + lethal_unknown`, then (every few steps, with a global path) path align;
//! the terminal goal term and then path follow are added once after the last step, unless
//! the rollout has arrived. [`sequence_cost`] adds them up for one control
//! sequence in exactly the rollout's order (the best-sample fallback and the tests use it).

use super::config::GpuParams;
use super::costmap::{CostMap, LETHAL};
use super::dynamics::{self, Control};
use super::global_path::PathField;
use std::ops::{Add, Mul, Sub};

/// What the cost terms compute on: `f32` or a lane vector.
pub trait Scalar: Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> {
    /// `v` (every lane).
    fn splat(v: f32) -> Self;
    /// |a|.
    fn abs(self) -> Self;
    /// max(a, b) (operands never NaN here).
    fn max(self, o: Self) -> Self;
    /// 1 where a < b, else 0 (WGSL `select(0.0, 1.0, a < b)`).
    fn below(self, o: Self) -> Self;
}

impl Scalar for f32 {
    #[inline(always)]
    fn splat(v: f32) -> f32 {
        v
    }
    #[inline(always)]
    fn abs(self) -> f32 {
        f32::abs(self)
    }
    #[inline(always)]
    fn max(self, o: f32) -> f32 {
        f32::max(self, o)
    }
    #[inline(always)]
    fn below(self, o: f32) -> f32 {
        if self < o {
            1.0
        } else {
            0.0
        }
    }
}

impl<const N: usize> Scalar for super::lanes::F<N> {
    #[inline(always)]
    fn splat(v: f32) -> Self {
        super::lanes::F([v; N])
    }
    #[inline(always)]
    fn abs(self) -> Self {
        super::lanes::F::abs(self)
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        super::lanes::F::max(self, o)
    }
    #[inline(always)]
    fn below(self, o: Self) -> Self {
        self.lt(o).select(Self::splat(1.0), Self::splat(0.0))
    }
}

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

/// Prefer-forward: `w_forward` per metre driven backwards, `w · max(−v, 0) · dt`.
#[inline(always)]
pub fn prefer_forward_cost<T: Scalar>(w_forward: T, v: T, dt: T) -> T {
    w_forward * ((T::splat(0.0) - v).max(T::splat(0.0)) * dt)
}

/// Twirling: `w_twirl` per radian turned, `w · |ω| · dt`.
#[inline(always)]
pub fn twirling_cost<T: Scalar>(w_twirl: T, w: T, dt: T) -> T {
    w_twirl * (w.abs() * dt)
}

/// Goal heading: within `radius` of the goal (distance `d`), `w_heading` per second of
/// 1 − cos(θ − θ_goal), from the heading's (sin, cos) and the goal yaw's. Zero weight
/// without a goal yaw.
#[inline(always)]
#[allow(clippy::too_many_arguments)] // the rollout's state, as the WGSL twin takes it
pub fn goal_heading_cost<T: Scalar>(
    w_heading: T,
    d: T,
    radius: T,
    sn: T,
    cs: T,
    goal_sin: T,
    goal_cos: T,
    dt: T,
) -> T {
    let near = d.below(radius);
    w_heading * near * ((T::splat(1.0) - (cs * goal_cos + sn * goal_sin)) * dt)
}

/// The arrival latch of the stop-at-goal critic: 1 from the first step within `tol` of the
/// goal on, else 0.
#[inline(always)]
pub fn arrival<T: Scalar>(arrived: T, d: T, tol: T) -> T {
    arrived.max(d.below(tol))
}

/// A goal term while the rollout has not arrived, nothing after.
#[inline(always)]
pub fn until_arrived<T: Scalar>(cost: T, arrived: T) -> T {
    cost * (T::splat(1.0) - arrived)
}

/// Stop at the goal: after arrival, `w_stop` per metre driven and per radian turned in the
/// step (so standing still costs nothing).
#[inline(always)]
pub fn stop_at_goal_cost<T: Scalar>(w_stop: T, arrived: T, v: T, w: T, dt: T) -> T {
    arrived * (w_stop * ((v.abs() + w.abs()) * dt))
}

/// Path follow (terminal): `w_path_follow` per metre of the global path's cost-to-go from
/// the rollout's last cell (the field's cap off the map or where the goal is unreachable).
#[inline(always)]
pub fn path_follow_cost<T: Scalar>(w_path_follow: T, ctg: T) -> T {
    w_path_follow * ctg
}

/// Path align: `w_path_align` per second of 1 − cos between the heading (sin, cos) and the
/// global path's direction (dx, dy) at the rollout's cell, over the `span` seconds one
/// check stands for (a zero direction — the goal cell, unreachable cells — counts as 1).
#[inline(always)]
pub fn path_align_cost<T: Scalar>(w_path_align: T, sn: T, cs: T, dx: T, dy: T, span: T) -> T {
    w_path_align * ((T::splat(1.0) - (cs * dx + sn * dy)) * span)
}

/// The critics a step adds after the goal term, in the rollout's order.
#[inline(always)]
pub fn step_critics<T: Scalar>(p: &GpuParams, arrived: T, v: T, w: T, d: T, sn: T, cs: T) -> T {
    let sp = T::splat;
    let dt = sp(p.dt);
    let mut c = prefer_forward_cost(sp(p.w_forward), v, dt)
        + twirling_cost(sp(p.w_twirl), w, dt)
        + stop_at_goal_cost(sp(p.w_stop), arrived, v, w, dt);
    // A uniform branch: with no goal yaw the term is zero and skipped (adding +0 changes
    // no sum, so both ways give the same bits).
    if p.w_heading != 0.0 {
        c = c + goal_heading_cost(
            sp(p.w_heading),
            d,
            sp(p.heading_radius),
            sn,
            cs,
            sp(p.goal_sin),
            sp(p.goal_cos),
            dt,
        );
    }
    c
}

/// The cost of driving `controls` from the uniform block's start (its a₋₁ the last
/// command) on `map` with the cost table `lut`: the rollout's sum, term for term in the
/// same order, without noise or clamping (the sequence is taken as given).
pub fn sequence_cost(
    p: &GpuParams,
    controls: &[Control],
    map: &CostMap,
    lut: &[f32; 512],
    path: Option<&PathField>,
) -> f32 {
    let field = |cell: Option<usize>| match (path, cell) {
        (Some(f), Some(i)) => f.cells[i],
        (Some(f), None) => [f.cap, 0.0, 0.0, 0.0],
        (None, _) => [p.path_cap, 0.0, 0.0, 0.0],
    };
    let mut last = None;
    let mut since = 0u32;
    let (mut sn, mut cs) = dynamics::sincos(p.th0);
    let (mut x, mut y) = (p.x0, p.y0);
    let (mut pv, mut pw) = (p.a_prev_v, p.a_prev_w);
    let (mut c, mut d, mut arrived, dt) = (0.0f32, 0.0f32, 0.0f32, p.dt);
    for u in controls {
        let (v, w) = (u.v, u.w);
        c = c + smoothness_cost(p.w_smooth, v - pv, w - pw);
        (pv, pw) = (v, w);
        (x, y, sn, cs) = dynamics::step(x, y, sn, cs, v, w, dt);
        let (dx, dy) = (x - p.gx, y - p.gy);
        d = (dx * dx + dy * dy).sqrt();
        arrived = arrival(arrived, d, p.goal_tol);
        c = c + until_arrived(goal_cost(p.w_goal, d, dt), arrived);
        c = c + step_critics(p, arrived, v, w, d, sn, cs);
        let fx = ((x - p.origin_x) * p.inv_res).floor();
        let fy = ((y - p.origin_y) * p.inv_res).floor();
        let off = !(fx >= 0.0 && fy >= 0.0 && fx < p.map_w as f32 && fy < p.map_h as f32);
        last = (!off).then(|| fy as usize * map.width() + fx as usize);
        let cell = match last {
            None => LETHAL,
            Some(i) => map.data()[i],
        } as usize;
        let dist = v.abs() * dt;
        c = c + (terrain_cost(terrain_per_metre(lut, cell), dist) + lethal_unknown_cost(lut, cell));
        if p.w_path_align != 0.0 {
            since += 1;
            if since == p.path_stride {
                since = 0;
                let f = field(last);
                let span = p.path_stride as f32 * dt;
                let a = path_align_cost(p.w_path_align, sn, cs, f[1], f[2], span);
                c = c + until_arrived(a, arrived);
            }
        }
    }
    let mut total = c + until_arrived(terminal_cost(p.w_terminal, d), arrived);
    if p.w_path_follow != 0.0 {
        total = total + until_arrived(path_follow_cost(p.w_path_follow, field(last)[0]), arrived);
    }
    total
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

    #[test]
    fn prefer_forward_charges_only_reversing_per_metre() {
        assert_eq!(prefer_forward_cost(5.0f32, 1.5, 0.05), 0.0);
        assert_eq!(prefer_forward_cost(5.0f32, 0.0, 0.05), 0.0);
        // 0.4 m/s backwards for 0.05 s is 0.02 m: 0.1 at 5 per metre.
        assert!((prefer_forward_cost(5.0f32, -0.4, 0.05) - 0.1).abs() < 1e-7);
    }

    #[test]
    fn twirling_charges_radians_turned_either_way() {
        assert!((twirling_cost(0.5f32, 2.0, 0.05) - 0.05).abs() < 1e-8);
        assert_eq!(
            twirling_cost(0.5f32, -2.0, 0.05),
            twirling_cost(0.5f32, 2.0, 0.05)
        );
        assert_eq!(twirling_cost(0.5f32, 0.0, 0.05), 0.0);
    }

    #[test]
    fn goal_heading_counts_only_near_the_goal_and_is_zero_when_aligned() {
        let (gs, gc) = (1.0f32, 0.0f32); // goal yaw π/2
                                         // Facing +x, 90° off: 1 − cos = 1 per second, within the radius.
        let off = goal_heading_cost(2.0f32, 0.3, 0.6, 0.0, 1.0, gs, gc, 0.05);
        assert!((off - 0.1).abs() < 1e-7, "{off}");
        // Facing backwards: 2 per second.
        let back = goal_heading_cost(2.0f32, 0.3, 0.6, -1.0, 0.0, gs, gc, 0.05);
        assert!((back - 0.2).abs() < 1e-7, "{back}");
        assert_eq!(
            goal_heading_cost(2.0f32, 0.3, 0.6, 1.0, 0.0, gs, gc, 0.05),
            0.0
        );
        assert_eq!(
            goal_heading_cost(2.0f32, 0.7, 0.6, 0.0, 1.0, gs, gc, 0.05),
            0.0
        );
    }

    #[test]
    fn stop_at_goal_latches_and_charges_motion_only_after_arrival() {
        let mut arrived = 0.0f32;
        for (d, want) in [(1.0, 0.0), (0.2, 1.0), (0.5, 1.0)] {
            arrived = arrival(arrived, d, 0.25);
            assert_eq!(arrived, want, "d {d}");
        }
        assert_eq!(stop_at_goal_cost(5.0f32, 0.0, 1.0, 1.0, 0.05), 0.0);
        assert_eq!(stop_at_goal_cost(5.0f32, 1.0, 0.0, 0.0, 0.05), 0.0);
        let moving = stop_at_goal_cost(5.0f32, 1.0, -0.5, 1.5, 0.05);
        assert!((moving - 0.5).abs() < 1e-7, "{moving}");
        assert_eq!(until_arrived(3.0f32, 0.0), 3.0);
        assert_eq!(until_arrived(3.0f32, 1.0), 0.0);
    }

    #[test]
    fn lane_critics_equal_the_scalar_ones_bitwise() {
        use crate::planner::lanes::F;
        let v = F::<8>([-1.5, -0.3, -0.0, 0.0, 0.2, 0.7, 1.9, 2.0]);
        let w = F::<8>([-3.0, -1.0, 0.0, 0.5, 1.25, 2.0, 2.9, -0.1]);
        let d = F::<8>([0.1, 0.24, 0.25, 0.3, 0.59, 0.6, 0.61, 4.0]);
        let (sn, cs) = (F::<8>::splat(0.6), F::<8>::splat(0.8));
        let sp = F::<8>::splat;
        let arr = arrival(sp(0.0), d, sp(0.25));
        let got = [
            prefer_forward_cost(sp(5.0), v, sp(0.05)),
            twirling_cost(sp(0.3), w, sp(0.05)),
            goal_heading_cost(sp(2.0), d, sp(0.6), sn, cs, sp(1.0), sp(0.0), sp(0.05)),
            stop_at_goal_cost(sp(5.0), arr, v, w, sp(0.05)),
            until_arrived(d, arr),
        ];
        for l in 0..8 {
            let a = arrival(0.0f32, d.0[l], 0.25);
            let want = [
                prefer_forward_cost(5.0f32, v.0[l], 0.05),
                twirling_cost(0.3f32, w.0[l], 0.05),
                goal_heading_cost(2.0f32, d.0[l], 0.6, 0.6, 0.8, 1.0, 0.0, 0.05),
                stop_at_goal_cost(5.0f32, a, v.0[l], w.0[l], 0.05),
                until_arrived(d.0[l], a),
            ];
            for (g, w) in got.iter().zip(want) {
                assert_eq!(g.0[l].to_bits(), w.to_bits(), "lane {l}");
            }
        }
    }
}
