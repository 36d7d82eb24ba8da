//! GPU planner against the CPU planner (same seed, same noise): on lavapipe in CI.
//!
//! Tolerances (docs/gpu.md, "Tolerances and fast math"): rollout costs within 1e-4
//! relative per sample on a map without cell edges (all of them) and on terrain (99 % of
//! them: a step that lands on the other side of a cell edge by one rounding takes that
//! cell's whole cost), the minimum cost within 1e-4, controls within 1e-3 absolute, the
//! named cost terms within 4 ulp of their Rust twins. The rollout's only approximable
//! operations are one division (ln_poly) and sqrt, a few ulp under Metal's fast math, so
//! the noise — and everything after it — moves by ~1e-6 relative, 100× inside these. No
//! assert depends on which of two near-equal samples is the best one (the best index is
//! checked only on costs with a clear minimum), and the all-NaN case is decided on bits.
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

// --- Failures: an error or a CPU fallback, never a plan of zeros ---------------------------

use rsnet::gpu::kernel::KernelKey;
use rsnet::gpu::pipelines::Pipelines;
use rsnet::gpu::ShaderChecks;
use rsnet::gpu::{FailureKind, GpuContext};
use rsnet::planner::gpu_kernels::MPPI_ROLLOUT;
use rsnet::planner::{new_planner_on, Plan};
use rsnet::{BackendChoice, Error};
use std::sync::Arc;

fn small_cfg() -> PlannerConfig {
    PlannerConfig {
        samples: 256,
        horizon: 30,
        seed: 4,
        ..PlannerConfig::default()
    }
}

const START: State = State {
    x: -3.0,
    y: -2.0,
    theta: 0.3,
};

/// A private device other tests do not share (these tests break it).
fn private_ctx() -> Option<Arc<GpuContext>> {
    common::gpu()?;
    Some(Arc::new(GpuContext::new().unwrap()))
}

fn close(a: &Plan, b: &Plan) {
    assert!((a.min_cost - b.min_cost).abs() <= 1e-4 * a.min_cost.abs().max(1.0));
    for (x, y) in a.controls.iter().zip(&b.controls) {
        assert!(
            (x.v - y.v).abs() <= 1e-3 && (x.w - y.w).abs() <= 1e-3,
            "{x:?} {y:?}"
        );
    }
}

#[test]
fn trusted_and_checked_planner_shaders_both_match_the_cpu() {
    // The planner's kernels compiled without runtime checks (the default) and with them:
    // the same plans as the CPU planner, and the same rollout costs as each other.
    let Some(ctx) = common::gpu() else { return };
    let map = free_map();
    let cfg = small_cfg();
    let goal = [4.0, 3.0];
    let mut cpu = CpuPlanner::new(cfg.clone(), &map).unwrap();
    let want = cpu.plan(START, goal).unwrap();
    let mut costs = Vec::new();
    for checks in [ShaderChecks::Trusted, ShaderChecks::Checked] {
        let mut g =
            GpuPlanner::with_pipelines(ctx.clone(), cfg.clone(), &map, Pipelines::new(checks))
                .unwrap();
        close(&g.plan(START, goal).unwrap(), &want);
        costs.push(g.read_costs().unwrap());
    }
    let worst = costs[0]
        .iter()
        .zip(&costs[1])
        .map(|(a, b)| rel(*a, *b))
        .fold(0.0, f32::max);
    eprintln!("trusted vs checked planner: worst rel cost diff {worst:.2e}");
    assert!(worst <= 1e-6, "{worst}");
}

#[test]
fn a_pipeline_that_fails_to_build_is_an_error_and_auto_plans_on_the_cpu() {
    let Some(ctx) = common::gpu() else { return };
    let mut pipes = Pipelines::default();
    pipes.override_source(
        KernelKey::of(&MPPI_ROLLOUT),
        "@compute @workgroup_size(64) fn mppi_rollout() { let x: f32 = 1u; }".into(),
    );
    let err = GpuPlanner::with_pipelines(ctx, small_cfg(), &free_map(), pipes)
        .err()
        .expect("a planner with a broken pipeline must not be built");
    eprintln!("broken pipeline: {err}");
    assert_eq!(err.gpu_kind(), Some(FailureKind::Other), "{err}");
}

#[test]
fn a_lost_device_is_an_error_under_gpu_and_a_cpu_fallback_under_auto() {
    let Some(ctx) = private_ctx() else { return };
    let map = free_map();
    let cfg = small_cfg();
    let goal = [4.0, 3.0];
    let mut forced =
        new_planner_on(BackendChoice::Gpu, Ok(ctx.clone()), cfg.clone(), &map).unwrap();
    let mut auto = new_planner_on(BackendChoice::Auto, Ok(ctx.clone()), cfg.clone(), &map).unwrap();
    let mut cpu = CpuPlanner::new(cfg.clone(), &map).unwrap();
    assert!(auto.backend().starts_with("gpu"), "{}", auto.backend());
    let first = auto.plan(START, goal).unwrap();
    assert!(first.note.is_none());
    close(&first, &cpu.plan(START, goal).unwrap());
    forced.plan(START, goal).unwrap();

    ctx.device.destroy();
    let err = forced
        .plan(START, goal)
        .expect_err("a lost device must not plan");
    eprintln!("gpu after destroy: {err}");
    assert!(matches!(err, Error::Gpu(_)));
    assert_eq!(err.gpu_kind(), Some(FailureKind::DeviceLost), "{err}");

    let s1 = first.trajectory[1];
    let redone = auto.plan(s1, goal).unwrap();
    let note = redone.note.clone().expect("the fallback says so");
    eprintln!("auto after destroy: {note}");
    assert!(
        note.contains("device lost") && note.contains("CPU"),
        "{note}"
    );
    assert!(auto.backend().starts_with("cpu"), "{}", auto.backend());
    assert_eq!(auto.note(), Some(note.as_str()));
    // The CPU took over the warm start: the same plan the CPU planner makes, not zeros.
    let want = cpu.plan(s1, goal).unwrap();
    assert!(want.controls.iter().any(|c| c.v.abs() > 0.1));
    close(&redone, &want);
    let next = auto.plan(redone.trajectory[1], goal).unwrap();
    assert!(next.note.is_none());

    // A planner made on the lost device: an error under Gpu, the CPU (with why) under Auto.
    assert!(new_planner_on(BackendChoice::Gpu, Ok(ctx.clone()), cfg.clone(), &map).is_err());
    let late = new_planner_on(BackendChoice::Auto, Ok(ctx), cfg, &map).unwrap();
    assert!(late.backend().starts_with("cpu"));
    let why = late.note().unwrap();
    assert!(
        why.contains("cannot run the planner") && why.contains("CPU"),
        "{why}"
    );
}

#[test]
fn a_gpu_that_does_not_answer_times_out_and_auto_moves_to_the_cpu() {
    let Some(ctx) = private_ctx() else { return };
    let map = free_map();
    // Enough work that lavapipe cannot finish a cycle within the 1 ms allowed.
    let cfg = PlannerConfig {
        samples: 1 << 16,
        horizon: 100,
        ..PlannerConfig::default()
    };
    let mut auto = new_planner_on(BackendChoice::Auto, Ok(ctx.clone()), cfg.clone(), &map).unwrap();
    ctx.set_timeout(std::time::Duration::from_millis(1));
    let p = auto.plan(START, [4.0, 3.0]).unwrap();
    let note = p.note.expect("fell back");
    eprintln!("auto after a timeout: {note}");
    assert!(note.contains("timed out"), "{note}");
    assert!(ctx.is_hung() && auto.backend().starts_with("cpu"));
    // A hung device is not used again: an error at once under Gpu.
    let err = GpuPlanner::new(ctx, cfg, &map).err().unwrap();
    assert_eq!(err.gpu_kind(), Some(FailureKind::Timeout), "{err}");
}

#[test]
fn the_best_sample_index_is_exact_above_2_pow_23_and_in_range_when_costs_are_nan() {
    let Some(ctx) = common::gpu() else { return };
    // Sample indices above 2^23 are not even representable as f32; as float bits, indices
    // below 2^23 are subnormals a GPU may flush to zero. The index travels as a u32.
    let k = (1usize << 23) + 7;
    let best = (1usize << 23) + 4;
    let mut costs = vec![5.0f32; k];
    costs[best] = 1.0;
    let mut actions = vec![0.0f32; 2 * k];
    actions[best] = 0.75; // v channel, t = 0
    actions[k + best] = -0.5; // ω channel
    let (stats, out) = rsnet::planner::gpu::weights_and_update(&ctx, &costs, &actions, 1).unwrap();
    assert_eq!(stats.best as usize, best);
    assert_eq!(stats.min_cost, 1.0);
    assert_eq!((out[2], out[3]), (0.75, -0.5), "the best sample's actions");
    // The weights at the planner's largest sample count, 2^20: Σ = 1 + (K − 1)·e^−4 and the
    // new v is the best sample's 0.75 weighted by 1/Σ. (Not checked at 2^23 + 7, beyond
    // what the planner accepts: lavapipe's sum of the weights comes out wrong there — 65514
    // instead of K for equal costs — while 2^22 is right; left for a real-GPU check.)
    let k = 1usize << 20;
    let best = k - 3;
    let mut costs = vec![5.0f32; k];
    costs[best] = 1.0;
    let mut actions = vec![0.0f32; 2 * k];
    actions[best] = 0.75;
    let (stats, out) = rsnet::planner::gpu::weights_and_update(&ctx, &costs, &actions, 1).unwrap();
    assert_eq!(stats.best as usize, best);
    let sum = 1.0 + (k - 1) as f64 * (-4.0f64).exp();
    assert!(
        (stats.weight_sum as f64 - sum).abs() <= 1e-3 * sum,
        "{}",
        stats.weight_sum
    );
    assert!(
        (out[0] as f64 - 0.75 / sum).abs() <= 1e-3 * (0.75 / sum),
        "{}",
        out[0]
    );

    let costs = vec![f32::NAN; 300];
    let actions: Vec<f32> = (0..2 * 2 * 300).map(|i| i as f32).collect();
    let (stats, out) = rsnet::planner::gpu::weights_and_update(&ctx, &costs, &actions, 2).unwrap();
    assert_eq!(
        stats.best, 0,
        "no finite cost: sample 0, never an index past the end"
    );
    // Sample 0's actions: out[2T + t·2 + ch] = actions[(ch·T + t)·K + 0].
    assert_eq!(&out[4..8], &[0.0, 600.0, 300.0, 900.0]);
}

#[test]
fn each_wgsl_cost_term_equals_its_rust_twin() {
    use rsnet::planner::config::GpuParams;
    use rsnet::planner::cost;
    let Some(ctx) = common::gpu() else { return };
    let cfg = PlannerConfig::default();
    let table = cfg.cell_cost_table();
    let p = GpuParams {
        dt: cfg.dt,
        w_goal: cfg.w_goal,
        w_terminal: cfg.w_terminal,
        w_smooth: 1.7,
        w_forward: 5.0,
        w_twirl: 0.3,
        w_heading: 2.0,
        goal_cos: 0.6,
        goal_sin: -0.8,
        heading_radius: 0.6,
        goal_tol: 0.25,
        w_stop: 4.5,
        w_path_follow: 3.0,
        w_path_align: 0.7,
        path_stride: 10,
        ..GpuParams::default()
    };
    let (dv, dw, d, dist) = (0.3f32, -0.45f32, 2.75f32, 0.0731f32);
    let (v, w, near, sn, cs) = (-0.37f32, 1.3f32, 0.41f32, 0.28f32, -0.96f32);
    let vf = 0.52f32;
    let probe = format!(
        "{}\n@group(0) @binding(7) var<storage, read_write> probe: array<f32>;
@compute @workgroup_size(1)
fn probe_costs() {{
    probe[0] = smoothness_cost({dv:?}, {dw:?});
    probe[1] = goal_cost({d:?});
    probe[2] = terminal_cost({d:?});
    for (var c = 0u; c < 256u; c++) {{
        probe[3u + c] = terrain_cost(c, {dist:?});
        probe[259u + c] = lethal_unknown_cost(c);
    }}
    probe[515] = prefer_forward_cost({v:?});
    probe[516] = prefer_forward_cost({vf:?});
    probe[517] = twirling_cost({w:?});
    probe[518] = goal_heading_cost({near:?}, {sn:?}, {cs:?});
    probe[519] = goal_heading_cost({d:?}, {sn:?}, {cs:?});
    probe[520] = arrival(0.0, {near:?});
    probe[521] = arrival(0.0, 0.2);
    probe[522] = stop_at_goal_cost(1.0, {v:?}, {w:?});
    probe[523] = until_arrived(2.5, 1.0);
    probe[524] = path_follow_cost({d:?});
    probe[525] = path_align_cost({sn:?}, {cs:?}, 0.6, 0.8, 0.5);
}}",
        KernelKey::of(&MPPI_ROLLOUT).source()
    );
    let got = run_probe(&ctx, &probe, &p, &table, 526);
    // Equal up to a few roundings: a driver may fuse a multiply-add, and in fast-math mode
    // (Metal) reassociate a three-factor product; 4 ulp (f32 ε = 1.19e-7) covers both.
    let same = |g: f32, w: f32, what: &str| {
        assert!(
            (g - w).abs() <= 4.0 * f32::EPSILON * w.abs(),
            "{what}: wgsl {g} rust {w}"
        );
    };
    same(
        got[0],
        cost::smoothness_cost(p.w_smooth, dv, dw),
        "smoothness",
    );
    same(got[1], cost::goal_cost(p.w_goal, d, p.dt), "goal");
    same(got[2], cost::terminal_cost(p.w_terminal, d), "terminal");
    assert!(got[0] > 0.0 && got[1] > 0.0 && got[2] > 0.0);
    for c in 0..256 {
        let t = cost::terrain_cost(cost::terrain_per_metre(&table, c), dist);
        same(got[3 + c], t, &format!("terrain, cell {c}"));
        let l = cost::lethal_unknown_cost(&table, c);
        assert_eq!(got[259 + c], l, "lethal/unknown, cell {c}");
    }
    // The critics, each against its Rust twin, with values that make each one count.
    same(
        got[515],
        cost::prefer_forward_cost(p.w_forward, v, p.dt),
        "prefer forward",
    );
    assert!(got[515] > 0.0);
    assert_eq!(got[516], 0.0, "driving forward costs nothing");
    same(
        got[517],
        cost::twirling_cost(p.w_twirl, w, p.dt),
        "twirling",
    );
    let heading = |d: f32| {
        cost::goal_heading_cost(
            p.w_heading,
            d,
            p.heading_radius,
            sn,
            cs,
            p.goal_sin,
            p.goal_cos,
            p.dt,
        )
    };
    same(got[518], heading(near), "goal heading");
    assert!(got[518] > 0.0);
    assert_eq!(got[519], heading(d), "goal heading far from the goal");
    assert_eq!(got[519], 0.0);
    assert_eq!(
        (got[520], got[521]),
        (
            cost::arrival(0.0f32, near, p.goal_tol),
            cost::arrival(0.0f32, 0.2, p.goal_tol)
        )
    );
    assert_eq!((got[520], got[521]), (0.0, 1.0));
    same(
        got[522],
        cost::stop_at_goal_cost(p.w_stop, 1.0, v, w, p.dt),
        "stop",
    );
    assert!(got[522] > 0.0);
    assert_eq!(got[523], 0.0);
    same(
        got[524],
        cost::path_follow_cost(p.w_path_follow, d),
        "path follow",
    );
    same(
        got[525],
        cost::path_align_cost(p.w_path_align, sn, cs, 0.6, 0.8, 0.5),
        "path align",
    );
    assert!(got[525] > 0.0);
}

/// Runs a one-invocation probe kernel over the rollout's uniform block and cost table.
fn run_probe(
    ctx: &GpuContext,
    src: &str,
    p: &rsnet::planner::config::GpuParams,
    table: &[f32; 512],
    floats: usize,
) -> Vec<f32> {
    use wgpu::util::DeviceExt;
    let d = &ctx.device;
    let module = d.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("probe"),
        source: wgpu::ShaderSource::Wgsl(src.into()),
    });
    let pipe = d.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("probe"),
        layout: None,
        module: &module,
        entry_point: Some("probe_costs"),
        compilation_options: Default::default(),
        cache: None,
    });
    let init = |c: &[u8], u| {
        d.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: None,
            contents: c,
            usage: u,
        })
    };
    let params = init(bytemuck::bytes_of(p), wgpu::BufferUsages::UNIFORM);
    let lut = init(bytemuck::cast_slice(table), wgpu::BufferUsages::STORAGE);
    let out = init(
        &vec![0u8; floats * 4],
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
    );
    let read = d.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (floats * 4) as u64,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bg = d.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &pipe.get_bind_group_layout(0),
        entries: &[
            wgpu::BindGroupEntry {
                binding: 0,
                resource: params.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 3,
                resource: lut.as_entire_binding(),
            },
            wgpu::BindGroupEntry {
                binding: 7,
                resource: out.as_entire_binding(),
            },
        ],
    });
    let mut enc = d.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }
    enc.copy_buffer_to_buffer(&out, 0, &read, 0, (floats * 4) as u64);
    ctx.queue.submit([enc.finish()]);
    let bytes = rsnet::gpu::failure::read_mapped(ctx, &read, (floats * 4) as u64).unwrap();
    bytemuck::pod_collect_to_vec(&bytes)
}
