//! A rolling terrain map in the odometry frame: what the camera saw, fused over frames.
//!
//! A square grid of `size_m` metres at `resolution` m a cell, centred on the robot; as the
//! robot moves the window follows it in whole cells and the cells that leave it are dropped
//! (a circular buffer, as grid_map's: memory is allocated once and never grows). Each frame's
//! ground projection ([`FrameEvidence`], from [`pipeline::process_frame`]'s result) is fused
//! with the frame's pose in the odometry frame: every map cell whose centre falls on a
//! classified cell of the frame's grid takes that segment's evidence.
//!
//! Per cell: the class evidence is a decayed sum of log-probabilities (`L_k ← d·L_k +
//! ln max(p_k, p_min)`: naive-Bayes fusion of the frames, with the decay `d` bounding the
//! evidence at `1 / (1 − d)` frames' worth so the map can change when the terrain does);
//! μ̂, μ_lo, the OOD score and the outlier flag are averages with the same decayed weights;
//! and an observation count and the stamp of the last observation (its age). The label is the
//! argmax of `L`. Cost comes from the label through the run's [`CostRules`] (class cost, OOD
//! outliers at the outlier cost), [`UNKNOWN`] where the map has never seen the ground.
//!
//! [`pipeline::process_frame`]: super::pipeline::process_frame

use super::ground::UNSEEN;
use super::layers::GroundLayers;
use super::pipeline::FrameResult;
use super::segments::NONE;
use super::CostRules;
use crate::error::{Error, Result};
use crate::planner::costmap::{CostMap, UNKNOWN};

/// Options of a [`TerrainMap`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TerrainMapOptions {
    /// Side of the square window (m).
    pub size_m: f32,
    /// Metres a cell.
    pub resolution: f32,
    /// Weight kept by the old evidence of a cell each time the cell is observed again
    /// (0 < d ≤ 1; 1: never forget).
    pub decay: f32,
    /// Floor of a probability before its logarithm (one confident frame cannot veto).
    pub min_probability: f32,
}

impl Default for TerrainMapOptions {
    fn default() -> Self {
        TerrainMapOptions {
            size_m: 40.0,
            resolution: 0.1,
            decay: 0.9,
            min_probability: 1e-3,
        }
    }
}

/// A planar pose in the odometry frame: position (m) and heading (rad).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    /// x (m).
    pub x: f64,
    /// y (m).
    pub y: f64,
    /// Heading about +z (rad).
    pub yaw: f64,
}

/// What the network said about one segment of a frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SegmentEvidence {
    /// Class probabilities.
    pub probabilities: Vec<f32>,
    /// μ (NaN: none).
    pub friction: f32,
    /// μ_lo (NaN: none).
    pub friction_lo: f32,
    /// OOD score (NaN: none).
    pub ood: f32,
    /// Flagged as an OOD outlier.
    pub outlier: bool,
}

/// One frame's ground evidence on the frame's own grid (the robot frame at capture).
#[derive(Clone, Debug)]
pub struct FrameEvidence {
    width: usize,
    height: usize,
    resolution: f32,
    origin: [f32; 2],
    /// Per cell of the grid (row-major from the origin cell): index into `segments`, or
    /// [`FrameEvidence::NO_SEGMENT`].
    cells: Vec<u32>,
    segments: Vec<SegmentEvidence>,
    classes: usize,
}

impl FrameEvidence {
    /// A cell with no classified segment.
    pub const NO_SEGMENT: u32 = u32::MAX;

    /// Evidence on the geometry of `grid` (its costs are not read): `cells[c]` indexes
    /// `segments` or is [`Self::NO_SEGMENT`]. Every segment must give `classes` finite
    /// probabilities.
    pub fn new(
        grid: &CostMap,
        cells: Vec<u32>,
        segments: Vec<SegmentEvidence>,
        classes: usize,
    ) -> Result<FrameEvidence> {
        let n = grid.width() * grid.height();
        if cells.len() != n {
            return Err(Error::Input(format!(
                "frame evidence: {} cells for a {}×{} grid",
                cells.len(),
                grid.width(),
                grid.height()
            )));
        }
        if let Some(&c) = cells
            .iter()
            .find(|&&c| c != Self::NO_SEGMENT && c as usize >= segments.len())
        {
            return Err(Error::Input(format!(
                "frame evidence: cell names segment {c} of {}",
                segments.len()
            )));
        }
        if let Some(s) = segments.iter().find(|s| {
            s.probabilities.len() != classes || s.probabilities.iter().any(|p| !p.is_finite())
        }) {
            return Err(Error::Input(format!(
                "frame evidence: a segment has {} probabilities (finite: {}), the map {classes} classes",
                s.probabilities.len(),
                s.probabilities.iter().all(|p| p.is_finite())
            )));
        }
        Ok(FrameEvidence {
            width: grid.width(),
            height: grid.height(),
            resolution: grid.resolution(),
            origin: grid.origin(),
            cells,
            segments,
            classes,
        })
    }

    /// The evidence of a processed frame: each cell of its ground grid takes the segment of
    /// the pixel that sees it, when the segment was classified with class probabilities.
    pub fn from_frame(frame: &FrameResult) -> Result<FrameEvidence> {
        let maps = &frame.maps;
        let classes = maps.labels.as_ref().map_or(0, Vec::len);
        if classes == 0 {
            return Err(Error::Input(
                "the weights have no terrain head: a terrain map needs class probabilities".into(),
            ));
        }
        let mut index = vec![Self::NO_SEGMENT; maps.segments.len()];
        let mut segments = Vec::new();
        for s in &maps.segments {
            if let (true, Some(p)) = (s.classified(), s.probabilities.as_ref()) {
                if p.len() == classes && p.iter().all(|v| v.is_finite()) {
                    index[s.id] = segments.len() as u32;
                    segments.push(SegmentEvidence {
                        probabilities: p.clone(),
                        friction: s.friction.unwrap_or(f32::NAN),
                        friction_lo: s.friction_lo.unwrap_or(f32::NAN),
                        ood: s.ood.unwrap_or(f32::NAN),
                        outlier: s.outlier,
                    });
                }
            }
        }
        let w = maps.segmentation.width();
        let cells = frame
            .lookup
            .pixel
            .iter()
            .map(|&p| {
                if p == UNSEEN {
                    return Self::NO_SEGMENT;
                }
                let p = p as usize;
                let id = maps.segmentation.id(p % w, p / w);
                if id == NONE {
                    Self::NO_SEGMENT
                } else {
                    index[id as usize]
                }
            })
            .collect();
        FrameEvidence::new(&frame.lookup.grid, cells, segments, classes)
    }

    /// Cells of the frame's grid with a classified segment.
    pub fn classified_cells(&self) -> usize {
        self.cells
            .iter()
            .filter(|&&c| c != Self::NO_SEGMENT)
            .count()
    }

    /// The segment seen at robot-frame point (x, y), if any.
    fn at(&self, x: f64, y: f64) -> Option<&SegmentEvidence> {
        let fx = ((x - self.origin[0] as f64) / self.resolution as f64).floor();
        let fy = ((y - self.origin[1] as f64) / self.resolution as f64).floor();
        if fx < 0.0 || fy < 0.0 || fx >= self.width as f64 || fy >= self.height as f64 {
            return None;
        }
        let c = self.cells[fy as usize * self.width + fx as usize];
        (c != Self::NO_SEGMENT).then(|| &self.segments[c as usize])
    }
}

/// The rolling fused map (see the module docs).
#[derive(Clone, Debug)]
pub struct TerrainMap {
    opts: TerrainMapOptions,
    classes: usize,
    width: usize,
    height: usize,
    /// Global cell index (`floor(x / resolution)`) of the window's cell (0, 0).
    origin_cell: [i64; 2],
    /// Decayed summed log-probabilities, `classes` per slot.
    logp: Vec<f32>,
    /// Decayed observation weight.
    weight: Vec<f32>,
    /// Decayed sums of μ, μ_lo, OOD score and their weights, and of the outlier flag.
    mu: Vec<[f32; 2]>,
    mu_lo: Vec<[f32; 2]>,
    ood: Vec<[f32; 2]>,
    outlier: Vec<f32>,
    /// Observations of the cell since it entered the window.
    count: Vec<u32>,
    /// Stamp (ns) of the last observation.
    last: Vec<i64>,
    updates: u64,
}

/// Largest window side in cells (memory: ~ (4·classes + 36) bytes a cell).
pub const MAX_SIDE_CELLS: usize = 8192;

impl TerrainMap {
    /// An empty map of `classes` classes centred on the origin.
    pub fn new(opts: TerrainMapOptions, classes: usize) -> Result<TerrainMap> {
        let o = &opts;
        if !(o.resolution.is_finite() && o.resolution > 0.0 && o.size_m.is_finite()) {
            return Err(Error::Input(format!(
                "terrain map: size {} m and resolution {} m must be finite, resolution > 0",
                o.size_m, o.resolution
            )));
        }
        let side = (o.size_m / o.resolution).round();
        if !(1.0..=MAX_SIDE_CELLS as f32).contains(&side) {
            return Err(Error::Input(format!(
                "terrain map: {} m at {} m a cell is {side} cells a side (1..={MAX_SIDE_CELLS})",
                o.size_m, o.resolution
            )));
        }
        if !(o.decay > 0.0 && o.decay <= 1.0) {
            return Err(Error::Input(format!(
                "terrain map: decay {} must be in (0, 1]",
                o.decay
            )));
        }
        if !(o.min_probability > 0.0 && o.min_probability < 1.0) {
            return Err(Error::Input(format!(
                "terrain map: min probability {} must be in (0, 1)",
                o.min_probability
            )));
        }
        if classes == 0 || classes > 254 {
            return Err(Error::Input(format!(
                "terrain map: {classes} classes (1..=254)"
            )));
        }
        let side = side as usize;
        let n = side * side;
        let mut m = TerrainMap {
            opts,
            classes,
            width: side,
            height: side,
            origin_cell: [-(side as i64 / 2), -(side as i64 / 2)],
            logp: vec![0.0; n * classes],
            weight: vec![0.0; n],
            mu: vec![[0.0; 2]; n],
            mu_lo: vec![[0.0; 2]; n],
            ood: vec![[0.0; 2]; n],
            outlier: vec![0.0; n],
            count: vec![0; n],
            last: vec![i64::MIN; n],
            updates: 0,
        };
        m.clear_all();
        Ok(m)
    }

    /// Cells along x.
    pub fn width(&self) -> usize {
        self.width
    }
    /// Cells along y.
    pub fn height(&self) -> usize {
        self.height
    }
    /// Metres a cell.
    pub fn resolution(&self) -> f32 {
        self.opts.resolution
    }
    /// Classes.
    pub fn classes(&self) -> usize {
        self.classes
    }
    /// Frames fused so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }
    /// The odometry-frame position of the window's lower-left corner (cell (0, 0)).
    pub fn origin(&self) -> [f64; 2] {
        let r = self.opts.resolution as f64;
        [
            self.origin_cell[0] as f64 * r,
            self.origin_cell[1] as f64 * r,
        ]
    }

    /// Bytes the map's cell arrays hold (capacity): fixed at construction.
    pub fn allocated_bytes(&self) -> usize {
        use std::mem::size_of;
        self.logp.capacity() * size_of::<f32>()
            + self.weight.capacity() * size_of::<f32>()
            + (self.mu.capacity() + self.mu_lo.capacity() + self.ood.capacity())
                * size_of::<[f32; 2]>()
            + self.outlier.capacity() * size_of::<f32>()
            + self.count.capacity() * size_of::<u32>()
            + self.last.capacity() * size_of::<i64>()
    }

    /// Storage slot of window cell (ix, iy).
    fn slot(&self, ix: usize, iy: usize) -> usize {
        let sx = (self.origin_cell[0] + ix as i64).rem_euclid(self.width as i64) as usize;
        let sy = (self.origin_cell[1] + iy as i64).rem_euclid(self.height as i64) as usize;
        sy * self.width + sx
    }

    fn clear_slot(&mut self, s: usize) {
        let k = self.classes;
        self.logp[s * k..(s + 1) * k].fill(0.0);
        self.weight[s] = 0.0;
        self.mu[s] = [0.0; 2];
        self.mu_lo[s] = [0.0; 2];
        self.ood[s] = [0.0; 2];
        self.outlier[s] = 0.0;
        self.count[s] = 0;
        self.last[s] = i64::MIN;
    }

    fn clear_all(&mut self) {
        for s in 0..self.width * self.height {
            self.clear_slot(s);
        }
    }

    /// Moves the window so that odometry point (x, y) is in its centre cell; cells that
    /// leave the window are dropped (their slots are cleared for the cells entering).
    pub fn recentre(&mut self, x: f64, y: f64) {
        let r = self.opts.resolution as f64;
        let want = [
            (x / r).floor() as i64 - self.width as i64 / 2,
            (y / r).floor() as i64 - self.height as i64 / 2,
        ];
        let d = [want[0] - self.origin_cell[0], want[1] - self.origin_cell[1]];
        let (w, h) = (self.width as i64, self.height as i64);
        if d == [0, 0] {
            return;
        }
        if d[0].abs() >= w || d[1].abs() >= h {
            self.clear_all();
        } else {
            // The columns (rows) leaving share their slots with those entering.
            let old = self.origin_cell;
            let leaving = |o: i64, d: i64, n: i64| {
                if d > 0 {
                    o..o + d
                } else {
                    o + n + d..o + n
                }
            };
            for gx in leaving(old[0], d[0], w) {
                let sx = gx.rem_euclid(w) as usize;
                for sy in 0..self.height {
                    self.clear_slot(sy * self.width + sx);
                }
            }
            for gy in leaving(old[1], d[1], h) {
                let sy = gy.rem_euclid(h) as usize;
                for sx in 0..self.width {
                    self.clear_slot(sy * self.width + sx);
                }
            }
        }
        self.origin_cell = want;
    }

    /// Fuses one frame seen from `pose` (the pose in the odometry frame of the robot frame
    /// the evidence's grid is in) at `stamp` (ns), after recentring the window on the pose.
    /// Returns the map cells that took an observation.
    pub fn update(&mut self, ev: &FrameEvidence, pose: Pose2, stamp: i64) -> Result<usize> {
        if ev.classes != self.classes {
            return Err(Error::Input(format!(
                "frame evidence has {} classes, the terrain map {}",
                ev.classes, self.classes
            )));
        }
        if !(pose.x.is_finite() && pose.y.is_finite() && pose.yaw.is_finite()) {
            return Err(Error::Input(format!("pose {pose:?} is not finite")));
        }
        self.recentre(pose.x, pose.y);
        self.updates += 1;
        let (s, c) = pose.yaw.sin_cos();
        // The frame grid's footprint in the odometry frame, as window cells.
        let (fx0, fy0) = (ev.origin[0] as f64, ev.origin[1] as f64);
        let (fx1, fy1) = (
            fx0 + ev.width as f64 * ev.resolution as f64,
            fy0 + ev.height as f64 * ev.resolution as f64,
        );
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for (x, y) in [(fx0, fy0), (fx1, fy0), (fx0, fy1), (fx1, fy1)] {
            let p = [pose.x + c * x - s * y, pose.y + s * x + c * y];
            for i in 0..2 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let r = self.opts.resolution as f64;
        let org = self.origin();
        let cells = |v: f64, o: f64, n: usize| (((v - o) / r).floor().max(0.0) as usize).min(n);
        let (ix0, ix1) = (
            cells(lo[0], org[0], self.width),
            cells(hi[0], org[0], self.width - 1) + 1,
        );
        let (iy0, iy1) = (
            cells(lo[1], org[1], self.height),
            cells(hi[1], org[1], self.height - 1) + 1,
        );
        let d = self.opts.decay;
        let ln_min = self.opts.min_probability.ln();
        let k = self.classes;
        let mut fused = 0;
        for iy in iy0..iy1.min(self.height) {
            for ix in ix0..ix1.min(self.width) {
                let wx = org[0] + (ix as f64 + 0.5) * r - pose.x;
                let wy = org[1] + (iy as f64 + 0.5) * r - pose.y;
                // into the robot frame
                let Some(e) = ev.at(c * wx + s * wy, -s * wx + c * wy) else {
                    continue;
                };
                let sl = self.slot(ix, iy);
                for (l, &p) in self.logp[sl * k..(sl + 1) * k]
                    .iter_mut()
                    .zip(&e.probabilities)
                {
                    *l = d * *l + p.max(0.0).ln().max(ln_min);
                }
                self.weight[sl] = d * self.weight[sl] + 1.0;
                for (acc, v) in [
                    (&mut self.mu[sl], e.friction),
                    (&mut self.mu_lo[sl], e.friction_lo),
                    (&mut self.ood[sl], e.ood),
                ] {
                    acc[0] *= d;
                    acc[1] *= d;
                    if v.is_finite() {
                        acc[0] += v;
                        acc[1] += 1.0;
                    }
                }
                self.outlier[sl] = d * self.outlier[sl] + f32::from(u8::from(e.outlier));
                self.count[sl] = self.count[sl].saturating_add(1);
                self.last[sl] = stamp;
                fused += 1;
            }
        }
        Ok(fused)
    }

    /// The window cell containing odometry point (x, y).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let r = self.opts.resolution as f64;
        let o = self.origin();
        let (fx, fy) = (((x - o[0]) / r).floor(), ((y - o[1]) / r).floor());
        (fx >= 0.0 && fy >= 0.0 && fx < self.width as f64 && fy < self.height as f64)
            .then_some((fx as usize, fy as usize))
    }

    /// Odometry position of the centre of window cell (ix, iy).
    pub fn cell_center(&self, ix: usize, iy: usize) -> [f64; 2] {
        let r = self.opts.resolution as f64;
        let o = self.origin();
        [o[0] + (ix as f64 + 0.5) * r, o[1] + (iy as f64 + 0.5) * r]
    }

    /// Observations of window cell (ix, iy).
    pub fn count(&self, ix: usize, iy: usize) -> u32 {
        self.count[self.slot(ix, iy)]
    }

    /// The fused class of window cell (ix, iy): the argmax of its evidence; `None` where
    /// never observed.
    pub fn label(&self, ix: usize, iy: usize) -> Option<usize> {
        let s = self.slot(ix, iy);
        if self.count[s] == 0 {
            return None;
        }
        let k = self.classes;
        let l = &self.logp[s * k..(s + 1) * k];
        (0..k).max_by(|&a, &b| l[a].total_cmp(&l[b]).then(b.cmp(&a)))
    }

    /// The fused class probabilities of window cell (ix, iy) (the softmax of its evidence).
    pub fn probabilities(&self, ix: usize, iy: usize) -> Option<Vec<f32>> {
        let s = self.slot(ix, iy);
        if self.count[s] == 0 {
            return None;
        }
        let k = self.classes;
        let l = &self.logp[s * k..(s + 1) * k];
        let m = l.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
        let e: Vec<f32> = l.iter().map(|v| (v - m).exp()).collect();
        let z: f32 = e.iter().sum();
        Some(e.into_iter().map(|v| v / z).collect())
    }

    /// Whether window cell (ix, iy) is, on the decayed average, an OOD outlier.
    pub fn is_outlier(&self, ix: usize, iy: usize) -> bool {
        let s = self.slot(ix, iy);
        self.count[s] > 0 && self.outlier[s] > 0.5 * self.weight[s]
    }

    /// Window cells observed at least once with a label.
    pub fn labelled_cells(&self) -> usize {
        self.count.iter().filter(|&&c| c > 0).count()
    }

    fn avg(a: [f32; 2]) -> f32 {
        if a[1] > 0.0 {
            a[0] / a[1]
        } else {
            f32::NAN
        }
    }

    /// The cost map of the window (odometry frame; its origin is [`TerrainMap::origin`]):
    /// each observed cell costs what `rules` give its fused label (the outlier cost for OOD
    /// outliers), [`UNKNOWN`] where never observed.
    pub fn cost_map(&self, rules: &CostRules) -> Result<CostMap> {
        let o = self.origin();
        let mut m = CostMap::filled(
            self.width,
            self.height,
            self.opts.resolution,
            [o[0] as f32, o[1] as f32],
            UNKNOWN,
        )?;
        for iy in 0..self.height {
            for ix in 0..self.width {
                if let Some(l) = self.label(ix, iy) {
                    m.set(ix, iy, rules.cost_of(Some(l), self.is_outlier(ix, iy)));
                }
            }
        }
        Ok(m)
    }

    /// Every layer of the window (cost as [`TerrainMap::cost_map`]; label, μ̂, μ_lo, OOD
    /// score; NaN where never observed), in [`GroundLayers`]' layout; `points` carries the
    /// observation count.
    pub fn layers(&self, rules: &CostRules) -> Result<GroundLayers> {
        let cost = self.cost_map(rules)?;
        let n = self.width * self.height;
        let mut g = GroundLayers {
            cost,
            label: vec![f32::NAN; n],
            friction: vec![f32::NAN; n],
            friction_lo: vec![f32::NAN; n],
            ood: vec![f32::NAN; n],
            points: vec![0; n],
        };
        for iy in 0..self.height {
            for ix in 0..self.width {
                let (c, s) = (iy * self.width + ix, self.slot(ix, iy));
                if self.count[s] == 0 {
                    continue;
                }
                g.label[c] = self.label(ix, iy).map_or(f32::NAN, |l| l as f32);
                g.friction[c] = Self::avg(self.mu[s]);
                g.friction_lo[c] = Self::avg(self.mu_lo[s]);
                g.ood[c] = Self::avg(self.ood[s]);
                g.points[c] = self.count[s];
            }
        }
        Ok(g)
    }

    /// Seconds since each window cell was last observed at `now` (ns), row-major from the
    /// window's origin cell; NaN where never observed.
    pub fn age_s(&self, now: i64) -> Vec<f32> {
        let mut out = vec![f32::NAN; self.width * self.height];
        for iy in 0..self.height {
            for ix in 0..self.width {
                let t = self.last[self.slot(ix, iy)];
                if t != i64::MIN {
                    out[iy * self.width + ix] = (now.saturating_sub(t)) as f32 * 1e-9;
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 2 m × 2 m robot-frame grid ahead of the robot (x ∈ [1, 3], y ∈ [−1, 1]) at 0.1 m:
    /// class 0 on the left half (y > 0), class 1 on the right.
    fn halves(p: f32) -> FrameEvidence {
        let grid = CostMap::new(20, 20, 0.1, [1.0, -1.0]).unwrap();
        let cells = (0..400).map(|c| u32::from(c / 20 < 10)).collect();
        let seg = |k: usize| SegmentEvidence {
            probabilities: (0..3)
                .map(|i| if i == k { p } else { (1.0 - p) / 2.0 })
                .collect(),
            friction: 0.5 + k as f32 * 0.1,
            friction_lo: 0.4,
            ood: 1.0,
            outlier: false,
        };
        FrameEvidence::new(&grid, cells, vec![seg(0), seg(1)], 3).unwrap()
    }

    fn opts() -> TerrainMapOptions {
        TerrainMapOptions {
            size_m: 10.0,
            ..TerrainMapOptions::default()
        }
    }

    #[test]
    fn a_frame_lands_where_the_pose_puts_it() {
        let mut m = TerrainMap::new(opts(), 3).unwrap();
        // robot at (2, 1) facing +y: robot-frame x ahead is odom +y, robot-left is odom −x
        let n = m
            .update(
                &halves(0.8),
                Pose2 {
                    x: 2.0,
                    y: 1.0,
                    yaw: std::f64::consts::FRAC_PI_2,
                },
                5,
            )
            .unwrap();
        assert_eq!(n, 400);
        assert_eq!(m.labelled_cells(), 400);
        let at = |x: f64, y: f64| {
            let (ix, iy) = m.cell_of(x, y).unwrap();
            m.label(ix, iy)
        };
        assert_eq!(at(1.5, 3.0), Some(0)); // odom −x of the robot: its left
        assert_eq!(at(2.5, 3.0), Some(1));
        assert_eq!(at(2.5, 0.5), None); // behind the robot
        let (ix, iy) = m.cell_of(2.55, 2.05).unwrap();
        let l = m
            .layers(&CostRules {
                class_costs: vec![0, 100, 200],
                unclassified: UNKNOWN,
                outlier: Some(UNKNOWN),
            })
            .unwrap();
        let c = iy * m.width() + ix;
        assert_eq!((l.label[c], l.cost.get(ix, iy), l.points[c]), (1.0, 100, 1));
        assert!((l.friction[c] - 0.6).abs() < 1e-6);
        assert!(l.label[0].is_nan() && l.cost.get(0, 0) == UNKNOWN);
        assert_eq!(m.age_s(2_000_000_005)[c], 2.0);
    }

    #[test]
    fn recentring_drops_what_leaves_and_keeps_the_memory() {
        let mut m = TerrainMap::new(opts(), 3).unwrap();
        let bytes = m.allocated_bytes();
        m.update(&halves(0.8), Pose2::default(), 0).unwrap();
        assert_eq!(m.labelled_cells(), 400);
        // 3 m further along +x the footprint x ∈ [1, 3] is 2 m behind the robot: still in
        // the 10 m window (x ≥ −2)
        m.recentre(3.0, 0.0);
        assert_eq!(m.labelled_cells(), 400);
        let (ix, iy) = m.cell_of(2.05, 0.5).unwrap();
        assert_eq!(m.label(ix, iy), Some(0));
        // at x = 7.45 the window starts at x = 2.4: the cells x < 2.4 are dropped
        m.recentre(7.45, 0.0);
        assert_eq!(m.labelled_cells(), 6 * 20);
        assert!(m.cell_of(2.05, 0.5).is_none());
        // coming back finds nothing there: dropped means forgotten
        m.recentre(0.0, 0.0);
        assert_eq!(m.labelled_cells(), 6 * 20);
        m.recentre(100.0, -50.0);
        assert_eq!(m.labelled_cells(), 0);
        assert_eq!(m.allocated_bytes(), bytes);
    }

    #[test]
    fn evidence_accumulates_and_decays_so_the_map_can_change() {
        let mut m = TerrainMap::new(opts(), 3).unwrap();
        let a = halves(0.6);
        // the same cells seen as the other half: swap the segments
        let b = FrameEvidence {
            segments: vec![a.segments[1].clone(), a.segments[0].clone()],
            ..a.clone()
        };
        for t in 0..5 {
            m.update(&a, Pose2::default(), t).unwrap();
        }
        let (ix, iy) = m.cell_of(2.0, 0.5).unwrap();
        assert_eq!(m.label(ix, iy), Some(0));
        let p = m.probabilities(ix, iy).unwrap();
        assert!(p[0] > 0.9, "5 frames at 0.6 fuse to {p:?}");
        // a few contrary frames flip it, as the decay forgets the old ones
        let mut flips = 0;
        for t in 5..20 {
            m.update(&b, Pose2::default(), t).unwrap();
            flips += 1;
            if m.label(ix, iy) == Some(1) {
                break;
            }
        }
        // L₀ − L₁ after 5 frames is 4.1 · ln 3; each contrary frame scales it by d and
        // subtracts ln 3: 4 frames at d = 0.9 (without decay, 6)
        assert_eq!(flips, 4, "it took {flips} frames");
        assert_eq!(m.count(ix, iy), 9);
        assert_eq!(m.labelled_cells(), 400, "no cell is counted twice");
    }

    #[test]
    fn outliers_cost_the_outlier_cost_and_options_are_checked() {
        let mut m = TerrainMap::new(opts(), 3).unwrap();
        let mut e = halves(0.9);
        e.segments[0].outlier = true;
        m.update(&e, Pose2::default(), 0).unwrap();
        let rules = CostRules {
            class_costs: vec![10, 20, 30],
            unclassified: UNKNOWN,
            outlier: Some(254),
        };
        let cm = m.cost_map(&rules).unwrap();
        assert_eq!(cm.cost_at(2.0, 0.5), 254);
        assert_eq!(cm.cost_at(2.0, -0.5), 20);
        assert_eq!(cm.cost_at(-2.0, 0.0), UNKNOWN);
        let cm = m
            .cost_map(&CostRules {
                outlier: None,
                ..rules
            })
            .unwrap();
        assert_eq!(cm.cost_at(2.0, 0.5), 10);
        for bad in [
            TerrainMapOptions {
                decay: 0.0,
                ..opts()
            },
            TerrainMapOptions {
                resolution: 0.0,
                ..opts()
            },
            TerrainMapOptions {
                size_m: 1e9,
                ..opts()
            },
        ] {
            assert!(TerrainMap::new(bad, 3).is_err(), "{bad:?}");
        }
        assert!(m
            .update(
                &halves(0.5),
                Pose2 {
                    x: f64::NAN,
                    ..Pose2::default()
                },
                0
            )
            .is_err());
        assert!(TerrainMap::new(opts(), 2)
            .unwrap()
            .update(&halves(0.5), Pose2::default(), 0)
            .is_err());
    }
}
