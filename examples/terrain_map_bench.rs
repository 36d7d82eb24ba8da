//! Times the rolling terrain map (`perception::terrain_map`) on this machine's CPU:
//!
//! 1. fusion alone: 10⁴ updates of a 40 m × 40 m map at 0.1 m (6 classes) with one frame's
//!    evidence (a 3 m × 4 m ground grid at 5 cm) while the robot drives 2.5 km; ms per update
//!    by blocks of 1000, the map's bytes and the process's resident memory;
//! 2. frame to grid: synthetic drive frames (`ros::drive_sim`) at 640×480 and 1280×720
//!    through the real frame path (built-in segmenter, bundled weights, ground projection),
//!    their evidence fused, the fused cost map made and encoded as an OccupancyGrid.
//!
//! `cargo run --release --example terrain_map_bench -- [FRAMES]`

use rsnet::engine::{BackendChoice, Engine};
use rsnet::perception::camera::Camera;
use rsnet::perception::ground::{GroundRect, Projection};
use rsnet::perception::pipeline::{process_frame, FrameOptions, Segments};
use rsnet::perception::segmenter::SegmenterOptions;
use rsnet::perception::terrain_map::{
    FrameEvidence, Pose2, SegmentEvidence, TerrainMap, TerrainMapOptions,
};
use rsnet::perception::{CostRules, MapOptions};
use rsnet::planner::costmap::CostMap;
use rsnet::ros::drive_sim::{circle, GroundScene};
use std::time::Instant;

fn rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn main() -> rsnet::Result<()> {
    let frames: usize = std::env::args()
        .nth(1)
        .map_or(Ok(8), |s| s.parse())
        .map_err(|e| rsnet::Error::Input(format!("FRAMES: {e}")))?;

    // 1. fusion alone
    let grid = CostMap::new(60, 80, 0.05, [0.0, -2.0])?;
    let cells = (0..60 * 80)
        .map(|c| {
            if c % 60 < 5 {
                u32::MAX
            } else {
                (c / 60 / 27) as u32
            }
        })
        .collect();
    let segments = (0..3)
        .map(|k| SegmentEvidence {
            probabilities: (0..6).map(|i| if i == k { 0.7 } else { 0.06 }).collect(),
            friction: 0.6,
            friction_lo: 0.5,
            ood: 1.0,
            outlier: false,
        })
        .collect();
    let ev = FrameEvidence::new(&grid, cells, segments, 6)?;
    let mut map = TerrainMap::new(TerrainMapOptions::default(), 6)?;
    let rss0 = rss_mib();
    let mut blocks = Vec::new();
    let mut t = Instant::now();
    for k in 0..10_000i64 {
        let d = k as f64 * 0.25;
        let pose = Pose2 {
            x: d,
            y: 20.0 * (d / 200.0).sin(),
            yaw: (0.1 * (d / 200.0).cos()).atan(),
        };
        map.update(&ev, pose, k * 100_000_000)?;
        if (k + 1) % 1000 == 0 {
            blocks.push(format!("{:.3}", t.elapsed().as_secs_f64()));
            t = Instant::now();
        }
    }
    println!(
        "fusion alone: 10^4 updates ({} evidence cells each), ms per update by 1000s: [{}]; map {:.1} MiB allocated; resident {:.1} MiB after the first update, {:.1} MiB after 10^4",
        ev.classified_cells(),
        blocks.join(", "),
        map.allocated_bytes() as f64 / (1 << 20) as f64,
        rss0,
        rss_mib()
    );

    // 2. frame to grid
    let mut engine = Engine::new(rsnet::weights::load_default()?, BackendChoice::Cpu)?;
    let labels = engine.weights().meta.labels.clone().unwrap_or_default();
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("data/test_subset");
    let scene = GroundScene::of_subset(&root, &labels)?;
    let rules = CostRules::for_labels(&labels, &[])?;
    for (w, h, f) in [(640usize, 480usize, 500.0), (1280, 720, 900.0)] {
        let cam = Camera::pinhole(
            f,
            f,
            w as f64 / 2.0,
            h as f64 / 2.0,
            (w, h),
            1.0,
            50f64.to_radians(),
        )?;
        let opts = FrameOptions {
            segments: Segments::Builtin(SegmenterOptions::default()),
            map: MapOptions {
                patch_px: rsnet::perception::patch_px(engine.weights())?,
                ..MapOptions::default()
            },
            rules: rules.clone(),
            projection: Projection::Camera {
                camera: Box::new(cam.clone()),
                grid: GroundRect::ahead(3.0, 2.0, 0.05),
            },
            points: None,
            ground: Default::default(),
        };
        let mut map = TerrainMap::new(TerrainMapOptions::default(), labels.len())?;
        let (mut perceive, mut fuse, mut publish) = (0f64, 0f64, 0f64);
        for k in 0..frames {
            let pose = circle(3.0, 24.0, k as f64);
            let img = scene.render(&cam, pose)?;
            let t = Instant::now();
            let frame = process_frame(&mut engine, &img, &opts, |_, _| {})?;
            perceive += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let ev = FrameEvidence::from_frame(&frame)?;
            map.update(&ev, pose, k as i64)?;
            fuse += t.elapsed().as_secs_f64();
            let t = Instant::now();
            let grid = map.cost_map(&rules)?;
            let header = rsnet::ros::image_msg::Header {
                stamp: Default::default(),
                frame_id: "odom".into(),
            };
            let msg = rsnet::ros::write::encode_occupancy_grid(&header, Default::default(), &grid);
            std::hint::black_box(msg);
            publish += t.elapsed().as_secs_f64();
        }
        let ms = |s: f64| 1e3 * s / frames as f64;
        println!(
            "{w}x{h}: {frames} frames; ms a frame: perception (segment, network, project) {:.0}, evidence + fusion {:.2}, fused cost map + OccupancyGrid ({}x{} cells) {:.2}; frame to grid {:.0}",
            ms(perceive),
            ms(fuse),
            map.width(),
            map.height(),
            ms(publish),
            ms(perceive + fuse + publish)
        );
    }
    Ok(())
}
