//! `rsnet plan` and `rsnet gridworld` as a user runs them: the JSON they print, the pictures
//! they draw, and their errors.

mod common;

use common::rsnet_status as rsnet;
use rsnet::planner::CostMap;
use std::path::Path;

/// Pixels of exactly this colour in a PNG.
fn count_rgb(png: &Path, rgb: [u8; 3]) -> usize {
    let img = image::open(png).unwrap().to_rgb8();
    img.pixels().filter(|p| p.0 == rgb).count()
}

/// The colours the planner pictures use (src/cli/plan.rs, src/cli/gridworld.rs).
const PLAN_RED: [u8; 3] = [220, 30, 30];
const BEST_BLUE: [u8; 3] = [40, 80, 230];
const GOAL_YELLOW: [u8; 3] = [255, 255, 0];

/// A 4 × 2 m map at 5 cm with a costly band across the middle third.
fn band_map(dir: &Path) -> std::path::PathBuf {
    let mut m = CostMap::new(80, 40, 0.05, [0.0, 0.0]).unwrap();
    for iy in 0..40 {
        for ix in 30..50 {
            m.set(ix, iy, 150);
        }
    }
    let yaml = dir.join("band.yaml");
    m.save(&yaml).unwrap();
    yaml
}

#[test]
fn plan_prints_cpu_backend_threads_and_f32_numbers_and_draws_both_paths() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = band_map(dir.path());
    let png = dir.path().join("plan.png");
    let (code, stdout, stderr) = rsnet(&[
        "plan",
        "--map",
        yaml.to_str().unwrap(),
        "--start",
        "0.3,1.0,0",
        "--goal",
        "3.7,1.0",
        "--backend",
        "cpu",
        "--samples",
        "256",
        "--horizon",
        "40",
        "--iters",
        "3",
        "--plot",
        png.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let line = stdout.trim();
    let j: serde_json::Value = serde_json::from_str(line).unwrap();
    // "backend" reads as in `rsnet infer`; the thread count has its own field.
    assert_eq!(j["backend"], "cpu");
    assert!(j["threads"].as_u64().unwrap() >= 1);
    assert!(j.get("adapter").is_none());
    assert_eq!(
        (j["samples"].as_u64(), j["horizon"].as_u64()),
        (Some(256), Some(40))
    );
    // f32 values print as f32: dt is 0.05, not 0.05000000074505806.
    assert!(line.contains("\"dt\":0.05,"), "{line}");
    let traj = j["trajectory"].as_array().unwrap();
    assert_eq!(traj.len(), 41);
    assert!((traj[0]["x"].as_f64().unwrap() - 0.3).abs() < 1e-6);
    for c in j["controls"].as_array().unwrap() {
        assert!(c["v"].as_f64().unwrap().abs() <= 2.0 + 1e-6);
        assert!(c["w"].as_f64().unwrap().abs() <= 3.0 + 1e-6);
    }
    // The picture: the plan (red) and the best rollout (blue) both drawn, the goal marker, and
    // room for axes and the colour bar beyond the 80 × 40 map.
    let img = image::open(&png).unwrap();
    assert!(
        img.width() > 800 && img.height() > 400,
        "{}x{}",
        img.width(),
        img.height()
    );
    assert!(count_rgb(&png, PLAN_RED) > 100, "plan drawn");
    assert!(count_rgb(&png, BEST_BLUE) > 50, "best rollout drawn");
    assert!(count_rgb(&png, GOAL_YELLOW) > 20, "goal drawn");
}

#[test]
fn plan_bad_arguments_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = band_map(dir.path());
    let y = yaml.to_str().unwrap();
    for (args, expect, want_code) in [
        // a value that does not parse is a usage error (exit 2), like any clap checks
        (vec!["--start", "0.3,1.0", "--goal", "3,1"], "--start", 2),
        (vec!["--start", "0.3,1,0", "--goal", "3,x"], "--goal", 2),
        (
            vec!["--start", "9,1,0", "--goal", "3,1"],
            "outside the map",
            1,
        ),
        (
            // out of the argument's range: a usage error (clap), exit 2
            vec!["--start", "0.3,1,0", "--goal", "3,1", "--iters", "0"],
            "--iters",
            2,
        ),
        (vec!["--start", "0.3,1,0"], "--goal", 2),
    ] {
        let mut all = vec!["plan", "--map", y, "--backend", "cpu"];
        all.extend(&args);
        let (code, stdout, stderr) = rsnet(&all);
        assert_eq!(code, want_code, "{args:?}: {stderr}");
        assert!(stdout.is_empty(), "{args:?}: {stdout}");
        assert!(stderr.contains(expect), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
}

#[test]
fn gridworld_plots_the_chosen_episode_with_both_planners() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("gw.png");
    let (code, stdout, stderr) = rsnet(&[
        "gridworld",
        "--episodes",
        "2",
        "--seed",
        "1",
        "--backend",
        "cpu",
        "--samples",
        "256",
        "--plot",
        png.to_str().unwrap(),
        "--plot-episode",
        "1",
        "--json",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let j: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    for k in ["baseline", "terrain_aware"] {
        let r = j[k]["success_rate"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&r), "{k}: {r}");
    }
    // Geometry-only in blue, terrain-aware in red (src/cli/gridworld.rs), legend swatches too.
    assert!(
        count_rgb(&png, [40, 80, 230]) > 200,
        "geometry-only path drawn"
    );
    assert!(
        count_rgb(&png, [230, 40, 40]) > 200,
        "terrain-aware path drawn"
    );
    let (code, _, stderr) = rsnet(&[
        "gridworld",
        "--episodes",
        "2",
        "--plot",
        png.to_str().unwrap(),
        "--plot-episode",
        "3",
    ]);
    assert_eq!(code, 1);
    assert!(stderr.contains("--plot-episode"), "{stderr}");
}

#[test]
fn plan_on_the_gpu_names_its_adapter_and_agrees_with_the_cpu() {
    if common::gpu().is_none() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let yaml = band_map(dir.path());
    let plan = |backend: &str| -> serde_json::Value {
        let (code, stdout, stderr) = rsnet(&[
            "plan",
            "--map",
            yaml.to_str().unwrap(),
            "--start",
            "0.3,1.0,0",
            "--goal",
            "3.7,1.0",
            "--backend",
            backend,
            "--samples",
            "256",
            "--horizon",
            "40",
            "--iters",
            "2",
        ]);
        assert_eq!(code, 0, "{stderr}");
        serde_json::from_str(stdout.trim()).unwrap()
    };
    let (g, c) = (plan("gpu"), plan("cpu"));
    assert_eq!(g["backend"], "gpu");
    assert!(!g["adapter"].as_str().unwrap().is_empty());
    assert!(g.get("threads").is_none());
    // Same noise on both backends: the same first command up to float reassociation.
    for k in ["v", "w"] {
        let (a, b) = (
            g["control"][k].as_f64().unwrap(),
            c["control"][k].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 1e-3, "{k}: gpu {a} cpu {b}");
    }
}
