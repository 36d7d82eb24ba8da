//! `rsnet gridworld`: the paper's grid world (Fig. 10). A square material patch is placed at
//! random between a fixed start and goal; geometry-only MPPI (its map has no patch) and
//! terrain-aware MPPI (its map has the patch) drive in closed loop on the same seeds.

use crate::cli::BackendArg;
use crate::planner::gridworld::{self as gw, Episode, Summary};
use crate::planner::{plot, CostMap, CpuPlanner, Planner, PlannerConfig};
use crate::{Error, Result};
use std::path::PathBuf;

/// Arguments of `rsnet gridworld`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Episodes (each runs both planners).
    #[arg(long, default_value_t = 20)]
    pub episodes: u32,
    /// Seed of the patch placement and the planners' noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u32,
    /// Where the planners run.
    #[arg(long, value_enum, default_value_t = BackendArg::Auto)]
    pub backend: BackendArg,
    /// Samples K per cycle.
    #[arg(long, default_value_t = 1024)]
    pub samples: usize,
    /// Vanilla MPPI instead of Smooth MPPI.
    #[arg(long)]
    pub vanilla: bool,
    /// Temperature λ (default: the library's).
    #[arg(long)]
    pub lambda: Option<f32>,
    /// Noise std on v (m/s² for Smooth MPPI, m/s for vanilla).
    #[arg(long)]
    pub sigma_v: Option<f32>,
    /// Noise std on ω (rad/s² for Smooth MPPI, rad/s for vanilla).
    #[arg(long)]
    pub sigma_w: Option<f32>,
    /// Terrain weight (cost per metre on a cell of cost 252).
    #[arg(long)]
    pub w_terrain: Option<f32>,
    /// Write a PNG of one episode (--plot-episode): map in metres, cost colour bar, 60 sampled
    /// rollouts, both planners' paths, legend.
    #[arg(long, value_name = "OUT.png")]
    pub plot: Option<PathBuf>,
    /// Which episode --plot shows, 1..=episodes (default: the last).
    #[arg(long, value_name = "N")]
    pub plot_episode: Option<u32>,
    /// Print `{"baseline": {...}, "terrain_aware": {...}}` instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Exit with an error (status 1, after the results) when an episode does not reach the
    /// goal.
    #[arg(long)]
    pub require_goal: bool,
    /// Robot limits and critics.
    #[command(flatten)]
    pub robot: super::robot_args::RobotArgs,
}

/// Runs the grid world.
pub fn run(a: Args) -> Result<()> {
    if a.episodes == 0 {
        return Err(Error::Planner("--episodes must be at least 1".into()));
    }
    let shown = a.plot_episode.unwrap_or(a.episodes);
    if !(1..=a.episodes).contains(&shown) {
        return Err(Error::Input(format!(
            "--plot-episode must be between 1 and --episodes ({}), got {shown}",
            a.episodes
        )));
    }
    let d = if a.vanilla {
        PlannerConfig::vanilla()
    } else {
        PlannerConfig::default()
    };
    let cfg = a.robot.apply(PlannerConfig {
        samples: a.samples,
        seed: a.seed,
        lambda: a.lambda.unwrap_or(d.lambda),
        sigma_v: a.sigma_v.unwrap_or(d.sigma_v),
        sigma_w: a.sigma_w.unwrap_or(d.sigma_w),
        w_terrain: a.w_terrain.unwrap_or(d.w_terrain),
        ..d
    });
    let free = CostMap::new(gw::WORLD_W, gw::WORLD_H, gw::WORLD_RES, [0.0, 0.0])?;
    let mut base = super::common::open_planner(a.backend, cfg.clone(), &free)?;
    let mut aware = super::common::open_planner(a.backend, cfg.clone(), &free)?;
    eprintln!(
        "rsnet gridworld: {} episodes on {}",
        a.episodes,
        base.backend()
    );
    let bar = indicatif::ProgressBar::new(2 * a.episodes as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs  {elapsed} (eta {eta})")
            .expect("static template"),
    );
    let (start, goal) = (gw::world_start(), gw::world_goal());
    let (mut eb, mut ea): (Vec<Episode>, Vec<Episode>) = (Vec::new(), Vec::new());
    let mut shown_map = free.clone();
    for ep in 0..a.episodes {
        let truth = gw::world_map(gw::patch_center(a.seed, ep));
        eb.push(gw::run_episode(
            base.as_mut(),
            &truth,
            start,
            goal,
            gw::TIME_LIMIT_S,
        )?);
        bar.inc(1);
        aware.set_costmap(&truth)?;
        ea.push(gw::run_episode(
            aware.as_mut(),
            &truth,
            start,
            goal,
            gw::TIME_LIMIT_S,
        )?);
        bar.inc(1);
        if ep + 1 == shown {
            shown_map = truth;
        }
    }
    bar.finish_and_clear();
    if let Some(out) = &a.plot {
        // A sample of one cycle's rollouts from the start (CPU planner: same samples).
        let mut cp = CpuPlanner::new(cfg.clone(), &shown_map)?;
        let mut plan_start = start;
        const CYCLES: usize = 20;
        for _ in 0..CYCLES {
            let p = cp.plan(plan_start, goal)?;
            plan_start = p.trajectory[1];
        }
        let n_roll = cfg.samples.min(60);
        let rollouts: Vec<_> = (0..n_roll)
            .map(|i| cp.sample_trajectory(i * (cfg.samples / 60).max(1), plan_start))
            .collect();
        let (b, t) = (&eb[shown as usize - 1], &ea[shown as usize - 1]);
        let outcome = |e: &Episode| {
            if e.success {
                format!(
                    "goal in {:.1} s,\n{:.1} m on the patch, path cost {:.1}",
                    e.time_s, e.patch_distance_m, e.path_cost
                )
            } else if e.entered_lethal {
                "hit an obstacle".to_string()
            } else {
                format!("no goal in {:.0} s", gw::TIME_LIMIT_S)
            }
        };
        let paths = [
            plot::PathSpec {
                poses: &b.path,
                rgb: [40, 80, 230],
                width: 3,
                label: format!("geometry-only: {}", outcome(b)),
            },
            plot::PathSpec {
                poses: &t.path,
                rgb: [230, 40, 40],
                width: 3,
                label: format!("terrain-aware: {}", outcome(t)),
            },
        ];
        let scene = plot::Scene {
            title: format!(
                "Grid world, episode {shown} of {} (seed {}): patch of cost {}, {}",
                a.episodes,
                a.seed,
                gw::PATCH_COST,
                if a.vanilla {
                    "vanilla MPPI"
                } else {
                    "Smooth MPPI"
                }
            ),
            rollouts: &rollouts,
            rollout_label: format!(
                "{n_roll} of {} sampled rollouts\n(terrain-aware, cycle {CYCLES})",
                cfg.samples
            ),
            paths: &paths,
            start: Some(start),
            goal: Some(goal),
            warning: None,
        };
        plot::render(&shown_map, &scene, 960, out)?;
    }
    let (sb, sa) = (Summary::of(&eb), Summary::of(&ea));
    for (name, s) in [("geometry-only", &sb), ("terrain-aware", &sa)] {
        if !s.reached_goal {
            eprintln!(
                "rsnet gridworld: warning: {name}: {:.0} % of episodes did not reach the goal (farthest end {:.2} m from it)",
                100.0 * (1.0 - s.success_rate),
                s.max_distance_to_goal_m
            );
        }
    }
    if a.json {
        // A struct (not json!) keeps the field order, mean_cost last.
        #[derive(serde::Serialize)]
        struct Out<'a> {
            baseline: &'a Summary,
            terrain_aware: &'a Summary,
        }
        let out = Out {
            baseline: &sb,
            terrain_aware: &sa,
        };
        println!("{}", serde_json::to_string(&out).expect("plain data"));
    } else {
        println!(
            "{:<16} {:>8} {:>14} {:>16} {:>10}",
            "planner", "success", "time to goal s", "patch distance m", "path cost"
        );
        for (name, s) in [("geometry-only", &sb), ("terrain-aware", &sa)] {
            println!(
                "{:<16} {:>7.0}% {:>14.2} {:>16.2} {:>10.2}",
                name,
                100.0 * s.success_rate,
                s.mean_time_to_goal_s,
                s.mean_patch_distance_m,
                s.mean_cost
            );
        }
    }
    if a.require_goal && !(sb.reached_goal && sa.reached_goal) {
        return Err(Error::Planner(
            "an episode did not reach the goal (--require-goal)".into(),
        ));
    }
    Ok(())
}
