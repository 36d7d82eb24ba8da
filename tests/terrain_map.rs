//! The rolling terrain map on a synthetic drive: a camera 1 m up, pitched 50° down, on a
//! robot driving once round a 3 m circle over flat ground whose class regions are known
//! (Voronoi cells ~2 m across, each tiled with the first test-subset patch of its class at
//! 3 mm a texel), every frame rendered from its known pose (`rsnet::ros::drive_sim`), run
//! through the real frame path (built-in segmenter, crops, the bundled weights on the CPU,
//! ground projection) and fused into the map in the odometry frame with the frame's pose.
//!
//! Checked: the fused map's labels against the ground truth on the observed cells, against a
//! single frame's; how many times more ground the fused map covers than one frame; a region
//! seen again is not counted again; and (cheap synthetic evidence) memory flat over 10⁴
//! updates while the robot drives 2.5 km.

mod common;
use rsnet::engine::{BackendChoice, Engine};
use rsnet::perception::camera::Camera;
use rsnet::perception::ground::{GroundRect, Projection};
use rsnet::perception::pipeline::{process_frame, FrameOptions, Segments};
use rsnet::perception::points::GroundParams;
use rsnet::perception::segmenter::SegmenterOptions;
use rsnet::perception::terrain_map::{
    FrameEvidence, Pose2, SegmentEvidence, TerrainMap, TerrainMapOptions,
};
use rsnet::perception::{CostRules, MapOptions};
use rsnet::planner::costmap::CostMap;
use rsnet::ros::drive_sim::{circle, GroundScene};
use std::time::Instant;

/// Frames round the circle (one every 15°), then the first ones again.
const FRAMES: usize = 24;
const REVISIT: usize = 4;

fn camera() -> Camera {
    rsnet::ros::drive_sim::drive_camera().unwrap()
}

fn subset_scene(labels: &[String]) -> GroundScene {
    GroundScene::of_subset(&common::root().join("data/test_subset"), labels).unwrap()
}

#[test]
fn a_fused_drive_is_more_accurate_and_covers_more_than_one_frame() {
    let mut engine =
        Engine::new(rsnet::weights::load_default().unwrap(), BackendChoice::Cpu).unwrap();
    let labels = engine.weights().meta.labels.clone().unwrap();
    let scene = subset_scene(&labels);
    let cam = camera();
    let opts = FrameOptions {
        segments: Segments::Builtin(SegmenterOptions::default()),
        map: MapOptions {
            patch_px: rsnet::perception::patch_px(engine.weights()).unwrap(),
            ..MapOptions::default()
        },
        rules: CostRules::for_labels(&labels, &[]).unwrap(),
        projection: Projection::Camera {
            camera: Box::new(cam.clone()),
            grid: GroundRect::ahead(2.5, 2.0, 0.05),
        },
        points: None,
        ground: GroundParams::default(),
    };
    let mut map = TerrainMap::new(
        TerrainMapOptions {
            size_m: 24.0,
            ..TerrainMapOptions::default()
        },
        labels.len(),
    )
    .unwrap();
    let bytes = map.allocated_bytes();
    let pose_of = |k: usize| circle(3.0, FRAMES as f64, (k % FRAMES) as f64);
    // single frames: labelled cells, how many are right, their area (m²)
    let (mut single_n, mut single_right, mut single_area) = (0usize, 0usize, 0f64);
    let mut fuse_s = 0f64;
    let mut bands = [(0usize, 0usize); 6];
    // each frame alone in a map of its own: what the planner has without memory
    let (mut alone_n, mut alone_right) = (0usize, 0usize);
    // the cells each frame saw (centres, odometry frame), once per frame
    let mut seen_cells: Vec<[f64; 2]> = Vec::new();
    let mut labelled_after_loop = 0;
    for k in 0..FRAMES + REVISIT {
        let pose = pose_of(k);
        let img = scene.render(&cam, pose).unwrap();
        let frame = process_frame(&mut engine, &img, &opts, |_, _| {}).unwrap();
        if k < FRAMES {
            let l = &frame.layers;
            let g: &CostMap = &l.cost;
            let (s, c) = pose.yaw.sin_cos();
            let (mut n, mut r) = (0, 0);
            for iy in 0..g.height() {
                for ix in 0..g.width() {
                    let lab = l.label[iy * g.width() + ix];
                    if lab.is_nan() {
                        continue;
                    }
                    let (x, y) = g.cell_center(ix, iy);
                    let (x, y) = (x as f64, y as f64);
                    let want = scene.class_at(pose.x + c * x - s * y, pose.y + s * x + c * y);
                    n += 1;
                    r += usize::from(lab as usize == want);
                    let b = ((x.hypot(y) / 0.5) as usize).min(5);
                    bands[b].0 += 1;
                    bands[b].1 += usize::from(lab as usize == want);
                }
            }
            single_n += n;
            single_right += r;
            single_area += n as f64 * (g.resolution() as f64).powi(2);
        }
        let ev = FrameEvidence::from_frame(&frame).unwrap();
        if k < FRAMES {
            let mut one = TerrainMap::new(
                TerrainMapOptions {
                    size_m: 24.0,
                    ..TerrainMapOptions::default()
                },
                labels.len(),
            )
            .unwrap();
            one.update(&ev, pose, 0).unwrap();
            let (n, r) = accuracy(&one, &scene);
            alone_n += n;
            alone_right += r;
            for iy in 0..one.height() {
                for ix in 0..one.width() {
                    if one.label(ix, iy).is_some() {
                        seen_cells.push(one.cell_center(ix, iy));
                    }
                }
            }
        }
        let t = Instant::now();
        map.update(&ev, pose, k as i64 * 1_000_000_000).unwrap();
        fuse_s += t.elapsed().as_secs_f64();
        if k + 1 == FRAMES {
            labelled_after_loop = map.labelled_cells();
        }
        eprintln!(
            "frame {k:2}: {} segments, {:.0} ms; map {} labelled cells",
            frame.maps.segments.len(),
            frame.ms.total,
            map.labelled_cells()
        );
    }
    let (n, right) = accuracy(&map, &scene);
    // the fused map on the cells each frame saw, counted as often as frames saw them
    let same = seen_cells
        .iter()
        .filter(|&&[x, y]| {
            let (ix, iy) = map.cell_of(x, y).unwrap();
            map.label(ix, iy) == Some(scene.class_at(x, y))
        })
        .count() as f64
        / seen_cells.len() as f64;
    eprintln!("fused map on the cells each frame saw: {same:.3} right");
    eprintln!(
        "single frames by distance from the robot (0.5 m bands): {:?}",
        bands
            .iter()
            .map(|(n, r)| (
                *n,
                (*r as f64 / (*n).max(1) as f64 * 1000.0).round() / 1000.0
            ))
            .collect::<Vec<_>>()
    );
    eprintln!(
        "each frame alone at the map's resolution: {:.3} right",
        alone_right as f64 / alone_n as f64
    );
    let fused_acc = right as f64 / n as f64;
    let single_acc = single_right as f64 / single_n as f64;
    let fused_area = n as f64 * (map.resolution() as f64).powi(2);
    let mean_single_area = single_area / FRAMES as f64;
    let factor = fused_area / mean_single_area;
    eprintln!(
        "fused: {n} cells ({fused_area:.1} m²) {fused_acc:.3} right; single frames: {single_acc:.3} right, \
         {mean_single_area:.2} m² each; coverage factor {factor:.1}; fusion {:.2} ms a frame",
        1e3 * fuse_s / (FRAMES + REVISIT) as f64
    );
    let alone = alone_right as f64 / alone_n as f64;
    // measured (bundled weights, CPU): fused 0.953 over the whole map, 0.968 on the cells
    // each frame saw against 0.961 for the frames alone; 13.4× one frame's ground
    assert!(
        fused_acc >= 0.90,
        "fused map {fused_acc:.3} right (single frames {single_acc:.3})"
    );
    assert!(
        same >= alone,
        "on the cells each frame saw the fused map is {same:.3} right, the frames alone {alone:.3}"
    );
    assert!(factor >= 10.0, "fused map covers {factor:.1}× one frame");
    // the revisited start adds no cell
    assert_eq!(map.labelled_cells(), labelled_after_loop);
    assert_eq!(map.allocated_bytes(), bytes);
}

/// Labelled cells of `map` and how many carry the class of the ground at their centre.
fn accuracy(map: &TerrainMap, scene: &GroundScene) -> (usize, usize) {
    let (mut n, mut right) = (0usize, 0usize);
    for iy in 0..map.height() {
        for ix in 0..map.width() {
            if let Some(l) = map.label(ix, iy) {
                let [x, y] = map.cell_center(ix, iy);
                n += 1;
                right += usize::from(l == scene.class_at(x, y));
            }
        }
    }
    (n, right)
}

/// Evidence of the size the drive's frames have (x ∈ [0, 2.5] m, y ∈ [−2, 2] m at 5 cm,
/// the nearer half seen): stripes of 3 classes along y.
fn cheap_evidence() -> FrameEvidence {
    let grid = CostMap::new(50, 80, 0.05, [0.0, -2.0]).unwrap();
    let cells = (0..50 * 80)
        .map(|c| {
            let (ix, iy) = (c % 50, c / 50);
            if ix < 5 {
                FrameEvidence::NO_SEGMENT
            } else {
                (iy / 27) as u32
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
    FrameEvidence::new(&grid, cells, segments, 6).unwrap()
}

#[test]
fn memory_stays_flat_over_ten_thousand_updates() {
    let ev = cheap_evidence();
    let mut map = TerrainMap::new(TerrainMapOptions::default(), 6).unwrap();
    let bytes = map.allocated_bytes();
    let window = map.width() * map.height();
    let mut block = Instant::now();
    let mut ms = Vec::new();
    for k in 0..10_000 {
        // 0.25 m a frame along a slow meander: 2.5 km, far beyond the 40 m window
        let t = k as f64 * 0.25;
        let pose = Pose2 {
            x: t,
            y: 20.0 * (t / 200.0).sin(),
            yaw: (0.1 * (t / 200.0).cos()).atan(),
        };
        let n = map.update(&ev, pose, k * 100_000_000).unwrap();
        // 2.25 m × 4 m seen: 900 cells of 0.1 m
        assert!(n > 850, "update {k} fused {n} cells");
        assert_eq!(map.allocated_bytes(), bytes, "update {k}");
        assert!(map.labelled_cells() <= window);
        if (k + 1) % 1000 == 0 {
            ms.push(block.elapsed().as_secs_f64() * 1e3 / 1000.0);
            block = Instant::now();
        }
    }
    eprintln!(
        "{} bytes; ms per update, by 1000s: {:?}",
        bytes,
        ms.iter()
            .map(|m| (m * 1000.0).round() / 1000.0)
            .collect::<Vec<_>>()
    );
    // what the window holds is what the last ~20 m of driving saw, not the whole drive
    let seen = map.labelled_cells() as f64 * 0.01;
    assert!(seen < 40.0 * 40.0, "{seen} m²");
    assert!(seen > 20.0 * 3.0, "{seen} m²");
}

fn rsnet(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_rsnet"))
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(args)
        .output()
        .unwrap()
}

fn drive_json(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("drive/drive.json")).unwrap()).unwrap()
}

#[test]
fn map_bag_fuses_the_drive_from_tf_or_odometry_and_skips_frames_without_a_pose() {
    use rsnet::ros::drive_sim::{write_drive_bag, DriveBag};
    let labels = rsnet::weights::load_default().unwrap().meta.labels.unwrap();
    let scene = subset_scene(&labels);
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("drive.mcap");
    let t0 = 1_000_000_000_000i64;
    // 5 frames a second apart with poses, a sixth 2 s after the poses end
    let mut frame_stamps: Vec<i64> = (0..5).map(|k| t0 + k * 1_000_000_000).collect();
    frame_stamps.push(t0 + 6_000_000_000);
    let spec = DriveBag {
        frame_stamps,
        odom_hz: 20.0,
        tf: true,
        poses_until: Some(t0 + 4_000_000_000),
    };
    write_drive_bag(&bag, &scene, &camera(), &spec, |t| circle(3.0, 24.0, t)).unwrap();
    let mut maps = Vec::new();
    for poses in [["--tf"].as_slice(), &["--odom-topic", "/odom"]] {
        let out = dir.path().join(poses[0].trim_start_matches('-'));
        let mut args = vec![
            "map",
            "--backend",
            "cpu",
            "--bag",
            bag.to_str().unwrap(),
            "--topic",
            "/camera/image_raw",
            "--camera",
            "500,500,320,240,1.0,50",
            "--ground",
            "2.5,2,0.05",
            "--drive-map",
            "24,0.1",
            "-o",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(poses);
        let results = out.with_extension("mcap");
        let results_arg = results.to_str().unwrap().to_string();
        args.extend_from_slice(&["--write-bag", &results_arg]);
        let o = rsnet(&args);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{stderr}");
        let j = drive_json(&out);
        eprintln!("{poses:?}: {j}");
        assert_eq!(j["frames_fused"], 5, "{j}");
        assert_eq!(j["frames_skipped"], 1, "{j}");
        let why = j["skipped"][0].as_str().unwrap();
        assert!(
            why.contains("message 5") && why.contains("not known yet"),
            "{why}"
        );
        assert!(stderr.contains("not in the drive map"), "{stderr}");
        for f in [
            "costmap.yaml",
            "costmap.png",
            "layers.yaml",
            "layer_age.npy",
            "labels.png",
        ] {
            assert!(out.join("drive").join(f).is_file(), "{f}");
        }
        let m = rsnet::planner::CostMap::load(out.join("drive/costmap.yaml")).unwrap();
        // --write-bag holds the fused map once, in odom, stamped with the last fused frame
        // (message 4, at t0 + 4 s), cell for cell the map the folder holds.
        let written = rsnet::ros::bag::Bag::open(&results).unwrap();
        let topic = rsnet::ros::write::TERRAIN_MAP_TOPIC;
        assert_eq!(written.topic(topic).unwrap().count, Some(1));
        let mut got = Vec::new();
        written
            .read(topic, rsnet::ros::bag::TimeRange::default(), |ev| {
                if let rsnet::ros::bag::BagEvent::Message(m) = ev {
                    got.push(m.data);
                }
                true
            })
            .unwrap();
        let h = rsnet::ros::image_msg::Header {
            stamp: rsnet::ros::image_msg::Stamp {
                sec: (t0 / 1_000_000_000 + 4) as i32,
                nanosec: 0,
            },
            frame_id: "odom".into(),
        };
        assert_eq!(
            got,
            vec![rsnet::ros::write::encode_occupancy_grid(&h, h.stamp, &m)]
        );
        maps.push(m);
    }
    let tf = drive_json(&dir.path().join("tf"));
    // /tf_static once, /tf at 20 Hz for 4 s
    assert_eq!(tf["transforms_read"], 1 + 81, "{tf}");
    let known = |m: &CostMap| m.data().iter().filter(|&&c| c != 255).count();
    let (a, b) = (known(&maps[0]), known(&maps[1]));
    assert!(a > 1000, "{a} cells");
    // the same poses by two routes (the camera from /tf_static or --camera): the same map
    let differ = maps[0]
        .data()
        .iter()
        .zip(maps[1].data())
        .filter(|(x, y)| x != y)
        .count();
    assert!(differ * 100 <= a, "{differ} of {a} / {b} cells differ");
}
