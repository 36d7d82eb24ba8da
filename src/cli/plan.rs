//! `rsnet plan` (one planning problem → trajectory JSON) and `rsnet bench planner`.

use crate::cli::common::parse_floats;
use crate::cli::BackendArg;
use crate::planner::{self, CostMap, PlannerConfig, State};
use crate::{Error, Result};
use std::path::PathBuf;

/// Arguments of `rsnet plan`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Cost map YAML (ROS map_server style; see the README).
    #[arg(long)]
    pub map: PathBuf,
    /// Start pose `x,y,theta` (m, m, rad).
    #[arg(long, allow_hyphen_values = true)]
    pub start: String,
    /// Goal position `x,y` (m).
    #[arg(long, allow_hyphen_values = true)]
    pub goal: String,
    /// Where to compute.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// Optimisation iterations from the start pose (each is one MPPI cycle, no shift).
    #[arg(long, default_value_t = 30, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    pub iters: usize,
    /// Samples K.
    #[arg(long, default_value_t = 1024)]
    pub samples: usize,
    /// Horizon T (steps of 0.05 s).
    #[arg(long, default_value_t = 100)]
    pub horizon: usize,
    /// Noise seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// Vanilla MPPI instead of Smooth MPPI.
    #[arg(long)]
    pub vanilla: bool,
    /// Also write a PNG of the map, the best rollout and the plan.
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// Arguments of `rsnet bench planner`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Where to run.
    #[arg(long, value_enum, default_value_t = BackendArg::Cpu)]
    pub backend: BackendArg,
    /// Samples K.
    #[arg(long, default_value_t = 1024)]
    pub samples: usize,
    /// Horizon T.
    #[arg(long, default_value_t = 100)]
    pub horizon: usize,
    /// Timed cycles (after 10 warm-up cycles).
    #[arg(long, default_value_t = 200, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=100_000))]
    pub iters: usize,
}

/// Runs `rsnet plan`.
pub fn run(a: Args) -> Result<()> {
    let map = CostMap::load(&a.map)?;
    let s = parse_floats(&a.start, 3, "start")?;
    let g = parse_floats(&a.goal, 2, "goal")?;
    let start = State {
        x: s[0],
        y: s[1],
        theta: s[2],
    };
    let goal = [g[0], g[1]];
    if a.iters == 0 {
        return Err(Error::Planner("--iters must be at least 1".into()));
    }
    let cfg = PlannerConfig {
        samples: a.samples,
        horizon: a.horizon,
        seed: a.seed,
        best_trajectory: true,
        shift: false,
        ..if a.vanilla {
            PlannerConfig::vanilla()
        } else {
            PlannerConfig::default()
        }
    };
    let mut p = planner::new_planner(a.backend, cfg.clone(), &map)?;
    eprintln!(
        "rsnet plan: {} on {}",
        planner::cpu::variant_name(cfg.variant),
        p.backend()
    );
    let mut plan = p.plan(start, goal)?;
    for _ in 1..a.iters {
        plan = p.plan(start, goal)?;
    }
    if let Some(out) = &a.plot {
        let best = plan.best_trajectory.clone().unwrap_or_default();
        planner::plot::render(
            &map,
            &[best],
            &[planner::plot::PathSpec {
                poses: &plan.trajectory,
                rgb: [220, 30, 30],
            }],
            Some(start),
            Some(goal),
            800,
            out,
        )?;
    }
    let json = serde_json::json!({
        "backend": p.backend(),
        "variant": planner::cpu::variant_name(cfg.variant),
        "dt": cfg.dt,
        "min_cost": plan.min_cost,
        "control": plan.control,
        "controls": plan.controls,
        "trajectory": plan.trajectory,
    });
    println!("{json}");
    Ok(())
}

/// Runs `rsnet bench planner`: the mean wall time of one full cycle (rollout, weights,
/// update and the read-back of the control sequence) on the benchmark problem.
pub fn bench(a: BenchArgs) -> Result<()> {
    let map = planner::gridworld::bench_map();
    let (start, goal) = planner::gridworld::bench_start_goal();
    let cfg = PlannerConfig {
        samples: a.samples,
        horizon: a.horizon,
        ..PlannerConfig::default()
    };
    if a.iters == 0 {
        return Err(Error::Planner("--iters must be at least 1".into()));
    }
    let mut p = planner::new_planner(a.backend, cfg, &map)?;
    let backend = p.backend();
    eprintln!(
        "rsnet bench planner: {backend}, K={} T={}",
        a.samples, a.horizon
    );
    for _ in 0..10 {
        p.plan(start, goal)?;
    }
    let mut times = Vec::with_capacity(a.iters);
    for _ in 0..a.iters {
        let t0 = std::time::Instant::now();
        std::hint::black_box(p.plan(start, goal)?);
        times.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    // A struct keeps the field order (what, backend, samples, horizon, …, ms_per_cycle).
    #[derive(serde::Serialize)]
    struct Out {
        what: &'static str,
        backend: String,
        samples: usize,
        horizon: usize,
        iters: usize,
        min_ms: f64,
        median_ms: f64,
        ms_per_cycle: f64,
    }
    let out = Out {
        what: "planner",
        backend,
        samples: a.samples,
        horizon: a.horizon,
        iters: a.iters,
        min_ms: times[0],
        median_ms: median,
        ms_per_cycle: mean,
    };
    println!("{}", serde_json::to_string(&out).expect("plain data"));
    Ok(())
}
