//! `rsnet plan` (one planning problem → trajectory JSON) and `rsnet bench planner`.

use crate::cli::common::parse_floats;
use crate::cli::BackendArg;
use crate::planner::{self, CostMap, PlannerConfig, State, Variant};
use crate::{Error, Result};
use std::path::PathBuf;

/// Arguments of `rsnet plan`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Cost map YAML (ROS map_server style; see the README).
    #[arg(long)]
    pub map: PathBuf,
    /// Start pose `x,y,theta` (m, m, rad).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::common::numbers::<3>)]
    pub start: String,
    /// Goal position `x,y` (m).
    #[arg(long, allow_hyphen_values = true, value_parser = crate::cli::common::numbers::<2>)]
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
    /// Also write a PNG of the map (axes in metres, cost colour bar), the best rollout, the
    /// plan, start and goal.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Exit with an error (status 1, after the JSON) when the plan does not end within the
    /// goal tolerance.
    #[arg(long)]
    pub require_goal: bool,
    /// Robot limits and critics.
    #[command(flatten)]
    pub robot: super::robot_args::RobotArgs,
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
    let cfg = a.robot.apply(PlannerConfig {
        samples: a.samples,
        horizon: a.horizon,
        seed: a.seed,
        best_trajectory: true,
        shift: false,
        ..PlannerConfig::for_variant(if a.vanilla {
            Variant::Vanilla
        } else {
            Variant::Smooth
        })
    });
    let mut p = super::common::open_planner(a.backend, cfg.clone(), &map)?;
    eprintln!(
        "rsnet plan: {} on {}",
        planner::cpu::variant_name(cfg.variant),
        p.backend()
    );
    let mut plan = p.plan(start, goal)?;
    for _ in 1..a.iters {
        plan = p.plan(start, goal)?;
    }
    let desc = p.backend();
    let backend = BackendFields::of(&desc);
    if let Some(out) = &a.plot {
        let map_name = a
            .map
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let title = format!(
            "rsnet plan on {map_name}: {}, K = {}, T = {} × {} s, {} iterations",
            variant_title(cfg.variant),
            cfg.samples,
            cfg.horizon,
            cfg.dt,
            a.iters
        );
        planner::plot::plan_picture(out, &map, &plan, start, goal, title)?;
    }
    // A struct keeps the field order; serde_json prints its f32 fields as f32 (`0.05`).
    #[derive(serde::Serialize)]
    struct Out<'a> {
        #[serde(flatten)]
        backend: BackendFields<'a>,
        variant: &'static str,
        samples: usize,
        horizon: usize,
        iters: usize,
        dt: f32,
        min_cost: f32,
        plan_cost: Option<f32>,
        plan_source: planner::PlanSource,
        reached_goal: bool,
        distance_to_goal_m: f32,
        turns_back: bool,
        control: planner::Control,
        controls: &'a [planner::Control],
        trajectory: &'a [State],
        #[serde(skip_serializing_if = "Option::is_none")]
        global_path: Option<&'a [[f32; 2]]>,
    }
    let out = Out {
        backend,
        variant: planner::cpu::variant_name(cfg.variant),
        samples: cfg.samples,
        horizon: cfg.horizon,
        iters: a.iters,
        dt: cfg.dt,
        min_cost: plan.min_cost,
        plan_cost: Some(plan.plan_cost).filter(|c| c.is_finite()),
        plan_source: plan.source,
        reached_goal: plan.reached_goal,
        distance_to_goal_m: plan.distance_to_goal_m,
        turns_back: plan.turns_back,
        control: plan.control,
        controls: &plan.controls,
        trajectory: &plan.trajectory,
        global_path: plan.global_path.as_deref(),
    };
    let json = serde_json::to_string(&out).expect("plain data");
    println!("{json}");
    super::robot_args::goal_verdict("plan", &plan, a.require_goal)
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
    let mut p = super::common::open_planner(a.backend, cfg, &map)?;
    let desc = p.backend();
    eprintln!(
        "rsnet bench planner: {desc}, K={} T={}",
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
    struct Out<'a> {
        what: &'static str,
        #[serde(flatten)]
        backend: BackendFields<'a>,
        samples: usize,
        horizon: usize,
        iters: usize,
        min_ms: f64,
        median_ms: f64,
        ms_per_cycle: f64,
        /// CPU: the rollout kernel chosen and each candidate's time (`autotune::Choice`).
        #[serde(skip_serializing_if = "Option::is_none")]
        kernel: Option<serde_json::Value>,
    }
    let choice = planner::cpu::Kernel::choice_for(a.samples, a.horizon);
    if let Some(c) = &choice {
        eprintln!("rsnet bench planner: rollout kernel {}", c.how.summary());
    }
    let out = Out {
        what: "planner",
        backend: BackendFields::of(&desc),
        samples: a.samples,
        horizon: a.horizon,
        iters: a.iters,
        min_ms: times[0],
        median_ms: median,
        ms_per_cycle: mean,
        kernel: choice.map(|c| c.how.to_json()),
    };
    println!("{}", serde_json::to_string(&out).expect("plain data"));
    Ok(())
}

/// `"backend": "cpu"` or `"gpu"` as `rsnet infer` prints it, plus `"threads"` (CPU) or
/// `"adapter"` (GPU), from the planner's one-line description (`cpu (2 threads)`,
/// `gpu <adapter>`).
#[derive(serde::Serialize, Debug, PartialEq)]
pub(crate) struct BackendFields<'a> {
    backend: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    threads: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    adapter: Option<&'a str>,
}

impl<'a> BackendFields<'a> {
    pub(crate) fn of(desc: &'a str) -> BackendFields<'a> {
        match desc.strip_prefix("gpu") {
            Some(rest) => BackendFields {
                backend: "gpu",
                threads: None,
                adapter: Some(rest.trim()).filter(|s| !s.is_empty()),
            },
            None => BackendFields {
                backend: "cpu",
                threads: Some(rayon::current_num_threads()),
                adapter: None,
            },
        }
    }
}

/// The variant's name in a picture's title.
fn variant_title(v: planner::Variant) -> &'static str {
    match v {
        planner::Variant::Smooth => "Smooth MPPI",
        planner::Variant::Vanilla => "vanilla MPPI",
    }
}

#[cfg(test)]
mod tests {
    use super::BackendFields;

    #[test]
    fn backend_fields_split_the_planner_description() {
        let cpu = BackendFields::of("cpu (2 threads)");
        assert_eq!(cpu.backend, "cpu");
        assert_eq!(cpu.threads, Some(rayon::current_num_threads()));
        assert_eq!(cpu.adapter, None);
        let gpu = BackendFields::of("gpu NVIDIA H100 (Vulkan)");
        assert_eq!(
            (gpu.backend, gpu.threads, gpu.adapter),
            ("gpu", None, Some("NVIDIA H100 (Vulkan)"))
        );
    }
}
