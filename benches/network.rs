//! Network throughput: groups `cpu` (f32), `cpu-bf16` and `gpu` × batch {1, 16, 64}, end to end (input upload
//! and readback included; throughput in patches/s as criterion's elements/s), plus
//! `gpu-kernel`: the GPU time of the passes from timestamp queries, where the adapter has them.
//!
//! Short by default (10 samples, 1 s warm-up, 3 s measurement). On a CPU adapter (lavapipe)
//! the GPU groups run at the 64² input and batches {1, 16} only — lavapipe takes seconds a
//! patch at 224² — unless `RSNET_BENCH_FULL=1`. `RSNET_BENCH_INPUT` overrides the input side
//! (default 224), `RSNET_BENCH_BATCHES` the batches (default `1,16,64`).
//!
//!     cargo bench --bench network
//!     RSNET_BENCH_BATCHES=64 cargo bench --bench network -- gpu

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rsnet::engine::{Backend, BackendChoice, Engine};
use std::time::{Duration, Instant};

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn batches() -> Vec<usize> {
    std::env::var("RSNET_BENCH_BATCHES")
        .unwrap_or_else(|_| "1,16,64".into())
        .split(',')
        .filter_map(|b| b.trim().parse().ok())
        .collect()
}

fn input(batch: usize, side: usize) -> Vec<f32> {
    (0..batch * 3 * side * side)
        .map(|i| ((i * 2654435761) % 1000) as f32 / 500.0 - 1.0)
        .collect()
}

fn engine(choice: BackendChoice, side: usize) -> Option<Engine> {
    let w = rsnet::weights::seeded(0, side).expect("seeded weights");
    match Engine::new(w, choice) {
        Ok(e) => Some(e),
        Err(e) => {
            eprintln!("skipping: {e}");
            None
        }
    }
}

fn bench(c: &mut Criterion) {
    let full = std::env::var("RSNET_BENCH_FULL").is_ok_and(|v| v == "1");
    let side = env_usize("RSNET_BENCH_INPUT", 224);
    let batches = batches();

    if let Some(mut e) = engine(BackendChoice::Cpu, side) {
        let mut g = c.benchmark_group(format!("network/cpu/{side}"));
        for &b in &batches {
            let x = input(b, side);
            g.throughput(Throughput::Elements(b as u64));
            g.bench_with_input(BenchmarkId::from_parameter(b), &b, |bn, &b| {
                bn.iter(|| e.run_tensor(&x, b).unwrap())
            });
        }
        g.finish();
    }

    // The same in bf16 (AMX tiles, else AVX-512 BF16); skipped where the CPU has neither.
    let w = rsnet::weights::seeded(0, side).expect("seeded weights");
    match Engine::with_precision(w, BackendChoice::Cpu, rsnet::cpu::Precision::Bf16) {
        Err(e) => eprintln!("skipping network/cpu-bf16: {e}"),
        Ok(mut e) => {
            let mut g = c.benchmark_group(format!("network/cpu-bf16/{side}"));
            for &b in &batches {
                let x = input(b, side);
                g.throughput(Throughput::Elements(b as u64));
                g.bench_with_input(BenchmarkId::from_parameter(b), &b, |bn, &b| {
                    bn.iter(|| e.run_tensor(&x, b).unwrap())
                });
            }
            g.finish();
        }
    }

    let cpu_adapter = rsnet::gpu::GpuContext::shared()
        .map(|c| c.info.device_type == wgpu::DeviceType::Cpu)
        .unwrap_or(false);
    let (gside, gbatches): (usize, Vec<usize>) = if cpu_adapter && !full {
        eprintln!("GPU adapter is a CPU driver: GPU groups at 64², batches ≤ 16 (RSNET_BENCH_FULL=1 for all)");
        (64, batches.iter().copied().filter(|&b| b <= 16).collect())
    } else {
        (side, batches.clone())
    };
    let Some(mut e) = engine(BackendChoice::Gpu, gside) else {
        return;
    };
    assert_eq!(e.backend(), Backend::Gpu);
    eprintln!("GPU: {}", e.note().unwrap_or(""));
    let mut g = c.benchmark_group(format!("network/gpu/{gside}"));
    for &b in &gbatches {
        let x = input(b, gside);
        g.throughput(Throughput::Elements(b as u64));
        g.bench_with_input(BenchmarkId::from_parameter(b), &b, |bn, &b| {
            bn.iter(|| e.run_tensor(&x, b).unwrap())
        });
    }
    g.finish();

    if e.run_tensor(&input(1, gside), 1).is_ok()
        && e.gpu_stats().and_then(|s| s.kernel_ms).is_none()
    {
        eprintln!("no timestamp queries on this adapter: no gpu-kernel group");
        return;
    }
    let mut g = c.benchmark_group(format!("network/gpu-kernel/{gside}"));
    for &b in &gbatches {
        let x = input(b, gside);
        g.throughput(Throughput::Elements(b as u64));
        g.bench_with_input(BenchmarkId::from_parameter(b), &b, |bn, &b| {
            bn.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    let t = Instant::now();
                    e.run_tensor(&x, b).unwrap();
                    let ms = e.gpu_stats().and_then(|s| s.kernel_ms);
                    total += ms.map_or(t.elapsed(), |m| Duration::from_secs_f64(m / 1e3));
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = bench
}
criterion_main!(benches);
