//! The global path: Dijkstra from the goal over the cost grid (8-connected, costmap_2d
//! costs), as Nav2's NavFn computes its navigation function. Every cell gets its cost-to-go
//! (metres, each weighted by `1 + w_terrain · c/252` as the MPPI's terrain term weighs
//! them) and the neighbour it continues through; the path from any start follows those
//! links. Lethal and inscribed cells are not entered; unknown cells are, at the cost of a
//! cell of `path_unknown_cost` (Nav2's `allow_unknown`), unless `path_allow_unknown` is off.
//!
//! One search serves every start: the field is computed once per map and goal, and the
//! MPPI's path critics read it at any rollout's pose ([`PathField`]). That is why this is
//! Dijkstra from the goal and not A* from the start (which would give one path only), and
//! why it is written here rather than taken from the `pathfinding` crate, whose
//! `dijkstra_all` keeps its result in a hash map with integer costs (a 400 × 400 grid would
//! be ~10× slower and need rounded costs).

use super::config::PlannerConfig;
use super::costmap::{CostMap, INSCRIBED, MAX_NON_OBSTACLE, UNKNOWN};
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// The largest map (cells) the planner searches a global path on: the search keeps 24
/// bytes a cell (96 MiB here) and takes about a second; larger maps plan without one.
pub const MAX_PATH_CELLS: usize = 1 << 22;

/// No link: the goal cell, or a cell from which the goal cannot be reached.
const NONE: u32 = u32::MAX;

/// The navigation function of one map and goal.
#[derive(Clone, Debug)]
pub struct GlobalPlanner {
    width: usize,
    height: usize,
    resolution: f32,
    origin: [f32; 2],
    goal_cell: usize,
    /// Cost-to-go per cell (m, terrain-weighted); +∞ where the goal cannot be reached.
    ctg: Vec<f32>,
    /// The neighbour each cell continues through towards the goal.
    next: Vec<u32>,
}

/// A heap entry, smallest cost first (ties by cell index, so the search is deterministic).
#[derive(PartialEq)]
struct Entry(f32, u32);
impl Eq for Entry {}
impl Ord for Entry {
    fn cmp(&self, o: &Self) -> Ordering {
        o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
    }
}
impl PartialOrd for Entry {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}

/// The cost per metre of entering a cell of cost `c` (None: not entered).
fn per_metre(c: u8, cfg: &PlannerConfig) -> Option<f32> {
    let c = match c {
        UNKNOWN if cfg.path_allow_unknown => cfg.path_unknown_cost,
        c if c >= INSCRIBED => return None,
        c => c,
    };
    Some(1.0 + cfg.w_terrain * c as f32 / MAX_NON_OBSTACLE as f32)
}

impl GlobalPlanner {
    /// Searches `map` from `goal` (which must be on the map). A goal in a lethal cell is
    /// still the search's source (the path ends next to it).
    pub fn new(map: &CostMap, goal: [f32; 2], cfg: &PlannerConfig) -> Option<GlobalPlanner> {
        let (w, h) = (map.width(), map.height());
        let (gx, gy) = map.world_to_cell(goal[0], goal[1])?;
        let goal_cell = gy * w + gx;
        let mut ctg = vec![f32::INFINITY; w * h];
        let mut next = vec![NONE; w * h];
        let res = map.resolution();
        let cells = map.data();
        let mut heap = BinaryHeap::new();
        ctg[goal_cell] = 0.0;
        heap.push(Entry(0.0, goal_cell as u32));
        const DIAG: f32 = std::f32::consts::SQRT_2;
        let steps: [(i32, i32, f32); 8] = [
            (1, 0, 1.0),
            (-1, 0, 1.0),
            (0, 1, 1.0),
            (0, -1, 1.0),
            (1, 1, DIAG),
            (1, -1, DIAG),
            (-1, 1, DIAG),
            (-1, -1, DIAG),
        ];
        while let Some(Entry(c, i)) = heap.pop() {
            let i = i as usize;
            if c > ctg[i] {
                continue;
            }
            let (ix, iy) = ((i % w) as i32, (i / w) as i32);
            // The cost of moving between i and a neighbour j is the mean of their per-metre
            // costs over the step; the search runs from the goal, so j's cost-to-go is this
            // plus i's.
            let Some(here) = per_metre(cells[i], cfg).or((i == goal_cell).then_some(1.0)) else {
                continue;
            };
            for &(dx, dy, len) in &steps {
                let (jx, jy) = (ix + dx, iy + dy);
                if jx < 0 || jy < 0 || jx >= w as i32 || jy >= h as i32 {
                    continue;
                }
                let j = jy as usize * w + jx as usize;
                let Some(there) = per_metre(cells[j], cfg) else {
                    continue;
                };
                let nc = c + 0.5 * (here + there) * len * res;
                if nc < ctg[j] {
                    ctg[j] = nc;
                    next[j] = i as u32;
                    heap.push(Entry(nc, j as u32));
                }
            }
        }
        Some(GlobalPlanner {
            width: w,
            height: h,
            resolution: res,
            origin: map.origin(),
            goal_cell,
            ctg,
            next,
        })
    }

    /// The cell index of (x, y), if on the map.
    fn cell(&self, x: f32, y: f32) -> Option<usize> {
        let fx = ((x - self.origin[0]) / self.resolution).floor();
        let fy = ((y - self.origin[1]) / self.resolution).floor();
        (fx >= 0.0 && fy >= 0.0 && fx < self.width as f32 && fy < self.height as f32)
            .then(|| fy as usize * self.width + fx as usize)
    }

    fn centre(&self, i: usize) -> [f32; 2] {
        [
            self.origin[0] + ((i % self.width) as f32 + 0.5) * self.resolution,
            self.origin[1] + ((i / self.width) as f32 + 0.5) * self.resolution,
        ]
    }

    /// The cost-to-go of the cell at (x, y) (m, terrain-weighted); None off the map or where
    /// the goal cannot be reached.
    pub fn cost_to_go(&self, x: f32, y: f32) -> Option<f32> {
        self.cell(x, y)
            .map(|i| self.ctg[i])
            .filter(|c| c.is_finite())
    }

    /// The path from (x, y) to the goal: cell centres, the start's cell first and the
    /// goal's last; None when the goal cannot be reached from there.
    pub fn path_from(&self, x: f32, y: f32) -> Option<Vec<[f32; 2]>> {
        let mut i = self.cell(x, y)?;
        if !self.ctg[i].is_finite() {
            return None;
        }
        let mut out = vec![self.centre(i)];
        while i != self.goal_cell {
            i = self.next[i] as usize;
            out.push(self.centre(i));
        }
        Some(out)
    }

    /// The per-cell field the path critics read (see [`PathField`]).
    pub fn field(&self) -> PathField {
        let (w, h) = (self.width, self.height);
        let finite_max = self
            .ctg
            .iter()
            .copied()
            .filter(|c| c.is_finite())
            .fold(0.0f32, f32::max);
        // Unreachable and off-map places cost more than any reachable one, by the map's
        // diagonal, so a rollout ending there is always worse.
        let cap = finite_max + (w as f32).hypot(h as f32) * self.resolution;
        let mut cells = vec![[cap, 0.0, 0.0, 0.0]; w * h];
        for (i, e) in cells.iter_mut().enumerate() {
            if !self.ctg[i].is_finite() {
                continue;
            }
            e[0] = self.ctg[i];
            let n = self.next[i];
            if n != NONE {
                let (a, b) = (self.centre(i), self.centre(n as usize));
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                let len = dx.hypot(dy);
                e[1] = dx / len;
                e[2] = dy / len;
            }
        }
        PathField { cells, cap }
    }
}

/// What the path critics read per cell (row-major as the map): `[cost-to-go (m), the unit
/// direction (x, y) the global path continues in, 0]`; unreachable cells hold `[cap, 0, 0,
/// 0]`, and off the map the rollout uses `cap` too.
#[derive(Clone, Debug, PartialEq)]
pub struct PathField {
    /// Per cell.
    pub cells: Vec<[f32; 4]>,
    /// The cost-to-go of unreachable and off-map places.
    pub cap: f32,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::costmap::LETHAL;

    fn cfg() -> PlannerConfig {
        PlannerConfig::default()
    }

    #[test]
    fn free_grid_cost_to_go_is_the_octile_distance() {
        let map = CostMap::new(40, 30, 0.1, [0.0, 0.0]).unwrap();
        let g = GlobalPlanner::new(&map, [0.55, 0.55], &cfg()).unwrap();
        // 10 cells in x and 5 in y: 5 diagonal + 5 straight steps of 0.1 m.
        let c = g.cost_to_go(1.55, 1.05).unwrap();
        let want = 5.0 * 0.1 * std::f32::consts::SQRT_2 + 5.0 * 0.1;
        assert!((c - want).abs() < 1e-5, "{c} vs {want}");
        let p = g.path_from(1.55, 1.05).unwrap();
        assert_eq!(p.len(), 11);
        assert!((p[0][0] - 1.55).abs() < 1e-5 && (p[10][0] - 0.55).abs() < 1e-5);
    }

    #[test]
    fn the_path_goes_round_a_wall_through_its_gap_and_never_through_lethal() {
        let mut map = CostMap::new(50, 50, 0.1, [0.0, 0.0]).unwrap();
        // A wall at x = 2.5 m with a gap at y ∈ [4.0, 4.5).
        for iy in 0..50 {
            if !(40..45).contains(&iy) {
                map.set(25, iy, LETHAL);
            }
        }
        let g = GlobalPlanner::new(&map, [4.5, 0.5], &cfg()).unwrap();
        let p = g.path_from(0.5, 0.5).unwrap();
        assert!(p.iter().all(|q| map.cost_at(q[0], q[1]) == 0));
        assert!(p.iter().any(|q| q[1] > 4.0), "through the gap");
        // Longer than the straight line by the detour to the gap and back.
        let c = g.cost_to_go(0.5, 0.5).unwrap();
        assert!(c > 2.0 * 4.0 && c < 2.0 * 4.0 + 4.0 + 0.5, "{c}");
        let f = g.field();
        assert_eq!(f.cells[25][0], f.cap);
    }

    #[test]
    fn unknown_cells_are_crossed_at_their_cost_or_not_at_all() {
        let mut map = CostMap::new(30, 10, 0.1, [0.0, 0.0]).unwrap();
        for iy in 0..10 {
            map.set(15, iy, UNKNOWN);
        }
        let allow = GlobalPlanner::new(&map, [2.5, 0.5], &cfg()).unwrap();
        let c = allow.cost_to_go(0.5, 0.5).unwrap();
        // 2 m, of which one 0.1-m step in and one out of the unknown column at its cost.
        let k = 1.0 + cfg().w_terrain * cfg().path_unknown_cost as f32 / 252.0;
        assert!((c - (1.8 + 0.1 * (1.0 + k))).abs() < 1e-4, "{c}");
        let strict = PlannerConfig {
            path_allow_unknown: false,
            ..cfg()
        };
        let none = GlobalPlanner::new(&map, [2.5, 0.5], &strict).unwrap();
        assert_eq!(none.cost_to_go(0.5, 0.5), None);
        assert_eq!(none.path_from(0.5, 0.5), None);
    }
}
