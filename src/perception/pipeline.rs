//! One camera frame through perception: segments → crops at the training scale → one
//! batched network pass → fused per segment → costs per class → the ground grid and its
//! layers (and the point cloud, when there is one), with the time each stage took.
//!
//! ```no_run
//! use rsnet::perception::pipeline::{process_frame, FrameOptions};
//! # fn f(engine: &mut rsnet::engine::Engine, image: &rsnet::preprocess::Rgb8, opts: &FrameOptions) -> rsnet::Result<()> {
//! let frame = process_frame(engine, image, opts, |_done, _total| {})?;
//! println!("{} segments, {:.0} ms", frame.maps.segments.len(), frame.ms.total);
//! # Ok(()) }
//! ```

use super::ground::{GroundLookup, Projection, UNSEEN};
use super::layers::GroundLayers;
use super::points::{self, GroundParams, LabelledPoint, Plane, PointKind};
use super::segmenter::{self, SegmenterOptions};
use super::segments::Segmentation;
use super::{map_image_timed, CostRules, MapOptions, TerrainMaps};
use crate::engine::Engine;
use crate::error::{Error, Result};
use crate::planner::costmap::{CostMap, LETHAL, UNKNOWN};
use crate::preprocess::Rgb8;
use std::time::Instant;

/// Where a frame's segments come from.
#[derive(Clone, Debug)]
pub enum Segments {
    /// The built-in segmenter.
    Builtin(SegmenterOptions),
    /// A regular grid of square cells (pixels).
    Grid(usize),
    /// Given (a mask from SAM or elsewhere).
    Given(Segmentation),
}

/// Everything [`process_frame`] needs besides the engine and the image.
#[derive(Clone, Debug)]
pub struct FrameOptions {
    /// Segment source.
    pub segments: Segments,
    /// Crops, budget, batch.
    pub map: MapOptions,
    /// Cost per class, of unknown pixels and of OOD outliers.
    pub rules: CostRules,
    /// Pixels → ground.
    pub projection: Projection,
    /// A point cloud in the robot frame (needs a camera projection).
    pub points: Option<Vec<[f32; 3]>>,
    /// Ground separation of the cloud.
    pub ground: GroundParams,
}

/// Milliseconds per stage.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct StageMs {
    /// Segmenting the frame.
    pub segment: f64,
    /// Crops, preprocessing and the network.
    pub infer: f64,
    /// Fusing crop outputs per segment.
    pub fuse: f64,
    /// Costs, ground projection, point cloud and layers.
    pub project: f64,
    /// All of them.
    pub total: f64,
}

/// What the point cloud gave.
#[derive(Clone, Debug)]
pub struct CloudResult {
    /// The fitted ground plane.
    pub plane: Plane,
    /// Every point with its kind, label and cost (skipped points have no label, cost 255).
    pub points: Vec<LabelledPoint>,
    /// Points behind the camera.
    pub behind_camera: usize,
    /// Points in front of the camera but outside the image.
    pub outside_image: usize,
    /// Points outside the ground grid.
    pub outside_grid: usize,
}

/// One processed frame.
#[derive(Clone, Debug)]
pub struct FrameResult {
    /// Per-segment results aligned with the image.
    pub maps: TerrainMaps,
    /// The ground grid: cost and the other layers.
    pub layers: GroundLayers,
    /// Which pixel each cell sees.
    pub lookup: GroundLookup,
    /// The point cloud's results, when one was given.
    pub cloud: Option<CloudResult>,
    /// Fraction of the classified pixels in OOD-outlier segments.
    pub ood_fraction: f64,
    /// Things the user should know (most of the frame out of distribution, …).
    pub warnings: Vec<String>,
    /// Time per stage.
    pub ms: StageMs,
}

/// Above this fraction of classified pixels in OOD outliers, the frame is reported as
/// mostly out of distribution.
pub const MOSTLY_OOD: f64 = 0.5;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Runs one frame (see the module docs). `progress(done, total)` counts crops.
pub fn process_frame(
    engine: &mut Engine,
    image: &Rgb8,
    opts: &FrameOptions,
    progress: impl FnMut(usize, usize),
) -> Result<FrameResult> {
    let t_all = Instant::now();
    let t = Instant::now();
    let seg = segment_frame(image, &opts.segments)?;
    let segment_ms = ms(t);
    let (maps, infer_ms, fuse_ms) = map_image_timed(engine, image, seg, &opts.map, progress)?;
    check_classified(&maps.segments, &opts.map)?;
    let t = Instant::now();
    let (w, h) = (image.width, image.height);
    let lookup = GroundLookup::new(&opts.projection, w, h)?;
    let cost = lookup.map(w, |x, y| opts.rules.cost(&maps, x, y));
    let mut frame = finish_frame(maps, lookup, cost, opts)?;
    frame.ms = StageMs {
        segment: segment_ms,
        infer: infer_ms,
        fuse: fuse_ms,
        project: ms(t),
        total: ms(t_all),
    };
    Ok(frame)
}

/// The frame's segments from `source` (an error when there are none).
pub(crate) fn segment_frame(image: &Rgb8, source: &Segments) -> Result<Segmentation> {
    let seg = match source {
        Segments::Builtin(o) => segmenter::segment(image, o)?,
        Segments::Grid(cell) => Segmentation::grid(image.width, image.height, *cell)?,
        Segments::Given(s) => s.clone(),
    };
    if seg.count() == 0 {
        return Err(Error::Input(
            "the image has no segments (the mask is all background)".into(),
        ));
    }
    Ok(seg)
}

/// An error when no segment could be classified (every square smaller than one crop).
pub(crate) fn check_classified(
    segments: &[super::SegmentResult],
    opts: &super::MapOptions,
) -> Result<()> {
    if segments.iter().all(|s| s.crops.is_empty()) {
        let biggest = segments
            .iter()
            .filter_map(|s| s.square)
            .map(|s| s.side)
            .max()
            .unwrap_or(0);
        return Err(Error::Input(format!(
            "no usable segment: the largest square inside any of the {} segments is {biggest} px, smaller than one {} px crop",
            segments.len(),
            opts.patch_px
        )));
    }
    Ok(())
}

/// The frame from its fused maps and its ground `cost` grid (read through `lookup`): the
/// other layers, the point cloud painted in, the warnings. Its stage times are zero (the
/// caller fills them in).
pub(crate) fn finish_frame(
    maps: TerrainMaps,
    lookup: GroundLookup,
    cost: CostMap,
    opts: &FrameOptions,
) -> Result<FrameResult> {
    let w = maps.segmentation.width();
    let n = cost.width() * cost.height();
    let mut layers = GroundLayers {
        cost,
        label: vec![f32::NAN; n],
        friction: vec![f32::NAN; n],
        friction_lo: vec![f32::NAN; n],
        ood: vec![f32::NAN; n],
        points: vec![0; n],
    };
    for (c, &p) in lookup.pixel.iter().enumerate() {
        if p == UNSEEN {
            continue;
        }
        let p = p as usize;
        if let Some(s) = maps.at(p % w, p / w) {
            layers.label[c] = s.label.map_or(f32::NAN, |l| l as f32);
            layers.friction[c] = s.friction.unwrap_or(f32::NAN);
            layers.friction_lo[c] = s.friction_lo.unwrap_or(f32::NAN);
            layers.ood[c] = s.ood.unwrap_or(f32::NAN);
        }
    }
    let cloud = match &opts.points {
        None => None,
        Some(pts) => Some(paint_cloud(pts, &maps, opts, &mut layers)?),
    };
    let ood_fraction = maps.outlier_pixel_fraction();
    let mut warnings = Vec::new();
    if ood_fraction > MOSTLY_OOD {
        let grid_unknown = layers.cost.data().iter().filter(|&&c| c == UNKNOWN).count() as f64
            / layers.cost.data().len() as f64;
        warnings.push(format!(
            "most of the frame is out of distribution: {:.0} % of the classified pixels are in OOD-outlier segments ({} of {} segments), so {:.0} % of the cost map is unknown (255); the weights were not trained on imagery like this",
            100.0 * ood_fraction,
            maps.outliers(),
            maps.classified(),
            100.0 * grid_unknown
        ));
    }
    Ok(FrameResult {
        maps,
        layers,
        lookup,
        cloud,
        ood_fraction,
        warnings,
        ms: StageMs::default(),
    })
}

/// Projects the cloud into the image for labels, separates ground from obstacles and paints
/// the grid: ground points take their pixel's cost (the dearest in a cell wins), obstacle
/// points paint lethal. Points behind the camera or outside the image are skipped and counted.
fn paint_cloud(
    pts: &[[f32; 3]],
    maps: &TerrainMaps,
    opts: &FrameOptions,
    layers: &mut GroundLayers,
) -> Result<CloudResult> {
    let Projection::Camera { camera, .. } = &opts.projection else {
        return Err(Error::Input(
            "a point cloud needs a camera (its pose places the points in the image)".into(),
        ));
    };
    let plane = points::fit_ground(pts, &opts.ground)?;
    let kinds = points::classify(pts, &plane, &opts.ground);
    let (mut behind, mut outside, mut off_grid) = (0, 0, 0);
    let mut painted = vec![false; layers.points.len()];
    let mut out = Vec::with_capacity(pts.len());
    for (&p, &kind) in pts.iter().zip(&kinds) {
        let mut lp = LabelledPoint {
            p,
            kind,
            label: None,
            friction: None,
            ood: None,
            cost: UNKNOWN,
        };
        let q = [p[0] as f64, p[1] as f64, p[2] as f64];
        if camera.depth(q) <= 1e-9 {
            behind += 1;
            out.push(lp);
            continue;
        }
        let px = camera.project(q).and_then(|(u, v)| camera.contains(u, v));
        let Some((u, v)) = px else {
            outside += 1;
            out.push(lp);
            continue;
        };
        let seg = maps.at(u, v);
        lp.label = seg.and_then(|s| s.label).map(|l| l as u8);
        lp.friction = seg.and_then(|s| s.friction);
        lp.ood = seg.and_then(|s| s.ood);
        lp.cost = match kind {
            PointKind::Ground => opts.rules.cost(maps, u, v),
            PointKind::Obstacle => LETHAL,
            PointKind::Overhead => UNKNOWN,
        };
        if kind != PointKind::Overhead {
            match layers.cost.world_to_cell(p[0], p[1]) {
                None => off_grid += 1,
                Some((ix, iy)) => {
                    let c = iy * layers.cost.width() + ix;
                    layers.points[c] += 1;
                    let old = layers.cost.get(ix, iy);
                    // the first point replaces the flat-ground guess; later ones keep the dearest
                    let new = if !painted[c] || old == UNKNOWN {
                        lp.cost
                    } else if lp.cost == UNKNOWN {
                        old
                    } else {
                        old.max(lp.cost)
                    };
                    painted[c] = true;
                    layers.cost.set(ix, iy, new);
                    if kind == PointKind::Ground {
                        if let Some(s) = seg {
                            layers.label[c] = s.label.map_or(f32::NAN, |l| l as f32);
                            layers.friction[c] = s.friction.unwrap_or(f32::NAN);
                            layers.friction_lo[c] = s.friction_lo.unwrap_or(f32::NAN);
                            layers.ood[c] = s.ood.unwrap_or(f32::NAN);
                        }
                    }
                }
            }
        }
        out.push(lp);
    }
    Ok(CloudResult {
        plane,
        points: out,
        behind_camera: behind,
        outside_image: outside,
        outside_grid: off_grid,
    })
}

/// A synthetic `width × height` frame for benchmarks: an 8 × 4 grid of blocks, each a
/// procedural texture (speckled asphalt-like, grass blades, sand grains, a tile grid) in its
/// own tint, so a segmenter finds about 32 regions; deterministic.
pub fn synthetic_frame(width: usize, height: usize) -> Result<Rgb8> {
    let (bw, bh) = (width.div_ceil(8).max(1), height.div_ceil(4).max(1));
    let mut data = Vec::with_capacity(width * height * 3);
    for y in 0..height {
        for x in 0..width {
            let (bx, by) = (x / bw, y / bh);
            let block = (by * 8 + bx) as i32;
            let tint = [
                (block * 37) % 60 - 30,
                (block * 53) % 60 - 30,
                (block * 71) % 60 - 30,
            ];
            let n = (crate::rng::hash4(7, x as u32, y as u32, 0) % 40) as i32 - 20;
            let c: [i32; 3] = match (bx + by) % 4 {
                0 => [70 + n, 70 + n, 78 + n],
                1 => {
                    let blade = ((x * 7 + y * 3) % 11 < 4) as i32 * 30;
                    [50 + n / 2, 120 + blade + n, 40 + n / 2]
                }
                2 => [200 + n / 2, 175 + n / 2, 120 + n / 2],
                _ => {
                    if x % 48 < 3 || y % 48 < 3 {
                        [90, 80, 75]
                    } else {
                        [185 + n / 4, 95 + n / 4, 65 + n / 4]
                    }
                }
            };
            data.extend((0..3).map(|k| (c[k] + tint[k]).clamp(0, 255) as u8));
        }
    }
    Rgb8::new(width, height, data)
}
