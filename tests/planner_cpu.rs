//! CPU planner: closed loop in the grid world, lethal cells, detour-or-through, bad inputs.

use rsnet::planner::costmap::{INSCRIBED, LETHAL};
use rsnet::planner::gridworld::{self as gw, run_episode};
use rsnet::planner::{CostMap, CpuPlanner, Planner, PlannerConfig, State, Variant};
use rsnet::Error;

fn free_world() -> CostMap {
    CostMap::new(gw::WORLD_W, gw::WORLD_H, gw::WORLD_RES, [0.0, 0.0]).unwrap()
}

#[test]
fn reaches_goal_in_empty_map_smooth_and_vanilla() {
    let map = free_world();
    for variant in [Variant::Smooth, Variant::Vanilla] {
        let cfg = match variant {
            Variant::Smooth => PlannerConfig::default(),
            Variant::Vanilla => PlannerConfig::vanilla(),
        };
        let mut p = CpuPlanner::new(cfg, &map).unwrap();
        let ep = run_episode(&mut p, &map, gw::world_start(), gw::world_goal(), 20.0).unwrap();
        assert!(
            ep.success,
            "{variant:?}: not at the goal after {} s",
            ep.time_s
        );
        // 13 m at ≤ 2 m/s is at least 6.5 s; a sane planner is not much slower.
        assert!(
            ep.time_s > 6.4 && ep.time_s < 10.0,
            "{variant:?}: {} s",
            ep.time_s
        );
        let len: f32 = ep
            .path
            .windows(2)
            .map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt())
            .sum();
        assert!(
            len < 14.5,
            "{variant:?}: path of {len} m for a 13 m straight line"
        );
    }
}

#[test]
fn never_enters_lethal_cells() {
    // A lethal wall across the straight line, with room to pass above and below.
    let mut map = free_world();
    map.fill_rect(7.5, 2.5, 8.5, 7.5, LETHAL);
    map.fill_rect(7.3, 2.3, 8.7, 7.7, INSCRIBED);
    map.fill_rect(7.5, 2.5, 8.5, 7.5, LETHAL);
    let mut p = CpuPlanner::new(
        PlannerConfig {
            seed: 4,
            ..Default::default()
        },
        &map,
    )
    .unwrap();
    let ep = run_episode(&mut p, &map, gw::world_start(), gw::world_goal(), 25.0).unwrap();
    assert!(!ep.entered_lethal, "entered a lethal cell");
    for s in &ep.path {
        assert!(
            map.cost_at(s.x, s.y) < INSCRIBED,
            "pose {s:?} is in a lethal cell"
        );
    }
    assert!(ep.success, "did not get around the wall in {} s", ep.time_s);
}

#[test]
fn detours_around_costly_patch_when_detour_is_cheap() {
    // A 3 m patch of cost 200 centred on the straight line.
    let truth = gw::world_map([8.0, 5.0]);
    let cfg = PlannerConfig {
        seed: 2,
        ..Default::default()
    };
    let mut aware = CpuPlanner::new(cfg.clone(), &truth).unwrap();
    let ea = run_episode(
        &mut aware,
        &truth,
        gw::world_start(),
        gw::world_goal(),
        20.0,
    )
    .unwrap();
    let mut blind = CpuPlanner::new(cfg, &free_world()).unwrap();
    let eb = run_episode(
        &mut blind,
        &truth,
        gw::world_start(),
        gw::world_goal(),
        20.0,
    )
    .unwrap();
    assert!(ea.success && eb.success);
    assert!(
        ea.patch_distance_m < 0.3,
        "terrain-aware drove {} m on the patch",
        ea.patch_distance_m
    );
    assert!(
        eb.patch_distance_m > 2.5,
        "geometry-only drove only {} m on it",
        eb.patch_distance_m
    );
    assert!(
        ea.path_cost < eb.path_cost,
        "{} vs {}",
        ea.path_cost,
        eb.path_cost
    );
}

#[test]
fn goes_through_patch_when_detour_is_expensive() {
    // A 1 m wide band of mild cost (40) across nearly the whole map: going around means
    // ~9 m of extra driving, crossing costs w_terrain·40/252 ≈ 1.3 per metre.
    let mut map = free_world();
    map.fill_rect(7.5, 0.3, 8.5, 9.7, 40);
    let mut p = CpuPlanner::new(
        PlannerConfig {
            seed: 6,
            ..Default::default()
        },
        &map,
    )
    .unwrap();
    let ep = run_episode(&mut p, &map, gw::world_start(), gw::world_goal(), 20.0).unwrap();
    assert!(ep.success, "not at the goal after {} s", ep.time_s);
    assert!(
        ep.patch_distance_m > 0.9 && ep.patch_distance_m < 1.6,
        "crossed {} m of the 1 m band",
        ep.patch_distance_m
    );
    let y_max = ep.path.iter().map(|s| s.y).fold(f32::MIN, f32::max);
    let y_min = ep.path.iter().map(|s| s.y).fold(f32::MAX, f32::min);
    assert!(
        y_max < 8.0 && y_min > 2.0,
        "went around: y in [{y_min}, {y_max}]"
    );
}

#[test]
fn same_seed_same_plan_different_seed_different_plan() {
    let map = free_world();
    let s = gw::world_start();
    let plan = |seed| {
        let mut p = CpuPlanner::new(
            PlannerConfig {
                seed,
                ..Default::default()
            },
            &map,
        )
        .unwrap();
        p.plan(s, gw::world_goal()).unwrap()
    };
    let (a, b, c) = (plan(1), plan(1), plan(2));
    assert_eq!(a.controls, b.controls);
    assert_ne!(a.controls, c.controls);
    assert_eq!(a.trajectory.len(), 101);
    assert!(a.control.v.abs() <= 2.0 && a.control.w.abs() <= 3.0);
}

#[test]
fn warm_start_shifts_and_reset_forgets() {
    let map = free_world();
    let cfg = PlannerConfig {
        samples: 128,
        ..Default::default()
    };
    let mut p = CpuPlanner::new(cfg, &map).unwrap();
    let s = gw::world_start();
    let first = p.plan(s, gw::world_goal()).unwrap();
    let second = p.plan(s, gw::world_goal()).unwrap();
    assert_eq!((first.cycle, second.cycle), (0, 1));
    p.reset();
    let again = p.plan(s, gw::world_goal()).unwrap();
    assert_eq!(again.cycle, 0);
    assert_eq!(again.controls, first.controls);
}

fn planner_err(r: rsnet::Result<impl Sized>) -> String {
    match r {
        Err(Error::Planner(m)) => m,
        Err(e) => panic!("expected a planner error, got {e}"),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn bad_inputs_are_clear_errors() {
    let map = free_world();
    let cfg = |f: fn(&mut PlannerConfig)| {
        let mut c = PlannerConfig::default();
        f(&mut c);
        c
    };
    assert!(planner_err(CpuPlanner::new(cfg(|c| c.samples = 0), &map)).contains("samples"));
    assert!(planner_err(CpuPlanner::new(cfg(|c| c.horizon = 0), &map)).contains("horizon"));
    assert!(planner_err(CpuPlanner::new(cfg(|c| c.lambda = 0.0), &map)).contains("lambda"));
    assert!(planner_err(CpuPlanner::new(cfg(|c| c.dt = f32::NAN), &map)).contains("dt"));
    assert!(planner_err(CpuPlanner::new(cfg(|c| c.sigma_v = -1.0), &map)).contains("sigma_v"));
    let mut p = CpuPlanner::new(
        PlannerConfig {
            samples: 32,
            ..Default::default()
        },
        &map,
    )
    .unwrap();
    let m = planner_err(p.plan(
        State {
            x: -1.0,
            y: 5.0,
            theta: 0.0,
        },
        [10.0, 5.0],
    ));
    assert!(m.contains("outside the map"), "{m}");
    let m = planner_err(p.plan(gw::world_start(), [f32::NAN, 5.0]));
    assert!(m.contains("goal"), "{m}");
    let m = planner_err(p.plan(
        State {
            x: 1.0,
            y: 1.0,
            theta: f32::INFINITY,
        },
        [10.0, 5.0],
    ));
    assert!(m.contains("state"), "{m}");
    assert!(planner_err(CostMap::new(0, 10, 0.1, [0.0, 0.0])).contains("cell"));
    assert!(planner_err(CostMap::new(10, 10, f32::NAN, [0.0, 0.0])).contains("resolution"));
}
