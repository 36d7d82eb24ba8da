//! The camera's blind zone: a camera that looks forward and down never sees the ground
//! under the robot and just ahead of it, so a map made from its frames has unknown (255)
//! cells exactly where the robot stands — and a planner that charges unknown cells sees
//! the robot boxed in. The rule here: unknown cells within [`PlannerConfig::blind_radius`]
//! of the pose (the footprint), or in the strip from the pose to
//! [`PlannerConfig::blind_ahead`] ahead and `blind_radius` to either side (the near field
//! below the camera's view), are planned on as free. Cells the robot has stood on stay
//! free until the map is replaced; known cells (free, terrain, lethal) are never changed.
//! The fused map of the robot node fills these cells from earlier frames; this rule is for
//! a single frame or a map that has not caught up.

use super::config::PlannerConfig;
use super::costmap::{CostMap, FREE, UNKNOWN};
use super::dynamics::State;

/// Marks the blind zone's unknown cells around `state` free; returns how many changed.
pub fn clear(map: &mut CostMap, state: State, cfg: &PlannerConfig) -> usize {
    let (r, ahead) = (cfg.blind_radius, cfg.blind_ahead);
    if r <= 0.0 {
        return 0;
    }
    let reach = r.max(ahead.hypot(r));
    let res = map.resolution();
    let [ox, oy] = map.origin();
    let (c, s) = (state.theta.cos(), state.theta.sin());
    let ix0 = ((state.x - reach - ox) / res).floor().max(0.0) as usize;
    let iy0 = ((state.y - reach - oy) / res).floor().max(0.0) as usize;
    let ix1 = (((state.x + reach - ox) / res).ceil().max(0.0) as usize).min(map.width());
    let iy1 = (((state.y + reach - oy) / res).ceil().max(0.0) as usize).min(map.height());
    let mut changed = 0;
    for iy in iy0..iy1 {
        for ix in ix0..ix1 {
            if map.get(ix, iy) != UNKNOWN {
                continue;
            }
            let (cx, cy) = map.cell_center(ix, iy);
            let (dx, dy) = (cx - state.x, cy - state.y);
            let fwd = dx * c + dy * s;
            let lat = -dx * s + dy * c;
            let under = dx.hypot(dy) <= r;
            let near_field = (0.0..=ahead).contains(&fwd) && lat.abs() <= r;
            if under || near_field {
                map.set(ix, iy, FREE);
                changed += 1;
            }
        }
    }
    changed
}

/// The length of the unknown run straight ahead of `state` (m, at most `max`): the
/// distance to the first known cell along the heading, or `max` when none is that near.
/// On a single camera frame's grid this is the near field below the camera's view, what
/// `navigate` gives as [`PlannerConfig::blind_ahead`]; 0 when the robot's own cell is known
/// and the cell ahead too.
pub fn unknown_ahead(map: &CostMap, state: State, max: f32) -> f32 {
    let step = map.resolution() * 0.5;
    let (c, s) = (state.theta.cos(), state.theta.sin());
    let mut d = 0.0f32;
    while d < max {
        let (x, y) = (state.x + d * c, state.y + d * s);
        if !map.contains(x, y) || map.cost_at(x, y) != UNKNOWN {
            return d;
        }
        d += step;
    }
    max
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::costmap::LETHAL;

    #[test]
    fn unknown_cells_under_and_ahead_of_the_robot_become_free_and_nothing_else_changes() {
        let mut map = CostMap::filled(100, 60, 0.05, [-1.0, -1.5], UNKNOWN).unwrap();
        map.set(22, 30, LETHAL); // (0.125, 0.025): under the robot, known: kept
        let cfg = PlannerConfig {
            blind_radius: 0.3,
            blind_ahead: 1.0,
            ..PlannerConfig::default()
        };
        let pose = State {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        };
        let n = clear(&mut map, pose, &cfg);
        assert!(n > 0);
        assert_eq!(map.cost_at(0.125, 0.025), LETHAL);
        assert_eq!(map.cost_at(0.0, 0.0), FREE);
        assert_eq!(map.cost_at(-0.2, 0.1), FREE); // behind, within the footprint
        assert_eq!(map.cost_at(0.9, 0.25), FREE); // the near-field strip
        assert_eq!(map.cost_at(0.9, 0.4), UNKNOWN); // beside it
        assert_eq!(map.cost_at(1.2, 0.0), UNKNOWN); // beyond it
        assert_eq!(map.cost_at(-0.5, 0.0), UNKNOWN); // behind the footprint
                                                     // Facing +y, the strip turns with the robot; the cells already freed stay free.
        let n2 = clear(
            &mut map,
            State {
                theta: std::f32::consts::FRAC_PI_2,
                ..pose
            },
            &cfg,
        );
        assert!(n2 > 0);
        assert_eq!(map.cost_at(0.0, 0.9), FREE);
        assert_eq!(map.cost_at(0.9, 0.25), FREE);
        assert_eq!(clear(&mut map, pose, &cfg), 0, "nothing left to clear");
        let off = PlannerConfig {
            blind_radius: 0.0,
            ..cfg
        };
        let mut fresh = CostMap::filled(10, 10, 0.1, [-0.5, -0.5], UNKNOWN).unwrap();
        assert_eq!(clear(&mut fresh, pose, &off), 0);
    }

    #[test]
    fn the_unknown_run_ahead_ends_at_the_first_seen_cell() {
        let mut map = CostMap::filled(100, 20, 0.05, [-1.0, -0.5], UNKNOWN).unwrap();
        map.fill_rect(1.2, -0.5, 4.0, 0.5, 10); // seen from 1.2 m on
        let pose = State {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        };
        let d = unknown_ahead(&map, pose, 3.0);
        assert!((d - 1.2).abs() <= 0.03, "{d}");
        assert_eq!(unknown_ahead(&map, pose, 0.5), 0.5);
        let behind = State {
            theta: std::f32::consts::PI,
            ..pose
        };
        // Backwards the run reaches the map's edge at x = −1.
        assert!((unknown_ahead(&map, behind, 3.0) - 1.0).abs() <= 0.03);
    }
}
