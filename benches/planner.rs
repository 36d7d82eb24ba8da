//! Criterion benchmark of one Smooth-MPPI cycle (K = 1024, T = 100) on the benchmark problem
//! (`rsnet bench planner` prints the same figure as JSON), on the kernel the CPU planner picks
//! (by timing them) and on each other one this CPU runs. The GPU case runs when an adapter exists.
use criterion::{criterion_group, criterion_main, Criterion};
use rsnet::planner::cpu::KERNELS;
use rsnet::planner::gridworld::{bench_map, bench_start_goal};
use rsnet::planner::{CpuPlanner, GpuPlanner, Planner, PlannerConfig};

fn cycle(c: &mut Criterion) {
    let map = bench_map();
    let (start, goal) = bench_start_goal();
    let cfg = PlannerConfig::default();
    let mut cpu = CpuPlanner::new(cfg.clone(), &map).expect("cpu planner");
    c.bench_function("smppi_cycle_cpu_1024x100", |b| {
        b.iter(|| cpu.plan(start, goal).expect("plan"))
    });
    // Every other rollout kernel this CPU runs (all plan the same; only the time differs).
    for kernel in KERNELS {
        if !kernel.available() || kernel == cpu.kernel() {
            continue;
        }
        let mut other = CpuPlanner::with_kernel(cfg.clone(), &map, kernel).expect("planner");
        c.bench_function(
            &format!("smppi_cycle_cpu_{}_1024x100", kernel.name()),
            |b| b.iter(|| other.plan(start, goal).expect("plan")),
        );
    }
    match rsnet::gpu::GpuContext::shared() {
        Ok(ctx) => {
            let mut gpu = GpuPlanner::new(ctx, cfg, &map).expect("gpu planner");
            c.bench_function("smppi_cycle_gpu_1024x100", |b| {
                b.iter(|| gpu.plan(start, goal).expect("plan"))
            });
        }
        Err(e) => eprintln!("no GPU, skipping the GPU case: {e}"),
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = cycle
}
criterion_main!(benches);
