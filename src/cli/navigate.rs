//! `rsnet navigate`: one camera frame → segments → fused patches → maps → ground grid →
//! a Smooth-MPPI plan on it; writes everything `map` writes plus `plan.png`, `overlay.png`
//! and `plan.json`, and prints a JSON summary last.
//!
//! With `--backend gpu` (or `auto` on a hardware adapter) the frame runs as the GPU robot
//! loop ([`crate::gpu_loop`]): network, fusion, costs, the grid and the MPPI iterations in
//! one submission, read back once (the grid and the crops' outputs with it, for the files).
//! `--backend cpu`, `--precision bf16` and `--points` take the host path: perception, then
//! the planner on the grid.

use super::common::{choice, parse_floats};
use super::map::{perceive, PerceptionArgs};
use crate::backend::{self, Backend, BackendChoice};
use crate::error::{Error, Result};
use crate::gpu_loop::{LoopOptions, RobotLoop};
use crate::perception::ground::Projection;
use crate::perception::pipeline::FrameResult;
use crate::perception::render;
use crate::perception::session::MapSession;
use crate::planner::{self, CostMap, MapFormat, Plan, PlannerConfig, State};
use crate::preprocess::{load_image, Rgb8};
use serde_json::{json, Value};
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
    #[arg(long, allow_hyphen_values = true, value_parser = super::common::numbers::<2>)]
    goal: String,
    /// Start pose `x,y,theta` (m, m, rad) in the robot frame.
    #[arg(long, default_value = "0,0,0", allow_hyphen_values = true, value_parser = super::common::numbers::<3>)]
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
    /// Exit with an error (status 1, after the summary) when the plan does not end within
    /// the goal tolerance.
    #[arg(long)]
    require_goal: bool,
    /// Robot limits and critics.
    #[command(flatten)]
    robot: super::robot_args::RobotArgs,
}

/// The longest near field below the camera's view that the blind-zone rule frees (m).
const MAX_BLIND_AHEAD_M: f32 = 3.0;

/// A frame perceived and planned on, by either path.
struct Navigated {
    image: Rgb8,
    frame: FrameResult,
    projection: Projection,
    summary: Value,
    plan: Plan,
    planner: String,
    /// Stage milliseconds for the summary.
    ms: Value,
    /// Bytes read back from the device for the frame (GPU loop only).
    readback_bytes: Option<u64>,
}

fn on_grid(map: &CostMap, start: State, goal: [f32; 2]) -> Result<()> {
    let e = map.extent();
    for (what, x, y) in [("--start", start.x, start.y), ("--goal", goal[0], goal[1])] {
        if !map.contains(x, y) {
            return Err(Error::Input(format!(
                "{what} ({x}, {y}) is off the ground grid (x in [{}, {}), y in [{}, {}) m; see --ground)",
                e[0], e[1], e[2], e[3]
            )));
        }
    }
    Ok(())
}

/// The host path: perception (files written), then the planner on the grid.
fn host_path(a: &Args, start: State, goal: [f32; 2], cfg: &PlannerConfig) -> Result<Navigated> {
    let per = perceive(&a.p, &a.image, MapFormat::Costmap2dPng)?;
    let map = &per.frame.layers.cost;
    on_grid(map, start, goal)?;
    let t_plan = Instant::now();
    // The camera's blind zone: the unknown run straight ahead of the robot.
    let cfg = PlannerConfig {
        blind_ahead: planner::blind_zone::unknown_ahead(map, start, MAX_BLIND_AHEAD_M),
        ..cfg.clone()
    };
    let mut planner = planner::new_planner(a.p.engine.backend, cfg, map)?;
    let mut plan = planner.plan(start, goal)?;
    for _ in 1..a.iters {
        plan = planner.plan(start, goal)?;
    }
    let plan_ms = t_plan.elapsed().as_secs_f64() * 1e3;
    let ms = per.frame.ms;
    Ok(Navigated {
        ms: json!({"segment": ms.segment, "infer": ms.infer, "fuse": ms.fuse,
                   "project": ms.project, "plan": plan_ms}),
        planner: planner.backend(),
        image: per.image,
        frame: per.frame,
        projection: per.projection,
        summary: per.summary,
        plan,
        readback_bytes: None,
    })
}

/// The GPU robot loop, or `None` when `auto` finds no hardware adapter (the host path then
/// runs on the CPU).
fn gpu_path(
    a: &Args,
    start: State,
    goal: [f32; 2],
    cfg: &PlannerConfig,
) -> Result<Option<Navigated>> {
    let plan = a.p.plan()?;
    let image = load_image(&a.image)?;
    let name = a.image.display().to_string();
    let proj = plan.projection(&image, &name, None)?;
    let b = choice(a.p.engine.backend);
    let ctx = backend::gpu_context(b);
    if b == BackendChoice::Auto && ctx.is_err() {
        return Ok(None);
    }
    let weights = a.p.engine.weights.load()?;
    let session = MapSession::new(plan, &weights)?;
    let opts = LoopOptions {
        frame: session.frame_options(proj.clone()),
        planner: cfg.clone(),
        iters: a.iters as usize,
    };
    let mut robot = RobotLoop::on(&weights, b, ctx, opts, (image.width, image.height))?;
    if robot.backend() == Backend::Cpu {
        // Auto: the adapter could not run the loop (the note says why); the host path runs.
        if let Some(n) = robot.note() {
            eprintln!("rsnet: robot loop: {n}");
        }
        return Ok(None);
    }
    match robot.note() {
        Some(n) => eprintln!("rsnet: backend gpu robot loop ({n})"),
        None => eprintln!("rsnet: backend gpu robot loop"),
    }
    on_grid(robot.grid(), start, goal)?;
    let out = robot.step(&image, start, goal, true)?;
    if let Some(n) = &out.note {
        eprintln!("rsnet: {n}");
    }
    let frame = out.frame.expect("saving was asked for");
    for w in &frame.warnings {
        eprintln!("rsnet: warning: {w}");
    }
    let info = session.run_info(&name, out.backend.name());
    let summary = crate::perception::outputs::write_frame_outputs(
        &a.p.out,
        &image,
        &frame,
        session.rules(),
        &info,
        MapFormat::Costmap2dPng,
    )?;
    Ok(Some(Navigated {
        ms: json!({"segment": out.ms.segment, "record": out.ms.host, "device": out.ms.device}),
        planner: robot.planner_backend(),
        image,
        frame,
        projection: proj,
        summary,
        plan: out.plan,
        readback_bytes: Some(out.readback_bytes),
    }))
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
    let cfg = a.robot.apply(PlannerConfig {
        samples: a.samples,
        horizon: a.horizon,
        seed: a.seed,
        best_trajectory: true,
        shift: false,
        ..PlannerConfig::default()
    });
    let gpu_loop = choice(a.p.engine.backend) != BackendChoice::Cpu
        && a.p.engine.precision == super::common::PrecisionArg::F32
        && a.p.points.is_none();
    let nav = match gpu_loop {
        true => match gpu_path(&a, start, goal, &cfg)? {
            Some(n) => n,
            None => host_path(&a, start, goal, &cfg)?,
        },
        false => host_path(&a, start, goal, &cfg)?,
    };
    let (map, plan) = (&nav.frame.layers.cost, &nav.plan);
    let out = &a.p.out;
    planner::plot::plan_picture(
        &out.join("plan.png"),
        map,
        plan,
        start,
        goal,
        "rsnet navigate: plan over the ground cost grid (robot frame)".into(),
    )?;
    let Projection::Camera { camera, .. } = &nav.projection else {
        unreachable!("navigate checked --camera")
    };
    render::overlay_png(
        &out.join("overlay.png"),
        &nav.image,
        &nav.frame.maps,
        camera,
        &plan.trajectory,
        goal,
    )?;
    let plan_doc = json!({
        "dt": cfg.dt, "min_cost": plan.min_cost, "plan_cost": plan.plan_cost,
        "plan_source": plan.source, "reached_goal": plan.reached_goal,
        "distance_to_goal_m": plan.distance_to_goal_m, "turns_back": plan.turns_back,
        "control": plan.control, "controls": plan.controls, "trajectory": plan.trajectory,
        "global_path": plan.global_path,
    });
    crate::io::write_atomic(&out.join("plan.json"), plan_doc.to_string().as_bytes())?;
    let end = plan.trajectory.last().copied().unwrap_or(start);
    let mut ms = nav.ms.clone();
    ms["total"] = json!(t_all.elapsed().as_secs_f64() * 1e3);
    let summary = json!({
        "image": a.image.display().to_string(),
        "backend": nav.summary["backend"],
        "planner": nav.planner,
        "gpu_loop": nav.readback_bytes.is_some(),
        "readback_bytes": nav.readback_bytes,
        "segments": nav.summary["segments"],
        "classified": nav.summary["classified"],
        "crops": nav.summary["crops"],
        "ood_fraction": nav.frame.ood_fraction,
        "warnings": nav.frame.warnings,
        "start": start,
        "goal": goal,
        "trajectory_end": end,
        "distance_to_goal_m": ((end.x - goal[0]).hypot(end.y - goal[1]) * 1000.0).round() / 1000.0,
        "reached_goal": plan.reached_goal,
        "turns_back": plan.turns_back,
        "plan_source": plan.source,
        "min_cost": plan.min_cost,
        "ms": ms,
        "files": {"plan_png": out.join("plan.png").display().to_string(),
                  "overlay_png": out.join("overlay.png").display().to_string(),
                  "plan_json": out.join("plan.json").display().to_string(),
                  "costmap": out.join("costmap.yaml").display().to_string()},
        "control": plan.control,
    });
    println!("{summary}");
    super::robot_args::goal_verdict("navigate", plan, a.require_goal)
}

/// Arguments of `rsnet bench navigate`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Which weights.
    #[command(flatten)]
    weights: super::common::WeightsArgs,
    /// Frame width (pixels).
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Frame height (pixels).
    #[arg(long, default_value_t = 384)]
    height: usize,
    /// Segment budget (a grid of cells is cut so about this many are classified).
    #[arg(long, default_value_t = 32)]
    segments: usize,
    /// Crops per segment.
    #[arg(long, default_value_t = crate::perception::crops::DEFAULT_CROPS)]
    crops: usize,
    /// MPPI iterations per frame.
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Samples K.
    #[arg(long, default_value_t = 1024)]
    samples: usize,
    /// Horizon T.
    #[arg(long, default_value_t = 100)]
    horizon: usize,
    /// Timed frames per path (after one warm-up frame each).
    #[arg(long, default_value_t = 3)]
    frames: usize,
}

/// Runs `rsnet bench navigate`: the same synthetic frame through the GPU robot loop (one
/// submission, one readback of the plan) and through the host round-trip path on the same
/// GPU (network outputs read back, fusion and grid on the CPU, the grid uploaded, a
/// readback per MPPI iteration); median milliseconds per frame and bytes read back.
pub fn bench(a: BenchArgs) -> Result<()> {
    use crate::gpu_loop::{GpuRobotLoop, HostLoop};
    use crate::perception::ground::GroundRect;
    use crate::perception::pipeline::{synthetic_frame, FrameOptions, Segments};
    use crate::perception::{CostRules, MapOptions};
    if a.frames == 0 || a.segments == 0 || a.crops == 0 || a.iters == 0 {
        return Err(Error::Input(
            "--frames, --segments, --crops and --iters must be ≥ 1".into(),
        ));
    }
    let image = synthetic_frame(a.width, a.height)?;
    let weights = a.weights.load()?;
    let labels = weights.meta.labels.clone().unwrap_or_default();
    let patch_px = crate::perception::patch_px(&weights)?;
    // Square cells about the size that gives `segments` of them, each holding the crops.
    let cell = ((a.width * a.height) as f64 / a.segments as f64)
        .sqrt()
        .floor()
        .max(patch_px as f64) as usize;
    let camera = super::map::bench_camera(a.width, a.height)?;
    let opts = LoopOptions {
        frame: FrameOptions {
            segments: Segments::Grid(cell),
            map: MapOptions {
                patch_px,
                crops: a.crops,
                max_segments: a.segments,
                batch: crate::gpu::net::CHUNK_CAP,
            },
            rules: CostRules::for_labels(&labels, &[])?,
            projection: Projection::Camera {
                camera: Box::new(camera),
                grid: GroundRect::ahead(8.0, 4.0, 0.05),
            },
            points: None,
            ground: Default::default(),
        },
        planner: PlannerConfig {
            samples: a.samples,
            horizon: a.horizon,
            shift: false,
            ..PlannerConfig::default()
        },
        iters: a.iters,
    };
    let ctx = crate::gpu::GpuContext::shared()?;
    let size = (a.width, a.height);
    let (start, goal) = (
        State {
            x: 1.0,
            y: 0.0,
            theta: 0.0,
        },
        [6.0, 0.0],
    );
    eprintln!(
        "rsnet bench navigate: {}×{} synthetic frame in {cell} px cells, ≤ {} segments × ≤ {} crops of {patch_px} px, K {} T {} × {} MPPI iterations, on {}",
        a.width,
        a.height,
        a.segments,
        a.crops,
        a.samples,
        a.horizon,
        a.iters,
        ctx.describe()
    );
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mut gpu = GpuRobotLoop::new(&weights, ctx.clone(), opts.clone(), size)?;
    let (mut g_ms, mut g_bytes, mut g_dev) = (Vec::new(), 0, Vec::new());
    let mut crops = 0;
    for i in 0..=a.frames {
        let o = gpu.step(&image, start, goal, false)?;
        if i > 0 {
            g_ms.push(o.ms.total);
            g_dev.push(o.ms.device);
            g_bytes = o.readback_bytes;
        }
    }
    drop(gpu);
    let mut host = HostLoop::new(&weights, BackendChoice::Gpu, opts, size)?;
    let (mut h_ms, mut h_bytes) = (Vec::new(), 0);
    for i in 0..=a.frames {
        let o = host.step(&image, start, goal)?;
        crops = o
            .frame
            .as_ref()
            .map_or(0, |f| f.maps.segments.iter().map(|s| s.crops.len()).sum());
        if i > 0 {
            h_ms.push(o.ms.total);
            h_bytes = o.readback_bytes;
        }
    }
    let out = json!({
        "what": "navigate",
        "device": ctx.describe(),
        "width": a.width, "height": a.height,
        "crops": crops,
        "samples": a.samples, "horizon": a.horizon, "iters": a.iters,
        "frames": a.frames,
        "gpu_loop": {"ms_per_frame": median(g_ms), "device_ms": median(g_dev),
                     "readback_bytes": g_bytes, "submissions": 1},
        "host_round_trip": {"ms_per_frame": median(h_ms), "readback_bytes": h_bytes,
                            "submissions": 1 + a.iters},
    });
    println!("{out}");
    Ok(())
}
