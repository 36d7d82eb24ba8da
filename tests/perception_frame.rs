//! Whole camera frames through perception, with the bundled weights on the CPU, on scenes
//! built here:
//! - a 1280×720 frame whose quadrants are tiled from test-subset asphalt, grass, sand and tile
//!   patches is labelled right in every quadrant (built-in segmenter, crops at the training
//!   scale, fusion);
//! - fusing identical crops gives what one crop gives (`rsnet infer` on the patch);
//! - a yawed, distorted camera over flat ground with a point cloud: cells carry the class
//!   of the pixel that sees them, ground points their terrain, a box lethal, skipped points
//!   counted, and the layer files say what they hold.

mod common;
use rsnet::engine::{BackendChoice, Engine};
use rsnet::perception::camera::{rotation_rpy, Camera, Intrinsics, PlumbBob};
use rsnet::perception::ground::{GroundRect, Projection};
use rsnet::perception::pipeline::{process_frame, FrameOptions, Segments};
use rsnet::perception::points::{GroundParams, PointKind};
use rsnet::perception::segmenter::SegmenterOptions;
use rsnet::perception::segments::Segmentation;
use rsnet::perception::{map_image, CostRules, MapOptions};
use rsnet::preprocess::{load_image, Rgb8};

fn engine() -> Engine {
    Engine::new(rsnet::weights::load_default().unwrap(), BackendChoice::Cpu).unwrap()
}

use common::subset_patches as patches;

fn label_index(e: &Engine, class: &str) -> usize {
    let labels = e.weights().meta.labels.clone().unwrap();
    labels
        .iter()
        .position(|l| l == class)
        .unwrap_or_else(|| panic!("{class} is not a class of the bundled weights ({labels:?})"))
}

/// The first patch of `class` the network gets right on its own: the test is about scale and
/// fusion on whole frames, not about the network's accuracy on single patches.
fn good_patch(e: &mut Engine, class: &str) -> Rgb8 {
    let want = label_index(e, class);
    for p in patches(class) {
        let img = load_image(&p).unwrap();
        if e.run_images(std::slice::from_ref(&img))
            .unwrap()
            .terrain_class(0)
            == Some(want)
        {
            return img;
        }
    }
    panic!("no {class} patch of the test subset is classified {class} on its own");
}

/// `tile` repeated over a `w × h` region of `frame` at (x0, y0).
fn tile_into(frame: &mut Rgb8, tile: &Rgb8, x0: usize, y0: usize, w: usize, h: usize) {
    for y in 0..h {
        for x in 0..w {
            let s = ((y % tile.height) * tile.width + x % tile.width) * 3;
            let d = ((y0 + y) * frame.width + x0 + x) * 3;
            frame.data[d..d + 3].copy_from_slice(&tile.data[s..s + 3]);
        }
    }
}

#[test]
fn tiled_quadrants_are_labelled_right_in_every_quadrant() {
    let mut e = engine();
    let classes = ["asphalt", "grass", "sand", "tile"];
    let (w, h) = (1280, 720);
    let mut frame = Rgb8::new(w, h, vec![0; w * h * 3]).unwrap();
    for (q, c) in classes.iter().enumerate() {
        let t = good_patch(&mut e, c);
        tile_into(
            &mut frame,
            &t,
            (q % 2) * w / 2,
            (q / 2) * h / 2,
            w / 2,
            h / 2,
        );
    }
    let seg = rsnet::perception::segmenter::segment(&frame, &SegmenterOptions::default()).unwrap();
    assert!(seg.count() <= 32);
    let maps = map_image(&mut e, &frame, seg, &MapOptions::default(), |_, _| {}).unwrap();
    for (q, c) in classes.iter().enumerate() {
        let want = label_index(&e, c);
        let mut votes = vec![0usize; 8];
        let mut classified = 0;
        let (x0, y0) = ((q % 2) * w / 2, (q / 2) * h / 2);
        for y in (y0..y0 + h / 2).step_by(4) {
            for x in (x0..x0 + w / 2).step_by(4) {
                if let Some(l) = maps.at(x, y).and_then(|s| s.label) {
                    votes[l] += 1;
                    classified += 1;
                }
            }
        }
        let total = (w / 8) * (h / 8);
        assert!(
            classified * 2 > total,
            "{c}: only {classified} of {total} sampled pixels classified"
        );
        assert!(
            votes[want] * 10 >= classified * 9,
            "{c} quadrant: {} of {classified} classified pixels say {c}; votes {votes:?}",
            votes[want]
        );
    }
    // every classified segment was fused from crops of the training patch size
    for s in maps.segments.iter().filter(|s| s.classified()) {
        assert!(!s.crops.is_empty() && s.crops.iter().all(|c| c.side == 64));
    }
}

#[test]
fn fusing_identical_crops_equals_one_crop() {
    let mut e = engine();
    let t = load_image(&patches("grass")[0]).unwrap();
    let mut frame = Rgb8::new(128, 128, vec![0; 128 * 128 * 3]).unwrap();
    tile_into(&mut frame, &t, 0, 0, 128, 128);
    let seg = Segmentation::grid(128, 128, 128).unwrap();
    let opts = MapOptions {
        crops: 4,
        ..MapOptions::default()
    };
    let maps = map_image(&mut e, &frame, seg, &opts, |_, _| {}).unwrap();
    let s = &maps.segments[0];
    // the 128-px square holds four 64-px crops, each exactly the patch
    assert_eq!(s.crops.len(), 4);
    let one = e.run_images(std::slice::from_ref(&t)).unwrap();
    let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * b.abs().max(1e-3);
    assert!(close(s.friction.unwrap(), one.friction(0).unwrap()));
    for (a, b) in s
        .probabilities
        .as_ref()
        .unwrap()
        .iter()
        .zip(one.terrain_probs(0).unwrap())
    {
        assert!(close(*a, *b), "{a} vs {b}");
    }
    for (a, b) in maps.spectrum(s).unwrap().iter().zip(one.spectrum(0)) {
        assert!(close(*a, *b), "{a} vs {b}");
    }
    assert_eq!(s.label, one.terrain_class(0));
    let sp = s.spread.as_ref().unwrap();
    assert!(sp.friction_std.unwrap() < 1e-5 && sp.agreement == Some(1.0));
}

/// A camera yawed 10° left, pitched 30° down, 1 m up, with barrel distortion.
fn scene_camera() -> Camera {
    Camera::new(
        Intrinsics {
            fx: 400.0,
            fy: 400.0,
            cx: 320.0,
            cy: 240.0,
            width: 640,
            height: 480,
        },
        Some(PlumbBob {
            k1: -0.08,
            k2: 0.01,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
        }),
        [0.0, 0.0, 1.0],
        rotation_rpy(0.0, 30f64.to_radians(), 10f64.to_radians()),
    )
    .unwrap()
}

/// Where pixel (u, v) looks on the ground (robot frame), if it does.
fn ground_hit(c: &Camera, u: f64, v: f64) -> Option<(f64, f64)> {
    let i = &c.intrinsics;
    let (xn, yn) = c
        .distortion
        .unwrap()
        .undistort((u - i.cx) / i.fx, (v - i.cy) / i.fy);
    let body = [1.0, -xn, -yn]; // optical (xn, yn, 1) in the body frame
    let r = &c.rotation;
    let d: Vec<f64> = (0..3)
        .map(|k| r[k][0] * body[0] + r[k][1] * body[1] + r[k][2] * body[2])
        .collect();
    (d[2] < -1e-6).then(|| {
        let t = -c.translation[2] / d[2];
        (c.translation[0] + t * d[0], c.translation[1] + t * d[1])
    })
}

#[test]
fn a_camera_and_a_point_cloud_paint_the_ground_grid() {
    let mut e = engine();
    let cam = scene_camera();
    let (grass, sand) = (
        load_image(&patches("grass")[0]).unwrap(),
        load_image(&patches("sand")[0]).unwrap(),
    );
    // the ground: grass where y > 0 (left), sand where y < 0; 1 texture px = 1 cm; sky above
    let (w, h) = (640usize, 480usize);
    let mut data = Vec::with_capacity(w * h * 3);
    let mut mask = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            match ground_hit(&cam, u as f64 + 0.5, v as f64 + 0.5).filter(|p| p.0 < 30.0) {
                Some((x, y)) => {
                    let t = if y > 0.0 { &grass } else { &sand };
                    let (tx, ty) = (
                        ((x * 100.0) as i64).rem_euclid(64) as usize,
                        ((y * 100.0) as i64).rem_euclid(64) as usize,
                    );
                    data.extend_from_slice(&t.data[(ty * 64 + tx) * 3..(ty * 64 + tx) * 3 + 3]);
                    mask.push(if y > 0.0 { 1 } else { 2 });
                }
                None => {
                    data.extend_from_slice(&[120, 160, 230]);
                    mask.push(0);
                }
            }
        }
    }
    let image = Rgb8::new(w, h, data).unwrap();
    let seg = Segmentation::from_values(w, h, &mask, Some(0)).unwrap();
    // the cloud: ground points, a 0.5 m box at x 3 … 3.3, y −0.2 … 0.2, one point behind
    let mut pts = Vec::new();
    for i in 0..80 {
        for j in 0..60 {
            pts.push([1.0 + i as f32 * 0.05, -1.5 + j as f32 * 0.05, 0.0]);
        }
    }
    for i in 0..6 {
        for j in 0..8 {
            for k in 0..5 {
                pts.push([
                    3.0 + i as f32 * 0.05,
                    -0.2 + j as f32 * 0.05,
                    0.15 + 0.1 * k as f32,
                ]);
            }
        }
    }
    pts.push([-2.0, 0.0, 0.0]);
    let labels = e.weights().meta.labels.clone().unwrap();
    let rules = CostRules::for_labels(&labels, &[]).unwrap();
    let opts = FrameOptions {
        segments: Segments::Given(seg),
        map: MapOptions::default(),
        rules: rules.clone(),
        projection: Projection::Camera {
            camera: Box::new(cam.clone()),
            grid: GroundRect::ahead(6.0, 2.0, 0.05),
        },
        points: Some(pts.clone()),
        ground: GroundParams::default(),
    };
    let f = process_frame(&mut e, &image, &opts, |_, _| {}).unwrap();
    let (left, right) = (&f.maps.segments[0], &f.maps.segments[1]);
    assert!(left.classified() && right.classified());
    let cost_of = |s: &rsnet::perception::SegmentResult| {
        if s.outlier {
            255
        } else {
            rules.class_costs[s.label.unwrap()]
        }
    };
    let m = &f.layers.cost;
    let cell = |x: f32, y: f32| {
        let (ix, iy) = m.world_to_cell(x, y).unwrap();
        iy * m.width() + ix
    };
    // ground points: the cells take their side's class and cost
    for (x, y, s) in [
        (2.0, 0.6, left),
        (2.0, -0.6, right),
        (4.5, 0.8, left),
        (4.5, -1.0, right),
    ] {
        assert_eq!(m.cost_at(x, y), cost_of(s), "cell ({x}, {y})");
        assert_eq!(f.layers.label[cell(x, y)], s.label.unwrap() as f32);
        assert_eq!(f.layers.friction[cell(x, y)], s.friction.unwrap());
        assert!(f.layers.points[cell(x, y)] >= 1);
    }
    // flat-ground cells without points also follow the pixels (x 5.5 is past the cloud)
    assert_eq!(m.cost_at(5.5, 0.6), cost_of(left));
    assert_eq!(m.cost_at(5.5, -0.6), cost_of(right));
    // the box is lethal, under the camera is unseen
    assert_eq!(m.cost_at(3.1, 0.0), 254);
    assert_eq!(m.cost_at(0.1, 0.0), 255);
    let c = f.cloud.as_ref().unwrap();
    assert_eq!(c.behind_camera, 1);
    assert!(
        c.plane.normal[2] > 0.999 && c.plane.d.abs() < 0.01,
        "{:?}",
        c.plane
    );
    assert_eq!(
        c.points
            .iter()
            .filter(|p| p.kind == PointKind::Obstacle)
            .count(),
        6 * 8 * 5
    );
    let dir = tempfile::tempdir().unwrap();
    let info = rsnet::perception::outputs::RunInfo {
        image: "scene".into(),
        backend: "cpu".into(),
        trained: true,
        labels: labels.clone(),
        segmenter: serde_json::json!({"name": "mask"}),
        patch_px: 64,
        crops: 4,
    };
    let s =
        rsnet::perception::outputs::write_outputs(dir.path(), &image, &f, &rules, &info).unwrap();
    assert_eq!(s["cloud"]["behind_camera"], 1);
    let ply = std::fs::read(dir.path().join("points_labelled.ply")).unwrap();
    let head = String::from_utf8_lossy(&ply[..400]);
    assert!(
        head.contains(&format!("element vertex {}", pts.len())),
        "{head}"
    );
    assert_eq!(
        rsnet::perception::points::load(&dir.path().join("points_labelled.ply"))
            .unwrap()
            .len(),
        pts.len()
    );
    // layer files: numpy headers with the grid's shape, data where the header says
    let yaml = std::fs::read_to_string(dir.path().join("layers.yaml")).unwrap();
    assert!(
        yaml.contains("layer_friction.npy")
            && yaml.contains("width: 120")
            && yaml.contains("height: 80"),
        "{yaml}"
    );
    let npy = std::fs::read(dir.path().join("layer_cost.npy")).unwrap();
    let hl = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    assert!(String::from_utf8_lossy(&npy[10..10 + hl]).contains("'shape': (80, 120)"));
    assert_eq!(&npy[10 + hl..], m.data());
    for f in [
        "overview.png",
        "labels.png",
        "friction.png",
        "ood.png",
        "costmap.png",
        "segments.json",
    ] {
        assert!(dir.path().join(f).is_file(), "{f}");
    }
}
