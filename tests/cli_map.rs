//! `rsnet map` end to end with the bundled weights: a two-material image and its mask give
//! one result per segment equal to `rsnet infer` on the same pixels, maps aligned with the
//! image, and a cost map `rsnet plan` reads whose cells carry the classes' costs; grid and
//! camera modes; the built-in segmenter on a frame; SAM mask folders; a camera YAML; bad input
//! is a clear error naming the file and field.

mod common;

use common::{patch, rsnet};
use rsnet::planner::CostMap;
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Two 64×64 patches side by side, and the mask: 7 on the left, 9 on the right.
fn two_patch_scene(dir: &Path, left: &Path, right: &Path) -> (PathBuf, PathBuf) {
    let a = image::open(left).unwrap().to_rgb8();
    let b = image::open(right).unwrap().to_rgb8();
    let mut img = image::RgbImage::new(128, 64);
    image::imageops::replace(&mut img, &a, 0, 0);
    image::imageops::replace(&mut img, &b, 64, 0);
    let mask = image::GrayImage::from_fn(128, 64, |x, _| image::Luma([if x < 64 { 7 } else { 9 }]));
    let (ip, mp) = (dir.join("scene.png"), dir.join("mask.png"));
    img.save(&ip).unwrap();
    mask.save(&mp).unwrap();
    (ip, mp)
}

fn infer_one(p: &Path) -> Value {
    let o = rsnet(&["infer", "--backend", "cpu", p.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(String::from_utf8(o.stdout).unwrap().lines().next().unwrap()).unwrap()
}

#[test]
fn segments_match_infer_and_the_cost_map_carries_class_costs() {
    let dir = tempfile::tempdir().unwrap();
    let (left, right) = (patch("grass"), patch("sand"));
    let (img, mask) = two_patch_scene(dir.path(), &left, &right);
    let out = dir.path().join("out");
    let o = rsnet(&[
        "map",
        img.to_str().unwrap(),
        "--segments",
        mask.to_str().unwrap(),
        "--backend",
        "cpu",
        "--resolution",
        "0.1",
        "--costs",
        "sand=200",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value =
        serde_json::from_str(String::from_utf8(o.stdout).unwrap().lines().last().unwrap()).unwrap();
    assert_eq!(summary["segments"], 2);
    assert_eq!(summary["classified"], 2);
    let doc: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap();
    let segs = doc["segment_results"].as_array().unwrap();
    let labels: Vec<String> = serde_json::from_value(doc["labels"].clone()).unwrap();
    let costs: Vec<u8> = serde_json::from_value(doc["class_costs"].clone()).unwrap();
    assert_eq!(costs[labels.iter().position(|l| l == "sand").unwrap()], 200);

    let costmap = CostMap::load(out.join("costmap.yaml")).unwrap();
    assert_eq!((costmap.width(), costmap.height()), (128, 64));
    assert!((costmap.resolution() - 0.1).abs() < 1e-6);
    for (seg, src, x) in [(&segs[0], &left, 0usize), (&segs[1], &right, 64)] {
        assert_eq!(seg["square"]["side"], 64, "{seg}");
        assert_eq!(seg["square"]["x"], x as u64);
        // the square is exactly the source patch: infer on it must agree
        let want = infer_one(src);
        let label = seg["label"].as_u64().unwrap() as usize;
        assert_eq!(labels[label], want["terrain"]["label"].as_str().unwrap());
        let (a, b) = (
            seg["friction"].as_f64().unwrap(),
            want["friction"].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-5, "friction {a} vs {b}");
        let (a, b) = (
            seg["ood"].as_f64().unwrap(),
            want["ood"]["score"].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-3 * b.abs().max(1.0), "ood {a} vs {b}");
        let outlier = seg["outlier"].as_bool().unwrap();
        let cost = if outlier { 255 } else { costs[label] };
        // top-down: image column x → map x, the image's rows flipped
        assert_eq!(costmap.get(x + 10, 5), cost);
        assert_eq!(costmap.get(x + 50, 60), cost);
    }
    // per-pixel maps are aligned with the image
    let ids = image::open(out.join("label_ids.png")).unwrap().to_luma8();
    assert_eq!(ids.dimensions(), (128, 64));
    assert_eq!(
        ids.get_pixel(3, 3).0[0] as u64,
        segs[0]["label"].as_u64().unwrap()
    );
    assert_eq!(
        ids.get_pixel(100, 60).0[0] as u64,
        segs[1]["label"].as_u64().unwrap()
    );
    let sid = image::open(out.join("segment_ids.png"))
        .unwrap()
        .to_luma16();
    assert_eq!(
        (sid.get_pixel(3, 3).0[0], sid.get_pixel(127, 0).0[0]),
        (0, 1)
    );
    let spectra = std::fs::read(out.join("spectra.f32")).unwrap();
    assert_eq!(spectra.len(), 2 * 1550 * 4);
    for f in [
        "labels.png",
        "friction.png",
        "ood.png",
        "overview.png",
        "costmap.png",
    ] {
        let i = image::open(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(i.width() >= 128, "{f}");
    }
    // the cost map plans
    let o = rsnet(&[
        "plan",
        "--map",
        out.join("costmap.yaml").to_str().unwrap(),
        "--start",
        "0.5,3.2,0",
        "--goal",
        "12,3.2",
        "--backend",
        "cpu",
        "--iters",
        "3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn grid_and_camera_modes() {
    let dir = tempfile::tempdir().unwrap();
    let img = image::RgbImage::from_fn(100, 70, |x, y| {
        image::Rgb([(x * 2) as u8, (y * 3) as u8, 90])
    });
    let ip = dir.path().join("ramp.png");
    img.save(&ip).unwrap();
    let out = dir.path().join("grid");
    let o = rsnet(&[
        "map",
        ip.to_str().unwrap(),
        "--segmenter",
        "grid",
        "--cell",
        "50",
        "--patch-px",
        "25",
        "--backend",
        "cpu",
        "--camera",
        "80,80,50,35,1.0,30",
        "--ground",
        "4,2,0.1",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: Value =
        serde_json::from_str(String::from_utf8(o.stdout).unwrap().lines().last().unwrap()).unwrap();
    // 2 × 2 cells; the bottom row is 20 px high, too small for one 25-px crop
    assert_eq!(
        (s["segments"].as_u64(), s["classified"].as_u64()),
        (Some(4), Some(2))
    );
    assert_eq!(s["costmap"]["width"], 40);
    assert_eq!(s["costmap"]["height"], 40);
    let m = CostMap::load(out.join("costmap.yaml")).unwrap();
    assert_eq!(m.cost_at(0.05, 0.0), 255, "under the camera is out of view");
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = patch("grass");
    let small = dir.path().join("small_mask.png");
    image::GrayImage::new(10, 10).save(&small).unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--segments".into(), small.display().to_string()],
            "10×10 but the image",
        ),
        (vec!["--costs".into(), "sand".into()], "not CLASS=N"),
        (vec!["--costs".into(), "lava=3".into()], "not a class"),
        (vec!["--camera".into(), "1,2,3".into()], "--camera"),
        (vec!["--resolution".into(), "0".into()], "--resolution"),
    ];
    for (extra, msg) in cases {
        let mut args: Vec<String> = vec![
            "map".into(),
            p.display().to_string(),
            "--backend".into(),
            "cpu".into(),
        ];
        args.extend(extra);
        args.extend(["-o".into(), dir.path().join("o").display().to_string()]);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = rsnet(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {err}");
        assert!(err.contains(msg), "{a:?}: {err}");
    }
    let o = rsnet(&["map", "no/such.png", "-o", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such.png"));
}

/// A ROS camera_info YAML with a pose (`extra` replaces keys for the bad-input cases).
fn camera_yaml(dir: &Path, name: &str, body: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

const CAMERA: &str = "image_width: 128
image_height: 64
camera_name: test
camera_matrix:
  rows: 3
  cols: 3
  data: [100, 0, 64, 0, 100, 32, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.05, 0.01, 0, 0, 0]
rectification_matrix: {rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}
projection_matrix: {rows: 3, cols: 4, data: [100, 0, 64, 0, 0, 100, 32, 0, 0, 0, 1, 0]}
pose:
  translation: [0.0, 0.0, 1.0]
  rpy_deg: [0, 30, 0]
";

#[test]
fn sam_mask_folders_and_camera_files() {
    let dir = tempfile::tempdir().unwrap();
    let (img, mask) = two_patch_scene(dir.path(), &patch("grass"), &patch("sand"));
    // the same two segments as SAM's automatic mask generator writes them: one binary PNG each
    let masks = dir.path().join("masks");
    std::fs::create_dir(&masks).unwrap();
    for (k, left) in [(0, true), (1, false)] {
        let m = image::GrayImage::from_fn(128, 64, |x, _| {
            image::Luma([if (x < 64) == left { 255 } else { 0 }])
        });
        m.save(masks.join(format!("{k}.png"))).unwrap();
    }
    let cam = camera_yaml(dir.path(), "cam.yaml", CAMERA);
    let run = |seg: &Path, out: &str| -> Value {
        let out = dir.path().join(out);
        let o = rsnet(&[
            "map",
            img.to_str().unwrap(),
            "--segments",
            seg.to_str().unwrap(),
            "--backend",
            "cpu",
            "--camera",
            cam.to_str().unwrap(),
            "--ground",
            "6,2,0.1",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap()).unwrap()
    };
    let a = run(&mask, "index");
    let b = run(&masks, "folder");
    assert_eq!(b["segmenter"]["name"], "mask");
    for k in 0..2 {
        let (sa, sb) = (&a["segment_results"][k], &b["segment_results"][k]);
        assert_eq!(sa["label"], sb["label"]);
        assert_eq!(sa["friction"], sb["friction"]);
        assert_eq!(sa["crops"], sb["crops"]);
    }
    assert_eq!(a["costmap"]["width"], 60);
    assert_eq!(a["costmap"]["height"], 40);
    let m = CostMap::load(dir.path().join("index/costmap.yaml")).unwrap();
    assert_eq!(m.cost_at(0.05, 0.0), 255, "under the camera is out of view");
    // the optical axis meets the ground at 1/tan 30° = 1.73 m: the image centre column, which
    // is the left/right boundary, so just left of it is the left segment
    let left = &a["segment_results"][0];
    let costs: Vec<u8> = serde_json::from_value(a["class_costs"].clone()).unwrap();
    let want = if left["outlier"].as_bool().unwrap() {
        255
    } else {
        costs[left["label"].as_u64().unwrap() as usize]
    };
    assert_eq!(m.cost_at(1.73, 0.15), want);
    let layers = std::fs::read_to_string(dir.path().join("index/layers.yaml")).unwrap();
    assert!(
        layers.contains("layer_label.npy") && layers.contains("width: 60"),
        "{layers}"
    );
}

#[test]
fn the_built_in_segmenters_run_on_a_frame() {
    let dir = tempfile::tempdir().unwrap();
    // 256 × 256: four quadrants tiled from four classes' patches
    let tiles: Vec<image::RgbImage> = ["asphalt", "grass", "sand", "tile"]
        .iter()
        .map(|c| image::open(patch(c)).unwrap().to_rgb8())
        .collect();
    let img = image::RgbImage::from_fn(256, 256, |x, y| {
        let q = (x / 128 + 2 * (y / 128)) as usize;
        *tiles[q].get_pixel(x % 64, y % 64)
    });
    let ip = dir.path().join("frame.png");
    img.save(&ip).unwrap();
    for seg in ["slic", "felzenszwalb"] {
        let out = dir.path().join(seg);
        let o = rsnet(&[
            "map",
            ip.to_str().unwrap(),
            "--segmenter",
            seg,
            "--max-segments",
            "8",
            "--crops",
            "2",
            "--backend",
            "cpu",
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{seg}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s: Value =
            serde_json::from_str(String::from_utf8(o.stdout).unwrap().lines().last().unwrap())
                .unwrap();
        assert_eq!(s["segmenter"]["name"], seg);
        let n = s["segments"].as_u64().unwrap();
        assert!((4..=8).contains(&n), "{seg}: {n} segments");
        assert!(s["classified"].as_u64().unwrap() >= 4, "{s}");
        assert!(s["crops"].as_u64().unwrap() <= 2 * n);
        for k in ["segment", "infer", "fuse", "project", "total"] {
            assert!(s["ms"][k].as_f64().unwrap() >= 0.0, "{k}");
        }
        let doc: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("segments.json")).unwrap())
                .unwrap();
        let first = doc["segment_results"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["spread"].is_object())
            .unwrap();
        assert!(first["crops"][0]["side"] == 64, "{first}");
    }
}

#[test]
fn bad_frames_masks_cameras_and_clouds_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (img, _) = two_patch_scene(d, &patch("grass"), &patch("sand"));
    let empty = d.join("empty_masks");
    std::fs::create_dir(&empty).unwrap();
    image::GrayImage::new(128, 64)
        .save(empty.join("0.png"))
        .unwrap();
    let corrupt = d.join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let no_matrix = camera_yaml(
        d,
        "a.yaml",
        &CAMERA.replace("camera_matrix:", "camera_matrx:"),
    );
    let nan = camera_yaml(
        d,
        "b.yaml",
        &CAMERA.replace("data: [100, 0, 64,", "data: [.nan, 0, 64,"),
    );
    let no_pose = camera_yaml(d, "c.yaml", CAMERA.split("pose:").next().unwrap());
    let wrong_size = camera_yaml(
        d,
        "d.yaml",
        &CAMERA.replace("image_width: 128", "image_width: 640"),
    );
    let cam = camera_yaml(d, "cam.yaml", CAMERA);
    let bad_pcd = d.join("c.pcd");
    std::fs::write(&bad_pcd, b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n").unwrap();
    let garbage_ply = d.join("g.ply");
    std::fs::write(&garbage_ply, b"not a ply at all").unwrap();
    let tiny = d.join("tiny.png");
    image::RgbImage::from_pixel(40, 40, image::Rgb([90, 120, 60]))
        .save(&tiny)
        .unwrap();
    let s = |p: &Path| p.display().to_string();
    let cases: Vec<(PathBuf, Vec<String>, Vec<&str>)> = vec![
        (
            img.clone(),
            vec!["--segments".into(), s(&empty)],
            vec!["0.png", "empty"],
        ),
        (
            img.clone(),
            vec!["--segments".into(), s(&corrupt)],
            vec!["corrupt.png"],
        ),
        (
            img.clone(),
            vec!["--camera".into(), s(&no_matrix)],
            vec!["a.yaml", "camera_matrix", "missing"],
        ),
        (
            img.clone(),
            vec!["--camera".into(), s(&nan)],
            vec!["b.yaml", "camera_matrix.data[0]", "finite"],
        ),
        (
            img.clone(),
            vec!["--camera".into(), s(&no_pose)],
            vec!["c.yaml", "pose", "missing"],
        ),
        (
            img.clone(),
            vec!["--camera".into(), s(&wrong_size)],
            vec!["d.yaml", "640×64"],
        ),
        (
            img.clone(),
            vec!["--camera".into(), s(&cam), "--points".into(), s(&bad_pcd)],
            vec!["c.pcd", "\"z\""],
        ),
        (
            img.clone(),
            vec![
                "--camera".into(),
                s(&cam),
                "--points".into(),
                s(&garbage_ply),
            ],
            vec!["g.ply"],
        ),
        (
            img.clone(),
            vec![
                "--segmenter".into(),
                "slic".into(),
                "--segments".into(),
                s(&corrupt),
            ],
            vec!["--segmenter"],
        ),
        (
            tiny.clone(),
            vec![],
            vec!["no usable segment", "64 px crop"],
        ),
    ];
    for (image, extra, msgs) in cases {
        let mut args: Vec<String> = vec!["map".into(), s(&image), "--backend".into(), "cpu".into()];
        args.extend(extra);
        args.extend(["-o".into(), s(&d.join("o"))]);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = rsnet(&a);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{a:?}: {err}");
        assert!(err.contains("rsnet: error: "), "{a:?}: {err}");
        for m in msgs {
            assert!(err.contains(m), "{a:?}: wanted {m:?} in {err}");
        }
        assert!(!err.contains("panicked"), "{err}");
    }
}
