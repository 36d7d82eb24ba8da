//! GPU planner against the CPU planner (same seed, same noise): on lavapipe in CI.
mod common;

use rsnet::planner::gridworld::{self as gw, run_episode};
use rsnet::planner::{CostMap, CpuPlanner, GpuPlanner, Planner, PlannerConfig, State, Variant};

fn rel(a: f32, b: f32) -> f32 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-6)
}

/// A map whose costs are continuous along every rollout (free, with the lethal outside far
/// away), so rollout costs must agree to float rounding.
fn free_map() -> CostMap {
    CostMap::new(300, 300, 0.05, [-5.0, -5.0]).unwrap()
}

fn compare_cycles(map: &CostMap, cfg: PlannerConfig, cycles: usize, strict: bool) {
    let Some(ctx) = common::gpu() else { return };
    let mut cpu = CpuPlanner::new(cfg.clone(), map).unwrap();
    let mut gpu = GpuPlanner::new(ctx, cfg.clone(), map).unwrap();
    let mut s = State {
        x: -3.0,
        y: -2.0,
        theta: 0.3,
    };
    let goal = [4.0, 3.0];
    for cyc in 0..cycles {
        let pc = cpu.plan(s, goal).unwrap();
        let pg = gpu.plan(s, goal).unwrap();
        let (cc, cg) = (cpu.costs().to_vec(), gpu.read_costs().unwrap());
        assert_eq!(cc.len(), cfg.samples);
        let worst = cc
            .iter()
            .zip(&cg)
            .map(|(a, b)| rel(*a, *b))
            .fold(0.0, f32::max);
        let within = cc
            .iter()
            .zip(&cg)
            .filter(|(a, b)| rel(**a, **b) <= 1e-4)
            .count();
        eprintln!(
            "cycle {cyc}: worst rel cost diff {worst:.2e}, {within}/{} within 1e-4",
            cfg.samples
        );
        if strict {
            assert!(
                worst <= 1e-4,
                "cycle {cyc}: worst relative cost difference {worst}"
            );
        } else {
            // A cell boundary crossed by one rounding step changes that sample's cost by a
            // whole cell's cost; that may happen to a handful of the K·T steps.
            assert!(
                within as f32 >= 0.99 * cfg.samples as f32,
                "cycle {cyc}: only {within}/{} costs within 1e-4 (worst {worst})",
                cfg.samples
            );
        }
        assert!(
            rel(pc.min_cost, pg.min_cost) <= 1e-4,
            "{} {}",
            pc.min_cost,
            pg.min_cost
        );
        for (t, (a, b)) in pc.controls.iter().zip(&pg.controls).enumerate() {
            assert!(
                (a.v - b.v).abs() <= 1e-3 && (a.w - b.w).abs() <= 1e-3,
                "cycle {cyc} step {t}: cpu {a:?} gpu {b:?}"
            );
        }
        // Drive the CPU's command so both see the same next state.
        s = pc.trajectory[1];
    }
}

#[test]
fn gpu_matches_cpu_smooth_free_map() {
    let cfg = PlannerConfig {
        seed: 11,
        ..PlannerConfig::default()
    };
    compare_cycles(&free_map(), cfg, 4, true);
}

#[test]
fn gpu_matches_cpu_vanilla_odd_sample_count() {
    let cfg = PlannerConfig {
        seed: 3,
        samples: 300,
        horizon: 37,
        variant: Variant::Vanilla,
        sigma_v: 0.8,
        sigma_w: 1.2,
        ..PlannerConfig::default()
    };
    compare_cycles(&free_map(), cfg, 3, true);
}

#[test]
fn gpu_matches_cpu_on_terrain() {
    let mut map = free_map();
    map.fill_rect(-1.0, -3.0, 1.0, 1.0, 180);
    map.fill_rect(1.5, 1.0, 2.5, 4.0, 254);
    map.fill_rect(-4.0, 2.0, -2.0, 4.0, 255);
    let cfg = PlannerConfig {
        seed: 5,
        best_trajectory: true,
        ..PlannerConfig::default()
    };
    compare_cycles(&map, cfg, 3, false);
}

#[test]
fn gpu_closed_loop_avoids_patch() {
    let Some(ctx) = common::gpu() else { return };
    // Fewer samples keep lavapipe quick; the point (terrain-aware detour) still holds.
    let cfg = PlannerConfig {
        samples: 256,
        seed: 1,
        ..PlannerConfig::default()
    };
    let truth = gw::world_map([8.0, 5.0]);
    let mut gpu = GpuPlanner::new(ctx, cfg, &truth).unwrap();
    let ep = run_episode(&mut gpu, &truth, gw::world_start(), gw::world_goal(), 15.0).unwrap();
    assert!(ep.success, "time {} s", ep.time_s);
    assert!(
        ep.patch_distance_m < 0.3,
        "drove {} m on the patch",
        ep.patch_distance_m
    );
}

#[test]
fn gpu_best_trajectory_and_bad_inputs() {
    let Some(ctx) = common::gpu() else { return };
    let map = free_map();
    let cfg = PlannerConfig {
        samples: 64,
        horizon: 10,
        best_trajectory: true,
        ..Default::default()
    };
    let mut gpu = GpuPlanner::new(ctx.clone(), cfg, &map).unwrap();
    let p = gpu.plan(State::default(), [1.0, 0.0]).unwrap();
    let best = p.best_trajectory.expect("requested");
    assert_eq!(best.len(), 11);
    assert!(gpu
        .plan(
            State {
                x: 100.0,
                y: 0.0,
                theta: 0.0
            },
            [1.0, 0.0]
        )
        .is_err());
    assert!(gpu.plan(State::default(), [f32::NAN, 0.0]).is_err());
    let bad = PlannerConfig {
        samples: 0,
        ..Default::default()
    };
    assert!(GpuPlanner::new(ctx, bad, &map).is_err());
}
