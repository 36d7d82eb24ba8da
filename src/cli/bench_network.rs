//! `rsnet bench network`: throughput of the spectral network; the last line is JSON.

use super::common::EngineArgs;
use crate::cpu::profile::{self, Family, Profile};
use crate::cpu::{Bf16Kernel, Precision};
use crate::engine::{BackendChoice, Engine};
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
    /// Also time the CPU forward pass per layer family (stem, dense 1×1, dense 3×3,
    /// transitions, reduce, fc1, fc2, heads), in f32 and, where the CPU has a bf16 kernel,
    /// bf16: a table on stdout and a "profile" object in the JSON line.
    #[arg(long)]
    profile: bool,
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
    let profile_weights = a.profile.then(|| w.clone());
    let mut engine = a.engine.open_weights(w)?;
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
    let max_chunk = engine.gpu_net().map(|g| g.max_chunk());
    let tiling = engine.gpu_net().map(|g| g.tiling());
    let profiles = match profile_weights {
        Some(w) => profile_families(w, &input, b, a.iters)?,
        None => serde_json::Value::Null,
    };
    if backend.name() == "cpu" {
        let how = &crate::cpu::gemm::kernel_choice().1;
        eprintln!("rsnet bench network: f32 GEMM kernel {}", how.summary());
        if let Some(split) = crate::cpu::net::split_choice() {
            eprintln!("rsnet bench network: batch split by {}", split.summary());
        }
    }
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
        // GPU only: the most patches one pass holds (binding limits, memory budget).
        "max_patches_per_pass": max_chunk,
        // GPU only: the workgroups of one pass (all dispatches; the median and smallest
        // dispatch), the kernels' tile set and the split-K target (docs/gpu.md).
        "workgroups_per_pass": stats.map(|s| s.workgroups_per_pass),
        "median_workgroups_per_dispatch": stats.map(|s| s.median_workgroups),
        "min_workgroups_per_dispatch": stats.map(|s| s.min_workgroups),
        "tiles": tiling.map(|t| t.set.name()),
        "target_workgroups": tiling.map(|t| t.target_workgroups),
        "kernel_ms": kernel.get(kernel.len() / 2),
        "kernel_patches_per_s": kernel.get(kernel.len() / 2).map(|ms| b as f64 / (ms / 1e3)),
        "precision": engine.precision().name(),
        "bf16_kernel": (engine.precision() == Precision::Bf16)
            .then(|| Bf16Kernel::detect().map(|k| k.name()))
            .flatten(),
        "profile": profiles,
        "threads": rayon::current_num_threads(),
        "avx512": crate::cpu::gemm::has_avx512(),
        // CPU only: the f32 GEMM kernel the autotuner chose and every candidate's time.
        "gemm_kernel": (backend.name() == "cpu").then(|| crate::cpu::gemm::kernel_choice().1.to_json()),
        "batch_split": crate::cpu::net::split_choice().map(|c| c.to_json()),
        "peak_rss_mib": peak_rss_mib(),
    });
    println!("{out}");
    Ok(())
}

/// Runs the CPU network `iters` times per precision with the per-family timers on, prints
/// a table and returns it as JSON (ms per batch and GFLOP/s per family).
fn profile_families(
    w: crate::weights::Weights,
    input: &[f32],
    batch: usize,
    iters: u32,
) -> Result<serde_json::Value> {
    let mut precisions = vec![Precision::F32];
    if Bf16Kernel::detect().is_some() {
        precisions.push(Precision::Bf16);
    } else {
        eprintln!("rsnet: no bf16 kernel on this CPU (AMX or AVX-512 BF16): profiling f32 only");
    }
    let mut runs: Vec<(Precision, Profile)> = Vec::new();
    for &p in &precisions {
        let mut e = Engine::with_precision(w.clone(), BackendChoice::Cpu, p)?;
        e.run_tensor(input, batch)?;
        profile::start();
        for _ in 0..iters {
            std::hint::black_box(e.run_tensor(input, batch)?);
        }
        runs.push((p, profile::stop()));
    }
    let n = iters as f64;
    let ms = |p: &Profile, f: Family| p.seconds[f as usize] * 1e3 / n;
    let gflops = |p: &Profile, f: Family| {
        let s = p.seconds[f as usize];
        (s > 0.0).then(|| p.flops[f as usize] / s / 1e9)
    };
    let mut head = format!("{:<12}", "family");
    for (p, _) in &runs {
        head += &format!(" {:>10} {:>10}", format!("{} ms", p.name()), "GFLOP/s");
    }
    println!("per-layer profile, batch {batch}, {iters} iterations (ms per batch):");
    println!("{head}");
    for f in Family::ALL {
        let mut line = format!("{:<12}", f.name());
        for (_, p) in &runs {
            let g = gflops(p, f).map_or("-".into(), |g| format!("{g:.1}"));
            line += &format!(" {:>10.2} {:>10}", ms(p, f), g);
        }
        println!("{line}");
    }
    let mut total = format!("{:<12}", "total");
    for (_, p) in &runs {
        let s: f64 = p.seconds.iter().sum();
        let fl: f64 = p.flops.iter().sum();
        total += &format!(" {:>10.2} {:>10.1}", s * 1e3 / n, fl / s / 1e9);
    }
    println!("{total}");
    let mut obj = serde_json::Map::new();
    for (prec, p) in &runs {
        let fams: serde_json::Map<String, serde_json::Value> = Family::ALL
            .iter()
            .map(|&f| {
                (
                    f.name().to_string(),
                    serde_json::json!({"ms": ms(p, f), "gflop_per_s": gflops(p, f)}),
                )
            })
            .collect();
        obj.insert(prec.name().into(), fams.into());
    }
    Ok(obj.into())
}
