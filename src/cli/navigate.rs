//! `rsnet navigate`: one camera frame → segments → fused patches → maps → ground grid →
//! a Smooth-MPPI plan on it; writes everything `map` writes plus `plan.png`, `overlay.png`
//! and `plan.json`, and prints a JSON summary last.

use super::common::parse_floats;
use super::map::{perceive, PerceptionArgs};
use crate::error::{Error, Result};
use crate::perception::ground::Projection;
use crate::perception::render;
use crate::planner::{self, MapFormat, PlannerConfig, State};
use serde_json::json;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `rsnet navigate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    p: PerceptionArgs,
    /// The camera frame (PNG or JPEG).
    #[arg(value_name = "IMAGE")]
    image: PathBuf,
    /// Goal `x,y` in the robot frame (m); must lie on the ground grid.
    #[arg(long, allow_hyphen_values = true)]
    goal: String,
    /// Start pose `x,y,theta` (m, m, rad) in the robot frame.
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true)]
    start: String,
    /// MPPI iterations from the start pose.
    #[arg(long, default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..=10000))]
    iters: u32,
    /// Samples K.
    #[arg(long, default_value_t = 1024)]
    samples: usize,
    /// Horizon T (steps of 0.05 s).
    #[arg(long, default_value_t = 100)]
    horizon: usize,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    seed: u32,
}

/// Runs `rsnet navigate`.
pub fn run(a: Args) -> Result<()> {
    let t_all = Instant::now();
    if a.p.camera.is_none() {
        return Err(Error::Input(
            "navigate needs --camera CAM.yaml (the plan is on the ground the camera sees)".into(),
        ));
    }
    let s = parse_floats(&a.start, 3, "start")?;
    let g = parse_floats(&a.goal, 2, "goal")?;
    let start = State {
        x: s[0],
        y: s[1],
        theta: s[2],
    };
    let goal = [g[0], g[1]];
    let per = perceive(&a.p, &a.image, MapFormat::Costmap2dPng)?;
    let map = &per.frame.layers.cost;
    let e = map.extent();
    for (what, x, y) in [("--start", start.x, start.y), ("--goal", goal[0], goal[1])] {
        if !map.contains(x, y) {
            return Err(Error::Input(format!(
                "{what} ({x}, {y}) is off the ground grid (x in [{}, {}), y in [{}, {}) m; see --ground)",
                e[0], e[1], e[2], e[3]
            )));
        }
    }
    let cfg = PlannerConfig {
        samples: a.samples,
        horizon: a.horizon,
        seed: a.seed,
        best_trajectory: true,
        shift: false,
        ..PlannerConfig::default()
    };
    let t_plan = Instant::now();
    let mut planner = planner::new_planner(a.p.engine.backend, cfg.clone(), map)?;
    let mut plan = planner.plan(start, goal)?;
    for _ in 1..a.iters {
        plan = planner.plan(start, goal)?;
    }
    let plan_ms = t_plan.elapsed().as_secs_f64() * 1e3;
    let out = &a.p.out;
    render::plan_png(
        &out.join("plan.png"),
        map,
        &plan.trajectory,
        plan.best_trajectory.as_deref(),
        start,
        goal,
    )?;
    let Projection::Camera { camera, .. } = &per.projection else {
        unreachable!("navigate checked --camera")
    };
    render::overlay_png(
        &out.join("overlay.png"),
        &per.image,
        &per.frame.maps,
        camera,
        &plan.trajectory,
        goal,
    )?;
    let plan_doc = json!({
        "dt": cfg.dt, "min_cost": plan.min_cost, "control": plan.control,
        "controls": plan.controls, "trajectory": plan.trajectory,
    });
    crate::io::write_atomic(&out.join("plan.json"), plan_doc.to_string().as_bytes())?;
    let ms = per.frame.ms;
    let end = plan.trajectory.last().copied().unwrap_or(start);
    let summary = json!({
        "image": a.image.display().to_string(),
        "backend": per.summary["backend"],
        "planner": planner.backend(),
        "segments": per.summary["segments"],
        "classified": per.summary["classified"],
        "crops": per.summary["crops"],
        "ood_fraction": per.frame.ood_fraction,
        "warnings": per.frame.warnings,
        "start": start,
        "goal": goal,
        "trajectory_end": end,
        "distance_to_goal_m": ((end.x - goal[0]).hypot(end.y - goal[1]) * 1000.0).round() / 1000.0,
        "min_cost": plan.min_cost,
        "ms": {"segment": ms.segment, "infer": ms.infer, "fuse": ms.fuse, "project": ms.project,
               "plan": plan_ms, "total": t_all.elapsed().as_secs_f64() * 1e3},
        "files": {"plan_png": out.join("plan.png").display().to_string(),
                  "overlay_png": out.join("overlay.png").display().to_string(),
                  "plan_json": out.join("plan.json").display().to_string(),
                  "costmap": out.join("costmap.yaml").display().to_string()},
        "control": plan.control,
    });
    println!("{summary}");
    Ok(())
}
