//! `rsnet bench network`: throughput of the spectral network; the last line is JSON.

use super::common::{open_engine, EngineArgs};
use crate::error::Result;
use std::time::Instant;

/// Arguments of `rsnet bench network`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    engine: EngineArgs,
    /// Patches per batch.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u32).range(1..=4096))]
    batch: u32,
    /// Timed iterations (after one warm-up).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=100_000))]
    iters: u32,
}

/// Peak resident memory of this process, in MiB (Linux; None elsewhere).
pub fn peak_rss_mib() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Runs the benchmark.
pub fn run(a: Args) -> Result<()> {
    let w = a.engine.weights.load()?;
    let shapes = w.params.shapes();
    let mut engine = open_engine(w, a.engine.backend)?;
    let b = a.batch as usize;
    let s = engine.input_size();
    // A deterministic non-constant input (values do not change the work done).
    let input: Vec<f32> = (0..b * 3 * s * s)
        .map(|i| ((i * 2654435761) % 1000) as f32 / 500.0 - 1.0)
        .collect();
    engine.run_tensor(&input, b)?;
    let mut times = Vec::with_capacity(a.iters as usize);
    let mut kernel = Vec::new();
    let mut backend = engine.backend();
    for _ in 0..a.iters {
        let t = Instant::now();
        let out = std::hint::black_box(engine.run_tensor(&input, b)?);
        times.push(t.elapsed().as_secs_f64());
        backend = out.backend;
        if let Some(ms) = engine.gpu_stats().and_then(|s| s.kernel_ms) {
            kernel.push(ms);
        }
    }
    times.sort_by(f64::total_cmp);
    kernel.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let stats = engine.gpu_stats();
    let gflop = shapes.flops_per_patch() * b as f64 / 1e9;
    let out = serde_json::json!({
        "what": "network",
        "backend": backend.name(),
        "backend_note": engine.note(),
        "batch": b,
        "input_size": s,
        "iters": a.iters,
        "ms_per_batch": median * 1e3,
        "ms_per_batch_min": times[0] * 1e3,
        "patches_per_s": b as f64 / median,
        "gflop_per_s": gflop / median,
        // GPU only: dispatches in one forward pass, passes (chunks) per batch, and the
        // median GPU time of the passes from timestamp queries (null without them).
        "dispatches_per_pass": stats.map(|s| s.dispatches_per_pass),
        "passes_per_batch": stats.map(|s| s.passes),
        "kernel_ms": kernel.get(kernel.len() / 2),
        "kernel_patches_per_s": kernel.get(kernel.len() / 2).map(|ms| b as f64 / (ms / 1e3)),
        "threads": rayon::current_num_threads(),
        "avx512": crate::cpu::gemm::has_avx512(),
        "peak_rss_mib": peak_rss_mib(),
    });
    println!("{out}");
    Ok(())
}
