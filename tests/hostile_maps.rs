//! Hostile cost maps and planner arguments: each `rsnet plan` run (under an address-space
//! limit) must be refused with exit 1 and a message naming the problem and the limit, within
//! a bound on peak memory — and the planner must never print a non-finite command.

#[path = "hostile_support/mod.rs"]
mod support;

use rsnet::planner::{CostMap, CpuPlanner, Planner, PlannerConfig, State};
use std::path::{Path, PathBuf};
use support::*;

/// A 64 × 64 map of 5-cm cells (3.2 m a side) saved as `dir/map.yaml` + `map.png`.
fn map(dir: &Path) -> PathBuf {
    let mut m = CostMap::new(64, 64, 0.05, [0.0, 0.0]).unwrap();
    m.fill_rect(1.0, 1.0, 1.4, 2.0, 120);
    let p = dir.join("map.yaml");
    m.save(&p).unwrap();
    p
}

fn plan(map: &Path, goal: &str, extra: &[&str]) -> Outcome {
    let mut args: Vec<std::ffi::OsString> = vec!["plan".into(), "--map".into(), map.into()];
    let defaults = [
        ("--start", "0.5,0.5,0"),
        ("--goal", goal),
        ("--backend", "cpu"),
        ("--samples", "64"),
        ("--horizon", "20"),
        ("--iters", "2"),
    ];
    for (flag, value) in defaults {
        if !extra.contains(&flag) {
            args.push(flag.into());
            args.push(value.into());
        }
    }
    args.extend(extra.iter().map(|a| a.into()));
    run_capped(&args, AS_LIMIT, 60)
}

#[test]
fn a_goal_on_the_map_plans_with_finite_commands() {
    let d = tempfile::tempdir().unwrap();
    let o = plan(&map(d.path()), "2.5,2.5", &[]);
    assert_eq!(o.code, Some(0), "{}", o.stderr);
    let v: serde_json::Value = serde_json::from_str(o.stdout.trim()).unwrap();
    let controls = v["controls"].as_array().unwrap();
    assert_eq!(controls.len(), 20);
    for c in controls {
        assert!(c["v"].as_f64().unwrap().is_finite() && c["w"].as_f64().unwrap().is_finite());
    }
    assert!(o.peak_kib < PEAK_LIMIT_KIB, "{} KiB", o.peak_kib);
}

#[test]
fn goals_off_the_map_are_refused_with_its_extent() {
    let d = tempfile::tempdir().unwrap();
    let m = map(d.path());
    // Just off the 3.2-m map (once clamped to the edge in silence, exit 0).
    plan(&m, "10,1.6", &[]).refused(&["goal (10, 1.6) is outside the map", "x in [0, 3.2)"]);
    // Far off: f32 overflow in the goal cost once made every command NaN, exit 0.
    plan(&m, "1e20,1e20", &[])
        .refused(&["goal (100000000000000000000, 100000000000000000000) is outside the map"]);
    // a non-finite value does not parse: a usage error (exit 2), as every bad flag value
    plan(&m, "nan,1", &[]).usage_error(&["'nan,1' for '--goal", "must be 2 finite"]);
    plan(&m, "inf,1", &[]).usage_error(&["'inf,1' for '--goal", "must be 2 finite"]);
}

#[test]
fn the_library_never_returns_a_non_finite_plan() {
    let m = CostMap::new(64, 64, 0.05, [0.0, 0.0]).unwrap();
    let start = State {
        x: 0.5,
        y: 0.5,
        theta: 0.0,
    };
    let mut p = CpuPlanner::new(
        PlannerConfig {
            samples: 32,
            horizon: 10,
            ..Default::default()
        },
        &m,
    )
    .unwrap();
    for goal in [[1e20, 1e20], [f32::NAN, 1.0], [-1e-3, 1.0], [3.2, 1.0]] {
        let e = p.plan(start, goal).unwrap_err().to_string();
        assert!(e.contains("goal"), "{goal:?}: {e}");
    }
    let plan = p.plan(start, [3.1, 3.1]).unwrap();
    assert!(plan
        .controls
        .iter()
        .all(|c| c.v.is_finite() && c.w.is_finite()));
    // Weights beyond the range that keeps every cost finite are refused with the limit.
    for (cfg, needle) in [
        (
            PlannerConfig {
                w_goal: 1e30,
                ..Default::default()
            },
            "w_goal must be finite, >= 0 and <= 1000000",
        ),
        (
            PlannerConfig {
                lambda: f32::NAN,
                ..Default::default()
            },
            "lambda must be finite",
        ),
        (
            PlannerConfig {
                sigma_v: f32::INFINITY,
                ..Default::default()
            },
            "sigma_v",
        ),
        (
            PlannerConfig {
                dt: 1e9,
                ..Default::default()
            },
            "dt must be finite, > 0 and <= 10",
        ),
        (
            PlannerConfig {
                v_max: -1.0,
                ..Default::default()
            },
            "v_max must be finite, > 0",
        ),
        (
            PlannerConfig {
                samples: 1 << 20,
                horizon: 1 << 16,
                ..Default::default()
            },
            "samples × horizon = 1048576 × 65536 = 68719476736 exceeds 33554432",
        ),
    ] {
        let e = CpuPlanner::new(cfg, &m).err().expect("refused").to_string();
        assert!(e.contains(needle), "{e}");
    }
}

#[test]
fn products_of_valid_sizes_are_refused_before_allocating() {
    let d = tempfile::tempdir().unwrap();
    let m = map(d.path());
    // Each within its own maximum; together 512 GiB of rollout buffers.
    plan(
        &m,
        "2.5,2.5",
        &["--samples", "1048576", "--horizon", "65536"],
    )
    .refused(&["samples × horizon", "exceeds 33554432"]);
    plan(&m, "2.5,2.5", &["--samples", "0"]).refused(&["samples must be at least 1"]);
    plan(&m, "2.5,2.5", &["--samples", "2000000"]).refused(&["samples 2000000 exceeds 1048576"]);
    // Iterations are bounded by the argument parser (usage error, exit 2).
    let o = plan(&m, "2.5,2.5", &["--iters", "100000000000"]);
    assert_eq!(o.code, Some(2), "{}", o.stderr);
    assert!(o.stderr.contains("100000"), "{}", o.stderr);
}

#[test]
fn map_files_are_read_within_limits() {
    let d = tempfile::tempdir().unwrap();
    let m = map(d.path());
    let yaml = std::fs::read_to_string(&m).unwrap();
    // The image is a device: refused, not read until memory runs out.
    let dev = write(
        d.path(),
        "dev.yaml",
        yaml.replace("image: map.png", "image: /dev/zero")
            .as_bytes(),
    );
    plan(&dev, "2.5,2.5", &[]).refused(&["map image /dev/zero", "not a regular file"]);
    // A 50-MB YAML list: over the YAML size limit before it is parsed.
    let mut big = yaml.clone();
    big.push_str("terrain_costs: [");
    big.push_str(&"1, ".repeat(17_000_000));
    big.push_str("1]\n");
    let bigp = write(d.path(), "big.yaml", big.as_bytes());
    plan(&bigp, "2.5,2.5", &[]).refused(&["map YAML", "big.yaml", "over the limit of 1.0 MiB"]);
    // 400 KB nested 200 000 deep: refused by the pre-scan, before the YAML parser.
    let deep = format!("{yaml}x: {}\n", "[".repeat(200_000));
    let deepp = write(d.path(), "deep.yaml", deep.as_bytes());
    plan(&deepp, "2.5,2.5", &[]).refused(&["deep.yaml", "more than the 8 a map file may"]);
    let blocks = format!("{yaml}x:\n{}1\n", "- ".repeat(200_000));
    let blockp = write(d.path(), "blocks.yaml", blocks.as_bytes());
    plan(&blockp, "2.5,2.5", &[]).refused(&["blocks.yaml", "levels deep"]);
    // Billion laughs.
    let laughs = format!(
        "{yaml}a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\nc: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b]\nd: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c]\ne: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d]\nf: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e]\ng: [*f, *f, *f, *f, *f, *f, *f, *f, *f]\n"
    );
    let laughp = write(d.path(), "laughs.yaml", laughs.as_bytes());
    plan(&laughp, "2.5,2.5", &[]).refused(&["laughs.yaml"]);
    // An image path with a terminal escape is quoted, not printed raw.
    let esc = write(
        d.path(),
        "esc.yaml",
        yaml.replace("image: map.png", "image: \"a\\e[2J.png\"")
            .as_bytes(),
    );
    let e = plan(&esc, "2.5,2.5", &[])
        .refused(&["\\u{1b}[2J"])
        .to_string();
    assert!(!e.contains('\x1b'), "{e}");
    // A resolution that puts the map's edge beyond any coordinate the planner can square.
    let far = write(
        d.path(),
        "far.yaml",
        yaml.replace("resolution: 0.05", "resolution: 1e30")
            .as_bytes(),
    );
    plan(&far, "2.5,2.5", &[]).refused(&["beyond ±10000000 m"]);
}

#[test]
fn the_png_instead_of_the_yaml_names_the_yaml() {
    let d = tempfile::tempdir().unwrap();
    let m = map(d.path());
    let png = d.path().join("map.png");
    let e = plan(&png, "2.5,2.5", &[])
        .refused(&["map YAML", "map.png", "is an image", "map.yaml beside it"])
        .to_string();
    assert!(!e.contains("valid UTF-8"), "{e}");
    // Without a YAML beside it, the message still says what --map takes.
    std::fs::remove_file(&m).unwrap();
    plan(&png, "2.5,2.5", &[]).refused(&["is an image, but the map is given by its YAML file"]);
    let bin = write(d.path(), "bin.yaml", &[0xff, 0xfe, 0x00, 0x01]);
    plan(&bin, "2.5,2.5", &[]).refused(&["not UTF-8", "expected the map's YAML"]);
}
