//! `rsnet navigate` end to end on a scene built here: a camera frame of two terrains (its
//! left half sand, its right half grass, from test-subset patches), a ROS camera file, a goal
//! ahead. The summary comes last with the control, min_cost and per-stage milliseconds; the
//! plan heads for the goal; plan.png and overlay.png are written; a goal off the grid and a
//! missing camera are clear errors.

mod common;

use common::{patch, rsnet};
use serde_json::Value;
use std::path::{Path, PathBuf};

fn scene(dir: &Path) -> (PathBuf, PathBuf) {
    let (a, b) = (
        image::open(patch("sand")).unwrap().to_rgb8(),
        image::open(patch("grass")).unwrap().to_rgb8(),
    );
    let img = image::RgbImage::from_fn(320, 192, |x, y| {
        if x < 160 {
            *a.get_pixel(x % 64, y % 64)
        } else {
            *b.get_pixel(x % 64, y % 64)
        }
    });
    let ip = dir.join("frame.png");
    img.save(&ip).unwrap();
    let cam = dir.join("cam.yaml");
    std::fs::write(
        &cam,
        "image_width: 320\nimage_height: 192\ncamera_matrix: {rows: 3, cols: 3, data: [250, 0, 160, 0, 250, 96, 0, 0, 1]}\n\
         distortion_model: plumb_bob\ndistortion_coefficients: {rows: 1, cols: 5, data: [0, 0, 0, 0, 0]}\n\
         pose: {translation: [0, 0, 1.0], quaternion: [0, 0.2588190, 0, 0.9659258]}\n",
    )
    .unwrap();
    (ip, cam)
}

#[test]
fn navigate_plans_from_a_frame_and_draws_it() {
    let dir = tempfile::tempdir().unwrap();
    let (ip, cam) = scene(dir.path());
    let out = dir.path().join("nav");
    let o = rsnet(&[
        "navigate",
        ip.to_str().unwrap(),
        "--camera",
        cam.to_str().unwrap(),
        "--ground",
        "6,2,0.05",
        "--goal",
        "4,0",
        "--backend",
        "cpu",
        "--iters",
        "20",
        "--samples",
        "256",
        "--crops",
        "2",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let last = String::from_utf8(o.stdout)
        .unwrap()
        .lines()
        .last()
        .unwrap()
        .to_string();
    let s: Value = serde_json::from_str(&last).unwrap();
    let v = s["control"]["v"].as_f64().unwrap();
    assert!(
        v > 0.0 && v <= 2.0,
        "drives forward towards a goal ahead: {s}"
    );
    assert!(s["min_cost"].as_f64().unwrap().is_finite());
    for k in ["segment", "infer", "fuse", "project", "plan", "total"] {
        assert!(s["ms"][k].as_f64().unwrap() >= 0.0, "ms.{k}: {s}");
    }
    // the plan ends nearer the goal than the start is
    let end = &s["trajectory_end"];
    let d = (end["x"].as_f64().unwrap() - 4.0).hypot(end["y"].as_f64().unwrap());
    assert!(d < 3.0, "{s}");
    for f in [
        "plan.png",
        "overlay.png",
        "plan.json",
        "costmap.yaml",
        "layers.yaml",
        "overview.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let ov = image::open(out.join("overlay.png")).unwrap();
    assert!(ov.width() > 320);
    // the summary is the last line and the key order puts control last
    assert!(last.trim_end().ends_with('}') && last.contains("\"control\""));
}

#[test]
fn navigate_refuses_a_goal_off_the_grid_and_a_missing_camera() {
    let dir = tempfile::tempdir().unwrap();
    let (ip, cam) = scene(dir.path());
    let out = dir.path().join("nav");
    let o = rsnet(&[
        "navigate",
        ip.to_str().unwrap(),
        "--camera",
        cam.to_str().unwrap(),
        "--ground",
        "6,2,0.05",
        "--goal",
        "10,0",
        "--backend",
        "cpu",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("--goal (10, 0) is off the ground grid"), "{e}");
    let o = rsnet(&[
        "navigate",
        ip.to_str().unwrap(),
        "--goal",
        "1,0",
        "--backend",
        "cpu",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("navigate needs --camera"));
}
